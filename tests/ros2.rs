//! ROS 2 bags in and out: a recording exported as a bag replays to the same episode; a bag
//! SAREx did not write (`recordings/ros2/`, made by `mcap-ros2-support` from the same
//! recording) replays to the recording's expected outputs; a bag with faults replays to the
//! end with each fault named; `sarex info` names a bag's ROS 2 types.

use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::{Scratch, assert_clean, p, sarex, sarex_ok, wait_bounded};
use crate::replay::{expected, outputs, replay, repo};

/// `sarex export default.mcap --ros2` is a rosbag2 MCAP file of the ROS 2 types, and
/// replaying it gives the recording's semantic states and actions, frame by frame.
#[test]
fn a_recording_exported_as_a_ros_2_bag_replays_to_the_same_episode() {
    let dir = Scratch::new();
    let bag = dir.path("default-ros2.mcap");
    let out = sarex_ok([
        "export",
        p(&repo("recordings/default.mcap")),
        "--ros2",
        "-o",
        p(&bag),
    ]);
    assert!(out.contains("ROS 2 messages"), "{out}");
    let info = sarex_ok(["info", p(&bag)]);
    for text in [
        "Profile:       ros2",
        "sensor_msgs/msg/Image",
        "sensor_msgs/msg/CameraInfo",
        "tf2_msgs/msg/TFMessage",
        "nav_msgs/msg/OccupancyGrid",
        "geometry_msgs/msg/TwistStamped",
        "ros2msg",
    ] {
        assert!(info.contains(text), "no `{text}` in:\n{info}");
    }
    assert!(!info.contains("cannot decode"), "{info}");
    let replayed = replay(&bag, &dir, "from-bag", &[]);
    assert_eq!(
        outputs(&replayed),
        expected(&repo("recordings/default.expected.jsonl")),
        "the exported bag replays to another episode"
    );
}

/// A bag written by a ROS-free writer that is not ours, with ROS's own conventions (the
/// principal point at pixel centres, the camera on `/tf_static`, class names in a labels
/// file), replays to the episode of the recording it was made from.
#[test]
fn a_bag_sarex_did_not_write_replays_to_the_recordings_episode() {
    let dir = Scratch::new();
    let bag = repo("recordings/ros2/default-ros2.mcap");
    let labels = repo("recordings/ros2/labels.json");
    let replayed = replay(&bag, &dir, "external", &["--labels", p(&labels)]);
    assert_eq!(
        outputs(&replayed),
        expected(&repo("recordings/default.expected.jsonl")),
        "{}: replays to another episode than default.mcap's",
        bag.display()
    );
}

/// `faults-ros2.mcap` replays to its end; every message its sidecar says must be skipped is
/// named in the sensor's summary by its topic and log time, and the frames it says must be
/// kept (the 32FC1 one among them) are the frames published.
#[test]
fn a_bag_with_faults_replays_to_the_end_naming_each_fault() {
    let dir = Scratch::new();
    let bag = repo("recordings/ros2/faults-ros2.mcap");
    let _cores = crate::common::recording();
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(repo("recordings/ros2/faults-ros2.json")).unwrap())
            .unwrap();
    let run_dir = dir.path("run");
    let child = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .arg("play")
        .arg(&bag)
        .args(["--as-fast-as-possible", "--headless", "--json", "--labels"])
        .arg(repo("recordings/ros2/labels.json"))
        .arg("--run-dir")
        .arg(&run_dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let result = wait_bounded(child, Duration::from_secs(120));
    let (stdout, stderr) = (
        String::from_utf8_lossy(&result.stdout),
        String::from_utf8_lossy(&result.stderr),
    );
    assert!(result.status.success(), "{stdout}\n{stderr}");
    assert_clean(&run_dir, pid);
    let start = stdout.find('{').expect("a JSON report");
    let report: serde_json::Value = serde_json::from_str(&stdout[start..]).expect("the JSON report");
    let sensor = report["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "sensor")
        .expect("the sensor");
    let summary = &sensor["summary"];
    assert_eq!(summary["outcome"], "end of recording", "{summary}");
    let kept = sidecar["accepted_frames"].as_array().map_or(7, Vec::len) as u64;
    assert_eq!(summary["frames"], kept, "{summary}");
    let faults = summary["bag_faults"]["faults"].as_array().expect("the faults");
    for fault in sidecar["faults"].as_array().unwrap() {
        if fault["expect"] != "skip" {
            continue;
        }
        let at = fault["log_time_ns"].as_u64().unwrap();
        assert!(
            faults.iter().any(|f| f["log_time_ns"] == at),
            "fault `{}` at {at} is not named in {faults:#?}",
            fault["kind"]
        );
        assert!(
            stderr.contains(&at.to_string()),
            "fault at {at} not said:\n{stderr}"
        );
    }
    for f in faults {
        assert!(f["topic"].as_str().is_some_and(|t| t.starts_with('/')), "{f}");
    }
}

/// A labels file that is not a table of names is refused with its path and what is wrong,
/// before any frame.
#[test]
fn a_bad_labels_file_is_named() {
    let dir = Scratch::new();
    let labels = dir.path("labels.json");
    std::fs::write(&labels, r#"{"zero": "cup"}"#).unwrap();
    let out = sarex([
        "play",
        p(&repo("recordings/ros2/default-ros2.mcap")),
        "--as-fast-as-possible",
        "--headless",
        "--labels",
        p(&labels),
        "--run-dir",
        p(&dir.path("run")),
    ]);
    assert!(!out.status.success());
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("labels.json") && text.contains("`zero` is not a class id"),
        "{text}"
    );
    let refused = sarex([
        "play",
        p(&repo("recordings/default.mcap")),
        "--labels",
        p(&labels),
    ]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--labels is for a ROS 2 bag"));
}
