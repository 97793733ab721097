//! The live Foxglove view (`--foxglove`), watched by a viewer that is not ours: the Python
//! `websockets` client of `tests/foxglove/client.py`, speaking the Foxglove WebSocket protocol
//! to the Foxglove SDK's server. What it receives is checked against `sarex export` of the
//! same run's recording.
#![cfg(feature = "foxglove")]

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use crate::common::{Scratch, assert_clean, p, sarex_err, sarex_ok, wait_bounded, wait_bounded_named};
use crate::export_cli::messages;

/// The topics the viewer subscribes to.
const WATCHED: [&str; 2] = ["sensor.map/foxglove", "policy.action/foxglove"];

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// The Python that has the client's packages: `SAREX_TEST_PYTHON` (what `.ci/run` sets up);
/// else `python3` if it has them; else a venv the test makes once under the target directory
/// from `tests/foxglove/requirements.txt` (so `cargo test` needs no step of its own). Fails
/// saying how to install the client when none of these works.
fn python() -> String {
    static PYTHON: std::sync::OnceLock<Result<String, String>> = std::sync::OnceLock::new();
    PYTHON
        .get_or_init(find_python)
        .clone()
        .unwrap_or_else(|e| panic!("{e}"))
}

fn find_python() -> Result<String, String> {
    let has_client = |python: &str| {
        Command::new(python)
            .args(["-c", "import websockets"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    let how = "run .ci/run, or `python3 -m venv V && V/bin/pip install -r tests/foxglove/requirements.txt` and set SAREX_TEST_PYTHON=V/bin/python";
    if let Ok(python) = std::env::var("SAREX_TEST_PYTHON") {
        return match has_client(&python) {
            true => Ok(python),
            false => Err(format!(
                "SAREX_TEST_PYTHON={python} lacks the test client's `websockets`: {how}"
            )),
        };
    }
    if has_client("python3") {
        return Ok("python3".into());
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("foxglove-client-venv");
    let python = venv.join("bin/python").to_string_lossy().into_owned();
    if !has_client(&python) {
        let made = Command::new("python3").arg("-m").arg("venv").arg(&venv).output();
        let installed = made.is_ok_and(|o| o.status.success())
            && Command::new(&python)
                .args([
                    "-m",
                    "pip",
                    "install",
                    "--quiet",
                    "--disable-pip-version-check",
                    "-r",
                ])
                .arg(repo("tests/foxglove/requirements.txt"))
                .output()
                .is_ok_and(|o| o.status.success());
        if !installed || !has_client(&python) {
            return Err(format!(
                "could not install the test client's `websockets` into {}: {how}",
                venv.display()
            ));
        }
    }
    Ok(python)
}

/// Lines of `stream`, sent one by one from a thread of their own.
fn lines(stream: impl std::io::Read + Send + 'static) -> Receiver<String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stream).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                return;
            }
        }
    });
    rx
}

/// The first line of `rx` that `wanted` accepts, within `timeout`; every line read goes to `seen`.
fn wait_for<T>(
    rx: &Receiver<String>,
    seen: &mut Vec<String>,
    timeout: Duration,
    wanted: impl Fn(&str) -> Option<T>,
) -> T {
    let end = Instant::now() + timeout;
    loop {
        let left = end.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) => {
                let found = wanted(&line);
                seen.push(line);
                if let Some(found) = found {
                    return found;
                }
            }
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => {
                panic!("not seen within {timeout:?}; the lines:\n{}", seen.join("\n"))
            }
        }
    }
}

#[test]
fn a_viewer_that_is_not_ours_receives_what_the_recording_exports() {
    let python = python();
    let _cores = crate::common::recording();
    let dir = Scratch::new();
    let (run_dir, live) = (dir.path("run"), dir.path("live.mcap"));
    let mut sarex = Command::new(env!("CARGO_BIN_EXE_sarex"))
        .arg("play")
        .arg(repo("recordings/default.mcap"))
        .arg("--pipeline")
        .arg(repo("pipelines/replay.toml"))
        .args(["--start-paused", "--headless", "--run-dir", p(&run_dir)])
        .args(["--record", p(&live), "--foxglove=127.0.0.1:0"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = sarex.id();
    let stderr = lines(sarex.stderr.take().unwrap());
    let mut said = Vec::new();
    let url = wait_for(&stderr, &mut said, Duration::from_secs(60), |line| {
        let rest = line.strip_prefix("[sarex] foxglove: ")?;
        rest.starts_with("ws://")
            .then(|| rest.split_whitespace().next().unwrap().to_owned())
    });

    let mut viewer = Command::new(&python)
        .arg(repo("tests/foxglove/client.py"))
        .arg(&url)
        .args(WATCHED.iter().flat_map(|t| ["--topic", t]))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let received = lines(viewer.stdout.take().unwrap());
    for topic in WATCHED {
        let subscribed = format!("subscribed to {topic}");
        wait_for(&stderr, &mut said, Duration::from_secs(30), |line| {
            line.ends_with(&subscribed).then_some(())
        });
    }
    // Both subscriptions hold: play (what Enter does at a paused start), once the source is
    // up and paused (the launcher starts it last; on a loaded machine after the viewers).
    let pause = run_dir.join("sensor.paused");
    let waiting = std::time::Instant::now();
    while !pause.exists() {
        assert!(
            waiting.elapsed() < Duration::from_secs(60),
            "the replay never paused"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::fs::remove_file(&pause).unwrap();
    // Once the map has arrived, pause again, and let a second viewer subscribe to it: the map
    // is latched, so that viewer is sent it although it was published before it connected.
    let mut viewed = Vec::new();
    wait_for(&received, &mut viewed, Duration::from_secs(60), |line| {
        let message = serde_json::from_str::<serde_json::Value>(line).ok()?;
        (message["op"] == "message" && message["topic"] == WATCHED[0]).then_some(())
    });
    std::fs::write(&pause, b"").unwrap();
    let mut late = Command::new(&python)
        .arg(repo("tests/foxglove/client.py"))
        .arg(&url)
        .args(["--topic", WATCHED[0]])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let late_received = lines(late.stdout.take().unwrap());
    let mut late_viewed = Vec::new();
    wait_for(
        &late_received,
        &mut late_viewed,
        Duration::from_secs(30),
        |line| line.contains(r#""op": "message""#).then_some(()),
    );
    std::fs::remove_file(&pause).unwrap();
    let stdin = sarex.stdin.take();
    let out = wait_bounded(sarex, Duration::from_secs(240));
    drop(stdin);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", said.join("\n"));
    assert_clean(&run_dir, pid);
    for (child, what) in [(viewer, "the viewer"), (late, "the late viewer")] {
        let out = wait_bounded_named(child, Duration::from_secs(30), what);
        assert!(
            out.status.success(),
            "{what}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert!(stdout.contains("foxglove view ws://127.0.0.1:"), "{stdout}");
    let records = parsed(viewed, received);
    let late_records = parsed(late_viewed, late_received);
    let of = |op: &'static str| records.iter().filter(move |r| r["op"] == op);
    let first = |op: &'static str| of(op).next().unwrap_or_else(|| panic!("no {op} in {records:?}"));
    assert_eq!(first("connected")["subprotocol"], "foxglove.sdk.v1");
    let info = first("serverInfo");
    assert_eq!(info["name"], "sarex replay");
    assert!(
        info["metadata"]["fg-library"]
            .as_str()
            .unwrap()
            .starts_with("foxglove-sdk-rust/")
    );

    // The channels advertised are the export's derived channels, with the same schemas, plus
    // the stages' stats; and what arrived on the two watched is what the export derives, byte
    // for byte at the same times.
    let exported = dir.path("exported.mcap");
    sarex_ok(["export", p(&live), "-o", p(&exported)]);
    let (file, encodings) = messages(&exported);
    let advertised: BTreeMap<String, serde_json::Value> = first("advertised")["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["topic"].as_str().unwrap().to_owned(), c.clone()))
        .collect();
    let derived: Vec<&String> = encodings.keys().filter(|t| t.contains('/')).collect();
    let stats: Vec<String> = crate::common::STAGES
        .iter()
        .map(|s| format!("{s}.stats/foxglove"))
        .collect();
    let mut expected: Vec<&String> = derived.iter().copied().chain(&stats).collect();
    expected.sort();
    assert_eq!(advertised.keys().collect::<Vec<_>>(), expected);
    for topic in derived {
        let channel = &advertised[topic];
        let (schema_name, schema_encoding, encoding) = &encodings[topic];
        assert_eq!(channel["encoding"], encoding.as_str(), "{topic}");
        assert_eq!(channel["schemaEncoding"], schema_encoding.as_str(), "{topic}");
        assert_eq!(channel["schemaName"], schema_name.as_str(), "{topic}");
        let source = topic.split('/').next().unwrap();
        assert_eq!(channel["metadata"]["sarex.derived_from"], source, "{topic}");
    }
    for topic in WATCHED {
        let live = messages_on(&records, topic);
        let recorded: Vec<(u64, String)> = file[topic]
            .iter()
            .map(|m| (m.publish_time, String::from_utf8(m.data.clone()).unwrap()))
            .collect();
        assert!(!recorded.is_empty(), "{topic}: nothing exported");
        // (on a machine loaded from outside the view drops by design; the summary says where)
        assert_eq!(
            live.len(),
            recorded.len(),
            "{topic}: every message arrived\n{stdout}"
        );
        for (i, (seen, exported)) in live.iter().zip(&recorded).enumerate() {
            assert_eq!(seen, exported, "{topic} message {i}");
        }
    }
    // The late viewer: the map latched when it subscribed, then any later ones.
    let late = messages_on(&late_records, WATCHED[0]);
    let maps = &file[WATCHED[0]];
    assert!(
        !late.is_empty() && late.len() <= maps.len(),
        "the late viewer's maps: {late:?}"
    );
    for ((seen_at, seen), m) in late.iter().zip(&maps[maps.len() - late.len()..]) {
        assert_eq!((*seen_at, seen.as_bytes()), (m.publish_time, &m.data[..]));
    }
}

/// The viewer's JSON lines: those already read, then the rest until it exited.
fn parsed(read: Vec<String>, rest: Receiver<String>) -> Vec<serde_json::Value> {
    let all = read.into_iter().chain(rest.iter());
    all.map(|l| serde_json::from_str(&l).unwrap()).collect()
}

/// The (log time, payload) of each message a viewer received on `topic`.
fn messages_on(records: &[serde_json::Value], topic: &str) -> Vec<(u64, String)> {
    let on = records
        .iter()
        .filter(|r| r["op"] == "message" && r["topic"] == topic);
    on.map(|m| {
        (
            m["log_time"].as_u64().unwrap(),
            m["payload"].as_str().unwrap().to_owned(),
        )
    })
    .collect()
}

#[test]
fn an_address_in_use_or_malformed_fails_before_any_stage_starts() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let dir = Scratch::new();
    let run_dir = dir.path("run");
    let file = repo("pipelines/default.toml");
    let e = sarex_err([
        "run",
        p(&file),
        "--headless",
        "--run-dir",
        p(&run_dir),
        &format!("--foxglove=127.0.0.1:{port}"),
    ]);
    assert!(
        e.contains(&format!("foxglove: cannot listen on 127.0.0.1:{port}")),
        "{e}"
    );
    for stage in crate::common::STAGES {
        assert!(
            !run_dir.join(format!("{stage}.pid")).exists(),
            "{stage} was started:\n{e}"
        );
    }
    // A bare --foxglove before the file would take the file as its address: said so.
    let e = sarex_err(["run", "--foxglove", p(&file)]);
    assert!(
        e.contains("is not HOST:PORT") && e.contains("--foxglove=HOST:PORT"),
        "{e}"
    );
}
