//! Recording, replay and determinism: the bundled recordings replayed through their pipeline
//! give their expected outputs, the same on every run; a swapped policy changes the actions
//! and nothing upstream of it.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::{Scratch, assert_clean, wait_bounded};

/// The topics whose messages the expected files hold.
const OUTPUT_TOPICS: [&str; 2] = ["semantic.state", "policy.action"];

pub(crate) fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// The bundled recordings, each with its expected outputs.
fn bundled() -> Vec<(PathBuf, PathBuf)> {
    let mut found: Vec<(PathBuf, PathBuf)> = std::fs::read_dir(repo("recordings"))
        .expect("recordings/")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .map(|p| {
            let expected = p.with_extension("expected.jsonl");
            (p, expected)
        })
        .collect();
    found.sort();
    found
}

/// The output topics' messages of a recording as the expected files hold them: one JSON value
/// per message, `{"topic", "frame", "sequence", "payload"}`, in file order per topic.
pub(crate) fn outputs(recording: &Path) -> Vec<serde_json::Value> {
    let bytes = std::fs::read(recording).expect("read recording");
    let mut lines = Vec::new();
    let outcome = sarex_record::read::read_messages(&bytes, |m| {
        if OUTPUT_TOPICS.contains(&m.channel.topic.as_str()) {
            let schema = m.channel.schema.as_ref().expect("a schema").name.clone();
            let (header, payload) = sarex_record::codec::decode(&schema, m.data).expect("decodable");
            lines.push(serde_json::json!({
                "topic": m.channel.topic,
                "frame": header.frame,
                "sequence": header.sequence,
                "payload": payload.to_json(),
            }));
        }
        ControlFlow::Continue(())
    });
    assert!(
        outcome.damage.is_none(),
        "{}: {:?}",
        recording.display(),
        outcome.damage
    );
    // (per-topic order is the samples' order; across topics the recorder's drain order)
    lines.sort_by(|a, b| {
        (a["topic"].as_str(), a["sequence"].as_u64()).cmp(&(b["topic"].as_str(), b["sequence"].as_u64()))
    });
    lines
}

pub(crate) fn expected(path: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines: Vec<serde_json::Value> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    lines.sort_by(|a, b| {
        (a["topic"].as_str(), a["sequence"].as_u64()).cmp(&(b["topic"].as_str(), b["sequence"].as_u64()))
    });
    lines
}

/// `sarex play RECORDING --as-fast-as-possible --record OUT` with `extra` arguments; returns
/// OUT.
pub(crate) fn replay(recording: &Path, dir: &Scratch, name: &str, extra: &[&str]) -> PathBuf {
    let _cores = crate::common::recording();
    let out = dir.path(&format!("{name}.mcap"));
    let run_dir = dir.path(&format!("{name}-run"));
    let child = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .arg("play")
        .arg(recording)
        .args(["--as-fast-as-possible", "--headless", "--record"])
        .arg(&out)
        .args(["--record-topics", "semantic.state,policy.action"])
        .arg("--run-dir")
        .arg(&run_dir)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let result = wait_bounded(child, Duration::from_secs(240));
    assert!(
        result.status.success(),
        "sarex play failed\nstdout: {}\nstderr: {}",
        String::from_utf8_lossy(&result.stdout),
        String::from_utf8_lossy(&result.stderr)
    );
    assert_clean(&run_dir, pid);
    out
}

fn by_topic<'a>(lines: &'a [serde_json::Value], topic: &str) -> Vec<&'a serde_json::Value> {
    lines.iter().filter(|l| l["topic"] == topic).collect()
}

#[test]
fn bundled_recordings_are_small_and_each_has_expected_outputs() {
    let recordings = bundled();
    assert!(!recordings.is_empty(), "no recordings in recordings/");
    let mut total = 0;
    for (recording, expected_file) in &recordings {
        total += std::fs::metadata(recording).unwrap().len();
        let expected = expected(expected_file);
        for topic in OUTPUT_TOPICS {
            assert!(
                !by_topic(&expected, topic).is_empty(),
                "{}: no {topic}",
                expected_file.display()
            );
        }
        // The recording was made live; its own outputs are what a replay must reproduce.
        assert_eq!(outputs(recording), expected, "{}", recording.display());
    }
    assert!(total < 20_000_000, "bundled recordings take {total} bytes");
}

#[test]
fn replaying_a_bundled_recording_gives_its_expected_outputs_every_time() {
    for (recording, expected_file) in bundled() {
        let expected = expected(&expected_file);
        let dir = Scratch::new();
        let first = outputs(&replay(&recording, &dir, "first", &[]));
        let second = outputs(&replay(&recording, &dir, "second", &[]));
        assert_eq!(
            first,
            expected,
            "{}: replay differs from the expected outputs",
            recording.display()
        );
        assert_eq!(first, second, "{}: two replays differ", recording.display());
    }
}

#[test]
fn a_swapped_policy_changes_the_actions_and_nothing_upstream() {
    let (recording, expected_file) = bundled().into_iter().next().expect("a bundled recording");
    let expected = expected(&expected_file);
    let dir = Scratch::new();
    let swapped = outputs(&replay(
        &recording,
        &dir,
        "greedy",
        &["--set", "policy.method=\"greedy\""],
    ));
    // The semantic state derives from the recorded frames only: identical.
    assert_eq!(
        by_topic(&swapped, "semantic.state"),
        by_topic(&expected, "semantic.state")
    );
    // The actions come from another policy: some differ.
    let actions = |lines: &[serde_json::Value]| -> Vec<serde_json::Value> {
        by_topic(lines, "policy.action")
            .iter()
            .map(|l| l["payload"].clone())
            .collect()
    };
    let (ours, theirs) = (actions(&swapped), actions(&expected));
    assert!(!ours.is_empty());
    assert_ne!(
        ours, theirs,
        "the greedy policy chose exactly the LfD policy's actions"
    );
}

/// A pacing rate so low that the next frame is due beyond what a clock holds: the replay
/// waits (the run ends on its wall-time limit) instead of panicking and being restarted;
/// `sarex play --rate` refuses such a rate before starting anything.
#[test]
fn a_vanishing_replay_rate_neither_panics_nor_restarts() {
    let (recording, _) = bundled().into_iter().next().expect("a bundled recording");
    let err = crate::common::sarex_err([
        "play",
        recording.to_str().expect("utf-8 path"),
        "--headless",
        "--rate",
        "1e-30",
    ]);
    assert!(err.contains("--rate 1e-30 is not between 1e-6 and 1e6"), "{err}");
    let _cores = crate::common::recording();
    let dir = Scratch::new();
    let run_dir = dir.path("slow-run");
    let child = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .args([
            "run",
            &repo("pipelines/replay.toml").to_string_lossy(),
            "--headless",
        ])
        .args(["--wall-time", "3", "--set", "sensor.replay_rate=5e-324"])
        .arg("--set")
        .arg(format!("sensor.recording=\"{}\"", recording.display()))
        .arg("--run-dir")
        .arg(&run_dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let result = wait_bounded(child, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&result.stderr);
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(stderr.contains("wall time"), "stdout: {stdout}\nstderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    // The report's stage table: `sensor  STATE  RESTARTS ...`; the sensor stopped with the
    // run, never restarted.
    let row: Vec<&str> = stdout
        .lines()
        .map(str::split_whitespace)
        .map(Iterator::collect::<Vec<_>>)
        .find(|t| t.first() == Some(&"sensor") && t.len() > 2)
        .unwrap_or_else(|| panic!("no sensor row in\n{stdout}"));
    assert_eq!((row[1], row[2]), ("stopped", "0"), "{stdout}");
    assert_clean(&run_dir, pid);
}

/// A replay left paused (`--start-paused`) is no stall: the watchdog stays quiet however long
/// the pause, and the replay, resumed, plays to its end.
#[test]
fn a_replay_left_paused_is_not_a_stall() {
    let (recording, _) = bundled().into_iter().next().expect("a bundled recording");
    let _cores = crate::common::recording();
    let dir = Scratch::new();
    let run_dir = dir.path("paused-run");
    let mut child = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .arg("play")
        .arg(&recording)
        .args([
            "--start-paused",
            "--as-fast-as-possible",
            "--headless",
            "--stall-after",
            "1",
        ])
        .arg("--run-dir")
        .arg(&run_dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let pause = run_dir.join("sensor.paused");
    let start = std::time::Instant::now();
    while !crate::common::STAGES
        .iter()
        .all(|s| run_dir.join(format!("{s}.pid")).exists())
    {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the stages never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // Paused three times the watchdog's time, then resumed (what Enter does).
    std::thread::sleep(Duration::from_secs(3));
    assert!(pause.exists(), "the replay is paused");
    std::fs::remove_file(&pause).unwrap();
    let stdin = child.stdin.take();
    let result = wait_bounded(child, Duration::from_secs(120));
    drop(stdin);
    let stdout = String::from_utf8_lossy(&result.stdout);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "{stdout}\n{stderr}");
    assert!(!stdout.contains("stalled"), "a pause said as a stall:\n{stdout}");
    let sensor = crate::common::summary(&run_dir, "sensor");
    assert!(sensor["frames"].as_u64().is_some_and(|n| n > 0), "{sensor}");
    assert_clean(&run_dir, pid);
}
