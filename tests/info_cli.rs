//! `sarex info` on foreign MCAP files (`record/testdata/`), intact, cut short, and not MCAP.

use std::path::PathBuf;

use sarex_record::read::{ChunkInfo, Visitor};

use crate::common::{Scratch, p, sarex, sarex_ok};

fn testdata(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("record/testdata")
        .join(name)
}

/// Byte offsets of the chunk records of a file.
fn chunk_offsets(bytes: &[u8]) -> Vec<u64> {
    #[derive(Default)]
    struct Chunks(Vec<u64>);
    impl Visitor<'_> for Chunks {
        fn wants_messages(&self) -> bool {
            false
        }
        fn chunk(&mut self, chunk: &ChunkInfo) {
            self.0.push(chunk.offset);
        }
    }
    let mut chunks = Chunks::default();
    sarex_record::read::scan(bytes, &mut chunks);
    chunks.0
}

#[test]
fn intact_file_prints_its_channels_and_exits_zero() {
    let out = sarex_ok(["info", p(&testdata("lz4.mcap"))]);
    assert!(
        out.contains("Messages:      50 (from the summary's statistics)"),
        "{out}"
    );
    assert!(out.contains("Compression:   lz4: "), "{out}");
    let camera = out
        .lines()
        .find(|l| l.contains("/camera"))
        .expect("a /camera row");
    assert!(
        camera.contains("foxglove.CompressedImage") && camera.contains("10.00 Hz"),
        "{camera}"
    );
    assert!(out.contains("`/camera`: sarex cannot decode protobuf"), "{out}");
    assert!(!out.contains("Damage"), "{out}");
}

#[test]
fn json_report_parses_and_names_attachments_and_metadata() {
    let out = sarex_ok(["info", "--json", p(&testdata("unchunked.mcap"))]);
    let json: serde_json::Value = serde_json::from_str(&out).expect("JSON on stdout");
    assert_eq!(json["messages"], 15);
    assert_eq!(json["chunks"], 0);
    assert_eq!(json["attachments"][0]["name"], "pipeline.toml");
    assert_eq!(json["attachments"][0]["media_type"], "application/toml");
    assert_eq!(json["metadata"][0]["keys"], serde_json::json!(["robot", "seed"]));
    assert_eq!(json["channels"][1]["schema_name"], serde_json::Value::Null);
}

#[test]
fn truncated_file_prints_the_readable_part_and_fails_naming_the_offset() {
    let dir = Scratch::new();
    let bytes = std::fs::read(testdata("lz4.mcap")).expect("testdata");
    let offsets = chunk_offsets(&bytes);
    assert!(offsets.len() >= 3, "{offsets:?}");
    let broken = offsets[2];
    let cut = dir.path("cut.mcap");
    std::fs::write(&cut, &bytes[..broken as usize + 20]).expect("write");

    let out = sarex(["info", p(&cut)]);
    assert!(!out.status.success(), "a truncated file must fail");
    let stdout = String::from_utf8(out.stdout).expect("utf-8");
    let stderr = String::from_utf8(out.stderr).expect("utf-8");
    assert!(
        stdout.contains("Compression:   lz4: 2 chunks"),
        "the two whole chunks: {stdout}"
    );
    assert!(stdout.contains("/pose"), "{stdout}");
    assert!(
        stdout.contains(&format!(
            "Damage:        byte {broken}: the file ends inside a chunk record"
        )),
        "{stdout}"
    );
    let messages: u64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("Messages:"))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .expect("a message count");
    assert!(messages > 0 && messages < 50, "{stdout}");
    assert!(stderr.contains(&format!("damaged at byte {broken}")), "{stderr}");
}

#[test]
fn a_file_that_is_not_mcap_is_an_error_without_a_report() {
    let dir = Scratch::new();
    let file = dir.write("notes.mcap", "just some text\n");
    let out = sarex(["info", p(&file)]);
    assert!(!out.status.success());
    assert!(out.stdout.is_empty(), "no report for a file that is not MCAP");
    let stderr = String::from_utf8(out.stderr).expect("utf-8");
    assert!(stderr.contains("not an MCAP file"), "{stderr}");
}
