//! The offline JSON files sarex reads that are not pipeline files, as their loaders read
//! them: the learned semantic model (`SemanticModel::from_json_str`, `model.json`), the
//! detection model (`DetectorModel::from_json`), the policy's weights (`Weights::from_json`),
//! a stage's configuration (`StageLaunch`, `<run-dir>/config/<stage>.json`) and the restart
//! memories (`<stage>.resume.json`: the sensor's `Checkpoint`, the semantic stage's
//! `FusionMemory`). Inputs are the bundled files (and the ones the launcher writes) mutated
//! by lines, values and bytes.
//!
//! - no loader panics;
//! - what a loader accepts is within the limits it states: at most
//!   `MAX_LEARNED_CLASSES`/`MAX_LEARNED_CONCEPTS`, finite weights, a detection model that
//!   validates, a configuration whose parameters pass its kind's limits before the stage
//!   runs, a memory the stage takes up only when it fits, and which then does not make the
//!   stage panic.
//!
//! (The summaries `<stage>.summary.json` are read by the launcher as free JSON values, and
//! the command line's own inputs — solve, reward, demonstrations, scenes — by `src/`, which
//! no library exposes; they are not driven here.)

use std::path::Path;
use std::sync::LazyLock;

use proptest::prelude::*;
use sarex_core::search::detector::DetectorModel;
use sarex_core::semantics::{MAX_LEARNED_CLASSES, MAX_LEARNED_CONCEPTS, SemanticModel};
use sarex_fuzz::{apply_bytes, apply_lines, byte_edit, line_edit};
use sarex_ipc_types::{DepthFrame, SegmentationFrame, Validate, boxed_default};
use sarex_pipeline::resolve::{RunPlace, stage_launch};
use sarex_stage_runtime::process::StageLaunch;

fn read(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../pipelines")
        .join(name);
    std::fs::read_to_string(path).unwrap()
}

/// Keys of the JSON files, for inserted lines.
const KEYS: &[&str] = &[
    "\"objects\"",
    "\"concepts\"",
    "\"affordance\"",
    "\"spatial\"",
    "\"edges_m\"",
    "\"default\"",
    "\"floor\"",
    "\"surface\"",
    "\"classes\"",
    "\"names\"",
    "\"weights\"",
    "\"frame\"",
    "\"pose\"",
    "\"x_m\"",
    "\"confidence\"",
    "\"targets\"",
    "\"found_frame\"",
];

const LINES: &[&str] = &[
    "{",
    "}",
    "[",
    "],",
    "null,",
    "\"x\": [],",
    "\"names\": [\"value_0\"],",
];

/// The text of a JSON file mutated by lines and bytes (lossily UTF-8, as the loaders take
/// `&str`: a file that is not UTF-8 is an I/O error before them).
fn mutated(text: &str) -> impl Strategy<Value = String> + use<> {
    let text = text.to_owned();
    (
        proptest::collection::vec(line_edit(KEYS, LINES), 0..4),
        proptest::collection::vec(byte_edit(8), 0..3),
    )
        .prop_map(move |(lines, bytes)| {
            let mut edited = apply_lines(&text, &lines).into_bytes();
            apply_bytes(&mut edited, &bytes);
            String::from_utf8_lossy(&edited).into_owned()
        })
}

/// The launch file of each stage of the default pipeline, as the launcher writes it.
static LAUNCHES: LazyLock<Vec<String>> = LazyLock::new(|| {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../pipelines/default.toml");
    let pipeline = sarex_pipeline::load(file).unwrap();
    let run = RunPlace {
        prefix: "sxf_".into(),
        run_dir: std::env::temp_dir().join("sarex-fuzz-unused"),
        seed: 3,
        max_steps: 10,
    };
    let launches = pipeline.stages.iter().map(|s| stage_launch(&pipeline, s, &run));
    launches
        .map(|l| serde_json::to_string_pretty(&l).unwrap())
        .collect()
});

fn sensor_params() -> sarex_sensor_bridge::bridge::Params {
    sarex_sensor_bridge::bridge::Params {
        world_width: 24,
        world_height: 24,
        image_width: 32,
        image_height: 24,
        ..Default::default()
    }
}

proptest! {
    #![proptest_config(sarex_fuzz::config(500))]

    #[test]
    fn a_semantic_model_is_refused_or_within_its_limits(text in mutated(&read("models/household.json"))) {
        if let Ok(model) = SemanticModel::from_json_str(&text) {
            prop_assert!(!model.objects.is_empty() && model.objects.len() <= MAX_LEARNED_CLASSES);
            prop_assert!(model.concepts.len() <= MAX_LEARNED_CONCEPTS);
        }
    }

    #[test]
    fn a_detection_model_is_refused_or_validates(text in mutated(&read("models/detector.json"))) {
        if let Ok(model) = DetectorModel::from_json(&text) {
            prop_assert!(model.validate().is_ok());
            prop_assert!(model.far_m().is_finite() && model.far_m() > 0.0);
        }
    }

    #[test]
    fn weights_are_refused_or_finite(
        file in proptest::sample::select(&[
            "models/weights-lfd.json", "models/weights-maxent.json", "models/weights-projection.json",
            "models/weights-maxent-static.json", "models/weights-projection-static.json",
        ][..]),
        edits in proptest::collection::vec(line_edit(KEYS, LINES), 0..4),
        bytes in proptest::collection::vec(byte_edit(8), 0..3),
    ) {
        let mut edited = apply_lines(&read(file), &edits).into_bytes();
        apply_bytes(&mut edited, &bytes);
        if let Ok(w) = sarex_policy_stage::Weights::from_json(&String::from_utf8_lossy(&edited)) {
            let all = w.values.iter().chain(&w.clearances).chain(w.explore.as_ref());
            for v in all {
                prop_assert!(v.is_finite());
            }
            let _ = w.for_basis(4, 1, 3);
        }
    }

    /// A stage's configuration file, mutated: read as the stage reads it, then its
    /// parameters checked against its kind's limits before anything runs — and when they
    /// pass, the stage's `Params` read them.
    #[test]
    fn a_stage_configuration_is_refused_or_within_its_kind_s_limits(
        which in any::<proptest::sample::Index>(),
        edits in proptest::collection::vec(line_edit(KEYS, LINES), 0..4),
        bytes in proptest::collection::vec(byte_edit(8), 0..2),
    ) {
        let text = &LAUNCHES[which.index(LAUNCHES.len())];
        let mut edited = apply_lines(text, &edits).into_bytes();
        apply_bytes(&mut edited, &bytes);
        let Ok(launch) = serde_json::from_slice::<StageLaunch>(&edited) else { return Ok(()) };
        let Some(kind) = sarex_pipeline::kinds::kind(&launch.kind) else { return Ok(()) };
        if kind.check_values(&launch.config.name, &launch.config.params).is_ok() {
            let c = &launch.config;
            let read = match kind.name {
                "sensor-bridge" => c.params::<sarex_sensor_bridge::bridge::Params>().map(drop),
                "segmentation-adapter" => c.params::<sarex_seg_adapter::Params>().map(drop),
                "semantic" => c.params::<sarex_semantic_stage::Params>().map(drop),
                "valuemap" => c.params::<sarex_valuemap_stage::Params>().map(drop),
                _ => c.params::<sarex_policy_stage::Params>().map(drop),
            };
            prop_assert!(read.is_ok(), "within the limits, not read by the stage: {read:?}");
        }
    }

    /// The semantic stage's restart memory, mutated: taken up only when it fits the model,
    /// and then the fusion goes on without a panic.
    #[test]
    fn a_fusion_memory_is_refused_or_fits(
        frame in 0u64..5,
        edits in proptest::collection::vec(line_edit(KEYS, LINES), 0..4),
        bytes in proptest::collection::vec(byte_edit(8), 0..2),
    ) {
        let model = SemanticModel::from_json_str(&read("models/household.json")).unwrap();
        let m = model.objects.len();
        let mut fusion = sarex_semantic_stage::Fusion::new(model, 0.5, 2).unwrap();
        let mut state = boxed_default::<sarex_ipc_types::SemanticState>();
        fusion.update(0, &[]);
        fusion.state(&mut state);
        let text = serde_json::to_string_pretty(&fusion.memory()).unwrap();
        let mut edited = apply_lines(&text, &edits).into_bytes();
        apply_bytes(&mut edited, &bytes);
        let Ok(memory) = serde_json::from_slice::<sarex_semantic_stage::FusionMemory>(&edited) else {
            return Ok(());
        };
        if fusion.restore(memory) {
            let memory = fusion.memory();
            prop_assert!(memory.confidence.len() == m && memory.targets.iter().all(|&t| t < m));
            fusion.update(frame, &[]);
            fusion.state(&mut state);
            let _ = fusion.summary();
            prop_assert!(state.validate().is_ok(), "{:?}", state.validate());
        }
    }

    /// The sensor's restart checkpoint, mutated: the simulation takes it up and renders the
    /// next frame, or refuses it; a panic is a bug.
    #[test]
    fn a_sensor_checkpoint_is_taken_up_without_a_panic(
        edits in proptest::collection::vec(line_edit(KEYS, LINES), 0..4),
        bytes in proptest::collection::vec(byte_edit(8), 0..2),
    ) {
        use sarex_sensor_bridge::bridge::{Checkpoint, Simulation};
        let params = sensor_params();
        let mut sim = Simulation::new(&params, 3).unwrap();
        let text = serde_json::to_string_pretty(&sim.checkpoint(7)).unwrap();
        let mut edited = apply_lines(&text, &edits).into_bytes();
        apply_bytes(&mut edited, &bytes);
        let Ok(checkpoint) = serde_json::from_slice::<Checkpoint>(&edited) else { return Ok(()) };
        let _ = sim.restore(&checkpoint);
        let (mut depth, mut seg) = (boxed_default::<DepthFrame>(), boxed_default::<SegmentationFrame>());
        if sim.render(&mut depth, &mut seg).is_ok() {
            let _ = depth.validate();
        }
        sim.apply(sarex_core::mdp::Action::Forward);
        let _ = sim.robot_pose();
    }
}
