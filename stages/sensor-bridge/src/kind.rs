//! The `sensor-bridge` kind's contract: its ports and parameters (read by `sarex check`; the
//! stage opens its ports through these constants). The parameters are [`crate::bridge::Params`].

use sarex_ipc_types::{
    ActionCommand, DepthFrame, MAX_IMAGE_HEIGHT, MAX_IMAGE_WIDTH, MAX_MAP_SIDE, OccupancyMap, RobotPose,
    SegmentationFrame, WorldTruth,
};
use sarex_stage_runtime::kind::{
    CELL_SIDE_M, DEPTH_RANGE_M, FloatRange, InputPort, KindSpec, MIN_WORLD_SIDE, NON_NEGATIVE, OutputPort,
    PROBABILITY, ParamType, float, int, param,
};

/// The kind's name in a pipeline file.
pub const NAME: &str = "sensor-bridge";

/// The action to take (lockstep: the next frame waits for it); without it the robot stands.
pub const ACTION: InputPort<ActionCommand> = InputPort::new("action", false);
/// The depth image.
pub const DEPTH: OutputPort<DepthFrame> = OutputPort::new("depth");
/// The per-pixel class labels.
pub const SEGMENTATION: OutputPort<SegmentationFrame> = OutputPort::new("segmentation");
/// The robot's pose.
pub const POSE: OutputPort<RobotPose> = OutputPort::new("pose");
/// The occupancy map.
pub const MAP: OutputPort<OccupancyMap> = OutputPort::new("map");
/// The simulated world's objects and furniture (recorded, not consumed).
pub const TRUTH: OutputPort<WorldTruth> = OutputPort::new("truth");

/// The most threads `render_threads` may ask for.
pub const MAX_RENDER_THREADS: i64 = 64;

/// Frame rate of the realtime clock: (0, 1000] Hz.
const RATE_HZ: FloatRange = FloatRange {
    min: 0.0,
    min_open: true,
    max: 1000.0,
    max_open: false,
};

/// Field of view: [1, 180) degrees.
const FOV_DEG: FloatRange = FloatRange {
    min: 1.0,
    min_open: false,
    max: 180.0,
    max_open: true,
};

/// How far apart one frame's image stamps may be: [0, 1000] ms.
const STAMP_TOLERANCE_MS: FloatRange = FloatRange {
    min: 0.0,
    min_open: false,
    max: 1000.0,
    max_open: false,
};

/// The camera's height above the floor: (0, 10] m.
const CAMERA_HEIGHT_M: FloatRange = FloatRange {
    min: 0.0,
    min_open: true,
    max: 10.0,
    max_open: false,
};

/// The kind.
pub const KIND: KindSpec = KindSpec {
    name: NAME,
    summary: "the robot or the simulator: depth, segmentation, pose, map and the world's truth out, actions in",
    inputs: &[ACTION.spec()],
    outputs: &[
        DEPTH.spec(),
        SEGMENTATION.spec(),
        POSE.spec(),
        MAP.spec(),
        TRUTH.spec(),
    ],
    params: &[
        param("source", ParamType::Enum(&["sim", "replay"])),
        param("clock", ParamType::Enum(&["lockstep", "realtime"])),
        param("rate_hz", float(RATE_HZ)),
        param("image_width", int(1, MAX_IMAGE_WIDTH as i64)),
        param("image_height", int(1, MAX_IMAGE_HEIGHT as i64)),
        param("fov_deg", float(FOV_DEG)),
        param("max_range_m", float(DEPTH_RANGE_M)),
        param("depth_noise_m", float(NON_NEGATIVE)),
        param("label_confusion", float(PROBABILITY)),
        param("slip", float(PROBABILITY)),
        param("world_width", int(MIN_WORLD_SIDE, MAX_MAP_SIDE as i64)),
        param("world_height", int(MIN_WORLD_SIDE, MAX_MAP_SIDE as i64)),
        param("resolution_m", float(CELL_SIDE_M)),
        param("drop_probability", float(PROBABILITY)),
        param("recording", ParamType::Path { must_exist: false }),
        param("replay_rate", float(NON_NEGATIVE)),
        param("replay_loop", ParamType::Bool),
        param("replay_topics", ParamType::StringArray),
        param("start_offset_s", float(NON_NEGATIVE)),
        param("start_paused", ParamType::Bool),
        param("ros2_depth_topic", ParamType::String),
        param("ros2_camera_info_topic", ParamType::String),
        param("ros2_segmentation_topic", ParamType::String),
        param("ros2_confidence_topic", ParamType::String),
        param("ros2_pose_topic", ParamType::String),
        param("ros2_tf_topic", ParamType::String),
        param("ros2_map_frame", ParamType::String),
        param("ros2_robot_frame", ParamType::String),
        param("ros2_map_topic", ParamType::String),
        param("ros2_stamp_tolerance_ms", float(STAMP_TOLERANCE_MS)),
        param("labels", ParamType::Path { must_exist: true }),
        param("camera_height_m", float(CAMERA_HEIGHT_M)),
        param("render_threads", int(1, MAX_RENDER_THREADS)),
    ],
    required_unless: &[],
    together: None,
};

#[cfg(test)]
mod tests {
    #[test]
    fn the_kind_declares_exactly_the_params_the_stage_reads() {
        assert_eq!(super::KIND.check_params::<crate::bridge::Params>(), Ok(()));
    }
}
