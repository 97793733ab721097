//! The player of a ROS 2 bag: a rosbag2 MCAP file (profile `ros2`, `cdr` messages) replayed
//! as the sensor bridge's frames, in place of a SAREx recording.
//!
//! A reader thread reads the file and pairs its messages into frames ([`sarex_ros2::frames`]:
//! depth and segmentation by header stamp, the camera info, the pose and the map); the stage
//! takes one frame at a time and publishes it as frame `k` of this run, exactly as
//! [`crate::player::Player`] does a SAREx recording's: the depth and segmentation decoded
//! straight into loaned samples, the pose (its grid cell from the map), the map when a new one
//! came. Every message that cannot be used — it does not decode, its data does not match its
//! declared size, its encoding is unknown, its stamp goes backwards, its frame has no camera
//! info or pose — is skipped and kept as a [`Fault`] (topic, log time, what), and the replay
//! goes on.

use std::path::PathBuf;
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, Sender, bounded};
use sarex_ipc_types::{DepthFrame, OccupancyMap, RobotPose, SegmentationFrame};
use sarex_ros2::convert::{self, Labels};
use sarex_ros2::frames::{Assembler, Fault, Frame as BagFrame, Topics};
use sarex_stage_runtime::{Output, Runtime, RuntimeError, Stamp, monotonic_ns};

use crate::player::{Frame, ReplaySource};
use crate::read::read_messages;

/// An MCAP file's profile and channels, from its summary (or, without one, from a full read).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FileChannels {
    /// The header's profile (`ros2` for a rosbag2 bag).
    pub profile: Option<String>,
    /// Every channel.
    pub channels: Vec<std::sync::Arc<crate::read::Channel>>,
}

impl FileChannels {
    /// Reads them from `bytes`.
    pub fn of(bytes: &[u8]) -> FileChannels {
        struct Seen {
            found: FileChannels,
            messages: bool,
        }
        impl crate::read::Visitor<'_> for Seen {
            fn wants_messages(&self) -> bool {
                self.messages
            }
            fn header(&mut self, profile: &str, _: &str) {
                self.found.profile.get_or_insert_with(|| profile.to_owned());
            }
            fn channel(&mut self, channel: &std::sync::Arc<crate::read::Channel>) {
                if !self.found.channels.iter().any(|c| c.id == channel.id) {
                    self.found.channels.push(channel.clone());
                }
            }
        }
        let mut seen = Seen {
            found: FileChannels::default(),
            messages: false,
        };
        crate::read::scan(bytes, &mut seen);
        if seen.found.channels.is_empty() {
            // (no summary: the channels are in the chunks)
            seen.messages = true;
            crate::read::scan(bytes, &mut seen);
        }
        seen.found
    }

    /// Whether this is a ROS 2 bag: the `ros2` profile, or CDR messages.
    pub fn is_ros2(&self) -> bool {
        self.profile.as_deref() == Some(sarex_ros2::PROFILE)
            || self
                .channels
                .iter()
                .any(|c| c.message_encoding == sarex_ros2::MESSAGE_ENCODING)
    }

    /// Whether the file has a channel on `topic`.
    pub fn has(&self, topic: &str) -> bool {
        self.channels.iter().any(|c| c.topic == topic)
    }
}

/// How to play a bag.
#[derive(Debug, Clone)]
pub struct BagOptions {
    /// The bag (one MCAP file).
    pub path: PathBuf,
    /// Its topics and the pairing tolerance.
    pub topics: Topics,
    /// Segmentation ids → SAREx class ids.
    pub labels: Labels,
    /// The camera's height above the floor (m) when `/tf` does not give it.
    pub camera_height_m: f64,
    /// Start this far (ns of log time) into the bag.
    pub start_offset_ns: u64,
    /// Start over at the end.
    pub looped: bool,
}

/// How many faults the summary names one by one.
pub const MAX_LISTED: usize = 1000;

/// What the reader thread hands the stage.
enum Item {
    Frame(Box<BagFrame>),
    Fault(Fault),
    End { notes: Vec<String>, again: bool },
}

/// A bag being played into the sensor bridge's outputs.
pub struct BagPlayer {
    depth: Output<DepthFrame>,
    segmentation: Output<SegmentationFrame>,
    pose: Output<RobotPose>,
    map: Output<OccupancyMap>,
    labels: Labels,
    topics: Topics,
    camera_height_m: f64,
    rx: Receiver<Item>,
    next: Option<Box<BagFrame>>,
    finished: bool,
    reader: Option<JoinHandle<()>>,
    /// The last map published: (width, height, resolution, origin x, origin y), for the cells.
    grid: Option<(u32, u32, f64, f64, f64)>,
    /// Every message skipped so far.
    pub faults: Vec<Fault>,
    notes: Vec<String>,
    passes: u64,
}

impl BagPlayer {
    /// Creates the outputs (`depth`, `segmentation`, `pose`, `map`) and starts reading.
    pub fn open(rt: &mut Runtime, options: &BagOptions) -> Result<BagPlayer, RuntimeError> {
        let depth = Output::create(rt, "depth")?;
        let segmentation = Output::create(rt, "segmentation")?;
        let pose = Output::create(rt, "pose")?;
        let map = Output::create(rt, "map")?;
        let (tx, rx) = bounded::<Item>(16);
        let reading = options.clone();
        let reader = std::thread::Builder::new()
            .name("bag-reader".into())
            .spawn(move || read_passes(&reading, &tx))
            .map_err(|e| RuntimeError::Stage(format!("cannot start the bag reader: {e}")))?;
        Ok(BagPlayer {
            depth,
            segmentation,
            pose,
            map,
            labels: options.labels.clone(),
            topics: options.topics.clone(),
            camera_height_m: options.camera_height_m,
            rx,
            next: None,
            finished: false,
            reader: Some(reader),
            grid: None,
            faults: Vec::new(),
            notes: Vec::new(),
            passes: 0,
        })
    }

    /// Waits for the next frame (taking the faults and notes that come before it).
    fn fill(&mut self) {
        while self.next.is_none() && !self.finished {
            match self.rx.recv() {
                Ok(Item::Frame(frame)) => self.next = Some(frame),
                Ok(Item::Fault(fault)) => self.fault(fault),
                Ok(Item::End { notes, again }) => {
                    self.passes += 1;
                    for note in notes {
                        if !self.notes.contains(&note) {
                            eprintln!("replay: {note}");
                            self.notes.push(note);
                        }
                    }
                    self.finished = !again;
                }
                Err(_) => self.finished = true,
            }
        }
    }

    fn fault(&mut self, fault: Fault) {
        eprintln!(
            "replay: {} at log time {} ns: {}: skipped",
            fault.topic, fault.log_time_ns, fault.what
        );
        self.faults.push(fault);
    }

    /// The faults so far, counted by topic, for the summary.
    pub fn fault_summary(&self) -> serde_json::Value {
        let mut by_topic = std::collections::BTreeMap::<&str, u64>::new();
        for f in &self.faults {
            *by_topic.entry(&f.topic).or_default() += 1;
        }
        // (the first MAX_LISTED faults by name; the counts are of all of them)
        let listed = &self.faults[..self.faults.len().min(MAX_LISTED)];
        serde_json::json!({ "count": self.faults.len(), "by_topic": by_topic, "faults": listed })
    }

    /// Publishes one frame as frame `k`; `Err(fault)` when a part does not convert (nothing of
    /// the frame is published then).
    fn publish(
        &mut self,
        rt: &mut Runtime,
        k: u64,
        frame: &BagFrame,
    ) -> Result<Result<(), Fault>, RuntimeError> {
        let topics = self.topics.clone();
        let fault = |topic: &str, what: String| Fault {
            topic: topic.to_owned(),
            log_time_ns: frame.log_time_ns,
            what,
        };
        let intrinsics = match convert::intrinsics(&frame.camera_info) {
            Ok(i) => i,
            Err(e) => return Ok(Err(fault(&topics.camera_info, e.to_string()))),
        };
        let mut map = None;
        if let Some(grid) = &frame.map {
            let mut loaned = self.map.loan_recycled()?;
            if let Err(e) = convert::map(grid, loaned.payload_mut()) {
                return Ok(Err(fault(&topics.map, e.to_string())));
            }
            map = Some(loaned);
        }
        let grid = map.as_mut().map_or(self.grid, |m| {
            let m = m.payload_mut();
            Some((
                m.width,
                m.height,
                f64::from(m.resolution_m),
                f64::from(m.origin_x_m),
                f64::from(m.origin_y_m),
            ))
        });
        let pose = RobotPose {
            x_m: frame.pose.x,
            y_m: frame.pose.y,
            yaw_rad: frame.pose.yaw,
            camera_height_m: frame
                .camera_z
                .filter(|z| *z > 0.0)
                .unwrap_or(self.camera_height_m),
            cell: grid.map_or(0, |(w, h, res, ox, oy)| {
                let index = |v: f64, n: u32| ((v / res).floor().max(0.0) as u32).min(n - 1);
                index(frame.pose.y - oy, h) * w + index(frame.pose.x - ox, w)
            }),
            step: u32::try_from(k).unwrap_or(u32::MAX),
        };
        let mut depth = self.depth.loan_recycled()?;
        if let Err(e) = convert::depth(&frame.depth, &intrinsics, depth.payload_mut()) {
            return Ok(Err(fault(&topics.depth, e.to_string())));
        }
        depth.payload_mut().pose = pose;
        let mut segmentation = self.segmentation.loan_recycled()?;
        if let Err(e) = convert::segmentation(
            &frame.segmentation,
            frame.confidence.as_ref(),
            &self.labels,
            segmentation.payload_mut(),
        ) {
            return Ok(Err(fault(&topics.segmentation, e.to_string())));
        }
        if (frame.segmentation.width, frame.segmentation.height) != (frame.depth.width, frame.depth.height) {
            return Ok(Err(fault(
                &topics.segmentation,
                format!(
                    "the segmentation is {}×{} but the depth image {}×{}",
                    frame.segmentation.width,
                    frame.segmentation.height,
                    frame.depth.width,
                    frame.depth.height
                ),
            )));
        }
        let stamp = Stamp::origin(k, monotonic_ns());
        if let Some(m) = map {
            self.map.send(rt, &stamp, m)?;
            self.grid = grid;
        }
        self.depth.send(rt, &stamp, depth)?;
        self.segmentation.send(rt, &stamp, segmentation)?;
        let mut p = self.pose.loan()?;
        *p.payload_mut() = pose;
        self.pose.send(rt, &stamp, p)?;
        Ok(Ok(()))
    }
}

impl ReplaySource for BagPlayer {
    fn peek_log_time(&mut self) -> Option<u64> {
        self.fill();
        self.next.as_ref().map(|f| f.log_time_ns)
    }

    fn publish_frame(&mut self, rt: &mut Runtime, frame: u64) -> Result<Frame, RuntimeError> {
        loop {
            self.fill();
            let Some(next) = self.next.take() else {
                return Ok(Frame::End);
            };
            match self.publish(rt, frame, &next)? {
                Ok(()) => {
                    return Ok(Frame::Published {
                        messages: 3 + usize::from(next.map.is_some()),
                        log_time: next.log_time_ns,
                    });
                }
                // (a frame that does not convert is skipped: the next one is this frame)
                Err(fault) => self.fault(fault),
            }
        }
    }

    fn passes(&self) -> u64 {
        self.passes
    }

    fn notes(&self) -> &[String] {
        &self.notes
    }

    fn summary(&self) -> Option<(&'static str, serde_json::Value)> {
        Some(("bag_faults", self.fault_summary()))
    }
}

/// What the assembler has for the stage since `reported` of its faults were sent: the new
/// faults, then the frames `done`.
fn news(assembler: &Assembler, reported: &mut usize, done: Vec<BagFrame>) -> Vec<Item> {
    let faults = assembler.faults[*reported..].iter().cloned().map(Item::Fault);
    *reported = assembler.faults.len();
    faults
        .chain(done.into_iter().map(|f| Item::Frame(Box::new(f))))
        .collect()
}

/// The reader thread: passes over the bag, pairing its messages into frames.
fn read_passes(options: &BagOptions, tx: &Sender<Item>) {
    let bytes = match std::fs::read(&options.path) {
        Ok(b) => b,
        Err(e) => {
            let notes = vec![format!("cannot read {}: {e}", options.path.display())];
            let _ = tx.send(Item::End { notes, again: false });
            return;
        }
    };
    let has_confidence = FileChannels::of(&bytes).has(&options.topics.confidence);
    for _pass in 0.. {
        let mut assembler = Assembler::new(options.topics.clone(), has_confidence);
        let mut first_log = None;
        let mut frames = 0u64;
        let mut gone = false;
        let mut reported = 0;
        let send = |items: Vec<Item>, frames: &mut u64| -> bool {
            for item in items {
                if matches!(item, Item::Frame(_)) {
                    *frames += 1;
                }
                if tx.send(item).is_err() {
                    return false;
                }
            }
            true
        };
        let outcome = read_messages(&bytes, |m| {
            if !assembler.reads(&m.channel.topic) {
                return std::ops::ControlFlow::Continue(());
            }
            let first = *first_log.get_or_insert(m.log_time);
            if m.log_time.saturating_sub(first) < options.start_offset_ns {
                return std::ops::ControlFlow::Continue(());
            }
            let done = assembler.push(&m.channel.topic, m.log_time, m.data);
            if !send(news(&assembler, &mut reported, done), &mut frames) {
                gone = true;
                return std::ops::ControlFlow::Break(());
            }
            std::ops::ControlFlow::Continue(())
        });
        if gone {
            return;
        }
        let done = assembler.finish();
        if !send(news(&assembler, &mut reported, done), &mut frames) {
            return;
        }
        let mut notes = crate::player::damage_notes(&options.path, &outcome);
        if frames == 0 {
            notes.push(format!(
                "{}: no frame (depth `{}` with segmentation `{}`) in this bag",
                options.path.display(),
                options.topics.depth,
                options.topics.segmentation
            ));
        }
        let again = options.looped && frames > 0;
        if tx.send(Item::End { notes, again }).is_err() || !again {
            return;
        }
    }
}

impl Drop for BagPlayer {
    fn drop(&mut self) {
        crate::player::stop_reader(&mut self.rx, &mut self.reader);
    }
}
