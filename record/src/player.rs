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
        let mut loaned = self.0.loan()?;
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
    /// A message of output `output`, recorded at `log_time`, from recorded frame `frame`.
    Message {
        output: usize,
        frame: u64,
        log_time: u64,
        data: Vec<u8>,
    },
    /// The end of one pass over the file (with what went wrong, if anything).
    End {
        /// Damage or skipped channels, for the log.
        notes: Vec<String>,
        /// Another pass follows.
        again: bool,
    },
}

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
    pending: Option<Item>,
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
            .spawn(move || {
                let bytes = match std::fs::read(&options.path) {
                    Ok(b) => b,
                    Err(e) => {
                        let notes = vec![format!("cannot read {}: {e}", options.path.display())];
                        let _ = tx.send(Item::End { notes, again: false });
                        return;
                    }
                };
                loop {
                    let mut first_log = None;
                    let mut mismatched = std::collections::BTreeSet::new();
                    let mut receiver_gone = false;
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
                        let frame = codec::decode_header(m.data).map_or(u64::MAX, |h| h.frame);
                        let item = Item::Message {
                            output,
                            frame,
                            log_time: m.log_time,
                            data: m.data.to_vec(),
                        };
                        if tx.send(item).is_err() {
                            receiver_gone = true;
                            return std::ops::ControlFlow::Break(());
                        }
                        std::ops::ControlFlow::Continue(())
                    });
                    if receiver_gone {
                        return;
                    }
                    let mut notes: Vec<String> = mismatched.into_iter().collect();
                    if let Some(damage) = &outcome.damage {
                        notes.push(format!(
                            "{} is damaged at {damage}; replayed the {} messages before it",
                            options.path.display(),
                            outcome.messages
                        ));
                    }
                    notes.extend(outcome.skipped.iter().cloned());
                    let again = options.looped && outcome.messages > 0;
                    if tx.send(Item::End { notes, again }).is_err() || !again {
                        return;
                    }
                }
            })
            .map_err(|_| PlayError::Thread)?;
        Ok(Player {
            outputs: ports,
            rx,
            pending: None,
            reader: Some(reader),
            notes: Vec::new(),
            passes: 0,
        })
    }

    fn next_item(&mut self) -> Option<Item> {
        self.pending.take().or_else(|| self.rx.recv().ok())
    }

    /// Log time of the next frame's first message (blocks until the reader has it); `None`
    /// at the end.
    pub fn peek_log_time(&mut self) -> Option<u64> {
        loop {
            match self.next_item()? {
                Item::Message {
                    output,
                    frame,
                    log_time,
                    data,
                } => {
                    self.pending = Some(Item::Message {
                        output,
                        frame,
                        log_time,
                        data,
                    });
                    return Some(log_time);
                }
                Item::End { notes, again } => {
                    self.end_of_pass(notes);
                    if !again {
                        self.pending = Some(Item::End {
                            notes: Vec::new(),
                            again,
                        });
                        return None;
                    }
                }
            }
        }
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

    /// Publishes every message of the next recorded frame as frame `frame` of this run.
    pub fn publish_frame(&mut self, rt: &mut Runtime, frame: u64) -> Result<Frame, RuntimeError> {
        let stamp = Stamp::origin(frame, monotonic_ns());
        let mut group: Option<u64> = None;
        let mut first_log = 0;
        let mut messages = 0;
        while let Some(item) = self.next_item() {
            match item {
                Item::Message {
                    output,
                    frame: recorded,
                    log_time,
                    data,
                } => {
                    match group {
                        None => {
                            group = Some(recorded);
                            first_log = log_time;
                        }
                        Some(g) if g != recorded => {
                            self.pending = Some(Item::Message {
                                output,
                                frame: recorded,
                                log_time,
                                data,
                            });
                            break;
                        }
                        Some(_) => {}
                    }
                    if let Some(port) = self.outputs.get_mut(output)
                        && port.publish(rt, &stamp, &data)?
                    {
                        messages += 1;
                    }
                }
                Item::End { notes, again } => {
                    self.end_of_pass(notes);
                    if !again {
                        self.pending = Some(Item::End {
                            notes: Vec::new(),
                            again,
                        });
                        break;
                    }
                    if group.is_some() {
                        break; // a new pass starts a new frame
                    }
                }
            }
        }
        Ok(match group {
            Some(_) => Frame::Published {
                messages,
                log_time: first_log,
            },
            None => Frame::End,
        })
    }
}

impl Drop for Player {
    fn drop(&mut self) {
        // Unblock the reader (it stops when its queue's receiver is gone), then join it.
        let (_, rx) = bounded(0);
        drop(std::mem::replace(&mut self.rx, rx));
        if let Some(reader) = self.reader.take() {
            let _ = reader.join();
        }
    }
}
