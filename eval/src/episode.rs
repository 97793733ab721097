//! One seeded episode through the stage libraries, in one process: the sensor bridge's
//! [`Simulation`], the adapter's [`detect`](sarex_seg_adapter::detect), the semantic stage's
//! [`Fusion`], the value map stage's [`ValueMapper`] and the policy stage's [`Policy`], in the
//! order a lockstep pipeline runs them, on the same payload types.
//!
//! Frame k: the sensor renders depth and segmentation at the robot's pose (and the map, at
//! frame 0 and every [`MAP_EVERY`] frames); the adapter turns them into detections; the
//! semantic stage fuses them into the state of frame k; the value map stage looks through
//! depth k, then builds the basis of state k; the policy decides at the pose of frame k; the
//! sensor applies the action, or ends the episode when the action says done or the step
//! budget is spent. That is the order of the stage processes under the `lockstep` clock, so
//! an episode here takes the same actions as `sarex run --seed S` (a test checks it).

use std::path::{Path, PathBuf};
use std::time::Duration;

use sarex_core::mdp::Action;
use sarex_core::search::metrics;
use sarex_core::search::visibility::{self, GridGeometry};
use sarex_core::semantics::SemanticModel;
use sarex_ipc_types::{
    DepthFrame, MAX_TARGETS, OccupancyMap, STATUS_DONE, STATUS_MOVING, SegmentationFrame, SemanticState,
    boxed_default,
};
use sarex_policy_stage::{Method, Policy, Truth, Weights};
use sarex_semantic_stage::Fusion;
use sarex_sensor_bridge::bridge::{MAP_EVERY, Simulation};
use sarex_stage_runtime::StageConfig;
use sarex_valuemap_stage::ValueMapper;
use serde::Serialize;

/// Why an episode could not be set up or run.
#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    /// The pipeline file could not be read or is invalid.
    #[error("{0}")]
    Pipeline(String),
    /// The pipeline has no stage of a kind the episode needs.
    #[error("{path}: no stage of kind `{kind}`")]
    MissingStage {
        /// The pipeline file.
        path: PathBuf,
        /// The kind.
        kind: &'static str,
    },
    /// A stage's parameters or files are invalid, or a stage failed.
    #[error("{stage}: {message}")]
    Stage {
        /// The stage's kind.
        stage: &'static str,
        /// What went wrong.
        message: String,
    },
}

fn stage_error(stage: &'static str) -> impl Fn(String) -> EpisodeError {
    move |message| EpisodeError::Stage { stage, message }
}

/// Every stage's parameters, read from a pipeline file: what one episode needs.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The sensor bridge's.
    pub sensor: sarex_sensor_bridge::bridge::Params,
    /// The adapter's.
    pub adapter: sarex_seg_adapter::Params,
    /// The semantic stage's.
    pub semantic: sarex_semantic_stage::Params,
    /// The value map stage's.
    pub valuemap: sarex_valuemap_stage::Params,
    /// The policy stage's.
    pub policy: sarex_policy_stage::Params,
    /// The semantic model (the semantic stage's file).
    pub model: SemanticModel,
    /// The value map stage's model, when it names another file.
    pub valuemap_model: SemanticModel,
    /// The value map stage's detection model.
    pub detector: sarex_core::search::detector::DetectorModel,
    /// The policy's weights, when its method needs them.
    pub weights: Option<Weights>,
    /// The pipeline file's directory: relative paths resolve against it.
    pub base_dir: PathBuf,
}

/// A stage's configuration as its process would get it (params as validated by the file).
fn stage_config(
    pipeline: &sarex_pipeline::Pipeline,
    kind: &'static str,
) -> Result<StageConfig, EpisodeError> {
    let stage =
        pipeline
            .stages
            .iter()
            .find(|s| s.kind == kind)
            .ok_or_else(|| EpisodeError::MissingStage {
                path: pipeline.path.clone(),
                kind,
            })?;
    let mut config = StageConfig::new(&stage.name, stage.index as u32, "", PathBuf::new());
    config.params = stage.params.clone();
    config.base_dir = pipeline.dir().to_path_buf();
    config.seed = pipeline.seed;
    config.max_steps = pipeline.max_steps;
    Ok(config)
}

impl Setup {
    /// Reads every stage's parameters from the pipeline file at `path`, with `overrides`
    /// (`stage_kind.key` = TOML value) applied over the file's. The file must hold one stage
    /// of each kind of the closed loop.
    pub fn from_pipeline(
        path: &Path,
        overrides: &[(&str, &str, toml::Value)],
    ) -> Result<Setup, EpisodeError> {
        let pipeline = sarex_pipeline::load(path).map_err(|d| EpisodeError::Pipeline(d.render(false)))?;
        let mut configs = Vec::new();
        for kind in [
            "sensor-bridge",
            "segmentation-adapter",
            "semantic",
            "valuemap",
            "policy",
        ] {
            let mut config = stage_config(&pipeline, kind)?;
            for (k, key, value) in overrides {
                if *k == kind {
                    config.params.insert((*key).to_owned(), value.clone());
                }
            }
            configs.push(config);
        }
        let params = |i: usize, stage: &'static str| {
            let c: &StageConfig = &configs[i];
            move |e: sarex_stage_runtime::ConfigError| EpisodeError::Stage {
                stage,
                message: format!("{e} (stage `{}`)", c.name),
            }
        };
        let sensor = configs[0].params().map_err(params(0, "sensor-bridge"))?;
        let adapter = configs[1].params().map_err(params(1, "segmentation-adapter"))?;
        let semantic: sarex_semantic_stage::Params = configs[2].params().map_err(params(2, "semantic"))?;
        let valuemap: sarex_valuemap_stage::Params = configs[3].params().map_err(params(3, "valuemap"))?;
        let policy: sarex_policy_stage::Params = configs[4].params().map_err(params(4, "policy"))?;
        let load = |config: &StageConfig, file: &str, stage: &'static str| {
            sarex_semantic_stage::load_model(&config.resolve(file))
                .map_err(|e| stage_error(stage)(e.to_string()))
        };
        let model = load(&configs[2], &semantic.model, "semantic")?;
        let valuemap_model = load(&configs[3], &valuemap.model, "valuemap")?;
        let detector = sarex_valuemap_stage::load_detector(&configs[3], &valuemap)
            .map_err(|e| stage_error("valuemap")(e.to_string()))?;
        let weights = match &policy.weights {
            Some(file) if policy.method.needs_weights() => {
                let file = configs[4].resolve(file);
                let text = std::fs::read_to_string(&file)
                    .map_err(|e| stage_error("policy")(format!("{}: {e}", file.display())))?;
                Some(
                    Weights::from_json(&text)
                        .map_err(|e| stage_error("policy")(format!("{}: {e}", file.display())))?,
                )
            }
            _ => None,
        };
        Ok(Setup {
            sensor,
            adapter,
            semantic,
            valuemap,
            policy,
            model,
            valuemap_model,
            detector,
            weights,
            base_dir: pipeline.dir().to_path_buf(),
        })
    }
}

/// What became of one search target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Detected with confidence ≥ tau.
    Found,
    /// Declared absent, and not in the world.
    Absent,
    /// Declared absent, but in the world.
    FalseAbsent,
    /// Neither found nor declared absent when the episode ended.
    Missed,
}

/// One search target of an episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetResult {
    /// Class name.
    pub class: String,
    /// Whether the world holds an object of the class.
    pub in_world: bool,
    /// What became of it.
    pub outcome: Outcome,
    /// Frame of the finding or the declaration.
    pub frame: Option<u64>,
}

/// One episode's record.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Episode {
    /// The seed (world, start pose, noise).
    pub seed: u64,
    /// Steps taken (actions applied).
    pub steps: u32,
    /// Why it ended: `done` (every target found or declared absent) or `step budget`.
    pub ended: &'static str,
    /// Per frame, the action index the policy sent and its status (`STATUS_*`).
    pub actions: Vec<(u8, u8)>,
    /// The robot's cell at every frame.
    pub path: Vec<usize>,
    /// The classes the world holds, sorted.
    pub objects_in_world: Vec<String>,
    /// The targets, in the semantic stage's order.
    pub targets: Vec<TargetResult>,
    /// The three most probable concepts at the end, with y.
    pub concepts: Vec<(String, f64)>,
    /// Success: targets were chosen, every present one found and every absent one declared.
    pub success: bool,
    /// Length (m) of the path taken: cell changes times the cell side.
    pub taken_m: f64,
    /// Length (m) of the shortest tour from the start to a viewpoint of each present target.
    pub shortest_m: f64,
}

/// What the plot of an episode draws, recorded along the way.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Map width (cells).
    pub width: usize,
    /// Map height (cells).
    pub height: usize,
    /// Cell side (m).
    pub resolution_m: f64,
    /// Occupancy, row-major.
    pub occupied: Vec<bool>,
    /// Every object of the world: class name, planar position (m).
    pub objects: Vec<(String, [f64; 2])>,
    /// The world's furniture: class name, footprint `[x0, y0, x1, y1]` (m).
    pub furniture: Vec<(String, [f64; 4])>,
    /// Where each found target was detected: class name, planar position (m) of the semantic
    /// stage's most confident detection of it.
    pub detected: Vec<(String, [f64; 2])>,
    /// Cells looked at, at the end.
    pub looked: Vec<bool>,
    /// Each open target's normalised belief at the end (class name, one value per cell).
    pub beliefs: Vec<(String, Vec<f64>)>,
}

/// Runs one episode of `setup` for `seed` with at most `max_steps` steps; with `trace`, also
/// what a plot of it needs.
pub fn run(
    setup: &Setup,
    seed: u64,
    max_steps: u64,
    trace: bool,
) -> Result<(Episode, Option<Trace>), EpisodeError> {
    run_observed(setup, seed, max_steps, trace, &mut |_: &Step<'_>| {})
}

/// One step of an episode as an observer sees it: the basis the policy decided on, the cell
/// it decided at, the action applied and the cell the robot reached.
#[derive(Debug)]
pub struct Step<'a> {
    /// The frame.
    pub frame: u64,
    /// The basis of the frame.
    pub basis: &'a sarex_ipc_types::BasisMaps,
    /// The robot's cell when deciding.
    pub from: usize,
    /// The action applied.
    pub action: Action,
    /// The robot's cell after it.
    pub to: usize,
}

/// [`run`], calling `observe` after every applied action.
pub fn run_observed(
    setup: &Setup,
    seed: u64,
    max_steps: u64,
    trace: bool,
    observe: &mut dyn FnMut(&Step<'_>),
) -> Result<(Episode, Option<Trace>), EpisodeError> {
    let mut sim = Simulation::new(&setup.sensor, seed).map_err(stage_error("sensor-bridge"))?;
    let mut fusion = Fusion::new(setup.model.clone(), setup.semantic.tau, setup.semantic.targets)
        .map_err(|e| stage_error("semantic")(e.to_string()))?;
    let mut mapper = ValueMapper::new(
        setup.valuemap_model.clone(),
        setup.valuemap.clone(),
        setup.detector.clone(),
    )
    .map_err(|e| stage_error("valuemap")(e.to_string()))?;
    let mut policy =
        Policy::new(&setup.policy, setup.weights.clone(), seed).map_err(stage_error("policy"))?;
    let view = setup.valuemap.view_model();
    let half_fov = (setup.sensor.fov_deg / 2.0).to_radians();
    let world = sim.world().clone();
    let names = sarex_core::generate::vocabulary::Vocabulary::household().class_names();
    let objects: Vec<(usize, [f64; 2])> = world
        .objects()
        .iter()
        .map(|o| (usize::from(o.class), [o.position[0], o.position[1]]))
        .collect();
    // Walls block the camera's view; furniture, lower than the camera, does not.
    let opaque: Vec<bool> = (0..world.width() * world.height())
        .map(|s| world.block_height_m(s) > sarex_sensor_bridge::bridge::CAMERA_HEIGHT_M)
        .collect();
    if setup.policy.method == Method::Oracle {
        policy = policy.with_truth(Truth {
            opaque: opaque.clone(),
            objects: objects.clone(),
            view,
            half_fov_rad: half_fov,
            resolution_m: world.resolution_m(),
        });
    }
    let mut depth = boxed_default::<DepthFrame>();
    let mut segmentation = boxed_default::<SegmentationFrame>();
    let mut map = boxed_default::<OccupancyMap>();
    let mut state = boxed_default::<SemanticState>();
    let mut basis = boxed_default::<sarex_ipc_types::BasisMaps>();
    let start = sim.robot_pose();
    let mut actions = Vec::new();
    let mut path = vec![start.cell as usize];
    let mut frame = 0u64;
    let mut ended = "step budget";
    loop {
        sim.render(&mut depth, &mut segmentation)
            .map_err(stage_error("sensor-bridge"))?;
        if frame.is_multiple_of(MAP_EVERY) {
            sim.map(&mut map);
        }
        let pose = sim.robot_pose();
        let detections = sarex_seg_adapter::detect(&setup.adapter, &depth, &segmentation)
            .map_err(|e| stage_error("segmentation-adapter")(e.to_string()))?;
        fusion.update(frame, &detections);
        fusion.state(&mut state);
        mapper
            .look(&depth, frame, &map)
            .map_err(|e| stage_error("valuemap")(e.to_string()))?;
        mapper
            .basis(frame, &state, &map, &mut basis)
            .map_err(|e| stage_error("valuemap")(e.to_string()))?;
        let (status, decision) = policy.step(&basis, &pose).map_err(stage_error("policy"))?;
        // (a decision cut at a `budget_ms` is solved on after its action, as the stage does
        // while the next frame is made; here to the stopping test)
        policy.refine(Duration::MAX).map_err(stage_error("policy"))?;
        actions.push((decision.action.index() as u8, status));
        if status == STATUS_DONE {
            ended = "done";
            break;
        }
        if status == STATUS_MOVING {
            sim.apply(decision.action);
            let to = sim.robot_pose().cell as usize;
            path.push(to);
            observe(&Step {
                frame,
                basis: &basis,
                from: pose.cell as usize,
                action: decision.action,
                to,
            });
        }
        if u64::from(sim.steps()) >= max_steps {
            break;
        }
        frame += 1;
    }

    // Outcomes.
    let mut in_world: Vec<String> = objects.iter().map(|&(c, _)| names[c].clone()).collect();
    in_world.sort_unstable();
    in_world.dedup();
    let holds = |class: usize| objects.iter().any(|&(c, _)| c == class);
    let oracle_knows = setup.policy.method == Method::Oracle && ended == "done";
    let targets: Vec<TargetResult> = (0..usize::from(state.targets_len).min(MAX_TARGETS))
        .map(|k| {
            let class = usize::from(state.targets[k]);
            let present = holds(class);
            let found = state.found_frame[k];
            let declared = mapper.absent().iter().find(|d| d.class == class);
            let (outcome, at) = if found != u64::MAX {
                (Outcome::Found, Some(found))
            } else if let Some(d) = declared {
                (
                    if present {
                        Outcome::FalseAbsent
                    } else {
                        Outcome::Absent
                    },
                    Some(d.frame),
                )
            } else if oracle_knows && !present {
                // (the oracle ends the episode on its knowledge that the rest are absent)
                (Outcome::Absent, Some(frame))
            } else {
                (Outcome::Missed, None)
            };
            TargetResult {
                class: names[class].clone(),
                in_world: present,
                outcome,
                frame: at,
            }
        })
        .collect();
    let success = !targets.is_empty()
        && targets
            .iter()
            .all(|t| matches!(t.outcome, Outcome::Found | Outcome::Absent));
    let resolution = world.resolution_m();
    let moves = path.windows(2).filter(|p| p[0] != p[1]).count();
    let free: Vec<bool> = world.occupancy().iter().map(|&o| !o).collect();
    let grid = GridGeometry {
        width: world.width(),
        height: world.height(),
        resolution_m: resolution,
        origin_m: [0.0, 0.0],
    };
    let present_viewpoints: Vec<Vec<(usize, u8)>> = targets
        .iter()
        .filter(|t| t.in_world)
        .map(|t| {
            objects
                .iter()
                .filter(|&&(c, _)| names[c] == t.class)
                .flat_map(|&(_, p)| visibility::viewpoints(&grid, &free, &opaque, p, &view, half_fov))
                .collect()
        })
        .collect();
    let start_heading = sarex_policy_stage::heading_of(start.yaw_rad);
    let shortest_cells = metrics::shortest_tour(
        world.width(),
        world.height(),
        &free,
        (start.cell as usize, start_heading),
        &present_viewpoints,
    )
    .map_or(f64::NAN, |t| t.cells as f64);
    let concepts = top_concepts(&fusion);
    let trace = trace.then(|| Trace {
        width: world.width(),
        height: world.height(),
        resolution_m: resolution,
        occupied: world.occupancy().to_vec(),
        objects: objects.iter().map(|&(c, p)| (names[c].clone(), p)).collect(),
        furniture: world
            .furniture()
            .iter()
            .map(|f| {
                let [c0, r0, c1, r1] = f.cells;
                let [c1, r1] = [c1.min(world.width()), r1.min(world.height())];
                let m = |c: usize| c as f64 * resolution;
                (names[f.class].clone(), [m(c0), m(r0), m(c1), m(r1)])
            })
            .collect(),
        detected: (0..usize::from(state.targets_len).min(MAX_TARGETS))
            .filter(|&k| state.found_frame[k] != u64::MAX)
            .map(|k| {
                let class = usize::from(state.targets[k]);
                let [x, y, _] = state.position_m[class];
                (names[class].clone(), [f64::from(x), f64::from(y)])
            })
            .collect(),
        looked: mapper.looks().map_or_else(
            || vec![false; world.width() * world.height()],
            |l| l.looked().to_vec(),
        ),
        beliefs: (0..usize::from(basis.num_values))
            .map(|k| {
                let cells = world.width() * world.height();
                (
                    names[usize::from(basis.targets[k])].clone(),
                    basis.features[k][..cells].iter().map(|&v| f64::from(v)).collect(),
                )
            })
            .collect(),
    });
    Ok((
        Episode {
            seed,
            steps: sim.steps(),
            ended,
            actions,
            path,
            objects_in_world: in_world,
            targets,
            concepts,
            success,
            taken_m: moves as f64 * resolution,
            shortest_m: shortest_cells * resolution,
        },
        trace,
    ))
}

fn top_concepts(fusion: &Fusion) -> Vec<(String, f64)> {
    let summary = fusion.summary();
    summary["concepts"]
        .as_array()
        .map(|list| {
            list.iter()
                .filter_map(|c| Some((c["name"].as_str()?.to_owned(), c["p"].as_f64()?)))
                .collect()
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The oracle of the real pipeline regenerates the world from the seed and its own world
    /// parameters (`baseline-oracle.toml`): it must be the world the sensor simulates.
    #[test]
    fn the_oracle_s_regenerated_world_is_the_simulated_one() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/baseline-oracle.toml");
        let setup = Setup::from_pipeline(&path, &[]).unwrap();
        for seed in [1, 5, 9] {
            let sim = Simulation::new(&setup.sensor, seed).unwrap();
            let view = sarex_core::search::visibility::ViewModel::default();
            let truth = Truth::household(&setup.policy, seed, view, 0.6).unwrap();
            let simulated: Vec<(usize, [f64; 2])> = sim
                .world()
                .objects()
                .iter()
                .map(|o| (usize::from(o.class), [o.position[0], o.position[1]]))
                .collect();
            assert_eq!(truth.objects, simulated, "seed {seed}");
            assert!(truth.opaque.iter().filter(|&&o| o).count() > 0);
        }
    }
}
