//! `sarex run --profile`, `sarex profile FILE.mcap` and `sarex profile` attached to a running
//! pipeline, with real stage processes; where an injected delay is attributed.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::common::{Scratch, p, read_json, sarex, sarex_ok, wait_bounded_named};

const STAGES: [&str; 5] = ["sensor", "adapter", "semantic", "valuemap", "policy"];

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// `pipelines/NAME` copied into `dir` as `copy` with its model paths made absolute, after
/// `edit`.
fn pipeline_copy(dir: &Scratch, name: &str, copy: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let models = repo("pipelines/models");
    let text = std::fs::read_to_string(repo("pipelines").join(name))
        .unwrap()
        .replace("\"models/", &format!("\"{}/", models.display()));
    dir.write(copy, &edit(text))
}

fn spawn_run(file: &Path, run_dir: &Path, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_sarex"))
        .arg("run")
        .arg(file)
        .args(["--headless", "--run-dir"])
        .arg(run_dir)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start sarex run")
}

/// Runs `file` to its end with `extra` arguments; insists it succeeded; returns stdout.
fn run_ok(dir: &Scratch, file: &Path, name: &str, extra: &[&str]) -> String {
    let run_dir = dir.path(name);
    let child = spawn_run(file, &run_dir, extra);
    let pid = child.id();
    let out = wait_bounded_named(child, Duration::from_secs(300), "sarex run");
    assert!(
        out.status.success(),
        "sarex run {name} failed\nstdout: {}\nstderr: {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_no_shm_left(pid);
    String::from_utf8(out.stdout).unwrap()
}

/// No shared-memory or iceoryx2 file of the launcher `pid`'s runs (prefix `sx<pid>_`) is left.
fn assert_no_shm_left(pid: u32) {
    let prefix = format!("sx{pid}_");
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            assert!(!name.starts_with(&prefix), "left behind: {dir}/{name}");
        }
    }
}

/// The stage row `name` of a JSON report.
fn stage<'a>(report: &'a Value, name: &str) -> &'a Value {
    report["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("no stage row `{name}` in {report:#}"))
}

fn processing_p50_ms(report: &Value, name: &str) -> f64 {
    stage(report, name)["processing"]["p50_ns"].as_u64().unwrap() as f64 / 1e6
}

fn end_to_end(report: &Value) -> &Value {
    let rows = report["end_to_end"].as_array().unwrap();
    assert_eq!(rows.len(), 1, "{report:#}");
    assert_eq!(rows[0]["topic"], "policy.action");
    &rows[0]
}

#[test]
fn a_delay_injected_into_one_stage_shows_in_that_stages_processing_and_end_to_end_only() {
    // Where the profiler attributes latency, not how fast the machine is: the same episode
    // (same seed) with and without `debug_delay_ms = 20` on the semantic stage.
    let dir = Scratch::new();
    let plain = pipeline_copy(&dir, "default.toml", "plain.toml", |t| t);
    let delayed = pipeline_copy(&dir, "default.toml", "delayed.toml", |t| {
        t.replace("kind = \"semantic\"", "kind = \"semantic\"\ndebug_delay_ms = 20")
    });
    assert_ne!(
        std::fs::read_to_string(&plain).unwrap(),
        std::fs::read_to_string(&delayed).unwrap()
    );
    let mut reports = Vec::new();
    for (file, name) in [(&plain, "plain"), (&delayed, "delayed")] {
        let json = dir.path(&format!("{name}.json"));
        let stdout = run_ok(&dir, file, name, &["--profile", "--profile-json", p(&json)]);
        assert!(
            stdout.contains("latency in ms"),
            "the table follows the run report:\n{stdout}"
        );
        reports.push(read_json(&json));
    }
    let (before, after) = (&reports[0], &reports[1]);
    for name in STAGES {
        let rise = processing_p50_ms(after, name) - processing_p50_ms(before, name);
        if name == "semantic" {
            assert!(rise >= 15.0, "semantic processing p50 rose by {rise:.3} ms only");
        } else {
            assert!(rise.abs() < 10.0, "{name} processing p50 changed by {rise:.3} ms");
        }
    }
    let e2e = |r: &Value| end_to_end(r)["latency"]["p50_ns"].as_u64().unwrap() as f64 / 1e6;
    let rise = e2e(after) - e2e(before);
    assert!(rise >= 15.0, "end-to-end p50 rose by {rise:.3} ms only");
    // Same seed, lockstep: the same episode, so the same number of actions.
    assert_eq!(
        end_to_end(before)["latency"]["count"],
        end_to_end(after)["latency"]["count"]
    );
}

#[test]
fn a_recordings_profile_matches_the_live_profile_of_the_same_run() {
    let _cores = crate::common::recording();
    let dir = Scratch::new();
    let file = pipeline_copy(&dir, "default.toml", "default.toml", |t| t);
    let mcap = dir.path("run.mcap");
    let live = dir.path("live.json");
    let stdout = run_ok(
        &dir,
        &file,
        "run",
        &["--record", p(&mcap), "--profile", "--profile-json", p(&live)],
    );
    assert!(stdout.contains("recorded "), "{stdout}");
    let live = read_json(&live);

    let from_file: Value = serde_json::from_str(&sarex_ok(["profile", p(&mcap), "--json"])).unwrap();
    let names: Vec<&str> = from_file["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names, STAGES,
        "stage names from the recording's pipeline file, in order"
    );
    // The same samples' headers: the same rows, to the nanosecond.
    for key in ["stages", "hops", "end_to_end"] {
        assert_eq!(
            from_file[key], live[key],
            "`{key}` differs between the file and the live run"
        );
    }
    let info: Value = serde_json::from_str(&sarex_ok(["info", p(&mcap), "--json"])).unwrap();
    let actions = info["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == "policy.action")
        .expect("the recording has the actions")["messages"]
        .as_u64()
        .unwrap();
    assert!(actions > 0);
    assert_eq!(end_to_end(&from_file)["latency"]["count"], actions);

    // The table names every stage (both rows), every hop and the end-to-end topic.
    let table = sarex_ok(["profile", p(&mcap)]);
    for name in STAGES {
        for metric in ["queueing", "processing"] {
            let row = table.lines().find(|l| l.starts_with(name) && l.contains(metric));
            assert!(row.is_some(), "no `{name} {metric}` row in\n{table}");
        }
    }
    assert!(table.contains("semantic → valuemap"), "{table}");
    assert!(
        table
            .lines()
            .any(|l| l.starts_with("policy.action") && l.contains("end to end")),
        "{table}"
    );
}

/// Every key of a statistics object (`sarex_profile::Stats`).
const STATS_KEYS: [&str; 8] = [
    "count", "p50_ns", "p90_ns", "p99_ns", "p999_ns", "min_ns", "max_ns", "mean_ns",
];

fn keys(value: &Value) -> Vec<&str> {
    let mut keys: Vec<&str> = value.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort_unstable();
    keys
}

fn sorted<const N: usize>(mut keys: [&str; N]) -> Vec<&str> {
    keys.sort_unstable();
    keys.to_vec()
}

fn assert_report_fields(report: &Value) {
    assert_eq!(
        keys(report),
        sorted([
            "stages",
            "hops",
            "end_to_end",
            "topics",
            "dropped",
            "late",
            "malformed",
            "stale_hops",
            "deadline_ns"
        ])
    );
    let stage = &report["stages"][0];
    assert_eq!(keys(stage), sorted(["stage", "name", "queueing", "processing"]));
    assert_eq!(keys(&stage["processing"]), sorted(STATS_KEYS));
    let hop = &report["hops"][0];
    assert_eq!(
        keys(hop),
        sorted(["from", "from_name", "to", "to_name", "transport"])
    );
    assert_eq!(keys(&hop["transport"]), sorted(STATS_KEYS));
    let e2e = end_to_end(report);
    assert_eq!(keys(e2e), sorted(["topic", "latency", "late"]));
    assert_eq!(
        keys(&report["topics"][0]),
        sorted(["topic", "samples", "dropped", "malformed"])
    );
}

#[test]
fn the_json_report_keeps_its_field_names_and_a_damaged_recording_gives_what_was_readable() {
    let _cores = crate::common::recording();
    let dir = Scratch::new();
    let file = pipeline_copy(&dir, "default.toml", "default.toml", |t| t);
    let mcap = dir.path("run.mcap");
    let live = dir.path("live.json");
    run_ok(
        &dir,
        &file,
        "run",
        &[
            "--max-steps",
            "8",
            "--record",
            p(&mcap),
            "--profile-json",
            p(&live),
        ],
    );
    let live = read_json(&live);
    assert_report_fields(&live);
    assert_eq!(
        live["deadline_ns"],
        Value::Null,
        "a lockstep sensor sets no deadline"
    );
    let whole: Value = serde_json::from_str(&sarex_ok(["profile", p(&mcap), "--json"])).unwrap();
    assert_report_fields(&whole);
    let with_deadline: Value =
        serde_json::from_str(&sarex_ok(["profile", p(&mcap), "--json", "--deadline-ms", "0.5"])).unwrap();
    assert_eq!(with_deadline["deadline_ns"], 500_000);
    let e2e = end_to_end(&with_deadline);
    assert!(e2e["late"].as_u64().unwrap() <= e2e["latency"]["count"].as_u64().unwrap());

    // Cut inside the summary at the end: every message is still readable, and the command
    // says where the file broke and fails.
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = dir.path("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() - 40]).unwrap();
    let out = sarex(["profile", p(&cut), "--json"]);
    assert!(!out.status.success(), "a damaged file fails");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("damaged at byte"), "{stderr}");
    let partial: Value = serde_json::from_slice(&out.stdout).expect("the report is still printed");
    assert_eq!(
        end_to_end(&partial)["latency"]["count"],
        end_to_end(&whole)["latency"]["count"]
    );

    // Plots, SVG and PNG.
    for name in ["plot.svg", "plot.png"] {
        let plot = dir.path(name);
        sarex_ok(["profile", p(&mcap), "--plot", p(&plot)]);
        assert!(std::fs::metadata(&plot).unwrap().len() > 0, "{name} written");
    }
}

#[test]
fn profile_attaches_to_a_running_pipeline_until_the_run_ends() {
    // The realtime pipeline (30 Hz, so the default deadline is its 33.3 ms period) for 150
    // frames, about 5 s: the profiler attaches while it runs and ends with it. The adapter is
    // slowed to 50 ms a frame and its depth queue holds one frame, so frames arriving during
    // the delay overwrite each other and it counts drops, which the profiler takes from its
    // stats.
    let dir = Scratch::new();
    let file = pipeline_copy(&dir, "realtime.toml", "realtime.toml", |t| {
        t.replace(
            "kind = \"segmentation-adapter\"",
            "kind = \"segmentation-adapter\"\ndebug_delay_ms = 50",
        )
        .replace(
            "depth = \"sensor.depth\"",
            "depth = { from = \"sensor.depth\", queue = 1 }",
        )
    });
    let child = spawn_run(&file, &dir.path("run"), &["--max-steps", "150"]);
    let pid = child.id();
    let runs = std::env::temp_dir().join("sarex-runs");
    let start = Instant::now();
    let id = loop {
        // (other runs on this machine may be registered too: ours is the one with our pid)
        let ours = std::fs::read_dir(&runs)
            .into_iter()
            .flatten()
            .flatten()
            .find_map(|e| {
                let manifest: Value = serde_json::from_slice(&std::fs::read(e.path()).ok()?).ok()?;
                (manifest["pid"] == pid).then(|| manifest["id"].as_str().map(str::to_owned))?
            });
        if let Some(id) = ours {
            break id;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the run never registered"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let profiler = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .args(["profile", "--pipeline-run", &id, "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let profiled = wait_bounded_named(profiler, Duration::from_secs(300), "sarex profile");
    let run = wait_bounded_named(child, Duration::from_secs(300), "sarex run");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let stderr = String::from_utf8_lossy(&profiled.stderr);
    assert!(profiled.status.success(), "{stderr}");
    assert!(stderr.contains("the run has ended"), "{stderr}");
    assert!(stderr.contains("frame period (30 Hz)"), "{stderr}");
    let report: Value = serde_json::from_slice(&profiled.stdout).unwrap();
    assert_report_fields(&report);
    assert_eq!(report["deadline_ns"], 33_333_333);
    for name in STAGES {
        assert!(
            stage(&report, name)["processing"]["count"].as_u64().unwrap() > 0,
            "{name}"
        );
    }
    assert!(end_to_end(&report)["latency"]["count"].as_u64().unwrap() > 0);
    let adapter_drops = report["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "adapter (inputs)")
        .map(|t| t["dropped"].as_u64().unwrap());
    assert!(
        adapter_drops.is_some_and(|n| n > 0),
        "no drops of the slowed adapter in {}",
        report["topics"]
    );
    assert_no_shm_left(pid);
}

#[test]
fn bad_profile_arguments_fail_before_anything_runs() {
    let dir = Scratch::new();
    let err = String::from_utf8(sarex(["profile", "x.mcap", "--plot", "out.jpg"]).stderr).unwrap();
    assert!(err.contains(".svg or .png"), "{err}");
    let err = String::from_utf8(sarex(["profile", "x.mcap", "--deadline-ms", "0"]).stderr).unwrap();
    assert!(err.contains("--deadline-ms"), "{err}");
    let text = dir.write("not.mcap", "hello");
    let out = sarex(["profile", p(&text)]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an MCAP file"));
    let out = sarex(["profile", "--pipeline-run", "no-such-run"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no pipeline run `no-such-run`"));
    // (rejected before the launcher starts any stage: no run directory is made)
    let run_dir = dir.path("run");
    let out = sarex([
        "run",
        p(&repo("pipelines/default.toml")),
        "--headless",
        "--run-dir",
        p(&run_dir),
        "--profile-plot",
        "out.gif",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(".svg or .png"));
    assert!(!run_dir.exists());
}
