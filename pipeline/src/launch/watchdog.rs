//! The stall watchdog: when a stage has published nothing for a while after the source
//! started, the run says which stages are quiet, which of them holds the pipeline, and what
//! that stage last took on each input (frame and sequence number), from the stages' stats.
//!
//! The holder is, in this order: a quiet stage that sent no stats for [`SILENT_AFTER`]
//! (stopped, or stuck inside its step); a quiet stage that took samples, or dropped malformed
//! ones, since its last publish (it has work and does not finish it). Without either, each
//! quiet stage is waiting for its inputs, and their last samples are listed.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use sarex_ipc_types::{NOT_TAKEN, StageStats};

use crate::model::Stage;

/// A stage whose last stats are this old (or the watchdog's own time, if shorter) is not
/// reporting: they come twice a second.
pub(super) const SILENT_AFTER: Duration = Duration::from_secs(2);
/// The shortest time a watchdog may wait: two stats periods, so that a stopped stage is told
/// from a waiting one.
pub const MIN_STALL_AFTER: Duration = Duration::from_secs(1);

/// A stage's counts at its last publish.
#[derive(Debug, Clone, Copy)]
struct Seen {
    published: u64,
    received: u64,
    malformed: u64,
    /// When `published` last grew (or the watch was armed, if later).
    at: Instant,
}

/// A stage as the watchdog names it: its name, and its inputs in name order (the order of
/// its stats' `taken_*`), each with the topic it comes from.
#[derive(Debug, Clone)]
pub(super) struct WatchedStage {
    name: String,
    inputs: Vec<(String, String)>,
}

impl WatchedStage {
    /// `stage` of the pipeline file.
    pub(super) fn of(stage: &Stage) -> WatchedStage {
        let inputs = stage.inputs.iter().map(|i| (i.name.clone(), i.service_name()));
        WatchedStage::new(&stage.name, inputs)
    }

    fn new(name: &str, inputs: impl IntoIterator<Item = (String, String)>) -> WatchedStage {
        let mut inputs: Vec<(String, String)> = inputs.into_iter().collect();
        inputs.sort();
        WatchedStage {
            name: name.to_owned(),
            inputs,
        }
    }
}

/// Watches the stages' stats for a stall.
#[derive(Debug)]
pub(super) struct Watchdog {
    after: Duration,
    armed: Option<Instant>,
    stages: Vec<WatchedStage>,
    /// While this file exists the source is paused on purpose: no stall.
    pause_file: Option<PathBuf>,
    seen: Vec<Option<Seen>>,
    latest: Vec<Option<(StageStats, Instant)>>,
    reported: bool,
    /// Every stall said, in order.
    pub(super) stalls: Vec<String>,
}

impl Watchdog {
    /// A watchdog over `stages` that speaks after `after` without a publish, and rests while
    /// `pause_file` exists.
    pub(super) fn new(after: Duration, stages: Vec<WatchedStage>, pause_file: Option<PathBuf>) -> Watchdog {
        let n = stages.len();
        Watchdog {
            after,
            armed: None,
            stages,
            pause_file,
            seen: vec![None; n],
            latest: vec![None; n],
            reported: false,
            stalls: Vec::new(),
        }
    }

    /// Starts watching (once the source runs: before it, the other stages have nothing to do).
    pub(super) fn arm(&mut self, now: Instant) {
        self.armed.get_or_insert(now);
    }

    /// Starts the watch afresh from `now`: while the source is paused on purpose, no stage has
    /// anything to do, and the time without a sample counts from the resume.
    pub(super) fn rest(&mut self, now: Instant) {
        if self.armed.is_some() {
            self.armed = Some(now);
        }
    }

    /// Takes stage `index`'s latest stats, received at `received`.
    pub(super) fn observe(&mut self, index: usize, stats: &StageStats, received: Instant, now: Instant) {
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
        self.latest[index] = Some((*stats, received));
    }

    /// The stall to say now, if one began: the quiet stages, the one holding the pipeline and
    /// what it last took.
    pub(super) fn check(&mut self, now: Instant) -> Option<String> {
        if self.pause_file.as_ref().is_some_and(|p| p.exists()) {
            self.rest(now);
        }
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
        let silent = quiet.iter().find_map(|&i| {
            let (_, received) = self.latest[i]?;
            let silent_for = now.duration_since(received);
            (silent_for >= SILENT_AFTER.min(self.after)).then(|| {
                format!(
                    "held at `{}`: it has sent no stats for {:.1} s (stopped, or stuck in its step); as of its last stats, {}",
                    self.stages[i].name,
                    silent_for.as_secs_f64(),
                    self.taken(i)
                )
            })
        });
        let busy = || {
            quiet.iter().find_map(|&i| {
                let (seen, (latest, _)) = (self.seen[i]?, self.latest[i]?);
                let taken = latest.received.saturating_sub(seen.received);
                let malformed = latest.malformed.saturating_sub(seen.malformed);
                (taken > 0 || malformed > 0).then(|| {
                    format!(
                        "held at `{}`: it took {taken} samples and dropped {malformed} malformed ones since its last publish; {}",
                        self.stages[i].name,
                        self.taken(i)
                    )
                })
            })
        };
        let waiting = || {
            let each: Vec<String> = quiet
                .iter()
                .filter(|&&i| !self.stages[i].inputs.is_empty())
                .map(|&i| format!("`{}` {}", self.stages[i].name, self.taken(i)))
                .collect();
            format!("each is waiting for its inputs: {}", each.join("; "))
        };
        let quiet_names: Vec<String> = quiet
            .iter()
            .map(|&i| format!("`{}`", self.stages[i].name))
            .collect();
        let message = format!(
            "stalled: no sample from {} for {:.1} s; {}",
            quiet_names.join(", "),
            self.after.as_secs_f64(),
            silent.or_else(busy).unwrap_or_else(waiting)
        );
        self.stalls.push(message.clone());
        Some(message)
    }

    /// What stage `index` last took on each input, from its latest stats.
    fn taken(&self, index: usize) -> String {
        let inputs = &self.stages[index].inputs;
        if inputs.is_empty() {
            return "it has no inputs".to_owned();
        }
        let Some((stats, _)) = &self.latest[index] else {
            return "no stats from it yet".to_owned();
        };
        let listed: Vec<String> = inputs
            .iter()
            .enumerate()
            .map(|(slot, (name, topic))| {
                let what = match (
                    stats.taken_frame.get(slot).copied(),
                    stats.taken_sequence.get(slot).copied(),
                ) {
                    _ if slot >= stats.inputs as usize => "not reported".to_owned(),
                    (Some(frame), Some(sequence)) if frame != NOT_TAKEN => {
                        format!("frame {frame}, sequence {sequence}")
                    }
                    _ => "nothing yet".to_owned(),
                };
                format!("`{name}` ({topic}): {what}")
            })
            .collect();
        format!("it last took {}", listed.join(", "))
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

    /// Stats of a stage with `taken` as its inputs' last (frame, sequence).
    fn took(mut s: StageStats, taken: &[(u64, u64)]) -> StageStats {
        s.inputs = taken.len() as u32;
        s.taken_frame = [NOT_TAKEN; sarex_ipc_types::MAX_STATS_INPUTS];
        s.taken_sequence = [NOT_TAKEN; sarex_ipc_types::MAX_STATS_INPUTS];
        for (slot, &(frame, sequence)) in taken.iter().enumerate() {
            s.taken_frame[slot] = frame;
            s.taken_sequence[slot] = sequence;
        }
        s
    }

    fn three() -> Vec<WatchedStage> {
        let input = |name: &str, topic: &str| (name.to_owned(), topic.to_owned());
        vec![
            WatchedStage::new("sensor", [input("action", "policy.action")]),
            // (given out of order: the watchdog numbers them by name, as the stats do)
            WatchedStage::new(
                "valuemap",
                [input("state", "semantic.state"), input("map", "sensor.map")],
            ),
            WatchedStage::new(
                "policy",
                [input("pose", "sensor.pose"), input("basis", "valuemap.basis")],
            ),
        ]
    }

    #[test]
    fn a_stage_that_takes_samples_and_publishes_nothing_is_named_with_its_inputs_once_per_stall() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut dog = Watchdog::new(Duration::from_secs(1), three(), None);
        // Every stage reports every 100 ms what `now` holds for it.
        let mut now = [stats(0, 5, 0), stats(5, 5, 0), stats(5, 5, 0)];
        let feed = |dog: &mut Watchdog, now: &[StageStats; 3], from: u64, to: u64| {
            for ms in (from..=to).step_by(100) {
                for (i, s) in now.iter().enumerate() {
                    dog.observe(i, s, at(ms), at(ms));
                }
            }
        };
        feed(&mut dog, &now, 0, 0);
        assert_eq!(dog.check(at(5_000)), None, "not armed before the source runs");
        dog.arm(at(100));
        feed(&mut dog, &now, 200, 900);
        assert_eq!(dog.check(at(900)), None);
        // The value map takes 2 more and drops 1 malformed one, publishing nothing.
        now[1] = took(stats(7, 5, 1), &[(41, 7), (42, 42)]);
        feed(&mut dog, &now, 1_000, 1_300);
        let said = dog.check(at(1_300)).expect("a stall");
        assert!(
            said.starts_with("stalled: no sample from `sensor`, `valuemap`, `policy` for 1.0 s"),
            "{said}"
        );
        assert!(
            said.contains(
                "held at `valuemap`: it took 2 samples and dropped 1 malformed ones since its last publish; \
                 it last took `map` (sensor.map): frame 41, sequence 7, `state` (semantic.state): frame 42, sequence 42"
            ),
            "{said}"
        );
        assert_eq!(dog.check(at(1_400)), None, "said once");
        // It moves again, then stalls again: said again, each waiting.
        now = [(); 3].map(|()| took(stats(9, 6, 1), &[(43, 43)]));
        feed(&mut dog, &now, 1_500, 1_600);
        assert_eq!(dog.check(at(1_600)), None);
        feed(&mut dog, &now, 1_700, 2_600);
        let said = dog.check(at(2_600)).unwrap();
        assert!(
            said.contains(
                "each is waiting for its inputs: `sensor` it last took `action` (policy.action): frame 43, sequence 43; \
                 `valuemap` it last took `map` (sensor.map): frame 43, sequence 43, `state` (semantic.state): not reported"
            ),
            "{said}"
        );
        assert_eq!(dog.stalls.len(), 2);
    }

    #[test]
    fn a_stage_that_stopped_reporting_holds_the_pipeline_and_a_paused_source_is_no_stall() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let mut dog = Watchdog::new(Duration::from_secs(1), three(), None);
        dog.arm(at(0));
        for i in 0..3 {
            dog.observe(i, &took(stats(1, 1, 0), &[(0, 0), (0, 0)]), at(0), at(0));
        }
        // The source is paused on purpose for 5 s: each check meanwhile rests the watch.
        for ms in (100..5_000).step_by(100) {
            for i in 0..3 {
                dog.observe(i, &took(stats(1, 1, 0), &[(0, 0), (0, 0)]), at(ms), at(ms));
            }
            dog.rest(at(ms));
            assert_eq!(dog.check(at(ms)), None, "paused at {ms} ms");
        }
        // Resumed at 5 s: the policy's stats stop (SIGSTOP) while the others' go on.
        for ms in (5_000..7_600).step_by(100) {
            for i in 0..2 {
                dog.observe(i, &took(stats(1, 1, 0), &[(0, 0), (0, 0)]), at(ms), at(ms));
            }
        }
        let said = dog.check(at(7_500)).expect("a stall");
        assert!(
            said.contains(
                "held at `policy`: it has sent no stats for 2.6 s (stopped, or stuck in its step); \
                 as of its last stats, it last took `basis` (valuemap.basis): frame 0, sequence 0, `pose` (sensor.pose): frame 0, sequence 0"
            ),
            "{said}"
        );
    }
}
