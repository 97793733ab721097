//! The `replay` source: publishes a recording's sensor topics in place of the simulator.
//!
//! The recorded topics `<stage>.depth`, `.segmentation`, `.pose`, `.map` and `.truth` (this
//! stage's own outputs, under its own name; `replay_topics` narrows them) are published one
//! recorded frame at a time, as frames 0, 1, 2, ... of this run, with fresh origin times. A
//! topic the recording does not hold (the world's truth, in a recording made before it
//! existed or of a real robot) is simply not published.
//!
//! Pacing:
//! - `replay_rate = 0`: as fast as possible, and lossless. With the `action` input connected
//!   (the closed loop), frame k + 1 goes out only once the action for frame k has arrived, so
//!   the slowest stage sets the pace and no queue overflows; this is what makes a replay
//!   deterministic (a frame whose action does not come within [`ACK_TIMEOUT`], e.g. one cut
//!   short by damage to the file, is given up on with a warning). Without it, frames go out
//!   back to back.
//! - `replay_rate = R > 0`: at the recorded log times, R times as fast (1 = real time).
//!
//! A ROS 2 bag (a rosbag2 MCAP file: profile `ros2`, CDR messages) is played the same way,
//! its messages paired into frames by header stamp ([`sarex_record::bag`]; the `ros2_*`
//! parameters name its topics and frames, `labels` its class names): each message that cannot
//! be used is skipped, said on stderr and listed in the summary (`bag_faults`).
//!
//! `start_offset_s` skips the first seconds of the recording; `replay_loop` starts over at
//! the end; `start_paused` waits while `<run-dir>/<stage>.paused` exists (the stage creates it;
//! `sarex play` removes and re-creates it on Enter). The episode ends when an action says
//! every target was found, at the end of the recording (after the last frame's action), or
//! when the step budget is spent.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use sarex_ipc_types::{DepthFrame, OccupancyMap, RobotPose, STATUS_DONE, SegmentationFrame, WorldTruth};
use sarex_record::bag::{BagOptions, BagPlayer, FileChannels};
use sarex_record::codec::Recordable;
use sarex_record::player::{Frame, PlayOptions, Player, ReplaySource};
use sarex_ros2::convert::Labels;
use sarex_ros2::frames::{PoseSource, Topics};
use sarex_stage_runtime::{Flow, Runtime, RuntimeError, StageConfig};

use crate::bridge::Params;

/// How long to wait for the last frame's action at the end of a paced recording.
const LAST_ACTION_WAIT: Duration = Duration::from_secs(2);
/// How long lockstep replay waits for a frame's action before it goes on without it (a frame
/// cut short by damage to the file never gets one).
pub const ACK_TIMEOUT: Duration = Duration::from_secs(10);

/// The pause file of stage `stage`.
pub fn pause_file(run_dir: &std::path::Path, stage: &str) -> PathBuf {
    run_dir.join(format!("{stage}.paused"))
}

/// Runs the replay source.
pub fn run(config: StageConfig, params: &Params) -> Result<(), RuntimeError> {
    let recording = params.recording.as_deref().ok_or_else(|| {
        RuntimeError::Stage(format!(
            "[stages.{}.params]: the replay source needs `recording` (an MCAP file)",
            config.name
        ))
    })?;
    let path = config.resolve(recording);
    if !path.is_file() {
        return Err(RuntimeError::Stage(format!(
            "recording {} does not exist",
            path.display()
        )));
    }
    let max_steps = config.max_steps;
    let pause = pause_file(&config.run_dir, &config.name);
    if params.start_paused {
        std::fs::write(&pause, b"").map_err(|e| RuntimeError::Stage(format!("{}: {e}", pause.display())))?;
    }
    let rate = params.replay_rate;
    let mut rt = Runtime::new(config)?;
    let mut action_in = crate::kind::ACTION.open_optional(&mut rt)?;
    let bag = std::fs::read(&path)
        .map(|bytes| FileChannels::of(&bytes).is_ros2())
        .map_err(|e| RuntimeError::Stage(format!("{}: {e}", path.display())))?;
    let mut player: Box<dyn ReplaySource> = if bag {
        let options = bag_options(&rt.config, params, path.clone())?;
        Box::new(BagPlayer::open(&mut rt, &options)?)
    } else {
        let outputs = [
            ("depth", DepthFrame::TYPE_NAME),
            ("segmentation", SegmentationFrame::TYPE_NAME),
            ("pose", RobotPose::TYPE_NAME),
            ("map", OccupancyMap::TYPE_NAME),
            ("truth", WorldTruth::TYPE_NAME),
        ];
        let options = PlayOptions {
            path: path.clone(),
            start_offset_ns: (params.start_offset_s * 1e9) as u64,
            looped: params.replay_loop,
        };
        Box::new(
            Player::open(&mut rt, &outputs, &params.replay_topics, &options)
                .map_err(|e| RuntimeError::Stage(e.to_string()))?,
        )
    };
    rt.set_summary("outcome", "interrupted".into());
    rt.set_summary("recording", path.display().to_string().into());

    let lockstep = rate == 0.0 && action_in.is_some();
    let mut published = 0u64;
    let mut acked = true; // the last published frame's action has arrived
    let mut clock: Option<(Instant, u64)> = None; // wall time and log time of the pacing start
    let mut ended: Option<Instant> = None;
    let mut sent_at = Instant::now();
    let tick = if rate > 0.0 || action_in.is_none() {
        Duration::from_millis(1)
    } else {
        Duration::from_millis(50)
    };
    rt.run(tick, |rt| {
        if let Some(input) = action_in.as_mut() {
            while let Some(a) = input.receive(rt)? {
                if published > 0 && a.header().frame == published - 1 {
                    acked = true;
                    if a.payload().status == STATUS_DONE {
                        finish(
                            rt,
                            player.as_ref(),
                            published,
                            "every target found or declared absent",
                        );
                        return Ok(Flow::Stop);
                    }
                }
            }
        }
        if let Some(at) = ended {
            if acked || action_in.is_none() || at.elapsed() >= LAST_ACTION_WAIT {
                finish(rt, player.as_ref(), published, "end of recording");
                return Ok(Flow::Stop);
            }
            return Ok(Flow::Continue);
        }
        if lockstep && !acked {
            if sent_at.elapsed() < ACK_TIMEOUT {
                return Ok(Flow::Continue);
            }
            eprintln!(
                "replay: no action for frame {} after {ACK_TIMEOUT:?}: going on without it",
                published - 1
            );
            acked = true;
        }
        if pause.exists() {
            clock = None; // pacing starts over after a pause
            return Ok(Flow::Continue);
        }
        if published >= max_steps {
            finish(rt, player.as_ref(), published, "step budget");
            return Ok(Flow::Stop);
        }
        if rate > 0.0 {
            let Some(log_time) = player.peek_log_time() else {
                ended = Some(Instant::now());
                return Ok(Flow::Continue);
            };
            let (start, log0) = *clock.get_or_insert((Instant::now(), log_time));
            // A very low rate puts the next frame beyond what an `Instant` holds: it is then
            // never due (the run ends on its wall-time limit), rather than a panic.
            let wait_s = log_time.saturating_sub(log0) as f64 / 1e9 / rate;
            let due = Duration::try_from_secs_f64(wait_s)
                .ok()
                .and_then(|wait| start.checked_add(wait));
            if due.is_none_or(|due| Instant::now() < due) {
                return Ok(Flow::Continue);
            }
        }
        match player.publish_frame(rt, published)? {
            Frame::Published { .. } => {
                published += 1;
                sent_at = Instant::now();
                acked = action_in.is_none();
                finish(rt, player.as_ref(), published, "interrupted");
            }
            Frame::End => ended = Some(Instant::now()),
        }
        // As fast as possible without feedback: go straight on to the next frame.
        Ok(Flow::Continue)
    })?;
    let _ = std::fs::remove_file(&pause);
    Ok(())
}

fn finish(rt: &mut Runtime, player: &dyn ReplaySource, frames: u64, outcome: &str) {
    rt.set_summary("outcome", outcome.into());
    rt.set_summary("frames", frames.into());
    rt.set_summary("steps", frames.into());
    rt.set_summary("passes", player.passes().into());
    if !player.notes().is_empty() {
        rt.set_summary("recording_notes", serde_json::json!(player.notes()));
    }
    if let Some((key, value)) = player.summary() {
        rt.set_summary(key, value);
    }
}

/// How to play the ROS 2 bag at `path`, from the `ros2_*` parameters and the labels file.
fn bag_options(config: &StageConfig, params: &Params, path: PathBuf) -> Result<BagOptions, RuntimeError> {
    let classes = sarex_core::generate::vocabulary::Vocabulary::household().class_names();
    let labels = match &params.labels {
        None => Labels::identity(classes.len() as u32),
        Some(file) => {
            let file = config.resolve(file);
            let table = read_labels(&file)?;
            let (labels, unknown) = Labels::new(&table, &classes)
                .map_err(|e| RuntimeError::Stage(format!("{}: {e}", file.display())))?;
            if !unknown.is_empty() {
                eprintln!(
                    "replay: {}: classes SAREx does not know, read as background: {}",
                    file.display(),
                    unknown.join(", ")
                );
            }
            labels
        }
    };
    let pose = match params.ros2_pose_topic.as_str() {
        "" => PoseSource::Tf {
            topic: params.ros2_tf_topic.clone(),
            parent: params.ros2_map_frame.clone(),
            child: params.ros2_robot_frame.clone(),
        },
        topic => PoseSource::Topic(topic.to_owned()),
    };
    Ok(BagOptions {
        path,
        topics: Topics {
            depth: params.ros2_depth_topic.clone(),
            camera_info: params.ros2_camera_info_topic.clone(),
            segmentation: params.ros2_segmentation_topic.clone(),
            confidence: params.ros2_confidence_topic.clone(),
            pose,
            map: params.ros2_map_topic.clone(),
            tolerance_ns: (params.ros2_stamp_tolerance_ms * 1e6) as u64,
        },
        labels,
        camera_height_m: params.camera_height_m,
        start_offset_ns: (params.start_offset_s * 1e9) as u64,
        looped: params.replay_loop,
    })
}

/// A labels file: a JSON array of class names by id, or an object of id → name.
pub fn read_labels(file: &std::path::Path) -> Result<Vec<(u32, String)>, RuntimeError> {
    let fail = |what: String| RuntimeError::Stage(format!("labels {}: {what}", file.display()));
    let text = std::fs::read_to_string(file).map_err(|e| fail(e.to_string()))?;
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| fail(e.to_string()))?;
    match value {
        serde_json::Value::Array(names) => names
            .iter()
            .enumerate()
            .map(|(i, n)| {
                n.as_str()
                    .map(|n| (i as u32, n.to_owned()))
                    .ok_or_else(|| fail(format!("entry {i} is not a class name")))
            })
            .collect(),
        serde_json::Value::Object(table) => table
            .iter()
            .map(|(id, n)| {
                let id: u32 = id
                    .parse()
                    .map_err(|_| fail(format!("`{id}` is not a class id")))?;
                n.as_str()
                    .map(|n| (id, n.to_owned()))
                    .ok_or_else(|| fail(format!("id {id}: not a class name")))
            })
            .collect(),
        _ => Err(fail(
            "expected an array of names or an object of id → name".into(),
        )),
    }
}
