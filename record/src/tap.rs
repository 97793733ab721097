//! Watching a running pipeline's topics from outside it: one subscriber per topic, of the
//! topic's payload type chosen at run time by its type name.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use sarex_ipc_types::SampleHeader;
use sarex_stage_runtime::{RuntimeError, monotonic_ns, subscribe};

use crate::codec::{self, CodecError, PayloadVisitor, Recordable, visit_type};
use crate::write::Topic;

/// One sample taken off a topic; valid during the callback only (it is still in shared
/// memory).
pub struct Tapped<'a> {
    /// Index of the topic in the list the taps were opened with.
    pub topic: usize,
    /// The sample's header.
    pub header: &'a SampleHeader,
    /// When the tap took it (monotonic ns).
    pub receive_ns: u64,
    encode: &'a dyn Fn(&mut Vec<u8>) -> Result<(), CodecError>,
}

impl Tapped<'_> {
    /// Appends the recorded encoding of the sample (header and payload) to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), CodecError> {
        (self.encode)(out)
    }

    /// When the sample was published (monotonic ns): its last stage's publish, else (a source
    /// sample without a trace) its origin. What a recording stores as the publish time.
    pub fn published_ns(&self) -> u64 {
        let last = self.header.trace().last();
        last.map_or(self.header.origin_ns, |h| h.publish_ns)
    }
}

trait ErasedTap {
    /// Hands every queued sample to `sink`; returns how many.
    fn drain(&mut self, topic: usize, sink: &mut dyn FnMut(&Tapped<'_>)) -> Result<usize, RuntimeError>;
    fn lost(&self) -> u64;
    /// The next sample must have sequence 0 (its publisher starts after this).
    fn expect_from_start(&mut self);
}

struct TypedTap<P: Recordable> {
    subscriber: Subscriber<ipc::Service, P, SampleHeader>,
    next_sequence: Option<u64>,
    lost: u64,
}

impl<P: Recordable> ErasedTap for TypedTap<P> {
    fn drain(&mut self, topic: usize, sink: &mut dyn FnMut(&Tapped<'_>)) -> Result<usize, RuntimeError> {
        let mut n = 0;
        loop {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| RuntimeError::Ipc(format!("receive: {e:?}")))?;
            let Some(sample) = sample else { return Ok(n) };
            let receive_ns = monotonic_ns();
            let header = sample.user_header();
            if let Some(expected) = self.next_sequence
                && header.sequence > expected
            {
                self.lost += header.sequence - expected;
            }
            self.next_sequence = Some(header.sequence + 1);
            let encode = |out: &mut Vec<u8>| codec::encode(header, sample.payload(), out);
            sink(&Tapped {
                topic,
                header,
                receive_ns,
                encode: &encode,
            });
            n += 1;
        }
    }

    fn lost(&self) -> u64 {
        self.lost
    }

    fn expect_from_start(&mut self) {
        self.next_sequence = Some(0);
    }
}

struct Open<'a> {
    node: &'a Node<ipc::Service>,
    service: &'a str,
}

impl PayloadVisitor for Open<'_> {
    type Output = Result<(Box<dyn ErasedTap>, Listener<ipc::Service>), RuntimeError>;
    fn visit<P: Recordable>(self) -> Self::Output {
        // The deepest queue the services allow: the tap must not lose samples in a burst.
        let (subscriber, listener) = subscribe::<P>(self.node, self.service, usize::MAX)?;
        let tap = TypedTap {
            subscriber,
            next_sequence: None,
            lost: 0,
        };
        Ok((Box::new(tap), listener))
    }
}

fn drain(taps: &mut [Box<dyn ErasedTap>], sink: &mut dyn FnMut(&Tapped<'_>)) -> Result<usize, RuntimeError> {
    let mut n = 0;
    for (topic, tap) in taps.iter_mut().enumerate() {
        n += tap.drain(topic, sink)?;
    }
    Ok(n)
}

/// Subscribers to a set of topics of one run.
pub struct Taps {
    topics: Vec<Topic>,
    taps: Vec<Box<dyn ErasedTap>>,
    listeners: Vec<Listener<ipc::Service>>,
    // (dropped last: the ports above belong to it)
    _node: Node<ipc::Service>,
}

/// Why the taps could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum TapError {
    /// iceoryx2 refused (node, service or port).
    #[error(transparent)]
    Ipc(#[from] RuntimeError),
    /// A topic's payload type is unknown to this build.
    #[error("topic `{topic}`: unknown payload type `{type_name}`")]
    UnknownType {
        /// The topic.
        topic: String,
        /// Its type name.
        type_name: String,
    },
}

impl Taps {
    /// Subscribes node `name` of the run with prefix `prefix` to every topic.
    pub fn open(prefix: &str, name: &str, topics: &[Topic]) -> Result<Taps, TapError> {
        let node = sarex_stage_runtime::run_node(prefix, name)?;
        let mut taps = Vec::with_capacity(topics.len());
        let mut listeners = Vec::with_capacity(topics.len());
        for topic in topics {
            let open = Open {
                node: &node,
                service: &topic.name,
            };
            let (tap, listener) =
                visit_type(&topic.type_name, open).ok_or_else(|| TapError::UnknownType {
                    topic: topic.name.clone(),
                    type_name: topic.type_name.clone(),
                })??;
            taps.push(tap);
            listeners.push(listener);
        }
        Ok(Taps {
            topics: topics.to_vec(),
            taps,
            listeners,
            _node: node,
        })
    }

    /// The topics, in tap order.
    pub fn topics(&self) -> &[Topic] {
        &self.topics
    }

    /// Hands every queued sample of every topic to `sink`; returns how many there were.
    pub fn drain_all(&mut self, sink: &mut dyn FnMut(&Tapped<'_>)) -> Result<usize, RuntimeError> {
        drain(&mut self.taps, sink)
    }

    /// Drains every topic into `sink` whenever a publisher notifies, and at least every
    /// `tick`, until `stop()` says so; then drains until the topics stay empty for `settle`
    /// (samples already queued, e.g. the last ones of stages that have exited, are taken), but
    /// for no longer than `4 · settle`.
    pub fn run(
        &mut self,
        tick: Duration,
        settle: Duration,
        stop: &dyn Fn() -> bool,
        sink: &mut dyn FnMut(&Tapped<'_>),
    ) -> Result<(), RuntimeError> {
        self.run_in_passes(tick, settle, stop, sink, &mut || {})
    }

    /// [`Taps::run`], calling `passed` after every pass over the topics (at least one every
    /// `tick`): where a sink that collects samples hands them on (the recorder's batches).
    pub fn run_in_passes(
        &mut self,
        tick: Duration,
        settle: Duration,
        stop: &dyn Fn() -> bool,
        sink: &mut dyn FnMut(&Tapped<'_>),
        passed: &mut dyn FnMut(),
    ) -> Result<(), RuntimeError> {
        let ipc = |what: &'static str| {
            move |e: iceoryx2::waitset::WaitSetAttachmentError| RuntimeError::Ipc(format!("{what}: {e:?}"))
        };
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| RuntimeError::Ipc(format!("create waitset: {e:?}")))?;
        let mut guards = Vec::with_capacity(self.listeners.len());
        for l in &self.listeners {
            guards.push(waitset.attach_notification(l).map_err(ipc("attach listener"))?);
        }
        let _tick = waitset.attach_interval(tick).map_err(ipc("attach interval"))?;
        let listeners = &self.listeners;
        while !stop() {
            let took = drain(&mut self.taps, sink)?;
            passed();
            if took > 0 {
                // More may have come meanwhile: look again before sleeping. (The publishers'
                // notifications stay pending until the wait takes them, and while one is
                // pending, notifying again costs a publisher no system call.)
                continue;
            }
            waitset
                .wait_and_process_once(|_| {
                    for l in listeners {
                        let _ = l.try_wait(|_| {});
                    }
                    CallbackProgression::Continue
                })
                .map_err(|e| RuntimeError::Ipc(format!("wait: {e:?}")))?;
        }
        // Take what is still queued: until the topics stay empty for `settle`, and for at most
        // four times that (publishers that are still running never go quiet).
        let stopped = std::time::Instant::now();
        let mut quiet_since = stopped;
        while quiet_since.elapsed() < settle && stopped.elapsed() < 4 * settle {
            if drain(&mut self.taps, sink)? > 0 {
                passed();
                quiet_since = std::time::Instant::now();
            } else {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        Ok(())
    }

    /// For taps opened before the topics' publishers exist: a topic whose first sample is
    /// not sequence 0 has lost the ones before it.
    pub fn expect_from_start(&mut self) {
        for tap in &mut self.taps {
            tap.expect_from_start();
        }
    }

    /// Samples lost per topic so far (gaps in the topics' sequence numbers).
    pub fn lost(&self) -> Vec<u64> {
        self.taps.iter().map(|t| t.lost()).collect()
    }
}
