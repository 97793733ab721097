//! A stage's counters and latency histograms.

use hdrhistogram::Histogram;
use sarex_ipc_types::StageStats;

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
    /// Processing time of each published sample (start of processing → publish).
    pub process: Histogram<u64>,
    /// Origin (sensor frame) → publish latency of each published sample.
    pub latency: Histogram<u64>,
    period_process: Histogram<u64>,
    period_latency: Histogram<u64>,
    period_published: u64,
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
            process: histogram(),
            latency: histogram(),
            period_process: histogram(),
            period_latency: histogram(),
            period_published: 0,
        }
    }
}

impl Counters {
    /// Records one published sample.
    pub fn record_publish(&mut self, process_ns: u64, latency_ns: u64) {
        self.published += 1;
        self.period_published += 1;
        for (h, v) in [
            (&mut self.process, process_ns),
            (&mut self.period_process, process_ns),
            (&mut self.latency, latency_ns),
            (&mut self.period_latency, latency_ns),
        ] {
            h.saturating_record(v.max(1));
        }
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
                self.period_published as f64 / period_s
            } else {
                0.0
            },
        };
        self.period_process.reset();
        self.period_latency.reset();
        self.period_published = 0;
        stats
    }

    /// The counters as JSON, for the stage's summary file (latencies in ms).
    pub fn to_json(&self) -> serde_json::Value {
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
            "dropped": self.dropped,
            "malformed": self.malformed,
            "process_ms": { "p50": ms(&self.process, 0.5), "p99": ms(&self.process, 0.99), "max": ms(&self.process, 1.0) },
            "latency_ms": { "p50": ms(&self.latency, 0.5), "p99": ms(&self.latency, 0.99), "max": ms(&self.latency, 1.0) },
        })
    }
}
