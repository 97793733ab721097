//! `sarex eval explore` and `sarex learn explore`: the in-process episode is the episode the
//! stage processes run.

use std::time::Duration;

use crate::common::{Scratch, assert_clean, p, run_to_success, sarex_ok, wait_bounded};
use crate::pipeline_run::{pipeline, run_command};

/// Per frame (action, status) of a recording's `policy.action`, via `sarex export --jsonl`.
/// A frame answered twice (a restarted sensor renders its frame again) must be answered the
/// same both times; it counts once.
pub(crate) fn recorded_actions(dir: &Scratch, recording: &std::path::Path) -> Vec<(u64, u64)> {
    let lines = dir.path("actions.jsonl");
    sarex_ok([
        "export",
        p(recording),
        "--jsonl",
        "--topics",
        "policy.action",
        "-o",
        p(&lines),
    ]);
    let text = std::fs::read_to_string(&lines).unwrap();
    let mut by_frame: Vec<(u64, (u64, u64))> = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .map(|v| {
            let payload = &v["payload"];
            (
                v["frame"].as_u64().unwrap(),
                (
                    payload["action"].as_u64().unwrap(),
                    payload["status"].as_u64().unwrap(),
                ),
            )
        })
        .collect();
    by_frame.sort_by_key(|f| f.0);
    by_frame.dedup_by(|later, first| {
        let again = later.0 == first.0;
        assert!(
            !again || later.1 == first.1,
            "frame {} answered twice, differently",
            first.0
        );
        again
    });
    for (k, (frame, _)) in by_frame.iter().enumerate() {
        assert_eq!(*frame, k as u64, "one action per frame, in order");
    }
    by_frame.into_iter().map(|(_, a)| a).collect()
}

/// The (action, status) per frame of the in-process episode of `seed` with the lfd policy.
pub(crate) fn in_process_actions(dir: &Scratch, seed: u64) -> Vec<(u64, u64)> {
    let episodes = dir.path(&format!("episodes-{seed}.jsonl"));
    let s = seed.to_string();
    sarex_ok([
        "eval",
        "explore",
        "--pipeline",
        p(&pipeline("default.toml")),
        "--episodes",
        "1",
        "--first-seed",
        &s,
        "--policies",
        "lfd",
        "--episodes-out",
        p(&episodes),
    ]);
    let text = std::fs::read_to_string(&episodes).unwrap();
    let episode: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    episode["actions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| (a[0].as_u64().unwrap(), a[1].as_u64().unwrap()))
        .collect()
}

/// The process of `stage` once the run in `run_dir` is `frame` frames in (the sensor's
/// restart state says which frame it is at).
fn stage_at_frame(run_dir: &std::path::Path, stage: &str, frame: u64) -> rustix::process::Pid {
    let resume = run_dir.join("sensor.resume.json");
    let start = std::time::Instant::now();
    let frame_now = || -> Option<u64> {
        let state: serde_json::Value = serde_json::from_slice(&std::fs::read(&resume).ok()?).ok()?;
        state["frame"].as_u64()
    };
    while frame_now().is_none_or(|f| f < frame) {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the sensor never reached frame {frame}"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let pid: i32 = std::fs::read_to_string(run_dir.join(format!("{stage}.pid")))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    rustix::process::Pid::from_raw(pid).unwrap()
}

/// The sensor killed (SIGKILL) mid-episode and restarted by the launcher takes up the episode
/// where it was: the run takes the same actions, frame by frame, as the episode undisturbed,
/// its step count is the episode's, not the restart's, and its summary counts both processes.
#[test]
fn a_sensor_killed_mid_episode_is_restarted_into_the_same_episode() {
    let dir = Scratch::new();
    let seed = 3u64;
    let undisturbed = in_process_actions(&dir, seed);
    assert!(undisturbed.len() > 30, "an episode long enough to interrupt");
    let _cores = crate::common::recording();
    let recording = dir.path("run.mcap");
    let run_dir = dir.path("run");
    let mut command = run_command(&pipeline("default.toml"), &run_dir);
    command
        .args(["--seed", &seed.to_string(), "--record"])
        .arg(&recording)
        .args(["--topics", "policy.action"]);
    let child = command.spawn().unwrap();
    // Kill it once it is 20 frames in.
    let victim = stage_at_frame(&run_dir, "sensor", 20);
    rustix::process::kill_process(victim, rustix::process::Signal::KILL).unwrap();
    let (stdout, _) = run_to_success(child, &run_dir, "the sensor killed");
    assert!(stdout.contains("restart"), "the sensor was restarted: {stdout}");
    let sensor = crate::common::summary(&run_dir, "sensor");
    assert_eq!(
        sensor["steps"].as_u64(),
        Some(undisturbed.len() as u64 - 1),
        "{sensor}"
    );
    assert_eq!(recorded_actions(&dir, &recording), undisturbed);
}

#[test]
fn the_in_process_episode_takes_the_actions_of_the_stage_processes() {
    let dir = Scratch::new();
    for seed in [3u64, 4, 7] {
        let in_process = in_process_actions(&dir, seed);
        // Real processes, recorded.
        let _cores = crate::common::recording();
        let recording = dir.path(&format!("run-{seed}.mcap"));
        let run_dir = dir.path(&format!("run-{seed}"));
        let mut command = run_command(&pipeline("default.toml"), &run_dir);
        command
            .args(["--seed", &seed.to_string(), "--record"])
            .arg(&recording)
            .args(["--topics", "policy.action"]);
        let child = command.spawn().unwrap();
        let pid = child.id();
        let out = wait_bounded(child, Duration::from_secs(300));
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert_clean(&run_dir, pid);
        let processes = recorded_actions(&dir, &recording);
        assert!(
            in_process.len() > 5,
            "seed {seed}: a real episode, not an empty one"
        );
        assert_eq!(
            in_process.len(),
            processes.len(),
            "seed {seed}: frames in process and in the pipeline"
        );
        for (frame, (a, b)) in in_process.iter().zip(&processes).enumerate() {
            assert_eq!(a, b, "seed {seed}, frame {frame}: (action, status)");
        }
    }
}

/// The fault table's SIGKILL and SIGSTOP rows: each stage in turn killed mid-episode
/// (lockstep, seed 3) is restarted, or paused for a second and resumed goes on, and the
/// episode completes with the same targets as without the fault.
#[test]
fn each_stage_killed_or_paused_mid_episode_and_the_episode_keeps_its_targets() {
    let dir = Scratch::new();
    let seed = "3";
    let targets = |run_dir: &std::path::Path| -> Vec<String> {
        let semantic = crate::common::summary(run_dir, "semantic");
        let found = semantic["targets_found"].as_array().cloned().unwrap_or_default();
        found
            .iter()
            .map(|t| t["class"].as_str().unwrap_or("").to_owned())
            .collect()
    };
    let run = |name: &str, victim: Option<&str>, pause: bool| -> (std::path::PathBuf, String) {
        let run_dir = dir.path(name);
        let mut command = run_command(&pipeline("default.toml"), &run_dir);
        command.args(["--seed", seed]);
        let child = command.spawn().unwrap();
        if let Some(victim) = victim {
            let pid = stage_at_frame(&run_dir, victim, 20);
            if pause {
                // Paused a second (Ctrl-Z), then resumed (`fg`).
                rustix::process::kill_process(pid, rustix::process::Signal::STOP).unwrap();
                std::thread::sleep(Duration::from_secs(1));
                rustix::process::kill_process(pid, rustix::process::Signal::CONT).unwrap();
            } else {
                rustix::process::kill_process(pid, rustix::process::Signal::KILL).unwrap();
            }
        }
        let (stdout, stderr) = run_to_success(child, &run_dir, &format!("{victim:?}"));
        let sensor = crate::common::summary(&run_dir, "sensor");
        assert_eq!(
            sensor["outcome"], "every target found or declared absent",
            "{victim:?}: {sensor}"
        );
        (run_dir, format!("{stdout}{stderr}"))
    };
    let undisturbed = targets(&run("undisturbed", None, false).0);
    assert_eq!(undisturbed.len(), 2, "{undisturbed:?}");
    for victim in crate::common::STAGES {
        let (run_dir, stdout) = run(&format!("killed-{victim}"), Some(victim), false);
        let restarted = crate::common::summary(&run_dir, victim)["instances"].as_u64();
        assert_eq!(restarted, Some(2), "{victim} was killed and restarted once");
        // (the time to recover is measured, not asserted: the fault table's figure)
        let recovered = stdout
            .lines()
            .find(|l| l.contains(&format!("`{victim}` running again")))
            .unwrap_or_else(|| panic!("{victim}: no recovery said:\n{stdout}"));
        eprintln!("fault table: {victim} killed: {}", recovered.trim());
        assert_eq!(
            targets(&run_dir),
            undisturbed,
            "{victim} killed: the same targets"
        );
    }
    for victim in crate::common::STAGES {
        let (run_dir, stdout) = run(&format!("paused-{victim}"), Some(victim), true);
        let instances = crate::common::summary(&run_dir, victim)["instances"].as_u64();
        assert_eq!(
            instances,
            Some(1),
            "{victim} paused and resumed, not restarted: {stdout}"
        );
        assert_eq!(
            targets(&run_dir),
            undisturbed,
            "{victim} paused: the same targets"
        );
    }
}

/// The fault table's stalled row: the value map stopped (SIGSTOP) past the watchdog's time
/// holds a lockstep episode; the launcher names it as the stage that holds the pipeline, with
/// what it last took on each input, and once resumed the episode completes.
#[test]
fn a_stage_stopped_past_the_watchdog_time_is_named_with_what_it_last_took() {
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    let mut command = run_command(&pipeline("default.toml"), &run_dir);
    command.args(["--seed", "3", "--stall-after", "1.5"]);
    let child = command.spawn().unwrap();
    let victim = stage_at_frame(&run_dir, "valuemap", 20);
    // (once its stats, every 500 ms with its summary, show samples taken)
    let start = std::time::Instant::now();
    let received = || -> Option<u64> {
        let text = std::fs::read(run_dir.join("valuemap.summary.json")).ok()?;
        let summary: serde_json::Value = serde_json::from_slice(&text).ok()?;
        summary["counters"]["received"].as_u64()
    };
    while received().is_none_or(|n| n == 0) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the value map took nothing"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    rustix::process::kill_process(victim, rustix::process::Signal::STOP).unwrap();
    std::thread::sleep(Duration::from_secs(4));
    rustix::process::kill_process(victim, rustix::process::Signal::CONT).unwrap();
    let (stdout, _) = run_to_success(child, &run_dir, "the value map stopped");
    let stall = stdout
        .lines()
        .find(|l| l.contains("stalled: "))
        .unwrap_or_else(|| panic!("no stall said:\n{stdout}"));
    assert!(
        stall.contains("held at `valuemap`: it has sent no stats for"),
        "{stall}"
    );
    // (its inputs in name order, each with the frame it last took: the value map waits for
    // nothing, it is stopped with frame K in hand)
    let taken = stall.split_once("it last took ").expect("its inputs").1;
    let inputs: Vec<&str> = taken
        .split(", `")
        .map(|i| i.trim_start_matches('`').split('`').next().unwrap())
        .collect();
    assert_eq!(inputs, ["depth", "map", "state"], "{stall}");
    assert!(
        taken.contains("(sensor.depth): frame ") && taken.contains("(semantic.state): frame "),
        "{stall}"
    );
    assert_eq!(stdout.matches("stalled: ").count(), 1, "said once:\n{stdout}");
    let sensor = crate::common::summary(&run_dir, "sensor");
    assert_eq!(
        sensor["outcome"], "every target found or declared absent",
        "{sensor}"
    );
}
