//! sarex-record's reading side against real files: foreign files written by another MCAP
//! library (`testdata/`, see `make_foreign.py` for what each holds), and files written here
//! with the `mcap` crate and then truncated or corrupted. Expected counts of damaged files come
//! from the `mcap` crate's own summary and chunk reader, not from the code under test.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::ops::ControlFlow;
use std::path::Path;

use sarex_record::inspect::{self, CountSource, Decoding, FileInfo};
use sarex_record::read::{self, DamageKind, ReadOutcome};

const SECOND: u64 = 1_000_000_000;
const T0: u64 = 1_700_000_000 * SECOND;

fn testdata(name: &str) -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata").join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A message as (topic, sequence, log time, payload).
type Read = (String, u32, u64, Vec<u8>);

/// Every message, and the outcome.
fn all_messages(bytes: &[u8]) -> (Vec<Read>, ReadOutcome) {
    let mut messages = Vec::new();
    let outcome = read::read_messages(bytes, |m| {
        messages.push((m.channel.topic.clone(), m.sequence, m.log_time, m.data.to_vec()));
        ControlFlow::Continue(())
    });
    (messages, outcome)
}

fn of_topic<'a>(
    messages: &'a [(String, u32, u64, Vec<u8>)],
    topic: &str,
) -> Vec<&'a (String, u32, u64, Vec<u8>)> {
    messages.iter().filter(|m| m.0 == topic).collect()
}

fn inspect_testdata(name: &str) -> FileInfo {
    inspect::inspect(Path::new(name), &testdata(name))
}

fn assert_rate(rate: Option<f64>, expected: f64) {
    let rate = rate.expect("a rate");
    assert!((rate - expected).abs() < 1e-9, "rate {rate}, expected {expected}");
}

// ---------------------------------------------------------------------------------------------
// Foreign files

#[test]
fn unchunked_file_with_schemaless_channel_attachments_and_metadata() {
    let info = inspect_testdata("unchunked.mcap");
    assert!(info.is_intact(), "{info}");
    assert_eq!(info.library.as_deref(), Some("make_foreign.py (python mcap)"));
    assert_eq!(info.profile.as_deref(), Some(""));
    assert_eq!(info.chunks, 0);
    assert!(info.compression.is_empty());
    assert_eq!(info.summary_present, Some(true));
    assert_eq!(info.counts_from, CountSource::Summary);
    assert_eq!(info.messages, 15);
    assert_eq!(info.start_ns, Some(T0));
    // The last /chatter message is at 0.9 s; /raw's last at 0.8 s + 1 ns.
    assert_eq!(info.end_ns, Some(T0 + 9 * SECOND / 10));
    assert_eq!(info.duration_ns, 9 * SECOND / 10);

    assert_eq!(info.channels.len(), 2);
    let chatter = &info.channels[0];
    assert_eq!(chatter.topic, "/chatter");
    assert_eq!(chatter.schema_name.as_deref(), Some("Chatter"));
    assert_eq!(chatter.schema_encoding.as_deref(), Some("jsonschema"));
    assert_eq!(chatter.message_encoding, "json");
    assert_eq!(chatter.messages, 10);
    assert_rate(chatter.rate_hz, 10.0);
    assert_eq!(chatter.decoding, Decoding::Json);
    let raw = &info.channels[1];
    assert_eq!(raw.topic, "/raw");
    assert_eq!(raw.schema_name, None);
    assert_eq!(raw.messages, 5);
    assert_rate(raw.rate_hz, 5.0);
    assert_eq!(raw.decoding, Decoding::Json);
    assert!(info.notes.is_empty(), "{:?}", info.notes);

    let attachments: Vec<_> = info
        .attachments
        .iter()
        .map(|a| (a.name.as_str(), a.media_type.as_str(), a.size_bytes))
        .collect();
    assert_eq!(
        attachments,
        [
            ("pipeline.toml", "application/toml", 90),
            ("notes.txt", "text/plain", 12)
        ]
    );
    let metadata: Vec<_> = info
        .metadata
        .iter()
        .map(|m| (m.name.as_str(), m.keys.clone()))
        .collect();
    assert_eq!(
        metadata,
        [
            ("run", vec!["robot".to_string(), "seed".to_string()]),
            ("empty", vec![])
        ]
    );
}

#[test]
fn unchunked_file_messages_in_file_order_with_their_payloads() {
    let bytes = testdata("unchunked.mcap");
    let (messages, outcome) = all_messages(&bytes);
    assert!(outcome.is_intact(), "{outcome:?}");
    assert!(outcome.skipped.is_empty(), "{:?}", outcome.skipped);
    assert_eq!(outcome.messages, 15);
    assert_eq!(messages.len(), 15);
    // The script writes chatter i, and raw i/2 right after every even chatter.
    let order: Vec<(&str, u32)> = messages.iter().take(5).map(|m| (m.0.as_str(), m.1)).collect();
    assert_eq!(
        order,
        [
            ("/chatter", 0),
            ("/raw", 0),
            ("/chatter", 1),
            ("/chatter", 2),
            ("/raw", 1)
        ]
    );
    for (i, m) in of_topic(&messages, "/chatter").into_iter().enumerate() {
        assert_eq!(m.1, i as u32);
        assert_eq!(m.2, T0 + i as u64 * SECOND / 10);
        assert_eq!(
            m.3,
            format!("{{\"seq\":{i},\"text\":\"hello {i}\"}}").into_bytes()
        );
    }
    let raw = of_topic(&messages, "/raw");
    assert_eq!(raw[3].3, b"{\"raw\":3}");
    assert_eq!(raw[3].2, T0 + 6 * SECOND / 10 + 1);

    // Channel details reach the visitor too.
    let mut channels = BTreeMap::new();
    read::read_messages(&bytes, |m| {
        channels
            .entry(m.channel.topic.clone())
            .or_insert_with(|| (**m.channel).clone());
        ControlFlow::Continue(())
    });
    let chatter = &channels["/chatter"];
    assert_eq!(chatter.metadata.get("origin").map(String::as_str), Some("python"));
    let schema = chatter.schema.as_ref().expect("a schema");
    assert!(
        schema.data.starts_with(b"{\"type\": \"object\""),
        "{:?}",
        String::from_utf8_lossy(&schema.data)
    );
    assert!(channels["/raw"].schema.is_none());
}

#[test]
fn attachments_and_metadata_are_read_with_their_content() {
    let bytes = testdata("unchunked.mcap");
    let extras = read::read_attachments_and_metadata(&bytes);
    assert!(extras.outcome.is_intact());
    assert_eq!(extras.outcome.messages, 0, "this scan delivers no messages");
    assert_eq!(extras.attachments.len(), 2);
    let pipeline = &extras.attachments[0];
    assert_eq!(pipeline.name, "pipeline.toml");
    assert_eq!(pipeline.data, "[stages]\n".repeat(10).as_bytes());
    assert_eq!(pipeline.log_time, T0 + SECOND / 2);
    assert_eq!(pipeline.create_time, T0);
    assert_eq!(extras.attachments[1].data, b"foreign file");
    assert_eq!(extras.attachments[1].create_time, 0);
    assert_eq!(extras.metadata.len(), 2);
    let run = &extras.metadata[0];
    assert_eq!(run.name, "run");
    let entries: Vec<_> = run
        .entries
        .iter()
        .map(|(k, v)| (k.as_str(), v.as_str()))
        .collect();
    assert_eq!(entries, [("robot", "sim"), ("seed", "7")]);
    assert!(extras.metadata[1].entries.is_empty());
}

#[test]
fn lz4_file_with_a_protobuf_channel_sarex_cannot_decode() {
    let info = inspect_testdata("lz4.mcap");
    assert!(info.is_intact(), "{info}");
    assert_eq!(info.profile.as_deref(), Some("ros2"));
    assert!(info.chunks > 1, "the script uses a small chunk size");
    assert_eq!(info.compression.len(), 1);
    assert_eq!(info.compression[0].compression, "lz4");
    assert_eq!(info.compression[0].chunks, info.chunks);
    assert!(info.compression[0].supported);
    assert_eq!(info.messages, 50);
    assert_eq!(info.end_ns, Some(T0 + 39 * SECOND / 20));
    let pose = &info.channels[0];
    assert_eq!(
        (pose.topic.as_str(), pose.messages, pose.decoding),
        ("/pose", 30, Decoding::Json)
    );
    assert_rate(pose.rate_hz, 20.0);
    let camera = &info.channels[1];
    assert_eq!(camera.topic, "/camera");
    assert_eq!(camera.schema_name.as_deref(), Some("foxglove.CompressedImage"));
    assert_eq!(camera.schema_encoding.as_deref(), Some("protobuf"));
    assert_eq!(camera.message_encoding, "protobuf");
    assert_eq!(camera.messages, 20);
    assert_rate(camera.rate_hz, 10.0);
    assert_eq!(camera.decoding, Decoding::Unsupported);
    assert_eq!(info.notes, ["`/camera`: sarex cannot decode protobuf"]);

    let (messages, outcome) = all_messages(&testdata("lz4.mcap"));
    assert!(outcome.is_intact());
    assert_eq!(messages.len(), 50);
    let camera = of_topic(&messages, "/camera");
    assert_eq!(camera.len(), 20);
    for (i, m) in camera.iter().enumerate() {
        let mut expected = vec![0x0A, 0x04];
        expected.extend_from_slice(&(i as u32).to_le_bytes());
        expected.extend_from_slice(b"\x12\x03jpg");
        assert_eq!(m.3, expected, "camera frame {i}");
    }
    let pose = of_topic(&messages, "/pose");
    assert_eq!(pose[7].3, b"{\"x\":3.5,\"y\":-7,\"frame\":\"map\"}");
    let times: Vec<u64> = messages.iter().map(|m| m.2).collect();
    assert!(
        times.windows(2).all(|w| w[0] <= w[1]),
        "the script writes in time order"
    );
}

#[test]
fn zstd_file_without_summary_is_counted_by_scanning() {
    let info = inspect_testdata("zstd-nosummary.mcap");
    assert!(info.is_intact(), "{info}");
    assert_eq!(info.summary_present, Some(false));
    assert_eq!(info.counts_from, CountSource::Scan);
    assert_eq!(info.compression.len(), 1);
    assert_eq!(info.compression[0].compression, "zstd");
    assert!(info.chunks > 1);
    assert_eq!(info.messages, 18);
    assert_eq!(
        (info.start_ns, info.end_ns),
        (Some(T0), Some(T0 + 11 * SECOND / 4))
    );
    let scan = &info.channels[0];
    assert_eq!(scan.topic, "/scan");
    assert_eq!(scan.schema_name.as_deref(), Some("sensor_msgs/msg/LaserScan"));
    assert_eq!(scan.schema_encoding.as_deref(), Some("ros2msg"));
    assert_eq!((scan.message_encoding.as_str(), scan.messages), ("cdr", 12));
    assert_rate(scan.rate_hz, 4.0);
    assert_eq!(scan.decoding, Decoding::Unsupported);
    let status = &info.channels[1];
    assert_eq!(
        (status.topic.as_str(), status.messages, status.schema_name.clone()),
        ("/status", 6, None)
    );
    assert_rate(status.rate_hz, 2.0);
    // (a ROS 2 type the replay does not take is named, with what it takes)
    assert_eq!(info.notes.len(), 1);
    assert!(
        info.notes[0].starts_with("`/scan`: sarex cannot decode the ROS 2 type `sensor_msgs/msg/LaserScan` (it uses sensor_msgs/Image"),
        "{:?}",
        info.notes
    );

    let (messages, outcome) = all_messages(&testdata("zstd-nosummary.mcap"));
    assert!(outcome.is_intact());
    let scan = of_topic(&messages, "/scan");
    assert_eq!(scan.len(), 12);
    for (i, m) in scan.iter().enumerate() {
        let mut expected = b"\x00\x01\x00\x00".to_vec();
        expected.extend(std::iter::repeat_n(i as u8, 16));
        assert_eq!(m.3, expected);
    }
    assert_eq!(of_topic(&messages, "/status")[5].3, b"{\"ok\":false,\"step\":5}");
}

#[test]
fn a_chunk_in_an_unknown_compression_is_reported_lost_and_the_others_are_read() {
    let info = inspect_testdata("brotli.mcap");
    let compression: Vec<_> = info
        .compression
        .iter()
        .map(|c| (c.compression.as_str(), c.chunks, c.supported))
        .collect();
    assert_eq!(compression, [("brotli", 1, false), ("zstd", 2, true)]);
    // Its messages are lost, and said to be: counted from the chunk's message index.
    assert!(!info.is_intact(), "a lost chunk is not silent: {info}");
    assert_eq!(info.bad_records.len(), 1, "{info}");
    let lost = &info.bad_records[0];
    assert!(
        lost.message.contains("`brotli`") && lost.message.contains("its 10 messages"),
        "{lost}"
    );
    assert!(info.skipped.is_empty(), "{:?}", info.skipped);

    let (messages, outcome) = all_messages(&testdata("brotli.mcap"));
    assert_eq!(outcome.bad_records, info.bad_records);
    let bytes = testdata("brotli.mcap");
    assert_eq!(
        &bytes[lost.offset as usize], &0x06,
        "the offset is the chunk record's"
    );
    let n: Vec<Vec<u8>> = messages.iter().map(|m| m.3.clone()).collect();
    let expected: Vec<Vec<u8>> = (0..10)
        .chain(20..30)
        .map(|i| format!("{{\"n\":{i}}}").into_bytes())
        .collect();
    assert_eq!(n, expected);
}

#[test]
fn report_is_aligned_and_json_names_the_fields() {
    let info = inspect_testdata("lz4.mcap");
    let report = info.to_string();
    assert!(report.contains("Compression:   lz4: "), "{report}");
    assert!(report.contains("Summary:       present"), "{report}");
    let rows: Vec<&str> = report
        .lines()
        .filter(|l| l.starts_with("  ") && l.contains("Hz"))
        .collect();
    assert_eq!(rows.len(), 2, "{report}");
    let column = |line: &str| {
        line.find("json")
            .or_else(|| line.find("protobuf  "))
            .expect("encoding column")
    };
    assert!(rows[0].contains("/pose") && rows[1].contains("/camera"));
    // The message-encoding column starts at the same place on both rows.
    assert_eq!(rows[0].find("  json").map(|c| c + 2), Some(column(rows[0])));
    let at = |line: &str, needle: &str| line.find(needle).expect(needle);
    assert_eq!(at(rows[0], "30 "), at(rows[1], "20 "));
    assert!(rows[1].trim_end().ends_with("no"));

    let json = serde_json::to_value(&info).expect("serialises");
    assert_eq!(json["messages"], 50);
    assert_eq!(json["summary_present"], true);
    assert_eq!(json["counts_from"], "summary");
    assert_eq!(json["channels"][1]["topic"], "/camera");
    assert_eq!(json["channels"][1]["decoding"], "unsupported");
    assert_eq!(json["compression"][0]["compression"], "lz4");
    assert!(json["damage"].is_null());
}

// ---------------------------------------------------------------------------------------------
// Files written here, then damaged

/// 200 messages on two channels over several `compression` chunks of a small chunk size.
fn multi_chunk_file(compression: Option<mcap::Compression>) -> Vec<u8> {
    let mut writer = mcap::WriteOptions::new()
        .compression(compression)
        .chunk_size(Some(1024))
        .create(Cursor::new(Vec::new()))
        .expect("writer");
    let schema = writer
        .add_schema("sarex/Counter/v1", "jsonschema", b"{}")
        .expect("schema");
    let a = writer
        .add_channel(schema, "/a", "json", &BTreeMap::new())
        .expect("channel");
    let b = writer
        .add_channel(0, "/b", "json", &BTreeMap::new())
        .expect("channel");
    for i in 0..200u32 {
        let header = mcap::records::MessageHeader {
            channel_id: if i % 4 == 3 { b } else { a },
            sequence: i,
            log_time: T0 + u64::from(i) * SECOND / 100,
            publish_time: T0,
        };
        let data = format!("{{\"i\":{i},\"pad\":\"{}\"}}", "x".repeat(i as usize % 17));
        writer
            .write_to_known_channel(&header, data.as_bytes())
            .expect("write");
    }
    writer.finish().expect("finish");
    writer.into_inner().into_inner()
}

/// The chunk indexes of an intact file, and how many messages each chunk holds, both from the
/// `mcap` crate.
fn chunks_of(bytes: &[u8]) -> (mcap::Summary, Vec<u64>) {
    let summary = mcap::Summary::read(bytes).expect("summary").expect("a summary");
    let counts = summary
        .chunk_indexes
        .iter()
        .map(|index| summary.stream_chunk(bytes, index).expect("chunk").count() as u64)
        .collect();
    (summary, counts)
}

fn sequences(bytes: &[u8]) -> (Vec<u32>, ReadOutcome) {
    let mut seen = Vec::new();
    let outcome = read::read_messages(bytes, |m| {
        seen.push(m.sequence);
        ControlFlow::Continue(())
    });
    (seen, outcome)
}

#[test]
fn intact_written_file_reads_whole() {
    for compression in [None, Some(mcap::Compression::Zstd), Some(mcap::Compression::Lz4)] {
        let bytes = multi_chunk_file(compression);
        let (summary, counts) = chunks_of(&bytes);
        assert!(summary.chunk_indexes.len() >= 4, "several chunks");
        assert_eq!(counts.iter().sum::<u64>(), 200);
        let (seen, outcome) = sequences(&bytes);
        assert!(outcome.is_intact(), "{outcome:?}");
        assert_eq!(seen, (0..200).collect::<Vec<_>>());
        let info = inspect::inspect(Path::new("w.mcap"), &bytes);
        assert_eq!(info.chunks as usize, summary.chunk_indexes.len());
        assert_eq!(info.channels[0].messages, 150);
        assert_eq!(info.channels[1].messages, 50);
        assert!(info.notes.is_empty(), "{:?}", info.notes);
    }
}

#[test]
fn truncated_in_the_middle_of_a_chunk_gives_the_chunks_before_it() {
    let bytes = multi_chunk_file(Some(mcap::Compression::Zstd));
    let (summary, counts) = chunks_of(&bytes);
    for k in 1..summary.chunk_indexes.len() {
        let chunk = &summary.chunk_indexes[k];
        let cut = (chunk.chunk_start_offset + chunk.chunk_length / 2) as usize;
        let (seen, outcome) = sequences(&bytes[..cut]);
        let before: u64 = counts[..k].iter().sum();
        assert_eq!(seen.len() as u64, before, "cut in chunk {k} at {cut}");
        assert_eq!(seen, (0..before as u32).collect::<Vec<_>>());
        let damage = outcome.damage.expect("damage");
        assert_eq!(damage.kind, DamageKind::Truncated);
        assert_eq!(damage.offset, chunk.chunk_start_offset, "{damage}");
        assert!(damage.message.contains("chunk record"), "{damage}");
        assert!(outcome.bad_records.is_empty());
    }
}

#[test]
fn truncated_between_chunks_gives_every_chunk_before_the_cut() {
    let bytes = multi_chunk_file(Some(mcap::Compression::Lz4));
    let (summary, counts) = chunks_of(&bytes);
    for k in 1..summary.chunk_indexes.len() {
        let cut = summary.chunk_indexes[k].chunk_start_offset as usize;
        let (seen, outcome) = sequences(&bytes[..cut]);
        assert_eq!(
            seen.len() as u64,
            counts[..k].iter().sum::<u64>(),
            "cut before chunk {k}"
        );
        let damage = outcome.damage.expect("damage");
        assert_eq!(damage.kind, DamageKind::Truncated);
        assert_eq!(damage.offset, cut as u64, "{damage}");
        assert!(damage.message.contains("without a footer"), "{damage}");
    }
}

#[test]
fn truncated_inside_the_summary_gives_every_message() {
    let bytes = multi_chunk_file(Some(mcap::Compression::Zstd));
    let footer = mcap::read::footer(&bytes).expect("footer");
    assert!(footer.summary_start > 0);
    for into in [1, 10, 40] {
        let cut = footer.summary_start as usize + into;
        let (seen, outcome) = sequences(&bytes[..cut]);
        assert_eq!(seen.len(), 200);
        let damage = outcome.damage.expect("damage");
        assert_eq!(damage.kind, DamageKind::Truncated);
        assert!(
            damage.offset >= footer.summary_start && damage.offset <= cut as u64,
            "{damage}"
        );
        assert!(damage.message.contains("summary section"), "{damage}");
        let info = inspect::inspect(Path::new("cut.mcap"), &bytes[..cut]);
        assert_eq!(
            info.counts_from,
            CountSource::Scan,
            "a damaged summary is not trusted"
        );
        assert_eq!(info.messages, 200);
        assert_eq!(info.summary_present, None, "the footer was cut off");
    }
}

#[test]
fn every_cut_is_reported_no_later_than_the_cut_and_never_panics() {
    let bytes = multi_chunk_file(Some(mcap::Compression::Zstd));
    let mut last = 0;
    for cut in (0..bytes.len()).step_by(5).chain([bytes.len() - 1]) {
        let (seen, outcome) = sequences(&bytes[..cut]);
        assert_eq!(
            seen,
            (0..seen.len() as u32).collect::<Vec<_>>(),
            "a prefix, in order"
        );
        assert!(seen.len() >= last, "a longer file never gives fewer messages");
        last = seen.len();
        let damage = outcome
            .damage
            .unwrap_or_else(|| panic!("cut at {cut} not reported"));
        assert!(damage.offset <= cut as u64, "cut {cut}: {damage}");
        let expected = if cut == 0 {
            DamageKind::NotMcap
        } else {
            DamageKind::Truncated
        };
        assert_eq!(damage.kind, expected, "cut {cut}: {damage}");
        let _ = inspect::inspect(Path::new("cut.mcap"), &bytes[..cut]).to_string();
    }
}

#[test]
fn corrupt_chunk_is_reported_and_the_others_are_delivered() {
    for (compression, what) in [
        (None, "CRC mismatch"),
        (Some(mcap::Compression::Zstd), "chunk"),
        (Some(mcap::Compression::Lz4), "chunk"),
    ] {
        let clean = multi_chunk_file(compression);
        let (summary, counts) = chunks_of(&clean);
        let k = 2;
        let chunk = &summary.chunk_indexes[k];
        let data_at = chunk.compressed_data_offset().expect("offset") as usize;
        let mut bytes = clean.clone();
        for byte in &mut bytes[data_at + chunk.compressed_size as usize / 2..][..4] {
            *byte ^= 0x5A;
        }
        let (seen, outcome) = sequences(&bytes);
        assert!(
            outcome.damage.is_none(),
            "the framing is intact: {:?}",
            outcome.damage
        );
        assert_eq!(
            outcome.bad_records.len(),
            1,
            "{compression:?}: {:?}",
            outcome.bad_records
        );
        let bad = &outcome.bad_records[0];
        assert_eq!(bad.offset, chunk.chunk_start_offset);
        assert_eq!(bad.kind, DamageKind::Corrupt);
        assert!(bad.message.contains(what), "{compression:?}: {bad}");
        assert!(bad.message.contains("reading resumed"), "{bad}");
        let skipped_from: u64 = counts[..k].iter().sum();
        let expected: Vec<u32> = (0..200)
            .filter(|&s| !(skipped_from..skipped_from + counts[k]).contains(&u64::from(s)))
            .collect();
        assert_eq!(seen, expected, "{compression:?}: every other chunk's messages");

        let info = inspect::inspect(Path::new("bad.mcap"), &bytes);
        assert!(!info.is_intact());
        assert_eq!(info.counts_from, CountSource::Scan);
        assert_eq!(info.messages, 200 - counts[k]);
        assert!(
            info.to_string()
                .contains(&format!("byte {}", chunk.chunk_start_offset))
        );
    }
}

#[test]
fn corrupt_chunk_length_stops_reading_at_that_chunk() {
    let mut bytes = multi_chunk_file(Some(mcap::Compression::Zstd));
    let (summary, counts) = chunks_of(&bytes);
    let at = summary.chunk_indexes[3].chunk_start_offset as usize;
    bytes[at + 1..at + 9].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
    let (seen, outcome) = sequences(&bytes);
    assert_eq!(seen.len() as u64, counts[..3].iter().sum::<u64>());
    let damage = outcome.damage.expect("damage");
    assert_eq!(damage.offset, at as u64);
    assert!(damage.message.contains("length is corrupt"), "{damage}");
}

#[test]
fn attachment_without_room_for_its_crc_is_a_bad_record_not_a_panic() {
    let mut writer = mcap::WriteOptions::new()
        .create(Cursor::new(Vec::new()))
        .expect("writer");
    writer
        .attach(&mcap::Attachment {
            log_time: 1,
            create_time: 2,
            name: "a.txt".into(),
            media_type: "text/plain".into(),
            data: b"abcdefgh".as_slice().into(),
        })
        .expect("attach");
    let summary = writer.finish().expect("finish");
    let clean = writer.into_inner().into_inner();
    let index = &summary.attachment_indexes[0];
    let at = index.offset as usize;
    let end = at + index.length as usize;
    // Drop the data and the CRC, keep the data length field: the record ends right after its
    // header fields.
    let body_len = index.length as usize - 9 - 8 - 4;
    let mut bytes = clean[..at].to_vec();
    bytes.push(clean[at]);
    bytes.extend_from_slice(&(body_len as u64).to_le_bytes());
    bytes.extend_from_slice(&clean[at + 9..at + 9 + body_len]);
    bytes.extend_from_slice(&clean[end..]);
    let extras = read::read_attachments_and_metadata(&bytes);
    assert!(extras.attachments.is_empty());
    assert_eq!(extras.outcome.bad_records.len(), 1, "{:?}", extras.outcome);
    assert_eq!(extras.outcome.bad_records[0].offset, at as u64);
    assert!(
        extras.outcome.bad_records[0]
            .message
            .contains("attachment record unreadable")
    );
}

#[test]
fn not_mcap_and_empty_files_are_named_as_such() {
    for bytes in [b"".as_slice(), b"hello, this is not an MCAP file".as_slice()] {
        let outcome = read::read_messages(bytes, |_| ControlFlow::Continue(()));
        let damage = outcome.damage.expect("damage");
        assert_eq!((damage.kind, damage.offset), (DamageKind::NotMcap, 0));
        assert!(
            damage.to_string().starts_with("byte 0: not an MCAP file"),
            "{damage}"
        );
    }
    let info = inspect::inspect(Path::new("x"), &mcap::MAGIC[..5]);
    assert_eq!(info.damage.expect("damage").kind, DamageKind::Truncated);
}

#[test]
fn visitor_can_stop_the_scan() {
    let bytes = multi_chunk_file(Some(mcap::Compression::Zstd));
    let mut seen = 0;
    let outcome = read::read_messages(&bytes, |_| {
        seen += 1;
        if seen == 5 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    assert_eq!((seen, outcome.messages, outcome.stopped_early), (5, 5, true));
    assert!(outcome.damage.is_none());
}

#[test]
fn bincode_with_a_sarex_schema_is_sarex_and_other_bincode_is_not() {
    let mut writer = mcap::WriteOptions::new()
        .create(Cursor::new(Vec::new()))
        .expect("writer");
    let ours = writer.add_schema("sarex/DepthFrame/v1", "", b"").expect("schema");
    let theirs = writer.add_schema("acme.Frame", "", b"").expect("schema");
    let a = writer
        .add_channel(ours, "/sensor/depth", "bincode", &BTreeMap::new())
        .expect("channel");
    let b = writer
        .add_channel(theirs, "/acme", "bincode", &BTreeMap::new())
        .expect("channel");
    for (i, channel_id) in [a, b, a].into_iter().enumerate() {
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: i as u32,
            log_time: i as u64,
            publish_time: i as u64,
        };
        writer.write_to_known_channel(&header, &[1, 2, 3]).expect("write");
    }
    writer.finish().expect("finish");
    let bytes = writer.into_inner().into_inner();
    let info = inspect::inspect(Path::new("b.mcap"), &bytes);
    let decoding: Vec<_> = info
        .channels
        .iter()
        .map(|c| (c.topic.as_str(), c.decoding, c.messages))
        .collect();
    assert_eq!(
        decoding,
        [
            ("/sensor/depth", Decoding::Sarex, 2),
            ("/acme", Decoding::Unsupported, 1)
        ]
    );
    assert_eq!(
        info.notes,
        ["`/acme`: sarex cannot decode bincode of `acme.Frame`, which is not a sarex type"]
    );
    assert_eq!(info.channels[1].rate_hz, None, "one message has no rate");
}

#[test]
fn flipping_any_byte_never_panics_and_damage_stays_inside_the_file() {
    for name in ["unchunked.mcap", "lz4.mcap", "zstd-nosummary.mcap", "brotli.mcap"] {
        let clean = testdata(name);
        for at in 0..clean.len() {
            for flip in [0x01u8, 0xFF] {
                let mut bytes = clean.clone();
                bytes[at] ^= flip;
                let info = inspect::inspect(Path::new(name), &bytes);
                for damage in info.damage.iter().chain(&info.bad_records) {
                    assert!(
                        damage.offset <= bytes.len() as u64,
                        "{name} flip at {at}: {damage}"
                    );
                }
                let _ = info.to_string();
                let _ = read::read_attachments_and_metadata(&bytes);
            }
        }
    }
}
