//! The profiler: observes headers, keeps the histograms.

use std::collections::{BTreeMap, HashMap, HashSet};

use hdrhistogram::Histogram;
use sarex_ipc_types::{MAX_TRACE_HOPS, SampleHeader, TraceHop};

use crate::report::{EndToEndRow, HopRow, Report, StageRow, Stats, TopicRow};

/// Highest value (ns) the histograms resolve: 100 s. Larger values count as this in the
/// percentiles (the exact maximum and mean still see them).
pub const HISTOGRAM_MAX_NS: u64 = 100_000_000_000;

/// Significant decimal digits the histograms keep: percentiles are within a relative error
/// of 10⁻³.
pub const SIGNIFICANT_DIGITS: u8 = 3;

/// Default of [`ProfilerConfig::dedup_window_ns`]: 2 s.
pub const DEFAULT_DEDUP_WINDOW_NS: u64 = 2_000_000_000;

/// What the profiler needs to know about the pipeline.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProfilerConfig {
    /// Stage names by stage index (the order of the pipeline file); an index past the end is
    /// named `"stage N"`.
    pub stage_names: Vec<String>,
    /// Topics (`"stage.output"`) whose samples give the end-to-end rows; empty: the topics
    /// whose samples carry the longest trace.
    pub end_to_end_topics: Vec<String>,
    /// End-to-end latency (ns) above which a sample is late; `None`: nothing is late.
    pub deadline_ns: Option<u64>,
    /// How long (ns of publish time behind the newest publish) a hop is remembered for
    /// counting it once; `None`: forever (memory grows with the hops seen). See the crate
    /// docs.
    pub dedup_window_ns: Option<u64>,
    /// The hops (publishing stage, taking stage) that cross hosts over a link, with the
    /// link's name: their rows say it (`sensor → adapter (zenoh)`).
    pub linked_hops: Vec<(u32, u32, String)>,
}

impl Default for ProfilerConfig {
    fn default() -> Self {
        ProfilerConfig {
            stage_names: Vec::new(),
            end_to_end_topics: Vec::new(),
            deadline_ns: None,
            dedup_window_ns: Some(DEFAULT_DEDUP_WINDOW_NS),
            linked_hops: Vec::new(),
        }
    }
}

/// One row's values: an HDR histogram plus the exact count, sum, minimum and maximum.
#[derive(Debug, Clone)]
pub(crate) struct Series {
    pub(crate) histogram: Histogram<u64>,
    count: u64,
    sum_ns: u128,
    min_ns: u64,
    max_ns: u64,
}

impl Series {
    fn new() -> Series {
        Series {
            // Constant, valid bounds: this cannot fail.
            histogram: Histogram::new_with_bounds(1, HISTOGRAM_MAX_NS, SIGNIFICANT_DIGITS)
                .expect("constant histogram bounds are valid"),
            count: 0,
            sum_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
        }
    }

    fn record(&mut self, value_ns: u64) {
        self.histogram.saturating_record(value_ns);
        self.count += 1;
        self.sum_ns += u128::from(value_ns);
        self.min_ns = self.min_ns.min(value_ns);
        self.max_ns = self.max_ns.max(value_ns);
    }

    pub(crate) fn stats(&self) -> Stats {
        if self.count == 0 {
            return Stats::default();
        }
        let mut quantiles = [0u64; 4];
        for (slot, value) in quantiles
            .iter_mut()
            .zip(self.histogram.value_at_quantiles([0.5, 0.9, 0.99, 0.999]))
        {
            // The histogram answers with its bucket's highest value: never above the true max.
            *slot = value.min(self.max_ns);
        }
        let [p50_ns, p90_ns, p99_ns, p999_ns] = quantiles;
        Stats {
            count: self.count,
            p50_ns,
            p90_ns,
            p99_ns,
            p999_ns,
            min_ns: self.min_ns,
            max_ns: self.max_ns,
            mean_ns: ((self.sum_ns + u128::from(self.count / 2)) / u128::from(self.count)) as u64,
        }
    }
}

#[derive(Debug, Clone)]
pub(crate) struct StageSeries {
    pub(crate) queueing: Series,
    pub(crate) processing: Series,
}

#[derive(Debug, Clone)]
struct TopicState {
    samples: u64,
    malformed: u64,
    gaps: u64,
    added_drops: u64,
    next_sequence: Option<u64>,
    longest_trace: usize,
    late: u64,
    end_to_end: Series,
}

impl TopicState {
    fn new() -> TopicState {
        TopicState {
            samples: 0,
            malformed: 0,
            gaps: 0,
            added_drops: 0,
            next_sequence: None,
            longest_trace: 0,
            late: 0,
            end_to_end: Series::new(),
        }
    }
}

/// Identity of one publish of one stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct HopKey {
    stage: u32,
    frame: u64,
    publish_ns: u64,
}

/// The latency profiler: feed it every sample's header with [`Profiler::observe`], read the
/// result with [`Profiler::report`] (any time, also while observing) or draw it with
/// [`Profiler::plot`]. The crate docs say what is measured.
///
/// Memory: one histogram (about 230 KiB) per row and per topic, plus the set of hops seen
/// within the dedup window (about 40 bytes a hop). In steady state `observe` allocates only
/// when that set grows past its largest size so far.
#[derive(Debug, Clone)]
pub struct Profiler {
    config: ProfilerConfig,
    stages: BTreeMap<u32, StageSeries>,
    hops: BTreeMap<(u32, u32), Series>,
    topics: HashMap<String, TopicState>,
    seen: HashSet<HopKey>,
    newest_publish_ns: u64,
    pruned_at_ns: u64,
    stale_hops: u64,
}

/// The used part of a header's trace, if the header is well formed (see the crate docs).
fn valid_trace(header: &SampleHeader) -> Option<&[TraceHop]> {
    let hops = header.hops as usize;
    if hops == 0 || hops > MAX_TRACE_HOPS {
        return None;
    }
    let trace = &header.trace[..hops];
    let mut previous_publish_ns = header.origin_ns;
    for hop in trace {
        if hop.receive_ns < previous_publish_ns
            || hop.start_ns < hop.receive_ns
            || hop.publish_ns < hop.start_ns
        {
            return None;
        }
        previous_publish_ns = hop.publish_ns;
    }
    Some(trace)
}

impl Profiler {
    /// A profiler with nothing observed yet.
    pub fn new(config: ProfilerConfig) -> Profiler {
        Profiler {
            config,
            stages: BTreeMap::new(),
            hops: BTreeMap::new(),
            topics: HashMap::new(),
            seen: HashSet::new(),
            newest_publish_ns: 0,
            pruned_at_ns: 0,
            stale_hops: 0,
        }
    }

    /// The configuration it was made with.
    pub fn config(&self) -> &ProfilerConfig {
        &self.config
    }

    /// The name of stage `index`: from [`ProfilerConfig::stage_names`], else `"stage N"`.
    pub fn stage_name(&self, index: u32) -> String {
        match self.config.stage_names.get(index as usize) {
            Some(name) => name.clone(),
            None => format!("stage {index}"),
        }
    }

    fn topic_mut(&mut self, topic: &str) -> &mut TopicState {
        if !self.topics.contains_key(topic) {
            self.topics.insert(topic.to_owned(), TopicState::new());
        }
        self.topics.get_mut(topic).expect("inserted above")
    }

    /// Records one sample received on `topic` (`"stage.output"`): its sequence number, its
    /// end-to-end latency, and every hop of its trace not seen before. A malformed header is
    /// counted and otherwise skipped.
    ///
    /// Cost: O(hops) hash-set look-ups and histogram increments, plus, once every half
    /// dedup window of publish time, one pass over the remembered hops to forget the old ones.
    pub fn observe(&mut self, topic: &str, header: &SampleHeader) {
        let deadline_ns = self.config.deadline_ns;
        let state = self.topic_mut(topic);
        state.samples += 1;
        if let Some(expected) = state.next_sequence
            && header.sequence > expected
        {
            state.gaps += header.sequence - expected;
        }
        state.next_sequence = Some(header.sequence.saturating_add(1));

        let Some(trace) = valid_trace(header) else {
            state.malformed += 1;
            return;
        };
        state.longest_trace = state.longest_trace.max(trace.len());
        let last_publish_ns = trace[trace.len() - 1].publish_ns;
        let end_to_end_ns = last_publish_ns - header.origin_ns;
        state.end_to_end.record(end_to_end_ns);
        if deadline_ns.is_some_and(|deadline| end_to_end_ns > deadline) {
            state.late += 1;
        }

        self.newest_publish_ns = self.newest_publish_ns.max(last_publish_ns);
        let window = self.config.dedup_window_ns;
        for (i, hop) in trace.iter().enumerate() {
            if window.is_some_and(|w| hop.publish_ns.saturating_add(w) < self.newest_publish_ns) {
                self.stale_hops += 1;
                continue;
            }
            let key = HopKey {
                stage: hop.stage,
                frame: header.frame,
                publish_ns: hop.publish_ns,
            };
            if !self.seen.insert(key) {
                continue;
            }
            let stage = self.stages.entry(hop.stage).or_insert_with(|| StageSeries {
                queueing: Series::new(),
                processing: Series::new(),
            });
            stage.queueing.record(hop.start_ns - hop.receive_ns);
            stage.processing.record(hop.publish_ns - hop.start_ns);
            if i > 0 {
                let upstream = &trace[i - 1];
                self.hops
                    .entry((upstream.stage, hop.stage))
                    .or_insert_with(Series::new)
                    .record(hop.receive_ns - upstream.publish_ns);
            }
        }
        self.forget_old_hops();
    }

    /// Forgets the hops that fell out of the dedup window, once every half window.
    fn forget_old_hops(&mut self) {
        let Some(window) = self.config.dedup_window_ns else {
            return;
        };
        if self.newest_publish_ns - self.pruned_at_ns.min(self.newest_publish_ns) < (window / 2).max(1) {
            return;
        }
        let newest = self.newest_publish_ns;
        self.seen
            .retain(|key| key.publish_ns.saturating_add(window) >= newest);
        self.pruned_at_ns = newest;
    }

    /// Adds `n` samples known lost on `topic` (e.g. from a stage's stats) to its drops.
    pub fn add_dropped(&mut self, topic: &str, n: u64) {
        let state = self.topic_mut(topic);
        state.added_drops = state.added_drops.saturating_add(n);
    }

    /// The topics giving the end-to-end rows, in report order.
    pub(crate) fn end_to_end_topics(&self) -> Vec<&str> {
        if !self.config.end_to_end_topics.is_empty() {
            return self.config.end_to_end_topics.iter().map(String::as_str).collect();
        }
        let longest = self.topics.values().map(|t| t.longest_trace).max().unwrap_or(0);
        if longest == 0 {
            return Vec::new();
        }
        let mut topics: Vec<&str> = self
            .topics
            .iter()
            .filter(|(_, t)| t.longest_trace == longest)
            .map(|(name, _)| name.as_str())
            .collect();
        topics.sort_unstable();
        topics
    }

    /// The stage rows' series, by stage index.
    pub(crate) fn stage_series(&self) -> impl Iterator<Item = (u32, &StageSeries)> {
        self.stages.iter().map(|(&index, series)| (index, series))
    }

    /// The hop rows' series, by (upstream, downstream) stage index.
    pub(crate) fn hop_series(&self) -> impl Iterator<Item = ((u32, u32), &Series)> {
        self.hops.iter().map(|(&edge, series)| (edge, series))
    }

    /// The end-to-end series of `topic`, if it was observed.
    pub(crate) fn end_to_end_series(&self, topic: &str) -> Option<&Series> {
        self.topics.get(topic).map(|t| &t.end_to_end)
    }

    /// The end-to-end latencies (ns) of `topic` so far, if it was observed: for statistics
    /// over a window of the run, the histogram now minus the one at the window's start.
    pub fn end_to_end_histogram(&self, topic: &str) -> Option<&Histogram<u64>> {
        self.end_to_end_series(topic).map(|s| &s.histogram)
    }

    /// Stage `index`'s processing times (ns) so far, if it was seen: for a window of the run,
    /// as [`Profiler::end_to_end_histogram`].
    pub fn processing_histogram(&self, index: u32) -> Option<&Histogram<u64>> {
        self.stages.get(&index).map(|s| &s.processing.histogram)
    }

    /// Everything observed so far, as statistics: O(rows × histogram size).
    pub fn report(&self) -> Report {
        let stages = self
            .stages
            .iter()
            .map(|(&stage, series)| StageRow {
                stage,
                name: self.stage_name(stage),
                queueing: series.queueing.stats(),
                processing: series.processing.stats(),
            })
            .collect();
        let hops = self
            .hops
            .iter()
            .map(|(&(from, to), series)| HopRow {
                from,
                from_name: self.stage_name(from),
                to,
                to_name: self.stage_name(to),
                link: self
                    .config
                    .linked_hops
                    .iter()
                    .find(|(f, t, _)| (*f, *t) == (from, to))
                    .map(|(_, _, link)| link.clone()),
                transport: series.stats(),
            })
            .collect();
        let end_to_end: Vec<EndToEndRow> = self
            .end_to_end_topics()
            .into_iter()
            .map(|topic| {
                let state = self.topics.get(topic);
                EndToEndRow {
                    topic: topic.to_owned(),
                    latency: state.map(|t| t.end_to_end.stats()).unwrap_or_default(),
                    late: state.map_or(0, |t| t.late),
                }
            })
            .collect();
        let mut topics: Vec<TopicRow> = self
            .topics
            .iter()
            .map(|(name, t)| TopicRow {
                topic: name.clone(),
                samples: t.samples,
                dropped: t.gaps.saturating_add(t.added_drops),
                malformed: t.malformed,
            })
            .collect();
        topics.sort_unstable_by(|a, b| a.topic.cmp(&b.topic));
        Report {
            dropped: topics.iter().map(|t| t.dropped).sum(),
            late: end_to_end.iter().map(|r| r.late).sum(),
            malformed: topics.iter().map(|t| t.malformed).sum(),
            stale_hops: self.stale_hops,
            deadline_ns: self.config.deadline_ns,
            stages,
            hops,
            end_to_end,
            topics,
        }
    }
}
