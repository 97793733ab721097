//! The stage payloads, in pipeline order.

use iceoryx2::prelude::{PlacementDefault, ZeroCopySend};
use serde::{Deserialize, Serialize};

use crate::{
    CLASS_NAME_BYTES, MAX_BASIS, MAX_CLASSES, MAX_CONCEPTS, MAX_DETECTIONS, MAX_MAP_CELLS, MAX_PIXELS,
    MAX_TARGETS, MAX_TRUTH_FURNITURE, MAX_TRUTH_OBJECTS,
};

/// Pinhole intrinsics of the depth camera (pixels), and the image size.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, PlacementDefault, Serialize, Deserialize)]
#[repr(C)]
#[type_name("sarex/CameraIntrinsics/v1")]
pub struct CameraIntrinsics {
    /// Image width (pixels), at most [`crate::MAX_IMAGE_WIDTH`].
    pub width: u32,
    /// Image height (pixels), at most [`crate::MAX_IMAGE_HEIGHT`].
    pub height: u32,
    /// Focal length along x (pixels).
    pub fx: f32,
    /// Focal length along y (pixels).
    pub fy: f32,
    /// Principal point x (pixels).
    pub cx: f32,
    /// Principal point y (pixels).
    pub cy: f32,
}

/// The robot's planar pose in the map frame, and the grid cell it stands in.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, PlacementDefault, Serialize, Deserialize)]
#[repr(C)]
#[type_name("sarex/RobotPose/v1")]
pub struct RobotPose {
    /// x (m), map frame.
    pub x_m: f64,
    /// y (m), map frame.
    pub y_m: f64,
    /// Heading (rad), counter-clockwise from +x.
    pub yaw_rad: f64,
    /// Height of the camera above the floor (m).
    pub camera_height_m: f64,
    /// Cell index (row · width + col) of the occupancy map.
    pub cell: u32,
    /// Steps (actions applied) since the episode started.
    pub step: u32,
}

/// A depth image, row-major, millimetres; 0 means no return.
#[derive(Debug, ZeroCopySend, PlacementDefault)]
#[repr(C)]
#[type_name("sarex/DepthFrame/v1")]
pub struct DepthFrame {
    /// Image size and intrinsics.
    pub intrinsics: CameraIntrinsics,
    /// The camera pose when the frame was taken.
    pub pose: RobotPose,
    /// Depth along the optical axis (mm), `width · height` used entries.
    pub depth_mm: [u16; MAX_PIXELS],
}

/// A per-pixel segmentation result, as an external 3-D semantic labeller outputs it:
/// class id and confidence per pixel, aligned with the depth image of the same frame.
#[derive(Debug, ZeroCopySend, PlacementDefault)]
#[repr(C)]
#[type_name("sarex/SegmentationFrame/v1")]
pub struct SegmentationFrame {
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Number of classes of the labeller; valid ids are `0..num_classes`.
    pub num_classes: u32,
    /// Explicit padding.
    pub _reserved: u32,
    /// Class id per pixel; [`crate::NO_CLASS`] for background.
    pub class_id: [u16; MAX_PIXELS],
    /// Confidence per pixel, 0–255 for 0–1.
    pub confidence: [u8; MAX_PIXELS],
}

/// Occupancy-map cell value: free.
pub const CELL_FREE: u8 = 0;
/// Occupancy-map cell value: occupied.
pub const CELL_OCCUPIED: u8 = 1;
/// Occupancy-map cell value: not yet observed.
pub const CELL_UNKNOWN: u8 = 255;

/// An occupancy grid, row-major (index = row · width + col).
#[derive(Debug, ZeroCopySend, PlacementDefault)]
#[repr(C)]
#[type_name("sarex/OccupancyMap/v1")]
pub struct OccupancyMap {
    /// Width (cells), at most [`crate::MAX_MAP_SIDE`].
    pub width: u32,
    /// Height (cells), at most [`crate::MAX_MAP_SIDE`].
    pub height: u32,
    /// Cell side (m).
    pub resolution_m: f32,
    /// Map-frame x (m) of the grid's corner.
    pub origin_x_m: f32,
    /// Map-frame y (m) of the grid's corner.
    pub origin_y_m: f32,
    /// Explicit padding.
    pub _reserved: u32,
    /// [`CELL_FREE`], [`CELL_OCCUPIED`] or [`CELL_UNKNOWN`] per cell.
    pub cells: [u8; MAX_MAP_CELLS],
}

/// One object of a simulated world, as the simulator placed it.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, PlacementDefault, Serialize, Deserialize)]
#[repr(C)]
#[type_name("sarex/TruthObject/v1")]
pub struct TruthObject {
    /// Class id (index into [`WorldTruth::class_names`]).
    pub class_id: u16,
    /// Explicit padding.
    pub _reserved: u16,
    /// Centre (m) in the map frame: x along the map's columns, y along its rows, z up.
    pub position_m: [f32; 3],
}

/// One piece of furniture of a simulated world: an occupied block of the map that is not a
/// wall (a table, a stove), with the class of the object it stands for.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, PlacementDefault, Serialize, Deserialize)]
#[repr(C)]
#[type_name("sarex/TruthFurniture/v1")]
pub struct TruthFurniture {
    /// Class id (index into [`WorldTruth::class_names`]).
    pub class_id: u16,
    /// Explicit padding.
    pub _reserved: u16,
    /// Height of its top (m).
    pub height_m: f32,
    /// Lower corner (m, map frame) of its footprint.
    pub min_m: [f32; 2],
    /// Upper corner (m, map frame) of its footprint.
    pub max_m: [f32; 2],
}

/// The ground truth of a simulated world: every object with its class and position, the
/// furniture, and the name of every class, so that a recording names its objects without the
/// simulator or a model file. The sensor bridge's `sim` source publishes it with the map.
///
/// Beyond capacity: a world with more than [`MAX_TRUTH_OBJECTS`] objects (or
/// [`MAX_TRUTH_FURNITURE`] pieces of furniture) has the first ones, in the world's order, in
/// the payload and the rest left out; `total_objects` (`total_furniture`) still counts them
/// all, so a reader can tell. A class name longer than [`CLASS_NAME_BYTES`] is cut at the last
/// UTF-8 character boundary that fits.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[repr(C)]
#[type_name("sarex/WorldTruth/v1")]
pub struct WorldTruth {
    /// Objects of the world, including any beyond capacity.
    pub total_objects: u32,
    /// Used entries of `objects`: `total_objects`, at most [`MAX_TRUTH_OBJECTS`].
    pub num_objects: u32,
    /// Pieces of furniture of the world, including any beyond capacity.
    pub total_furniture: u32,
    /// Used entries of `furniture`: `total_furniture`, at most [`MAX_TRUTH_FURNITURE`].
    pub num_furniture: u32,
    /// Used entries of `class_names`: the classes of the world's vocabulary.
    pub num_classes: u32,
    /// Explicit padding.
    pub _reserved: u32,
    /// The objects, in the world's order.
    pub objects: [TruthObject; MAX_TRUTH_OBJECTS],
    /// The furniture, in the world's order.
    pub furniture: [TruthFurniture; MAX_TRUTH_FURNITURE],
    /// Name of each class id, UTF-8, padded with NUL bytes.
    pub class_names: [[u8; CLASS_NAME_BYTES]; MAX_CLASSES],
}

/// One detected object.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, PlacementDefault, Serialize, Deserialize)]
#[repr(C)]
#[type_name("sarex/Detection/v1")]
pub struct Detection {
    /// Class id (index into the semantic model's objects).
    pub class_id: u16,
    /// Explicit padding.
    pub _reserved: u16,
    /// Detector confidence, 0–1.
    pub confidence: f32,
    /// Centroid (m) in the map frame.
    pub position_m: [f32; 3],
    /// Pixels that voted for it.
    pub pixels: u32,
}

/// The objects detected in one frame.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[repr(C)]
#[type_name("sarex/Detections/v1")]
pub struct Detections {
    /// Used entries of `items`.
    pub count: u32,
    /// Explicit padding.
    pub _reserved: u32,
    /// The detections.
    pub items: [Detection; MAX_DETECTIONS],
}

/// The semantic stage's fused view: per class the best detection so far, the concepts
/// inferred from it, the neediness and the search order (method.md §2, eq. 3.16–3.23).
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[repr(C)]
#[type_name("sarex/SemanticState/v1")]
pub struct SemanticState {
    /// Classes of the model (m).
    pub num_classes: u16,
    /// Concepts of the model (n).
    pub num_concepts: u16,
    /// Used entries of `search_order`.
    pub order_len: u16,
    /// Used entries of `targets`.
    pub targets_len: u16,
    /// Concept probabilities y (eq. 3.16).
    pub concept_p: [f32; MAX_CONCEPTS],
    /// Fused detection confidence x per class (0 if never seen).
    pub confidence: [f32; MAX_CLASSES],
    /// Position (m, map frame) of each class's most confident detection.
    pub position_m: [[f32; 3]; MAX_CLASSES],
    /// Neediness z per class (eq. 3.19–3.22).
    pub neediness: [f32; MAX_CLASSES],
    /// Class ids to search for, most needed first (eq. 3.23).
    pub search_order: [u16; MAX_CLASSES],
    /// The episode's search targets: the first classes the semantic stage asked for.
    pub targets: [u16; MAX_TARGETS],
    /// Frame at which each target was found (confidence ≥ tau), or `u64::MAX`.
    pub found_frame: [u64; MAX_TARGETS],
}

/// Basis functions over the map grid (method.md §3, §6): K value maps (or, with the belief,
/// the targets' normalised posteriors), then E exploration functions (1 on free cells not
/// looked at yet), then H clearances, each on [−R_min, 1].
#[derive(Debug, ZeroCopySend, PlacementDefault)]
#[repr(C)]
#[type_name("sarex/BasisMaps/v2")]
pub struct BasisMaps {
    /// Width (cells).
    pub width: u32,
    /// Height (cells).
    pub height: u32,
    /// Value maps K.
    pub num_values: u16,
    /// Clearances H.
    pub num_costmaps: u16,
    /// 1 when every target the semantic stage asked for has been found or declared absent
    /// (the episode is over).
    pub episode_done: u32,
    /// Class id of each value map's target.
    pub targets: [u16; MAX_TARGETS],
    /// Exploration functions E (0 or 1), after the value maps.
    pub num_explore: u16,
    /// Used entries of `absent`.
    pub num_absent: u16,
    /// Class ids of the targets declared absent so far, in the order declared.
    pub absent: [u16; MAX_TARGETS],
    /// P(target in house | not detected so far) of each value map's target (1 without the
    /// belief).
    pub in_house: [f32; MAX_TARGETS],
    /// Occupancy (1 = blocked) per cell, so the policy needs no second input for it.
    pub blocked: [u8; MAX_MAP_CELLS],
    /// 1 per free cell the camera has looked at so far (method.md §6), 0 elsewhere; all 0
    /// when the value map stage keeps no looks (`belief` and `explore` both off).
    pub looked: [u8; MAX_MAP_CELLS],
    /// `num_values + num_explore + num_costmaps` used rows of `width · height` used cells.
    pub features: [[f32; MAX_MAP_CELLS]; MAX_BASIS],
}

/// The best estimate of where one target is (eq. 3.6).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, PlacementDefault, Serialize, Deserialize)]
#[repr(C)]
#[type_name("sarex/TargetEstimate/v1")]
pub struct TargetEstimate {
    /// Class id of the target.
    pub class_id: u16,
    /// Explicit padding.
    pub _reserved: u16,
    /// V_i at the estimate.
    pub value: f32,
    /// Estimated position (m, map frame).
    pub position_m: [f32; 3],
}

/// Target estimates over the sensor's field of view (eq. 3.6, "3d" metric).
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[repr(C)]
#[type_name("sarex/TargetEstimates/v1")]
pub struct TargetEstimates {
    /// Used entries of `items`.
    pub count: u32,
    /// Explicit padding.
    pub _reserved: u32,
    /// The estimates, in search order.
    pub items: [TargetEstimate; MAX_TARGETS],
}

/// Action status: the robot should move.
pub const STATUS_MOVING: u8 = 0;
/// Action status: every target was found; the episode is over.
pub const STATUS_DONE: u8 = 1;
/// Action status: the policy has nothing to search for yet (no basis); the robot waits.
pub const STATUS_IDLE: u8 = 2;

/// The policy's command (method.md §4).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, PlacementDefault, Serialize, Deserialize)]
#[repr(C)]
#[type_name("sarex/ActionCommand/v1")]
pub struct ActionCommand {
    /// 0 forward (row − 1), 1 backward (row + 1), 2 left (col − 1), 3 right (col + 1).
    pub action: u8,
    /// [`STATUS_MOVING`], [`STATUS_DONE`] or [`STATUS_IDLE`].
    pub status: u8,
    /// Used entries of `targets`.
    pub num_targets: u8,
    /// Explicit padding.
    pub _reserved: u8,
    /// V(s) of the robot's cell under the current reward.
    pub expected_value: f32,
    /// The targets the reward was built for.
    pub targets: [u16; MAX_TARGETS],
    /// Value-iteration sweeps this decision took.
    pub sweeps: u32,
}

/// [`ValueGrid::policy`] entry of a cell with no action (blocked, or no way to the goal).
pub const NO_ACTION: u8 = u8::MAX;

/// The policy's view of the grid after a decision (method.md §4): V(s) of value iteration and
/// the greedy action per cell, row-major over the basis grid (index = row · width + col).
/// The `greedy` baseline has no V: it gives −(shortest-path steps to its goal) instead.
#[derive(Debug, ZeroCopySend, PlacementDefault)]
#[repr(C)]
#[type_name("sarex/ValueGrid/v1")]
pub struct ValueGrid {
    /// Width (cells), at most [`crate::MAX_MAP_SIDE`].
    pub width: u32,
    /// Height (cells), at most [`crate::MAX_MAP_SIDE`].
    pub height: u32,
    /// V(s) per cell (0 at blocked cells), `width · height` used entries.
    pub values: [f32; MAX_MAP_CELLS],
    /// Greedy action index per cell (0 forward, 1 backward, 2 left, 3 right), or
    /// [`NO_ACTION`]; `width · height` used entries.
    pub policy: [u8; MAX_MAP_CELLS],
}

/// A stage's counters, published twice a second for `sarex run`'s status line.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, PlacementDefault, Serialize, Deserialize)]
#[repr(C)]
#[type_name("sarex/StageStats/v2")]
pub struct StageStats {
    /// Index of the stage in its pipeline file.
    pub stage: u32,
    /// 0 starting, 1 running, 2 stopping.
    pub state: u32,
    /// Samples received on all inputs.
    pub received: u64,
    /// Samples published on all outputs.
    pub published: u64,
    /// Samples lost before this stage took them (sequence gaps, overflow).
    pub dropped: u64,
    /// Samples rejected as malformed.
    pub malformed: u64,
    /// Median processing time (ns: start of processing → the input's first output) over the
    /// last report period.
    pub process_p50_ns: u64,
    /// 99th-percentile processing time (ns) over the last report period.
    pub process_p99_ns: u64,
    /// Median origin-to-publish latency (ns) of the inputs' first outputs over the last period.
    pub latency_p50_ns: u64,
    /// 99th-percentile origin-to-publish latency (ns) over the last period.
    pub latency_p99_ns: u64,
    /// Inputs answered per second over the last period: a stage that publishes several
    /// samples per input (the sensor's depth, segmentation and pose of a frame) counts each
    /// input once, so a 30 Hz sensor shows 30 Hz.
    pub rate_hz: f64,
    /// How many of the stage's inputs `taken_frame` and `taken_sequence` describe: its first
    /// ones in name order, at most [`crate::MAX_STATS_INPUTS`].
    pub inputs: u32,
    /// Explicit padding.
    pub _reserved: u32,
    /// Per input (in name order), the frame of the last sample taken, [`crate::NOT_TAKEN`]
    /// before the first: what a stalled stage last had to work on.
    pub taken_frame: [u64; crate::MAX_STATS_INPUTS],
    /// Per input, the sequence number of the last sample taken, [`crate::NOT_TAKEN`] before the
    /// first.
    pub taken_sequence: [u64; crate::MAX_STATS_INPUTS],
}

// SAFETY (all five): the fields are integers, floats, and arrays and `#[repr(C)]` structs of
// those (`CameraIntrinsics`, `RobotPose`), so every bit pattern is a valid value.

unsafe impl crate::Recyclable for DepthFrame {
    fn reset_small_fields(&mut self) {
        self.intrinsics = CameraIntrinsics::default();
        self.pose = RobotPose::default();
    }
}

unsafe impl crate::Recyclable for SegmentationFrame {
    fn reset_small_fields(&mut self) {
        self.width = 0;
        self.height = 0;
        self.num_classes = 0;
        self._reserved = 0;
    }
}

unsafe impl crate::Recyclable for OccupancyMap {
    fn reset_small_fields(&mut self) {
        self.width = 0;
        self.height = 0;
        self.resolution_m = 0.0;
        self.origin_x_m = 0.0;
        self.origin_y_m = 0.0;
        self._reserved = 0;
    }
}

unsafe impl crate::Recyclable for BasisMaps {
    fn reset_small_fields(&mut self) {
        self.width = 0;
        self.height = 0;
        self.num_values = 0;
        self.num_costmaps = 0;
        self.episode_done = 0;
        self.targets = [0; MAX_TARGETS];
        self.num_explore = 0;
        self.num_absent = 0;
        self.absent = [0; MAX_TARGETS];
        self.in_house = [0.0; MAX_TARGETS];
    }
}

unsafe impl crate::Recyclable for ValueGrid {
    fn reset_small_fields(&mut self) {
        self.width = 0;
        self.height = 0;
    }
}
