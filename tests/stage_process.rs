//! A real stage process (`sarex stage semantic`) fed by the test over iceoryx2: malformed
//! samples are counted and dropped and the stage keeps running; a pause and resume
//! (SIGSTOP, SIGCONT) does not end it.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use sarex_ipc_types::{Detection, Detections, SemanticState};
use sarex_stage_runtime::{
    Input, Output, Runtime, StageConfig, Stamp, monotonic_ns, remove_prefixed_entries,
};

use crate::common::{Scratch, signal, summary};

struct Cleanup(String);

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = remove_prefixed_entries(&self.0);
    }
}

fn wait_for(what: &str, timeout: Duration, mut ready: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ready() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Starts stage `index` of the default pipeline as its own process (`sarex stage KIND
/// --config FILE`, the file as the launcher writes it) under `prefix`, in `run_dir`.
fn default_stage(index: usize, kind: &str, prefix: &str, run_dir: &Path) -> std::process::Child {
    let pipeline =
        sarex_pipeline::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/default.toml")).unwrap();
    let place = sarex_pipeline::RunPlace {
        prefix: prefix.to_owned(),
        run_dir: run_dir.to_owned(),
        seed: 1,
        max_steps: 300,
    };
    let configs = sarex_pipeline::resolve::write_stage_configs(&pipeline, &place).unwrap();
    Command::new(env!("CARGO_BIN_EXE_sarex"))
        .args(["stage", kind, "--config"])
        .arg(&configs[index])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// A lockstep sensor whose actions never come (a stage downstream drops every sample, say)
/// says so after its watchdog period instead of waiting mutely, and records where it stalled.
#[test]
fn a_lockstep_sensor_waiting_for_an_action_says_so() {
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    std::fs::create_dir_all(&run_dir).unwrap();
    let prefix = format!("sxw{}_", std::process::id());
    let _cleanup = Cleanup(prefix.clone());
    let child = default_stage(0, "sensor-bridge", &prefix, &run_dir);
    let pid = child.id();
    std::thread::sleep(sarex_sensor_bridge::bridge::WATCHDOG + Duration::from_secs(2));
    signal(pid, rustix::process::Signal::TERM);
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("no action for frame 0 after 5 s"), "{stderr}");
    assert_eq!(summary(&run_dir, "sensor")["stalled_at_frame"], 0);
}

/// Starts the default pipeline's semantic stage as its own process (`sarex stage semantic
/// --config FILE`, the file as the launcher writes it) under `prefix`, in `run_dir`.
fn semantic_stage(prefix: &str, run_dir: &Path) -> std::process::Child {
    default_stage(2, "semantic", prefix, run_dir)
}

/// The test's side of a semantic stage under test: it plays the adapter (publishing on
/// "adapter.detections") and a probe reading "semantic.state".
struct Peers {
    adapter: Runtime,
    out: Output<Detections>,
    probe: Runtime,
    state_in: Input<SemanticState>,
}

impl Peers {
    /// The peers of the semantic stage of run `prefix`, once the stage has started.
    fn around(prefix: &str, run_dir: &Path) -> Peers {
        let mut adapter = Runtime::new(StageConfig::new("adapter", 1, prefix, run_dir.to_owned())).unwrap();
        let out = Output::<Detections>::create(&mut adapter, "detections").unwrap();
        let config =
            StageConfig::new("probe", 9, prefix, run_dir.to_owned()).with_input("state", "semantic.state", 8);
        let mut probe = Runtime::new(config).unwrap();
        let state_in = Input::<SemanticState>::open(&mut probe, "state").unwrap();
        wait_for("the stage to start", Duration::from_secs(20), || {
            run_dir.join("semantic.pid").exists()
        });
        Peers {
            adapter,
            out,
            probe,
            state_in,
        }
    }
}

/// A stage paused and resumed (SIGSTOP then SIGCONT: Ctrl-Z and `fg` in a terminal) takes up
/// where it was: it neither exits nor misses what was sent while it was stopped.
#[test]
fn a_stage_paused_and_resumed_keeps_running_and_takes_what_came_meanwhile() {
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    std::fs::create_dir_all(&run_dir).unwrap();
    let prefix = format!("sxp{}_", std::process::id());
    let _cleanup = Cleanup(prefix.clone());
    let mut child = semantic_stage(&prefix, &run_dir);
    let pid = child.id();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let Peers {
            mut adapter,
            mut out,
            mut probe,
            mut state_in,
        } = Peers::around(&prefix, &run_dir);
        std::thread::sleep(Duration::from_millis(300));
        signal(pid, rustix::process::Signal::STOP);
        std::thread::sleep(Duration::from_millis(500));
        let plate = Detection {
            class_id: 2,
            confidence: 0.9,
            ..Detection::default()
        };
        out.publish(&mut adapter, &Stamp::origin(0, monotonic_ns()), |d| {
            d.set(&[plate])
        })
        .unwrap();
        std::thread::sleep(Duration::from_millis(500));
        signal(pid, rustix::process::Signal::CONT);
        let mut frames = Vec::new();
        wait_for(
            "a state from the frame sent while stopped",
            Duration::from_secs(20),
            || {
                while let Some(s) = state_in.receive(&mut probe).unwrap() {
                    frames.push(s.header().frame);
                }
                !frames.is_empty()
            },
        );
        // and the next frame too, after the resume
        out.publish(&mut adapter, &Stamp::origin(1, monotonic_ns()), |d| {
            d.set(&[plate])
        })
        .unwrap();
        wait_for(
            "a state from the frame sent after the resume",
            Duration::from_secs(20),
            || {
                while let Some(s) = state_in.receive(&mut probe).unwrap() {
                    frames.push(s.header().frame);
                }
                frames.len() >= 2
            },
        );
        assert_eq!(frames, vec![0, 1]);
        assert!(child.try_wait().unwrap().is_none(), "the stage is still running");
    }));
    // (a stage left stopped by a failed assertion is resumed first; iceoryx2 keeps the last
    // signal only, so SIGTERM goes once the SIGCONT has been taken)
    signal(pid, rustix::process::Signal::CONT);
    std::thread::sleep(Duration::from_millis(200));
    signal(pid, rustix::process::Signal::TERM);
    let out = crate::common::wait_bounded_named(child, Duration::from_secs(20), "the semantic stage");
    result.unwrap();
    assert!(
        out.status.success(),
        "the stage exits 0 on SIGTERM: {}",
        out.status
    );
}

#[test]
fn a_malformed_sample_is_counted_and_dropped_and_the_stage_keeps_running() {
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    std::fs::create_dir_all(&run_dir).unwrap();
    let prefix = format!("sxs{}_", std::process::id());
    let _cleanup = Cleanup(prefix.clone());
    let mut child = semantic_stage(&prefix, &run_dir);
    let pid = child.id();
    let result = std::panic::catch_unwind(|| {
        let Peers {
            mut adapter,
            mut out,
            mut probe,
            mut state_in,
        } = Peers::around(&prefix, &run_dir);
        std::thread::sleep(Duration::from_millis(200));
        let bad = Detection {
            class_id: 200,
            confidence: 0.9,
            ..Detection::default()
        }; // 29 classes
        let good = Detection {
            class_id: 2,
            confidence: 0.9,
            ..Detection::default()
        }; // plate
        out.publish(&mut adapter, &Stamp::origin(0, monotonic_ns()), |d| d.set(&[bad]))
            .unwrap();
        out.publish(&mut adapter, &Stamp::origin(1, monotonic_ns()), |d| {
            d.set(&[good])
        })
        .unwrap();
        let mut frames = Vec::new();
        wait_for("a semantic state", Duration::from_secs(20), || {
            while let Some(s) = state_in.receive(&mut probe).unwrap() {
                frames.push(s.header().frame);
            }
            !frames.is_empty()
        });
        assert_eq!(frames, vec![1], "only the valid sample produced a state");
    });
    signal(pid, rustix::process::Signal::TERM);
    let status = child.wait().unwrap();
    result.unwrap();
    assert!(status.success(), "the stage exits 0 on SIGTERM: {status}");
    let summary: serde_json::Value = summary(&run_dir, "semantic");
    assert_eq!(summary["counters"]["malformed"], 1);
    assert_eq!(summary["counters"]["received"], 1);
    assert_eq!(summary["counters"]["published"], 1);
}
