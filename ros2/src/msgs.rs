//! The ROS 2 messages SAREx reads and writes, as serde structs in field order (CDR is the
//! fields in order, aligned: the struct is the layout), and their `.msg` definitions as
//! rosbag2 embeds them in an MCAP schema (`ros2msg`: the type's text, then each type it uses
//! after a line of 80 `=` and `MSG: pkg/Type`).

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, 0 to 999 999 999.
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the epoch (clamped to what `sec: i32` holds).
    pub fn from_ns(ns: u64) -> Time {
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Time {
            sec,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds after the epoch (0 for a time before it).
    pub fn as_ns(self) -> u64 {
        u64::try_from(self.sec).map_or(0, |s| {
            s * 1_000_000_000 + u64::from(self.nanosec.min(999_999_999))
        })
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When the data was taken.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    /// Stamp and camera frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`16UC1`, `32FC1`, `mono8`, `mono16`, …).
    pub encoding: String,
    /// 1 when multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// `step · height` bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Left column.
    pub x_offset: u32,
    /// Top row.
    pub y_offset: u32,
    /// Rows (0: the whole image).
    pub height: u32,
    /// Columns (0: the whole image).
    pub width: u32,
    /// Whether the region is to be rectified.
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp and camera frame.
    pub header: Header,
    /// Image rows.
    pub height: u32,
    /// Image columns.
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, …
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major: `[fx 0 cx; 0 fy cy; 0 0 1]`.
    pub k: [f64; 9],
    /// Rectification rotation, row-major.
    pub r: [f64; 9],
    /// Projection matrix, row-major 3 × 4.
    pub p: [f64; 12],
    /// Horizontal binning (0 or 1: none).
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// The region of the full image this one is.
    pub roi: RegionOfInterest,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion::from_yaw(0.0)
    }
}

impl Quaternion {
    /// The rotation by `yaw` (rad) about +z.
    pub fn from_yaw(yaw: f64) -> Quaternion {
        let (s, c) = (yaw / 2.0).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }

    /// The heading about +z (rad, −π to π) of this rotation: the yaw of its ZYX Euler angles
    /// (for a rotation about z alone, `2 atan2(z, w)`, which gives back the yaw it was made
    /// from to the bit).
    pub fn yaw(self) -> f64 {
        let Quaternion { x, y, z, w } = self;
        if x == 0.0 && y == 0.0 {
            return wrap(2.0 * z.atan2(w));
        }
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

/// `angle` (rad) in (−π, π].
pub fn wrap(angle: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    match angle {
        a if a > PI => a - TAU,
        a if a <= -PI => a + TAU,
        a => a,
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m).
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and the frame the pose is in.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child frame's pose in the parent's.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// Transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `nav_msgs/msg/MapMetaData`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MapMetaData {
    /// When the map was loaded.
    pub map_load_time: Time,
    /// Cell side (m).
    pub resolution: f32,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// The pose of cell (0, 0)'s corner in the map frame.
    pub origin: Pose,
}

/// `nav_msgs/msg/OccupancyGrid`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    /// Stamp and frame.
    pub header: Header,
    /// Size, resolution, origin.
    pub info: MapMetaData,
    /// Row-major from the origin, occupancy 0–100, −1 unknown.
    pub data: Vec<i8>,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity (m/s).
    pub linear: Vector3,
    /// Angular velocity (rad/s).
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The velocity.
    pub twist: Twist,
}

/// A ROS 2 message type SAREx knows: its name and its `.msg` text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageType {
    /// `pkg/msg/Type`, as rosbag2 names a schema.
    pub name: &'static str,
    /// The type's own `.msg` text (fields only).
    pub text: &'static str,
    /// The types its fields use, directly or not, in the order rosbag2 lists them.
    pub uses: &'static [&'static MessageType],
}

macro_rules! message_type {
    ($ident:ident, $name:literal, [$($uses:ident),*], $text:literal) => {
        #[doc = concat!("`", $name, "`.")]
        pub const $ident: MessageType = MessageType { name: $name, text: $text, uses: &[$(&$uses),*] };
    };
}

message_type!(
    TIME,
    "builtin_interfaces/msg/Time",
    [],
    "int32 sec\nuint32 nanosec\n"
);
message_type!(
    HEADER,
    "std_msgs/msg/Header",
    [TIME],
    "builtin_interfaces/Time stamp\nstring frame_id\n"
);
message_type!(
    IMAGE,
    "sensor_msgs/msg/Image",
    [HEADER, TIME],
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n"
);
message_type!(
    REGION_OF_INTEREST,
    "sensor_msgs/msg/RegionOfInterest",
    [],
    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
);
message_type!(
    CAMERA_INFO,
    "sensor_msgs/msg/CameraInfo",
    [HEADER, TIME, REGION_OF_INTEREST],
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n"
);
message_type!(
    POINT,
    "geometry_msgs/msg/Point",
    [],
    "float64 x\nfloat64 y\nfloat64 z\n"
);
message_type!(
    VECTOR3,
    "geometry_msgs/msg/Vector3",
    [],
    "float64 x\nfloat64 y\nfloat64 z\n"
);
message_type!(
    QUATERNION,
    "geometry_msgs/msg/Quaternion",
    [],
    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
);
message_type!(
    POSE,
    "geometry_msgs/msg/Pose",
    [POINT, QUATERNION],
    "Point position\nQuaternion orientation\n"
);
message_type!(
    POSE_STAMPED,
    "geometry_msgs/msg/PoseStamped",
    [HEADER, TIME, POSE, POINT, QUATERNION],
    "std_msgs/Header header\nPose pose\n"
);
message_type!(
    TRANSFORM,
    "geometry_msgs/msg/Transform",
    [VECTOR3, QUATERNION],
    "Vector3 translation\nQuaternion rotation\n"
);
message_type!(
    TRANSFORM_STAMPED,
    "geometry_msgs/msg/TransformStamped",
    [HEADER, TIME, TRANSFORM, VECTOR3, QUATERNION],
    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
);
message_type!(
    TF_MESSAGE,
    "tf2_msgs/msg/TFMessage",
    [TRANSFORM_STAMPED, HEADER, TIME, TRANSFORM, VECTOR3, QUATERNION],
    "geometry_msgs/TransformStamped[] transforms\n"
);
message_type!(
    MAP_META_DATA,
    "nav_msgs/msg/MapMetaData",
    [TIME, POSE, POINT, QUATERNION],
    "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\ngeometry_msgs/Pose origin\n"
);
message_type!(
    OCCUPANCY_GRID,
    "nav_msgs/msg/OccupancyGrid",
    [HEADER, TIME, MAP_META_DATA, POSE, POINT, QUATERNION],
    "std_msgs/Header header\nMapMetaData info\nint8[] data\n"
);
message_type!(
    TWIST,
    "geometry_msgs/msg/Twist",
    [VECTOR3],
    "Vector3 linear\nVector3 angular\n"
);
message_type!(
    TWIST_STAMPED,
    "geometry_msgs/msg/TwistStamped",
    [HEADER, TIME, TWIST, VECTOR3],
    "std_msgs/Header header\nTwist twist\n"
);

/// What the replay takes from a bag, for messages that name it.
pub const USED_FROM_BAGS: &str = "sensor_msgs/Image, sensor_msgs/CameraInfo, geometry_msgs/PoseStamped, tf2_msgs/TFMessage and nav_msgs/OccupancyGrid";

/// Every type SAREx knows.
pub const TYPES: &[&MessageType] = &[
    &IMAGE,
    &CAMERA_INFO,
    &POSE_STAMPED,
    &TF_MESSAGE,
    &OCCUPANCY_GRID,
    &TWIST_STAMPED,
    &TWIST,
    &HEADER,
    &TIME,
    &REGION_OF_INTEREST,
    &POINT,
    &VECTOR3,
    &QUATERNION,
    &POSE,
    &TRANSFORM,
    &TRANSFORM_STAMPED,
    &MAP_META_DATA,
];

impl MessageType {
    /// The schema data rosbag2 writes for this type (`ros2msg`): its text, then each type it
    /// uses after a separator line and `MSG: pkg/Type`.
    pub fn schema_text(&self) -> String {
        let mut text = self.text.to_owned();
        for used in self.uses {
            text.push_str(&"=".repeat(80));
            text.push_str("\nMSG: ");
            text.push_str(&used.name.replacen("/msg/", "/", 1));
            text.push('\n');
            text.push_str(used.text);
        }
        text
    }

    /// The known type called `name` (`pkg/msg/Type`, or `pkg/Type`).
    pub fn named(name: &str) -> Option<&'static MessageType> {
        TYPES
            .iter()
            .copied()
            .find(|t| t.name == name || t.name.replacen("/msg/", "/", 1) == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_yaw_reads_back_from_its_quaternion() {
        for i in -31..=31 {
            let yaw = f64::from(i) * 0.1;
            let q = Quaternion::from_yaw(yaw);
            assert!((q.w * q.w + q.z * q.z - 1.0).abs() < 1e-12);
            assert!((q.yaw() - yaw).abs() < 1e-12, "{yaw}");
            // (planar: to the bit, for the grid's headings too)
            for exact in [
                0.0,
                std::f64::consts::FRAC_PI_2,
                std::f64::consts::PI,
                -std::f64::consts::FRAC_PI_2,
            ] {
                assert_eq!(Quaternion::from_yaw(exact).yaw(), exact);
            }
        }
        // (a general rotation: 90° about +z then 0.3 rad of roll keeps the heading)
        let (s, c) = (0.15f64.sin(), 0.15f64.cos());
        let (sz, cz) = (
            std::f64::consts::FRAC_PI_4.sin(),
            std::f64::consts::FRAC_PI_4.cos(),
        );
        // q = q_z(90°) · q_x(0.3)
        let q = Quaternion {
            w: cz * c,
            x: cz * s,
            y: sz * s,
            z: sz * c,
        };
        assert!((q.yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn times_convert_both_ways() {
        let t = Time::from_ns(1_700_000_000_123_456_789);
        assert_eq!((t.sec, t.nanosec), (1_700_000_000, 123_456_789));
        assert_eq!(t.as_ns(), 1_700_000_000_123_456_789);
        assert_eq!(Time { sec: -1, nanosec: 0 }.as_ns(), 0);
    }

    #[test]
    fn a_schema_lists_the_types_it_uses_as_rosbag2_does() {
        let text = POSE_STAMPED.schema_text();
        assert!(text.starts_with("std_msgs/Header header\nPose pose\n"));
        let sep = format!("{}\nMSG: ", "=".repeat(80));
        let used: Vec<&str> = text
            .split(&sep)
            .skip(1)
            .map(|b| b.lines().next().unwrap())
            .collect();
        assert_eq!(
            used,
            [
                "std_msgs/Header",
                "builtin_interfaces/Time",
                "geometry_msgs/Pose",
                "geometry_msgs/Point",
                "geometry_msgs/Quaternion"
            ]
        );
        assert_eq!(MessageType::named("sensor_msgs/Image"), Some(&IMAGE));
        assert_eq!(MessageType::named("sensor_msgs/msg/Image"), Some(&IMAGE));
        assert_eq!(MessageType::named("sensor_msgs/msg/PointCloud2"), None);
    }
}
