//! `sarex export` and `--foxglove` recordings, on recordings of the default pipeline made here.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Duration;

use sarex_record::read::{read_messages, scan};

use crate::common::{Scratch, p, sarex, sarex_ok};
use crate::common::{assert_clean, wait_bounded};
use crate::pipeline_run::{pipeline, run_command};

/// Runs the default pipeline (seed 1) recording into `dir/<name>.mcap`, with `extra` arguments.
fn record(dir: &Scratch, name: &str, extra: &[&str]) -> PathBuf {
    let _cores = crate::common::recording();
    let file = dir.path(&format!("{name}.mcap"));
    let run_dir = dir.path(&format!("{name}-run"));
    let mut command = run_command(&pipeline("default.toml"), &run_dir);
    command.args(["--seed", "1", "--record"]).arg(&file).args(extra);
    let child = command.spawn().unwrap();
    let pid = child.id();
    let out = wait_bounded(child, Duration::from_secs(240));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_clean(&run_dir, pid);
    file
}

/// A message as the file has it.
#[derive(Debug, PartialEq)]
pub struct Msg {
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

/// Per topic: (schema name, schema encoding, message encoding).
pub type Encodings = BTreeMap<String, (String, String, String)>;

/// Every message per topic, and per topic its encodings.
pub fn messages(path: &Path) -> (BTreeMap<String, Vec<Msg>>, Encodings) {
    let bytes = std::fs::read(path).unwrap();
    let mut by_topic: BTreeMap<String, Vec<Msg>> = BTreeMap::new();
    let mut channels = BTreeMap::new();
    let outcome = read_messages(&bytes, |m| {
        let schema = m.channel.schema.as_ref().unwrap();
        channels.insert(
            m.channel.topic.clone(),
            (
                schema.name.clone(),
                schema.encoding.clone(),
                m.channel.message_encoding.clone(),
            ),
        );
        by_topic.entry(m.channel.topic.clone()).or_default().push(Msg {
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            data: m.data.to_vec(),
        });
        ControlFlow::Continue(())
    });
    assert!(outcome.is_intact(), "{}: {outcome:?}", path.display());
    (by_topic, channels)
}

fn unbase64_len(text: &str) -> usize {
    text.len() / 4 * 3 - text.bytes().rev().take_while(|&b| b == b'=').count()
}

#[test]
fn export_adds_foxglove_channels_and_copies_the_recorded_ones_byte_for_byte() {
    let dir = Scratch::new();
    let input = record(&dir, "run", &[]);
    let view = dir.path("view.mcap");
    let out = sarex_ok(["export", p(&input), "-o", p(&view)]);
    assert!(out.contains("derived Foxglove messages"), "{out}");

    let (original, original_channels) = messages(&input);
    let (exported, channels) = messages(&view);
    assert!(
        original.contains_key("policy.values"),
        "the policy's values are recorded"
    );
    for (topic, msgs) in &original {
        assert_eq!(exported.get(topic), Some(msgs), "{topic} is copied unchanged");
        assert_eq!(channels[topic], original_channels[topic]);
    }
    let schema_of = |topic: &str| channels.get(topic).map(|c| c.0.as_str());
    assert_eq!(schema_of("sensor.map/foxglove"), Some("foxglove.Grid"));
    assert_eq!(schema_of("valuemap.basis/foxglove"), Some("foxglove.Grid"));
    assert_eq!(schema_of("policy.values/foxglove"), Some("foxglove.Grid"));
    assert_eq!(schema_of("sensor.depth/foxglove"), Some("foxglove.RawImage"));
    assert_eq!(
        schema_of("sensor.segmentation/foxglove"),
        Some("foxglove.RawImage")
    );
    for (topic, (_, schema_encoding, encoding)) in &channels {
        if topic.contains('/') {
            assert_eq!(
                (schema_encoding.as_str(), encoding.as_str()),
                ("jsonschema", "json"),
                "{topic}"
            );
            let source = topic.split('/').next().unwrap();
            assert_eq!(
                exported[topic].len(),
                original[source].len(),
                "one {topic} per {source}"
            );
        }
    }

    // The derived messages are consistent with their sources.
    let json = |topic: &str, i: usize| -> serde_json::Value {
        serde_json::from_slice(&exported[topic][i].data).unwrap()
    };
    let map = json("sensor.map/foxglove", 0);
    let cells = (map["column_count"].as_u64().unwrap() * map["row_stride"].as_u64().unwrap()) as usize;
    assert_eq!(unbase64_len(map["data"].as_str().unwrap()), cells);
    let values = json("policy.values/foxglove", 0);
    assert_eq!(values["cell_stride"], 8);
    assert_eq!(
        values["cell_size"], map["cell_size"],
        "placed with the map's geometry"
    );
    assert_eq!(values["pose"], map["pose"]);
    let depth = json("sensor.depth/foxglove", 0);
    let (w, h) = (
        depth["width"].as_u64().unwrap(),
        depth["height"].as_u64().unwrap(),
    );
    assert_eq!(unbase64_len(depth["data"].as_str().unwrap()) as u64, w * h * 2);
    for (i, m) in exported["sensor.depth/foxglove"].iter().enumerate() {
        assert_eq!(
            m.log_time, original["sensor.depth"][i].log_time,
            "same times as the source"
        );
        assert_eq!(m.publish_time, original["sensor.depth"][i].publish_time);
    }

    // the export keeps the attachment and metadata, and `sarex info` reads it
    let info: serde_json::Value = serde_json::from_str(&sarex_ok(["info", "--json", p(&view)])).unwrap();
    assert_eq!(info["attachments"][0]["name"], "pipeline.toml");
    assert_eq!(info["metadata"][0]["name"], "sarex.run");

    // --topics: only those, with their derived channels
    let some = dir.path("some.mcap");
    sarex_ok([
        "export",
        p(&input),
        "-o",
        p(&some),
        "--topics",
        "policy.*,sensor.map",
    ]);
    let (selected, _) = messages(&some);
    let topics: Vec<&str> = selected.keys().map(String::as_str).collect();
    assert_eq!(
        topics,
        [
            "policy.action",
            "policy.action/foxglove",
            "policy.values",
            "policy.values/foxglove",
            "sensor.map",
            "sensor.map/foxglove"
        ]
    );
    let err = sarex([
        "export",
        p(&input),
        "-o",
        p(&dir.path("none.mcap")),
        "--topics",
        "nope.x",
    ]);
    assert!(!err.status.success());
    assert!(String::from_utf8_lossy(&err.stderr).contains("nope.x"));
    assert!(!dir.path("none.mcap").exists());
}

#[test]
fn jsonl_export_has_a_line_per_message_and_no_times_unless_asked() {
    let dir = Scratch::new();
    let input = record(&dir, "a", &[]);
    let lines_path = dir.path("a.jsonl");
    sarex_ok(["export", p(&input), "--jsonl", "-o", p(&lines_path)]);
    let (original, _) = messages(&input);
    let text = std::fs::read_to_string(&lines_path).unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), original.values().map(Vec::len).sum::<usize>());
    for line in &lines {
        let keys: Vec<&str> = line.as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(keys, ["frame", "payload", "sequence", "topic"], "{line}");
    }
    let action = lines.iter().find(|l| l["topic"] == "policy.action").unwrap();
    assert!(action["payload"]["action"].is_u64());
    assert!(!text.contains("origin_ns") && !text.contains("publish_ns"));

    let timed = dir.path("timed.jsonl");
    sarex_ok(["export", p(&input), "--jsonl", "--times", "-o", p(&timed)]);
    let first: serde_json::Value =
        serde_json::from_str(std::fs::read_to_string(&timed).unwrap().lines().next().unwrap()).unwrap();
    assert!(first["log_time_ns"].is_u64());

    // A second run of the same seed exports the same lines topic by topic (the lockstep
    // episode is deterministic and the lines carry no times; how the topics interleave in
    // the file follows arrival at the recorder, which is timing).
    let again = record(&dir, "b", &[]);
    let again_lines = dir.path("b.jsonl");
    sarex_ok(["export", p(&again), "--jsonl", "-o", p(&again_lines)]);
    let by_topic = |text: &str| {
        let mut lines: Vec<(String, String)> = text
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                (v["topic"].as_str().unwrap().to_owned(), l.to_owned())
            })
            .collect();
        lines.sort_by(|a, b| a.0.cmp(&b.0)); // stable: file order within a topic
        lines
    };
    let (a, b) = (
        by_topic(&text),
        by_topic(&std::fs::read_to_string(&again_lines).unwrap()),
    );
    let frames = |lines: &[(String, String)]| -> BTreeMap<String, Vec<u64>> {
        let mut frames: BTreeMap<String, Vec<u64>> = BTreeMap::new();
        for (topic, line) in lines {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            frames
                .entry(topic.clone())
                .or_default()
                .push(v["frame"].as_u64().unwrap());
        }
        frames
    };
    assert_eq!(
        frames(&a),
        frames(&b),
        "the frames of each topic in two runs of seed 1"
    );
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert!(x == y, "two runs of seed 1 differ at a `{}` message", x.0);
    }
}

#[test]
fn a_foxglove_recording_has_the_derived_channels_and_a_truncated_one_exports_its_readable_part() {
    let dir = Scratch::new();
    let input = record(&dir, "fox", &["--record-foxglove", "--no-compression"]);
    let (recorded, channels) = messages(&input);
    assert_eq!(channels["valuemap.basis/foxglove"].0, "foxglove.Grid");
    assert_eq!(channels["sensor.depth/foxglove"].1, "jsonschema");
    assert_eq!(
        recorded["sensor.depth/foxglove"].len(),
        recorded["sensor.depth"].len()
    );

    // cut the file in the middle of its data: the export fails naming the offset, and holds
    // the messages before it
    let bytes = std::fs::read(&input).unwrap();
    let cut = dir.path("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let mut readable = 0u64;
    let outcome = scan(&bytes[..bytes.len() / 2], &mut CountSources(&mut readable));
    let damage = outcome.damage.expect("a cut file is damaged");
    let view = dir.path("cut-view.mcap");
    let err = sarex(["export", p(&cut), "-o", p(&view)]);
    assert!(!err.status.success());
    let stderr = String::from_utf8_lossy(&err.stderr);
    assert!(
        stderr.contains(&format!("damaged at byte {}", damage.offset)),
        "{stderr}"
    );
    // every readable recorded message is exported (the input's derived channels are made
    // again from their sources, not copied)
    let (exported, _) = messages(&view);
    let sources: usize = exported
        .iter()
        .filter(|(t, _)| !t.contains('/'))
        .map(|(_, m)| m.len())
        .sum();
    assert!(
        readable > 0
            && readable
                < recorded
                    .iter()
                    .filter(|(t, _)| !t.contains('/'))
                    .map(|(_, m)| m.len())
                    .sum::<usize>() as u64
    );
    assert_eq!(sources as u64, readable);
    for (topic, msgs) in exported.iter().filter(|(t, _)| !t.contains('/')) {
        assert_eq!(
            msgs[..],
            recorded[topic][..msgs.len()],
            "{topic}: the readable prefix, unchanged"
        );
    }
}

/// Counts the messages of recorded (not derived) channels.
struct CountSources<'a>(&'a mut u64);

impl sarex_record::read::Visitor<'_> for CountSources<'_> {
    fn message(&mut self, message: &sarex_record::read::Message<'_>) -> ControlFlow<()> {
        if !message.channel.topic.contains('/') {
            *self.0 += 1;
        }
        ControlFlow::Continue(())
    }
}

/// A one-bit flip in a chunk's compression name (`zstd` → `zsdd`) loses that chunk's
/// messages: the export keeps the rest, and fails naming the byte and how many were lost.
#[test]
fn a_damaged_compression_name_fails_the_export_with_what_was_lost() {
    let dir = Scratch::new();
    let clean = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/default.mcap")).unwrap();
    let all = read_messages(&clean, |_| ControlFlow::Continue(()));
    let chunks: Vec<usize> = clean
        .windows(4)
        .enumerate()
        .filter(|(_, w)| *w == b"zstd")
        .map(|(i, _)| i)
        .collect();
    assert!(chunks.len() >= 2, "the recording has several zstd chunks");
    let mut damaged = clean.clone();
    damaged[chunks[1] + 2] = b'd'; // `zstd` → `zsdd`
    let file = dir.path("damaged.mcap");
    std::fs::write(&file, &damaged).unwrap();
    let out = dir.path("damaged.jsonl");
    let result = sarex(["export", p(&file), "--jsonl", "-o", p(&out)]);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(!result.status.success(), "exit 0 on a lost chunk: {stderr}");
    assert!(
        stderr.contains("`zsdd`") && stderr.contains("messages") && stderr.contains("are lost"),
        "{stderr}"
    );
    assert!(stderr.contains("at byte"), "{stderr}");
    let lines = std::fs::read_to_string(&out).unwrap().lines().count() as u64;
    assert!(
        lines > 0 && lines < all.messages,
        "{lines} of {} exported",
        all.messages
    );
    // `--keep-going` accepts the partial export: the same lines, the loss still said.
    let kept = dir.path("kept.jsonl");
    let result = sarex(["export", p(&file), "--jsonl", "-o", p(&kept), "--keep-going"]);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning") && stderr.contains("at byte") && stderr.contains("`zsdd`"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read_to_string(&kept).unwrap().lines().count() as u64,
        lines
    );
}

#[test]
fn an_export_takes_a_zstd_level_and_refuses_one_zstd_has_not() {
    let dir = Scratch::new();
    let input = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/default.mcap");
    let (level_1, fast) = (dir.path("level-1.mcap"), dir.path("fast.mcap"));
    sarex_ok(["export", p(&input), "-o", p(&level_1)]);
    sarex_ok(["export", p(&input), "-o", p(&fast), "--compression", "zstd:-5"]);
    assert_eq!(
        messages(&fast),
        messages(&level_1),
        "the same messages at either level"
    );
    let (fast_bytes, level_1_bytes) = (std::fs::read(&fast).unwrap(), std::fs::read(&level_1).unwrap());
    for (path, bytes) in [(&fast, &fast_bytes), (&level_1, &level_1_bytes)] {
        let info = sarex_record::inspect::inspect(path, bytes);
        let names: Vec<&str> = info.compression.iter().map(|c| c.compression.as_str()).collect();
        assert_eq!(names, ["zstd"], "{}", path.display());
    }
    assert!(
        fast_bytes.len() > level_1_bytes.len(),
        "zstd at -5 compresses less than at 1: {} against {} bytes",
        fast_bytes.len(),
        level_1_bytes.len()
    );
    let refused = dir.path("refused.mcap");
    let result = sarex(["export", p(&input), "-o", p(&refused), "--compression", "zstd:99"]);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(!result.status.success(), "{stderr}");
    assert!(
        stderr.contains("`99` is not a zstd level") && stderr.contains("--compression"),
        "{stderr}"
    );
    assert!(!refused.exists(), "nothing written for a refused level");
}
