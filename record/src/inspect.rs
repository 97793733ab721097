//! What `sarex info` reports about an MCAP file.
//!
//! [`inspect`] scans the whole file once with [`crate::read::scan`] (decompressing every chunk,
//! so damage anywhere is found) and, when the file is intact and has a summary section, also
//! reads that summary with [`mcap::Summary`]: its statistics then give the counts and times,
//! because they also cover chunks sarex cannot decompress. Rates always come from the messages
//! actually read. [`FileInfo`] prints as a rosbag2-`info`-like report and serialises to JSON.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;
use std::sync::Arc;

use serde::Serialize;

use crate::read::{self, Attachment, Channel, ChunkInfo, Damage, Footer, Message, Metadata, Visitor};

/// Everything `sarex info` says about one file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileInfo {
    /// The file, as given.
    pub path: String,
    /// Its size (bytes).
    pub size_bytes: u64,
    /// The writing library, from the header record (`None` if no header was read).
    pub library: Option<String>,
    /// The profile, from the header record (often empty; `None` if no header was read).
    pub profile: Option<String>,
    /// Earliest message log time (ns), `None` without messages.
    pub start_ns: Option<u64>,
    /// Latest message log time (ns), `None` without messages.
    pub end_ns: Option<u64>,
    /// `end_ns - start_ns` (ns), 0 without messages.
    pub duration_ns: u64,
    /// Messages in the file (see [`FileInfo::counts_from`]).
    pub messages: u64,
    /// Chunk records in the file.
    pub chunks: u64,
    /// Chunks per compression, by compression name (`none` for uncompressed chunks); empty for
    /// an unchunked file.
    pub compression: Vec<CompressionCount>,
    /// Whether the file has a summary section (its footer's `summary_start` is not 0); `None`
    /// when reading stopped before the footer.
    pub summary_present: Option<bool>,
    /// Where the message counts and times come from.
    pub counts_from: CountSource,
    /// One entry per channel, by channel id.
    pub channels: Vec<ChannelInfo>,
    /// The attachment records, in file order.
    pub attachments: Vec<AttachmentInfo>,
    /// The metadata records, in file order.
    pub metadata: Vec<MetadataInfo>,
    /// Remarks that are not damage, e.g. "`/camera`: sarex cannot decode protobuf".
    pub notes: Vec<String>,
    /// What the reader passed over (see [`read::ReadOutcome::skipped`]).
    pub skipped: Vec<String>,
    /// Where reading stopped before the end of the file, and why.
    pub damage: Option<Damage>,
    /// Records that could not be read; reading resumed after each.
    pub bad_records: Vec<Damage>,
}

/// Chunks of one compression.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct CompressionCount {
    /// The compression name (`none`, `lz4`, `zstd`, ...).
    pub compression: String,
    /// Chunks compressed so.
    pub chunks: u64,
    /// Whether sarex can decompress them.
    pub supported: bool,
}

/// Where [`FileInfo`]'s counts and times come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CountSource {
    /// The summary section's statistics record.
    Summary,
    /// Counting the messages read (no summary, no statistics, or a damaged file).
    Scan,
}

/// Whether and how sarex decodes a channel's messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Decoding {
    /// sarex's own payloads: `bincode` with a schema named `sarex/<Name>/v<N>`.
    Sarex,
    /// JSON messages.
    Json,
    /// A ROS 2 type the replay takes from a bag (`cdr` messages of a `ros2msg` schema:
    /// images, camera info, poses, `/tf`, occupancy grids).
    Ros2,
    /// Anything else (protobuf, cdr, ros1, flatbuffer, bincode of a foreign type, ...).
    Unsupported,
}

/// One channel of a file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChannelInfo {
    /// The channel id.
    pub id: u16,
    /// The topic.
    pub topic: String,
    /// The schema name, `None` when schemaless.
    pub schema_name: Option<String>,
    /// The schema encoding, `None` when schemaless.
    pub schema_encoding: Option<String>,
    /// The message encoding.
    pub message_encoding: String,
    /// Messages on the channel (see [`FileInfo::counts_from`]).
    pub messages: u64,
    /// (n − 1) / (last − first log time) over the n messages read, in Hz; `None` with fewer
    /// than two messages read or no time between them.
    pub rate_hz: Option<f64>,
    /// Whether sarex decodes the messages.
    pub decoding: Decoding,
}

/// One attachment record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct AttachmentInfo {
    /// Its name.
    pub name: String,
    /// Its media type.
    pub media_type: String,
    /// Its content size (bytes).
    pub size_bytes: u64,
    /// When it was recorded (ns).
    pub log_time_ns: u64,
}

/// One metadata record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MetadataInfo {
    /// Its name.
    pub name: String,
    /// Its keys, sorted.
    pub keys: Vec<String>,
}

/// Whether `name` is a sarex payload schema name: `sarex/<Name>/v<N>`, with an ASCII
/// alphanumeric `<Name>` and a decimal `<N>`.
///
/// ```
/// use sarex_record::inspect::is_sarex_schema;
/// assert!(is_sarex_schema("sarex/DepthFrame/v1"));
/// assert!(!is_sarex_schema("sarex/DepthFrame"));
/// assert!(!is_sarex_schema("foxglove.CompressedImage"));
/// ```
pub fn is_sarex_schema(name: &str) -> bool {
    let mut parts = name.split('/');
    let (Some("sarex"), Some(type_name), Some(version), None) =
        (parts.next(), parts.next(), parts.next(), parts.next())
    else {
        return false;
    };
    let digits = version.strip_prefix('v').unwrap_or("");
    !type_name.is_empty()
        && type_name.chars().all(|c| c.is_ascii_alphanumeric())
        && !digits.is_empty()
        && digits.chars().all(|c| c.is_ascii_digit())
}

/// How sarex would decode a channel's messages.
pub fn decoding(channel: &Channel) -> Decoding {
    match channel.message_encoding.as_str() {
        "json" => Decoding::Json,
        "bincode" if channel.schema.as_ref().is_some_and(|s| is_sarex_schema(&s.name)) => Decoding::Sarex,
        "cdr"
            if channel.schema.as_ref().is_some_and(|s| {
                s.encoding == sarex_ros2::SCHEMA_ENCODING
                    && sarex_ros2::msgs::MessageType::named(&s.name).is_some()
            }) =>
        {
            Decoding::Ros2
        }
        _ => Decoding::Unsupported,
    }
}

/// Per-channel tallies of a scan.
struct ChannelTally {
    channel: Arc<Channel>,
    messages: u64,
    first_ns: u64,
    last_ns: u64,
}

#[derive(Default)]
struct Inspection {
    header: Option<(String, String)>,
    channels: BTreeMap<u16, ChannelTally>,
    compression: BTreeMap<String, (u64, bool)>,
    chunks: u64,
    attachments: Vec<AttachmentInfo>,
    metadata: Vec<MetadataInfo>,
    footer: Option<Footer>,
    start_ns: Option<u64>,
    end_ns: Option<u64>,
}

impl<'a> Visitor<'a> for Inspection {
    fn header(&mut self, profile: &str, library: &str) {
        self.header
            .get_or_insert_with(|| (profile.to_string(), library.to_string()));
    }
    fn channel(&mut self, channel: &Arc<Channel>) {
        self.channels.entry(channel.id).or_insert_with(|| ChannelTally {
            channel: Arc::clone(channel),
            messages: 0,
            first_ns: u64::MAX,
            last_ns: 0,
        });
    }
    fn chunk(&mut self, chunk: &ChunkInfo) {
        self.chunks += 1;
        let name = if chunk.compression.is_empty() {
            "none".to_string()
        } else {
            chunk.compression.clone()
        };
        let entry = self.compression.entry(name).or_insert((0, chunk.supported));
        entry.0 += 1;
    }
    fn message(&mut self, message: &Message<'_>) -> std::ops::ControlFlow<()> {
        if let Some(tally) = self.channels.get_mut(&message.channel.id) {
            tally.messages += 1;
            tally.first_ns = tally.first_ns.min(message.log_time);
            tally.last_ns = tally.last_ns.max(message.log_time);
        }
        let t = message.log_time;
        self.start_ns = Some(self.start_ns.map_or(t, |s| s.min(t)));
        self.end_ns = Some(self.end_ns.map_or(t, |e| e.max(t)));
        std::ops::ControlFlow::Continue(())
    }
    fn attachment(&mut self, attachment: Attachment<'a>) {
        self.attachments.push(AttachmentInfo {
            name: attachment.name,
            media_type: attachment.media_type,
            size_bytes: attachment.data.len() as u64,
            log_time_ns: attachment.log_time,
        });
    }
    fn metadata(&mut self, metadata: Metadata) {
        self.metadata.push(MetadataInfo {
            name: metadata.name,
            keys: metadata.entries.into_keys().collect(),
        });
    }
    fn footer(&mut self, footer: &Footer) {
        self.footer = Some(*footer);
    }
}

/// Inspects an MCAP file whose content is `bytes` (read from `path`, which is only reported).
/// Never fails: a damaged file gives what was readable, with [`FileInfo::damage`] and
/// [`FileInfo::bad_records`] saying where and why.
pub fn inspect(path: &Path, bytes: &[u8]) -> FileInfo {
    let mut seen = Inspection::default();
    let outcome = read::scan(bytes, &mut seen);
    let summary_present = seen.footer.map(|f| f.summary_start != 0);
    let mut notes = Vec::new();

    let mut channels: Vec<ChannelInfo> = seen
        .channels
        .values()
        .map(|tally| {
            let schema = tally.channel.schema.as_ref();
            let rate_hz = (tally.messages >= 2 && tally.last_ns > tally.first_ns)
                .then(|| (tally.messages - 1) as f64 / ((tally.last_ns - tally.first_ns) as f64 * 1e-9));
            ChannelInfo {
                id: tally.channel.id,
                topic: tally.channel.topic.clone(),
                schema_name: schema.map(|s| s.name.clone()),
                schema_encoding: schema.map(|s| s.encoding.clone()),
                message_encoding: tally.channel.message_encoding.clone(),
                messages: tally.messages,
                rate_hz,
                decoding: decoding(&tally.channel),
            }
        })
        .collect();
    let scanned = outcome.messages;
    let mut messages = scanned;
    let (mut start_ns, mut end_ns) = (seen.start_ns, seen.end_ns);
    let mut counts_from = CountSource::Scan;

    if summary_present == Some(true) && outcome.is_intact() {
        match mcap::Summary::read(bytes) {
            Ok(Some(summary)) => match summary.stats {
                Some(stats) => {
                    counts_from = CountSource::Summary;
                    messages = stats.message_count;
                    (start_ns, end_ns) = if stats.message_count > 0 {
                        (Some(stats.message_start_time), Some(stats.message_end_time))
                    } else {
                        (None, None)
                    };
                    if !stats.channel_message_counts.is_empty() {
                        for channel in &mut channels {
                            channel.messages = stats
                                .channel_message_counts
                                .get(&channel.id)
                                .copied()
                                .unwrap_or(0);
                        }
                    }
                    let unreadable_chunks = seen.compression.values().any(|&(_, supported)| !supported);
                    if stats.message_count != scanned && !unreadable_chunks {
                        notes.push(format!(
                            "the summary's statistics count {} messages, but {scanned} were read",
                            stats.message_count
                        ));
                    } else if stats.message_count != scanned {
                        notes.push(format!(
                            "{scanned} of the {} messages are in chunks sarex can read",
                            stats.message_count
                        ));
                    }
                }
                None => notes.push("the summary has no statistics record: counts are from the scan".into()),
            },
            Ok(None) => notes.push("the footer points to a summary section that is empty".into()),
            Err(error) => notes.push(format!(
                "the summary section is unreadable ({error}): counts are from the scan"
            )),
        }
    }

    for channel in &channels {
        if channel.decoding == Decoding::Unsupported {
            let why = match (channel.message_encoding.as_str(), &channel.schema_name) {
                ("bincode", Some(schema)) => format!("bincode of `{schema}`, which is not a sarex type"),
                ("bincode", None) => "schemaless bincode".to_string(),
                ("cdr", Some(schema)) => format!(
                    "the ROS 2 type `{schema}` (it uses {})",
                    sarex_ros2::msgs::USED_FROM_BAGS
                ),
                (encoding, _) => encoding.to_string(),
            };
            notes.push(format!("`{}`: sarex cannot decode {why}", channel.topic));
        }
    }
    channels.sort_by_key(|c| c.id);

    let (profile, library) = match seen.header {
        Some((profile, library)) => (Some(profile), Some(library)),
        None => (None, None),
    };
    FileInfo {
        path: path.display().to_string(),
        size_bytes: bytes.len() as u64,
        library,
        profile,
        start_ns,
        end_ns,
        duration_ns: match (start_ns, end_ns) {
            (Some(s), Some(e)) => e.saturating_sub(s),
            _ => 0,
        },
        messages,
        chunks: seen.chunks,
        compression: seen
            .compression
            .into_iter()
            .map(|(compression, (chunks, supported))| CompressionCount {
                compression,
                chunks,
                supported,
            })
            .collect(),
        summary_present,
        counts_from,
        channels,
        attachments: seen.attachments,
        metadata: seen.metadata,
        notes,
        skipped: outcome.skipped,
        damage: outcome.damage,
        bad_records: outcome.bad_records,
    }
}

impl FileInfo {
    /// Whether the whole file could be read: no damage and no bad records.
    pub fn is_intact(&self) -> bool {
        self.damage.is_none() && self.bad_records.is_empty()
    }
}

/// `bytes` as "4.0 KiB (4106 bytes)".
fn human_size(bytes: u64) -> String {
    const UNITS: [&str; 4] = ["KiB", "MiB", "GiB", "TiB"];
    if bytes < 1024 {
        return format!("{bytes} bytes");
    }
    let mut value = bytes as f64 / 1024.0;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < UNITS.len() {
        value /= 1024.0;
        unit += 1;
    }
    format!("{value:.1} {} ({bytes} bytes)", UNITS[unit])
}

/// A log time (ns since the Unix epoch) as "2023-11-14 22:13:20.000000000 UTC (1700000000 s)".
fn human_time(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let nanos = ns % 1_000_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let (year, month, day) = civil_from_days(days);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02}.{nanos:09} UTC ({ns} ns)",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// The proleptic Gregorian date of `days` since 1970-01-01 (H. Hinnant's `civil_from_days`).
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

/// Writes `rows` (the first is the heading) as columns padded to their widest cell, each line
/// indented by two spaces; the last column is not padded.
fn table(f: &mut fmt::Formatter<'_>, rows: &[Vec<String>]) -> fmt::Result {
    let columns = rows.iter().map(Vec::len).max().unwrap_or(0);
    let widths: Vec<usize> = (0..columns)
        .map(|c| {
            rows.iter()
                .filter_map(|r| r.get(c))
                .map(|s| s.chars().count())
                .max()
                .unwrap_or(0)
        })
        .collect();
    for row in rows {
        let mut line = String::from("  ");
        for (c, cell) in row.iter().enumerate() {
            if c + 1 == row.len() {
                line.push_str(cell);
            } else {
                line.push_str(&format!("{cell:<width$}  ", width = widths[c]));
            }
        }
        writeln!(f, "{}", line.trim_end())?;
    }
    Ok(())
}

impl fmt::Display for FileInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let unknown = || "(unknown)".to_string();
        writeln!(f, "File:          {}", self.path)?;
        writeln!(f, "Size:          {}", human_size(self.size_bytes))?;
        writeln!(
            f,
            "Library:       {}",
            self.library.clone().unwrap_or_else(unknown)
        )?;
        let profile = match self.profile.as_deref() {
            Some("") => "(none)".to_string(),
            Some(profile) => profile.to_string(),
            None => unknown(),
        };
        writeln!(f, "Profile:       {profile}")?;
        let time = |t: Option<u64>| t.map_or_else(|| "-".to_string(), human_time);
        writeln!(f, "Start:         {}", time(self.start_ns))?;
        writeln!(f, "End:           {}", time(self.end_ns))?;
        writeln!(f, "Duration:      {:.3} s", self.duration_ns as f64 * 1e-9)?;
        let source = match self.counts_from {
            CountSource::Summary => "from the summary's statistics",
            CountSource::Scan => "counted by reading the file",
        };
        writeln!(f, "Messages:      {} ({source})", self.messages)?;
        if self.chunks == 0 {
            writeln!(f, "Compression:   none, unchunked")?;
        } else {
            let per: Vec<String> = self
                .compression
                .iter()
                .map(|c| {
                    let unsupported = if c.supported { "" } else { ", unsupported" };
                    format!(
                        "{}: {} chunk{}{unsupported}",
                        c.compression,
                        c.chunks,
                        plural(c.chunks)
                    )
                })
                .collect();
            // (the total only beside several compressions: one is its own total)
            match per.as_slice() {
                [one] => writeln!(f, "Compression:   {one}")?,
                _ => writeln!(f, "Compression:   {} ({} chunks)", per.join("; "), self.chunks)?,
            }
        }
        let summary = match self.summary_present {
            Some(true) => "present",
            Some(false) => "absent",
            None => "unknown (the footer was not reached)",
        };
        writeln!(f, "Summary:       {summary}")?;
        writeln!(f, "Channels:      {}", self.channels.len())?;
        if !self.channels.is_empty() {
            let mut rows = vec![
                [
                    "id",
                    "topic",
                    "schema",
                    "schema encoding",
                    "message encoding",
                    "messages",
                    "rate",
                    "decode",
                ]
                .map(String::from)
                .to_vec(),
            ];
            for c in &self.channels {
                rows.push(vec![
                    c.id.to_string(),
                    c.topic.clone(),
                    c.schema_name.clone().unwrap_or_else(|| "(schemaless)".into()),
                    c.schema_encoding.clone().unwrap_or_else(|| "-".into()),
                    c.message_encoding.clone(),
                    c.messages.to_string(),
                    c.rate_hz.map_or_else(|| "-".into(), |r| format!("{r:.2} Hz")),
                    match c.decoding {
                        Decoding::Sarex => "sarex",
                        Decoding::Json => "json",
                        Decoding::Ros2 => "ros2",
                        Decoding::Unsupported => "no",
                    }
                    .into(),
                ]);
            }
            table(f, &rows)?;
        }
        writeln!(f, "Attachments:   {}", self.attachments.len())?;
        if !self.attachments.is_empty() {
            let mut rows = vec![["name", "media type", "size"].map(String::from).to_vec()];
            for a in &self.attachments {
                rows.push(vec![
                    a.name.clone(),
                    a.media_type.clone(),
                    human_size(a.size_bytes),
                ]);
            }
            table(f, &rows)?;
        }
        writeln!(f, "Metadata:      {}", self.metadata.len())?;
        if !self.metadata.is_empty() {
            let mut rows = vec![["name", "keys"].map(String::from).to_vec()];
            for m in &self.metadata {
                let keys = if m.keys.is_empty() {
                    "(none)".to_string()
                } else {
                    m.keys.join(", ")
                };
                rows.push(vec![m.name.clone(), keys]);
            }
            table(f, &rows)?;
        }
        for (title, lines) in [("Notes:", &self.notes), ("Skipped:", &self.skipped)] {
            if !lines.is_empty() {
                writeln!(f, "{title}")?;
                for line in lines {
                    writeln!(f, "  - {line}")?;
                }
            }
        }
        if !self.bad_records.is_empty() {
            writeln!(f, "Bad records:")?;
            for damage in &self.bad_records {
                writeln!(f, "  - {damage}")?;
            }
        }
        if let Some(damage) = &self.damage {
            writeln!(f, "Damage:        {damage}")?;
        }
        Ok(())
    }
}

fn plural(n: u64) -> &'static str {
    if n == 1 { "" } else { "s" }
}
