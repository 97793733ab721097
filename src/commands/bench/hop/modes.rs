//! The two modes of an event-driven hop's latency on this kind of VM: a listener woken while
//! its vCPU is still awake (a few µs) or from an idle vCPU the hypervisor has to wake (tens
//! of µs). One p50 of such a histogram says which mode held the majority in that run, and
//! flips between runs; how often each mode occurs, and where each sits, is the figure that
//! stays put.
//!
//! The split is Otsu's threshold on the logarithm of the latency: the cut that maximises the
//! variance between the two classes (equivalently, minimises the spread within them).

use hdrhistogram::Histogram;

/// One class of round trips.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Mode {
    /// Share of the round trips in it (0–1).
    pub share: f64,
    /// Its median (the histogram's unit).
    pub median: u64,
}

/// How a latency histogram falls into modes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "modes", rename_all = "snake_case")]
pub enum Modes {
    /// No cut separates two classes whose medians are at least [`SEPARATION`] apart, each
    /// with at least [`SMALLEST_SHARE`] of the round trips.
    One {
        /// The histogram's median.
        median: u64,
    },
    /// Two classes, split at `threshold` (the first value of the slow one).
    Two {
        /// The faster class.
        fast: Mode,
        /// The slower class.
        slow: Mode,
        /// Values from here up are in the slow class.
        threshold: u64,
    },
}

/// How far apart (a ratio of medians) two classes must be to count as two modes.
pub const SEPARATION: f64 = 2.0;
/// The smallest share of round trips a mode must hold.
pub const SMALLEST_SHARE: f64 = 0.02;

/// The modes of `histogram` (an empty histogram has one mode at 0).
pub fn modes(histogram: &Histogram<u64>) -> Modes {
    // (value, count) of every recorded bucket, ascending
    let buckets: Vec<(u64, u64)> = histogram
        .iter_recorded()
        .map(|v| (v.value_iterated_to(), v.count_at_value()))
        .collect();
    let total: u64 = buckets.iter().map(|b| b.1).sum();
    let one = Modes::One {
        median: median_of(&buckets),
    };
    if buckets.len() < 2 || total == 0 {
        return one;
    }
    let log = |v: u64| (v.max(1) as f64).ln();
    let (sum, n) = buckets.iter().fold((0.0, 0.0), |(s, n), &(v, c)| {
        (s + c as f64 * log(v), n + c as f64)
    });
    // Otsu: between-class variance w0·w1·(μ0 − μ1)² for a cut after each bucket
    let (mut best, mut cut) = (f64::NEG_INFINITY, 0);
    let (mut w0, mut s0) = (0.0, 0.0);
    for (i, &(v, c)) in buckets[..buckets.len() - 1].iter().enumerate() {
        w0 += c as f64;
        s0 += c as f64 * log(v);
        let w1 = n - w0;
        let (mu0, mu1) = (s0 / w0, (sum - s0) / w1);
        let between = (w0 / n) * (w1 / n) * (mu0 - mu1).powi(2);
        if between > best {
            (best, cut) = (between, i + 1);
        }
    }
    let (fast, slow) = buckets.split_at(cut);
    let share = |part: &[(u64, u64)]| part.iter().map(|b| b.1).sum::<u64>() as f64 / total as f64;
    let fast = Mode {
        share: share(fast),
        median: median_of(fast),
    };
    let slow_mode = Mode {
        share: share(slow),
        median: median_of(slow),
    };
    let separated = slow_mode.median as f64 >= SEPARATION * fast.median.max(1) as f64;
    if separated && fast.share >= SMALLEST_SHARE && slow_mode.share >= SMALLEST_SHARE {
        Modes::Two {
            fast,
            slow: slow_mode,
            threshold: slow[0].0,
        }
    } else {
        one
    }
}

/// The median value of ascending (value, count) buckets (0 for none).
fn median_of(buckets: &[(u64, u64)]) -> u64 {
    let total: u64 = buckets.iter().map(|b| b.1).sum();
    let mut seen = 0;
    for &(value, count) in buckets {
        seen += count;
        if 2 * seen >= total {
            return value;
        }
    }
    0
}

impl Modes {
    /// For a table: `"62 % at 6.5, 38 % at 41.2"` (values over `scale`, e.g. ns → µs), or
    /// `"one, at 6.5"`.
    pub fn describe(&self, scale: f64) -> String {
        match self {
            Modes::One { median } => format!("one, at {:.1}", *median as f64 / scale),
            Modes::Two { fast, slow, .. } => format!(
                "{:.0} % at {:.1}, {:.0} % at {:.1}",
                100.0 * fast.share,
                fast.median as f64 / scale,
                100.0 * slow.share,
                slow.median as f64 / scale
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn histogram(values: impl IntoIterator<Item = (u64, u64)>) -> Histogram<u64> {
        let mut h = Histogram::new_with_bounds(1, 60_000_000_000, 3).unwrap();
        for (value, count) in values {
            h.record_n(value, count).unwrap();
        }
        h
    }

    #[test]
    fn two_separated_clusters_are_split_between_them_with_their_shares_and_medians() {
        // 700 round trips spread over 6.0–6.9 µs, 300 over 40–44 µs
        let fast = (0..7).map(|i| (6_000 + 150 * i, 100));
        let slow = (0..3).map(|i| (40_000 + 2_000 * i, 100));
        let h = histogram(fast.chain(slow));
        let Modes::Two {
            fast,
            slow,
            threshold,
        } = modes(&h)
        else {
            panic!("not two modes: {:?}", modes(&h))
        };
        assert!((6_900..=40_100).contains(&threshold), "{threshold}");
        assert!((fast.share - 0.7).abs() < 1e-9 && (slow.share - 0.3).abs() < 1e-9);
        // (bucket values are within the histogram's 3 significant digits)
        assert!(fast.median.abs_diff(6_450) <= 10, "{}", fast.median);
        assert!(slow.median.abs_diff(42_000) <= 50, "{}", slow.median);
        assert_eq!(
            modes(&h).describe(1e3),
            format!(
                "70 % at {:.1}, 30 % at {:.1}",
                fast.median as f64 / 1e3,
                slow.median as f64 / 1e3
            )
        );
    }

    #[test]
    fn one_cluster_or_a_stray_few_is_one_mode() {
        let h = histogram((0..10).map(|i| (6_000 + 100 * i, 100)));
        assert!(matches!(modes(&h), Modes::One { median } if median.abs_diff(6_400) <= 10));
        // 1 % of slow outliers is a tail, not a mode
        let h = histogram([(6_000, 990), (50_000, 10)]);
        assert!(matches!(modes(&h), Modes::One { median } if median.abs_diff(6_000) <= 10));
        // close values (1.5× apart) are one mode too
        let h = histogram([(6_000, 500), (9_000, 500)]);
        assert!(matches!(modes(&h), Modes::One { .. }));
        assert_eq!(modes(&histogram([])), Modes::One { median: 0 });
    }
}
