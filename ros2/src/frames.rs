//! A bag's messages paired into SAREx frames.
//!
//! A frame is a depth image and a segmentation image whose header stamps are within the
//! tolerance of each other (and the confidence image, when the bag has that topic), with the
//! camera info last received, the robot pose at the frame's stamp (the latest `PoseStamped`,
//! or the `/tf` chain from the map frame to the robot's, taken no later than the tolerance
//! after the stamp) and the map last received. Frames come out in stamp order, as they
//! complete. A message that cannot be used is skipped and counted as a [`Fault`], named with
//! its topic and log time: one that does not decode, an image whose data does not match its
//! declared size, an unknown encoding, a stamp earlier than its topic's last, a frame with no
//! camera info or no pose yet, a part left without its partner.

use std::collections::{BTreeMap, VecDeque};

use crate::msgs::{CameraInfo, Image, OccupancyGrid, PoseStamped, TfMessage, Transform};

/// Where the bag's topics are, and how they pair.
#[derive(Debug, Clone, PartialEq)]
pub struct Topics {
    /// `sensor_msgs/Image`, `16UC1` (mm) or `32FC1` (m).
    pub depth: String,
    /// `sensor_msgs/CameraInfo` of the depth camera.
    pub camera_info: String,
    /// `sensor_msgs/Image`, `mono8`/`mono16` class ids.
    pub segmentation: String,
    /// `sensor_msgs/Image`, `mono8` confidence (used when the bag has it).
    pub confidence: String,
    /// Where the pose comes from.
    pub pose: PoseSource,
    /// `nav_msgs/OccupancyGrid`.
    pub map: String,
    /// How far apart (ns) the stamps of one frame's images may be.
    pub tolerance_ns: u64,
}

/// The robot's pose: a `PoseStamped` topic, or a `/tf` chain.
#[derive(Debug, Clone, PartialEq)]
pub enum PoseSource {
    /// `geometry_msgs/PoseStamped` on this topic.
    Topic(String),
    /// The transform of frame `child` in frame `parent` from `tf2_msgs/TFMessage` on `topic`
    /// (and `/tf_static`), composed along the chain between them.
    Tf {
        /// The TF topic.
        topic: String,
        /// The fixed frame (`map`).
        parent: String,
        /// The robot's frame (`base_link`).
        child: String,
    },
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            depth: "/camera/depth/image_rect_raw".into(),
            camera_info: "/camera/depth/camera_info".into(),
            segmentation: "/segmentation/image".into(),
            confidence: "/segmentation/confidence".into(),
            pose: PoseSource::Tf {
                topic: "/tf".into(),
                parent: "map".into(),
                child: "base_link".into(),
            },
            map: "/map".into(),
            tolerance_ns: 20_000_000,
        }
    }
}

/// A message skipped, and why.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Fault {
    /// Its topic.
    pub topic: String,
    /// Its log time (ns).
    pub log_time_ns: u64,
    /// What was wrong.
    pub what: String,
}

/// A planar pose: x, y (m), heading (rad), height (m).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlanarPose {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading about +z (rad).
    pub yaw: f64,
    /// z (m).
    pub z: f64,
}

/// One complete frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// The depth image's stamp (ns).
    pub stamp_ns: u64,
    /// The depth image's log time (ns).
    pub log_time_ns: u64,
    /// Depth.
    pub depth: Image,
    /// Segmentation.
    pub segmentation: Image,
    /// Confidence, when the bag has it.
    pub confidence: Option<Image>,
    /// The camera info last received.
    pub camera_info: CameraInfo,
    /// The robot's pose at the stamp.
    pub pose: PlanarPose,
    /// The height of the depth image's frame in the fixed frame, when `/tf` joins them.
    pub camera_z: Option<f64>,
    /// A map received since the last frame.
    pub map: Option<OccupancyGrid>,
}

/// The transforms between pairs of frames, composed along the chain from one frame to
/// another: each link at the latest of its transforms stamped no later than the time asked
/// for (no interpolation), a static link (`/tf_static`) at its one transform whatever the
/// time.
#[derive(Debug, Clone, Default)]
pub struct Tf {
    /// (parent, child) → the link's transforms, oldest first.
    links: BTreeMap<(String, String), Link>,
}

#[derive(Debug, Clone, Default)]
struct Link {
    fixed: bool,
    history: VecDeque<(u64, Transform)>,
}

/// Of `(stamp, value)`s, the value stamped nearest `at` among those no later than
/// `at + ahead`.
fn nearest<T>(items: impl Iterator<Item = (u64, T)>, at: u64, ahead: u64) -> Option<T> {
    items
        .filter(|(stamp, _)| *stamp <= at.saturating_add(ahead))
        .min_by_key(|(stamp, _)| stamp.abs_diff(at))
        .map(|(_, v)| v)
}

/// How many transforms of one link are kept.
const TF_HISTORY: usize = 64;

impl Tf {
    /// Takes every transform of a TF message (`fixed`: from `/tf_static`).
    pub fn take(&mut self, message: &TfMessage, fixed: bool) {
        for t in &message.transforms {
            let key = (
                t.header.frame_id.trim_start_matches('/').to_owned(),
                t.child_frame_id.trim_start_matches('/').to_owned(),
            );
            let link = self.links.entry(key).or_default();
            link.fixed |= fixed;
            if link.fixed {
                link.history.clear();
            }
            link.history.push_back((t.header.stamp.as_ns(), t.transform));
            if link.history.len() > TF_HISTORY {
                link.history.pop_front();
            }
        }
    }

    /// The pose of `child` in `parent` at time `at` (ns; `u64::MAX`: the latest), each link
    /// at its transform nearest `at` of those stamped no later than `at + ahead`; `None` when
    /// no chain of links joins them (searched from `child` up through its parents) or a link
    /// has no transform that early.
    pub fn lookup(&self, parent: &str, child: &str, at: u64, ahead: u64) -> Option<PlanarPose> {
        let mut chain = Vec::new();
        let mut frame = child.to_owned();
        while frame != parent {
            let (key, link) = self.links.iter().find(|((_, c), _)| *c == frame)?;
            let t = match link.fixed {
                true => link.history.back()?.1,
                false => nearest(link.history.iter().copied(), at, ahead)?,
            };
            chain.push(t);
            frame = key.0.clone();
            if chain.len() > self.links.len() {
                return None; // (a cycle)
            }
        }
        // parent ← … ← child: compose from the parent's end.
        let mut pose = PlanarPose::default();
        for t in chain.iter().rev() {
            let (s, c) = pose.yaw.sin_cos();
            pose.x += c * t.translation.x - s * t.translation.y;
            pose.y += s * t.translation.x + c * t.translation.y;
            pose.z += t.translation.z;
            pose.yaw = crate::msgs::wrap(pose.yaw + t.rotation.yaw());
        }
        Some(pose)
    }
}

/// A decoded message waiting for the rest of its frame.
#[derive(Debug, Clone)]
struct Pending<T = Image> {
    stamp_ns: u64,
    log_time_ns: u64,
    image: T,
}

/// What a frame's optional or later part is.
enum Partner {
    /// At the front of its queue, within the tolerance of the frame's stamp.
    Found,
    /// The topic has gone past the frame's stamp without one.
    Missing,
    /// None yet: it may come later in the bag.
    Wait,
}

/// Whether `queue` has a message within `tolerance` of `stamp` (left at its front), dropping
/// older ones (calling `dropped` on each); `finishing`: nothing more comes.
fn partner<T>(
    queue: &mut VecDeque<Pending<T>>,
    stamp: u64,
    tolerance: u64,
    finishing: bool,
    mut dropped: impl FnMut(Pending<T>),
) -> Partner {
    // (older than the tolerance, or farther from the stamp than the message after it)
    while queue.front().is_some_and(|c| c.stamp_ns + tolerance < stamp)
        || (queue.len() > 1 && queue[1].stamp_ns.abs_diff(stamp) < queue[0].stamp_ns.abs_diff(stamp))
    {
        if let Some(old) = queue.pop_front() {
            dropped(old);
        }
    }
    match queue.front() {
        Some(c) if c.stamp_ns.abs_diff(stamp) <= tolerance => Partner::Found,
        Some(_) => Partner::Missing,
        None if finishing => Partner::Missing,
        None => Partner::Wait,
    }
}

/// Pairs a bag's messages into [`Frame`]s.
#[derive(Debug)]
pub struct Assembler {
    topics: Topics,
    /// Whether the bag has the confidence topic (then every frame waits for it).
    with_confidence: bool,
    depth: VecDeque<Pending>,
    segmentation: VecDeque<Pending>,
    confidence: VecDeque<Pending>,
    camera_info: VecDeque<Pending<CameraInfo>>,
    /// `PoseStamped` poses, oldest first.
    poses: VecDeque<(u64, PlanarPose)>,
    tf: Tf,
    map: Option<OccupancyGrid>,
    /// The last stamp per topic (a stamp going backwards is a fault).
    last_stamp: BTreeMap<String, u64>,
    /// The latest log time read: a frame is complete once the bag is read a tolerance past
    /// its images' log times (its pose, map and camera info, logged about then in any order,
    /// have been read too).
    read_to_ns: u64,
    /// Every message skipped so far.
    pub faults: Vec<Fault>,
}

/// How many images of one topic wait for a partner before the oldest is given up.
const MAX_PENDING: usize = 8;

impl Assembler {
    /// An assembler for `topics`; `with_confidence`: the bag has the confidence topic.
    pub fn new(topics: Topics, with_confidence: bool) -> Assembler {
        Assembler {
            topics,
            with_confidence,
            depth: VecDeque::new(),
            segmentation: VecDeque::new(),
            confidence: VecDeque::new(),
            camera_info: VecDeque::new(),
            poses: VecDeque::new(),
            tf: Tf::default(),
            map: None,
            last_stamp: BTreeMap::new(),
            read_to_ns: 0,
            faults: Vec::new(),
        }
    }

    /// The topics it reads.
    pub fn topics(&self) -> &Topics {
        &self.topics
    }

    /// Whether `topic` is one it reads.
    pub fn reads(&self, topic: &str) -> bool {
        let t = &self.topics;
        let pose = match &t.pose {
            PoseSource::Topic(p) => topic == p,
            PoseSource::Tf { topic: tf, .. } => topic == tf || topic == "/tf_static",
        };
        pose || [&t.depth, &t.camera_info, &t.segmentation, &t.map]
            .iter()
            .any(|n| *n == topic)
            || (self.with_confidence && topic == t.confidence)
    }

    fn fault(&mut self, topic: &str, log_time_ns: u64, what: String) {
        self.faults.push(Fault {
            topic: topic.to_owned(),
            log_time_ns,
            what,
        });
    }

    /// A stamp on `topic`: false (and a fault) when it is earlier than the topic's last.
    fn in_order(&mut self, topic: &str, log_time_ns: u64, stamp_ns: u64) -> bool {
        let last = self.last_stamp.get(topic).copied();
        if let Some(last) = last
            && stamp_ns < last
        {
            self.fault(
                topic,
                log_time_ns,
                format!("header stamp {stamp_ns} ns is earlier than the topic's last, {last} ns"),
            );
            return false;
        }
        self.last_stamp.insert(topic.to_owned(), stamp_ns);
        true
    }

    /// Takes one message of the bag (in log-time order); the frames it completes.
    pub fn push(&mut self, topic: &str, log_time_ns: u64, data: &[u8]) -> Vec<Frame> {
        let t = self.topics.clone();
        self.read_to_ns = self.read_to_ns.max(log_time_ns);
        let decoded =
            |what: &'static str| move |e: crate::CdrError| format!("does not decode as {what}: {e}");
        let result: Result<(), String> = (|| {
            if topic == t.depth || topic == t.segmentation || (self.with_confidence && topic == t.confidence)
            {
                let image: Image = crate::decode(data).map_err(decoded("sensor_msgs/Image"))?;
                let stamp = image.header.stamp.as_ns();
                if !self.in_order(topic, log_time_ns, stamp) {
                    return Ok(());
                }
                let pending = Pending {
                    stamp_ns: stamp,
                    log_time_ns,
                    image,
                };
                let queue = if topic == t.depth {
                    &mut self.depth
                } else if topic == t.segmentation {
                    &mut self.segmentation
                } else {
                    &mut self.confidence
                };
                queue.push_back(pending);
                if queue.len() > MAX_PENDING
                    && let Some(old) = queue.pop_front()
                {
                    self.fault(
                        topic,
                        old.log_time_ns,
                        format!(
                            "no partner image within {} ms of its stamp",
                            t.tolerance_ns as f64 / 1e6
                        ),
                    );
                }
            } else if topic == t.camera_info {
                let info: CameraInfo = crate::decode(data).map_err(decoded("sensor_msgs/CameraInfo"))?;
                let stamp = info.header.stamp.as_ns();
                if self.in_order(topic, log_time_ns, stamp) {
                    self.camera_info.push_back(Pending {
                        stamp_ns: stamp,
                        log_time_ns,
                        image: info,
                    });
                    if self.camera_info.len() > MAX_PENDING {
                        self.camera_info.pop_front();
                    }
                }
            } else if topic == t.map {
                let grid: OccupancyGrid = crate::decode(data).map_err(decoded("nav_msgs/OccupancyGrid"))?;
                self.map = Some(grid);
            } else {
                match &t.pose {
                    PoseSource::Topic(p) if topic == p => {
                        let pose: PoseStamped =
                            crate::decode(data).map_err(decoded("geometry_msgs/PoseStamped"))?;
                        let stamp = pose.header.stamp.as_ns();
                        if self.in_order(topic, log_time_ns, stamp) {
                            let p = pose.pose;
                            self.poses.push_back((
                                stamp,
                                PlanarPose {
                                    x: p.position.x,
                                    y: p.position.y,
                                    yaw: p.orientation.yaw(),
                                    z: p.position.z,
                                },
                            ));
                            if self.poses.len() > TF_HISTORY {
                                self.poses.pop_front();
                            }
                        }
                    }
                    PoseSource::Tf { .. } => {
                        let message: TfMessage =
                            crate::decode(data).map_err(decoded("tf2_msgs/TFMessage"))?;
                        self.tf.take(&message, topic == "/tf_static");
                    }
                    PoseSource::Topic(_) => {}
                }
            }
            Ok(())
        })();
        if let Err(what) = result {
            self.fault(topic, log_time_ns, what);
        }
        self.complete(false)
    }

    /// The pose at `stamp_ns`: the one stamped nearest it, of those no later than the
    /// tolerance after it.
    fn pose_at(&self, stamp_ns: u64) -> Option<PlanarPose> {
        let ahead = self.topics.tolerance_ns;
        match &self.topics.pose {
            PoseSource::Topic(_) => nearest(self.poses.iter().copied(), stamp_ns, ahead),
            PoseSource::Tf { parent, child, .. } => self.tf.lookup(parent, child, stamp_ns, ahead),
        }
    }

    /// Every frame whose parts are all here (`finishing`: the bag is over, nothing more
    /// comes).
    fn complete(&mut self, finishing: bool) -> Vec<Frame> {
        let tolerance = self.topics.tolerance_ns;
        let mut out = Vec::new();
        while let (Some(d), Some(s)) = (self.depth.front(), self.segmentation.front()) {
            // (the older of the two fronts has no partner when the other is far past it)
            if d.stamp_ns.abs_diff(s.stamp_ns) > tolerance {
                let (queue, topic) = if d.stamp_ns < s.stamp_ns {
                    (&mut self.depth, self.topics.depth.clone())
                } else {
                    (&mut self.segmentation, self.topics.segmentation.clone())
                };
                if let Some(old) = queue.pop_front() {
                    self.fault(
                        &topic,
                        old.log_time_ns,
                        format!(
                            "no partner image within {} ms of its stamp",
                            tolerance as f64 / 1e6
                        ),
                    );
                }
                continue;
            }
            // (a front whose partner is nearer the other's next image has no partner)
            let nearer = |queue: &VecDeque<Pending>, other: u64, own: u64| {
                queue
                    .get(1)
                    .is_some_and(|n| n.stamp_ns.abs_diff(other) < own.abs_diff(other))
            };
            if nearer(&self.depth, s.stamp_ns, d.stamp_ns)
                || nearer(&self.segmentation, d.stamp_ns, s.stamp_ns)
            {
                let depth_lonely = nearer(&self.depth, s.stamp_ns, d.stamp_ns);
                let (queue, topic) = match depth_lonely {
                    true => (&mut self.depth, self.topics.depth.clone()),
                    false => (&mut self.segmentation, self.topics.segmentation.clone()),
                };
                if let Some(old) = queue.pop_front() {
                    self.fault(&topic, old.log_time_ns, "no partner image of its stamp".into());
                }
                continue;
            }
            let (stamp, log_time) = (d.stamp_ns, d.log_time_ns);
            if !finishing && self.read_to_ns <= d.log_time_ns.max(s.log_time_ns).saturating_add(tolerance) {
                break;
            }
            let mut lonely = Vec::new();
            let confidence = match self.with_confidence {
                true => partner(&mut self.confidence, stamp, tolerance, finishing, |old| {
                    lonely.push(old.log_time_ns)
                }),
                false => Partner::Missing,
            };
            let camera_info = partner(&mut self.camera_info, stamp, tolerance, finishing, |_| {});
            let confidence_topic = self.topics.confidence.clone();
            for at in lonely {
                self.fault(&confidence_topic, at, "no image of its frame".into());
            }
            if matches!(confidence, Partner::Wait) || matches!(camera_info, Partner::Wait) {
                break;
            }
            let (Some(depth), Some(segmentation)) = (self.depth.pop_front(), self.segmentation.pop_front())
            else {
                break;
            };
            let confidence = match confidence {
                Partner::Found => self.confidence.pop_front().map(|c| c.image),
                _ => None,
            };
            let camera_info = match camera_info {
                Partner::Found => self.camera_info.pop_front().map(|c| c.image),
                _ => None,
            };
            let depth_topic = self.topics.depth.clone();
            let Some(camera_info) = camera_info else {
                self.fault(
                    &depth_topic,
                    log_time,
                    format!(
                        "no camera info on {} within {} ms of its stamp: skipped",
                        self.topics.camera_info,
                        tolerance as f64 / 1e6
                    ),
                );
                continue;
            };
            let Some(pose) = self.pose_at(stamp) else {
                self.fault(
                    &depth_topic,
                    log_time,
                    "no robot pose at this frame's stamp yet: skipped".into(),
                );
                continue;
            };
            let camera_z = match &self.topics.pose {
                PoseSource::Tf { parent, .. } => self
                    .tf
                    .lookup(
                        parent,
                        depth.image.header.frame_id.trim_start_matches('/'),
                        stamp,
                        tolerance,
                    )
                    .map(|p| p.z),
                PoseSource::Topic(_) => None,
            };
            out.push(Frame {
                camera_z,
                stamp_ns: stamp,
                log_time_ns: log_time,
                depth: depth.image,
                segmentation: segmentation.image,
                confidence,
                camera_info,
                pose,
                map: self.map.take(),
            });
        }
        out
    }

    /// At the end of the bag: the frames still waiting for a later part go without it, and
    /// what is left has no partner.
    pub fn finish(&mut self) -> Vec<Frame> {
        let frames = self.complete(true);
        let topics = self.topics.clone();
        for (queue, topic) in [
            (std::mem::take(&mut self.depth), &topics.depth),
            (std::mem::take(&mut self.segmentation), &topics.segmentation),
            (std::mem::take(&mut self.confidence), &topics.confidence),
        ] {
            for old in queue {
                self.fault(
                    topic,
                    old.log_time_ns,
                    "no partner image before the end of the bag".into(),
                );
            }
        }
        frames
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{Header, Quaternion, Time, TransformStamped, Vector3};

    const MS: u64 = 1_000_000;

    fn header(stamp_ms: u64, frame: &str) -> Header {
        Header {
            stamp: Time::from_ns(1_000_000_000_000 + stamp_ms * MS),
            frame_id: frame.into(),
        }
    }

    fn image_at(stamp_ms: u64) -> Vec<u8> {
        crate::encode(&Image {
            header: header(stamp_ms, "cam"),
            ..Image::default()
        })
        .unwrap()
    }

    fn tf(stamp_ms: u64, parent: &str, child: &str, x: f64, y: f64, yaw: f64) -> Vec<u8> {
        crate::encode(&TfMessage {
            transforms: vec![TransformStamped {
                header: header(stamp_ms, parent),
                child_frame_id: child.into(),
                transform: Transform {
                    translation: Vector3 { x, y, z: 0.0 },
                    rotation: Quaternion::from_yaw(yaw),
                },
            }],
        })
        .unwrap()
    }

    /// map → odom → base_link composes as rigid planar transforms (closed form).
    #[test]
    fn a_tf_chain_composes() {
        let mut buffer = Tf::default();
        let half_pi = std::f64::consts::FRAC_PI_2;
        for bytes in [
            tf(0, "map", "odom", 1.0, 0.0, half_pi),
            tf(0, "odom", "base_link", 2.0, 0.5, 0.25),
        ] {
            tf_take(&mut buffer, &bytes);
        }
        let pose = buffer.lookup("map", "base_link", u64::MAX, 0).unwrap();
        // odom's x axis is map's y: (2, 0.5) in odom is (-0.5, 2) in map, plus (1, 0)
        assert!(
            (pose.x - 0.5).abs() < 1e-12 && (pose.y - 2.0).abs() < 1e-12,
            "{pose:?}"
        );
        assert!((pose.yaw - (half_pi + 0.25)).abs() < 1e-12);
        assert!(buffer.lookup("map", "camera", u64::MAX, 0).is_none());
        assert_eq!(
            buffer.lookup("map", "map", u64::MAX, 0),
            Some(PlanarPose::default())
        );
        // a later transform of one link is not taken for an earlier time
        tf_take(&mut buffer, &tf(500, "odom", "base_link", 9.0, 9.0, 0.0));
        let at = |ms: u64| 1_000_000_000_000 + ms * MS;
        assert!((buffer.lookup("map", "base_link", at(100), 0).unwrap().x - 0.5).abs() < 1e-12);
        assert!((buffer.lookup("map", "base_link", at(500), 0).unwrap().x - (1.0 - 9.0)).abs() < 1e-12);
        assert!(
            buffer.lookup("map", "base_link", at(0) - 1, 0).is_none(),
            "nothing that early"
        );
    }

    fn tf_take(tf: &mut Tf, bytes: &[u8]) {
        tf.take(&crate::decode(bytes).unwrap(), false);
    }

    fn assembler() -> (Assembler, Topics) {
        let topics = Topics::default();
        (Assembler::new(topics.clone(), false), topics)
    }

    fn info_at(stamp_ms: u64) -> Vec<u8> {
        crate::encode(&CameraInfo {
            header: header(stamp_ms, "cam"),
            ..CameraInfo::default()
        })
        .unwrap()
    }

    /// Depth and segmentation pair by stamp within the tolerance, whatever their order in the
    /// bag, with the camera info of their stamp, once the bag is read past them; one left
    /// without a partner is a fault; so is a frame whose camera info never comes, a stamp
    /// going backwards, and a message that does not decode.
    #[test]
    fn images_pair_by_stamp_and_what_cannot_be_used_is_named() {
        let (mut a, t) = assembler();
        let log = |ms: u64| ms * MS;
        let mut frames = Vec::new();
        frames.extend(a.push("/tf", log(0), &tf(0, "map", "base_link", 1.0, 2.0, 0.5)));
        frames.extend(a.push(&t.depth, log(1), &image_at(0)));
        frames.extend(a.push(&t.segmentation, log(2), &image_at(0)));
        // the camera info of the next frame: frame 0 has none
        frames.extend(a.push(&t.camera_info, log(100), &info_at(100)));
        assert!(frames.is_empty());
        assert_eq!(a.faults.len(), 1);
        assert!(
            a.faults[0].what.contains("no camera info") && a.faults[0].log_time_ns == log(1),
            "{:?}",
            a.faults
        );
        frames.extend(a.push(&t.segmentation, log(101), &image_at(105)));
        frames.extend(a.push(&t.depth, log(102), &image_at(100)));
        assert!(frames.is_empty(), "not complete until the bag is read past it");
        frames.extend(a.push("/tf", log(103), &tf(200, "map", "base_link", 5.0, 5.0, 0.0)));
        assert!(frames.is_empty());
        frames.extend(a.push(&t.depth, log(200), &image_at(200)));
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0].stamp_ns, 1_000_000_000_000 + 100 * MS);
        // (the pose of its stamp, not the later one read since)
        assert_eq!((frames[0].pose.x, frames[0].pose.y), (1.0, 2.0));
        // the depth image at 200 ms has no segmentation within 20 ms
        frames.extend(a.push(&t.segmentation, log(250), &image_at(250)));
        frames.extend(a.push(&t.camera_info, log(251), &info_at(250)));
        frames.extend(a.push(&t.depth, log(252), &image_at(250)));
        frames.extend(a.push(&t.depth, log(300), &image_at(240)));
        frames.extend(a.push(&t.segmentation, log(301), &[0, 1, 0, 0, 9]));
        assert_eq!(frames.len(), 2);
        assert_eq!((frames[1].pose.x, frames[1].pose.y), (5.0, 5.0));
        for (at, what) in [(200, "no partner"), (300, "earlier"), (301, "does not decode")] {
            assert!(
                a.faults
                    .iter()
                    .any(|f| f.log_time_ns == log(at) && f.what.contains(what)),
                "{at}: {:?}",
                a.faults
            );
        }
        // at the end, a frame still waiting for its camera info goes without: a fault
        frames.extend(a.push(&t.depth, log(400), &image_at(400)));
        frames.extend(a.push(&t.segmentation, log(401), &image_at(400)));
        let before = a.faults.len();
        frames.extend(a.finish());
        assert_eq!(frames.len(), 2);
        assert!(
            a.faults[before..]
                .iter()
                .any(|f| f.log_time_ns == log(400) && f.what.contains("no camera info")),
            "{:?}",
            a.faults
        );
    }

    /// With the confidence topic in the bag a frame waits for its confidence image.
    #[test]
    fn a_frame_waits_for_its_confidence() {
        let topics = Topics {
            pose: PoseSource::Topic("/robot_pose".into()),
            ..Topics::default()
        };
        let mut a = Assembler::new(topics.clone(), true);
        let pose = crate::encode(&PoseStamped {
            header: header(0, "map"),
            ..PoseStamped::default()
        })
        .unwrap();
        assert!(a.reads("/robot_pose") && !a.reads("/tf") && a.reads(&topics.confidence));
        let mut frames = a.push(&topics.camera_info, 0, &info_at(0));
        frames.extend(a.push("/robot_pose", 0, &pose));
        frames.extend(a.push(&topics.depth, 1, &image_at(0)));
        frames.extend(a.push(&topics.segmentation, 2, &image_at(0)));
        assert!(frames.is_empty());
        frames.extend(a.push(&topics.confidence, 3, &image_at(1)));
        assert!(frames.is_empty(), "the bag is not read past it yet");
        frames.extend(a.finish());
        assert_eq!(frames.len(), 1);
        assert!(frames[0].confidence.is_some());
        assert!(a.faults.is_empty(), "{:?}", a.faults);
    }
}
