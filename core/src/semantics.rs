//! The semantic model over a named vocabulary: the spatial model (method.md §1) and the
//! affordance model (§2) learned together from labelled scenes, and the `model.json` file
//! that stores them.
//!
//! Class order is the order of first appearance in the training scenes unless the caller
//! names the vocabulary; concept order likewise.

use std::collections::HashMap;

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::affordance::{self, AffordanceModel, Fit};
use crate::spatial::{self, Detection, GridSpec, Metric, PairStats, SpatialModel};

/// One object of a labelled scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneObject {
    /// Class name.
    pub class: String,
    /// Position (m).
    pub position: [f64; 3],
}

/// A labelled training scene: the objects seen and the concepts going on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelledScene {
    /// Objects with their positions.
    pub objects: Vec<SceneObject>,
    /// Concept labels (each counts 1 before normalisation, eq. 3.9).
    pub concepts: Vec<String>,
}

/// A detection by class name, as read from a detections file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NamedDetection {
    /// Class name.
    pub class: String,
    /// Detected position (m).
    pub position: [f64; 3],
    /// Detector confidence in [0, 1].
    pub confidence: f64,
}

/// Most object classes a model is learned over: the spatial statistics are one entry per pair
/// of classes (memory grows with the square: 3,000 classes took 3.4 GB), and the pipeline's
/// payloads carry at most 64 (`sarex_ipc_types::MAX_CLASSES`).
pub const MAX_LEARNED_CLASSES: usize = 512;

/// Most concepts a model is learned over.
pub const MAX_LEARNED_CONCEPTS: usize = 512;

/// What went wrong while learning a semantic model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LearnError {
    /// The scenes name more classes or concepts than a model is learned over (checked before
    /// anything of that size is allocated).
    #[error("the scenes name {found} {what}: at most {limit} are learned over")]
    TooMany {
        /// `classes` or `concepts`.
        what: &'static str,
        /// How many the scenes (or the given vocabulary) name.
        found: usize,
        /// The limit ([`MAX_LEARNED_CLASSES`], [`MAX_LEARNED_CONCEPTS`]).
        limit: usize,
    },
    /// No scene had any object.
    #[error("no scene has any object: nothing to learn")]
    NoObjects,
    /// No scene had a concept label, so the affordance model cannot be learned.
    #[error("no scene has a concept label: the affordance model needs at least one")]
    NoLabelledScene,
    /// A scene names a class outside the given vocabulary.
    #[error("scene {scene}: class `{name}` is not in the given object vocabulary")]
    UnknownClass {
        /// Index of the scene (0-based).
        scene: usize,
        /// The unknown class name.
        name: String,
    },
    /// A scene names a concept outside the given vocabulary.
    #[error("scene {scene}: concept `{name}` is not in the given concept vocabulary")]
    UnknownConcept {
        /// Index of the scene (0-based).
        scene: usize,
        /// The unknown concept name.
        name: String,
    },
    /// A position is not finite.
    #[error("scene {scene}: object {object} has a non-finite position")]
    NonFinitePosition {
        /// Index of the scene (0-based).
        scene: usize,
        /// Index of the object in the scene (0-based).
        object: usize,
    },
    /// The given vocabulary repeats a name.
    #[error("the given vocabulary names `{0}` twice")]
    DuplicateName(String),
    /// The affordance fit failed.
    #[error("affordance model: {0}")]
    Affordance(#[from] affordance::LearnError),
    /// The spatial model rejected its input.
    #[error("spatial model: {0}")]
    Spatial(#[from] spatial::LearnError),
}

/// What went wrong while answering a query.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QueryError {
    /// A detection names a class the model does not know.
    #[error("detection {index}: class `{name}` is not in the model (known: {known})")]
    UnknownClass {
        /// Index of the detection (0-based).
        index: usize,
        /// The unknown class name.
        name: String,
        /// The model's classes, comma-separated.
        known: String,
    },
    /// A detection has a confidence outside [0, 1] or a non-finite position.
    #[error("detection {index}: {what}")]
    InvalidDetection {
        /// Index of the detection (0-based).
        index: usize,
        /// What is wrong with it.
        what: String,
    },
    /// The target class is not in the model.
    #[error("target class `{0}` is not in the model")]
    UnknownTarget(String),
    /// The grid is empty or its resolution is not positive.
    #[error("invalid grid: {0}")]
    InvalidGrid(String),
    /// The affordance query rejected its input (e.g. tau is NaN).
    #[error(transparent)]
    Affordance(#[from] affordance::QueryError),
    /// The spatial model rejected its input (e.g. sigma_min is not positive).
    #[error(transparent)]
    Spatial(#[from] spatial::ValueError),
}

/// Counts reported by [`SemanticModel::learn`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnReport {
    /// Scenes read.
    pub scenes: usize,
    /// Scenes without a concept label, skipped by the affordance model (still used by the
    /// spatial model).
    pub scenes_without_concepts: usize,
}

/// A learned semantic model over named classes and concepts.
#[derive(Debug, Clone, PartialEq)]
pub struct SemanticModel {
    /// Object class names; index = class id.
    pub objects: Vec<String>,
    /// Concept names; index = concept id.
    pub concepts: Vec<String>,
    /// The object–affordance model (M is n × m).
    pub affordance: AffordanceModel,
    /// Pairwise distance statistics, both metrics.
    pub spatial: SpatialModel,
}

/// A concept and its probability.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConceptProbability {
    /// Concept name.
    pub name: String,
    /// y_j (eq. 3.16).
    pub p: f64,
}

/// A class and its correlation with the inferred concepts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Correlation {
    /// Class name.
    pub name: String,
    /// x*_i (eq. 3.17).
    pub x_star: f64,
}

/// A class and how much the inferred concepts still need it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Neediness {
    /// Class name.
    pub name: String,
    /// z_i = x*_i − x_i (eq. 3.19–3.22).
    pub z: f64,
}

/// The answer to a semantic query (eq. 3.16–3.23), by name; every list but the search order
/// is in model order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QueryAnswer {
    /// Concept probabilities y = M x.
    pub concepts: Vec<ConceptProbability>,
    /// Correlated objects x* = Mᵀ y.
    pub correlated: Vec<Correlation>,
    /// Neediness z = x* − x.
    pub neediness: Vec<Neediness>,
    /// Classes to search for, most needed first; classes already detected with confidence
    /// ≥ tau are left out.
    pub search_order: Vec<String>,
}

/// Interns names in order of first appearance, or checks them against a fixed vocabulary.
struct Names {
    index: HashMap<String, usize>,
    names: Vec<String>,
    fixed: bool,
}

impl Names {
    fn open() -> Names {
        Names {
            index: HashMap::new(),
            names: Vec::new(),
            fixed: false,
        }
    }

    fn fixed(names: &[String]) -> Result<Names, LearnError> {
        let mut index = HashMap::with_capacity(names.len());
        for (i, name) in names.iter().enumerate() {
            if index.insert(name.clone(), i).is_some() {
                return Err(LearnError::DuplicateName(name.clone()));
            }
        }
        Ok(Names {
            index,
            names: names.to_vec(),
            fixed: true,
        })
    }

    fn id(&mut self, name: &str) -> Option<usize> {
        if let Some(&i) = self.index.get(name) {
            return Some(i);
        }
        if self.fixed {
            return None;
        }
        let i = self.names.len();
        self.index.insert(name.to_owned(), i);
        self.names.push(name.to_owned());
        Some(i)
    }
}

impl SemanticModel {
    /// Learns both models from labelled scenes, the affordance model by least squares
    /// ([`SemanticModel::learn_with`] with [`Fit::LeastSquares`]).
    pub fn learn(
        scenes: &[LabelledScene],
        objects: Option<&[String]>,
        concepts: Option<&[String]>,
    ) -> Result<(SemanticModel, LearnReport), LearnError> {
        Self::learn_with(scenes, objects, concepts, Fit::LeastSquares)
    }

    /// Learns both models from labelled scenes, the affordance model with the given fit
    /// ([`AffordanceModel::learn_with`]).
    ///
    /// `objects` and `concepts`, when given, fix the vocabulary and its order (a scene naming
    /// anything else is an error); otherwise names are numbered in order of first appearance.
    /// The affordance model's X is class presence (1 if the class appears in the scene) and its
    /// Y the scene's concept labels normalised to sum 1 (eq. 3.9); scenes without a label are
    /// skipped there and counted in the report. The spatial model uses every scene.
    pub fn learn_with(
        scenes: &[LabelledScene],
        objects: Option<&[String]>,
        concepts: Option<&[String]>,
        fit: Fit,
    ) -> Result<(SemanticModel, LearnReport), LearnError> {
        let mut classes = match objects {
            Some(names) => Names::fixed(names)?,
            None => Names::open(),
        };
        let mut labels = match concepts {
            Some(names) => Names::fixed(names)?,
            None => Names::open(),
        };
        let mut indexed: Vec<Vec<(usize, [f64; 3])>> = Vec::with_capacity(scenes.len());
        let mut scene_labels: Vec<Vec<usize>> = Vec::with_capacity(scenes.len());
        for (k, scene) in scenes.iter().enumerate() {
            let mut objs = Vec::with_capacity(scene.objects.len());
            for (o, object) in scene.objects.iter().enumerate() {
                if !object.position.iter().all(|v| v.is_finite()) {
                    return Err(LearnError::NonFinitePosition { scene: k, object: o });
                }
                let id = classes
                    .id(&object.class)
                    .ok_or_else(|| LearnError::UnknownClass {
                        scene: k,
                        name: object.class.clone(),
                    })?;
                objs.push((id, object.position));
            }
            let mut ids = Vec::with_capacity(scene.concepts.len());
            for name in &scene.concepts {
                let id = labels.id(name).ok_or_else(|| LearnError::UnknownConcept {
                    scene: k,
                    name: name.clone(),
                })?;
                if !ids.contains(&id) {
                    ids.push(id);
                }
            }
            indexed.push(objs);
            scene_labels.push(ids);
        }
        let (m, n) = (classes.names.len(), labels.names.len());
        for (what, found, limit) in [
            ("classes", m, MAX_LEARNED_CLASSES),
            ("concepts", n, MAX_LEARNED_CONCEPTS),
        ] {
            if found > limit {
                return Err(LearnError::TooMany { what, found, limit });
            }
        }
        if m == 0 {
            return Err(LearnError::NoObjects);
        }
        let labelled: Vec<usize> = (0..scenes.len())
            .filter(|&k| !scene_labels[k].is_empty())
            .collect();
        if labelled.is_empty() || n == 0 {
            return Err(LearnError::NoLabelledScene);
        }
        let mut x = DMatrix::<f64>::zeros(labelled.len(), m);
        let mut y = DMatrix::<f64>::zeros(labelled.len(), n);
        for (row, &k) in labelled.iter().enumerate() {
            for &(class, _) in &indexed[k] {
                x[(row, class)] = 1.0;
            }
            let share = 1.0 / scene_labels[k].len() as f64;
            for &c in &scene_labels[k] {
                y[(row, c)] = share;
            }
        }
        let affordance = AffordanceModel::learn_with(&x, &y, fit)?;
        let spatial = SpatialModel::learn(m, &indexed)?;
        let report = LearnReport {
            scenes: scenes.len(),
            scenes_without_concepts: scenes.len() - labelled.len(),
        };
        Ok((
            SemanticModel {
                objects: classes.names,
                concepts: labels.names,
                affordance,
                spatial,
            },
            report,
        ))
    }

    /// Id of class `name`.
    pub fn class_id(&self, name: &str) -> Option<usize> {
        self.objects.iter().position(|o| o == name)
    }

    /// Resolves named detections to class ids, checking confidence ∈ [0, 1] and finite
    /// positions.
    pub fn resolve(&self, detections: &[NamedDetection]) -> Result<Vec<Detection>, QueryError> {
        detections
            .iter()
            .enumerate()
            .map(|(index, d)| {
                let class = self.class_id(&d.class).ok_or_else(|| QueryError::UnknownClass {
                    index,
                    name: d.class.clone(),
                    known: self.objects.join(", "),
                })?;
                if !(0.0..=1.0).contains(&d.confidence) {
                    return Err(QueryError::InvalidDetection {
                        index,
                        what: format!("confidence {} is outside [0, 1]", d.confidence),
                    });
                }
                if !d.position.iter().all(|v| v.is_finite()) {
                    return Err(QueryError::InvalidDetection {
                        index,
                        what: "position is not finite".to_owned(),
                    });
                }
                Ok(Detection {
                    class,
                    position: d.position,
                    confidence: d.confidence,
                })
            })
            .collect()
    }

    /// The detection vector x: for each class its highest detection confidence, 0 if
    /// undetected.
    pub fn confidences(&self, detections: &[Detection]) -> Vec<f64> {
        let mut x = vec![0.0_f64; self.objects.len()];
        for d in detections {
            x[d.class] = x[d.class].max(d.confidence);
        }
        x
    }

    /// Concept probabilities, correlated objects, neediness and search order for the given
    /// detections (eq. 3.16–3.23), by name.
    pub fn query(&self, detections: &[NamedDetection], tau: f64) -> Result<QueryAnswer, QueryError> {
        let resolved = self.resolve(detections)?;
        let x = self.confidences(&resolved);
        let q = self.affordance.query(&x, tau)?;
        Ok(QueryAnswer {
            concepts: self
                .concepts
                .iter()
                .zip(&q.y)
                .map(|(name, &p)| ConceptProbability {
                    name: name.clone(),
                    p,
                })
                .collect(),
            correlated: self
                .objects
                .iter()
                .zip(&q.x_star)
                .map(|(name, &x_star)| Correlation {
                    name: name.clone(),
                    x_star,
                })
                .collect(),
            neediness: self
                .objects
                .iter()
                .zip(&q.z)
                .map(|(name, &z)| Neediness {
                    name: name.clone(),
                    z,
                })
                .collect(),
            search_order: q.search_order.iter().map(|&i| self.objects[i].clone()).collect(),
        })
    }

    /// The value map V_target over a grid of cell centres (eq. 3.5), row-major.
    pub fn value_grid(
        &self,
        target: &str,
        detections: &[NamedDetection],
        grid: &GridSpec,
        metric: Metric,
        sigma_min: f64,
    ) -> Result<Vec<f64>, QueryError> {
        let target_id = self
            .class_id(target)
            .ok_or_else(|| QueryError::UnknownTarget(target.to_owned()))?;
        if grid.width == 0 || grid.height == 0 || !(grid.resolution > 0.0 && grid.resolution.is_finite()) {
            return Err(QueryError::InvalidGrid(format!(
                "{} x {} cells at {} m",
                grid.width, grid.height, grid.resolution
            )));
        }
        let resolved = self.resolve(detections)?;
        Ok(self
            .spatial
            .value_grid(target_id, grid, &resolved, metric, sigma_min)?)
    }
}

// ---------------------------------------------------------------------------------------------
// The model.json file.

/// One metric's statistics as stored: m × m nested arrays, `null` where the count is 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StatsFile {
    mean: Vec<Vec<Option<f64>>>,
    std: Vec<Vec<Option<f64>>>,
    count: Vec<Vec<u64>>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpatialFile {
    #[serde(rename = "3d")]
    three_d: StatsFile,
    planar: StatsFile,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Diagnostics {
    /// Row sums of M (eq. 3.7 says 1; least squares does not guarantee it, the simplex fit
    /// does).
    affordance_row_sums: Vec<f64>,
}

/// How far a row of a model file marked `"simplex"` may be from summing to 1. The writer
/// stores every float exactly, so a learned row is within rounding (≈ m ε); this only allows
/// for a file edited or written by another tool.
const SIMPLEX_ROW_SUM_TOLERANCE: f64 = 1e-9;

/// The `model.json` document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    objects: Vec<String>,
    concepts: Vec<String>,
    affordance: Vec<Vec<f64>>,
    /// How `affordance` was fitted; a file written before the simplex fit existed has no
    /// such key and was least squares.
    #[serde(default)]
    affordance_fit: Fit,
    spatial: SpatialFile,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    diagnostics: Option<Diagnostics>,
}

/// Why a `model.json` document could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// The document is not valid JSON or does not have the model's fields and types.
    #[error("line {line}, column {column}: {message}")]
    Syntax {
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What serde_json said.
        message: String,
    },
    /// A field has the wrong shape or an invalid value.
    #[error("`{key}`: {message}")]
    Invalid {
        /// Path of the offending field, e.g. `spatial.3d.mean`.
        key: String,
        /// What is wrong.
        message: String,
    },
}

fn stats_to_file(stats: &PairStats) -> StatsFile {
    let m = stats.m;
    let rows = |f: &dyn Fn(usize) -> Option<f64>| -> Vec<Vec<Option<f64>>> {
        (0..m).map(|i| (0..m).map(|j| f(i * m + j)).collect()).collect()
    };
    StatsFile {
        mean: rows(&|k| stats.mean[k]),
        std: rows(&|k| stats.std[k]),
        count: (0..m).map(|i| stats.count[i * m..(i + 1) * m].to_vec()).collect(),
    }
}

fn stats_from_file(file: StatsFile, m: usize, key: &str) -> Result<PairStats, ModelFileError> {
    let invalid = |field: &str, message: String| ModelFileError::Invalid {
        key: format!("spatial.{key}.{field}"),
        message,
    };
    let check = |field: &str, rows: usize, lens: &mut dyn Iterator<Item = usize>| {
        if rows != m {
            return Err(invalid(
                field,
                format!("has {rows} rows, expected {m} (one per object)"),
            ));
        }
        for (i, len) in lens.enumerate() {
            if len != m {
                return Err(invalid(field, format!("row {i} has {len} entries, expected {m}")));
            }
        }
        Ok(())
    };
    check("mean", file.mean.len(), &mut file.mean.iter().map(Vec::len))?;
    check("std", file.std.len(), &mut file.std.iter().map(Vec::len))?;
    check("count", file.count.len(), &mut file.count.iter().map(Vec::len))?;
    let mean: Vec<Option<f64>> = file.mean.into_iter().flatten().collect();
    let std: Vec<Option<f64>> = file.std.into_iter().flatten().collect();
    let count: Vec<u64> = file.count.into_iter().flatten().collect();
    for k in 0..m * m {
        let (i, j) = (k / m, k % m);
        let present = count[k] > 0;
        if mean[k].is_some() != present || std[k].is_some() != present {
            return Err(invalid(
                "mean",
                format!("entry [{i}][{j}]: mean and std must be null exactly where count is 0"),
            ));
        }
        if std[k].is_some_and(|s| s.is_nan() || s < 0.0) || mean[k].is_some_and(|v| !v.is_finite()) {
            return Err(invalid(
                "std",
                format!("entry [{i}][{j}] is negative or not finite"),
            ));
        }
    }
    Ok(PairStats { m, mean, std, count })
}

impl SemanticModel {
    /// The model as a `model.json` document; `"affordance_fit"` records
    /// [`AffordanceModel::fit`] (`"least_squares"` or `"simplex"`).
    pub fn to_json(&self) -> serde_json::Value {
        let (n, m) = (self.concepts.len(), self.objects.len());
        let matrix = &self.affordance.matrix;
        let file = ModelFile {
            objects: self.objects.clone(),
            concepts: self.concepts.clone(),
            affordance: (0..n).map(|j| (0..m).map(|i| matrix[(j, i)]).collect()).collect(),
            affordance_fit: self.affordance.fit,
            spatial: SpatialFile {
                three_d: stats_to_file(self.spatial.stats(Metric::ThreeD)),
                planar: stats_to_file(self.spatial.stats(Metric::Planar)),
            },
            diagnostics: Some(Diagnostics {
                affordance_row_sums: self.affordance.row_sums(),
            }),
        };
        serde_json::to_value(file).expect("a model is always representable as JSON")
    }

    /// Reads a `model.json` document, checking every shape against the vocabulary.
    ///
    /// A document without `"affordance_fit"` (written before the simplex fit existed) reads
    /// as least squares. One marked `"simplex"` must have every affordance entry
    /// non-negative and every row summing to 1 (to 1e-9).
    pub fn from_json_str(text: &str) -> Result<SemanticModel, ModelFileError> {
        let file: ModelFile = serde_json::from_str(text).map_err(|e| ModelFileError::Syntax {
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        })?;
        let (n, m) = (file.concepts.len(), file.objects.len());
        let invalid = |key: &str, message: String| ModelFileError::Invalid {
            key: key.to_owned(),
            message,
        };
        if m == 0 {
            return Err(invalid("objects", "is empty".to_owned()));
        }
        if file.affordance.len() != n {
            return Err(invalid(
                "affordance",
                format!(
                    "has {} rows, expected {n} (one per concept)",
                    file.affordance.len()
                ),
            ));
        }
        for (j, row) in file.affordance.iter().enumerate() {
            if row.len() != m {
                return Err(invalid(
                    "affordance",
                    format!("row {j} has {} entries, expected {m}", row.len()),
                ));
            }
        }
        if file.affordance_fit == Fit::Simplex {
            for (j, row) in file.affordance.iter().enumerate() {
                let sum: f64 = row.iter().sum();
                if let Some(i) = row.iter().position(|&v| v < 0.0) {
                    return Err(invalid(
                        "affordance",
                        format!(
                            "the fit is `simplex` but entry [{j}][{i}] is negative ({})",
                            row[i]
                        ),
                    ));
                }
                if (sum - 1.0).abs() > SIMPLEX_ROW_SUM_TOLERANCE {
                    return Err(invalid(
                        "affordance",
                        format!("the fit is `simplex` but row {j} sums to {sum}, not 1"),
                    ));
                }
            }
        }
        let rows: Vec<f64> = file.affordance.into_iter().flatten().collect();
        let mut affordance =
            AffordanceModel::from_matrix(n, m, &rows).map_err(|e| invalid("affordance", e.to_string()))?;
        affordance.fit = file.affordance_fit;
        let three_d = stats_from_file(file.spatial.three_d, m, "3d")?;
        let planar = stats_from_file(file.spatial.planar, m, "planar")?;
        Ok(SemanticModel {
            objects: file.objects,
            concepts: file.concepts,
            affordance,
            spatial: SpatialModel { three_d, planar },
        })
    }
}

/// Re-exported defaults, so callers need not reach into the submodules.
pub use affordance::DEFAULT_TAU;
pub use spatial::DEFAULT_SIGMA_MIN;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn more_classes_than_the_limit_are_refused_before_anything_is_learned() {
        let scene = |first: usize, count: usize| LabelledScene {
            objects: (first..first + count)
                .map(|k| SceneObject {
                    class: format!("c{k}"),
                    position: [0.0; 3],
                })
                .collect(),
            concepts: vec!["a".into()],
        };
        let at_limit = [
            scene(0, MAX_LEARNED_CLASSES / 2),
            scene(MAX_LEARNED_CLASSES / 2, MAX_LEARNED_CLASSES / 2),
        ];
        assert!(SemanticModel::learn(&at_limit, None, None).is_ok());
        let past = [
            scene(0, MAX_LEARNED_CLASSES / 2),
            scene(MAX_LEARNED_CLASSES / 2, MAX_LEARNED_CLASSES / 2 + 1),
        ];
        assert_eq!(
            SemanticModel::learn(&past, None, None).unwrap_err(),
            LearnError::TooMany {
                what: "classes",
                found: MAX_LEARNED_CLASSES + 1,
                limit: MAX_LEARNED_CLASSES
            }
        );
    }
    use crate::generate::scenes::SceneSampler;
    use crate::generate::vocabulary::Vocabulary;

    fn household_model(count: usize, max_concepts: usize) -> SemanticModel {
        let v = Vocabulary::household();
        let sampler = SceneSampler {
            max_concepts,
            distractor_probability: 0.0,
            ..SceneSampler::default()
        };
        let scenes = sampler.sample(&v, count, 17);
        SemanticModel::learn(&scenes, Some(&v.class_names()), Some(&v.concept_names()))
            .unwrap()
            .0
    }

    #[test]
    fn learned_relations_recover_the_generators_ground_truth() {
        // One concept per scene, no distractors: the fork's nearest plate is the plate it was
        // placed from, 0.15 m away in the plane (std 0.03); the keyboard's monitor 0.3 m.
        let model = household_model(4000, 1);
        let planar = model.spatial.stats(Metric::Planar);
        let id = |name: &str| model.class_id(name).unwrap();
        let (mean, std) = planar.get(id("fork"), id("plate")).unwrap();
        assert!(
            (mean - 0.15).abs() < 0.01 && (std - 0.03).abs() < 0.01,
            "fork-plate {mean} {std}"
        );
        let (mean, _) = planar.get(id("keyboard"), id("monitor")).unwrap();
        assert!((mean - 0.30).abs() < 0.01, "keyboard-monitor {mean}");
    }

    #[test]
    fn concepts_are_inferred_from_their_objects() {
        let model = household_model(4000, 2);
        let detect = |names: &[&str]| -> Vec<NamedDetection> {
            names
                .iter()
                .map(|&class| NamedDetection {
                    class: class.to_owned(),
                    position: [0.0; 3],
                    confidence: 0.9,
                })
                .collect()
        };
        for (objects, concept) in [
            (&["plate", "fork"][..], "eating"),
            (&["monitor", "keyboard"][..], "working"),
            // The anchor predicts its concept almost alone (it is in every such scene), so
            // least squares leaves little weight to the members: include it.
            (&["sink", "sponge"][..], "cleaning"),
            (&["stove", "pan"][..], "cooking"),
        ] {
            let answer = model.query(&detect(objects), DEFAULT_TAU).unwrap();
            let best = answer.concepts.iter().max_by(|a, b| a.p.total_cmp(&b.p)).unwrap();
            assert_eq!(best.name, concept, "{objects:?}: {:?}", answer.concepts);
            for seen in objects {
                assert!(
                    !answer.search_order.iter().any(|s| s == seen),
                    "{seen} was detected"
                );
            }
        }
        // A plate and a fork are seen: the chair (eating 0.8) and the knife (eating 0.7) lead
        // the search order.
        let answer = model.query(&detect(&["plate", "fork"]), DEFAULT_TAU).unwrap();
        let mut top: Vec<&str> = answer.search_order[..2].iter().map(String::as_str).collect();
        top.sort_unstable();
        assert_eq!(top, ["chair", "knife"], "{:?}", answer.search_order);
    }

    #[test]
    fn model_json_round_trips_every_number() {
        let model = household_model(300, 3);
        let text = serde_json::to_string(&model.to_json()).unwrap();
        let back = SemanticModel::from_json_str(&text).unwrap();
        assert_eq!(back.objects, model.objects);
        assert_eq!(back.concepts, model.concepts);
        assert_eq!(back.affordance.matrix, model.affordance.matrix);
        assert_eq!(back.spatial, model.spatial);
    }

    #[test]
    fn malformed_models_name_the_key() {
        let model = household_model(50, 1);
        let mut doc = model.to_json();
        doc["spatial"]["planar"]["count"][0] = serde_json::json!([1]);
        match SemanticModel::from_json_str(&doc.to_string()) {
            Err(ModelFileError::Invalid { key, .. }) => assert_eq!(key, "spatial.planar.count"),
            other => panic!("{other:?}"),
        }
        match SemanticModel::from_json_str("{\"objects\": [\"a\"],\n \"concepts\": 3}") {
            Err(ModelFileError::Syntax { line, .. }) => assert_eq!(line, 2),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn simplex_fit_rows_lie_on_the_simplex_for_household_scenes() {
        let v = Vocabulary::household();
        for (sampler, count, seed) in [
            (SceneSampler::default(), 2000, 3),
            (
                SceneSampler {
                    max_concepts: 1,
                    distractor_probability: 0.0,
                    ..SceneSampler::default()
                },
                500,
                5,
            ),
        ] {
            let scenes = sampler.sample(&v, count, seed);
            let names = (v.class_names(), v.concept_names());
            let (model, _) =
                SemanticModel::learn_with(&scenes, Some(&names.0), Some(&names.1), Fit::Simplex).unwrap();
            assert_eq!(model.affordance.fit, Fit::Simplex);
            let matrix = &model.affordance.matrix;
            assert_eq!(matrix.shape(), (6, 29));
            assert!(matrix.iter().all(|&w| w >= 0.0), "{matrix}");
            for (j, row) in matrix.row_iter().enumerate() {
                let sum: f64 = row.iter().sum();
                assert!((sum - 1.0).abs() < 1e-12, "row {j} sums to {sum}");
            }
            // The concept's own anchor class carries weight in it.
            let cleaning = model.concepts.iter().position(|c| c == "cleaning").unwrap();
            assert!(matrix[(cleaning, model.class_id("sink").unwrap())] > 0.1);
        }
    }

    #[test]
    fn model_json_records_the_fit() {
        let v = Vocabulary::household();
        let scenes = SceneSampler::default().sample(&v, 300, 9);
        let names = (v.class_names(), v.concept_names());
        for fit in [Fit::LeastSquares, Fit::Simplex] {
            let (model, _) = SemanticModel::learn_with(&scenes, Some(&names.0), Some(&names.1), fit).unwrap();
            let doc = model.to_json();
            assert_eq!(doc["affordance_fit"], serde_json::json!(fit.name()));
            let back = SemanticModel::from_json_str(&doc.to_string()).unwrap();
            assert_eq!(back.affordance.fit, fit);
            assert_eq!(back.affordance.matrix, model.affordance.matrix);
        }
        // A file from before the key existed reads as least squares.
        let old = include_str!("../../pipelines/models/household.json");
        assert!(!old.contains("affordance_fit"));
        let model = SemanticModel::from_json_str(old).unwrap();
        assert_eq!(model.affordance.fit, Fit::LeastSquares);
        assert_eq!(model.affordance.matrix.shape(), (6, 29));
        // A least-squares matrix marked simplex is refused, naming the key.
        let mut doc = model.to_json();
        doc["affordance_fit"] = serde_json::json!("simplex");
        match SemanticModel::from_json_str(&doc.to_string()) {
            Err(ModelFileError::Invalid { key, message }) => {
                assert_eq!(key, "affordance");
                assert!(message.contains("simplex"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        doc["affordance_fit"] = serde_json::json!("lasso");
        assert!(matches!(
            SemanticModel::from_json_str(&doc.to_string()),
            Err(ModelFileError::Syntax { .. })
        ));
    }

    #[test]
    fn unlabelled_scenes_are_counted_and_bad_input_is_an_error() {
        let scene = |concepts: &[&str]| LabelledScene {
            objects: vec![SceneObject {
                class: "cup".into(),
                position: [0.0, 0.0, 0.0],
            }],
            concepts: concepts.iter().map(|c| c.to_string()).collect(),
        };
        let (_, report) = SemanticModel::learn(&[scene(&["drinking"]), scene(&[])], None, None).unwrap();
        assert_eq!(report.scenes_without_concepts, 1);
        assert!(matches!(
            SemanticModel::learn(&[scene(&[])], None, None),
            Err(LearnError::NoLabelledScene)
        ));
        let mut bad = scene(&["drinking"]);
        bad.objects[0].position[1] = f64::NAN;
        assert!(matches!(
            SemanticModel::learn(&[bad], None, None),
            Err(LearnError::NonFinitePosition { scene: 0, object: 0 })
        ));
        let names = ["cup".to_owned(), "cup".to_owned()];
        assert!(matches!(
            SemanticModel::learn(&[scene(&["x"])], Some(&names), None),
            Err(LearnError::DuplicateName(_))
        ));
    }
}
