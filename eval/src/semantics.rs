//! `sarex eval semantics`: the two affordance fits ([`Fit::LeastSquares`], the seed's
//! `M = (X⁺Y)ᵀ`, and [`Fit::Simplex`], rows of `M` on the simplex as eq. 3.7 states) compared
//! on held-out generated scenes, through the semantic stage's own target rule (method.md §2).
//!
//! # Protocol
//!
//! 1. *Training.* `train` scenes from [`SceneSampler::default`] over
//!    [`Vocabulary::household`] with seed `train_seed`; both fits are learned from the same
//!    scenes by [`SemanticModel::learn_with`], in the class and concept order of
//!    `pipelines/models/regenerate.sh` ([`OBJECTS`], [`CONCEPTS`]). With 5000 scenes and seed
//!    1, the least-squares model is the bundled `household.json`.
//! 2. *Test scenes.* `test` scenes of the same sampler with seed `test_seed` (which must
//!    differ from `train_seed`).
//! 3. *Partial views.* In each test scene every object is observed independently with
//!    probability `seen_share`, from a SplitMix64 stream that depends only on (`test_seed`,
//!    scene index). A view must show at least [`MIN_CLASSES_SEEN`] distinct classes — the
//!    semantic stage fixes no targets before that — so a view that does not is drawn again,
//!    up to [`MAX_DRAWS`] times: the views are those of the stage's first decisive frame,
//!    conditioned on being decisive. A scene with fewer distinct classes than that, or whose
//!    draws all fail, is skipped and counted ([`FitRow::skipped`]). Both fits see the same
//!    views.
//! 4. *Query.* `x_i` = [`CONFIDENCE`] (0.85) for every observed class, 0 otherwise;
//!    `model.affordance.query(&x, tau)` gives `y`, `z` and the search order (eq. 3.16–3.23).
//!    `tau` must lie in (0, 0.85], so that exactly the observed classes count as seen.
//! 5. *Measures*, per fit, over the scenes evaluated:
//!    - concept accuracy: share of scenes whose top-1 concept (arg-max of `y`, ties to the
//!      lower index) is one of the scene's true concepts;
//!    - targets: the first `targets` classes of the search order with `z > 0`, as
//!      `semantic::Fusion::state` chooses them. Target plausibility is the share of all
//!      chosen targets (pooled over scenes) that are the anchor or a member
//!      ([`ConceptInfo`]) of a concept truly going on in the scene; findable is the share
//!      of all chosen targets present in the scene but not observed (what a search could
//!      actually find);
//!    - negative-y scenes: share of scenes with some `y_j < 0` (impossible for the simplex
//!      fit, whose `M` and `x` are non-negative).
//!
//! Concept accuracy and target plausibility measure the model against the generator's
//! ground truth; findable also depends on chance (a member that the scene happens to lack
//! is plausible but not findable).

use std::collections::HashSet;

use sarex_core::affordance::Fit;
use sarex_core::generate::scenes::SceneSampler;
use sarex_core::generate::vocabulary::{ConceptInfo, Vocabulary};
use sarex_core::semantics::{LabelledScene, SemanticModel};
use sarex_semantic_stage::MIN_CLASSES_SEEN;
use serde::Serialize;

/// Object classes in the order `pipelines/models/regenerate.sh` learns the bundled model in.
pub const OBJECTS: [&str; 29] = [
    "table",
    "chair",
    "plate",
    "fork",
    "knife",
    "spoon",
    "bowl",
    "glass",
    "cup",
    "mug",
    "bottle",
    "stove",
    "pan",
    "pot",
    "cutting_board",
    "desk",
    "monitor",
    "keyboard",
    "mouse",
    "laptop",
    "notebook",
    "pen",
    "lamp",
    "sofa",
    "book",
    "sink",
    "sponge",
    "detergent",
    "broom",
];

/// Concepts in the order `pipelines/models/regenerate.sh` learns the bundled model in.
pub const CONCEPTS: [&str; 6] = ["eating", "drinking", "cooking", "working", "reading", "cleaning"];

/// Detector confidence of every observed object.
pub const CONFIDENCE: f64 = 0.85;

/// Most draws of a partial view before a scene is skipped.
pub const MAX_DRAWS: usize = 64;

/// Mixed into the test seed so that the view stream differs from any other use of the seed.
const VIEW_SALT: u64 = 0x5345_4d41_4e54_4943; // "SEMANTIC"

/// One fit's row of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitRow {
    /// The affordance fit.
    pub fit: Fit,
    /// Share of scenes whose top-1 concept is a true one (0..1).
    pub concept_accuracy: f64,
    /// Share of chosen targets that belong to a concept going on in the scene (0..1).
    pub target_plausibility: f64,
    /// Share of chosen targets present in the scene and not observed (0..1).
    pub targets_findable: f64,
    /// Share of scenes with a negative concept probability (0..1).
    pub negative_y_scenes: f64,
    /// Scenes evaluated.
    pub scenes: usize,
    /// Test scenes skipped: fewer than [`MIN_CLASSES_SEEN`] distinct classes, or no such view
    /// in [`MAX_DRAWS`] draws. The same for both fits.
    pub skipped: usize,
    /// Targets chosen over all scenes (the denominator of plausibility and findable).
    pub targets_chosen: usize,
}

/// How one fit did on one view of one scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct SceneScore {
    concept_correct: bool,
    negative_y: bool,
    chosen: usize,
    plausible: usize,
    findable: usize,
}

/// Learns both fits from `train` scenes of seed `train_seed` and measures them on `test`
/// scenes of seed `test_seed` (the protocol is in the module docs).
///
/// # Arguments
/// * `train`, `test` — scene counts (at least 1 each).
/// * `train_seed`, `test_seed` — sampler seeds; they must differ.
/// * `seen_share` — probability that an object is observed, in (0, 1].
/// * `targets` — search targets per scene, as the semantic stage's `targets` (at least 1).
/// * `tau` — found-confidence of the query, in (0, [`CONFIDENCE`]].
///
/// # Returns
/// One row per fit: least squares, then simplex.
///
/// # Errors
/// A message for an argument out of range, a failed fit, or no scene left to evaluate.
///
/// # Complexity
/// The two fits (see [`sarex_core::affordance::AffordanceModel::learn_with`]), then
/// O(test · (n m + m log m)) for the queries.
pub fn evaluate(
    train: usize,
    train_seed: u64,
    test: usize,
    test_seed: u64,
    seen_share: f64,
    targets: usize,
    tau: f64,
) -> Result<Vec<FitRow>, String> {
    if train == 0 || test == 0 {
        return Err(format!(
            "train ({train}) and test ({test}) scene counts must be at least 1"
        ));
    }
    if train_seed == test_seed {
        return Err(format!(
            "the test seed must differ from the training seed (both {train_seed})"
        ));
    }
    if !(seen_share > 0.0 && seen_share <= 1.0) {
        return Err(format!("seen share {seen_share} must lie in (0, 1]"));
    }
    if targets == 0 {
        return Err("targets must be at least 1".to_owned());
    }
    if !(tau > 0.0 && tau <= CONFIDENCE) {
        return Err(format!(
            "tau {tau} must lie in (0, {CONFIDENCE}], the observed objects' confidence"
        ));
    }
    let vocabulary = Vocabulary::household();
    let sampler = SceneSampler::default();
    let training = sampler.sample(&vocabulary, train, train_seed);
    let objects: Vec<String> = OBJECTS.iter().map(|&s| s.to_owned()).collect();
    let concepts: Vec<String> = CONCEPTS.iter().map(|&s| s.to_owned()).collect();
    let learn = |fit: Fit| {
        SemanticModel::learn_with(&training, Some(&objects), Some(&concepts), fit)
            .map(|(model, _)| model)
            .map_err(|e| format!("learning the {fit} fit: {e}"))
    };
    let (least_squares, simplex) = rayon::join(|| learn(Fit::LeastSquares), || learn(Fit::Simplex));
    let models = [least_squares?, simplex?];

    let scenes = sampler.sample(&vocabulary, test, test_seed);
    let views: Vec<Option<Vec<usize>>> = scenes
        .iter()
        .enumerate()
        .map(|(k, scene)| partial_view(scene, seen_share, test_seed, k as u64))
        .collect();
    let skipped = views.iter().filter(|v| v.is_none()).count();
    let evaluated = test - skipped;
    if evaluated == 0 {
        return Err(format!(
            "no test scene shows {MIN_CLASSES_SEEN} distinct classes at seen share {seen_share}"
        ));
    }
    models
        .iter()
        .map(|model| {
            let mut total = SceneScore::default();
            let (mut correct, mut negative) = (0_usize, 0_usize);
            for (scene, view) in scenes.iter().zip(&views) {
                let Some(observed) = view else { continue };
                let s = score(model, &vocabulary, scene, observed, targets, tau)?;
                correct += usize::from(s.concept_correct);
                negative += usize::from(s.negative_y);
                total.chosen += s.chosen;
                total.plausible += s.plausible;
                total.findable += s.findable;
            }
            let share = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
            Ok(FitRow {
                fit: model.affordance.fit,
                concept_accuracy: share(correct, evaluated),
                target_plausibility: share(total.plausible, total.chosen),
                targets_findable: share(total.findable, total.chosen),
                negative_y_scenes: share(negative, evaluated),
                scenes: evaluated,
                skipped,
                targets_chosen: total.chosen,
            })
        })
        .collect()
}

/// The table `sarex eval semantics` prints.
pub fn table(rows: &[FitRow]) -> String {
    let mut out = format!(
        "{:<14} {:>8} {:>12} {:>9} {:>8} {:>7} {:>8}\n",
        "fit", "concept", "plausible", "findable", "neg y", "scenes", "targets"
    );
    for r in rows {
        out.push_str(&format!(
            "{:<14} {:>8.3} {:>12.3} {:>9.3} {:>8.3} {:>7} {:>8}\n",
            r.fit,
            r.concept_accuracy,
            r.target_plausibility,
            r.targets_findable,
            r.negative_y_scenes,
            r.scenes,
            r.targets_chosen
        ));
    }
    out
}

/// Indices (into `scene.objects`) of a partial view showing at least [`MIN_CLASSES_SEEN`]
/// distinct classes: each object kept with probability `seen_share`, drawn again up to
/// [`MAX_DRAWS`] times. `None` if the scene has too few classes or every draw fails.
fn partial_view(scene: &LabelledScene, seen_share: f64, seed: u64, index: u64) -> Option<Vec<usize>> {
    let distinct = |ids: &mut dyn Iterator<Item = usize>| {
        ids.map(|o| scene.objects[o].class.as_str())
            .collect::<HashSet<_>>()
            .len()
    };
    if distinct(&mut (0..scene.objects.len())) < MIN_CLASSES_SEEN {
        return None;
    }
    let mut rng = SplitMix64::new(seed, index);
    (0..MAX_DRAWS).find_map(|_| {
        let observed: Vec<usize> = (0..scene.objects.len())
            .filter(|_| rng.uniform() < seen_share)
            .collect();
        (distinct(&mut observed.iter().copied()) >= MIN_CLASSES_SEEN).then_some(observed)
    })
}

/// Queries `model` with the view `observed` of `scene` and scores the answer against the
/// scene's true concepts.
fn score(
    model: &SemanticModel,
    vocabulary: &Vocabulary,
    scene: &LabelledScene,
    observed: &[usize],
    targets: usize,
    tau: f64,
) -> Result<SceneScore, String> {
    let mut x = vec![0.0; model.objects.len()];
    for &o in observed {
        let class = &scene.objects[o].class;
        let id = model
            .class_id(class)
            .ok_or_else(|| format!("class `{class}` is not in the model"))?;
        x[id] = CONFIDENCE;
    }
    let q = model.affordance.query(&x, tau).map_err(|e| e.to_string())?;
    let top = (0..q.y.len()).fold(0, |best, j| if q.y[j] > q.y[best] { j } else { best });
    let truth: Vec<&ConceptInfo> = scene
        .concepts
        .iter()
        .filter_map(|name| vocabulary.concept_id(name).map(|c| &vocabulary.concepts[c]))
        .collect();
    let related: HashSet<&str> = truth
        .iter()
        .flat_map(|c| std::iter::once(c.anchor).chain(c.members.iter().map(|m| m.class)))
        .map(|class| vocabulary.classes[class].name.as_str())
        .collect();
    let present: HashSet<&str> = scene.objects.iter().map(|o| o.class.as_str()).collect();
    let seen: HashSet<&str> = observed
        .iter()
        .map(|&o| scene.objects[o].class.as_str())
        .collect();
    let chosen: Vec<&str> = q
        .search_order
        .iter()
        .copied()
        .filter(|&i| q.z[i] > 0.0)
        .take(targets)
        .map(|i| model.objects[i].as_str())
        .collect();
    Ok(SceneScore {
        concept_correct: scene.concepts.iter().any(|c| *c == model.concepts[top]),
        negative_y: q.y.iter().any(|&p| p < 0.0),
        chosen: chosen.len(),
        plausible: chosen.iter().filter(|t| related.contains(*t)).count(),
        findable: chosen
            .iter()
            .filter(|t| present.contains(*t) && !seen.contains(*t))
            .count(),
    })
}

/// SplitMix64 (Steele, Lea, Flood, "Fast splittable pseudorandom number generators",
/// OOPSLA 2014): a small seeded stream, so the views need no RNG dependency.
struct SplitMix64(u64);

impl SplitMix64 {
    /// The stream for scene `index` of the sample for `seed`.
    fn new(seed: u64, index: u64) -> SplitMix64 {
        SplitMix64(mix(seed ^ VIEW_SALT) ^ mix(index.wrapping_add(1)))
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix(self.0)
    }

    /// Uniform in [0, 1), 53 bits.
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1_u64 << 53) as f64)
    }
}

/// SplitMix64's output function (a bijection of u64).
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarex_core::semantics::SceneObject;

    #[test]
    fn small_problem_gives_shares_and_is_deterministic() {
        let rows = evaluate(400, 1, 150, 77, 0.5, 2, 0.5).unwrap();
        assert_eq!(rows, evaluate(400, 1, 150, 77, 0.5, 2, 0.5).unwrap());
        assert_eq!(
            rows.iter().map(|r| r.fit).collect::<Vec<_>>(),
            [Fit::LeastSquares, Fit::Simplex]
        );
        for r in &rows {
            for v in [
                r.concept_accuracy,
                r.target_plausibility,
                r.targets_findable,
                r.negative_y_scenes,
            ] {
                assert!((0.0..=1.0).contains(&v), "{r:?}");
            }
            assert_eq!(r.scenes + r.skipped, 150);
            assert!(r.scenes > 100, "{r:?}");
            assert!(r.targets_chosen <= 2 * r.scenes);
        }
        // Non-negative M and x give non-negative y.
        assert_eq!(rows[1].negative_y_scenes, 0.0);
        // Another test seed gives other views.
        assert_ne!(rows, evaluate(400, 1, 150, 78, 0.5, 2, 0.5).unwrap());
    }

    #[test]
    fn bad_arguments_are_refused() {
        assert!(evaluate(10, 1, 10, 1, 0.5, 2, 0.5).is_err());
        assert!(evaluate(10, 1, 10, 2, 0.0, 2, 0.5).is_err());
        assert!(evaluate(10, 1, 10, 2, 0.5, 0, 0.5).is_err());
        assert!(evaluate(10, 1, 10, 2, 0.5, 2, 0.9).is_err());
        assert!(evaluate(0, 1, 10, 2, 0.5, 2, 0.5).is_err());
    }

    #[test]
    fn a_full_view_of_one_concept_gives_that_concept_with_the_simplex_fit() {
        let vocabulary = Vocabulary::household();
        let training = SceneSampler::default().sample(&vocabulary, 2000, 1);
        let objects: Vec<String> = OBJECTS.iter().map(|&s| s.to_owned()).collect();
        let concepts: Vec<String> = CONCEPTS.iter().map(|&s| s.to_owned()).collect();
        let (model, _) =
            SemanticModel::learn_with(&training, Some(&objects), Some(&concepts), Fit::Simplex).unwrap();
        for concept in &vocabulary.concepts {
            // The anchor and every member, once each, all observed.
            let scene = LabelledScene {
                objects: std::iter::once(concept.anchor)
                    .chain(concept.members.iter().map(|m| m.class))
                    .map(|class| SceneObject {
                        class: vocabulary.classes[class].name.clone(),
                        position: [0.0; 3],
                    })
                    .collect(),
                concepts: vec![concept.name.clone()],
            };
            let observed: Vec<usize> = (0..scene.objects.len()).collect();
            let s = score(&model, &vocabulary, &scene, &observed, 2, 0.5).unwrap();
            assert!(s.concept_correct, "{}", concept.name);
            assert!(!s.negative_y);
            // Everything the scene holds is observed: nothing left to find.
            assert_eq!(s.findable, 0);
        }
    }

    #[test]
    fn views_depend_only_on_seed_and_index() {
        let vocabulary = Vocabulary::household();
        let scene = SceneSampler::default().sample_one(&vocabulary, 77, 3);
        let a = partial_view(&scene, 0.5, 77, 3);
        assert_eq!(a, partial_view(&scene, 0.5, 77, 3));
        // Every object seen: the whole scene.
        assert_eq!(
            partial_view(&scene, 1.0, 77, 3),
            Some((0..scene.objects.len()).collect())
        );
        // One class only: skipped.
        let single = LabelledScene {
            objects: vec![
                SceneObject {
                    class: "sofa".to_owned(),
                    position: [0.0; 3],
                };
                3
            ],
            concepts: vec!["reading".to_owned()],
        };
        assert_eq!(partial_view(&single, 1.0, 77, 0), None);
    }
}
