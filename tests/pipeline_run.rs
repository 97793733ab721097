//! `sarex run` and `sarex check` on the bundled pipeline files, with real stage processes.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{STAGES, Scratch, assert_clean, running, summary, wait_bounded};

pub(crate) fn pipeline(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines").join(name)
}

pub(crate) fn run_command(file: &Path, run_dir: &Path) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_sarex"));
    command
        .arg("run")
        .arg(file)
        .arg("--headless")
        .arg("--run-dir")
        .arg(run_dir);
    command.stdout(Stdio::piped()).stderr(Stdio::piped());
    command
}

#[test]
fn the_default_pipeline_runs_an_episode_to_completion_and_finds_its_targets() {
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    let child = run_command(&pipeline("default.toml"), &run_dir).spawn().unwrap();
    let pid = child.id();
    let out = wait_bounded(child, Duration::from_secs(240));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "stdout: {stdout}\nstderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sensor = summary(&run_dir, "sensor");
    assert_eq!(
        sensor["outcome"], "every target found or declared absent",
        "{sensor}"
    );
    // Every target was found (a frame) or declared absent by the value map stage.
    let semantic = summary(&run_dir, "semantic");
    let absent = summary(&run_dir, "valuemap")["absent"].clone();
    let found = semantic["targets_found"].as_array().unwrap();
    assert!(!found.is_empty(), "{semantic}");
    for t in found {
        let declared = absent
            .as_array()
            .unwrap()
            .iter()
            .any(|a| a["class"] == t["class"]);
        assert!(t["frame"].is_u64() || declared, "{t}: {semantic} {absent}");
    }
    for stage in STAGES {
        assert_eq!(summary(&run_dir, stage)["counters"]["malformed"], 0, "{stage}");
    }
    assert_clean(&run_dir, pid);
}

#[test]
fn a_stage_killed_with_sigkill_is_restarted_and_the_episode_still_completes() {
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    let child = run_command(&pipeline("default.toml"), &run_dir).spawn().unwrap();
    let pid = child.id();
    // Kill the adapter as soon as it runs: the episode cannot end without it.
    let pid_file = run_dir.join("adapter.pid");
    let start = Instant::now();
    let victim: i32 = loop {
        if let Some(pid) = std::fs::read_to_string(&pid_file)
            .ok()
            .and_then(|t| t.trim().parse().ok())
        {
            break pid;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the adapter never started"
        );
        std::thread::sleep(Duration::from_millis(1));
    };
    rustix::process::kill_process(
        rustix::process::Pid::from_raw(victim).unwrap(),
        rustix::process::Signal::KILL,
    )
    .unwrap();
    let out = wait_bounded(child, Duration::from_secs(240));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "stdout: {stdout}\nstderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let restarted: i32 = std::fs::read_to_string(&pid_file)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert_ne!(restarted, victim, "a new adapter process wrote its pid");
    assert_eq!(
        summary(&run_dir, "sensor")["outcome"],
        "every target found or declared absent"
    );
    assert_clean(&run_dir, pid);
}

/// `kill -9` of `sarex run`: every stage it started stops on its own (the kernel's SIGTERM on
/// the launcher's death) instead of running on, re-parented, for the rest of its episode.
#[test]
fn the_stages_of_a_launcher_killed_with_sigkill_stop_on_their_own() {
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    let mut command = run_command(&pipeline("default.toml"), &run_dir);
    command.args(["--max-steps", "100000", "--wall-time", "120"]);
    let mut child = command.spawn().unwrap();
    let launcher = child.id();
    let pid_of = |stage: &str| -> Option<i32> {
        let text = std::fs::read_to_string(run_dir.join(format!("{stage}.pid"))).ok()?;
        text.trim().parse().ok()
    };
    let start = Instant::now();
    let stages: Vec<i32> = loop {
        // (the source starts last: once it runs, every stage does)
        let pids: Vec<i32> = STAGES.iter().filter_map(|s| pid_of(s)).collect();
        if pids.len() == STAGES.len() {
            break pids;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the stages never all started"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    std::thread::sleep(Duration::from_millis(500));
    // The run's shared memory is the owner's only: no other user reads or writes its samples.
    let prefix = format!("sx{launcher}_");
    // (checked now, asserted once everything is stopped and removed)
    let modes: Vec<(String, u32)> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| {
            use std::os::unix::fs::PermissionsExt;
            let mode = e.metadata().map_or(0, |m| m.permissions().mode() & 0o777);
            (e.file_name().to_string_lossy().into_owned(), mode)
        })
        .collect();
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let killed = Instant::now();
    // The fault table's bound: no stage alive 2 s after its launcher's death.
    while stages.iter().any(|&pid| running(pid)) && killed.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left: Vec<i32> = stages.iter().copied().filter(|&pid| running(pid)).collect();
    if !left.is_empty() {
        for &pid in &left {
            let _ = rustix::process::kill_process(
                rustix::process::Pid::from_raw(pid).unwrap(),
                rustix::process::Signal::KILL,
            );
        }
        std::thread::sleep(Duration::from_millis(200));
        sarex_stage_runtime::remove_prefixed_entries(&format!("sx{launcher}_"));
        panic!("stages still running 2 s after their launcher died: {left:?}");
    }
    // What only the dead launcher held (its topics' services) and its registry entry stay
    // until the next run starts (another test's run may be that one).
    let prefix = format!("sx{launcher}_");
    let runs = sarex_pipeline::launch::runs_dir();
    let ours = |name: &std::ffi::OsStr| name.to_string_lossy().starts_with(&prefix);
    let entries = || {
        std::fs::read_dir(&runs)
            .unwrap()
            .flatten()
            .filter(|e| ours(&e.file_name()))
            .count()
    };
    // The next run removes what the dead one left: its shared memory and its registry entry.
    let next_dir = dir.path("next");
    let next = run_command(&pipeline("default.toml"), &next_dir)
        .args(["--max-steps", "2"])
        .spawn()
        .unwrap();
    let next_pid = next.id();
    let out = crate::common::wait_bounded(next, Duration::from_secs(120));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_clean(&next_dir, next_pid);
    let left = sarex_stage_runtime::prefixed_entries(&prefix);
    assert!(
        left.is_empty(),
        "the next run left the dead run's files: {left:?}"
    );
    assert_eq!(entries(), 0, "the dead run is dropped from the registry");
    assert_clean(&run_dir, launcher);
    assert!(!modes.is_empty(), "no shared memory of the run found");
    let loose: Vec<&(String, u32)> = modes.iter().filter(|(_, mode)| *mode != 0o600).collect();
    assert!(loose.is_empty(), "not owner-only: {loose:?}");
}

#[test]
fn a_run_past_a_tests_bound_is_stopped_and_leaves_nothing_behind() {
    // What a failing test's overstaying run gets (`wait_or_stop`): stopped as a user would,
    // its stages and shared memory gone when the helper returns.
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    let mut command = run_command(&pipeline("realtime.toml"), &run_dir);
    command.args(["--max-steps", "100000", "--wall-time", "120"]);
    let child = command.spawn().unwrap();
    let launcher = child.id();
    let (out, overstayed) = crate::common::wait_or_stop(child, Duration::from_secs(3));
    assert!(
        overstayed,
        "the run ended within 3 s: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert_clean(&run_dir, launcher);
}

#[test]
fn a_malformed_pipeline_file_fails_check_and_run_with_the_location() {
    let dir = Scratch::new();
    let text = std::fs::read_to_string(pipeline("default.toml"))
        .unwrap()
        .replace("epsilon = 0.01", "epsilonn = 0.01");
    let bad = dir.write("bad.toml", &text);
    let line = text.lines().position(|l| l.starts_with("epsilonn")).unwrap() + 1;
    let check = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .arg("check")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!check.status.success());
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&check.stdout),
        String::from_utf8_lossy(&check.stderr)
    );
    assert!(
        report.contains(&format!("bad.toml:{line}:1")) && report.contains("epsilonn"),
        "{report}"
    );
    assert!(report.contains("did you mean `epsilon`"), "{report}");
    let run_dir = dir.path("run");
    let out = wait_bounded(
        run_command(&bad, &run_dir).spawn().unwrap(),
        Duration::from_secs(60),
    );
    assert!(!out.status.success());
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(report.contains(&format!("bad.toml:{line}:1")), "{report}");
    assert!(!run_dir.join("sensor.pid").exists(), "no stage was started");
}

#[test]
fn every_bundled_pipeline_file_passes_check() {
    for entry in std::fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let out = Command::new(env!("CARGO_BIN_EXE_sarex"))
                .arg("check")
                .arg(&path)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{}: {}",
                path.display(),
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
}

#[test]
fn the_swapped_policy_pipelines_run_side_by_side_without_interfering() {
    let dir = Scratch::new();
    let files = [
        "baseline-greedy.toml",
        "policy-projection.toml",
        "policy-maxent.toml",
    ];
    let runs: Vec<(PathBuf, Child)> = files
        .iter()
        .map(|file| {
            let run_dir = dir.path(file);
            let mut command = run_command(&pipeline(file), &run_dir);
            command.args(["--max-steps", "40"]);
            (run_dir, command.spawn().unwrap())
        })
        .collect();
    for ((run_dir, child), file) in runs.into_iter().zip(files) {
        let pid = child.id();
        let out = wait_bounded(child, Duration::from_secs(240));
        assert!(
            out.status.success(),
            "{file}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let sensor = summary(&run_dir, "sensor");
        let steps = sensor["steps"].as_u64().unwrap();
        assert!(steps <= 40, "{file}: {sensor}");
        assert!(
            summary(&run_dir, "policy")["decisions"].as_u64().unwrap() >= steps,
            "{file}"
        );
        assert_clean(&run_dir, pid);
    }
}

/// `--set policy.budget_ms=…` on the realtime file: with a budget no solve can keep, the
/// run's report says how many decisions were cut at it and how many of those solves went on
/// to the stopping test after their action, the policy's summary counts them among its
/// decisions, and the run ends cleanly.
#[test]
fn a_policy_budget_too_small_for_any_solve_is_reported_with_the_decisions_it_cut() {
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    let mut command = run_command(&pipeline("realtime.toml"), &run_dir);
    command.args(["--max-steps", "30", "--set", "policy.budget_ms=0.0001"]);
    command.args([
        "--set",
        "sensor.world_width=64",
        "--set",
        "sensor.world_height=64",
    ]);
    let child = command.spawn().unwrap();
    let pid = child.id();
    let out = wait_bounded(child, Duration::from_secs(120));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let policy = summary(&run_dir, "policy");
    let (cut, decisions) = (policy["decisions_cut"].as_u64(), policy["decisions"].as_u64());
    assert!(cut.is_some_and(|c| c > 0) && cut <= decisions, "{policy}");
    // Between two frames at 30 Hz a 64² solve has time to finish after its action.
    let after = policy["cut_settled_after"].as_u64();
    assert!(after.is_some_and(|a| a > 0) && after <= cut, "{policy}");
    assert!(policy["sweeps_after_action"].as_u64() >= after, "{policy}");
    let line = format!(
        "decisions cut at the 0.0001 ms budget: {} of {} (their action from values short of the stopping test; {} solved on to it after the action)",
        cut.unwrap(),
        decisions.unwrap(),
        after.unwrap()
    );
    assert!(stdout.contains(&line), "no `{line}` in:\n{stdout}");
    assert_clean(&run_dir, pid);
}

#[test]
fn a_stage_swapped_for_its_own_binary_runs_the_same_episode() {
    // `binary = ...` runs an executable instead of the built-in stage: here the policy
    // crate's own thin binary, which is what a researcher's modified stage would be.
    let dir = Scratch::new();
    let exe_dir = Path::new(env!("CARGO_BIN_EXE_sarex"))
        .parent()
        .unwrap()
        .to_path_buf();
    let policy = exe_dir.join("sarex-policy");
    assert!(
        policy.exists(),
        "{} is built by `cargo test --workspace`",
        policy.display()
    );
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/models");
    let text = std::fs::read_to_string(pipeline("default.toml"))
        .unwrap()
        .replace("\"models/", &format!("\"{}/", models.display()))
        .replace(
            "kind = \"policy\"",
            &format!("kind = \"policy\"\nbinary = \"{}\"", policy.display()),
        );
    let file = dir.write("swapped.toml", &text);
    let run_dir = dir.path("run");
    let child = run_command(&file, &run_dir).spawn().unwrap();
    let pid = child.id();
    let out = wait_bounded(child, Duration::from_secs(240));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(
        summary(&run_dir, "sensor")["outcome"],
        "every target found or declared absent"
    );
    assert_clean(&run_dir, pid);
}

#[test]
fn lockstep_episodes_are_deterministic_and_busy_polling_changes_only_the_timing() {
    // The default pipeline twice, the second with every downstream stage busy-polling:
    // the same seed gives the same episode (steps, end cell, what was found and when).
    let dir = Scratch::new();
    let text = std::fs::read_to_string(pipeline("default.toml")).unwrap();
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/models");
    let busy = text
        .replace("\"models/", &format!("\"{}/", models.display()))
        .replace(
            "restart = \"on-failure\"\n[stages.adapter",
            "restart = \"on-failure\"\nbusy_poll = true\n[stages.adapter",
        )
        .replace("kind = \"policy\"", "kind = \"policy\"\nbusy_poll = true");
    assert_eq!(busy.matches("busy_poll = true").count(), 2);
    let busy_file = dir.write("busy.toml", &busy);
    let mut episodes = Vec::new();
    for (file, name) in [
        (pipeline("default.toml"), "a"),
        (pipeline("default.toml"), "b"),
        (busy_file, "c"),
    ] {
        let run_dir = dir.path(name);
        let out = wait_bounded(
            run_command(&file, &run_dir).spawn().unwrap(),
            Duration::from_secs(240),
        );
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let sensor = summary(&run_dir, "sensor");
        let semantic = summary(&run_dir, "semantic");
        episodes.push((
            sensor["steps"].clone(),
            sensor["end"].clone(),
            semantic["targets_found"].clone(),
        ));
    }
    assert_eq!(episodes[0], episodes[1], "two runs of one seed");
    assert_eq!(episodes[0], episodes[2], "busy polling changes no decision");
}
