//! A run placed on several hosts (`sarex run FILE --host NAME`): what the launcher asks of the
//! link to the other hosts. The launcher knows only this trait; `sarex-link` implements it
//! over Zenoh, so the launcher builds without a network stack.

use std::time::Duration;

use serde::Serialize;

use super::manifest::RunManifest;

/// The link between this host's run and the other hosts' runs of the same pipeline: every
/// topic that crosses hosts, and every stage's stats, carried both ways.
pub trait HostLink {
    /// Opens the link for `run` of `pipeline` (its overrides applied; after the run's topics'
    /// services exist, before any stage starts) and waits up to `wait` for every other host
    /// of the pipeline, or until `interrupted()` (the user stopped the run); the error names
    /// the hosts that did not come up, or that run the pipeline with other settings.
    fn open(
        &mut self,
        run: &RunManifest,
        pipeline: &crate::Pipeline,
        wait: Duration,
        interrupted: &dyn Fn() -> bool,
    ) -> Result<(), String>;
    /// What happened on the link since the last call (a host gone or back, the episode ended
    /// on the source's host).
    fn poll(&mut self) -> Vec<LinkEvent>;
    /// One status line per bridged topic (rate, the link's added latency, losses).
    fn status_lines(&self) -> Vec<String>;
    /// Tells the other hosts that this host's run is over, and how (`outcome`: the run's
    /// outcome as the summary says it; `success`: whether it ended normally).
    fn end_run(&mut self, outcome: &str, success: bool);
    /// Closes the link; what it carried.
    fn close(&mut self) -> LinkReport;
}

/// Something the link says happened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkEvent {
    /// A line for the run's log (a host gone, a host back, a clock estimate).
    Note(String),
    /// Host `host` ended its run (`outcome`), which ends this one: it runs the source, or a
    /// stage of it failed.
    Ended {
        /// The host.
        host: String,
        /// Its outcome, as its summary says it.
        outcome: String,
        /// Whether it ended normally.
        success: bool,
    },
}

/// What a link carried over a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LinkReport {
    /// This host.
    pub host: String,
    /// Every bridged topic, sent or received here.
    pub topics: Vec<BridgedTopic>,
    /// Each time another host was gone, and for how long.
    pub outages: Vec<Outage>,
    /// How the other hosts' clocks were related to this one's, per host.
    pub clocks: Vec<PeerClock>,
}

/// One topic over the link, as seen from this host.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct BridgedTopic {
    /// `stage.output`.
    pub topic: String,
    /// `"out"`: published here and sent to other hosts; `"in"`: received from another host
    /// and published here.
    pub direction: &'static str,
    /// The other host (the publisher's, for a topic received; the takers', comma-separated,
    /// for a topic sent).
    pub peer: String,
    /// Samples carried.
    pub samples: u64,
    /// Bytes carried (the recorded encoding: header and the used part of the payload).
    pub bytes: u64,
    /// Received only: gaps in the link's sequence while the publisher's host was up.
    pub lost_on_link: u64,
    /// Sent only: samples the bridge's subscriber missed on the publishing host (its queue
    /// overflowed).
    pub lost_before_link: u64,
    /// Samples that could not be decoded or published here (counted and dropped).
    pub malformed: u64,
    /// Received only: from the publisher's send (the sample's last trace hop) to its
    /// republication here, in this host's clock: p50, p99 and max (ns).
    pub added_latency_ns: Option<[u64; 3]>,
    /// Received only: of that, the part up to Zenoh's delivery here (the publishing host's
    /// tap, the encoding and the transport), the rest being the republication: p50, p99 and
    /// max (ns).
    pub delivered_latency_ns: Option<[u64; 3]>,
}

/// Another host gone for a while.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outage {
    /// The host.
    pub host: String,
    /// Seconds since the run started when it went.
    pub from_s: f64,
    /// How long it was gone (None: it did not come back before the end; `Some(0.0)` with
    /// `new_run`: its new run was up before the old one's token went, so it was never gone).
    pub lasted_s: Option<f64>,
    /// It came back as a new run of the host (its stages started afresh), not the old run.
    pub new_run: bool,
}

/// How another host's monotonic clock relates to this host's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeerClock {
    /// The host.
    pub host: String,
    /// Whether the two share a machine (the same boot): then they share the monotonic clock
    /// and no offset is estimated.
    pub same_machine: bool,
    /// The estimated offset (its clock minus ours, ns) and the round trip of the estimate that
    /// gave it (ns): the offset is known to within half of it.
    pub offset_ns: i64,
    /// The round trip of the estimate (0 on the same machine).
    pub round_trip_ns: u64,
}

impl std::fmt::Display for LinkReport {
    /// The link's part of the run's summary: a row per bridged topic, then each outage and
    /// how the clocks compare.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ms = |ns: u64| format!("{:.2}", ns as f64 / 1e6);
        let width = self
            .topics
            .iter()
            .map(|t| t.topic.len())
            .max()
            .unwrap_or(5)
            .max(5);
        writeln!(
            f,
            "  link of host `{}`: {:<width$}  {:<16} {:>8} {:>9}  {:>5}  added latency p50 / p99 / max ms",
            self.host, "topic", "to or from", "samples", "MB", "lost"
        )?;
        let pad = " ".repeat(self.host.len() + 17);
        for t in &self.topics {
            let arrow = if t.direction == "out" { "→" } else { "←" };
            let latency = t.added_latency_ns.map_or_else(
                || "-".to_owned(),
                |[p50, p99, max]| format!("{} / {} / {}", ms(p50), ms(p99), ms(max)),
            );
            let lost = t.lost_on_link + t.lost_before_link;
            writeln!(
                f,
                "{pad}{:<width$}  {arrow} {:<14} {:>8} {:>9.2}  {lost:>5}  {latency}",
                t.topic,
                t.peer,
                t.samples,
                t.bytes as f64 / 1e6,
            )?;
            if t.malformed > 0 {
                writeln!(f, "{pad}  {} malformed, dropped", t.malformed)?;
            }
        }
        for o in &self.outages {
            let again = if o.new_run {
                ", and came back as a new run"
            } else {
                ""
            };
            match o.lasted_s {
                // (a new run up before the old one's lease ran out)
                Some(s) if o.new_run && s == 0.0 => writeln!(
                    f,
                    "  host `{}` started again as a new run {:.1} s into the run",
                    o.host, o.from_s
                )?,
                Some(s) => writeln!(
                    f,
                    "  host `{}` was gone {:.1} s from {:.1} s into the run{again}",
                    o.host, s, o.from_s
                )?,
                None => writeln!(
                    f,
                    "  host `{}` went at {:.1} s into the run and did not come back",
                    o.host, o.from_s
                )?,
            }
        }
        for c in &self.clocks {
            if c.same_machine {
                writeln!(
                    f,
                    "  host `{}` shares this machine: one monotonic clock, latencies exact",
                    c.host
                )?;
            } else {
                writeln!(
                    f,
                    "  host `{}` is another machine: its clock is {:+.3} ms from this one's (± {:.3} ms, half the round trip); latencies across hosts carry that error",
                    c.host,
                    c.offset_ns as f64 / 1e6,
                    c.round_trip_ns as f64 / 2e6
                )?;
            }
        }
        Ok(())
    }
}
