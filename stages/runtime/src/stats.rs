//! A stage's counters and latency histograms.

use hdrhistogram::Histogram;
use sarex_ipc_types::{MAX_STATS_INPUTS, NOT_TAKEN, StageStats};

/// Counts and HDR histograms (ns, 3 significant digits) kept by a running stage.
#[derive(Debug, Clone)]
pub struct Counters {
    /// Samples received on all inputs (valid ones).
    pub received: u64,
    /// Samples published on all outputs.
    pub published: u64,
    /// Samples lost upstream of this stage: gaps in an input's sequence numbers.
    pub dropped: u64,
    /// Samples rejected as malformed.
    pub malformed: u64,
    /// Per input in name order, the (frame, sequence) of the last valid sample taken
    /// ([`NOT_TAKEN`] before the first), for the stats' `taken_frame` and `taken_sequence`.
    pub taken: [(u64, u64); MAX_STATS_INPUTS],
    /// How many entries of `taken` are the stage's inputs.
    pub inputs: u32,
    /// Processing time of each answered input (start of processing → its first output's
    /// publish), up to the last report (the current period is added at each
    /// [`Counters::report`]).
    pub process: Histogram<u64>,
    /// Origin (sensor frame) → first output's publish latency of each answered input, up to
    /// the last report.
    pub latency: Histogram<u64>,
    period_process: Histogram<u64>,
    period_latency: Histogram<u64>,
    /// The processing start of the last input answered: later outputs with the same start
    /// are more samples of the same answer.
    last_start_ns: Option<u64>,
}

fn histogram() -> Histogram<u64> {
    // 1 ns .. 100 s at 3 significant digits: the bounds are constants, so this cannot fail.
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("constant histogram bounds are valid")
}

impl Default for Counters {
    fn default() -> Self {
        Counters {
            received: 0,
            published: 0,
            dropped: 0,
            malformed: 0,
            taken: [(NOT_TAKEN, NOT_TAKEN); MAX_STATS_INPUTS],
            inputs: 0,
            process: histogram(),
            latency: histogram(),
            period_process: histogram(),
            period_latency: histogram(),
            last_start_ns: None,
        }
    }
}

impl Counters {
    /// Records one published sample of the input whose processing started at `start_ns`. The
    /// first sample of an input answers it: its processing time and latency go into the
    /// period's histograms (which the report adds to the whole run's: two records per input on
    /// the hot path, not four) and it counts for the rate; the stage's other outputs of the
    /// same input (the sensor's depth and pose after its segmentation, the value map's target
    /// estimates after its basis) count as samples only, so a stage's rate is its inputs per
    /// second and its latency that of its first answer.
    #[inline]
    pub fn record_publish(&mut self, start_ns: u64, process_ns: u64, latency_ns: u64) {
        self.published += 1;
        if self.last_start_ns == Some(start_ns) {
            return;
        }
        self.last_start_ns = Some(start_ns);
        self.period_process.saturating_record(process_ns.max(1));
        self.period_latency.saturating_record(latency_ns.max(1));
    }

    /// The stats sample for the period of `period_s` seconds that just ended; starts a new
    /// period.
    pub fn report(&mut self, stage: u32, state: u32, period_s: f64) -> StageStats {
        let stats = StageStats {
            stage,
            state,
            received: self.received,
            published: self.published,
            dropped: self.dropped,
            malformed: self.malformed,
            process_p50_ns: self.period_process.value_at_quantile(0.5),
            process_p99_ns: self.period_process.value_at_quantile(0.99),
            latency_p50_ns: self.period_latency.value_at_quantile(0.5),
            latency_p99_ns: self.period_latency.value_at_quantile(0.99),
            rate_hz: if period_s > 0.0 {
                // (one latency per input answered)
                self.period_latency.len() as f64 / period_s
            } else {
                0.0
            },
            inputs: self.inputs,
            _reserved: 0,
            taken_frame: self.taken.map(|(frame, _)| frame),
            taken_sequence: self.taken.map(|(_, sequence)| sequence),
        };
        // (same bounds and precision: adding cannot fail)
        let _ = self.process.add(&self.period_process);
        let _ = self.latency.add(&self.period_latency);
        self.period_process.reset();
        self.period_latency.reset();
        stats
    }

    /// The counters as JSON, for the stage's summary file (latencies in ms, the whole run
    /// including the current period).
    pub fn to_json(&self) -> serde_json::Value {
        let whole = |run: &Histogram<u64>, period: &Histogram<u64>| {
            let mut h = run.clone();
            let _ = h.add(period);
            h
        };
        let (process, latency) = (
            whole(&self.process, &self.period_process),
            whole(&self.latency, &self.period_latency),
        );
        let ms = |h: &Histogram<u64>, q: f64| {
            if h.is_empty() {
                serde_json::Value::Null
            } else {
                serde_json::json!(h.value_at_quantile(q) as f64 / 1e6)
            }
        };
        serde_json::json!({
            "received": self.received,
            "published": self.published,
            "answered": latency.len(),
            "dropped": self.dropped,
            "malformed": self.malformed,
            "process_ms": { "p50": ms(&process, 0.5), "p99": ms(&process, 0.99), "max": ms(&process, 1.0) },
            "latency_ms": { "p50": ms(&latency, 0.5), "p99": ms(&latency, 0.99), "max": ms(&latency, 1.0) },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_counts_every_sample_before_and_after_a_report() {
        let mut c = Counters::default();
        for ns in [1_000, 2_000, 3_000] {
            c.record_publish(ns, ns, 10 * ns);
        }
        let report = c.report(0, 1, 1.0);
        assert_eq!(report.process_p50_ns, 2_000);
        assert_eq!(report.rate_hz, 3.0);
        for ns in [4_000, 5_000_000] {
            c.record_publish(ns, ns, 10 * ns);
        }
        // (a second output of the last input: a sample, not another answer)
        c.record_publish(5_000_000, 9_000_000, 9_000_000);
        let json = c.to_json();
        assert_eq!(
            (json["published"].as_u64(), json["answered"].as_u64()),
            (Some(6), Some(5))
        );
        // max over all five, p50 the third of five
        assert_eq!(json["process_ms"]["max"].as_f64(), Some(c_value(5_000_000)));
        assert_eq!(json["process_ms"]["p50"].as_f64(), Some(c_value(3_000)));
        // a second report adds the new period once
        c.report(0, 1, 1.0);
        assert_eq!(c.process.len(), 5);
        assert_eq!(
            c.to_json()["latency_ms"]["max"].as_f64(),
            Some(c_value(50_000_000))
        );
    }

    /// `ns` as the histogram stores it (3 significant digits), in ms.
    fn c_value(ns: u64) -> f64 {
        let mut h = histogram();
        h.record(ns).unwrap();
        h.max() as f64 / 1e6
    }
}
