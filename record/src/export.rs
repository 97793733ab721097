//! What `sarex export` does: a recording made viewable, or flattened to JSON lines.
//!
//! [`export_mcap`] copies a file's channels as they are — schema and channel records, every
//! message byte for byte with its sequence, log time and publish time, the attachments and
//! metadata records — and adds, for each sarex channel, the Foxglove channels derived from it
//! ([`crate::foxglove`]), so the output both replays and shows in Foxglove. Channels that a
//! `--foxglove` recording already derived are not copied but derived again (one channel per
//! topic). [`export_jsonl`]
//! writes one JSON object per decodable sarex message, without times by default (two runs of a
//! lockstep episode export the same lines).
//!
//! Both read robustly ([`crate::read`]): a damaged input exports what is readable and the
//! [`ReadOutcome`] in the report says where it broke.

use std::collections::HashMap;
use std::io::Write;
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;

use crate::codec::{self, Decoded, MESSAGE_ENCODING, SCHEMA_ENCODING};
use crate::foxglove::{DERIVED_FROM, FoxgloveChannels, FoxgloveError, Geometry};
use crate::read::{self, Attachment, Channel, Message, Metadata, ReadOutcome, Visitor};
use crate::write::{Compression, RecordingWriter, WriteError};

/// What to export.
#[derive(Debug, Clone, Default)]
pub struct ExportOptions {
    /// Topics to export: exact names, or `stage.*` for every topic of a stage; empty: all.
    pub topics: Vec<String>,
    /// Chunk compression of an MCAP output.
    pub compression: Option<Compression>,
    /// JSON lines: add each message's `log_time_ns` (off by default: times differ between
    /// runs).
    pub times: bool,
}

impl ExportOptions {
    fn selects(&self, topic: &str) -> bool {
        self.topics.is_empty() || self.topics.iter().any(|p| matches(p, topic))
    }
}

fn matches(pattern: &str, topic: &str) -> bool {
    match pattern.strip_suffix(".*") {
        Some(stage) => topic.split_once('.').is_some_and(|(s, _)| s == stage),
        None => pattern == topic,
    }
}

/// How an export went.
#[derive(Debug, Clone, Default)]
pub struct ExportReport {
    /// Source messages written (copied, or as JSON lines).
    pub messages: u64,
    /// Derived Foxglove messages written.
    pub derived: u64,
    /// Selected messages that sarex cannot decode (foreign encodings; JSON lines), or whose
    /// Foxglove messages could not be made (MCAP; the message itself was copied).
    pub undecoded: u64,
    /// `--topics` patterns that matched no channel of the file.
    pub unmatched: Vec<String>,
    /// How reading the input went (damage, bad records).
    pub outcome: ReadOutcome,
}

/// Why an export failed as a whole.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Writing the MCAP output failed.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// Writing the JSON-lines output failed.
    #[error("writing the JSON lines: {0}")]
    Io(#[from] std::io::Error),
    /// A message could not be encoded (a ROS 2 export).
    #[error("encoding a message: {0}")]
    Encode(String),
}

/// The sarex payload type of a channel, if it is a sarex channel.
fn sarex_type(channel: &Channel) -> Option<&str> {
    let schema = channel.schema.as_ref()?;
    (schema.encoding == SCHEMA_ENCODING && channel.message_encoding == MESSAGE_ENCODING)
        .then_some(schema.name.as_str())
}

/// The geometry of the first occupancy map of a file, if it has one (basis and value grids
/// recorded before it are placed with it).
fn first_map_geometry(bytes: &[u8]) -> Option<Geometry> {
    let mut found = None;
    read::read_messages(bytes, |m| {
        if sarex_type(m.channel) == Some(sarex_ipc_types::type_names::OCCUPANCY_MAP)
            && let Ok((_, Decoded::Map(map))) =
                codec::decode(sarex_ipc_types::type_names::OCCUPANCY_MAP, m.data)
        {
            found = Some(Geometry {
                resolution_m: f64::from(map.resolution_m),
                origin_x_m: f64::from(map.origin_x_m),
                origin_y_m: f64::from(map.origin_y_m),
            });
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    });
    found
}

struct Copy<'o> {
    options: &'o ExportOptions,
    writer: RecordingWriter,
    foxglove: FoxgloveChannels,
    /// input channel id → output channel id (selected channels only)
    channels: HashMap<u16, u16>,
    seen_topics: Vec<String>,
    report: ExportReport,
    error: Option<WriteError>,
}

impl Copy<'_> {
    fn add_channel(&mut self, channel: &Channel) -> Result<(), WriteError> {
        let schema = match &channel.schema {
            Some(s) => self.writer.add_schema(&s.name, &s.encoding, &s.data)?,
            None => 0,
        };
        let id = self.writer.add_channel(
            schema,
            &channel.topic,
            &channel.message_encoding,
            &channel.metadata,
        )?;
        self.channels.insert(channel.id, id);
        if let Some(type_name) = sarex_type(channel) {
            self.foxglove.add_source(
                &mut self.writer,
                usize::from(channel.id),
                &channel.topic,
                type_name,
            )?;
        }
        Ok(())
    }

    fn copy_message(&mut self, m: &Message<'_>) -> Result<(), WriteError> {
        let Some(&id) = self.channels.get(&m.channel.id) else {
            return Ok(());
        };
        self.writer
            .write_to_channel(id, m.sequence, m.log_time, m.publish_time, m.data)?;
        self.report.messages += 1;
        let before = self.writer.written().0;
        match self.foxglove.write(
            &mut self.writer,
            usize::from(m.channel.id),
            m.sequence,
            m.log_time,
            m.publish_time,
            m.data,
        ) {
            Ok(()) => {}
            Err(FoxgloveError::Write(e)) => return Err(e),
            Err(FoxgloveError::Decode(_)) => self.report.undecoded += 1,
        }
        self.report.derived += self.writer.written().0 - before;
        Ok(())
    }

    fn keep(&mut self, result: Result<(), WriteError>) {
        if let Err(e) = result
            && self.error.is_none()
        {
            self.error = Some(e);
        }
    }
}

impl<'a> Visitor<'a> for Copy<'_> {
    fn channel(&mut self, channel: &Arc<Channel>) {
        self.seen_topics.push(channel.topic.clone());
        // Channels a sarex recorder derived (`--foxglove`) are made again from their sources.
        let derived = channel.metadata.contains_key(DERIVED_FROM);
        if self.error.is_none() && !derived && self.options.selects(&channel.topic) {
            let result = self.add_channel(channel);
            self.keep(result);
        }
    }

    fn message(&mut self, message: &Message<'_>) -> ControlFlow<()> {
        if self.error.is_some() {
            return ControlFlow::Break(());
        }
        let result = self.copy_message(message);
        self.keep(result);
        ControlFlow::Continue(())
    }

    fn attachment(&mut self, a: Attachment<'a>) {
        if self.error.is_none() {
            let result = self
                .writer
                .attach(&a.name, &a.media_type, a.log_time, a.create_time, a.data);
            self.keep(result);
        }
    }

    fn metadata(&mut self, m: Metadata) {
        if self.error.is_none() {
            let result = self.writer.write_metadata(&m.name, m.entries);
            self.keep(result);
        }
    }
}

fn unmatched(options: &ExportOptions, seen: &[String]) -> Vec<String> {
    options
        .topics
        .iter()
        .filter(|p| !seen.iter().any(|t| matches(p, t)))
        .cloned()
        .collect()
}

/// Exports the MCAP file `bytes` to the MCAP file `out`: the selected channels as they are,
/// plus their derived Foxglove channels, plus every attachment and metadata record. The
/// output is finished (indexes, summary) also when the input is damaged; the report's
/// outcome says where the input broke.
pub fn export_mcap(bytes: &[u8], out: &Path, options: &ExportOptions) -> Result<ExportReport, ExportError> {
    let compression = options.compression.unwrap_or_default();
    let mut copy = Copy {
        options,
        writer: RecordingWriter::open(out, compression, "sarex")?,
        foxglove: FoxgloveChannels::new(),
        channels: HashMap::new(),
        seen_topics: Vec::new(),
        report: ExportReport::default(),
        error: None,
    };
    if let Some(geometry) = first_map_geometry(bytes) {
        copy.foxglove.converter_mut().set_geometry(geometry);
    }
    let outcome = read::scan(bytes, &mut copy);
    if let Some(e) = copy.error {
        return Err(e.into());
    }
    copy.writer.finish()?;
    let mut report = copy.report;
    report.unmatched = unmatched(options, &copy.seen_topics);
    report.outcome = outcome;
    Ok(report)
}

/// Writes one JSON object per line to `out` for every decodable sarex message of the selected
/// topics of the MCAP file `bytes`, in file order:
/// `{"topic", "frame", "sequence", "payload"}` (plus `"log_time_ns"` with
/// [`ExportOptions::times`]), `payload` being [`Decoded::to_json`]. The header's times
/// (origin, trace) are left out.
pub fn export_jsonl(
    bytes: &[u8],
    out: &mut dyn Write,
    options: &ExportOptions,
) -> Result<ExportReport, ExportError> {
    let mut report = ExportReport::default();
    let mut seen: HashMap<u16, String> = HashMap::new();
    let mut error = None;
    let outcome = read::read_messages(bytes, |m| {
        seen.entry(m.channel.id)
            .or_insert_with(|| m.channel.topic.clone());
        if !options.selects(&m.channel.topic) {
            return ControlFlow::Continue(());
        }
        let decoded = sarex_type(m.channel).and_then(|t| codec::decode(t, m.data).ok());
        let Some((header, payload)) = decoded else {
            report.undecoded += 1;
            return ControlFlow::Continue(());
        };
        let mut line = serde_json::json!({
            "topic": m.channel.topic,
            "frame": header.frame,
            "sequence": header.sequence,
        });
        if options.times {
            line["log_time_ns"] = m.log_time.into();
        }
        line["payload"] = payload.to_json();
        let written = serde_json::to_writer(&mut *out, &line)
            .map_err(std::io::Error::from)
            .and_then(|()| out.write_all(b"\n"));
        match written {
            Ok(()) => {
                report.messages += 1;
                ControlFlow::Continue(())
            }
            Err(e) => {
                error = Some(e);
                ControlFlow::Break(())
            }
        }
    });
    if let Some(e) = error {
        return Err(e.into());
    }
    out.flush()?;
    let topics: Vec<String> = seen.into_values().collect();
    report.unmatched = unmatched(options, &topics);
    report.outcome = outcome;
    Ok(report)
}
