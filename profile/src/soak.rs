//! A soak's figures: what a long run of a pipeline used, sampled at fixed intervals (every
//! stage's resident memory and open file descriptors, the run's shared memory, the samples
//! lost and the end-to-end latency over each interval), the verdict on them ([`judge`]), a
//! table and a plot ([`plot`]).
//!
//! It reads nothing itself: the caller samples the processes and the profiler (see
//! `sarex_attach::soak`).

use std::fmt::{self, Write as _};
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::canvas::{FONT, Figure, OKABE_ITO, draw_error, render};
use crate::plot::PlotError;

/// One stage process at one sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessSample {
    /// The stage.
    pub stage: String,
    /// Its process id then (a restart changes it).
    pub pid: u32,
    /// Resident set size, KiB (`VmRSS`).
    pub rss_kib: u64,
    /// Open file descriptors.
    pub fds: u64,
    /// The 99th percentile of its processing time (ns) over the interval, from the samples'
    /// traces (0: it published nothing in the interval).
    #[serde(default)]
    pub processing_p99_ns: u64,
}

/// Everything sampled at one instant, and the end-to-end latency over the interval before it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoakSample {
    /// Seconds since the run started.
    pub at_s: f64,
    /// Every stage's process, in file order (a stage whose process was not found is left out).
    pub processes: Vec<ProcessSample>,
    /// Bytes of shared memory the run's files under `/dev/shm` hold (allocated, not nominal).
    pub shm_bytes: u64,
    /// Those files.
    pub shm_files: u64,
    /// Samples lost so far, on every topic and stage input.
    pub dropped: u64,
    /// Actions later than the frame period so far.
    pub late: u64,
    /// Actions in the interval.
    pub actions: u64,
    /// End-to-end latency (ns) over the interval: median, 99th percentile, maximum (0 without
    /// an action in it).
    pub e2e_p50_ns: u64,
    /// See [`SoakSample::e2e_p50_ns`].
    pub e2e_p99_ns: u64,
    /// See [`SoakSample::e2e_p50_ns`].
    pub e2e_max_ns: u64,
}

impl SoakSample {
    /// The summed resident memory of the stages, KiB.
    pub fn rss_kib(&self) -> u64 {
        self.processes.iter().map(|p| p.rss_kib).sum()
    }

    /// The summed open file descriptors of the stages.
    pub fn fds(&self) -> u64 {
        self.processes.iter().map(|p| p.fds).sum()
    }
}

/// What a soak must show: the bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SoakCriterion {
    /// Largest growth of any stage's resident memory, and of the run's shared memory, from the
    /// first sample to the last, as a fraction of the first.
    pub max_rss_growth: f64,
    /// Largest distance of an interval's p99 from the median of the intervals' p99s, as a
    /// fraction of that median, over the intervals after the first (the start-up's).
    pub max_p99_spread: f64,
}

impl Default for SoakCriterion {
    fn default() -> Self {
        SoakCriterion {
            max_rss_growth: 0.01,
            max_p99_spread: 0.20,
        }
    }
}

/// The verdict on a soak.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SoakVerdict {
    /// Per stage, its resident memory's growth from the first sample to the last (fraction);
    /// `None` for a stage restarted in between (another process: growth means nothing).
    pub rss_growth: Vec<(String, Option<f64>)>,
    /// The median interval p99 (ns).
    pub p99_median_ns: u64,
    /// The largest distance of an interval's p99 from that median, as a fraction of it.
    pub p99_spread: f64,
    /// Samples lost over the run.
    pub dropped: u64,
    /// Growth of the open file descriptors and of the shared memory, first sample to last.
    pub fds_growth: i64,
    /// See [`SoakVerdict::fds_growth`] (bytes).
    pub shm_growth: i64,
    /// What failed, in words (empty: the soak passed).
    pub failures: Vec<String>,
}

impl SoakVerdict {
    /// Whether every bound held.
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

/// Judges `samples` (in time order) against `criterion`: resident and shared memory from the
/// first sample (taken after the first interval, so start-up allocation is not growth) to the
/// last, no sample lost, every interval's p99 after the first (the start-up's) within the
/// spread of their median, and file descriptors not growing. At least two samples are needed.
pub fn judge(samples: &[SoakSample], criterion: SoakCriterion) -> SoakVerdict {
    let mut failures = Vec::new();
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return SoakVerdict {
            rss_growth: Vec::new(),
            p99_median_ns: 0,
            p99_spread: 0.0,
            dropped: 0,
            fds_growth: 0,
            shm_growth: 0,
            failures: vec!["no sample was taken".into()],
        };
    };
    if samples.len() < 2 {
        failures.push("one sample only: a soak needs two to compare".into());
    }
    let rss_growth: Vec<(String, Option<f64>)> = first
        .processes
        .iter()
        .map(|start| {
            let end = last.processes.iter().find(|p| p.stage == start.stage);
            let growth = end
                .filter(|end| end.pid == start.pid && start.rss_kib > 0)
                .map(|end| (end.rss_kib as f64 - start.rss_kib as f64) / start.rss_kib as f64);
            (start.stage.clone(), growth)
        })
        .collect();
    for (stage, growth) in &rss_growth {
        match growth {
            Some(g) if *g >= criterion.max_rss_growth => failures.push(format!(
                "`{stage}`'s resident memory grew {:.2} % (bound {:.2} %)",
                g * 100.0,
                criterion.max_rss_growth * 100.0
            )),
            Some(_) => {}
            None => failures.push(format!(
                "`{stage}` was restarted (or not found at the end): its memory cannot be compared"
            )),
        }
    }
    // (the first interval holds the start-up, cold solves and all: its tail is the pipeline
    // benchmark's to measure; stability is judged after it, as memory growth is)
    let steady = &samples[1.min(samples.len())..];
    let mut p99s: Vec<u64> = steady
        .iter()
        .filter(|s| s.actions > 0)
        .map(|s| s.e2e_p99_ns)
        .collect();
    p99s.sort_unstable();
    let p99_median_ns = p99s.get(p99s.len() / 2).copied().unwrap_or(0);
    let p99_spread = if p99_median_ns == 0 {
        0.0
    } else {
        p99s.iter()
            .map(|&p| (p as f64 - p99_median_ns as f64).abs() / p99_median_ns as f64)
            .fold(0.0, f64::max)
    };
    if p99s.len() < steady.len() {
        failures.push(format!(
            "{} of {} intervals after the first had no action",
            steady.len() - p99s.len(),
            steady.len()
        ));
    }
    if p99_spread > criterion.max_p99_spread {
        failures.push(format!(
            "an interval's end-to-end p99 is {:.0} % from their median {:.2} ms (bound {:.0} %)",
            p99_spread * 100.0,
            p99_median_ns as f64 / 1e6,
            criterion.max_p99_spread * 100.0
        ));
    }
    if last.dropped > 0 {
        failures.push(format!("{} samples lost", last.dropped));
    }
    let fds_growth = last.fds() as i64 - first.fds() as i64;
    if fds_growth > 0 {
        failures.push(format!("{fds_growth} more open file descriptors at the end"));
    }
    // (a page touched for the first time by a sample slot is no leak: shared memory may grow
    // as much as resident memory may)
    let shm_growth = last.shm_bytes as i64 - first.shm_bytes as i64;
    if shm_growth as f64 > criterion.max_rss_growth * first.shm_bytes as f64 {
        failures.push(format!(
            "{shm_growth} more bytes of shared memory at the end ({:.2} %)",
            shm_growth as f64 * 100.0 / first.shm_bytes.max(1) as f64
        ));
    }
    SoakVerdict {
        rss_growth,
        p99_median_ns,
        p99_spread,
        dropped: last.dropped,
        fds_growth,
        shm_growth,
        failures,
    }
}

/// The samples as a markdown table: one row per sample, the stages' resident memory (MiB)
/// in file order, then file descriptors, shared memory, losses and latency.
pub struct SoakTable<'a>(pub &'a [SoakSample]);

impl fmt::Display for SoakTable<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let stages: Vec<&str> = self
            .0
            .first()
            .map(|s| s.processes.iter().map(|p| p.stage.as_str()).collect())
            .unwrap_or_default();
        let mut head = String::from("| min |");
        for stage in &stages {
            let _ = write!(head, " {stage} RSS MiB |");
        }
        head.push_str(
            " fds | shm MiB | lost | late | actions | e2e p50 ms | p99 ms | max ms | slowest stage, p99 ms |",
        );
        writeln!(f, "{head}")?;
        writeln!(f, "|{}", "---|".repeat(stages.len() + 10))?;
        let ms = |ns: u64| ns as f64 / 1e6;
        for s in self.0 {
            write!(f, "| {:.2} |", s.at_s / 60.0)?;
            for stage in &stages {
                match s.processes.iter().find(|p| p.stage == *stage) {
                    Some(p) => write!(f, " {:.2} |", p.rss_kib as f64 / 1024.0)?,
                    None => write!(f, " - |")?,
                }
            }
            let slowest = s
                .processes
                .iter()
                .max_by_key(|p| p.processing_p99_ns)
                .filter(|p| p.processing_p99_ns > 0)
                .map_or_else(
                    || "-".to_owned(),
                    |p| format!("{} {:.2}", p.stage, ms(p.processing_p99_ns)),
                );
            writeln!(
                f,
                " {} | {:.2} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {slowest} |",
                s.fds(),
                s.shm_bytes as f64 / (1024.0 * 1024.0),
                s.dropped,
                s.late,
                s.actions,
                ms(s.e2e_p50_ns),
                ms(s.e2e_p99_ns),
                ms(s.e2e_max_ns)
            )?;
        }
        Ok(())
    }
}

const WIDTH: u32 = 1200;
const PANEL_HEIGHT: u32 = 250;

struct SoakFigure<'a> {
    samples: &'a [SoakSample],
    title: String,
}

/// One line of a panel.
struct Line {
    label: String,
    points: Vec<(f64, f64)>,
}

impl Figure for SoakFigure<'_> {
    type Error = PlotError;

    fn size(&self) -> (u32, u32) {
        (WIDTH, 40 + 5 * PANEL_HEIGHT)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(draw_error)?;
        let (title, body) = root.split_vertically(40);
        title
            .draw_text(&self.title, &(FONT, 20).into_text_style(&title), (12, 10))
            .map_err(draw_error)?;
        let panels = body.split_evenly((5, 1));
        let minutes = |s: &SoakSample| s.at_s / 60.0;
        let stages: Vec<String> = self
            .samples
            .first()
            .map(|s| s.processes.iter().map(|p| p.stage.clone()).collect())
            .unwrap_or_default();
        // One line per stage of `value` of its process at each sample.
        let per_stage = |value: fn(&ProcessSample) -> f64| -> Vec<Line> {
            stages
                .iter()
                .map(|stage| Line {
                    label: stage.clone(),
                    points: self
                        .samples
                        .iter()
                        .filter_map(|s| {
                            let p = s.processes.iter().find(|p| p.stage == *stage)?;
                            Some((minutes(s), value(p)))
                        })
                        .collect(),
                })
                .collect()
        };
        let rss = per_stage(|p| p.rss_kib as f64 / 1024.0);
        panel(&panels[0], "resident memory per stage (MiB)", &rss)?;
        // (the axis is the p99s' with room: a maximum far above it, one stall, is drawn at the
        // top and named in the caption rather than flattening the rest)
        let with_actions = || self.samples.iter().filter(|s| s.actions > 0);
        let top_ms = with_actions()
            .map(|s| s.e2e_p99_ns as f64 / 1e6)
            .fold(0.0, f64::max)
            * 2.0;
        let clipped: Vec<String> = with_actions()
            .filter(|s| s.e2e_max_ns as f64 / 1e6 > top_ms)
            .map(|s| format!("{:.1} ms at {:.1} min", s.e2e_max_ns as f64 / 1e6, minutes(s)))
            .collect();
        let latency = [("max", 2usize), ("p99", 1), ("p50", 0)].map(|(label, which)| Line {
            label: label.to_owned(),
            points: with_actions()
                .map(|s| {
                    let ns = [s.e2e_p50_ns, s.e2e_p99_ns, s.e2e_max_ns][which];
                    (minutes(s), (ns as f64 / 1e6).min(top_ms))
                })
                .collect(),
        });
        let title = match clipped.is_empty() {
            true => "end to end over each interval (ms)".to_owned(),
            false => format!(
                "end to end over each interval (ms); max above the axis, drawn at its top: {}",
                clipped.join(", ")
            ),
        };
        panel(&panels[1], &title, &latency)?;
        let processing = per_stage(|p| p.processing_p99_ns as f64 / 1e6);
        panel(
            &panels[2],
            "processing p99 per stage over each interval (ms)",
            &processing,
        )?;
        let fds = per_stage(|p| p.fds as f64);
        panel(&panels[3], "open file descriptors per stage", &fds)?;
        let shared = [
            Line {
                label: "/dev/shm MiB".into(),
                points: self
                    .samples
                    .iter()
                    .map(|s| (minutes(s), s.shm_bytes as f64 / (1024.0 * 1024.0)))
                    .collect(),
            },
            Line {
                label: "samples lost".into(),
                points: self
                    .samples
                    .iter()
                    .map(|s| (minutes(s), s.dropped as f64))
                    .collect(),
            },
        ];
        panel(&panels[4], "the run's shared memory, samples lost", &shared)
    }
}

/// One panel of lines against minutes, y from 0 to 10 % above the largest value.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    lines: &[Line],
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let points = || lines.iter().flat_map(|l| l.points.iter());
    let x_max = points().map(|p| p.0).fold(0.0, f64::max).max(1e-3);
    let y_max = points().map(|p| p.1).fold(0.0, f64::max).max(1e-3) * 1.1;
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 16))
        .margin(10)
        .margin_right(24)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, 0.0..y_max)
        .map_err(draw_error)?;
    chart
        .configure_mesh()
        .x_desc("minutes")
        .label_style((FONT, 12))
        .light_line_style(WHITE)
        .bold_line_style(RGBColor(225, 225, 225))
        .draw()
        .map_err(draw_error)?;
    for (i, line) in lines.iter().enumerate() {
        let color = OKABE_ITO[i % OKABE_ITO.len()];
        chart
            .draw_series(std::iter::once(PathElement::new(
                line.points.clone(),
                color.stroke_width(2),
            )))
            .map_err(draw_error)?
            .label(line.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
        chart
            .draw_series(line.points.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(draw_error)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(200, 200, 200))
        .label_font((FONT, 12))
        .draw()
        .map_err(draw_error)?;
    Ok(())
}

/// Draws `samples` to `path` (SVG or PNG by its extension), titled `title`: five panels over
/// minutes — each stage's resident memory; the end-to-end p50, p99 and max of each interval;
/// each stage's processing p99 over each interval; each stage's open file descriptors; the
/// run's shared memory and the samples lost.
pub fn plot(samples: &[SoakSample], title: &str, path: &Path) -> Result<(), PlotError> {
    render(
        &SoakFigure {
            samples,
            title: title.to_owned(),
        },
        path,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(at_s: f64, rss: [u64; 2], pids: [u32; 2], p99_ms: f64, dropped: u64) -> SoakSample {
        SoakSample {
            at_s,
            processes: ["sensor", "policy"]
                .iter()
                .zip(rss.iter().zip(pids))
                .map(|(stage, (&rss_kib, pid))| ProcessSample {
                    stage: (*stage).to_owned(),
                    pid,
                    rss_kib,
                    fds: 10,
                    processing_p99_ns: u64::from(pid) * 1_000_000,
                })
                .collect(),
            shm_bytes: 1 << 20,
            shm_files: 40,
            dropped,
            late: 0,
            actions: 1800,
            e2e_p50_ns: 2_000_000,
            e2e_p99_ns: (p99_ms * 1e6) as u64,
            e2e_max_ns: 9_000_000,
        }
    }

    #[test]
    fn a_steady_soak_passes_and_each_bound_fails_on_its_own() {
        // (the first interval, the start-up's, has a p99 four times the others': not judged)
        let steady = [
            sample(60.0, [10_000, 20_000], [1, 2], 20.0, 0),
            sample(120.0, [10_020, 20_000], [1, 2], 5.0, 0),
            sample(180.0, [10_050, 20_000], [1, 2], 5.5, 0),
            sample(240.0, [10_090, 20_100], [1, 2], 4.6, 0),
        ];
        let verdict = judge(&steady, SoakCriterion::default());
        assert!(verdict.passed(), "{:?}", verdict.failures);
        // growth 90/10000 and 100/20000
        assert!((verdict.rss_growth[0].1.unwrap() - 0.009).abs() < 1e-12);
        assert!((verdict.rss_growth[1].1.unwrap() - 0.005).abs() < 1e-12);
        // median p99 5.0 ms; the farthest is 5.5 (10 %)
        assert_eq!(verdict.p99_median_ns, 5_000_000);
        assert!((verdict.p99_spread - 0.1).abs() < 1e-9);

        let mut leaking = steady.clone();
        leaking[3].processes[0].rss_kib = 10_100; // exactly 1 %: not below the bound
        assert_eq!(judge(&leaking, SoakCriterion::default()).failures.len(), 1);

        let mut restarted = steady.clone();
        restarted[3].processes[1].pid = 7;
        let failures = judge(&restarted, SoakCriterion::default()).failures;
        assert!(failures[0].contains("`policy` was restarted"), "{failures:?}");

        let mut spiky = steady.clone();
        spiky[2].e2e_p99_ns = 6_100_000; // 22 % above the median 5.0
        assert_eq!(judge(&spiky, SoakCriterion::default()).failures.len(), 1);

        let mut lossy = steady.clone();
        lossy[3].dropped = 3;
        assert_eq!(
            judge(&lossy, SoakCriterion::default()).failures,
            vec!["3 samples lost".to_owned()]
        );

        let mut fd_leak = steady.clone();
        fd_leak[3].processes[0].fds = 11;
        assert_eq!(judge(&fd_leak, SoakCriterion::default()).fds_growth, 1);
        assert_eq!(judge(&fd_leak, SoakCriterion::default()).failures.len(), 1);

        // one page more of 1 MiB (0.4 %) passes; 1 % does not
        let mut paged = steady.clone();
        paged[3].shm_bytes += 4096;
        assert!(judge(&paged, SoakCriterion::default()).passed());
        paged[3].shm_bytes = (1 << 20) + 10_486;
        assert_eq!(judge(&paged, SoakCriterion::default()).failures.len(), 1);
        assert_eq!(judge(&[], SoakCriterion::default()).failures.len(), 1);
    }

    #[test]
    fn the_table_has_a_column_per_stage_and_a_row_per_sample() {
        let samples = [
            sample(60.0, [10_240, 20_480], [1, 2], 5.0, 0),
            sample(120.0, [10_240, 20_480], [1, 2], 5.0, 0),
        ];
        let table = SoakTable(&samples).to_string();
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 4);
        assert!(lines[0].starts_with("| min | sensor RSS MiB | policy RSS MiB | fds |"));
        assert_eq!(lines[0].matches('|').count(), lines[1].matches('|').count());
        assert_eq!(
            lines[2],
            "| 1.00 | 10.00 | 20.00 | 20 | 1.00 | 0 | 0 | 1800 | 2.00 | 5.00 | 9.00 | policy 2.00 |"
        );
    }
}
