//! Reading MCAP files robustly.
//!
//! [`scan`] walks a whole file in file order and reports what it finds to a [`Visitor`]: the
//! header, every schema and channel, every chunk, message, attachment and metadata record, and
//! the footer. [`read_messages`] and [`read_attachments_and_metadata`] are the two common uses.
//!
//! Nothing here panics or fails as a whole on bad input. The file is walked record by record
//! using the MCAP framing (opcode, 64-bit length), so every problem has a byte offset:
//!
//! - where the framing itself is lost (the file ends inside a record, a record length runs past
//!   the end, an opcode no MCAP writer uses) reading stops there and [`ReadOutcome::damage`]
//!   says where and why; everything before it has been delivered;
//! - where a record's framing is intact but its content is not (a chunk whose CRC does not
//!   match or that does not decompress, a record that does not parse) that record is reported
//!   in [`ReadOutcome::bad_records`] and reading resumes with the next record;
//! - a chunk in a compression sarex has no decoder for (MCAP names only lz4 and zstd; a
//!   damaged name reads as another one) loses its messages: it is reported in
//!   [`ReadOutcome::bad_records`] with the number of messages its message index records
//!   count, so a command that reads messages fails rather than exporting less in silence;
//! - what sarex passes over without losing a message it could read (messages on undeclared
//!   channels, private records) is summed up in [`ReadOutcome::skipped`].
//!
//! Record contents are parsed by the `mcap` crate ([`mcap::parse_record`]); chunks are
//! decompressed and CRC-checked by its sans-io [`LinearReader`], one chunk at a time, so a bad
//! chunk cannot take the rest of the file with it.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::ops::ControlFlow;
use std::sync::Arc;

use mcap::McapError;
use mcap::records::{self, Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::Serialize;

/// The largest chunk (compressed or uncompressed) that is decompressed, in bytes: a chunk
/// header claiming more is reported as damage rather than trusted with an allocation.
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Opcode and length prefix of every MCAP record.
const RECORD_PREFIX: usize = 1 + 8;

/// Where and why (part of) a file could not be read.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Damage {
    /// Byte offset in the file of the record (or magic) where the problem is.
    pub offset: u64,
    /// What kind of problem it is.
    pub kind: DamageKind,
    /// What is wrong, in words.
    pub message: String,
}

/// The kinds of [`Damage`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DamageKind {
    /// The bytes are not an MCAP file at all (no MCAP magic at the start).
    NotMcap,
    /// The file ends too early: inside a record, or before its footer.
    Truncated,
    /// Bytes are wrong: a CRC mismatch, undecompressable data, an unparsable record.
    Corrupt,
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "byte {}: {}", self.offset, self.message)
    }
}

/// A schema record: how the messages of a channel are structured.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// The schema id (never 0; 0 means "no schema" in a channel record).
    pub id: u16,
    /// The schema name, e.g. `sarex/DepthFrame/v1` or `sensor_msgs/msg/LaserScan`.
    pub name: String,
    /// The schema encoding, e.g. `jsonschema`, `protobuf`, `ros2msg`.
    pub encoding: String,
    /// The schema itself, in its encoding.
    pub data: Vec<u8>,
}

/// A channel record: a topic, its message encoding and (optionally) its schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channel {
    /// The channel id that messages refer to.
    pub id: u16,
    /// The topic name.
    pub topic: String,
    /// The schema, or `None` for a schemaless channel (schema id 0, or a schema id no schema
    /// record defines; the latter is also noted in [`ReadOutcome::skipped`]).
    pub schema: Option<Arc<Schema>>,
    /// The message encoding, e.g. `bincode`, `json`, `protobuf`, `cdr`.
    pub message_encoding: String,
    /// The channel's user metadata.
    pub metadata: BTreeMap<String, String>,
}

/// One message, as delivered to [`Visitor::message`].
#[derive(Debug, Clone, Copy)]
pub struct Message<'m> {
    /// The channel it was published on.
    pub channel: &'m Arc<Channel>,
    /// The publisher's sequence number.
    pub sequence: u32,
    /// When it was recorded (ns).
    pub log_time: u64,
    /// When it was published (ns).
    pub publish_time: u64,
    /// The encoded payload.
    pub data: &'m [u8],
}

/// An attachment record: a whole file stored in the recording (borrowed from the file bytes).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Attachment<'a> {
    /// Byte offset of the attachment record in the file.
    pub offset: u64,
    /// The attachment's name, e.g. `pipeline.toml`.
    pub name: String,
    /// Its media type, e.g. `application/toml`.
    pub media_type: String,
    /// When it was recorded (ns).
    pub log_time: u64,
    /// When it was created (ns; 0 if unknown).
    pub create_time: u64,
    /// Its content.
    pub data: &'a [u8],
}

/// A metadata record: named string pairs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Metadata {
    /// Byte offset of the metadata record in the file.
    pub offset: u64,
    /// The record's name, e.g. `run`.
    pub name: String,
    /// Its entries.
    pub entries: BTreeMap<String, String>,
}

/// A chunk record's header, as delivered to [`Visitor::chunk`] before its messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkInfo {
    /// Byte offset of the chunk record in the file.
    pub offset: u64,
    /// The compression (`""` for none, `lz4`, `zstd`, or anything a writer chose).
    pub compression: String,
    /// Whether sarex can decompress it (`""`, `lz4`, `zstd`).
    pub supported: bool,
    /// Size of the compressed records (bytes).
    pub compressed_size: u64,
    /// Size of the records once decompressed (bytes).
    pub uncompressed_size: u64,
    /// Earliest message log time in the chunk (ns), as the writer stated it.
    pub message_start_time: u64,
    /// Latest message log time in the chunk (ns), as the writer stated it.
    pub message_end_time: u64,
}

/// The footer record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Footer {
    /// Byte offset of the footer record in the file.
    pub offset: u64,
    /// Byte offset of the summary section, 0 when the file has none.
    pub summary_start: u64,
    /// Byte offset of the summary offset section, 0 when the file has none.
    pub summary_offset_start: u64,
}

/// What [`scan`] reports to. Every method has a default that ignores the record, so a visitor
/// implements only what it needs.
pub trait Visitor<'a> {
    /// Whether messages should be read. When `false`, messages are passed over and chunks are
    /// only framed and reported to [`Visitor::chunk`], not decompressed: much faster, but
    /// chunk CRCs are not checked and schemas and channels inside chunks are not seen.
    fn wants_messages(&self) -> bool {
        true
    }
    /// The header record: profile and writing library.
    fn header(&mut self, _profile: &str, _library: &str) {}
    /// A channel seen for the first time (in the data section, a chunk, or the summary).
    fn channel(&mut self, _channel: &Arc<Channel>) {}
    /// A chunk record, before its contents.
    fn chunk(&mut self, _chunk: &ChunkInfo) {}
    /// A message, in file order. Returning `Break` stops the scan.
    fn message(&mut self, _message: &Message<'_>) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    /// An attachment record.
    fn attachment(&mut self, _attachment: Attachment<'a>) {}
    /// A metadata record.
    fn metadata(&mut self, _metadata: Metadata) {}
    /// The footer record.
    fn footer(&mut self, _footer: &Footer) {}
}

/// How a [`scan`] went.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct ReadOutcome {
    /// Messages delivered to the visitor.
    pub messages: u64,
    /// Where reading stopped before the end of the file, and why; `None` if the file was read
    /// to its closing magic (or the visitor stopped the scan).
    pub damage: Option<Damage>,
    /// Records that could not be read although their framing was intact; reading resumed
    /// after each of them.
    pub bad_records: Vec<Damage>,
    /// What was passed over without being damage, one sentence each, e.g.
    /// "2 private records (opcode 0x80 and above)".
    pub skipped: Vec<String>,
    /// Whether the visitor stopped the scan by returning `Break`.
    pub stopped_early: bool,
}

impl ReadOutcome {
    /// Whether the whole file could be read: no damage and no bad records.
    pub fn is_intact(&self) -> bool {
        self.damage.is_none() && self.bad_records.is_empty()
    }
}

/// Reads every message of an MCAP file in file order, calling `visit` on each, until the end
/// of the file, damage, or `visit` returning `Break`. Attachments, metadata and index records
/// are passed over. Never panics and never fails as a whole: see the [module
/// documentation](self) for what happens on damage.
pub fn read_messages(bytes: &[u8], visit: impl FnMut(&Message<'_>) -> ControlFlow<()>) -> ReadOutcome {
    struct Messages<F>(F);
    impl<F: FnMut(&Message<'_>) -> ControlFlow<()>> Visitor<'_> for Messages<F> {
        fn message(&mut self, message: &Message<'_>) -> ControlFlow<()> {
            (self.0)(message)
        }
    }
    scan(bytes, &mut Messages(visit))
}

/// The attachments and metadata records of a file, and how reading it went.
#[derive(Debug, Clone, Default)]
pub struct Extras<'a> {
    /// Every attachment record, in file order (data borrowed from the file bytes).
    pub attachments: Vec<Attachment<'a>>,
    /// Every metadata record, in file order.
    pub metadata: Vec<Metadata>,
    /// How the scan went. Chunks are not decompressed for this scan, so a chunk with a bad
    /// CRC is not reported here; [`read_messages`] does that.
    pub outcome: ReadOutcome,
}

/// Reads the attachment and metadata records of an MCAP file (what the replayer needs: the
/// pipeline file is an attachment, the run's information a metadata record). Chunks are framed
/// but not decompressed, since the MCAP format keeps attachments and metadata outside them.
pub fn read_attachments_and_metadata(bytes: &[u8]) -> Extras<'_> {
    #[derive(Default)]
    struct Collect<'a> {
        attachments: Vec<Attachment<'a>>,
        metadata: Vec<Metadata>,
    }
    impl<'a> Visitor<'a> for Collect<'a> {
        fn wants_messages(&self) -> bool {
            false
        }
        fn attachment(&mut self, attachment: Attachment<'a>) {
            self.attachments.push(attachment);
        }
        fn metadata(&mut self, metadata: Metadata) {
            self.metadata.push(metadata);
        }
    }
    let mut collect = Collect::default();
    let outcome = scan(bytes, &mut collect);
    Extras {
        attachments: collect.attachments,
        metadata: collect.metadata,
        outcome,
    }
}

/// Walks an MCAP file from its start to its closing magic, reporting every record to
/// `visitor` in file order. Never panics; see the [module documentation](self).
pub fn scan<'a, V: Visitor<'a>>(bytes: &'a [u8], visitor: &mut V) -> ReadOutcome {
    let mut scanner = Scanner {
        bytes,
        visitor,
        schemas: HashMap::new(),
        channels: HashMap::new(),
        channel_records: HashMap::new(),
        outcome: ReadOutcome::default(),
        tally: Tally::default(),
        in_summary: false,
        lost: None,
    };
    scanner.run();
    scanner.finish()
}

/// Counts behind [`ReadOutcome::skipped`], turned into sentences at the end of a scan.
#[derive(Default)]
struct Tally {
    unknown_channel_messages: BTreeMap<u16, u64>,
    private_records: u64,
    misplaced_records: BTreeMap<&'static str, u64>,
    notes: Vec<String>,
}

struct Scanner<'a, 'v, V> {
    bytes: &'a [u8],
    visitor: &'v mut V,
    schemas: HashMap<u16, Arc<Schema>>,
    channels: HashMap<u16, Arc<Channel>>,
    /// The channel records as first read, to tell a repetition from a conflicting redefinition.
    channel_records: HashMap<u16, records::Channel>,
    outcome: ReadOutcome,
    tally: Tally,
    /// Past the data end record.
    in_summary: bool,
    /// A chunk whose messages are lost (its compression has no decoder), waiting for the
    /// message index records after it to count them.
    lost: Option<LostChunk>,
}

/// A chunk whose messages could not be read.
struct LostChunk {
    offset: usize,
    compression: String,
    end: usize,
    log_times: (u64, u64),
    messages: u64,
}

/// Whether to go on after a record.
enum Next {
    Continue,
    Stop,
}

impl<'a, V: Visitor<'a>> Scanner<'a, '_, V> {
    fn stop(&mut self, offset: usize, kind: DamageKind, message: String) {
        self.outcome.damage = Some(Damage {
            offset: offset as u64,
            kind,
            message,
        });
    }

    fn bad_record(&mut self, offset: usize, message: String) {
        self.outcome.bad_records.push(Damage {
            offset: offset as u64,
            kind: DamageKind::Corrupt,
            message,
        });
    }

    fn section(&self) -> &'static str {
        if self.in_summary {
            "the summary section"
        } else {
            "the data section"
        }
    }

    fn run(&mut self) {
        let bytes = self.bytes;
        let magic = mcap::MAGIC;
        if bytes.is_empty() {
            return self.stop(
                0,
                DamageKind::NotMcap,
                "not an MCAP file: the file is empty".into(),
            );
        }
        if bytes.len() < magic.len() && magic.starts_with(bytes) {
            return self.stop(
                0,
                DamageKind::Truncated,
                format!("the file ends inside the MCAP magic ({} bytes)", bytes.len()),
            );
        }
        if !bytes.starts_with(magic) {
            return self.stop(
                0,
                DamageKind::NotMcap,
                "not an MCAP file: it does not start with the MCAP magic".into(),
            );
        }
        let mut pos = magic.len();
        loop {
            let remaining = bytes.len() - pos;
            if remaining == 0 {
                let message = format!(
                    "the file ends in {} without a footer: it was cut short",
                    self.section()
                );
                return self.stop(pos, DamageKind::Truncated, message);
            }
            if remaining < RECORD_PREFIX {
                let message = format!(
                    "the file ends inside a record header ({remaining} of {RECORD_PREFIX} bytes) in {}",
                    self.section()
                );
                return self.stop(pos, DamageKind::Truncated, message);
            }
            let opcode = bytes[pos];
            let mut len_bytes = [0u8; 8];
            len_bytes.copy_from_slice(&bytes[pos + 1..pos + RECORD_PREFIX]);
            let len = u64::from_le_bytes(len_bytes);
            if (0x10..0x80).contains(&opcode) || opcode == 0 {
                let message = format!(
                    "unknown record opcode {opcode:#04x} in {}: the record framing is lost here",
                    self.section()
                );
                return self.stop(pos, DamageKind::Corrupt, message);
            }
            let available = (remaining - RECORD_PREFIX) as u64;
            if len > available {
                let message = format!(
                    "the file ends inside a {} record in {}: it needs {len} bytes, {available} remain \
                     (the file is truncated, or this record's length is corrupt)",
                    record_name(opcode),
                    self.section()
                );
                return self.stop(pos, DamageKind::Truncated, message);
            }
            // len <= available < usize::MAX, so this cannot overflow.
            let end = pos + RECORD_PREFIX + len as usize;
            let record = &bytes[pos..end];
            let next = match opcode {
                op::FOOTER => return self.footer(pos, record),
                op::CHUNK => self.chunk(pos, record),
                _ => self.record(pos, opcode, &record[RECORD_PREFIX..]),
            };
            if let Next::Stop = next {
                self.outcome.stopped_early = true;
                return;
            }
            pos = end;
        }
    }

    /// The footer and the closing magic after it.
    fn footer(&mut self, pos: usize, record: &[u8]) {
        let footer = match mcap::parse_record(op::FOOTER, &record[RECORD_PREFIX..]) {
            Ok(Record::Footer(footer)) => footer,
            Ok(_) => return self.stop(pos, DamageKind::Corrupt, "footer record unreadable".into()),
            Err(error) => {
                return self.stop(
                    pos,
                    DamageKind::Corrupt,
                    format!("footer record unreadable: {error}"),
                );
            }
        };
        self.visitor.footer(&Footer {
            offset: pos as u64,
            summary_start: footer.summary_start,
            summary_offset_start: footer.summary_offset_start,
        });
        let magic = mcap::MAGIC;
        let after = pos + record.len();
        let rest = &self.bytes[after..];
        if rest.len() < magic.len() {
            if magic.starts_with(rest) {
                let message = format!(
                    "the file ends inside the closing MCAP magic ({} of {} bytes)",
                    rest.len(),
                    magic.len()
                );
                self.stop(after, DamageKind::Truncated, message);
            } else {
                self.stop(
                    after,
                    DamageKind::Corrupt,
                    "the footer is not followed by the MCAP magic".into(),
                );
            }
        } else if !rest.starts_with(magic) {
            self.stop(
                after,
                DamageKind::Corrupt,
                "the footer is not followed by the MCAP magic".into(),
            );
        } else if rest.len() > magic.len() {
            let extra = rest.len() - magic.len();
            self.tally
                .notes
                .push(format!("{extra} bytes after the closing magic ignored"));
        }
    }

    /// A record outside chunks (other than a chunk or the footer).
    /// Reports the lost chunk, if any, with the messages its index records counted.
    fn settle_lost(&mut self) {
        let Some(lost) = self.lost.take() else { return };
        let count = match lost.messages {
            0 => "its messages".to_owned(),
            1 => "its 1 message".to_owned(),
            n => format!("its {n} messages"),
        };
        let message = format!(
            "chunk compressed with `{}`, which is not a compression sarex can read (lz4, zstd or \
             none): {count} (log time {}..={} ns) are lost; reading resumed at byte {}",
            lost.compression, lost.log_times.0, lost.log_times.1, lost.end
        );
        self.bad_record(lost.offset, message);
    }

    fn record(&mut self, pos: usize, opcode: u8, body: &'a [u8]) -> Next {
        if opcode != op::MESSAGE_INDEX {
            self.settle_lost();
        }
        let record = match parse(opcode, body) {
            Ok(record) => record,
            Err(error) => {
                let message = format!(
                    "{} record unreadable ({error}); skipped it ({} bytes), reading resumed at byte {}",
                    record_name(opcode),
                    body.len() + RECORD_PREFIX,
                    pos + RECORD_PREFIX + body.len()
                );
                self.bad_record(pos, message);
                return Next::Continue;
            }
        };
        match record {
            Record::Header(header) => {
                if pos != mcap::MAGIC.len() {
                    *self.tally.misplaced_records.entry("header").or_default() += 1;
                }
                self.visitor.header(&header.profile, &header.library);
            }
            Record::Attachment { header, data, .. } => {
                let data: &'a [u8] = match data {
                    std::borrow::Cow::Borrowed(data) => data,
                    // parse_record borrows from `body`; an owned value is never produced.
                    std::borrow::Cow::Owned(_) => &[],
                };
                self.visitor.attachment(Attachment {
                    offset: pos as u64,
                    name: header.name,
                    media_type: header.media_type,
                    log_time: header.log_time,
                    create_time: header.create_time,
                    data,
                });
            }
            Record::Metadata(metadata) => self.visitor.metadata(Metadata {
                offset: pos as u64,
                name: metadata.name,
                entries: metadata.metadata,
            }),
            Record::DataEnd(_) => self.in_summary = true,
            Record::MessageIndex(index) => {
                if let Some(lost) = self.lost.as_mut() {
                    lost.messages += index.records.len() as u64;
                }
            }
            other => return self.common(other),
        }
        Next::Continue
    }

    /// Records that may appear both inside and outside chunks: schemas, channels, messages.
    /// Attachments and metadata reach here only from inside chunks, where they do not belong.
    fn common(&mut self, record: Record<'_>) -> Next {
        match record {
            Record::Schema { header, data } => self.schema(header, &data),
            Record::Channel(channel) => self.channel(channel),
            Record::Message { .. } if !self.visitor.wants_messages() => {}
            Record::Message { header, data } => {
                let Some(channel) = self.channels.get(&header.channel_id) else {
                    *self
                        .tally
                        .unknown_channel_messages
                        .entry(header.channel_id)
                        .or_default() += 1;
                    return Next::Continue;
                };
                let message = Message {
                    channel,
                    sequence: header.sequence,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: &data,
                };
                self.outcome.messages += 1;
                if self.visitor.message(&message).is_break() {
                    return Next::Stop;
                }
            }
            Record::Unknown { opcode, .. } if opcode >= 0x80 => self.tally.private_records += 1,
            Record::Header(_)
            | Record::Footer(_)
            | Record::Chunk { .. }
            | Record::DataEnd(_)
            | Record::Attachment { .. }
            | Record::Metadata(_) => {
                *self
                    .tally
                    .misplaced_records
                    .entry(record_name(record.opcode()))
                    .or_default() += 1;
            }
            // Indexes, statistics and summary offsets: nothing to deliver.
            _ => {}
        }
        Next::Continue
    }

    fn schema(&mut self, header: records::SchemaHeader, data: &[u8]) {
        if header.id == 0 {
            self.tally.notes.push(format!(
                "schema `{}` has the reserved id 0 and was ignored",
                header.name
            ));
            return;
        }
        let schema = Schema {
            id: header.id,
            name: header.name,
            encoding: header.encoding,
            data: data.to_vec(),
        };
        match self.schemas.get(&schema.id) {
            None => {
                self.schemas.insert(schema.id, Arc::new(schema));
            }
            Some(known) if **known == schema => {}
            Some(known) => {
                let note = format!(
                    "schema id {} redefined (`{}`, then `{}`): the first definition is used",
                    schema.id, known.name, schema.name
                );
                self.tally.notes.push(note);
            }
        }
    }

    fn channel(&mut self, record: records::Channel) {
        if let Some(known) = self.channel_records.get(&record.id) {
            if *known != record {
                let note = format!(
                    "channel id {} redefined (`{}`, then `{}`): the first definition is used",
                    record.id, known.topic, record.topic
                );
                self.tally.notes.push(note);
            }
            return;
        }
        let schema = match record.schema_id {
            0 => None,
            id => {
                let schema = self.schemas.get(&id).cloned();
                if schema.is_none() {
                    self.tally.notes.push(format!(
                        "channel `{}` refers to schema id {id}, which no schema record defines",
                        record.topic
                    ));
                }
                schema
            }
        };
        let channel = Arc::new(Channel {
            id: record.id,
            topic: record.topic.clone(),
            schema,
            message_encoding: record.message_encoding.clone(),
            metadata: record.metadata.clone(),
        });
        self.visitor.channel(&channel);
        self.channels.insert(record.id, channel);
        self.channel_records.insert(record.id, record);
    }

    /// A chunk record: its header to the visitor, then (if wanted and possible) its records,
    /// decompressed and CRC-checked by mcap's sans-io reader.
    fn chunk(&mut self, pos: usize, record: &[u8]) -> Next {
        self.settle_lost();
        let next_offset = pos + record.len();
        let header = match mcap::parse_record(op::CHUNK, &record[RECORD_PREFIX..]) {
            Ok(Record::Chunk { header, .. }) => header,
            other => {
                let error = match other {
                    Err(error) => error.to_string(),
                    Ok(_) => "not a chunk".to_string(),
                };
                let message = format!(
                    "chunk header unreadable ({error}); skipped this chunk ({} bytes), reading resumed \
                     at byte {next_offset}",
                    record.len()
                );
                self.bad_record(pos, message);
                return Next::Continue;
            }
        };
        let supported = matches!(header.compression.as_str(), "" | "lz4" | "zstd");
        self.visitor.chunk(&ChunkInfo {
            offset: pos as u64,
            compression: header.compression.clone(),
            supported,
            compressed_size: header.compressed_size,
            uncompressed_size: header.uncompressed_size,
            message_start_time: header.message_start_time,
            message_end_time: header.message_end_time,
        });
        if !self.visitor.wants_messages() {
            return Next::Continue;
        }
        if !supported {
            self.lost = Some(LostChunk {
                offset: pos,
                compression: header.compression,
                end: next_offset,
                log_times: (header.message_start_time, header.message_end_time),
                messages: 0,
            });
            return Next::Continue;
        }
        let largest = header.uncompressed_size.max(header.compressed_size);
        if largest > MAX_CHUNK_BYTES {
            let message = format!(
                "chunk claims {largest} bytes, more than sarex decompresses ({MAX_CHUNK_BYTES}); skipped \
                 this chunk ({} bytes), reading resumed at byte {next_offset}",
                record.len()
            );
            self.bad_record(pos, message);
            return Next::Continue;
        }
        let before = self.outcome.messages;
        match self.chunk_records(record, &header, largest as usize) {
            Ok(next) => next,
            Err(error) => {
                let read = self.outcome.messages - before;
                let partial = if read > 0 {
                    format!(" ({read} of its messages were read before the error)")
                } else {
                    String::new()
                };
                let message = format!(
                    "{}; skipped this chunk ({} bytes){partial}, reading resumed at byte {next_offset}",
                    describe_chunk_error(&error, &header.compression),
                    record.len()
                );
                self.bad_record(pos, message);
                Next::Continue
            }
        }
    }

    fn chunk_records(
        &mut self,
        record: &[u8],
        header: &records::ChunkHeader,
        limit: usize,
    ) -> Result<Next, McapError> {
        // With a CRC, the whole chunk is decompressed and checked before any record is yielded,
        // so a corrupt chunk delivers no messages at all.
        let options = LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_prevalidate_chunk_crcs(header.uncompressed_crc != 0)
            .with_record_length_limit(limit.max(RECORD_PREFIX));
        let mut reader = LinearReader::new_with_options(options);
        let mut fed = false;
        while let Some(event) = reader.next_event() {
            match event? {
                LinearReadEvent::ReadRequest(_) => {
                    if fed {
                        reader.notify_read(0);
                    } else {
                        reader.insert(record.len()).copy_from_slice(record);
                        reader.notify_read(record.len());
                        fed = true;
                    }
                }
                LinearReadEvent::Record { opcode, data } => {
                    let inner = parse(opcode, data)?;
                    if let Next::Stop = self.common(inner) {
                        return Ok(Next::Stop);
                    }
                }
            }
        }
        Ok(Next::Continue)
    }

    fn finish(mut self) -> ReadOutcome {
        self.settle_lost();
        let tally = std::mem::take(&mut self.tally);
        let skipped = &mut self.outcome.skipped;
        for (channel, messages) in tally.unknown_channel_messages {
            skipped.push(format!(
                "{messages} message{} on channel id {channel}, which no channel record defines",
                plural(messages)
            ));
        }
        if tally.private_records > 0 {
            skipped.push(format!(
                "{} private record{} (opcode 0x80 and above)",
                tally.private_records,
                plural(tally.private_records)
            ));
        }
        for (name, count) in tally.misplaced_records {
            skipped.push(format!("{count} misplaced {name} record{}", plural(count)));
        }
        skipped.extend(tally.notes);
        self.outcome
    }
}

fn plural(n: u64) -> &'static str {
    if n == 1 { "" } else { "s" }
}

/// [`mcap::parse_record`], guarded against the one malformed shape it would panic on: an
/// attachment record too short to hold its CRC after its header.
fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, McapError> {
    if opcode == op::ATTACHMENT
        && let Some(header_len) = attachment_header_len(body)
        && body.len() < header_len.saturating_add(4)
    {
        return Err(McapError::BadAttachmentLength {
            header: header_len as u64 + 4,
            available: body.len() as u64,
        });
    }
    mcap::parse_record(opcode, body)
}

/// Length of an attachment record's fields before its data (two times, two strings, the data
/// length), or `None` if they do not fit (then parsing fails cleanly by itself).
fn attachment_header_len(body: &[u8]) -> Option<usize> {
    let string_len = |at: usize| -> Option<usize> {
        let bytes: [u8; 4] = body.get(at..at.checked_add(4)?)?.try_into().ok()?;
        usize::try_from(u32::from_le_bytes(bytes)).ok()
    };
    let name_at: usize = 16;
    let media_type_at = name_at.checked_add(4)?.checked_add(string_len(name_at)?)?;
    let data_len_at = media_type_at
        .checked_add(4)?
        .checked_add(string_len(media_type_at)?)?;
    let header_len = data_len_at.checked_add(8)?;
    (header_len <= body.len()).then_some(header_len)
}

fn describe_chunk_error(error: &McapError, compression: &str) -> String {
    match error {
        McapError::BadChunkCrc { saved, calculated } => {
            format!("chunk CRC mismatch (stored {saved:#010x}, computed {calculated:#010x})")
        }
        McapError::DecompressionError(why) => format!("chunk does not decompress ({compression}): {why}"),
        McapError::Io(why) => format!("chunk does not decompress ({compression}): {why}"),
        McapError::UnexpectedEoc | McapError::UnexpectedEof => {
            "chunk ends in the middle of a record".to_string()
        }
        other => format!("chunk unreadable: {other}"),
    }
}

/// The MCAP name of a record type.
fn record_name(opcode: u8) -> &'static str {
    match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::ATTACHMENT_INDEX => "attachment index",
        op::STATISTICS => "statistics",
        op::METADATA => "metadata",
        op::METADATA_INDEX => "metadata index",
        op::SUMMARY_OFFSET => "summary offset",
        op::DATA_END => "data end",
        0x80.. => "private",
        _ => "unknown",
    }
}
