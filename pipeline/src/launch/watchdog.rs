//! The stall watchdog: when a stage has published nothing for a while after the source
//! started, the run says which stages are quiet and which of them holds the pipeline (it took
//! samples, or dropped malformed ones, since its last publish), from the stages' stats.

use std::time::{Duration, Instant};

use sarex_ipc_types::StageStats;

/// A stage's counts at its last publish.
#[derive(Debug, Clone, Copy)]
struct Seen {
    published: u64,
    received: u64,
    malformed: u64,
    /// When `published` last grew (or the watch was armed, if later).
    at: Instant,
}

/// Watches the stages' stats for a stall.
#[derive(Debug)]
pub(super) struct Watchdog {
    after: Duration,
    armed: Option<Instant>,
    seen: Vec<Option<Seen>>,
    latest: Vec<Option<StageStats>>,
    reported: bool,
    /// Every stall said, in order.
    pub(super) stalls: Vec<String>,
}

impl Watchdog {
    /// A watchdog over `stages` stages that speaks after `after` without a publish.
    pub(super) fn new(after: Duration, stages: usize) -> Watchdog {
        Watchdog {
            after,
            armed: None,
            seen: vec![None; stages],
            latest: vec![None; stages],
            reported: false,
            stalls: Vec::new(),
        }
    }

    /// Starts watching (once the source runs: before it, the other stages have nothing to do).
    pub(super) fn arm(&mut self, now: Instant) {
        self.armed.get_or_insert(now);
    }

    /// Takes stage `index`'s latest stats.
    pub(super) fn observe(&mut self, index: usize, stats: &StageStats, now: Instant) {
        let Some(slot) = self.seen.get_mut(index) else {
            return;
        };
        match slot {
            Some(seen) if seen.published == stats.published => {}
            _ => {
                *slot = Some(Seen {
                    published: stats.published,
                    received: stats.received,
                    malformed: stats.malformed,
                    at: now,
                })
            }
        }
        self.latest[index] = Some(*stats);
    }

    /// The stall to say now, if one began: the quiet stages and the one holding the pipeline.
    pub(super) fn check(&mut self, names: &[String], now: Instant) -> Option<String> {
        let armed = self.armed?;
        let quiet: Vec<usize> = (0..self.seen.len())
            .filter(|&i| self.seen[i].is_some_and(|s| now.duration_since(s.at.max(armed)) >= self.after))
            .collect();
        if quiet.is_empty() {
            self.reported = false;
            return None;
        }
        if self.reported {
            return None;
        }
        self.reported = true;
        let since = |i: usize| {
            let (seen, latest) = (self.seen[i]?, self.latest[i]?);
            Some((
                latest.received.saturating_sub(seen.received),
                latest.malformed.saturating_sub(seen.malformed),
            ))
        };
        let quiet_names: Vec<String> = quiet.iter().map(|&i| format!("`{}`", names[i])).collect();
        let holder = quiet.iter().find_map(|&i| {
            let (taken, malformed) = since(i)?;
            (taken > 0 || malformed > 0).then(|| {
                format!(
                    "held at `{}`: it took {taken} samples and dropped {malformed} malformed ones since its last publish",
                    names[i]
                )
            })
        });
        let message = format!(
            "stalled: no sample from {} for {:.1} s; {}",
            quiet_names.join(", "),
            self.after.as_secs_f64(),
            holder.unwrap_or_else(|| "each is waiting for its inputs".to_owned())
        );
        self.stalls.push(message.clone());
        Some(message)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(received: u64, published: u64, malformed: u64) -> StageStats {
        StageStats {
            received,
            published,
            malformed,
            ..StageStats::default()
        }
    }

    #[test]
    fn a_stage_that_takes_samples_and_publishes_nothing_is_named_once_per_stall() {
        let names = ["sensor".to_owned(), "valuemap".to_owned(), "policy".to_owned()];
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut dog = Watchdog::new(Duration::from_secs(1), 3);
        dog.observe(0, &stats(0, 5, 0), at(0));
        assert_eq!(
            dog.check(&names, at(5_000)),
            None,
            "not armed before the source runs"
        );
        dog.arm(at(100));
        for (i, s) in [stats(0, 5, 0), stats(5, 5, 0), stats(5, 5, 0)]
            .iter()
            .enumerate()
        {
            dog.observe(i, s, at(200));
        }
        assert_eq!(dog.check(&names, at(900)), None);
        // The value map takes 2 more and drops 1 malformed one, publishing nothing.
        dog.observe(1, &stats(7, 5, 1), at(1_000));
        let said = dog.check(&names, at(1_300)).expect("a stall");
        assert!(
            said.starts_with("stalled: no sample from `sensor`, `valuemap`, `policy` for 1.0 s"),
            "{said}"
        );
        assert!(
            said.contains("held at `valuemap`: it took 2 samples and dropped 1 malformed"),
            "{said}"
        );
        assert_eq!(dog.check(&names, at(1_400)), None, "said once");
        // It moves again, then stalls again: said again.
        for i in 0..3 {
            dog.observe(i, &stats(9, 6, 1), at(1_500));
        }
        assert_eq!(dog.check(&names, at(1_600)), None);
        assert!(
            dog.check(&names, at(2_600))
                .unwrap()
                .contains("each is waiting for its inputs")
        );
        assert_eq!(dog.stalls.len(), 2);
    }
}
