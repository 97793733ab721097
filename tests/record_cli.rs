//! `sarex run --record`, `sarex record` attached to a running pipeline, and `sarex play` on a
//! damaged recording, with real stage processes.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{STAGES, Scratch, assert_clean, p, sarex, sarex_ok, summary, wait_bounded};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn info(file: &Path) -> serde_json::Value {
    serde_json::from_str(&sarex_ok(["info", p(file), "--json"])).expect("info --json")
}

fn channel<'a>(info: &'a serde_json::Value, topic: &str) -> &'a serde_json::Value {
    info["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == topic)
        .unwrap_or_else(|| panic!("no channel {topic} in {info}"))
}

#[test]
fn run_record_writes_every_sample_of_every_stage_output_with_schemas_and_the_pipeline() {
    let _cores = crate::common::recording();
    let dir = Scratch::new();
    let file = dir.path("run.mcap");
    let run_dir = dir.path("run");
    let child = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .args([
            "run",
            "--headless",
            "--run-dir",
            p(&run_dir),
            "--record",
            p(&file),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let out = wait_bounded(child, Duration::from_secs(240));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("recorded"), "{stdout}");
    assert_clean(&run_dir, pid);

    let info = info(&file);
    assert_eq!(info["summary_present"], true);
    assert!(info["damage"].is_null());
    assert_eq!(info["compression"][0]["compression"], "zstd");
    // Every sample each stage published on its outputs is in the file: the counts match the
    // stages' own counters (the sensor publishes depth, segmentation and pose every frame).
    let sensor: serde_json::Value = summary(&run_dir, "sensor");
    let frames = sensor["frames"].as_u64().unwrap();
    for topic in [
        "sensor.depth",
        "sensor.segmentation",
        "sensor.pose",
        "adapter.detections",
        "policy.action",
    ] {
        let c = channel(&info, topic);
        assert_eq!(c["messages"].as_u64(), Some(frames), "{topic}: {c}");
        assert_eq!(c["message_encoding"], "bincode");
        assert_eq!(c["decoding"], "sarex");
    }
    assert_eq!(
        channel(&info, "sensor.depth")["schema_name"],
        "sarex/DepthFrame/v1"
    );
    let policy_published: u64 = {
        let s: serde_json::Value = summary(&run_dir, "policy");
        s["counters"]["published"].as_u64().unwrap()
    };
    // The action is the policy's metered output; its values go out after each moving decision.
    assert_eq!(
        channel(&info, "policy.action")["messages"].as_u64(),
        Some(policy_published)
    );
    let values = channel(&info, "policy.values")["messages"].as_u64().unwrap();
    assert!(
        (1..=frames).contains(&values),
        "{values} value grids for {frames} frames"
    );
    // Every sample each stage sent is in the file, by the stages' own per-output counts.
    for stage in STAGES {
        let sent = summary(&run_dir, stage)["sent"].as_object().unwrap().clone();
        assert!(!sent.is_empty(), "{stage} sent nothing");
        for (output, n) in sent {
            let topic = format!("{stage}.{output}");
            assert_eq!(channel(&info, &topic)["messages"].as_u64(), n.as_u64(), "{topic}");
        }
    }
    // What a reader needs: the pipeline file and the run.
    assert_eq!(info["attachments"][0]["name"], "pipeline.toml");
    assert_eq!(info["metadata"][0]["name"], "sarex.run");
    for stage in STAGES {
        assert!(
            info["channels"]
                .as_array()
                .unwrap()
                .iter()
                .any(|c| c["topic"].as_str().unwrap().starts_with(stage)),
            "no channel of {stage}"
        );
    }
}

/// A realtime sensor sends the map ahead of its first frame (so the value map has made its
/// part of the basis when the frames start), and not again with frame 0: the recording's
/// first map is published at least `MAP_LEAD` before the first depth frame, and there is one
/// map per `MAP_EVERY` frames, the first included.
#[test]
fn a_realtime_run_sends_its_map_ahead_of_the_first_frame_and_once_for_it() {
    use sarex_sensor_bridge::bridge::{MAP_EVERY, MAP_LEAD};
    let _cores = crate::common::recording();
    let dir = Scratch::new();
    let file = dir.path("realtime.mcap");
    let run_dir = dir.path("run");
    let mut command = crate::pipeline_run::run_command(&repo("pipelines/realtime.toml"), &run_dir);
    command.args(["--max-steps", "40", "--record"]).arg(&file);
    let child = command.spawn().unwrap();
    let pid = child.id();
    let out = wait_bounded(child, Duration::from_secs(240));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_clean(&run_dir, pid);
    let (messages, _) = crate::export_cli::messages(&file);
    let frames = summary(&run_dir, "sensor")["frames"].as_u64().unwrap();
    assert!(frames > MAP_EVERY, "{frames} frames");
    let (maps, depths) = (&messages["sensor.map"], &messages["sensor.depth"]);
    assert_eq!(depths.len() as u64, frames);
    assert_eq!(
        maps.len() as u64,
        frames.div_ceil(MAP_EVERY),
        "maps for {frames} frames"
    );
    let lead = depths[0].publish_time.saturating_sub(maps[0].publish_time);
    assert!(
        lead >= MAP_LEAD.as_nanos() as u64,
        "the map {lead} ns ahead of frame 0"
    );
}

#[test]
fn record_attaches_to_a_running_pipeline_and_ctrl_c_finishes_the_file() {
    let _cores = crate::common::recording();
    let dir = Scratch::new();
    let file = dir.path("attached.mcap");
    let run_dir = dir.path("run");
    // A realtime pipeline that runs long enough to attach to.
    let run = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .args([
            "run",
            p(&repo("pipelines/realtime.toml")),
            "--headless",
            "--max-steps",
            "100000",
        ])
        .args(["--wall-time", "60", "--run-dir", p(&run_dir)])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let run_pid = run.id();
    let manifest = run_dir.join("run.json");
    let start = Instant::now();
    while !manifest.exists() && start.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let id = serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&manifest).unwrap()).unwrap()
        ["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let recorder = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .args([
            "record",
            "-o",
            p(&file),
            "--pipeline-run",
            &id,
            "--topics",
            "sensor.pose,policy.*",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    rustix::process::kill_process(
        rustix::process::Pid::from_child(&recorder),
        rustix::process::Signal::INT,
    )
    .unwrap();
    let out = wait_bounded(recorder, Duration::from_secs(30));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Stop the pipeline too.
    rustix::process::kill_process(
        rustix::process::Pid::from_raw(run_pid as i32).unwrap(),
        rustix::process::Signal::INT,
    )
    .unwrap();
    let _ = wait_bounded(run, Duration::from_secs(30));
    assert_clean(&run_dir, run_pid);

    let info = info(&file);
    assert_eq!(
        info["summary_present"], true,
        "Ctrl-C left an unfinished file: {info}"
    );
    let topics: Vec<&str> = info["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    assert_eq!(topics, ["sensor.pose", "policy.action", "policy.values"]);
    // ~2 s at 30 Hz
    let poses = channel(&info, "sensor.pose")["messages"].as_u64().unwrap();
    assert!(poses >= 10, "{poses} poses in 2 s at 30 Hz");
    assert!(stdout.contains("lost") && !stdout.contains("warning"), "{stdout}");
}

#[test]
fn record_without_a_running_pipeline_says_so_and_unknown_topics_are_listed() {
    let dir = Scratch::new();
    let err =
        String::from_utf8(sarex(["record", "-o", p(&dir.path("x.mcap")), "--pipeline-run", "sx0_0_"]).stderr)
            .unwrap();
    assert!(err.contains("no pipeline run `sx0_0_`"), "{err}");
    let out = sarex([
        "run",
        "--headless",
        "--record",
        p(&dir.path("y.mcap")),
        "--topics",
        "sensor.dpth",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("`sensor.dpth` is not a topic") && err.contains("sensor.depth"),
        "{err}"
    );
}

#[test]
fn play_replays_the_readable_part_of_a_truncated_recording_and_says_where_it_broke() {
    let _cores = crate::common::recording();
    let dir = Scratch::new();
    let bytes = std::fs::read(repo("recordings/default.mcap")).unwrap();
    let cut = dir.path("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let run_dir = dir.path("run");
    let out = sarex([
        "play",
        p(&cut),
        "--as-fast-as-possible",
        "--headless",
        "--run-dir",
        p(&run_dir),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("damaged at byte"), "{stderr}");
    let sensor: serde_json::Value = summary(&run_dir, "sensor");
    let frames = sensor["frames"].as_u64().unwrap();
    // Some frames were readable, not all 19 of the whole recording.
    assert!(frames > 0 && frames < 19, "{sensor}");
    assert_eq!(sensor["outcome"], "end of recording");
}
