//! The recorder: taps a running pipeline's topics and writes every sample to an MCAP file.
//!
//! Two threads: the tap thread takes each sample off shared memory as soon as its publisher
//! notifies and encodes it (one copy, out of the loaned sample); the writer thread compresses
//! and writes. Between them a bounded queue: when the disk or the compressor cannot keep up,
//! the tap thread blocks, the topics' queues fill, and the publishers overwrite the oldest
//! samples. Those show up as gaps in the samples' sequence numbers, which the recorder counts
//! per topic and reports — it never loses a sample silently.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sarex_stage_runtime::RuntimeError;

use crate::foxglove::{FoxgloveChannels, FoxgloveError};
use crate::tap::{TapError, Taps};
use crate::write::{Compression, Provenance, RecordingWriter, Topic, WriteError, clock_offset_ns};

/// What to record, and where.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The topics.
    pub topics: Vec<Topic>,
    /// The output file.
    pub path: PathBuf,
    /// Chunk compression.
    pub compression: Compression,
    /// Where the run comes from.
    pub provenance: Provenance,
    /// Also write the Foxglove-viewable channels derived from each topic
    /// ([`crate::foxglove`]); the writer thread converts, the tap thread is unchanged.
    pub foxglove: bool,
    /// The recorder starts before the run's stages: every topic's first sample has sequence
    /// 0, so a missing first sample counts as lost too (attached to a running pipeline, a
    /// topic starts wherever the recorder finds it).
    pub from_start: bool,
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The topics could not be tapped.
    #[error(transparent)]
    Tap(#[from] TapError),
    /// iceoryx2 failed while recording.
    #[error(transparent)]
    Ipc(#[from] RuntimeError),
    /// A recorder thread ended abnormally.
    #[error("the recorder's {0} thread panicked")]
    Thread(&'static str),
}

/// One topic's figures.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct TopicReport {
    /// `stage.output`.
    pub topic: String,
    /// Messages written.
    pub messages: u64,
    /// Encoded bytes written.
    pub bytes: u64,
    /// Samples lost (gaps in the sequence numbers while recording).
    pub lost: u64,
    /// Samples that could not be encoded (not written).
    pub encode_errors: u64,
    /// Samples whose derived Foxglove messages could not be made (with `foxglove`; the
    /// sample itself was written).
    pub foxglove_errors: u64,
}

/// What a recording holds when it is finished.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordReport {
    /// The file.
    pub path: PathBuf,
    /// Per topic.
    pub topics: Vec<TopicReport>,
    /// Wall time recorded (s).
    pub duration_s: f64,
    /// Size of the file (bytes).
    pub file_bytes: u64,
    /// The deepest the queue to the writer got (messages).
    pub max_backlog: usize,
}

impl RecordReport {
    /// Samples lost on all topics.
    pub fn lost(&self) -> u64 {
        self.topics.iter().map(|t| t.lost).sum()
    }

    /// Messages written on all topics.
    pub fn messages(&self) -> u64 {
        self.topics.iter().map(|t| t.messages).sum()
    }
}

impl std::fmt::Display for RecordReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let bytes: u64 = self.topics.iter().map(|t| t.bytes).sum();
        writeln!(
            f,
            "recorded {}: {} messages, {:.1} MB of samples in {:.1} MB, {:.1} s",
            self.path.display(),
            self.messages(),
            bytes as f64 / 1e6,
            self.file_bytes as f64 / 1e6,
            self.duration_s
        )?;
        let width = self
            .topics
            .iter()
            .map(|t| t.topic.len())
            .max()
            .unwrap_or(5)
            .max(5);
        writeln!(
            f,
            "  {:width$}  {:>9}  {:>10}  {:>6}",
            "topic", "messages", "MB", "lost"
        )?;
        for t in &self.topics {
            writeln!(
                f,
                "  {:width$}  {:>9}  {:>10.2}  {:>6}",
                t.topic,
                t.messages,
                t.bytes as f64 / 1e6,
                t.lost
            )?;
        }
        for t in self.topics.iter().filter(|t| t.lost > 0) {
            writeln!(
                f,
                "warning: {} samples of `{}` were lost: the recorder could not keep up",
                t.lost, t.topic
            )?;
        }
        for t in self.topics.iter().filter(|t| t.encode_errors > 0) {
            writeln!(
                f,
                "warning: {} samples of `{}` could not be encoded",
                t.encode_errors, t.topic
            )?;
        }
        for t in self.topics.iter().filter(|t| t.foxglove_errors > 0) {
            writeln!(
                f,
                "warning: {} samples of `{}` have no Foxglove messages: they did not convert",
                t.foxglove_errors, t.topic
            )?;
        }
        Ok(())
    }
}

struct Message {
    topic: usize,
    sequence: u64,
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
}

/// What the tap thread counted: lost and unencodable samples per topic, the deepest backlog.
type Tapped = (Vec<u64>, Vec<u64>, usize);
/// What the writer thread wrote per topic: messages, bytes, samples that did not convert to
/// Foxglove messages.
type Written = (u64, u64, u64);

/// A recording in progress.
pub struct Recorder {
    stop: Arc<AtomicBool>,
    messages: Arc<AtomicU64>,
    tap: JoinHandle<Result<Tapped, RecordError>>,
    writer: JoinHandle<Result<Vec<Written>, WriteError>>,
    path: PathBuf,
    topics: Vec<Topic>,
    started: Instant,
}

/// How long [`Recorder::stop`] keeps draining after the topics go quiet (samples already
/// queued, e.g. the last ones of stages that have exited, are taken).
pub const SETTLE: Duration = Duration::from_millis(200);

/// Messages the tap thread may queue for the writer before it blocks.
const BACKLOG: usize = 1024;

impl Recorder {
    /// Creates the file, subscribes to every topic, and starts recording. Returns once the
    /// subscriptions exist: a stage started after this has every sample recorded.
    pub fn start(options: RecordOptions) -> Result<Recorder, RecordError> {
        let mut writer = RecordingWriter::create(
            &options.path,
            options.compression,
            &options.topics,
            &options.provenance,
        )?;
        let mut foxglove = None;
        if options.foxglove {
            let mut derived = FoxgloveChannels::new();
            for (i, topic) in options.topics.iter().enumerate() {
                derived.add_source(&mut writer, i, &topic.name, &topic.type_name)?;
            }
            foxglove = Some(derived);
        }
        let (tx, rx) = crossbeam_channel::bounded::<Message>(BACKLOG);
        let topics_n = options.topics.len();
        let writer_thread = std::thread::Builder::new()
            .name("recorder-writer".into())
            .spawn(move || {
                // (messages, bytes, Foxglove conversion failures) per topic
                let mut per_topic = vec![(0u64, 0u64, 0u64); topics_n];
                for m in rx {
                    writer.write(m.topic, m.sequence, m.log_time, m.publish_time, &m.data)?;
                    let converted = match foxglove.as_mut() {
                        Some(derived) => {
                            let sequence = m.sequence as u32;
                            match derived.write(
                                &mut writer,
                                m.topic,
                                sequence,
                                m.log_time,
                                m.publish_time,
                                &m.data,
                            ) {
                                Ok(()) => true,
                                Err(FoxgloveError::Write(e)) => return Err(e),
                                Err(FoxgloveError::Decode(_)) => false,
                            }
                        }
                        None => true,
                    };
                    if let Some(t) = per_topic.get_mut(m.topic) {
                        t.0 += 1;
                        t.1 += m.data.len() as u64;
                        t.2 += u64::from(!converted);
                    }
                }
                writer.finish()?;
                Ok(per_topic)
            })
            .map_err(|_| RecordError::Thread("writer"))?;

        let stop = Arc::new(AtomicBool::new(false));
        let messages = Arc::new(AtomicU64::new(0));
        let (ready_tx, ready_rx) = crossbeam_channel::bounded::<Result<(), RecordError>>(1);
        let tap_thread = {
            let stop = stop.clone();
            let messages = messages.clone();
            let prefix = options.prefix.clone();
            let topics = options.topics.clone();
            let from_start = options.from_start;
            std::thread::Builder::new()
                .name("recorder-tap".into())
                .spawn(move || {
                    let node_name = format!("recorder{}", std::process::id());
                    let mut taps = match Taps::open(&prefix, &node_name, &topics) {
                        Ok(mut taps) => {
                            if from_start {
                                taps.expect_from_start();
                            }
                            let _ = ready_tx.send(Ok(()));
                            taps
                        }
                        Err(e) => {
                            let _ = ready_tx.send(Err(e.into()));
                            return Ok((Vec::new(), Vec::new(), 0));
                        }
                    };
                    let clock_offset = clock_offset_ns();
                    let mut encode_errors = vec![0u64; topics.len()];
                    let mut max_backlog = 0;
                    let mut writer_gone = false;
                    taps.run(
                        Duration::from_millis(50),
                        SETTLE,
                        &|| stop.load(Ordering::SeqCst),
                        &mut |s| {
                            let mut data = Vec::new();
                            if s.encode(&mut data).is_err() {
                                encode_errors[s.topic] += 1;
                                return;
                            }
                            let published = s.published_ns();
                            let message = Message {
                                topic: s.topic,
                                sequence: s.header.sequence,
                                log_time: s.receive_ns + clock_offset,
                                publish_time: published + clock_offset,
                                data,
                            };
                            max_backlog = max_backlog.max(tx.len());
                            writer_gone |= tx.send(message).is_err();
                            messages.fetch_add(1, Ordering::Relaxed);
                        },
                    )?;
                    drop(tx);
                    let _ = writer_gone; // the writer's own error is reported when joined
                    Ok((taps.lost(), encode_errors, max_backlog))
                })
                .map_err(|_| RecordError::Thread("tap"))?
        };
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(RecordError::Thread("tap")),
        }
        Ok(Recorder {
            stop,
            messages,
            tap: tap_thread,
            writer: writer_thread,
            path: options.path,
            topics: options.topics,
            started: Instant::now(),
        })
    }

    /// Messages taken so far.
    pub fn messages(&self) -> u64 {
        self.messages.load(Ordering::Relaxed)
    }

    /// Stops: takes what is still queued, finishes the file (indexes, summary) and reports.
    pub fn stop(self) -> Result<RecordReport, RecordError> {
        self.stop.store(true, Ordering::SeqCst);
        let tapped = self.tap.join().map_err(|_| RecordError::Thread("tap"))?;
        let written = self.writer.join().map_err(|_| RecordError::Thread("writer"))?;
        let (lost, encode_errors, max_backlog) = tapped?;
        let written = written?;
        let topics = self
            .topics
            .iter()
            .enumerate()
            .map(|(i, t)| TopicReport {
                topic: t.name.clone(),
                messages: written.get(i).map_or(0, |w| w.0),
                bytes: written.get(i).map_or(0, |w| w.1),
                lost: lost.get(i).copied().unwrap_or(0),
                encode_errors: encode_errors.get(i).copied().unwrap_or(0),
                foxglove_errors: written.get(i).map_or(0, |w| w.2),
            })
            .collect();
        Ok(RecordReport {
            file_bytes: std::fs::metadata(&self.path).map_or(0, |m| m.len()),
            path: self.path,
            topics,
            duration_s: self.started.elapsed().as_secs_f64(),
            max_backlog,
        })
    }
}
