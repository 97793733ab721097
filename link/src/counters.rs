//! What the link counts per topic: samples, bytes, losses, malformed samples and, for a
//! topic received, the latency the link added.

use std::sync::Arc;

use hdrhistogram::Histogram;
use sarex_pipeline::launch::BridgedTopic;

use crate::Shared;

/// Whether a topic is sent from this host or received here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Direction {
    Out,
    In,
}

/// One topic's counts.
pub(crate) struct TopicCounters {
    pub(crate) direction: Direction,
    pub(crate) samples: u64,
    pub(crate) bytes: u64,
    pub(crate) lost_on_link: u64,
    pub(crate) lost_before_link: u64,
    pub(crate) malformed: u64,
    /// Received: the link sequence expected next (None: take the next as it comes).
    pub(crate) next_sequence: Option<u64>,
    /// Received: the publisher's host.
    pub(crate) from_host: Option<String>,
    /// Received: the added latency (ns).
    pub(crate) latency: Option<Histogram<u64>>,
    /// Received: of that, the part until Zenoh delivered the sample here (ns).
    pub(crate) delivered: Option<Histogram<u64>>,
}

impl TopicCounters {
    pub(crate) fn new(direction: Direction, from_host: Option<String>) -> TopicCounters {
        let histogram = || match direction {
            // (1 µs to 100 s, 3 significant digits)
            Direction::In => Histogram::new_with_bounds(1_000, 100_000_000_000, 3).ok(),
            Direction::Out => None,
        };
        TopicCounters {
            direction,
            samples: 0,
            bytes: 0,
            lost_on_link: 0,
            lost_before_link: 0,
            malformed: 0,
            next_sequence: None,
            from_host,
            latency: histogram(),
            delivered: histogram(),
        }
    }

    /// A received sample's link sequence: counts a gap as lost; a sequence behind the one
    /// expected is a publisher that started again, and is taken as it comes.
    pub(crate) fn take_sequence(&mut self, sequence: u64) {
        if let Some(next) = self.next_sequence
            && sequence > next
        {
            self.lost_on_link += sequence - next;
        }
        self.next_sequence = Some(sequence + 1);
    }

    /// The latency this sample's trip added (ns) and the part of it until Zenoh delivered
    /// it, into the histograms.
    pub(crate) fn take_latency(&mut self, added_ns: u64, delivered_ns: u64) {
        for (h, ns) in [(&mut self.latency, added_ns), (&mut self.delivered, delivered_ns)] {
            if let Some(h) = h.as_mut() {
                h.saturating_record(ns.max(1_000));
            }
        }
    }

    fn quantiles(&self) -> Option<[u64; 3]> {
        quantiles(self.latency.as_ref())
    }

    /// The live status line (`rate`: samples per second since the last line).
    pub(crate) fn status_line(&self, topic: &str, peer: &str, rate: f64) -> String {
        let lost = self.lost_on_link + self.lost_before_link;
        match self.direction {
            Direction::Out => format!("[link] {topic} → {peer}  {rate:>6.1} Hz  lost {lost}"),
            Direction::In => {
                let latency = self.quantiles().map_or_else(
                    || "added latency -".to_owned(),
                    |[p50, p99, _]| {
                        format!(
                            "added latency p50 {:.2} ms  p99 {:.2} ms",
                            p50 as f64 / 1e6,
                            p99 as f64 / 1e6
                        )
                    },
                );
                format!("[link] {topic} ← {peer}  {rate:>6.1} Hz  {latency}  lost {lost}")
            }
        }
    }

    /// The topic's row of the run's report.
    pub(crate) fn report(&self, topic: &str, peer: &str) -> BridgedTopic {
        BridgedTopic {
            topic: topic.to_owned(),
            direction: match self.direction {
                Direction::Out => "out",
                Direction::In => "in",
            },
            peer: peer.to_owned(),
            samples: self.samples,
            bytes: self.bytes,
            lost_on_link: self.lost_on_link,
            lost_before_link: self.lost_before_link,
            malformed: self.malformed,
            added_latency_ns: self.quantiles(),
            delivered_latency_ns: quantiles(self.delivered.as_ref()),
        }
    }
}

/// p50, p99 and max of a histogram that holds any values.
fn quantiles(h: Option<&Histogram<u64>>) -> Option<[u64; 3]> {
    let h = h.filter(|h| !h.is_empty())?;
    Some([h.value_at_quantile(0.5), h.value_at_quantile(0.99), h.max()])
}

/// Host `host` is up (again): the topics it publishes start their link sequence over.
pub(crate) fn restart_from(shared: &Arc<Shared>, host: &str) {
    let mut counters = shared.counters.lock().unwrap_or_else(|e| e.into_inner());
    for c in counters
        .iter_mut()
        .filter(|c| c.from_host.as_deref() == Some(host))
    {
        c.next_sequence = None;
    }
}
