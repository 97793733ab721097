//! Writing a recording: one MCAP file per run, one channel per topic.
//!
//! What a file holds, besides the messages:
//! - header: profile `sarex`, library `sarex <version> (mcap 0.26)`;
//! - one schema per payload type, named by its versioned type name (`sarex/DepthFrame/v1`),
//!   encoding [`SCHEMA_ENCODING`], data the encoding's layout ([`Recordable::LAYOUT`]);
//! - one channel per topic (`sensor.depth`), message encoding [`MESSAGE_ENCODING`], with the
//!   metadata a reader needs: `sarex.type`, `sarex.type_version`, `sarex.capacities` (the
//!   payload capacities of the build that recorded it, JSON), `sarex.pipeline` (the pipeline
//!   file) and `sarex.stage` / `sarex.output`;
//! - the pipeline file as an attachment (`pipeline.toml`) and a metadata record `sarex.run`
//!   (pipeline name and path, seed, recorder);
//! - with `--foxglove` (or in a `sarex export` output) also the JSON channels derived from
//!   each topic ([`crate::foxglove`]), metadata `sarex.derived_from` naming their source;
//! - zstd chunks at level 1 (or another zstd level, lz4, or none), message and chunk indexes,
//!   statistics and the summary.
//!
//! Message times: `log_time` is when the recorder took the sample (CLOCK_REALTIME, ns since
//! the Unix epoch, as viewers expect); `publish_time` is the sample's last publish time from
//! its header, moved to the same clock. The sequence is the sample's own per-topic sequence
//! number (its low 32 bits).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::codec::{MESSAGE_ENCODING, PayloadVisitor, Recordable, SCHEMA_ENCODING, visit_type};

/// How chunks are compressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compression {
    /// zstd at `level`: 1, its fastest positive level, by default (a recorder has to keep up
    /// with the pipeline: `sarex bench record` measured level 1 writing megabyte samples
    /// 1.3–2.3× as fast as the library default, level 3, for files 0–11 % larger); zstd's
    /// negative ("fast") levels trade ratio for more speed still.
    Zstd {
        /// A zstd compression level, in [`zstd_levels`].
        level: i32,
    },
    /// lz4 (the mcap library's level): faster than zstd, larger files.
    Lz4,
    /// No compression.
    None,
}

/// The zstd level of the default [`Compression`].
pub const ZSTD_LEVEL: i32 = 1;

impl Default for Compression {
    fn default() -> Self {
        Compression::ZSTD
    }
}

/// The levels zstd takes, its negative "fast" levels included (from the linked library).
pub fn zstd_levels() -> std::ops::RangeInclusive<i32> {
    zstd::compression_level_range()
}

impl Compression {
    /// zstd at the default level, [`ZSTD_LEVEL`].
    pub const ZSTD: Compression = Compression::Zstd { level: ZSTD_LEVEL };
}

impl std::fmt::Display for Compression {
    /// As its `FromStr` reads it: `zstd` (the default level), `zstd:LEVEL`,
    /// `lz4`, `none`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Compression::Zstd { level: ZSTD_LEVEL } => f.write_str("zstd"),
            Compression::Zstd { level } => write!(f, "zstd:{level}"),
            Compression::Lz4 => f.write_str("lz4"),
            Compression::None => f.write_str("none"),
        }
    }
}

impl std::str::FromStr for Compression {
    type Err = String;

    /// `zstd`, `zstd:LEVEL` (a level zstd takes, e.g. `zstd:-3`), `lz4` or `none`.
    fn from_str(text: &str) -> Result<Compression, String> {
        match text.split_once(':') {
            None if text == "zstd" => Ok(Compression::ZSTD),
            None if text == "lz4" => Ok(Compression::Lz4),
            None if text == "none" => Ok(Compression::None),
            Some(("zstd", level)) => {
                let levels = zstd_levels();
                match level.parse::<i32>() {
                    Ok(level) if levels.contains(&level) => Ok(Compression::Zstd { level }),
                    _ => Err(format!(
                        "`{level}` is not a zstd level: zstd takes {} to {} (negative levels are its fastest)",
                        levels.start(),
                        levels.end()
                    )),
                }
            }
            _ => Err(format!(
                "`{text}` is not a compression: choose zstd, zstd:LEVEL (e.g. zstd:-3), lz4 or none"
            )),
        }
    }
}

/// Where a recording comes from (the channel metadata and the `sarex.run` record).
#[derive(Debug, Clone, Default)]
pub struct Provenance {
    /// The pipeline's name.
    pub pipeline_name: String,
    /// The pipeline file.
    pub pipeline_path: Option<PathBuf>,
    /// The pipeline file's text (attached as `pipeline.toml`).
    pub pipeline_text: Option<String>,
    /// The run's seed.
    pub seed: Option<u64>,
    /// Anything else to put in the `sarex.run` record.
    pub extra: BTreeMap<String, String>,
}

/// A topic to record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    /// `stage.output`.
    pub name: String,
    /// Its payload type name.
    pub type_name: String,
}

/// Why writing a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The file could not be created.
    #[error("creating {path}: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The MCAP writer failed (disk full, ...).
    #[error("writing {path}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What mcap said.
        source: mcap::McapError,
    },
    /// A topic's type is not a payload this build can record.
    #[error("topic `{topic}`: sarex cannot record payload type `{type_name}`")]
    UnknownType {
        /// The topic.
        topic: String,
        /// Its type.
        type_name: String,
    },
}

/// The capacities the payloads of this build have (a reader checks a recording fits its own).
pub fn capacities_json() -> String {
    use sarex_ipc_types as t;
    serde_json::json!({
        "max_image_width": t::MAX_IMAGE_WIDTH,
        "max_image_height": t::MAX_IMAGE_HEIGHT,
        "max_map_side": t::MAX_MAP_SIDE,
        "max_detections": t::MAX_DETECTIONS,
        "max_classes": t::MAX_CLASSES,
        "max_concepts": t::MAX_CONCEPTS,
        "max_targets": t::MAX_TARGETS,
        "max_costmaps": t::MAX_COSTMAPS,
        "max_trace_hops": t::MAX_TRACE_HOPS,
    })
    .to_string()
}

/// An open recording.
pub struct RecordingWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: Vec<u16>,
    schemas: BTreeMap<(String, String, Vec<u8>), u16>,
    bytes: u64,
    messages: u64,
}

struct Layout;
impl PayloadVisitor for Layout {
    type Output = &'static str;
    fn visit<P: Recordable>(self) -> &'static str {
        P::LAYOUT
    }
}

impl RecordingWriter {
    /// Creates `path` with a channel per topic (channel `i` is `topics[i]`).
    pub fn create(
        path: &Path,
        compression: Compression,
        topics: &[Topic],
        provenance: &Provenance,
    ) -> Result<RecordingWriter, WriteError> {
        let mut writer = RecordingWriter::open(path, compression, "sarex")?;
        let capacities = capacities_json();
        for topic in topics {
            let layout = visit_type(&topic.type_name, Layout).ok_or_else(|| WriteError::UnknownType {
                topic: topic.name.clone(),
                type_name: topic.type_name.clone(),
            })?;
            let schema = writer.add_schema(&topic.type_name, SCHEMA_ENCODING, layout.as_bytes())?;
            let (stage, output) = topic.name.split_once('.').unwrap_or((&topic.name, ""));
            let mut metadata = BTreeMap::from([
                ("sarex.type".to_owned(), topic.type_name.clone()),
                (
                    "sarex.type_version".to_owned(),
                    topic.type_name.rsplit('/').next().unwrap_or("").to_owned(),
                ),
                ("sarex.capacities".to_owned(), capacities.clone()),
                ("sarex.stage".to_owned(), stage.to_owned()),
                ("sarex.output".to_owned(), output.to_owned()),
            ]);
            if let Some(p) = &provenance.pipeline_path {
                metadata.insert("sarex.pipeline".to_owned(), p.display().to_string());
            }
            let channel = writer.add_channel(schema, &topic.name, MESSAGE_ENCODING, &metadata)?;
            writer.channels.push(channel);
        }
        let now = realtime_ns();
        if let Some(text) = &provenance.pipeline_text {
            writer.attach("pipeline.toml", "application/toml", now, now, text.as_bytes())?;
        }
        let mut run = provenance.extra.clone();
        run.insert("pipeline".to_owned(), provenance.pipeline_name.clone());
        if let Some(p) = &provenance.pipeline_path {
            run.insert("pipeline_path".to_owned(), p.display().to_string());
        }
        if let Some(seed) = provenance.seed {
            run.insert("seed".to_owned(), seed.to_string());
        }
        run.insert(
            "recorder".to_owned(),
            format!("sarex {}", env!("CARGO_PKG_VERSION")),
        );
        writer.write_metadata("sarex.run", run)?;
        Ok(writer)
    }

    /// Creates `path` with an MCAP header of profile `profile` and nothing else yet: the
    /// caller adds schemas, channels, messages, attachments and metadata (what `sarex export`
    /// does to copy a file's channels as they are). [`RecordingWriter::write`] has no topics
    /// to write to on such a writer; use [`RecordingWriter::write_to_channel`].
    pub fn open(path: &Path, compression: Compression, profile: &str) -> Result<RecordingWriter, WriteError> {
        let file = File::create(path).map_err(|source| WriteError::Create {
            path: path.to_owned(),
            source,
        })?;
        let options = mcap::WriteOptions::new()
            .profile(profile)
            .library(format!("sarex {} (mcap 0.26)", env!("CARGO_PKG_VERSION")))
            .compression(match compression {
                Compression::Zstd { .. } => Some(mcap::Compression::Zstd),
                Compression::Lz4 => Some(mcap::Compression::Lz4),
                Compression::None => None,
            })
            .compression_level(match compression {
                // (the mcap crate takes the level as a `u32` and hands zstd `level as i32`:
                // the same bits, so a negative level arrives as itself)
                Compression::Zstd { level } => level as u32,
                // (the library's default)
                Compression::Lz4 | Compression::None => 0,
            })
            // 1 MiB chunks (before compression): a truncated file loses at most about that much.
            .chunk_size(Some(1 << 20))
            // Compress on the writer's own thread: the machine's other cores run the pipeline.
            .compression_threads(0);
        let writer = options
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|source| WriteError::Mcap {
                path: path.to_owned(),
                source,
            })?;
        Ok(RecordingWriter {
            path: path.to_owned(),
            writer,
            channels: Vec::new(),
            schemas: BTreeMap::new(),
            bytes: 0,
            messages: 0,
        })
    }

    fn mcap_err(&self) -> impl FnOnce(mcap::McapError) -> WriteError + use<> {
        let path = self.path.clone();
        move |source| WriteError::Mcap { path, source }
    }

    /// Adds a schema (once: the same name, encoding and data give the same id) and returns
    /// its id.
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> Result<u16, WriteError> {
        let key = (name.to_owned(), encoding.to_owned(), data.to_vec());
        if let Some(&id) = self.schemas.get(&key) {
            return Ok(id);
        }
        let id = self
            .writer
            .add_schema(name, encoding, data)
            .map_err(self.mcap_err())?;
        self.schemas.insert(key, id);
        Ok(id)
    }

    /// Adds a channel on `topic` (schema id 0: no schema) and returns its id.
    pub fn add_channel(
        &mut self,
        schema: u16,
        topic: &str,
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16, WriteError> {
        self.writer
            .add_channel(schema, topic, message_encoding, metadata)
            .map_err(self.mcap_err())
    }

    /// Writes an attachment record.
    pub fn attach(
        &mut self,
        name: &str,
        media_type: &str,
        log_time: u64,
        create_time: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        self.writer
            .attach(&mcap::Attachment {
                log_time,
                create_time,
                name: name.to_owned(),
                media_type: media_type.to_owned(),
                data: std::borrow::Cow::Borrowed(data),
            })
            .map_err(self.mcap_err())
    }

    /// Writes a metadata record.
    pub fn write_metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), WriteError> {
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: name.to_owned(),
                metadata: entries,
            })
            .map_err(self.mcap_err())
    }

    /// Writes one message on a channel added with [`RecordingWriter::add_channel`] (counted
    /// in [`RecordingWriter::written`] like any other).
    pub fn write_to_channel(
        &mut self,
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence,
                    log_time,
                    publish_time,
                },
                data,
            )
            .map_err(self.mcap_err())?;
        self.bytes += data.len() as u64;
        self.messages += 1;
        Ok(())
    }

    /// Writes one message on topic `topic` (an index into the topics it was created with).
    pub fn write(
        &mut self,
        topic: usize,
        sequence: u64,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), WriteError> {
        let Some(&channel_id) = self.channels.get(topic) else {
            return Ok(());
        };
        self.write_to_channel(channel_id, sequence as u32, log_time, publish_time, data)
    }

    /// Messages and payload bytes written so far.
    pub fn written(&self) -> (u64, u64) {
        (self.messages, self.bytes)
    }

    /// Writes the last chunk, the indexes and the summary, and closes the file.
    pub fn finish(mut self) -> Result<(), WriteError> {
        let path = self.path.clone();
        let mcap_err = |source| WriteError::Mcap { path, source };
        self.writer.finish().map_err(mcap_err)?;
        let file = self.writer.into_inner();
        file.into_inner()
            .map_err(|e| e.into_error())
            .and_then(|f| f.sync_all())
            .map_err(|source| WriteError::Create {
                path: self.path.clone(),
                source,
            })
    }
}

/// CLOCK_REALTIME, ns since the Unix epoch.
pub fn realtime_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// CLOCK_REALTIME − CLOCK_MONOTONIC, taken once per process: what turns a sample's monotonic
/// stamps into the wall-clock times a recording holds. One offset for every recorder and live
/// view of a process, so the same sample gets the same time in each (fixed for the process's
/// life: a clock step by NTP later is not followed).
pub fn clock_offset_ns() -> u64 {
    static OFFSET: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *OFFSET.get_or_init(|| realtime_ns().saturating_sub(sarex_stage_runtime::monotonic_ns()))
}

#[cfg(test)]
mod tests {
    use std::ops::ControlFlow;

    use super::*;

    /// 48 messages of 64 KiB (three 1 MiB chunks) of slowly varying 16-bit values: content
    /// each zstd level compresses to a different size.
    fn messages() -> Vec<Vec<u8>> {
        (0..48u32)
            .map(|m| {
                (0..32_768u32)
                    .flat_map(|i| (((i / 7 + m * 3) % 509) as u16 ^ (i % 5) as u16).to_le_bytes())
                    .collect()
            })
            .collect()
    }

    /// The bytes of a file of [`messages`] on one channel, written with `compression`.
    fn file(dir: &Path, compression: Compression) -> Vec<u8> {
        let path = dir.join(format!("{compression}.mcap"));
        let mut writer = RecordingWriter::open(&path, compression, "sarex").expect("open");
        let channel = writer
            .add_channel(0, "test.values", "application/octet-stream", &BTreeMap::new())
            .expect("channel");
        for (i, message) in messages().iter().enumerate() {
            writer
                .write_to_channel(channel, i as u32, i as u64, i as u64, message)
                .expect("write");
        }
        writer.finish().expect("finish");
        std::fs::read(&path).expect("read back")
    }

    #[test]
    fn a_zstd_level_reaches_zstd_and_the_file_reads_back_whole() {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut sizes = Vec::new();
        for level in [-7, ZSTD_LEVEL, 9] {
            let bytes = file(dir.path(), Compression::Zstd { level });
            let summary = mcap::Summary::read(&bytes).expect("summary").expect("a summary");
            assert_eq!(summary.chunk_indexes.len(), 3, "level {level}: chunks");
            for index in &summary.chunk_indexes {
                assert_eq!(index.compression, "zstd", "level {level}");
            }
            let mut read = Vec::new();
            let outcome = crate::read::read_messages(&bytes, |m| {
                read.push(m.data.to_vec());
                ControlFlow::Continue(())
            });
            assert!(outcome.is_intact(), "level {level}: {outcome:?}");
            assert!(
                read == messages(),
                "level {level}: the messages read back as written"
            );
            sizes.push(bytes.len());
        }
        // (a level lost on the way, the library's default used instead, would give equal
        // sizes; a negative level taken as a large unsigned one, the smallest file)
        assert!(
            sizes[0] > sizes[1] && sizes[1] > sizes[2],
            "files at zstd -7, 1, 9 shrink with the level: {sizes:?} bytes"
        );
    }

    #[test]
    fn a_compression_reads_as_it_is_written_and_a_wrong_one_is_named() {
        for text in ["zstd", "zstd:-3", "zstd:19", "lz4", "none"] {
            let compression: Compression = text.parse().expect(text);
            assert_eq!(compression.to_string(), text);
        }
        assert_eq!("zstd:1".parse::<Compression>(), Ok(Compression::ZSTD));
        assert_eq!("zstd".parse::<Compression>(), Ok(Compression::default()));
        let levels = zstd_levels();
        assert!(*levels.start() < 0 && *levels.end() >= 19, "{levels:?}");
        let too_high = format!("zstd:{}", levels.end() + 1);
        for (text, said) in [
            (too_high.as_str(), "is not a zstd level"),
            ("zstd:fast", "`fast` is not a zstd level"),
            ("zstd:", "`` is not a zstd level"),
            ("gzip", "`gzip` is not a compression"),
            ("lz4:3", "`lz4:3` is not a compression"),
        ] {
            let error = text.parse::<Compression>().expect_err(text);
            assert!(error.contains(said), "{text}: {error}");
        }
    }
}
