//! Plots of the latency distributions: SVG or PNG.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::canvas::{FONT, Figure, draw_error, render};
use crate::profiler::{Profiler, Series};
use crate::report::Stats;

/// Width of a plot, pixels.
pub const PLOT_WIDTH: u32 = 1400;
/// Height of one row of panels, pixels (a plot is this times its rows, plus a title).
pub const PLOT_HEIGHT_PER_PANEL: u32 = 230;
const TITLE_HEIGHT: u32 = 40;
const BINS_PER_DECADE: f64 = 10.0;

const QUEUEING: RGBColor = RGBColor(230, 159, 0);
const PROCESSING: RGBColor = RGBColor(0, 114, 178);
const TRANSPORT: RGBColor = RGBColor(0, 158, 115);
const END_TO_END: RGBColor = RGBColor(170, 51, 119);
const MAX_MARKER: RGBColor = RGBColor(120, 120, 120);

/// Why [`Profiler::plot`] failed.
pub use crate::canvas::CanvasError as PlotError;

/// One panel: a distribution.
struct Panel<'a> {
    title: String,
    color: RGBColor,
    series: &'a Series,
}

/// The panels, as rows: two per row for stages and hops, one for end to end.
fn panel_rows(profiler: &Profiler) -> Vec<Vec<Panel<'_>>> {
    let mut rows = Vec::new();
    for (index, stage) in profiler.stage_series() {
        let name = profiler.stage_name(index);
        rows.push(vec![
            Panel {
                title: format!("{name}: queueing"),
                color: QUEUEING,
                series: &stage.queueing,
            },
            Panel {
                title: format!("{name}: processing"),
                color: PROCESSING,
                series: &stage.processing,
            },
        ]);
    }
    let mut hops = profiler.hop_series().map(|((from, to), series)| Panel {
        title: format!(
            "{} → {}: transport",
            profiler.stage_name(from),
            profiler.stage_name(to)
        ),
        color: TRANSPORT,
        series,
    });
    while let Some(first) = hops.next() {
        let mut row = vec![first];
        row.extend(hops.next());
        rows.push(row);
    }
    for topic in profiler.end_to_end_topics() {
        if let Some(series) = profiler.end_to_end_series(topic) {
            rows.push(vec![Panel {
                title: format!("{topic}: end to end"),
                color: END_TO_END,
                series,
            }]);
        }
    }
    rows
}

fn to_ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// The common x range (ms) of all panels: whole decades around the smallest non-zero and the
/// largest value.
fn x_range(rows: &[Vec<Panel<'_>>]) -> (f64, f64) {
    let mut smallest = f64::INFINITY;
    let mut largest: f64 = 0.0;
    for panel in rows.iter().flatten() {
        let stats = panel.series.stats();
        if stats.count == 0 {
            continue;
        }
        largest = largest.max(to_ms(stats.max_ns));
        if let Some(v) = panel
            .series
            .histogram
            .iter_recorded()
            .map(|v| v.value_iterated_to())
            .find(|&v| v > 0)
        {
            smallest = smallest.min(to_ms(v));
        }
    }
    if !smallest.is_finite() || largest <= 0.0 {
        return (1e-3, 1e2);
    }
    let lo = 10f64.powf(smallest.log10().floor());
    let hi = 10f64.powf(largest.log10().ceil()).max(lo * 10.0);
    (lo, hi)
}

/// Log-spaced bins over `lo..hi` (ms), each `(from, to, percent of the samples)`; values
/// below `lo` (zeros) count in the first bin, values above `hi` in the last.
fn bins(series: &Series, lo: f64, hi: f64) -> Vec<(f64, f64, f64)> {
    let n = ((hi / lo).log10() * BINS_PER_DECADE).round().max(1.0) as usize;
    let edge = |i: usize| lo * 10f64.powf(i as f64 / BINS_PER_DECADE);
    let mut counts = vec![0u64; n];
    let mut total = 0u64;
    for value in series.histogram.iter_recorded() {
        let ms = to_ms(value.value_iterated_to()).max(lo);
        let index = ((ms / lo).log10() * BINS_PER_DECADE).floor().max(0.0) as usize;
        counts[index.min(n - 1)] += value.count_at_value();
        total += value.count_at_value();
    }
    let total = total.max(1) as f64;
    counts
        .iter()
        .enumerate()
        .map(|(i, &c)| (edge(i), edge(i + 1), 100.0 * c as f64 / total))
        .collect()
}

fn axis_label(ms: f64) -> String {
    if ms >= 1.0 {
        format!("{ms:.0}")
    } else {
        let decimals = (-ms.log10()).ceil().max(0.0) as usize;
        format!("{ms:.decimals$}")
    }
}

fn caption(title: &str, series: &Series, stats: &Stats) -> String {
    if stats.count == 0 {
        return format!("{title}: no samples");
    }
    let mut caption = format!(
        "{title}   n {}   p50 {:.3}   p99 {:.3}   max {:.3} ms",
        stats.count,
        to_ms(stats.p50_ns),
        to_ms(stats.p99_ns),
        to_ms(stats.max_ns)
    );
    let zeros = series.histogram.count_at(0);
    if zeros > 0 {
        caption.push_str(&format!("   ({zeros} zeros)"));
    }
    caption
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel<'_>,
    (lo, hi): (f64, f64),
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let stats = panel.series.stats();
    let bins = bins(panel.series, lo, hi);
    let top = bins.iter().map(|b| b.2).fold(0.0, f64::max).max(1.0) * 1.15;
    let mut chart = ChartBuilder::on(area)
        .caption(caption(&panel.title, panel.series, &stats), (FONT, 15))
        .margin(6)
        .margin_right(18)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d((lo..hi).log_scale(), 0.0..top)
        .map_err(draw_error)?;
    chart
        .configure_mesh()
        .x_desc("latency (ms, log scale)")
        .y_desc("% of samples")
        .x_label_formatter(&|v| axis_label(*v))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .y_labels(5)
        .label_style((FONT, 12))
        .axis_desc_style((FONT, 12))
        .light_line_style(WHITE)
        .draw()
        .map_err(draw_error)?;
    chart
        .draw_series(
            bins.iter()
                .filter(|b| b.2 > 0.0)
                .map(|&(from, to, pct)| Rectangle::new([(from, 0.0), (to, pct)], panel.color.filled())),
        )
        .map_err(draw_error)?;
    if stats.count > 0 {
        for (value, color) in [
            (stats.p50_ns, BLACK),
            (stats.p99_ns, RED),
            (stats.max_ns, MAX_MARKER),
        ] {
            let x = to_ms(value).clamp(lo, hi);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x, 0.0), (x, top)],
                    color.stroke_width(2),
                )))
                .map_err(draw_error)?;
        }
    }
    Ok(())
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, profiler: &Profiler) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let rows = panel_rows(profiler);
    let range = x_range(&rows);
    root.fill(&WHITE).map_err(draw_error)?;
    let report = profiler.report();
    let end_to_end_samples: u64 = report.end_to_end.iter().map(|r| r.latency.count).sum();
    let title = format!(
        "SAREx latency profile: {end_to_end_samples} end-to-end samples, {} dropped, {} late   \
         (lines: black p50, red p99, grey max)",
        report.dropped, report.late
    );
    let body = root.titled(&title, (FONT, 20)).map_err(draw_error)?;
    if rows.is_empty() {
        body.draw_text(
            "no samples observed",
            &(FONT, 16).into_text_style(&body),
            (20, 20),
        )
        .map_err(draw_error)?;
        return root.present().map_err(draw_error);
    }
    let areas = body.split_evenly((rows.len(), 1));
    for (row, area) in rows.iter().zip(&areas) {
        let columns = if row.len() == 1 { 1 } else { 2 };
        for (panel, cell) in row.iter().zip(area.split_evenly((1, columns))) {
            draw_panel(&cell, panel, range)?;
        }
    }
    root.present().map_err(draw_error)
}

/// The latency figure of a profiler, for [`render`].
struct Latency<'a>(&'a Profiler);

impl Figure for Latency<'_> {
    type Error = PlotError;

    fn size(&self) -> (u32, u32) {
        let rows = panel_rows(self.0).len().max(1) as u32;
        (PLOT_WIDTH, TITLE_HEIGHT + rows * PLOT_HEIGHT_PER_PANEL)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        draw(root.clone(), self.0)
    }
}

impl Profiler {
    /// Draws the latency distributions to `path`, SVG or PNG by its extension: a histogram
    /// (percent of samples in log-spaced bins, 10 a decade, on a common log-scale latency
    /// axis in ms; zeros counted in the first bin and noted in the caption) with lines at p50 (black), p99 (red) and max (grey), for each stage's queueing and processing
    /// (side by side), each hop's transport, and each end-to-end topic. The image is
    /// [`PLOT_WIDTH`] wide and [`PLOT_HEIGHT_PER_PANEL`] high per row of panels. Text uses an
    /// embedded DejaVu Sans, so no system font is needed.
    ///
    /// The file is written whole or not at all (a temporary file renamed into place).
    pub fn plot(&self, path: &Path) -> Result<(), PlotError> {
        render(&Latency(self), path)
    }
}
