//! `sarex export FILE.mcap --ros2`: a SAREx recording as a rosbag2-compatible MCAP bag
//! (profile `ros2`, `ros2msg` schemas, little-endian CDR messages), so `ros2 bag info`,
//! `ros2 bag play` and Foxglove open it, and the sensor bridge replays it as it replays the
//! recording.
//!
//! | recorded topic | bag topic | type |
//! |---|---|---|
//! | `sensor.depth` | `/camera/depth/image_rect_raw`, `/camera/depth/camera_info` | `sensor_msgs/msg/Image` (`16UC1`, mm), `sensor_msgs/msg/CameraInfo` |
//! | `sensor.segmentation` | `/segmentation/image`, `/segmentation/confidence` | `sensor_msgs/msg/Image` (`mono16` SAREx class ids, 65535 background; `mono8` confidence) |
//! | `sensor.pose` | `/tf`, `/robot_pose` | `tf2_msgs/msg/TFMessage` (`map` → `base_link`, `base_link` → the camera at its height), `geometry_msgs/msg/PoseStamped` |
//! | `sensor.map` | `/map` | `nav_msgs/msg/OccupancyGrid` (0 free, 100 occupied, −1 unknown) |
//! | `policy.action` | `/cmd_vel` | `geometry_msgs/msg/TwistStamped` in `map`: the grid move as a velocity of one cell per step (`linear` in m per step along the map's axes) |
//!
//! Every message of recorded frame k has one header stamp: the log time of the frame's first
//! recorded message, so a reader pairs them exactly. Other topics are left out (they have no
//! ROS 2 type); the report counts them.

use std::collections::{BTreeMap, HashMap};
use std::ops::ControlFlow;
use std::path::Path;

use sarex_ipc_types::{ActionCommand, DepthFrame, OccupancyMap, RobotPose, SegmentationFrame, boxed_default};
use sarex_ros2::convert;
use sarex_ros2::msgs::{self, Header, MessageType, Point, Pose, PoseStamped, Quaternion, Time};

use crate::codec::{self, Recordable};
use crate::export::{ExportError, ExportReport};
use crate::read;
use crate::write::{Compression, RecordingWriter};

/// The camera frame of the exported images.
pub const CAMERA_FRAME: &str = "camera_depth_optical_frame";
/// The fixed frame.
pub const MAP_FRAME: &str = "map";
/// The robot's frame.
pub const ROBOT_FRAME: &str = "base_link";

/// The bag's channels, added as they are first written.
struct Channels {
    writer: RecordingWriter,
    ids: BTreeMap<&'static str, u16>,
    sequence: u32,
}

impl Channels {
    fn write<T: serde::Serialize>(
        &mut self,
        topic: &'static str,
        kind: &MessageType,
        log_time: u64,
        msg: &T,
    ) -> Result<(), ExportError> {
        let id = match self.ids.get(topic) {
            Some(&id) => id,
            None => {
                let schema = self.writer.add_schema(
                    kind.name,
                    sarex_ros2::SCHEMA_ENCODING,
                    kind.schema_text().as_bytes(),
                )?;
                let id =
                    self.writer
                        .add_channel(schema, topic, sarex_ros2::MESSAGE_ENCODING, &BTreeMap::new())?;
                self.ids.insert(topic, id);
                id
            }
        };
        let data = sarex_ros2::encode(msg).map_err(|e| ExportError::Encode(e.to_string()))?;
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_channel(id, self.sequence, log_time, log_time, &data)?;
        Ok(())
    }
}

fn decode_into<P: Recordable>(data: &[u8], into: &mut P) -> Option<u64> {
    codec::decode_into(data, into).ok().map(|h| h.frame)
}

/// Exports the recording `bytes` to the bag `out`.
pub fn export_ros2(bytes: &[u8], out: &Path, compression: Compression) -> Result<ExportReport, ExportError> {
    let mut channels = Channels {
        writer: RecordingWriter::open(out, compression, sarex_ros2::PROFILE)?,
        ids: BTreeMap::new(),
        sequence: 0,
    };
    let mut report = ExportReport::default();
    // (the frame's stamp: the log time of its first message)
    let mut stamps: HashMap<u64, u64> = HashMap::new();
    let mut cell_side_m = None;
    let mut depth = boxed_default::<DepthFrame>();
    let mut segmentation = boxed_default::<SegmentationFrame>();
    let mut map = boxed_default::<OccupancyMap>();
    let mut error: Option<ExportError> = None;
    let outcome = read::read_messages(bytes, |m| {
        let mut stamp_of = |frame: u64| *stamps.entry(frame).or_insert(m.log_time);
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        let result: Result<bool, ExportError> = (|| {
            Ok(match (m.channel.topic.as_str(), schema) {
                ("sensor.depth", DepthFrame::TYPE_NAME) => {
                    let Some(frame) = decode_into(m.data, &mut *depth) else {
                        return Ok(false);
                    };
                    let stamp = Time::from_ns(stamp_of(frame));
                    let (image, info) = convert::depth_image_of(&depth, CAMERA_FRAME, stamp);
                    channels.write("/camera/depth/image_rect_raw", &msgs::IMAGE, m.log_time, &image)?;
                    channels.write("/camera/depth/camera_info", &msgs::CAMERA_INFO, m.log_time, &info)?;
                    true
                }
                ("sensor.segmentation", SegmentationFrame::TYPE_NAME) => {
                    let Some(frame) = decode_into(m.data, &mut *segmentation) else {
                        return Ok(false);
                    };
                    let stamp = Time::from_ns(stamp_of(frame));
                    let (ids, confidence) =
                        convert::segmentation_images_of(&segmentation, CAMERA_FRAME, stamp);
                    channels.write("/segmentation/image", &msgs::IMAGE, m.log_time, &ids)?;
                    channels.write("/segmentation/confidence", &msgs::IMAGE, m.log_time, &confidence)?;
                    true
                }
                ("sensor.pose", RobotPose::TYPE_NAME) => {
                    let Some((header, codec::Decoded::Pose(pose))) = codec::decode(schema, m.data).ok()
                    else {
                        return Ok(false);
                    };
                    let stamp = Time::from_ns(stamp_of(header.frame));
                    channels.write("/tf", &msgs::TF_MESSAGE, m.log_time, &tf_of(&pose, stamp))?;
                    let stamped = PoseStamped {
                        header: Header {
                            stamp,
                            frame_id: MAP_FRAME.into(),
                        },
                        pose: Pose {
                            position: Point {
                                x: pose.x_m,
                                y: pose.y_m,
                                z: 0.0,
                            },
                            orientation: Quaternion::from_yaw(pose.yaw_rad),
                        },
                    };
                    channels.write("/robot_pose", &msgs::POSE_STAMPED, m.log_time, &stamped)?;
                    true
                }
                ("sensor.map", OccupancyMap::TYPE_NAME) => {
                    let Some(frame) = decode_into(m.data, &mut *map) else {
                        return Ok(false);
                    };
                    cell_side_m = Some(f64::from(map.resolution_m));
                    let grid = convert::grid_of(&map, MAP_FRAME, Time::from_ns(stamp_of(frame)));
                    channels.write("/map", &msgs::OCCUPANCY_GRID, m.log_time, &grid)?;
                    true
                }
                ("policy.action", ActionCommand::TYPE_NAME) => {
                    let Some((header, codec::Decoded::Action(action))) = codec::decode(schema, m.data).ok()
                    else {
                        return Ok(false);
                    };
                    let twist = twist_of(
                        &action,
                        cell_side_m.unwrap_or(1.0),
                        Time::from_ns(stamp_of(header.frame)),
                    );
                    channels.write("/cmd_vel", &msgs::TWIST_STAMPED, m.log_time, &twist)?;
                    true
                }
                _ => false,
            })
        })();
        match result {
            Ok(true) => report.messages += 1,
            Ok(false) => report.undecoded += 1,
            Err(e) => {
                error = Some(e);
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    });
    if let Some(e) = error {
        return Err(e);
    }
    report.derived = channels.writer.written().0.saturating_sub(report.messages);
    channels.writer.finish()?;
    report.outcome = outcome;
    Ok(report)
}

/// The robot's pose as `/tf`: `map` → `base_link` (planar), and `base_link` → the camera at
/// its height.
fn tf_of(pose: &RobotPose, stamp: Time) -> msgs::TfMessage {
    let link = |parent: &str, child: &str, x: f64, y: f64, z: f64, yaw: f64| msgs::TransformStamped {
        header: Header {
            stamp,
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        transform: msgs::Transform {
            translation: msgs::Vector3 { x, y, z },
            rotation: Quaternion::from_yaw(yaw),
        },
    };
    msgs::TfMessage {
        transforms: vec![
            link(MAP_FRAME, ROBOT_FRAME, pose.x_m, pose.y_m, 0.0, pose.yaw_rad),
            link(ROBOT_FRAME, CAMERA_FRAME, 0.0, 0.0, pose.camera_height_m, 0.0),
        ],
    }
}

/// A grid move as a velocity of one cell per step in the map frame: forward is row − 1 (−y),
/// backward row + 1 (+y), left col − 1 (−x), right col + 1 (+x); idle or done is zero.
fn twist_of(action: &ActionCommand, cell_side_m: f64, stamp: Time) -> msgs::TwistStamped {
    let (x, y) = match (action.status, action.action) {
        (sarex_ipc_types::STATUS_MOVING, 0) => (0.0, -1.0),
        (sarex_ipc_types::STATUS_MOVING, 1) => (0.0, 1.0),
        (sarex_ipc_types::STATUS_MOVING, 2) => (-1.0, 0.0),
        (sarex_ipc_types::STATUS_MOVING, 3) => (1.0, 0.0),
        _ => (0.0, 0.0),
    };
    msgs::TwistStamped {
        header: Header {
            stamp,
            frame_id: MAP_FRAME.into(),
        },
        twist: msgs::Twist {
            linear: msgs::Vector3 {
                x: x * cell_side_m,
                y: y * cell_side_m,
                z: 0.0,
            },
            angular: msgs::Vector3::default(),
        },
    }
}
