//! The report: statistics per row, drop and deadline counts; table and JSON.

use std::fmt;

use serde::Serialize;

/// Statistics of one row, in nanoseconds (all zero when `count` is 0).
///
/// Percentiles are nearest-rank (the value of rank ⌈q·count⌉ in sorted order) to within a
/// relative error of 10⁻³ and never above `max_ns`; `min_ns`, `max_ns` and `mean_ns` (rounded
/// to the nearest ns) are exact.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Stats {
    /// Number of values.
    pub count: u64,
    /// Median.
    pub p50_ns: u64,
    /// 90th percentile.
    pub p90_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// Smallest value.
    pub min_ns: u64,
    /// Largest value.
    pub max_ns: u64,
    /// Mean.
    pub mean_ns: u64,
}

/// A stage's queueing delay (start − receive) and processing time (publish − start).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct StageRow {
    /// Index of the stage in the pipeline file.
    pub stage: u32,
    /// Its name (`"stage N"` if the profiler was not told).
    pub name: String,
    /// Time from taking the input off the queue to starting to process it.
    pub queueing: Stats,
    /// Time from starting to process to publishing.
    pub processing: Stats,
}

/// Transport latency on one edge: the downstream stage's receive − the upstream stage's
/// publish, for consecutive hops of a trace.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct HopRow {
    /// Upstream stage index.
    pub from: u32,
    /// Upstream stage name.
    pub from_name: String,
    /// Downstream stage index.
    pub to: u32,
    /// Downstream stage name.
    pub to_name: String,
    /// The link the hop crosses hosts over (`"zenoh"`), if it does.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<String>,
    /// The latency from publish to receive.
    pub transport: Stats,
}

/// End-to-end latency (sensor frame → last publish) of the samples on one topic.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct EndToEndRow {
    /// The topic, `"stage.output"`.
    pub topic: String,
    /// Last hop's publish − the frame's origin time.
    pub latency: Stats,
    /// Samples whose latency exceeded the deadline.
    pub late: u64,
}

/// What arrived on one topic.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TopicRow {
    /// The topic, `"stage.output"`.
    pub topic: String,
    /// Samples observed (malformed ones included).
    pub samples: u64,
    /// Samples lost: sequence gaps plus the drops the caller added.
    pub dropped: u64,
    /// Samples skipped for a malformed header.
    pub malformed: u64,
}

/// Everything a [`crate::Profiler`] measured. Its `Display` is an aligned table in
/// milliseconds; its `Serialize` (for `--json`) keeps these field names and integer
/// nanoseconds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Report {
    /// One row per stage seen, by stage index.
    pub stages: Vec<StageRow>,
    /// One row per edge seen, by (upstream, downstream) index.
    pub hops: Vec<HopRow>,
    /// One row per end-to-end topic.
    pub end_to_end: Vec<EndToEndRow>,
    /// One row per topic observed, by name.
    pub topics: Vec<TopicRow>,
    /// Samples lost on all topics.
    pub dropped: u64,
    /// Late samples on the end-to-end topics.
    pub late: u64,
    /// Samples skipped for a malformed header, on all topics.
    pub malformed: u64,
    /// Hops not counted because they arrived later than the dedup window allows.
    pub stale_hops: u64,
    /// The deadline that `late` counts against, if any.
    pub deadline_ns: Option<u64>,
}

impl Report {
    /// The report as a JSON value (what `Serialize` gives).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).expect("a report has only string keys and integers")
    }
}

fn ms(ns: u64) -> String {
    format!("{:.3}", ns as f64 / 1e6)
}

const NUMBER_WIDTH: usize = 10;
const HEADINGS: [&str; 7] = ["p50", "p90", "p99", "p99.9", "max", "mean", "count"];

struct Line {
    label: String,
    metric: &'static str,
    stats: Stats,
}

fn write_stats(f: &mut fmt::Formatter<'_>, stats: &Stats) -> fmt::Result {
    if stats.count == 0 {
        for _ in 0..HEADINGS.len() - 1 {
            write!(f, "{:>NUMBER_WIDTH$}", "-")?;
        }
    } else {
        for value in [
            stats.p50_ns,
            stats.p90_ns,
            stats.p99_ns,
            stats.p999_ns,
            stats.max_ns,
            stats.mean_ns,
        ] {
            write!(f, "{:>NUMBER_WIDTH$}", ms(value))?;
        }
    }
    writeln!(f, "{:>NUMBER_WIDTH$}", stats.count)
}

impl fmt::Display for Report {
    /// A table in milliseconds with 3 decimals (one line per stage metric, hop and
    /// end-to-end topic), then the drop, deadline and malformed counts.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut sections: Vec<(&str, Vec<Line>)> = Vec::new();
        let mut lines = Vec::new();
        for row in &self.stages {
            lines.push(Line {
                label: row.name.clone(),
                metric: "queueing",
                stats: row.queueing,
            });
            lines.push(Line {
                label: row.name.clone(),
                metric: "processing",
                stats: row.processing,
            });
        }
        sections.push(("stage", lines));
        let lines = self
            .hops
            .iter()
            .map(|row| Line {
                label: match &row.link {
                    Some(link) => format!("{} → {} ({link})", row.from_name, row.to_name),
                    None => format!("{} → {}", row.from_name, row.to_name),
                },
                metric: "transport",
                stats: row.transport,
            })
            .collect();
        sections.push(("hop", lines));
        let lines = self
            .end_to_end
            .iter()
            .map(|row| Line {
                label: row.topic.clone(),
                metric: "end to end",
                stats: row.latency,
            })
            .collect();
        sections.push(("topic", lines));

        let label_width = sections
            .iter()
            .flat_map(|(heading, lines)| {
                lines
                    .iter()
                    .map(|l| l.label.chars().count())
                    .chain([heading.chars().count()])
            })
            .max()
            .unwrap_or(0);
        let metric_width = "end to end".len();
        writeln!(f, "latency in ms")?;
        for (heading, lines) in &sections {
            write!(f, "{heading:<label_width$}  {:<metric_width$}", "")?;
            for name in HEADINGS {
                write!(f, "{name:>NUMBER_WIDTH$}")?;
            }
            writeln!(f)?;
            if lines.is_empty() {
                writeln!(f, "  (none)")?;
            }
            for line in lines {
                write!(f, "{:<label_width$}  {:<metric_width$}", line.label, line.metric)?;
                write_stats(f, &line.stats)?;
            }
            writeln!(f)?;
        }

        let dropped: Vec<String> = self
            .topics
            .iter()
            .filter(|t| t.dropped > 0)
            .map(|t| format!("{} {}", t.topic, t.dropped))
            .collect();
        if dropped.is_empty() {
            writeln!(f, "dropped: 0")?;
        } else {
            writeln!(f, "dropped: {} ({})", self.dropped, dropped.join(", "))?;
        }
        let end_to_end_samples: u64 = self.end_to_end.iter().map(|r| r.latency.count).sum();
        match self.deadline_ns {
            Some(deadline) => writeln!(
                f,
                "late: {} of {end_to_end_samples} end-to-end samples over the {} ms deadline",
                self.late,
                ms(deadline)
            )?,
            None => writeln!(f, "late: no deadline set")?,
        }
        let samples: u64 = self.topics.iter().map(|t| t.samples).sum();
        write!(
            f,
            "samples: {samples} on {} topics, {} malformed (skipped)",
            self.topics.len(),
            self.malformed
        )?;
        if self.stale_hops > 0 {
            write!(
                f,
                ", {} stale hops (outside the dedup window, not counted)",
                self.stale_hops
            )?;
        }
        writeln!(f)
    }
}
