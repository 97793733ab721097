//! Typed input and output ports.

use std::fmt::Debug;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use sarex_ipc_types::{
    CapacityError, MAX_TRACE_HOPS, PayloadError, Recyclable, SampleHeader, TraceHop, Validate, loan_default,
    loan_recycled,
};

use crate::config::ConfigError;
use crate::runtime::{
    MAX_BORROWED, MAX_BUFFER, MAX_NODES, MAX_PUBLISHERS, MAX_SUBSCRIBERS, Runtime, RuntimeError, clock_epoch,
    ipc, monotonic_ns,
};

fn service_name(name: &str) -> Result<ServiceName, RuntimeError> {
    ServiceName::new(name).map_err(ipc("service name"))
}

/// The deepest queue a subscriber to a topic of payload `T` may ask for: a stage's input
/// takes at most 8 of it; a tool (recorder, profiler) takes all of it, so that one starved of
/// CPU for a while (a loaded machine, a lockstep run or a replay going as fast as it can)
/// catches up instead of losing samples: 32 samples, or as many as fit in 2 MiB up to 4096
/// (a recorder taking 500,000 small samples a second can be off the CPU for 8 ms). The cost
/// is address space, not memory: the publisher's data segment is sized for every
/// subscriber's full queue but its pages are only touched by samples actually in flight.
pub const fn max_buffer<T>() -> usize {
    const QUEUE_BYTES: usize = 2 * 1024 * 1024;
    const SHALLOWEST: usize = 32;
    const DEEPEST: usize = 4096;
    let fit = QUEUE_BYTES / (size_of::<T>() + size_of::<SampleHeader>());
    if fit < SHALLOWEST {
        SHALLOWEST
    } else if fit > DEEPEST {
        DEEPEST
    } else {
        fit
    }
}

/// The publish-subscribe service `name` with the settings every sarex side uses (user header
/// [`SampleHeader`], history 1, queues of up to [`max_buffer`]): what stages, tools and the
/// transport benchmark open.
pub fn pubsub_service<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, SampleHeader>,
    RuntimeError,
> {
    pubsub_service_of(node, name)
}

/// [`pubsub_service`] for a node of any service variant (the link's relays are thread-safe:
/// `ipc_threadsafe` ports on the same shared memory as everyone's `ipc` ones).
fn pubsub_service_of<S: Service, T: Debug + ZeroCopySend + 'static>(
    node: &Node<S>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, T, SampleHeader>, RuntimeError>
{
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .user_header::<SampleHeader>()
        .history_size(1)
        .subscriber_max_buffer_size(max_buffer::<T>())
        .subscriber_max_borrowed_samples(MAX_BORROWED)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_publishers(MAX_PUBLISHERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(ipc(name))
}

fn event<S: Service>(
    node: &Node<S>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>, RuntimeError> {
    let name = format!("{name}.event");
    node.service_builder(&service_name(&name)?)
        .event()
        .max_nodes(MAX_NODES)
        .max_listeners(MAX_SUBSCRIBERS)
        .max_notifiers(MAX_PUBLISHERS)
        .open_or_create()
        .map_err(ipc(&name))
}

/// A topic's two services — publish-subscribe and its event service — with the settings every
/// side uses, opened or created; they exist as long as this is held.
pub type TopicServices<T> = (
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, SampleHeader>,
    iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
);

/// Opens or creates both services of topic `service` ([`TopicServices`]). The launcher holds
/// every topic's for the whole run, so each exists before the first stage starts: a stage
/// killed while *creating* a service would leave it half-made, and nobody could open it
/// after (iceoryx2: `HangsInCreation`); opening one is safe to interrupt.
pub fn topic_services<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    service: &str,
) -> Result<TopicServices<T>, RuntimeError> {
    Ok((pubsub_service::<T>(node, service)?, event(node, service)?))
}

/// A tool's subscriber to a topic, and the listener its publishers notify.
pub type Subscription<T> = (Subscriber<ipc::Service, T, SampleHeader>, Listener<ipc::Service>);

/// A subscriber to a run's topic for a tool that is not a stage (a recorder, a profiler):
/// the publish-subscribe service `service` opened with the run's settings, with a queue of
/// `buffer` samples (at most the service's maximum, [`max_buffer`]), and a listener on its
/// event service to wait on.
pub fn subscribe<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    service: &str,
    buffer: usize,
) -> Result<Subscription<T>, RuntimeError> {
    let subscriber = pubsub_service::<T>(node, service)?
        .subscriber_builder()
        .buffer_size(buffer.clamp(1, max_buffer::<T>()))
        .create()
        .map_err(ipc(service))?;
    let listener = event(node, service)?
        .listener_builder()
        .create()
        .map_err(ipc(service))?;
    Ok((subscriber, listener))
}

/// Where a derived sample comes from: the frame, its origin time and the trace so far, plus
/// this stage's receive and start times.
#[derive(Debug, Clone, Copy)]
pub struct Stamp {
    /// The header of the input sample (or a fresh one for a source).
    pub header: SampleHeader,
    /// When this stage took the input.
    pub receive_ns: u64,
    /// When this stage started processing it.
    pub start_ns: u64,
}

impl Stamp {
    /// A source's stamp for sensor frame `frame` taken at `origin_ns`.
    pub fn origin(frame: u64, origin_ns: u64) -> Stamp {
        let header = SampleHeader {
            frame,
            origin_ns,
            ..SampleHeader::default()
        };
        Stamp {
            header,
            receive_ns: origin_ns,
            start_ns: origin_ns,
        }
    }
}

/// A received, validated sample.
pub struct Received<T: Debug + ZeroCopySend + 'static> {
    sample: Sample<ipc::Service, T, SampleHeader>,
    /// When it was taken off the queue (monotonic ns).
    pub receive_ns: u64,
    /// The thread's clock epoch right after `receive_ns` was read.
    epoch: u64,
}

impl<T: Debug + ZeroCopySend + 'static> Received<T> {
    /// The payload (in shared memory: no copy).
    pub fn payload(&self) -> &T {
        self.sample.payload()
    }

    /// The common header.
    pub fn header(&self) -> &SampleHeader {
        self.sample.user_header()
    }

    /// The stamp for a sample derived from this one, processing starting now: call it where
    /// the stage starts on this sample. The start is the receive time itself when the thread
    /// has done nothing timed since this sample's receive — no other receive, no send, no
    /// clock read, no wait for the next step — as when a stage starts on a sample at once
    /// (one clock read a hop less); else the clock is read.
    pub fn stamp(&self) -> Stamp {
        // (built in place: the 288-byte header is written once, only its used part copied)
        let mut stamp = Stamp {
            header: SampleHeader::default(),
            receive_ns: self.receive_ns,
            start_ns: 0,
        };
        stamp.header.copy_trace_from(self.header());
        stamp.start_ns = if clock_epoch() == self.epoch {
            self.receive_ns
        } else {
            monotonic_ns()
        };
        stamp
    }
}

/// An input port: a subscriber and its paired listener (attached to the stage's WaitSet; a
/// busy-polling stage has none).
pub struct Input<T: Debug + ZeroCopySend + 'static> {
    name: String,
    subscriber: Subscriber<ipc::Service, T, SampleHeader>,
    next_sequence: Option<u64>,
    /// Where the stats report this input's last sample: its place among the stage's inputs
    /// in name order (`None` past [`sarex_ipc_types::MAX_STATS_INPUTS`]).
    slot: Option<usize>,
}

impl<T: Debug + ZeroCopySend + Validate + 'static> Input<T> {
    /// Opens the input `name` of the stage as configured (error if it is not connected).
    pub fn open(rt: &mut Runtime, name: &str) -> Result<Input<T>, RuntimeError> {
        let spec = rt
            .config
            .inputs
            .get(name)
            .cloned()
            .ok_or_else(|| ConfigError::MissingInput {
                stage: rt.config.name.clone(),
                input: name.to_owned(),
            })?;
        Self::open_service(rt, name, &spec.service, spec.queue)
    }

    /// Opens input `name` if the pipeline connects it.
    pub fn open_optional(rt: &mut Runtime, name: &str) -> Result<Option<Input<T>>, RuntimeError> {
        match rt.config.inputs.get(name).cloned() {
            Some(spec) => Ok(Some(Self::open_service(rt, name, &spec.service, spec.queue)?)),
            None => Ok(None),
        }
    }

    fn open_service(
        rt: &mut Runtime,
        name: &str,
        service: &str,
        queue: usize,
    ) -> Result<Input<T>, RuntimeError> {
        let factory = pubsub_service::<T>(&rt.node, service)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(queue.clamp(1, MAX_BUFFER))
            .create()
            .map_err(ipc(service))?;
        // A busy-polling stage never waits, so it opens no listener: a listener nobody waits
        // on would cost every notify a syscall to it, and the busy loop one to drain it per
        // spin. Event-driven subscribers of the same topic still get their wake-ups.
        if !rt.config.busy_poll {
            let listener = event(&rt.node, service)?
                .listener_builder()
                .create()
                .map_err(ipc(service))?;
            rt.listeners.push(listener);
        }
        let slot = rt
            .config
            .inputs
            .keys()
            .position(|k| k == name)
            .filter(|&i| i < sarex_ipc_types::MAX_STATS_INPUTS);
        Ok(Input {
            name: name.to_owned(),
            subscriber,
            next_sequence: None,
            slot,
        })
    }

    /// The port's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The next valid sample, if any. Malformed samples are counted and dropped (the stage
    /// keeps running); gaps in the sequence numbers are counted as dropped.
    pub fn receive(&mut self, rt: &mut Runtime) -> Result<Option<Received<T>>, RuntimeError> {
        self.receive_checked(rt, |_| Ok(()))
    }

    /// [`Input::receive`] with a stage-specific check on top of the payload's own
    /// [`Validate`] (e.g. class ids against the stage's model): a sample failing either is
    /// counted as malformed and dropped.
    pub fn receive_checked(
        &mut self,
        rt: &mut Runtime,
        check: impl Fn(&T) -> Result<(), PayloadError>,
    ) -> Result<Option<Received<T>>, RuntimeError> {
        loop {
            let Some(sample) = self.subscriber.receive().map_err(ipc("receive"))? else {
                return Ok(None);
            };
            let receive_ns = monotonic_ns();
            let epoch = clock_epoch();
            let sequence = sample.user_header().sequence;
            if let Some(expected) = self.next_sequence
                && sequence > expected
            {
                rt.counters.dropped += sequence - expected;
            }
            self.next_sequence = Some(sequence + 1);
            let hops = sample.user_header().hops as usize;
            match sample.payload().validate().and_then(|()| check(sample.payload())) {
                Ok(()) if hops <= MAX_TRACE_HOPS => {
                    rt.counters.received += 1;
                    if let Some(slot) = self.slot {
                        rt.counters.taken[slot] = (sample.user_header().frame, sequence);
                    }
                    return Ok(Some(Received {
                        sample,
                        receive_ns,
                        epoch,
                    }));
                }
                Ok(()) => {
                    rt.counters.malformed += 1;
                    eprintln!("{}: dropped a malformed sample: trace of {hops} hops", self.name);
                }
                Err(e) => {
                    rt.counters.malformed += 1;
                    eprintln!("{}: dropped a malformed sample: {e}", self.name);
                }
            }
        }
    }

    /// The newest valid sample, skipping (but not counting as dropped) older queued ones.
    pub fn latest(&mut self, rt: &mut Runtime) -> Result<Option<Received<T>>, RuntimeError> {
        let mut newest = None;
        while let Some(sample) = self.receive(rt)? {
            newest = Some(sample);
        }
        Ok(newest)
    }
}

/// A loaned, not yet sent sample of an [`Output`] (or, thread-safe, of a [`Relay`]).
pub struct Loaned<T: Debug + ZeroCopySend + 'static, S: Service = ipc::Service> {
    sample: iceoryx2::sample_mut::SampleMut<S, T, SampleHeader>,
}

impl<T: Debug + ZeroCopySend + 'static, S: Service> Loaned<T, S> {
    /// The payload, in shared memory.
    pub fn payload_mut(&mut self) -> &mut T {
        self.sample.payload_mut()
    }
}

/// An output port: a publisher and its paired notifier.
pub struct Output<T: Debug + ZeroCopySend + 'static> {
    name: String,
    publisher: std::rc::Rc<Publisher<ipc::Service, T, SampleHeader>>,
    notifier: Notifier<ipc::Service>,
    /// Samples sent so far, which is the next one's sequence number (shared with the
    /// runtime, which writes it into the summary's `sent`).
    sequence: std::rc::Rc<std::cell::Cell<u64>>,
    /// While no listener is connected (every subscriber busy-polls), notifying is skipped
    /// until this publish time, then tried again: a listener that connects later is woken
    /// within [`NOTIFY_RECHECK_NS`].
    quiet_until_ns: u64,
}

/// How long an output with no listener goes without trying to notify (ns).
pub const NOTIFY_RECHECK_NS: u64 = 10_000_000;

impl<T: Debug + ZeroCopySend + PlacementDefault + 'static> Output<T> {
    /// Creates output `name` of the stage: service `"<stage>.<name>"`.
    pub fn create(rt: &mut Runtime, name: &str) -> Result<Output<T>, RuntimeError> {
        let service = format!("{}.{name}", rt.config.name);
        let publisher = std::rc::Rc::new(
            pubsub_service::<T>(&rt.node, &service)?
                .publisher_builder()
                .create()
                .map_err(ipc(&service))?,
        );
        rt.publishers.push(publisher.clone());
        let sequence = std::rc::Rc::new(std::cell::Cell::new(0));
        rt.sent.push((name.to_owned(), sequence.clone()));
        let notifier = event(&rt.node, &service)?
            .notifier_builder()
            .create()
            .map_err(ipc(&service))?;
        Ok(Output {
            name: name.to_owned(),
            publisher,
            notifier,
            sequence,
            quiet_until_ns: 0,
        })
    }

    /// The port's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Loans a sample whose payload is initialised in place to zeroed defaults; fill it
    /// through [`Loaned::payload_mut`], then [`Output::send`] it. Two outputs can hold loans at
    /// once (e.g. a depth and a segmentation frame rendered by one call).
    pub fn loan(&self) -> Result<Loaned<T>, RuntimeError> {
        Ok(Loaned {
            sample: loan_default(&self.publisher).map_err(ipc("loan"))?,
        })
    }

    /// Loans a sample without zeroing its payload's bulk arrays (see
    /// [`sarex_ipc_types::loan_recycled`]): for a stage that writes the used part of every
    /// array, as the sensor, the value map and the policy do with their megabyte payloads.
    pub fn loan_recycled(&self) -> Result<Loaned<T>, RuntimeError>
    where
        T: Recyclable,
    {
        Ok(Loaned {
            sample: loan_recycled(&self.publisher).map_err(ipc("loan"))?,
        })
    }

    /// Stamps the header — sequence, frame and origin from `stamp`, the trace so far plus
    /// this stage's hop — sends the loaned sample and notifies the subscribers' listeners.
    /// With a [`StageConfig::debug_delay_ms`](crate::StageConfig::debug_delay_ms), the first
    /// send of each stamp first sleeps that long (before the publish time is taken).
    pub fn send(&mut self, rt: &mut Runtime, stamp: &Stamp, loaned: Loaned<T>) -> Result<(), RuntimeError> {
        rt.debug_delay(stamp.header.frame, stamp.start_ns);
        let publish_ns = self.stamp_and_send(rt, stamp, loaned)?;
        rt.counters.record_publish(
            stamp.start_ns,
            publish_ns.saturating_sub(stamp.start_ns),
            publish_ns.saturating_sub(stamp.header.origin_ns),
        );
        Ok(())
    }

    /// [`Output::send`] without counting the sample in the stage's counters and latency
    /// histograms: for a secondary output sent after the stage's main one (the policy's
    /// values after its action), whose later publish time is not the stage's latency and
    /// whose samples would otherwise double its rate.
    pub fn send_unmetered(
        &mut self,
        rt: &mut Runtime,
        stamp: &Stamp,
        loaned: Loaned<T>,
    ) -> Result<(), RuntimeError> {
        self.stamp_and_send(rt, stamp, loaned).map(|_| ())
    }

    /// Stamps, sends and notifies; returns the publish time.
    fn stamp_and_send(
        &mut self,
        rt: &Runtime,
        stamp: &Stamp,
        loaned: Loaned<T>,
    ) -> Result<u64, RuntimeError> {
        let mut sample = loaned.sample;
        // (the loan initialised the header to its default: only the used part is written)
        let header = sample.user_header_mut();
        header.copy_trace_from(&stamp.header);
        let sequence = self.sequence.get();
        header.sequence = sequence;
        let publish_ns = monotonic_ns();
        header.push_hop(TraceHop {
            stage: rt.config.index,
            _reserved: 0,
            receive_ns: stamp.receive_ns,
            start_ns: stamp.start_ns,
            publish_ns,
        });
        sample.send().map_err(ipc("send"))?;
        self.sequence.set(sequence + 1);
        if publish_ns >= self.quiet_until_ns && self.notifier.notify().is_ok_and(|n| n == 0) {
            self.quiet_until_ns = publish_ns + NOTIFY_RECHECK_NS;
        }
        Ok(publish_ns)
    }

    /// [`Output::loan`], `fill`, [`Output::send`].
    pub fn publish(
        &mut self,
        rt: &mut Runtime,
        stamp: &Stamp,
        fill: impl FnOnce(&mut T) -> Result<(), CapacityError>,
    ) -> Result<(), RuntimeError> {
        let mut loaned = self.loan()?;
        fill(loaned.payload_mut())?;
        self.send(rt, stamp, loaned)
    }
}

/// The iceoryx2 service variant of a [`Relay`]: the same shared memory, services and
/// events as every stage's `ipc` ports, with ports that may be used from any thread (a
/// Zenoh callback republishes a sample on the thread it arrived on).
pub type RelayService = ipc_threadsafe::Service;

/// An iceoryx2 node whose ports may be used from any thread ([`RelayService`]), in the run
/// whose prefix is `prefix`: what a [`Relay`] is opened from.
pub fn relay_node(prefix: &str, name: &str) -> Result<Node<RelayService>, RuntimeError> {
    crate::runtime::node_of(prefix, name)
}

/// A publisher of samples whose header is already written: what carries a topic published
/// elsewhere (on another host) into this run, so its subscribers see the sample exactly as
/// its stage sent it — sequence, frame, origin and trace. Thread-safe ([`RelayService`]).
pub struct Relay<T: Debug + ZeroCopySend + 'static> {
    publisher: Publisher<RelayService, T, SampleHeader>,
    /// None for a topic without an event service (a stage's stats).
    notifier: Option<Notifier<RelayService>>,
}

impl<T: Debug + ZeroCopySend + PlacementDefault + 'static> Relay<T> {
    /// A relay into data topic `service` (`stage.output`), with the settings every side uses.
    pub fn open(node: &Node<RelayService>, service: &str) -> Result<Relay<T>, RuntimeError> {
        let publisher = pubsub_service_of::<_, T>(node, service)?
            .publisher_builder()
            .create()
            .map_err(ipc(service))?;
        let notifier = event(node, service)?
            .notifier_builder()
            .create()
            .map_err(ipc(service))?;
        Ok(Relay {
            publisher,
            notifier: Some(notifier),
        })
    }

    /// A sample zeroed in place, to fill.
    pub fn loan(&self) -> Result<Loaned<T, RelayService>, RuntimeError> {
        Ok(Loaned {
            sample: loan_default(&self.publisher).map_err(ipc("loan"))?,
        })
    }

    /// A sample whose bulk arrays are left as they are ([`Output::loan_recycled`]).
    pub fn loan_recycled(&self) -> Result<Loaned<T, RelayService>, RuntimeError>
    where
        T: Recyclable,
    {
        Ok(Loaned {
            sample: loan_recycled(&self.publisher).map_err(ipc("loan"))?,
        })
    }

    /// Sends `loaned` with `header` as it is, and wakes the subscribers.
    pub fn send(&self, header: &SampleHeader, loaned: Loaned<T, RelayService>) -> Result<(), RuntimeError> {
        let mut sample = loaned.sample;
        *sample.user_header_mut() = *header;
        sample.send().map_err(ipc("send"))?;
        if let Some(notifier) = &self.notifier {
            let _ = notifier.notify();
        }
        Ok(())
    }
}

impl Relay<sarex_ipc_types::StageStats> {
    /// A relay into stage `stage`'s stats topic (default settings, no event service: as the
    /// stage's runtime and the launcher open it).
    pub fn open_stats(node: &Node<RelayService>, stage: &str) -> Result<Self, RuntimeError> {
        let name = format!("{stage}.stats");
        let publisher = node
            .service_builder(&service_name(&name)?)
            .publish_subscribe::<sarex_ipc_types::StageStats>()
            .user_header::<SampleHeader>()
            .open_or_create()
            .map_err(ipc(&name))?
            .publisher_builder()
            .create()
            .map_err(ipc(&name))?;
        Ok(Relay {
            publisher,
            notifier: None,
        })
    }
}
