//! # The semantic-inference stage
//!
//! Fuses detections over time into the detection vector x (per class the highest confidence
//! seen so far, and the position of that detection), and from x computes with the learned
//! affordance model the concept probabilities y = Mx, the correlated objects x* = Mᵀy, the
//! neediness z = x* − x and the search order (method.md §2, eq. 3.16–3.23).
//!
//! Search targets: at the first frame where at least [`MIN_CLASSES_SEEN`] classes have been
//! detected with confidence ≥ tau (so that y rests on more than one object), the stage fixes
//! the episode's targets as the first `targets` classes of the search order with positive
//! neediness. A target is found when it
//! is detected with confidence ≥ tau; the episode succeeds when every target is found
//! (method.md §5). The frame of each finding goes into the state and the summary.

pub mod kind;

use std::path::Path;
use std::time::Duration;

use sarex_core::semantics::SemanticModel;
use sarex_ipc_types::{
    CapacityError, Detection, MAX_CLASSES, MAX_CONCEPTS, MAX_TARGETS, SemanticState, validate_capacity,
};
use sarex_stage_runtime::{Flow, Runtime, RuntimeError, StageConfig};
use serde::Deserialize;

/// Classes that must have been seen before the targets are fixed.
pub const MIN_CLASSES_SEEN: usize = 2;

/// The stage's parameters.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// The semantic model file (`sarex learn semantics`), relative to the pipeline file.
    pub model: String,
    /// Found / already-detected threshold on the confidence.
    pub tau: f64,
    /// Number of search targets K for the episode (at most 4).
    pub targets: usize,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            model: "models/household.json".into(),
            tau: 0.5,
            targets: 2,
        }
    }
}

/// A [`Fusion`]'s state without its model ([`Fusion::memory`]), kept for a restart.
#[derive(Debug, Clone, PartialEq, serde::Serialize, Deserialize)]
pub struct FusionMemory {
    /// Best confidence per class.
    pub confidence: Vec<f64>,
    /// Where each class was seen at that confidence (m).
    pub position: Vec<[f32; 3]>,
    /// The episode's targets, once fixed.
    pub targets: Vec<usize>,
    /// The frame each target was found at.
    pub found_frame: Vec<Option<u64>>,
}

/// The fused state and the episode's targets (the stage's algorithm, without IPC).
#[derive(Debug, Clone)]
pub struct Fusion {
    model: SemanticModel,
    tau: f64,
    wanted: usize,
    confidence: Vec<f64>,
    position: Vec<[f32; 3]>,
    targets: Vec<usize>,
    found_frame: Vec<Option<u64>>,
}

impl Fusion {
    /// A fusion over `model`'s vocabulary. Errors if the model exceeds the payload's class or
    /// concept capacity.
    pub fn new(model: SemanticModel, tau: f64, targets: usize) -> Result<Fusion, CapacityError> {
        validate_capacity("model classes", model.objects.len(), MAX_CLASSES)?;
        validate_capacity("model concepts", model.concepts.len(), MAX_CONCEPTS)?;
        validate_capacity("targets", targets, MAX_TARGETS)?;
        let m = model.objects.len();
        Ok(Fusion {
            model,
            tau,
            wanted: targets,
            confidence: vec![0.0; m],
            position: vec![[0.0; 3]; m],
            targets: Vec::new(),
            found_frame: Vec::new(),
        })
    }

    /// The model.
    pub fn model(&self) -> &SemanticModel {
        &self.model
    }

    /// What was fused so far (the best confidence and position per class, the episode's
    /// targets and when each was found): what a restarted stage needs to go on.
    pub fn memory(&self) -> FusionMemory {
        FusionMemory {
            confidence: self.confidence.clone(),
            position: self.position.clone(),
            targets: self.targets.clone(),
            found_frame: self.found_frame.clone(),
        }
    }

    /// Takes up what another fusion over the same model remembered. Refused (`false`, nothing
    /// changed) when it does not fit this model's classes or the number of targets.
    pub fn restore(&mut self, memory: FusionMemory) -> bool {
        let m = self.confidence.len();
        let fits = memory.confidence.len() == m
            && memory.position.len() == m
            && memory.targets.len() <= self.wanted
            && memory.found_frame.len() == memory.targets.len()
            && memory.targets.iter().all(|&t| t < m);
        if fits {
            self.confidence = memory.confidence;
            self.position = memory.position;
            self.targets = memory.targets;
            self.found_frame = memory.found_frame;
        }
        fits
    }

    /// Adds one frame's detections (class ids already checked against the model).
    pub fn update(&mut self, frame: u64, detections: &[Detection]) {
        for d in detections {
            let class = usize::from(d.class_id);
            let c = f64::from(d.confidence);
            if c > self.confidence[class] {
                self.confidence[class] = c;
                self.position[class] = d.position_m;
            }
        }
        for (k, &t) in self.targets.iter().enumerate() {
            if self.found_frame[k].is_none() && self.confidence[t] >= self.tau {
                self.found_frame[k] = Some(frame);
            }
        }
    }

    /// The state for the current x; fixes the targets at the first non-empty search order.
    pub fn state(&mut self, out: &mut SemanticState) {
        let q = self
            .model
            .affordance
            .query(&self.confidence, self.tau)
            .expect("x has the model's length and tau is finite");
        let seen = self.confidence.iter().filter(|&&c| c >= self.tau).count();
        if self.targets.is_empty() && seen >= MIN_CLASSES_SEEN {
            self.targets = q
                .search_order
                .iter()
                .copied()
                .filter(|&i| q.z[i] > 0.0)
                .take(self.wanted)
                .collect();
            self.found_frame = vec![None; self.targets.len()];
        }
        let (m, n) = (self.model.objects.len(), self.model.concepts.len());
        out.num_classes = m as u16;
        out.num_concepts = n as u16;
        for (j, &p) in q.y.iter().enumerate() {
            out.concept_p[j] = p as f32;
        }
        for i in 0..m {
            out.confidence[i] = self.confidence[i] as f32;
            out.position_m[i] = self.position[i];
            out.neediness[i] = q.z[i] as f32;
        }
        out.order_len = q.search_order.len() as u16;
        for (k, &i) in q.search_order.iter().enumerate() {
            out.search_order[k] = i as u16;
        }
        out.targets_len = self.targets.len() as u16;
        for (k, &t) in self.targets.iter().enumerate() {
            out.targets[k] = t as u16;
            out.found_frame[k] = self.found_frame[k].unwrap_or(u64::MAX);
        }
    }

    /// True once targets were chosen and all are found.
    pub fn all_found(&self) -> bool {
        !self.targets.is_empty() && self.found_frame.iter().all(Option::is_some)
    }

    /// What the run's summary reports: detected objects, concepts, search order, targets.
    pub fn summary(&self) -> serde_json::Value {
        let names = &self.model.objects;
        let q = self.model.affordance.query(&self.confidence, self.tau).ok();
        let mut concepts: Vec<(String, f64)> = q
            .as_ref()
            .map(|q| {
                self.model
                    .concepts
                    .iter()
                    .cloned()
                    .zip(q.y.iter().copied())
                    .collect()
            })
            .unwrap_or_default();
        concepts.sort_by(|a, b| b.1.total_cmp(&a.1));
        serde_json::json!({
            "detected": names.iter().zip(&self.confidence).filter(|(_, c)| **c > 0.0)
                .map(|(n, c)| serde_json::json!({"class": n, "confidence": c})).collect::<Vec<_>>(),
            "concepts": concepts.iter().take(3).map(|(n, p)| serde_json::json!({"name": n, "p": p})).collect::<Vec<_>>(),
            "search_order": q.map(|q| q.search_order.iter().map(|&i| names[i].clone()).collect::<Vec<_>>()).unwrap_or_default(),
            "targets_found": self.targets.iter().zip(&self.found_frame)
                .map(|(&t, f)| serde_json::json!({"class": names[t], "frame": f})).collect::<Vec<_>>(),
            "all_found": self.all_found(),
        })
    }
}

/// Reads the model file named by the params.
pub fn load_model(path: &Path) -> Result<SemanticModel, RuntimeError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| RuntimeError::Stage(format!("{}: {e}", path.display())))?;
    SemanticModel::from_json_str(&text).map_err(|e| RuntimeError::Stage(format!("{}: {e}", path.display())))
}

/// Runs the stage: one state per detections sample.
pub fn run(config: StageConfig) -> Result<(), RuntimeError> {
    let params: Params = config.params()?;
    let model = load_model(&config.resolve(&params.model))?;
    let mut fusion = Fusion::new(model, params.tau, params.targets)?;
    let mut rt = Runtime::new(config)?;
    // (a restart in the run goes on from what the killed process had fused, same targets)
    if let Some(memory) = rt.recall::<FusionMemory>()
        && !fusion.restore(memory)
    {
        eprintln!("the remembered fusion does not fit the model: starting afresh");
    }
    let mut input = kind::DETECTIONS.open(&mut rt)?;
    let mut out = kind::STATE.create(&mut rt)?;
    let mut remembered: Option<FusionMemory> = None;
    let m = fusion.model().objects.len();
    rt.run(Duration::from_millis(100), |rt| {
        while let Some(sample) = input.receive_checked(rt, |d| d.validate_classes(m))? {
            let stamp = sample.stamp();
            fusion.update(sample.header().frame, sample.payload().as_slice());
            out.publish(rt, &stamp, |state| {
                fusion.state(state);
                Ok(())
            })?;
            // (written only when it changed: most frames add nothing new)
            let memory = fusion.memory();
            if remembered.as_ref() != Some(&memory) {
                rt.remember(&memory)?;
                remembered = Some(memory);
            }
            if let serde_json::Value::Object(summary) = fusion.summary() {
                for (key, value) in summary {
                    rt.set_summary(&key, value);
                }
            }
        }
        Ok(Flow::Continue)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarex_core::generate::scenes::SceneSampler;
    use sarex_core::generate::vocabulary::Vocabulary;

    fn model() -> SemanticModel {
        let v = Vocabulary::household();
        let scenes = SceneSampler::default().sample(&v, 2000, 3);
        SemanticModel::learn(&scenes, Some(&v.class_names()), Some(&v.concept_names()))
            .unwrap()
            .0
    }

    fn detection(model: &SemanticModel, name: &str, confidence: f32) -> Detection {
        Detection {
            class_id: model.class_id(name).unwrap() as u16,
            confidence,
            ..Detection::default()
        }
    }

    /// A fusion restored from another's memory gives the same states from then on (same
    /// targets, same found frames); a memory of another model's size is refused.
    #[test]
    fn a_restored_fusion_goes_on_as_the_one_it_remembers() {
        let m = model();
        let mut original = Fusion::new(m.clone(), 0.5, 2).unwrap();
        let mut state = zeroed_state();
        let seen = ["plate", "cup", "fork", "sofa"].map(|name| detection(&m, name, 0.8));
        for (frame, d) in seen.iter().enumerate() {
            original.update(frame as u64, std::slice::from_ref(d));
            original.state(&mut state);
        }
        let memory: FusionMemory =
            serde_json::from_str(&serde_json::to_string(&original.memory()).unwrap()).unwrap();
        let mut restarted = Fusion::new(m.clone(), 0.5, 2).unwrap();
        assert!(restarted.restore(memory.clone()));
        let (mut a, mut b) = (zeroed_state(), zeroed_state());
        for (frame, name) in [(4, "knife"), (5, "pan")] {
            let d = [detection(&m, name, 0.9)];
            original.update(frame, &d);
            restarted.update(frame, &d);
            original.state(&mut a);
            restarted.state(&mut b);
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "frame {frame}");
        }
        assert_eq!(original.summary(), restarted.summary());
        let mut short = memory;
        short.confidence.pop();
        let mut other = Fusion::new(m, 0.5, 2).unwrap();
        assert!(!other.restore(short));
    }

    #[test]
    fn fusion_keeps_the_best_confidence_and_finds_targets() {
        let m = model();
        let plate = detection(&m, "plate", 0.9);
        let mut fusion = Fusion::new(m.clone(), 0.5, 2).unwrap();
        let mut state = zeroed_state();
        // One class seen is not enough to fix the targets.
        fusion.update(0, &[plate]);
        fusion.state(&mut state);
        assert_eq!(state.targets_len, 0);
        fusion.update(0, &[detection(&m, "table", 0.8)]);
        fusion.state(&mut state);
        assert_eq!(state.targets_len, 2);
        let targets: Vec<usize> = state.target_ids().iter().map(|&t| usize::from(t)).collect();
        // The state's order matches the model's own query of the same x.
        let mut x = vec![0.0; m.objects.len()];
        x[m.class_id("plate").unwrap()] = 0.9;
        x[m.class_id("table").unwrap()] = 0.8;
        let q = m.affordance.query(&x, 0.5).unwrap();
        assert_eq!(targets, q.search_order[..2].to_vec());
        assert!(!fusion.all_found());
        // A weaker plate does not lower x; the targets seen at tau are found.
        fusion.update(1, &[detection(&m, "plate", 0.2)]);
        fusion.state(&mut state);
        assert!((state.confidence[m.class_id("plate").unwrap()] - 0.9).abs() < 1e-6);
        let found: Vec<Detection> = targets
            .iter()
            .map(|&t| Detection {
                class_id: t as u16,
                confidence: 0.7,
                ..Detection::default()
            })
            .collect();
        fusion.update(5, &found[..1]);
        fusion.state(&mut state);
        assert_eq!(state.found_frame[0], 5);
        assert_eq!(state.found_frame[1], u64::MAX);
        fusion.update(9, &found[1..]);
        assert!(fusion.all_found());
        assert_eq!(fusion.summary()["targets_found"][1]["frame"], 9);
    }

    /// A zeroed state built without the shared-memory loan (test only).
    fn zeroed_state() -> SemanticState {
        SemanticState {
            num_classes: 0,
            num_concepts: 0,
            order_len: 0,
            targets_len: 0,
            concept_p: [0.0; MAX_CONCEPTS],
            confidence: [0.0; MAX_CLASSES],
            position_m: [[0.0; 3]; MAX_CLASSES],
            neediness: [0.0; MAX_CLASSES],
            search_order: [0; MAX_CLASSES],
            targets: [0; MAX_TARGETS],
            found_frame: [u64::MAX; MAX_TARGETS],
        }
    }
}
