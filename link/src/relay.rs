//! The link's two directions. The `link-out` thread taps this host's topics that other hosts
//! take and puts each sample on Zenoh; what arrives from other hosts is republished into this
//! host's iceoryx2 topics by the Zenoh callback that delivers it ([`Inbound`]: thread-safe
//! relays, no thread in between); the `link-stats` thread forwards this host's stages' stats
//! (every 100 ms).

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use sarex_ipc_types::{SampleHeader, StageStats};
use sarex_record::codec::{self, PayloadVisitor, Recordable, visit_type};
use sarex_record::write::Topic;
use sarex_stage_runtime::{Relay, RelayService, RuntimeError, monotonic_ns, run_node};
use zenoh::Wait;
use zenoh::pubsub::Publisher;

use crate::wire::{LINK_HEADER, LinkHeader};
use crate::{LinkTopic, Shared, clock};

/// How often the outbound tap wakes without an event, and how long it drains at the end.
const TICK: Duration = Duration::from_millis(10);
const SETTLE: Duration = Duration::from_millis(100);
/// How often the stages' stats are forwarded.
const STATS_PERIOD: Duration = Duration::from_millis(100);
/// How often `link-stats` looks whether the link stops.
const STOP_POLL: Duration = Duration::from_millis(10);

/// A topic to send: its index among the link's topics, the topic, its Zenoh publisher.
pub(crate) type Sent = (usize, (LinkTopic, Publisher<'static>));

fn say(shared: &Shared, note: String) {
    let _ = shared.events.send(sarex_pipeline::launch::LinkEvent::Note(note));
}

/// `link-out`: every sample of the sent data topics, as it is published, onto Zenoh.
pub(crate) fn run_outbound(prefix: &str, sent: Vec<Sent>, shared: &Arc<Shared>) {
    if sent.is_empty() {
        return;
    }
    let topics: Vec<Topic> = sent
        .iter()
        .map(|(_, (t, _))| Topic {
            name: t.topic.clone(),
            type_name: t.type_name.clone(),
        })
        .collect();
    let mut taps = match sarex_record::tap::Taps::open(prefix, "sarex-link-out", &topics) {
        Ok(taps) => taps,
        Err(e) => return say(shared, format!("link: cannot take this host's topics: {e}")),
    };
    // (opened before the stages start: a first sample that is not sequence 0 lost some)
    taps.expect_from_start();
    let mut next_sequence: Vec<Option<u64>> = vec![Some(0); sent.len()];
    let mut lost = vec![0u64; sent.len()];
    let mut link_sequence = vec![0u64; sent.len()];
    let stop = || shared.stop.load(Ordering::SeqCst);
    let result = taps.run(TICK, SETTLE, &stop, &mut |tapped| {
        let i = tapped.topic;
        let sequence = tapped.header.sequence;
        match next_sequence[i] {
            Some(next) if sequence > next => lost[i] += sequence - next,
            _ => {}
        }
        next_sequence[i] = Some(sequence + 1);
        let mut bytes = vec![0u8; LINK_HEADER];
        LinkHeader {
            sequence: link_sequence[i],
            lost_before: lost[i],
        }
        .write(&mut bytes);
        let (index, (topic, publisher)) = &sent[i];
        if let Err(e) = tapped.encode(&mut bytes) {
            let mut counters = shared.counters.lock().unwrap_or_else(|e| e.into_inner());
            counters[*index].malformed += 1;
            drop(counters);
            return say(
                shared,
                format!("link: `{}`: cannot encode a sample: {e}", topic.topic),
            );
        }
        link_sequence[i] += 1;
        let size = bytes.len() as u64;
        let put = publisher.put(bytes).wait();
        let mut counters = shared.counters.lock().unwrap_or_else(|e| e.into_inner());
        let c = &mut counters[*index];
        c.lost_before_link = lost[i];
        if put.is_ok() {
            c.samples += 1;
            c.bytes += size;
        }
    });
    if let Err(e) = result {
        say(shared, format!("link: this host's topics: {e}"));
    }
}

/// Republishes one received topic into this host's iceoryx2 topic of the same name.
trait Republish {
    /// Decodes, validates and sends `encoded` with its own header (its times moved by
    /// `-offset_ns`); the header sent.
    fn republish(&self, encoded: &[u8], offset_ns: i64) -> Result<SampleHeader, String>;
}

struct Typed<P: Recordable>(Relay<P>);

impl<P: Recordable> Republish for Typed<P> {
    fn republish(&self, encoded: &[u8], offset_ns: i64) -> Result<SampleHeader, String> {
        let mut loaned = P::relay_loan(&self.0).map_err(|e| e.to_string())?;
        let mut header = codec::decode_into(encoded, loaned.payload_mut()).map_err(|e| e.to_string())?;
        loaned.payload_mut().validate().map_err(|e| e.to_string())?;
        clock::shift(&mut header, offset_ns);
        self.0.send(&header, loaned).map_err(|e| e.to_string())?;
        Ok(header)
    }
}

struct OpenRelay<'a> {
    node: &'a Node<RelayService>,
    topic: &'a str,
}

impl PayloadVisitor for OpenRelay<'_> {
    type Output = Result<Box<dyn Republish + Send + Sync>, RuntimeError>;
    fn visit<P: Recordable>(self) -> Self::Output {
        Ok(Box::new(Typed(Relay::<P>::open(self.node, self.topic)?)))
    }
}

fn open_relay(
    node: &Node<RelayService>,
    topic: &LinkTopic,
) -> Result<Box<dyn Republish + Send + Sync>, String> {
    if topic.stats {
        let stage = topic.topic.trim_end_matches(".stats");
        let relay = Relay::open_stats(node, stage).map_err(|e| e.to_string())?;
        return Ok(Box::new(Typed(relay)));
    }
    let open = OpenRelay {
        node,
        topic: &topic.topic,
    };
    visit_type(&topic.type_name, open)
        .ok_or_else(|| format!("unknown payload type `{}`", topic.type_name))?
        .map_err(|e| e.to_string())
}

/// A local stage's stats, subscribed to for forwarding.
struct StatsOut {
    index: usize,
    publisher: Publisher<'static>,
    subscriber: Subscriber<ipc::Service, StageStats, SampleHeader>,
    sequence: u64,
}

fn stats_subscriber(
    node: &Node<ipc::Service>,
    topic: &str,
) -> Result<Subscriber<ipc::Service, StageStats, SampleHeader>, String> {
    let name = ServiceName::new(topic).map_err(|e| format!("{topic}: {e:?}"))?;
    node.service_builder(&name)
        .publish_subscribe::<StageStats>()
        .user_header::<SampleHeader>()
        .open_or_create()
        .map_err(|e| format!("{topic}: {e:?}"))?
        .subscriber_builder()
        .create()
        .map_err(|e| format!("{topic}: {e:?}"))
}

/// A topic received from another host, republished here from the Zenoh callback that
/// delivers each sample: the relay's ports are thread-safe, so no thread (and no wake-up of
/// one) stands between Zenoh and this host's subscribers.
pub(crate) struct Inbound {
    topic: LinkTopic,
    /// Index among the link's topics (its counters).
    index: usize,
    /// None when its publisher could not be opened here (said once, at the start).
    relay: Option<Box<dyn Republish + Send + Sync>>,
    shared: Arc<Shared>,
    /// Holds the relay's node (declared last: dropped after the relay).
    _node: Arc<Node<RelayService>>,
}

impl Inbound {
    pub(crate) fn open(
        node: &Arc<Node<RelayService>>,
        topic: LinkTopic,
        index: usize,
        shared: &Arc<Shared>,
    ) -> Inbound {
        let relay = match open_relay(node, &topic) {
            Ok(relay) => Some(relay),
            Err(e) => {
                say(
                    shared,
                    format!("link: cannot publish `{}` here: {e}", topic.topic),
                );
                None
            }
        };
        Inbound {
            topic,
            index,
            relay,
            shared: shared.clone(),
            _node: node.clone(),
        }
    }

    /// Republishes one sample (link header, then the recorded encoding) that arrived at
    /// `received_ns`, and counts it.
    pub(crate) fn take(&self, bytes: &[u8], received_ns: u64) {
        let (topic, shared) = (&self.topic, &*self.shared);
        let Some((link, encoded)) = LinkHeader::split(bytes) else {
            let mut counters = shared.counters.lock().unwrap_or_else(|e| e.into_inner());
            counters[self.index].malformed += 1;
            return;
        };
        let offset = clock::offset_of(shared, &topic.peer);
        let outcome = match &self.relay {
            Some(relay) => relay.republish(encoded, offset),
            None => Err("no publisher here".into()),
        };
        let republished_ns = monotonic_ns();
        let mut counters = shared.counters.lock().unwrap_or_else(|e| e.into_inner());
        let c = &mut counters[self.index];
        c.take_sequence(link.sequence);
        c.lost_before_link = link.lost_before;
        match outcome {
            Ok(header) => {
                c.samples += 1;
                c.bytes += encoded.len() as u64;
                if !topic.stats
                    && let Some(hop) = header.trace().last()
                {
                    c.take_latency(
                        republished_ns.saturating_sub(hop.publish_ns),
                        received_ns.saturating_sub(hop.publish_ns),
                    );
                }
            }
            Err(e) => {
                c.malformed += 1;
                let first = c.malformed == 1;
                drop(counters);
                if first {
                    say(
                        shared,
                        format!(
                            "link: `{}` from `{}`: dropped a malformed sample: {e}",
                            topic.topic, topic.peer
                        ),
                    );
                }
            }
        }
    }
}

/// `link-stats`: this host's stages' stats out every [`STATS_PERIOD`], until the link stops.
pub(crate) fn run_stats_out(prefix: &str, stats: Vec<Sent>, shared: &Arc<Shared>) {
    if stats.is_empty() {
        return;
    }
    let node = match run_node(prefix, "sarex-link-stats") {
        Ok(node) => node,
        Err(e) => return say(shared, format!("link: no iceoryx2 node: {e}")),
    };
    let mut stats_out: Vec<StatsOut> = Vec::new();
    for (index, (topic, publisher)) in stats {
        match stats_subscriber(&node, &topic.topic) {
            Ok(subscriber) => stats_out.push(StatsOut {
                index,
                publisher,
                subscriber,
                sequence: 0,
            }),
            Err(e) => say(shared, format!("link: cannot forward `{}`: {e}", topic.topic)),
        }
    }
    let mut next_stats = Instant::now();
    while !shared.stop.load(Ordering::SeqCst) {
        if Instant::now() >= next_stats {
            next_stats = Instant::now() + STATS_PERIOD;
            forward_stats(&mut stats_out, shared);
        }
        std::thread::sleep(STOP_POLL);
    }
}

fn forward_stats(stats: &mut [StatsOut], shared: &Shared) {
    for s in stats {
        let mut newest = None;
        while let Ok(Some(sample)) = s.subscriber.receive() {
            let mut bytes = vec![0u8; LINK_HEADER];
            if codec::encode(sample.user_header(), sample.payload(), &mut bytes).is_ok() {
                newest = Some(bytes);
            }
        }
        let Some(mut bytes) = newest else { continue };
        LinkHeader {
            sequence: s.sequence,
            lost_before: 0,
        }
        .write(&mut bytes);
        s.sequence += 1;
        let size = bytes.len() as u64;
        if s.publisher.put(bytes).wait().is_ok() {
            let mut counters = shared.counters.lock().unwrap_or_else(|e| e.into_inner());
            counters[s.index].samples += 1;
            counters[s.index].bytes += size;
        }
    }
}
