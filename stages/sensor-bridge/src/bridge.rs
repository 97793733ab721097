//! The sensor-bridge stage: the pipeline's source. The `sim` source renders depth and
//! segmentation frames of the simulated household from the robot's pose, publishes them with
//! the pose and the occupancy map, and moves the robot when an action arrives.
//!
//! Clocks:
//! - `lockstep`: frame k + 1 is rendered once the action for frame k has arrived, so a
//!   closed-loop episode is deterministic for a given seed and runs as fast as the stages
//!   allow;
//! - `realtime`: frames at a fixed `rate_hz`; the latest action is applied before each frame.
//!   Frame k is due at k / `rate_hz` after frame 0 and published at the first wake-up (an
//!   action's event or the stage's tick of one period) at or after that time. A late frame is
//!   never skipped: the schedule does not move, so after a stall the due frames follow one
//!   per wake-up until the clock has caught up. The summary's `frame_span_s` (frame 0 to the
//!   last frame) and `max_frame_lag_ms` (the most a frame was published after it was due)
//!   show whether the rate was kept. The map goes out [`MAP_LEAD`] before frame 0 (and with
//!   every [`MAP_EVERY`]th frame after it), so that the value map has made its part of the
//!   basis when the frames start.
//!
//! The episode ends (the stage exits 0) when an action says every target was found, or when
//! the step budget is spent. The `replay` source ([`crate::replay`]) plays an MCAP recording.

use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarex_core::generate::vocabulary::Vocabulary;
use sarex_core::generate::world::{World, WorldSpec};
use sarex_core::mdp::Action;
use sarex_ipc_types::{
    ActionCommand, CELL_FREE, CELL_OCCUPIED, DepthFrame, MAX_CLASSES, MAX_MAP_CELLS, MAX_PIXELS,
    OccupancyMap, RobotPose, STATUS_DONE, STATUS_MOVING, SegmentationFrame, TruthFurniture, TruthObject,
    WorldTruth, validate_capacity,
};
use sarex_stage_runtime::{Flow, Output, Runtime, RuntimeError, StageConfig, Stamp, monotonic_ns};
use serde::{Deserialize, Serialize};

use crate::sim::{Camera, CameraSpec, FrameMut, Noise, Pose, SimWorld};

/// Where frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// The closed-loop simulator.
    Sim,
    /// An MCAP recording.
    Replay,
}

/// When frames are produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// Frame k + 1 after the action for frame k.
    Lockstep,
    /// A fixed frame rate; the latest action is applied.
    Realtime,
}

/// The stage's parameters.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Frame source.
    pub source: Source,
    /// Frame clock.
    pub clock: Clock,
    /// Frame rate of the realtime clock (Hz).
    pub rate_hz: f64,
    /// Image width (pixels).
    pub image_width: usize,
    /// Image height (pixels).
    pub image_height: usize,
    /// Horizontal field of view (degrees).
    pub fov_deg: f64,
    /// Depth range (m).
    pub max_range_m: f64,
    /// Proportional depth noise (m per m).
    pub depth_noise_m: f64,
    /// Probability that a labelled pixel gets a wrong class.
    pub label_confusion: f64,
    /// Slip probability of the motion model.
    pub slip: f64,
    /// World width (cells).
    pub world_width: usize,
    /// World height (cells).
    pub world_height: usize,
    /// Cell side (m).
    pub resolution_m: f64,
    /// Probability that the simulated household leaves out each object a room's activity
    /// needs (the ground truth of which are there goes into the summary, `objects_in_world`).
    pub drop_probability: f64,
    /// The recording, for the replay source.
    pub recording: Option<String>,
    /// Replay speed relative to the recording; 0: as fast as possible, lossless (see
    /// [`crate::replay`]).
    pub replay_rate: f64,
    /// Start the recording over at its end.
    pub replay_loop: bool,
    /// Recorded topics to replay (default: all of this stage's outputs).
    pub replay_topics: Vec<String>,
    /// Seconds of the recording to skip.
    pub start_offset_s: f64,
    /// Wait for `sarex play`'s Enter (the pause file) before the first frame.
    pub start_paused: bool,
    /// A ROS 2 bag: the depth image topic (`sensor_msgs/Image`, `16UC1` mm or `32FC1` m).
    pub ros2_depth_topic: String,
    /// A ROS 2 bag: the depth camera's `sensor_msgs/CameraInfo` topic.
    pub ros2_camera_info_topic: String,
    /// A ROS 2 bag: the segmentation image topic (`mono8`/`mono16` class ids).
    pub ros2_segmentation_topic: String,
    /// A ROS 2 bag: the segmentation's `mono8` confidence topic (used when the bag has it).
    pub ros2_confidence_topic: String,
    /// A ROS 2 bag: a `geometry_msgs/PoseStamped` topic for the robot pose; empty: `/tf`.
    pub ros2_pose_topic: String,
    /// A ROS 2 bag: the TF topic of the robot pose.
    pub ros2_tf_topic: String,
    /// A ROS 2 bag: the fixed frame the robot pose is taken in.
    pub ros2_map_frame: String,
    /// A ROS 2 bag: the robot's frame.
    pub ros2_robot_frame: String,
    /// A ROS 2 bag: the `nav_msgs/OccupancyGrid` topic.
    pub ros2_map_topic: String,
    /// A ROS 2 bag: how far apart the stamps of one frame's images may be (ms).
    pub ros2_stamp_tolerance_ms: f64,
    /// A ROS 2 bag: the segmentation's class id → class name table (JSON: an array of names
    /// by id, or an object of id → name); without it the ids are SAREx's own.
    pub labels: Option<String>,
    /// A ROS 2 bag: the camera's height above the floor (m) when `/tf` does not give it.
    pub camera_height_m: f64,
    /// `sim`: threads rendering a frame's rows (the frame is the same for any number).
    pub render_threads: usize,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            source: Source::Sim,
            clock: Clock::Lockstep,
            rate_hz: 30.0,
            image_width: 320,
            image_height: 240,
            fov_deg: 70.0,
            max_range_m: 6.0,
            depth_noise_m: 0.01,
            label_confusion: 0.02,
            slip: 0.1,
            world_width: 64,
            world_height: 64,
            resolution_m: 0.125,
            drop_probability: DEFAULT_DROP_PROBABILITY,
            recording: None,
            replay_rate: 0.0,
            replay_loop: false,
            replay_topics: Vec::new(),
            start_offset_s: 0.0,
            start_paused: false,
            ros2_depth_topic: "/camera/depth/image_rect_raw".into(),
            ros2_camera_info_topic: "/camera/depth/camera_info".into(),
            ros2_segmentation_topic: "/segmentation/image".into(),
            ros2_confidence_topic: "/segmentation/confidence".into(),
            ros2_pose_topic: String::new(),
            ros2_tf_topic: "/tf".into(),
            ros2_map_frame: "map".into(),
            ros2_robot_frame: "base_link".into(),
            ros2_map_topic: "/map".into(),
            ros2_stamp_tolerance_ms: 20.0,
            labels: None,
            camera_height_m: CAMERA_HEIGHT_M,
            render_threads: 2,
        }
    }
}

/// How long a lockstep sensor waits for a frame's action before it says so (and again after
/// each further period).
pub const WATCHDOG: Duration = Duration::from_secs(5);

/// Height of the camera above the floor (m).
pub const CAMERA_HEIGHT_M: f64 = 1.0;

/// The simulated household's default probability of leaving out a needed object.
pub const DEFAULT_DROP_PROBABILITY: f64 = 0.2;

/// The simulation's state before a frame is rendered ([`Simulation::checkpoint`]): what the
/// stage keeps for a restart, so that a restarted sensor takes up the episode at that frame
/// instead of starting it again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// The frame about to be rendered.
    pub frame: u64,
    /// The robot's pose.
    pub pose: Pose,
    /// Steps taken.
    pub step: u32,
    /// The render noise stream's position (ChaCha word position).
    pub render_word: u128,
    /// The motion noise stream's position.
    pub motion_word: u128,
}

/// The simulated robot and its sensor: world, camera, pose, noise streams.
pub struct Simulation {
    world: SimWorld,
    camera: Camera,
    noise: Noise,
    motion: sarex_core::mdp::GridMdp,
    pose: Pose,
    step: u32,
    render_rng: ChaCha8Rng,
    motion_rng: ChaCha8Rng,
    /// The vocabulary's class names, by class id.
    class_names: Vec<String>,
    /// The threads rendering the rows ([`Simulation::with_render_threads`]); without, the
    /// thread that calls [`Simulation::render`].
    render_pool: Option<rayon::ThreadPool>,
}

impl Simulation {
    /// A simulation of the household world for `seed`.
    pub fn new(params: &Params, seed: u64) -> Result<Simulation, String> {
        validate_capacity(
            "image pixels",
            params.image_width * params.image_height,
            MAX_PIXELS,
        )
        .map_err(|e| e.to_string())?;
        validate_capacity(
            "map cells",
            params.world_width * params.world_height,
            MAX_MAP_CELLS,
        )
        .map_err(|e| e.to_string())?;
        // Every room holds its activity's objects, each left out with `drop_probability`, so
        // a target the semantic stage infers from a room is there or known to be absent;
        // furniture is labelled with its class.
        let vocabulary = Vocabulary::household();
        validate_capacity("classes", vocabulary.classes.len(), MAX_CLASSES).map_err(|e| e.to_string())?;
        let spec = WorldSpec::complete(
            params.world_width,
            params.world_height,
            params.resolution_m,
            params.drop_probability,
        );
        let world = World::generate(&vocabulary, &spec, seed).map_err(|e| e.to_string())?;
        let world = SimWorld::new(&world, &vocabulary)
            .map_err(|e| e.to_string())?
            .with_furniture_labels(true);
        let camera = Camera::new(CameraSpec {
            width: params.image_width,
            height: params.image_height,
            fov_deg: params.fov_deg,
            max_range_m: params.max_range_m,
            camera_height_m: CAMERA_HEIGHT_M,
        })
        .map_err(|e| e.to_string())?;
        let motion = world.motion_model(params.slip).map_err(|e| e.to_string())?;
        let pose = world.start_pose(seed);
        Ok(Simulation {
            world,
            camera,
            noise: Noise {
                depth_std_m: params.depth_noise_m,
                label_confusion: params.label_confusion,
                confidence_mean: 0.85,
                confidence_jitter: 0.1,
            },
            motion,
            pose,
            step: 0,
            render_rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5e45),
            motion_rng: ChaCha8Rng::seed_from_u64(seed ^ 0x0707),
            class_names: vocabulary.class_names(),
            render_pool: None,
        })
    }

    /// Renders on a pool of `threads` threads of its own, or on the calling thread for 0 or 1;
    /// frames do not depend on the number.
    pub fn with_render_threads(mut self, threads: usize) -> Result<Simulation, String> {
        if threads <= 1 {
            self.render_pool = None;
            return Ok(self);
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("render-{i}"))
            .build()
            .map_err(|e| format!("render threads: {e}"))?;
        self.render_pool = Some(pool);
        Ok(self)
    }

    /// The robot's pose payload.
    pub fn robot_pose(&self) -> RobotPose {
        self.world.robot_pose(&self.pose, CAMERA_HEIGHT_M, self.step)
    }

    /// Renders the current view into the frame payloads.
    pub fn render(
        &mut self,
        depth: &mut DepthFrame,
        segmentation: &mut SegmentationFrame,
    ) -> Result<(), String> {
        let intrinsics = self.camera.intrinsics();
        depth.intrinsics = intrinsics;
        depth.pose = self.robot_pose();
        segmentation.width = intrinsics.width;
        segmentation.height = intrinsics.height;
        segmentation.num_classes = self.world.num_classes() as u32;
        let out = FrameMut {
            depth_mm: &mut depth.depth_mm,
            class_id: &mut segmentation.class_id,
            confidence: &mut segmentation.confidence,
        };
        let seed: u64 = self.render_rng.random();
        (self.world)
            .render(
                &self.pose,
                &mut self.camera,
                &self.noise,
                seed,
                out,
                self.render_pool.as_ref(),
            )
            .map_err(|e| e.to_string())
    }

    /// Writes the occupancy map.
    pub fn map(&self, map: &mut OccupancyMap) {
        map.width = self.world.width() as u32;
        map.height = self.world.height() as u32;
        map.resolution_m = self.world.resolution_m() as f32;
        map.origin_x_m = 0.0;
        map.origin_y_m = 0.0;
        for (cell, &occupied) in map.cells.iter_mut().zip(self.world.occupancy()) {
            *cell = if occupied { CELL_OCCUPIED } else { CELL_FREE };
        }
    }

    /// Writes the world's ground truth: every object (class, centre), every piece of furniture
    /// (class, footprint, height) and the class names. Objects beyond the payload's capacity
    /// are left out and counted ([`WorldTruth`]).
    pub fn truth(&self, truth: &mut WorldTruth) {
        let objects: Vec<TruthObject> = self
            .world
            .objects()
            .iter()
            .map(|o| TruthObject {
                class_id: o.class,
                _reserved: 0,
                position_m: o.position.map(|p| p as f32),
            })
            .collect();
        truth.set_objects(&objects);
        let res = self.world.resolution_m();
        let (w, h) = (self.world.width(), self.world.height());
        let furniture: Vec<TruthFurniture> = self
            .world
            .furniture()
            .iter()
            .map(|f| {
                let [c0, r0, c1, r1] = f.cells;
                TruthFurniture {
                    class_id: f.class as u16,
                    _reserved: 0,
                    height_m: f.height_m as f32,
                    min_m: [(c0 as f64 * res) as f32, (r0 as f64 * res) as f32],
                    max_m: [(c1.min(w) as f64 * res) as f32, (r1.min(h) as f64 * res) as f32],
                }
            })
            .collect();
        truth.set_furniture(&furniture);
        // (at most MAX_CLASSES names: checked in `new`)
        let _ = truth.set_class_names(&self.class_names);
    }

    /// Applies one action (with the motion model's slip).
    pub fn apply(&mut self, action: Action) {
        let u: f64 = self.motion_rng.random();
        self.pose = self.world.step_with(&self.motion, &self.pose, action, u);
        // (a restored checkpoint may say any count: it stops at the largest, never wraps)
        self.step = self.step.saturating_add(1);
    }

    /// Steps taken.
    pub fn steps(&self) -> u32 {
        self.step
    }

    /// What a restarted sensor needs to render `frame` again exactly as this one would now,
    /// and to go on from there: the pose, the steps and both noise streams' positions.
    pub fn checkpoint(&self, frame: u64) -> Checkpoint {
        Checkpoint {
            frame,
            pose: self.pose,
            step: self.step,
            render_word: self.render_rng.get_word_pos(),
            motion_word: self.motion_rng.get_word_pos(),
        }
    }

    /// Takes up the episode at `checkpoint` (of a simulation made with the same parameters
    /// and seed); returns the frame to render next.
    pub fn restore(&mut self, checkpoint: &Checkpoint) -> u64 {
        self.pose = checkpoint.pose;
        self.step = checkpoint.step;
        self.render_rng.set_word_pos(checkpoint.render_word);
        self.motion_rng.set_word_pos(checkpoint.motion_word);
        checkpoint.frame
    }

    /// The simulated world (ground truth, for summaries and tests).
    pub fn world(&self) -> &SimWorld {
        &self.world
    }
}

/// Frames between two occupancy-map samples.
pub const MAP_EVERY: u64 = 30;

/// How long ahead of its first frame a realtime sensor sends the map: time for the value map
/// to make the map's part of the basis (distance transform, clearances, visible sets; about
/// 20 ms at 512² on a 2-vCPU guest) before the frames start.
pub const MAP_LEAD: Duration = Duration::from_millis(50);

struct Outputs {
    depth: Output<DepthFrame>,
    segmentation: Output<SegmentationFrame>,
    pose: Output<RobotPose>,
    map: Output<OccupancyMap>,
    truth: Output<WorldTruth>,
    /// The frame the map was last sent with.
    map_frame: Option<u64>,
}

impl Outputs {
    fn publish_frame(
        &mut self,
        rt: &mut Runtime,
        sim: &mut Simulation,
        frame: u64,
    ) -> Result<(), RuntimeError> {
        let stamp = Stamp::origin(frame, monotonic_ns());
        // Depth and segmentation come from one render into both loaned samples, and go
        // first: they start the pipeline's critical path. (The render writes every pixel of
        // the image, so the loans need not be zeroed.)
        let mut depth = self.depth.loan_recycled()?;
        let mut segmentation = self.segmentation.loan_recycled()?;
        sim.render(depth.payload_mut(), segmentation.payload_mut())
            .map_err(RuntimeError::Stage)?;
        self.segmentation.send(rt, &stamp, segmentation)?;
        self.depth.send(rt, &stamp, depth)?;
        let pose = sim.robot_pose();
        self.pose.publish(rt, &stamp, |p| {
            *p = pose;
            Ok(())
        })?;
        // The map is static in the simulator: send it with the first frame and then every
        // MAP_EVERY frames (late subscribers get the last one as history).
        if frame.is_multiple_of(MAP_EVERY) && self.map_frame != Some(frame) {
            self.publish_map(rt, sim, &stamp)?;
        }
        Ok(())
    }

    /// The map, and the world's truth with it, for recordings and tools (no stage reads it),
    /// as of the frame of `stamp`.
    fn publish_map(&mut self, rt: &mut Runtime, sim: &Simulation, stamp: &Stamp) -> Result<(), RuntimeError> {
        self.map_frame = Some(stamp.header.frame);
        let mut map = self.map.loan_recycled()?; // (every cell is written)
        sim.map(map.payload_mut());
        self.map.send(rt, stamp, map)?;
        self.truth.publish(rt, stamp, |t| {
            sim.truth(t);
            Ok(())
        })
    }
}

/// Runs the stage.
pub fn run(config: StageConfig) -> Result<(), RuntimeError> {
    let params: Params = config.params()?;
    if params.source == Source::Replay {
        return crate::replay::run(config, &params);
    }
    let mut sim = Simulation::new(&params, config.seed)
        .and_then(|sim| sim.with_render_threads(params.render_threads))
        .map_err(RuntimeError::Stage)?;
    let max_steps = config.max_steps;
    let mut rt = Runtime::new(config)?;
    let mut action_in = crate::kind::ACTION.open_optional(&mut rt)?;
    if params.clock == Clock::Lockstep && action_in.is_none() {
        return Err(RuntimeError::Stage(
            "the lockstep clock renders each frame after the action for the one before: connect the `action` input, or use clock = \"realtime\"".into(),
        ));
    }
    let mut outputs = Outputs {
        depth: crate::kind::DEPTH.create(&mut rt)?,
        segmentation: crate::kind::SEGMENTATION.create(&mut rt)?,
        pose: crate::kind::POSE.create(&mut rt)?,
        map: crate::kind::MAP.create(&mut rt)?,
        truth: crate::kind::TRUTH.create(&mut rt)?,
        map_frame: None,
    };
    let start = sim.robot_pose();
    // (a restart in the run takes up the episode where the killed process was)
    let mut frame = match rt.recall::<Checkpoint>() {
        Some(checkpoint) => {
            eprintln!(
                "taking up the episode at frame {} (step {})",
                checkpoint.frame, checkpoint.step
            );
            sim.restore(&checkpoint)
        }
        None => 0,
    };
    rt.set_summary("outcome", "interrupted".into());
    let names = sarex_core::generate::vocabulary::Vocabulary::household().class_names();
    let mut present: Vec<&str> = sim
        .world()
        .objects()
        .iter()
        .map(|o| names[usize::from(o.class)].as_str())
        .collect();
    present.sort_unstable();
    present.dedup();
    rt.set_summary("objects_in_world", serde_json::json!(present));
    rt.set_summary(
        "start",
        serde_json::json!({"x_m": start.x_m, "y_m": start.y_m, "cell": start.cell}),
    );
    let period = Duration::from_secs_f64(1.0 / params.rate_hz.max(0.1));
    if params.clock == Clock::Realtime {
        // The map goes out ahead of the first frame, as a map server's is there before the
        // sensors' frames: the value map makes the map's part of the basis meanwhile instead
        // of on the first frame's critical path (at 512² about 20 ms of it).
        outputs.publish_map(&mut rt, &sim, &Stamp::origin(frame, monotonic_ns()))?;
        std::thread::sleep(MAP_LEAD);
    }
    let first_frame = Instant::now();
    // (frame 0 goes now, frame 1 one period later)
    let mut next_frame = first_frame + period;
    let mut max_lag = Duration::ZERO;
    let mut latest_action: Option<ActionCommand> = None;
    rt.remember(&sim.checkpoint(frame))?;
    outputs.publish_frame(&mut rt, &mut sim, frame)?;
    let (mut frame_sent, mut next_warning) = (Instant::now(), WATCHDOG);
    rt.run(period.min(Duration::from_millis(100)), |rt| {
        let mut acted = None;
        if let Some(input) = action_in.as_mut() {
            while let Some(a) = input.receive(rt)? {
                if params.clock == Clock::Realtime || a.header().frame == frame {
                    acted = Some(*a.payload());
                }
            }
        }
        match params.clock {
            Clock::Lockstep => {
                let Some(action) = acted else {
                    // (the watchdog: a stage that drops its inputs, malformed ones for
                    // instance, stalls a lockstep episode; say so instead of waiting mutely)
                    let waited = frame_sent.elapsed();
                    if waited >= next_warning {
                        eprintln!(
                            "no action for frame {frame} after {:.0} s: is a stage dropping its inputs (malformed samples) or stopped?",
                            waited.as_secs_f64()
                        );
                        rt.set_summary("stalled_at_frame", frame.into());
                        next_warning = waited + WATCHDOG;
                    }
                    return Ok(Flow::Continue);
                };
                if action.status == STATUS_DONE {
                    finish(rt, &sim, frame, "every target found or declared absent");
                    return Ok(Flow::Stop);
                }
                if action.status == STATUS_MOVING {
                    sim.apply(Action::from_index(usize::from(action.action)).unwrap_or(Action::Forward));
                }
            }
            Clock::Realtime => {
                if acted.is_some() {
                    latest_action = acted;
                }
                let now = Instant::now();
                if now < next_frame {
                    return Ok(Flow::Continue);
                }
                max_lag = max_lag.max(now - next_frame);
                next_frame += period;
                if let Some(action) = latest_action.take() {
                    if action.status == STATUS_DONE {
                        finish(rt, &sim, frame, "every target found or declared absent");
                        return Ok(Flow::Stop);
                    }
                    if action.status == STATUS_MOVING {
                        sim.apply(Action::from_index(usize::from(action.action)).unwrap_or(Action::Forward));
                    }
                }
            }
        }
        if u64::from(sim.steps()) >= max_steps {
            finish(rt, &sim, frame, "step budget");
            return Ok(Flow::Stop);
        }
        frame += 1;
        if params.clock == Clock::Realtime {
            rt.set_summary("frame_span_s", first_frame.elapsed().as_secs_f64().into());
            rt.set_summary("max_frame_lag_ms", (max_lag.as_secs_f64() * 1e3).into());
        }
        rt.remember(&sim.checkpoint(frame))?;
        outputs.publish_frame(rt, &mut sim, frame)?;
        (frame_sent, next_warning) = (Instant::now(), WATCHDOG);
        finish(rt, &sim, frame, "interrupted");
        Ok(Flow::Continue)
    })
}

/// Records the episode so far in the summary (written when the stage exits).
fn finish(rt: &mut Runtime, sim: &Simulation, frame: u64, outcome: &str) {
    let end = sim.robot_pose();
    rt.set_summary("outcome", outcome.into());
    rt.set_summary("steps", sim.steps().into());
    rt.set_summary("frames", (frame + 1).into());
    rt.set_summary(
        "end",
        serde_json::json!({"x_m": end.x_m, "y_m": end.y_m, "cell": end.cell}),
    );
}

#[cfg(test)]
mod tests {
    use sarex_ipc_types::{MAX_TRUTH_FURNITURE, MAX_TRUTH_OBJECTS, Validate, boxed_default};

    use super::*;

    /// One seed, one episode: the frames (depth, labels, confidences) and the poses are the
    /// same whether one thread renders the rows, two or three.
    #[test]
    fn the_same_seed_gives_the_same_frames_on_one_two_and_three_render_threads() {
        let params = Params {
            depth_noise_m: 0.02,
            label_confusion: 0.1,
            ..Params::default()
        };
        let episode = |sim: Simulation| {
            let mut sim = sim;
            let mut frames = Vec::new();
            for action in [
                Action::Forward,
                Action::Left,
                Action::Forward,
                Action::Right,
                Action::Backward,
            ] {
                let mut depth = boxed_default::<DepthFrame>();
                let mut segmentation = boxed_default::<SegmentationFrame>();
                sim.render(&mut depth, &mut segmentation).unwrap();
                frames.push((
                    depth.depth_mm.to_vec(),
                    segmentation.class_id.to_vec(),
                    segmentation.confidence.to_vec(),
                    sim.robot_pose().cell,
                ));
                sim.apply(action);
            }
            frames
        };
        let one = episode(
            Simulation::new(&params, 7)
                .unwrap()
                .with_render_threads(1)
                .unwrap(),
        );
        let two = episode(
            Simulation::new(&params, 7)
                .unwrap()
                .with_render_threads(2)
                .unwrap(),
        );
        let three = episode(
            Simulation::new(&params, 7)
                .unwrap()
                .with_render_threads(3)
                .unwrap(),
        );
        assert!(one == two && one == three);
        let other_seed = episode(
            Simulation::new(&params, 8)
                .unwrap()
                .with_render_threads(2)
                .unwrap(),
        );
        assert_ne!(one, other_seed);
    }

    /// A simulation restored from another's checkpoint renders the checkpoint's frame as the
    /// other did, and moves as it does after it: a restarted sensor takes up the same episode.
    #[test]
    fn a_restored_simulation_renders_and_moves_as_the_one_it_was_checkpointed_from() {
        let params = Params::default();
        let render = |sim: &mut Simulation| {
            let mut depth = boxed_default::<DepthFrame>();
            let mut segmentation = boxed_default::<SegmentationFrame>();
            sim.render(&mut depth, &mut segmentation).unwrap();
            (
                depth.depth_mm.to_vec(),
                segmentation.class_id.to_vec(),
                sim.robot_pose().cell,
            )
        };
        let mut original = Simulation::new(&params, 5).unwrap();
        for action in [Action::Forward, Action::Left, Action::Forward] {
            render(&mut original);
            original.apply(action);
        }
        let checkpoint = original.checkpoint(3);
        let through_json: Checkpoint =
            serde_json::from_str(&serde_json::to_string(&checkpoint).unwrap()).unwrap();
        let mut restarted = Simulation::new(&params, 5).unwrap();
        let fresh = render(&mut Simulation::new(&params, 5).unwrap());
        assert_eq!(restarted.restore(&through_json), 3);
        let (a, b) = (render(&mut original), render(&mut restarted));
        assert_eq!(a, b, "the same frame 3");
        assert_ne!(a, fresh, "(and not the episode's first frame)");
        for action in [Action::Forward, Action::Right, Action::Forward, Action::Forward] {
            original.apply(action);
            restarted.apply(action);
            assert_eq!(original.robot_pose().cell, restarted.robot_pose().cell);
            assert_eq!(render(&mut original), render(&mut restarted));
        }
        assert_eq!(restarted.steps(), 7);
    }

    /// Found by the JSON fuzz target: a resume file whose `step` is 4294967295 (a hand-edited
    /// or damaged `<stage>.resume.json`) made the next action overflow the step counter, a
    /// panic of the restarted sensor. The count now stops at its largest value.
    #[test]
    fn a_checkpoint_at_the_largest_step_count_takes_the_next_action() {
        let params = Params {
            world_width: 24,
            world_height: 24,
            image_width: 32,
            image_height: 24,
            ..Default::default()
        };
        let mut sim = Simulation::new(&params, 3).unwrap();
        let text = serde_json::to_string(&sim.checkpoint(7)).unwrap();
        let step = format!("\"step\":{}", sim.steps());
        assert!(text.contains(&step), "{text}");
        let text = text.replace(&step, "\"step\":4294967295");
        let checkpoint: Checkpoint = serde_json::from_str(&text).unwrap();
        assert_eq!(sim.restore(&checkpoint), 7);
        sim.apply(Action::Forward);
        assert_eq!(sim.steps(), u32::MAX);
    }

    /// The truth a recording gets names every object of the simulated world by its class, and
    /// the households of the default size fit its capacity with room to spare.
    #[test]
    fn the_truth_holds_every_object_of_the_world_with_its_class_name() {
        let names = Vocabulary::household().class_names();
        let mut truth = boxed_default::<WorldTruth>();
        for seed in 0..40 {
            let sim = Simulation::new(&Params::default(), seed).unwrap();
            sim.truth(&mut truth);
            truth.validate().unwrap();
            let world = sim.world();
            assert!(world.objects().len() <= MAX_TRUTH_OBJECTS / 2, "seed {seed}");
            assert!(world.furniture().len() <= MAX_TRUTH_FURNITURE / 2, "seed {seed}");
            assert_eq!(truth.total_objects as usize, world.objects().len());
            assert_eq!(truth.objects().len(), world.objects().len());
            for (t, o) in truth.objects().iter().zip(world.objects()) {
                assert_eq!(
                    truth.class_name(t.class_id),
                    Some(names[usize::from(o.class)].as_str())
                );
                for k in 0..3 {
                    assert!((f64::from(t.position_m[k]) - o.position[k]).abs() < 1e-5);
                }
            }
            // Every furniture footprint is occupied ground, named by its class.
            let res = world.resolution_m();
            assert_eq!(truth.furniture().len(), world.furniture().len());
            for f in truth.furniture() {
                assert!(truth.class_name(f.class_id).is_some());
                let (c0, r0) = (
                    (f.min_m[0] as f64 / res).round() as usize,
                    (f.min_m[1] as f64 / res).round() as usize,
                );
                let (c1, r1) = (
                    (f.max_m[0] as f64 / res).round() as usize,
                    (f.max_m[1] as f64 / res).round() as usize,
                );
                assert!(c1 > c0 && r1 > r0, "seed {seed}: an empty footprint");
                for row in r0..r1 {
                    for col in c0..c1 {
                        assert!(world.occupancy()[row * world.width() + col], "seed {seed}");
                    }
                }
            }
        }
    }
}
