//! The player: publishes a recording's messages into a pipeline, frame by frame, in place of
//! the source stage that recorded them (the sensor bridge's `replay` source).
//!
//! A reader thread reads the file and queues the messages of the replayed topics (a bounded
//! queue: a long recording is never all in memory); the stage takes them one recorded frame
//! at a time — every message whose header has the same `frame` — and publishes each on its
//! own output, decoded straight into the loaned sample, with a fresh header: frame `k` (the
//! k-th frame of this replay), origin now. A message that does not decode or validate is
//! counted as malformed and dropped; a damaged file is replayed up to the damage.

use std::path::PathBuf;
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, bounded};
use sarex_stage_runtime::{Output, Runtime, RuntimeError, Stamp, monotonic_ns};

use crate::codec::{self, PayloadVisitor, Recordable, visit_type};
use crate::read::read_messages;

/// How to play a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct PlayOptions {
    /// The recording.
    pub path: PathBuf,
    /// Start this far (ns of log time) into the recording.
    pub start_offset_ns: u64,
    /// Start over at the end.
    pub looped: bool,
}

/// Why the player could not start.
#[derive(Debug, thiserror::Error)]
pub enum PlayError {
    /// An output could not be created.
    #[error(transparent)]
    Ipc(#[from] RuntimeError),
    /// An output's payload type cannot be replayed.
    #[error("output `{output}`: sarex cannot replay payload type `{type_name}`")]
    UnknownType {
        /// The output.
        output: String,
        /// Its type.
        type_name: String,
    },
    /// The reader thread could not start.
    #[error("cannot start the recording reader")]
    Thread,
}

trait ErasedOutput {
    /// Decodes `data` into a loaned sample and sends it; `Ok(false)` when the message was
    /// malformed (counted, not sent).
    fn publish(&mut self, rt: &mut Runtime, stamp: &Stamp, data: &[u8]) -> Result<bool, RuntimeError>;
}

struct Typed<P: Recordable>(Output<P>);

impl<P: Recordable> ErasedOutput for Typed<P> {
    fn publish(&mut self, rt: &mut Runtime, stamp: &Stamp, data: &[u8]) -> Result<bool, RuntimeError> {
        let mut loaned = P::loan_to_fill(&self.0)?;
        let decoded = codec::decode_into(data, loaned.payload_mut())
            .map_err(|e| e.to_string())
            .and_then(|_| loaned.payload_mut().validate().map_err(|e| e.to_string()));
        match decoded {
            Ok(()) => {
                self.0.send(rt, stamp, loaned)?;
                Ok(true)
            }
            Err(e) => {
                rt.counters.malformed += 1;
                eprintln!("{}: dropped a malformed recorded message: {e}", self.0.name());
                Ok(false)
            }
        }
    }
}

struct Create<'a> {
    rt: &'a mut Runtime,
    output: &'a str,
}

impl PayloadVisitor for Create<'_> {
    type Output = Result<Box<dyn ErasedOutput>, RuntimeError>;
    fn visit<P: Recordable>(self) -> Self::Output {
        Ok(Box::new(Typed(Output::<P>::create(self.rt, self.output)?)))
    }
}

/// What the reader thread hands the stage.
enum Item {
    /// A message of output `output` from recorded frame `frame` of pass `pass` over the file.
    Message {
        pass: u64,
        frame: u64,
        message: Recorded,
    },
    /// The end of one pass over the file (with what went wrong, if anything).
    End {
        /// Damage or skipped channels, for the log.
        notes: Vec<String>,
        /// Another pass follows.
        again: bool,
    },
}

/// One recorded message to publish.
struct Recorded {
    output: usize,
    log_time: u64,
    data: Vec<u8>,
}

/// A recording's messages of one frame may be interleaved with those of the next few (the
/// recorder drains its topics one after the other): a frame is complete once a message of a
/// frame this much later has been read, or the pass is over.
pub const FRAME_WINDOW: u64 = 8;

/// What [`Player::publish_frame`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Frame {
    /// Published the messages of one recorded frame.
    Published {
        /// Messages published.
        messages: usize,
        /// Log time of its first message.
        log_time: u64,
    },
    /// The recording is over (and not looped).
    End,
}

/// A recording being played into a stage's outputs.
pub struct Player {
    outputs: Vec<Box<dyn ErasedOutput>>,
    rx: Receiver<Item>,
    /// Messages read ahead, by (pass, recorded frame).
    frames: std::collections::BTreeMap<(u64, u64), Vec<Recorded>>,
    /// The latest (pass, frame) read, and whether the reader is done.
    newest: Option<(u64, u64)>,
    finished: bool,
    reader: Option<JoinHandle<()>>,
    /// Notes from the reader (damage, skipped channels), reported once.
    pub notes: Vec<String>,
    passes: u64,
}

impl Player {
    /// Creates the stage's outputs (`(name, type name)`; output `o` of stage `s` replays the
    /// recorded topic `s.o`, when `topics` includes it) and starts reading.
    pub fn open(
        rt: &mut Runtime,
        outputs: &[(&str, &str)],
        topics: &[String],
        options: &PlayOptions,
    ) -> Result<Player, PlayError> {
        let mut ports = Vec::with_capacity(outputs.len());
        let mut wanted = Vec::new();
        for (name, type_name) in outputs {
            let create = Create { rt, output: name };
            let port = visit_type(type_name, create).ok_or_else(|| PlayError::UnknownType {
                output: name.to_string(),
                type_name: type_name.to_string(),
            })??;
            ports.push(port);
            let topic = format!("{}.{name}", rt.config.name);
            if topics.is_empty() || topics.contains(&topic) {
                wanted.push((topic, type_name.to_string()));
            } else {
                wanted.push((String::new(), String::new()));
            }
        }
        let (tx, rx) = bounded::<Item>(64);
        let options = options.clone();
        let reader = std::thread::Builder::new()
            .name("replay-reader".into())
            .spawn(move || read_passes(&options, &wanted, &tx))
            .map_err(|_| PlayError::Thread)?;
        Ok(Player {
            outputs: ports,
            rx,
            frames: std::collections::BTreeMap::new(),
            newest: None,
            finished: false,
            reader: Some(reader),
            notes: Vec::new(),
            passes: 0,
        })
    }

    /// Reads ahead until the earliest frame held is complete (or the reader is done).
    fn fill(&mut self) {
        loop {
            let complete = match (self.frames.keys().next(), self.newest) {
                (Some(&(pass, frame)), Some((newest_pass, newest_frame))) => {
                    newest_pass > pass || newest_frame > frame.saturating_add(FRAME_WINDOW)
                }
                _ => false,
            };
            if complete || self.finished {
                return;
            }
            match self.rx.recv() {
                Ok(Item::Message { pass, frame, message }) => {
                    self.newest = Some(self.newest.map_or((pass, frame), |n| n.max((pass, frame))));
                    self.frames.entry((pass, frame)).or_default().push(message);
                }
                Ok(Item::End { notes, again }) => {
                    self.end_of_pass(notes);
                    if again {
                        // everything held belongs to the finished pass: it is complete
                        self.newest = self.newest.map(|(pass, frame)| (pass + 1, frame));
                    } else {
                        self.finished = true;
                    }
                }
                Err(_) => self.finished = true,
            }
        }
    }

    /// Log time of the next frame's first message (blocks until the reader has the frame);
    /// `None` at the end.
    pub fn peek_log_time(&mut self) -> Option<u64> {
        self.fill();
        let (_, first) = self.frames.iter().next()?;
        first.iter().map(|m| m.log_time).min()
    }

    fn end_of_pass(&mut self, notes: Vec<String>) {
        self.passes += 1;
        for note in notes {
            if !self.notes.contains(&note) {
                eprintln!("replay: {note}");
                self.notes.push(note);
            }
        }
    }

    /// Completed passes over the file.
    pub fn passes(&self) -> u64 {
        self.passes
    }

    /// Publishes every message of the next recorded frame as frame `frame` of this run, in
    /// their recorded order.
    pub fn publish_frame(&mut self, rt: &mut Runtime, frame: u64) -> Result<Frame, RuntimeError> {
        self.fill();
        let Some((_, mut group)) = self.frames.pop_first() else {
            return Ok(Frame::End);
        };
        group.sort_by_key(|m| m.log_time);
        let stamp = Stamp::origin(frame, monotonic_ns());
        let mut messages = 0;
        for m in &group {
            if let Some(port) = self.outputs.get_mut(m.output)
                && port.publish(rt, &stamp, &m.data)?
            {
                messages += 1;
            }
        }
        Ok(Frame::Published {
            messages,
            log_time: group.first().map_or(0, |m| m.log_time),
        })
    }
}

/// What the replay source plays: a SAREx recording ([`Player`]) or a ROS 2 bag
/// ([`crate::bag::BagPlayer`]), one frame at a time.
pub trait ReplaySource {
    /// Log time of the next frame (blocks until it is read); `None` at the end.
    fn peek_log_time(&mut self) -> Option<u64>;
    /// Publishes the next frame as frame `frame` of this run.
    fn publish_frame(&mut self, rt: &mut Runtime, frame: u64) -> Result<Frame, RuntimeError>;
    /// Completed passes over the file.
    fn passes(&self) -> u64;
    /// What went wrong reading the file (damage, skipped channels), one sentence each.
    fn notes(&self) -> &[String];
    /// A key and value for the stage's summary, if the source has one.
    fn summary(&self) -> Option<(&'static str, serde_json::Value)> {
        None
    }
}

impl ReplaySource for Player {
    fn peek_log_time(&mut self) -> Option<u64> {
        Player::peek_log_time(self)
    }
    fn publish_frame(&mut self, rt: &mut Runtime, frame: u64) -> Result<Frame, RuntimeError> {
        Player::publish_frame(self, rt, frame)
    }
    fn passes(&self) -> u64 {
        Player::passes(self)
    }
    fn notes(&self) -> &[String] {
        &self.notes
    }
}

/// The reader thread: passes over the file, queueing the wanted topics' messages.
fn read_passes(options: &PlayOptions, wanted: &[(String, String)], tx: &crossbeam_channel::Sender<Item>) {
    let bytes = match std::fs::read(&options.path) {
        Ok(b) => b,
        Err(e) => {
            let notes = vec![format!("cannot read {}: {e}", options.path.display())];
            let _ = tx.send(Item::End { notes, again: false });
            return;
        }
    };
    for pass in 0.. {
        let mut first_log = None;
        let mut mismatched = std::collections::BTreeSet::new();
        let mut receiver_gone = false;
        let mut queued = 0u64;
        let outcome = read_messages(&bytes, |m| {
            let Some(output) = wanted
                .iter()
                .position(|(t, _)| !t.is_empty() && *t == m.channel.topic)
            else {
                return std::ops::ControlFlow::Continue(());
            };
            let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
            if schema != wanted[output].1 {
                mismatched.insert(format!(
                    "`{}` is recorded as `{schema}`, not `{}`: skipped",
                    m.channel.topic, wanted[output].1
                ));
                return std::ops::ControlFlow::Continue(());
            }
            let first = *first_log.get_or_insert(m.log_time);
            if m.log_time.saturating_sub(first) < options.start_offset_ns {
                return std::ops::ControlFlow::Continue(());
            }
            // (an undecodable header still goes out, to be counted as malformed)
            let frame = codec::decode_header(m.data).map_or(u64::MAX, |h| h.frame);
            let message = Recorded {
                output,
                log_time: m.log_time,
                data: m.data.to_vec(),
            };
            if tx.send(Item::Message { pass, frame, message }).is_err() {
                receiver_gone = true;
                return std::ops::ControlFlow::Break(());
            }
            queued += 1;
            std::ops::ControlFlow::Continue(())
        });
        if receiver_gone {
            return;
        }
        let mut notes: Vec<String> = mismatched.into_iter().collect();
        notes.extend(damage_notes(&options.path, &outcome));
        notes.extend(outcome.skipped.iter().cloned());
        let again = options.looped && queued > 0;
        if tx.send(Item::End { notes, again }).is_err() || !again {
            return;
        }
    }
}

/// What a pass over `path` lost to damage, one sentence each, for the replay's notes.
pub(crate) fn damage_notes(path: &std::path::Path, outcome: &crate::read::ReadOutcome) -> Vec<String> {
    let mut notes = Vec::new();
    if let Some(damage) = &outcome.damage {
        notes.push(format!(
            "{} is damaged at {damage}; replayed the {} messages before it",
            path.display(),
            outcome.messages
        ));
    }
    notes.extend(
        outcome
            .bad_records
            .iter()
            .map(|d| format!("{}: {d}", path.display())),
    );
    notes
}

/// Stops a reader thread: unblocks it (it stops when its queue's receiver is gone), then
/// joins it.
pub(crate) fn stop_reader<T>(rx: &mut Receiver<T>, reader: &mut Option<JoinHandle<()>>) {
    let (_, closed) = bounded(0);
    drop(std::mem::replace(rx, closed));
    if let Some(reader) = reader.take() {
        let _ = reader.join();
    }
}

impl Drop for Player {
    fn drop(&mut self) {
        stop_reader(&mut self.rx, &mut self.reader);
    }
}
