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
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sarex_stage_runtime::RuntimeError;

use crate::foxglove::{FoxgloveChannels, FoxgloveError};
use crate::tap::{TapError, Tapped, Taps};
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

/// Where one message is in its [`Batch`].
struct Entry {
    topic: usize,
    sequence: u64,
    log_time: u64,
    publish_time: u64,
    /// Its encoding ends here in the batch's data (and starts where the previous one ends).
    end: usize,
}

/// What the tap thread hands the writer thread at a time: the messages of one pass over the
/// topics (or [`BATCH_BYTES`] or [`BATCH_MESSAGES`] of them, whichever comes first), their
/// encodings one after the other. The writer sends each batch back emptied, and the tap fills
/// it again: a message costs no allocation and a batch one channel operation, where a
/// megabyte sample in a fresh buffer cost a page fault per 4 KiB and a small one a wake-up of
/// the writer.
#[derive(Default)]
struct Batch {
    data: Vec<u8>,
    entries: Vec<Entry>,
    /// When the first message was taken.
    since: Option<Instant>,
}

impl Batch {
    /// The messages, with their encodings.
    fn messages(&self) -> impl Iterator<Item = (&Entry, &[u8])> {
        let mut start = 0;
        self.entries.iter().map(move |e| {
            let data = &self.data[start..e.end];
            start = e.end;
            (e, data)
        })
    }
}

/// A batch is handed on once it holds this many bytes, ...
const BATCH_BYTES: usize = 4 << 20;
/// ... or this many messages, or at the end of a pass over the topics once its first message
/// is this old (the tap makes a pass at least every tick, so a message waits for the writer
/// at most about a tick): the writer thread, woken once per batch, spends its time writing
/// rather than waiting, and a small sample costs it no wake-up of its own.
const BATCH_MESSAGES: usize = 4096;
const BATCH_AGE: Duration = Duration::from_millis(1);
/// Batches the tap thread may queue for the writer before it blocks: at most about 256 MiB
/// waiting (64 batches of 4 MiB, each plus the sample that filled it).
const BACKLOG: usize = 64;
/// Emptied batches kept for reuse.
const SPARE: usize = 8;

/// The tap thread's side: encodes each sample into the current batch and hands full ones on.
struct Batcher {
    batch: Batch,
    to_writer: crossbeam_channel::Sender<Batch>,
    spare: crossbeam_channel::Receiver<Batch>,
    clock_offset: u64,
    /// Messages taken (shared with [`Recorder::messages`]).
    messages: Arc<AtomicU64>,
    /// Messages queued for the writer, not yet written (shared with the writer thread).
    backlog: Arc<AtomicUsize>,
    max_backlog: usize,
    encode_errors: Vec<u64>,
    writer_gone: bool,
}

impl Batcher {
    fn take(&mut self, s: &Tapped<'_>) {
        let start = self.batch.data.len();
        if s.encode(&mut self.batch.data).is_err() {
            self.batch.data.truncate(start);
            self.encode_errors[s.topic] += 1;
            return;
        }
        self.batch.since.get_or_insert_with(Instant::now);
        self.batch.entries.push(Entry {
            topic: s.topic,
            sequence: s.header.sequence,
            log_time: s.receive_ns + self.clock_offset,
            publish_time: s.published_ns() + self.clock_offset,
            end: self.batch.data.len(),
        });
        self.messages.fetch_add(1, Ordering::Relaxed);
        if self.batch.data.len() >= BATCH_BYTES || self.batch.entries.len() >= BATCH_MESSAGES {
            self.hand_on();
        }
    }

    /// At the end of a pass: hands the batch on if it has waited [`BATCH_AGE`].
    fn passed(&mut self) {
        if self.batch.since.is_some_and(|t| t.elapsed() >= BATCH_AGE) {
            self.hand_on();
        }
    }

    /// Sends the batch to the writer (blocking while its queue is full) and starts another.
    fn hand_on(&mut self) {
        if self.batch.entries.is_empty() {
            return;
        }
        let next = self.spare.try_recv().unwrap_or_default();
        let full = std::mem::replace(&mut self.batch, next);
        let queued = self.backlog.fetch_add(full.entries.len(), Ordering::Relaxed) + full.entries.len();
        self.max_backlog = self.max_backlog.max(queued);
        self.writer_gone |= self.to_writer.send(full).is_err();
    }
}

/// What the tap thread counted: lost and unencodable samples per topic, the deepest backlog.
type TapCounts = (Vec<u64>, Vec<u64>, usize);
/// What the writer thread wrote per topic: messages, bytes, samples that did not convert to
/// Foxglove messages.
type Written = (u64, u64, u64);

/// The writer thread: writes every batch's messages (and their Foxglove channels, if any),
/// sends the emptied batch back, and finishes the file when the tap thread is done.
fn write_batches(
    batches: crossbeam_channel::Receiver<Batch>,
    mut writer: RecordingWriter,
    mut foxglove: Option<FoxgloveChannels>,
    topics: usize,
    backlog: &AtomicUsize,
    spare: &crossbeam_channel::Sender<Batch>,
) -> Result<Vec<Written>, WriteError> {
    // (messages, bytes, Foxglove conversion failures) per topic
    let mut per_topic = vec![(0u64, 0u64, 0u64); topics];
    for mut batch in batches {
        for (m, data) in batch.messages() {
            writer.write(m.topic, m.sequence, m.log_time, m.publish_time, data)?;
            let converted = match foxglove.as_mut() {
                Some(derived) => match derived.write(
                    &mut writer,
                    m.topic,
                    m.sequence as u32,
                    m.log_time,
                    m.publish_time,
                    data,
                ) {
                    Ok(()) => true,
                    Err(FoxgloveError::Write(e)) => return Err(e),
                    Err(FoxgloveError::Decode(_)) => false,
                },
                None => true,
            };
            if let Some(t) = per_topic.get_mut(m.topic) {
                t.0 += 1;
                t.1 += data.len() as u64;
                t.2 += u64::from(!converted);
            }
        }
        backlog.fetch_sub(batch.entries.len(), Ordering::Relaxed);
        batch.data.clear();
        batch.entries.clear();
        batch.since = None;
        let _ = spare.try_send(batch);
    }
    writer.finish()?;
    Ok(per_topic)
}

/// A recording in progress.
pub struct Recorder {
    stop: Arc<AtomicBool>,
    messages: Arc<AtomicU64>,
    tap: JoinHandle<Result<TapCounts, RecordError>>,
    writer: JoinHandle<Result<Vec<Written>, WriteError>>,
    path: PathBuf,
    topics: Vec<Topic>,
    started: Instant,
}

/// How long [`Recorder::stop`] keeps draining after the topics go quiet (samples already
/// queued, e.g. the last ones of stages that have exited, are taken).
pub const SETTLE: Duration = Duration::from_millis(200);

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
        let (tx, rx) = crossbeam_channel::bounded::<Batch>(BACKLOG);
        let (spare_tx, spare_rx) = crossbeam_channel::bounded::<Batch>(SPARE);
        let backlog = Arc::new(AtomicUsize::new(0));
        let topics_n = options.topics.len();
        let writer_thread = {
            let backlog = backlog.clone();
            std::thread::Builder::new()
                .name("recorder-writer".into())
                .spawn(move || write_batches(rx, writer, foxglove, topics_n, &backlog, &spare_tx))
                .map_err(|_| RecordError::Thread("writer"))?
        };

        let stop = Arc::new(AtomicBool::new(false));
        let messages = Arc::new(AtomicU64::new(0));
        let (ready_tx, ready_rx) = crossbeam_channel::bounded::<Result<(), RecordError>>(1);
        let tap_thread = {
            let stop = stop.clone();
            let messages = messages.clone();
            let backlog = backlog.clone();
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
                    let batcher = std::cell::RefCell::new(Batcher {
                        batch: Batch::default(),
                        to_writer: tx,
                        spare: spare_rx,
                        clock_offset: clock_offset_ns(),
                        messages,
                        backlog,
                        max_backlog: 0,
                        encode_errors: vec![0u64; topics.len()],
                        writer_gone: false,
                    });
                    taps.run_in_passes(
                        Duration::from_millis(50),
                        SETTLE,
                        &|| stop.load(Ordering::SeqCst),
                        &mut |s| batcher.borrow_mut().take(s),
                        &mut || batcher.borrow_mut().passed(),
                    )?;
                    let mut batcher = batcher.into_inner();
                    batcher.hand_on();
                    // (the writer's own error, if it is gone, is reported when it is joined)
                    let _ = batcher.writer_gone;
                    Ok((taps.lost(), batcher.encode_errors, batcher.max_backlog))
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
