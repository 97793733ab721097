//! The terminal side of a run: the launcher's notes, each child's lines prefixed with its
//! stage's name, and the per-stage status (live bars, or headless lines every few seconds).

use std::io::Write;
use std::time::Duration;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use sarex_ipc_types::StageStats;

use super::children::Slot;
use super::options::{Progress, StatusMode};
use super::{HEADLESS_STATUS_PERIOD, LIVE_STATUS_PERIOD};
use crate::model::Pipeline;

/// The per-stage status line.
pub(super) fn status_line(slot: &Slot, stats: Option<&StageStats>) -> String {
    let ms = |ns: u64| format!("{:.1}", ns as f64 / 1e6);
    let (rate, p50, p99, drops) = match stats {
        Some(s) => (
            format!("{:.1}", s.rate_hz),
            ms(s.latency_p50_ns),
            ms(s.latency_p99_ns),
            s.dropped.to_string(),
        ),
        None => ("-".into(), "-".into(), "-".into(), "-".into()),
    };
    format!(
        "[{}] {:<10} {rate:>7} Hz  latency p50 {p50:>7} ms  p99 {p99:>7} ms  drops {drops:>5}  restarts {}",
        slot.name, slot.state, slot.restarts
    )
}

/// Where the launcher's messages, the children's lines and the status go.
pub(super) struct StatusView {
    pub(super) mode: StatusMode,
    /// The live area, its bars (one per stage, then one per line the link adds, made as
    /// they first come) and their style.
    pub(super) multi: Option<(MultiProgress, std::cell::RefCell<Vec<ProgressBar>>, ProgressStyle)>,
    pub(super) progress: Option<(Progress, Option<ProgressBar>)>,
}

impl StatusView {
    pub(super) fn new(mode: StatusMode, pipeline: &Pipeline, progress: Option<&Progress>) -> Self {
        let multi = (mode == StatusMode::Live).then(|| {
            let multi = MultiProgress::with_draw_target(ProgressDrawTarget::stderr_with_hz(4));
            let style =
                ProgressStyle::with_template("{msg}").unwrap_or_else(|_| ProgressStyle::default_bar());
            let bars = pipeline
                .stages
                .iter()
                .map(|stage| {
                    let bar = multi.add(ProgressBar::new(0));
                    bar.set_style(style.clone());
                    bar.set_message(format!("[{}] starting", stage.name));
                    bar
                })
                .collect();
            (multi, std::cell::RefCell::new(bars), style)
        });
        let progress = progress.map(|p| {
            let bar = multi.as_ref().map(|(multi, _, _)| {
                let bar = multi.add(ProgressBar::new(p.total));
                let template = format!(
                    "{} [{{bar:40}}] {{pos}}/{{len}} ({{percent}}%, eta {{eta}})",
                    p.label
                );
                if let Ok(style) = ProgressStyle::with_template(&template) {
                    bar.set_style(style.progress_chars("=> "));
                }
                bar
            });
            (p.clone(), bar)
        });
        StatusView {
            mode,
            multi,
            progress,
        }
    }

    /// Updates the progress bar (or line) from the stage's published count.
    pub(super) fn progress(&self, published: Option<u64>) -> Option<String> {
        let (p, bar) = self.progress.as_ref()?;
        let done = published.unwrap_or(0).min(p.total);
        if let Some(bar) = bar {
            bar.set_position(done);
            return None;
        }
        let percent = (done * 100).checked_div(p.total).unwrap_or(100);
        Some(format!("{} {done}/{} ({percent}%)", p.label, p.total))
    }

    /// A message of the launcher's own, on stderr.
    pub(super) fn note(&self, message: &str) {
        let line = format!("[sarex] {message}");
        match &self.multi {
            Some((multi, _, _)) => multi.suspend(|| eprintln!("{line}")),
            None => eprintln!("{line}"),
        }
    }

    /// Children's lines, each to the stream it came from.
    pub(super) fn lines(&self, lines: &[(bool, String)]) {
        if lines.is_empty() {
            return;
        }
        let print = || {
            let mut stdout = std::io::stdout().lock();
            let mut stderr = std::io::stderr().lock();
            for (is_err, line) in lines {
                let _ = if *is_err {
                    writeln!(stderr, "{line}")
                } else {
                    writeln!(stdout, "{line}")
                };
            }
            let _ = stdout.flush();
        };
        match &self.multi {
            Some((multi, _, _)) => multi.suspend(print),
            None => print(),
        }
    }

    /// Shows the status lines; returns when to show them next.
    pub(super) fn status(&self, lines: &[String]) -> Duration {
        match (&self.multi, self.mode) {
            (Some((multi, bars, style)), _) => {
                let mut bars = bars.borrow_mut();
                while bars.len() < lines.len() {
                    let bar = multi.add(ProgressBar::new(0));
                    bar.set_style(style.clone());
                    bars.push(bar);
                }
                for (bar, line) in bars.iter().zip(lines) {
                    bar.set_message(line.clone());
                }
                LIVE_STATUS_PERIOD
            }
            (None, StatusMode::Headless) => {
                let mut stdout = std::io::stdout().lock();
                for line in lines {
                    let _ = writeln!(stdout, "[sarex] status {line}");
                }
                HEADLESS_STATUS_PERIOD
            }
            _ => HEADLESS_STATUS_PERIOD,
        }
    }

    /// Removes the status area.
    pub(super) fn finish(&self) {
        if let Some((multi, bars, _)) = &self.multi {
            for bar in bars
                .borrow()
                .iter()
                .chain(self.progress.iter().filter_map(|(_, b)| b.as_ref()))
            {
                bar.finish_and_clear();
            }
            let _ = multi.clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::launch::report::StageState;

    #[test]
    fn the_status_line_shows_the_stats_or_dashes() {
        let mut s = Slot::for_test(0, "x", &[]);
        s.name = "policy".into();
        s.state = StageState::Running;
        s.restarts = 2;
        let stats = StageStats {
            rate_hz: 9.96,
            latency_p50_ns: 3_250_000,
            latency_p99_ns: 12_000_000,
            dropped: 4,
            ..StageStats::default()
        };
        assert_eq!(
            status_line(&s, Some(&stats)),
            "[policy] running       10.0 Hz  latency p50     3.2 ms  p99    12.0 ms  drops     4  restarts 2"
        );
        assert_eq!(
            status_line(&s, None),
            "[policy] running          - Hz  latency p50       - ms  p99       - ms  drops     -  restarts 2"
        );
    }
}
