//! Plots of object search, SVG or PNG by the file's extension: the success rate and SPL per
//! policy with their 95 % intervals ([`results`]), and one episode on its map ([`episode_view`]
//! of an [`EpisodeView`], from an in-process episode or a recording).
//!
//! Text uses an embedded DejaVu Sans (the `dejavu` crate), so no system font is needed, and
//! PNGs are encoded with the `png` crate from plotters' RGB buffer.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use sarex_profile::canvas::{CanvasError, FONT, Figure, draw_error, render};

use crate::episode::{Episode, Outcome, Trace};
use crate::explore::Row;
use crate::view::{Cell, EpisodeView};

/// Policy colours (Okabe & Ito's colour-blind-safe palette, yellow left out, a lilac, and
/// lighter shades for the static-basis variants), in row order: ten, one per policy
/// `sarex eval explore` knows.
const PALETTE: [RGBColor; 10] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(128, 206, 178),
    RGBColor(204, 121, 167),
    RGBColor(232, 188, 211),
    RGBColor(86, 180, 233),
    RGBColor(213, 94, 0),
    RGBColor(110, 110, 110),
    RGBColor(150, 110, 200),
];

const WALL: RGBColor = RGBColor(70, 70, 70);
const FURNITURE: RGBColor = RGBColor(150, 124, 98);
const UNKNOWN: RGBColor = RGBColor(200, 200, 200);
const FREE: RGBColor = RGBColor(242, 242, 242);
const LOOKED: RGBColor = RGBColor(196, 222, 242);
const BELIEF: RGBColor = RGBColor(120, 40, 170);
const PATH: RGBColor = RGBColor(0, 70, 200);
const OBJECT: RGBColor = RGBColor(95, 95, 95);
const FOUND: RGBColor = RGBColor(0, 150, 60);
const DECLARED: RGBColor = RGBColor(215, 25, 28);
const MISSED: RGBColor = RGBColor(240, 140, 0);
/// A target declared absent that is not in the world (or whose truth is unknown).
const ABSENT: RGBColor = RGBColor(90, 90, 110);

/// Why a plot could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// One of the trace's per-cell maps does not have one value per cell of its map.
    #[error("the trace's {what} has {len} values, but its map has {cells} cells")]
    Shape {
        /// Which map (`occupied`, `looked`, or `belief of <class>`).
        what: String,
        /// Values it has.
        len: usize,
        /// Cells of the map (width · height).
        cells: usize,
    },
    /// The episode's path leaves the trace's map.
    #[error("the episode's path visits cell {cell}, outside the trace's {cells}-cell map")]
    OutsideMap {
        /// The cell index.
        cell: usize,
        /// Cells of the map.
        cells: usize,
    },
    /// Drawing or writing the file failed.
    #[error(transparent)]
    Canvas(#[from] CanvasError),
}

fn font(size: u32) -> FontDesc<'static> {
    (FONT, size).into_font()
}

fn bold(size: u32) -> FontDesc<'static> {
    // (not `font(size).style(Bold)`: that keeps the regular face's glyphs)
    FontDesc::new(FontFamily::Name(FONT), f64::from(size), FontStyle::Bold)
}

// ---------------------------------------------------------------------------------------
// Results: success rate and SPL per policy.

/// Height of the results plot, pixels.
const RESULTS_HEIGHT: u32 = 560;
/// Height of the results plot's two title lines, pixels.
const RESULTS_HEADER: u32 = 64;
/// Width of one policy's column in one panel, pixels.
const RESULTS_COLUMN: u32 = 110;
/// Top of both panels' y range: headroom above 1 for the value labels (ticks stop at 1).
const RESULTS_TOP: f64 = 1.1;

struct Results<'a> {
    rows: &'a [Row],
}

impl Results<'_> {
    fn title(&self) -> String {
        let least = self.rows.iter().map(|r| r.episodes).min().unwrap_or(0);
        let most = self.rows.iter().map(|r| r.episodes).max().unwrap_or(0);
        let episodes = if least == most {
            format!("{most} episodes")
        } else {
            format!("{least}–{most} episodes")
        };
        format!(
            "SAREx object search: {episodes} per policy, {} policies",
            self.rows.len()
        )
    }
}

impl Figure for Results<'_> {
    type Error = PlotError;

    fn size(&self) -> (u32, u32) {
        let n = self.rows.len().max(1) as u32;
        ((2 * (90 + n * RESULTS_COLUMN)).max(900), RESULTS_HEIGHT)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(draw_error)?;
        let (header, body) = root.split_vertically(RESULTS_HEADER);
        let (width, _) = header.dim_in_pixel();
        let centre = Pos::new(HPos::Center, VPos::Top);
        header
            .draw_text(
                &self.title(),
                &bold(20).into_text_style(&header).pos(centre),
                (width as i32 / 2, 10),
            )
            .map_err(draw_error)?;
        header
            .draw_text(
                "bar: estimate over the same seeds; whisker: 95 % interval \
                 (Wilson for the success rate, percentile bootstrap for SPL)",
                &font(14).into_text_style(&header).pos(centre),
                (width as i32 / 2, 38),
            )
            .map_err(draw_error)?;
        if self.rows.is_empty() {
            body.draw_text("no policies", &font(16).into_text_style(&body), (20, 20))
                .map_err(draw_error)?;
            return Ok(());
        }
        let panels = body.split_evenly((1, 2));
        let success: Vec<(f64, (f64, f64))> = self
            .rows
            .iter()
            .map(|r| (r.success_rate, r.success_interval))
            .collect();
        let spl: Vec<(f64, (f64, f64))> = self.rows.iter().map(|r| (r.spl, r.spl_interval)).collect();
        self.panel(root, &panels[0], "success rate", &success)?;
        self.panel(root, &panels[1], "SPL (success weighted by path length)", &spl)
    }
}

impl Results<'_> {
    /// One panel: a bar per policy at `values[i].0` with a whisker over `values[i].1`.
    fn panel<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        area: &DrawingArea<DB, Shift>,
        title: &str,
        values: &[(f64, (f64, f64))],
    ) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        let n = self.rows.len();
        let mut chart = ChartBuilder::on(area)
            .caption(title, font(17))
            .margin(10)
            .margin_right(20)
            .x_label_area_size(34)
            .y_label_area_size(48)
            .build_cartesian_2d(-0.5..n as f64 - 0.5, 0.0..RESULTS_TOP)
            .map_err(draw_error)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_labels(6)
            .y_label_formatter(&|v| {
                if *v <= 1.0 + 1e-9 {
                    format!("{v:.1}")
                } else {
                    String::new()
                }
            })
            .label_style(font(13))
            .light_line_style(WHITE)
            .bold_line_style(RGBColor(225, 225, 225))
            .draw()
            .map_err(draw_error)?;
        // Bars 0.6 of a column wide, 60 pixels at most.
        let (plot_px, _) = chart.plotting_area().dim_in_pixel();
        let half_bar = 0.3_f64.min(30.0 * n as f64 / f64::from(plot_px.max(1)));
        let clamp = |v: f64| if v.is_finite() { v.clamp(0.0, 1.0) } else { 0.0 };
        for (i, (row, &(value, (lo, hi)))) in self.rows.iter().zip(values).enumerate() {
            let x = i as f64;
            let color = PALETTE[i % PALETTE.len()];
            let (value, lo, hi) = (clamp(value), clamp(lo), clamp(hi));
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x - half_bar, 0.0), (x + half_bar, value)],
                    color.filled(),
                )))
                .map_err(draw_error)?;
            let whisker = BLACK.stroke_width(2);
            chart
                .draw_series(std::iter::once(PathElement::new(vec![(x, lo), (x, hi)], whisker)))
                .map_err(draw_error)?;
            for end in [lo, hi] {
                let (px, py) = chart.backend_coord(&(x, end));
                root.draw(&PathElement::new(vec![(px - 8, py), (px + 8, py)], whisker))
                    .map_err(draw_error)?;
            }
            let (px, py) = chart.backend_coord(&(x, hi));
            root.draw(&Text::new(
                format!("{value:.2}"),
                (px, py - 6),
                bold(13)
                    .into_text_style(root)
                    .pos(Pos::new(HPos::Center, VPos::Bottom)),
            ))
            .map_err(draw_error)?;
            let (px, py) = chart.backend_coord(&(x, 0.0));
            root.draw(&Text::new(
                row.policy.clone(),
                (px, py + 8),
                font(14)
                    .into_text_style(root)
                    .pos(Pos::new(HPos::Center, VPos::Top)),
            ))
            .map_err(draw_error)?;
        }
        Ok(())
    }
}

/// Draws the success rate and SPL of each row to `path`, SVG or PNG by its extension: two
/// panels side by side, a bar per policy (one colour per policy, the same in both) with a
/// whisker over its 95 % interval ([`Row::success_interval`], [`Row::spl_interval`]), y from
/// 0 to 1 with the estimate printed above each whisker, and the episode count in the title.
/// The image is 560 pixels high and 180 + 220 per policy wide (900 at least).
///
/// The file is written whole or not at all (a temporary file renamed into place).
pub fn results(rows: &[Row], path: &Path) -> Result<(), PlotError> {
    render(&Results { rows }, path)
}

// ---------------------------------------------------------------------------------------
// One episode on its map.

/// The longest side of the map, pixels (a cell is this over the longer side, 2..=40).
const MAP_SIDE: u32 = 720;
const MAP_MARGIN: u32 = 10;
const MAP_X_LABELS: u32 = 44;
const MAP_Y_LABELS: u32 = 54;
const LEGEND_WIDTH: u32 = 400;
const LINE: u32 = 20;
/// Characters of a legend note per line (13-pixel text in the legend's width).
const NOTE_CHARS: usize = 50;

struct EpisodePlot<'a> {
    view: &'a EpisodeView,
    cell_px: u32,
    /// The caption's lines (the view's title; then the targets).
    caption: Vec<String>,
    /// The legend's entries.
    legend: Vec<(Swatch, String)>,
    /// Per cell: whether it lies in a piece of furniture's footprint.
    furniture: Vec<bool>,
}

/// What a legend entry shows beside its text.
#[derive(Debug, Clone, Copy)]
enum Swatch {
    Fill(RGBColor),
    Gradient(RGBColor),
    Line(RGBColor),
    Start,
    End,
    Dot(RGBColor),
    Ring(RGBColor),
    Cross(RGBColor),
    /// No swatch: a bold heading.
    Heading,
    /// No swatch: a plain line.
    Note,
}

fn outcome_color(outcome: Outcome) -> RGBColor {
    match outcome {
        Outcome::Found => FOUND,
        Outcome::Absent => ABSENT,
        Outcome::FalseAbsent => DECLARED,
        Outcome::Missed => MISSED,
    }
}

fn target_swatch(outcome: Outcome) -> Swatch {
    match outcome {
        Outcome::Absent | Outcome::FalseAbsent => Swatch::Ring(outcome_color(outcome)),
        outcome => Swatch::Dot(outcome_color(outcome)),
    }
}

/// `text` in lines of at most `width` characters, broken at spaces.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for word in text.split_whitespace() {
        let line = lines.last_mut().expect("a line");
        if !line.is_empty() && line.chars().count() + 1 + word.chars().count() > width {
            lines.push(word.to_owned());
        } else {
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(word);
        }
    }
    lines
}

/// Width of the map's part of an episode plot, pixels: margins, y labels and the cells.
fn map_width_px(view: &EpisodeView, cell_px: u32) -> u32 {
    2 * MAP_MARGIN + MAP_Y_LABELS + view.width.max(1) as u32 * cell_px
}

impl<'a> EpisodePlot<'a> {
    fn new(view: &'a EpisodeView) -> Result<Self, PlotError> {
        let cells = view.width * view.height;
        let check = |what: &str, len: usize| {
            if len == cells {
                Ok(())
            } else {
                Err(PlotError::Shape {
                    what: what.to_owned(),
                    len,
                    cells,
                })
            }
        };
        check("map", view.cells.len())?;
        if let Some(looked) = &view.looked {
            check("looked", looked.len())?;
        }
        for (class, belief) in &view.beliefs {
            check(&format!("belief of {class}"), belief.len())?;
        }
        if let Some(&cell) = view.path.iter().find(|&&c| c >= cells) {
            return Err(PlotError::OutsideMap { cell, cells });
        }
        let side = view.width.max(view.height).max(1) as u32;
        let cell_px = (MAP_SIDE / side).clamp(2, 40);

        let mut caption = vec![view.title.clone()];
        if view.targets.is_empty() {
            caption.push("targets: none chosen".to_owned());
        } else {
            // (wrapped at about 8 pixels a character, so that four targets fit too)
            let room = (map_width_px(view, cell_px) + LEGEND_WIDTH - 24) as usize / 8;
            let mut line = "targets:".to_owned();
            for (i, target) in view.targets.iter().enumerate() {
                let text = target.describe() + if i + 1 < view.targets.len() { ";" } else { "" };
                if line.chars().count() + 1 + text.chars().count() > room && line.len() > "targets:".len() {
                    caption.push(std::mem::replace(&mut line, "  ".to_owned()));
                }
                line.push(' ');
                line.push_str(&text);
            }
            caption.push(line);
        }

        // Furniture: the cells whose centre lies in a footprint.
        let res = view.resolution_m;
        let footprints = view.furniture.as_deref().unwrap_or_default();
        let furniture: Vec<bool> = (0..cells)
            .map(|s| {
                let x = ((s % view.width.max(1)) as f64 + 0.5) * res;
                let y = ((s / view.width.max(1)) as f64 + 0.5) * res;
                footprints
                    .iter()
                    .any(|(_, [x0, y0, x1, y1])| (*x0..*x1).contains(&x) && (*y0..*y1).contains(&y))
            })
            .collect();

        let truth = view.objects.is_some();
        let mut legend = Vec::new();
        if view.furniture.is_some() {
            legend.push((Swatch::Fill(WALL), "wall".to_owned()));
            legend.push((Swatch::Fill(FURNITURE), "furniture".to_owned()));
        } else {
            legend.push((Swatch::Fill(WALL), "occupied (walls and furniture)".to_owned()));
        }
        legend.push((Swatch::Fill(FREE), "free".to_owned()));
        if view.cells.contains(&Cell::Unknown) {
            legend.push((Swatch::Fill(UNKNOWN), "not observed".to_owned()));
        }
        if view.looked.is_some() {
            legend.push((Swatch::Fill(LOOKED), "free, looked at by the camera".to_owned()));
        }
        match view.beliefs.first() {
            Some((class, _)) => legend.push((
                Swatch::Gradient(BELIEF),
                format!("belief over {class}'s cell, low → high"),
            )),
            None if view.looked.is_some() => {
                legend.push((Swatch::Note, "(no open target at the end: no belief)".to_owned()));
            }
            None => {}
        }
        legend.extend([
            (
                Swatch::Line(PATH),
                format!("robot's path ({} frames)", view.path.len()),
            ),
            (Swatch::Start, "start".to_owned()),
            (Swatch::End, "end".to_owned()),
        ]);
        if truth {
            legend.extend([
                (Swatch::Dot(OBJECT), "object (not a target)".to_owned()),
                (Swatch::Dot(FOUND), "target found".to_owned()),
                (Swatch::Cross(FOUND), "where it was detected".to_owned()),
                (
                    Swatch::Ring(DECLARED),
                    "target declared absent, but present".to_owned(),
                ),
                (
                    Swatch::Ring(ABSENT),
                    "target declared absent, rightly (not in the world)".to_owned(),
                ),
                (Swatch::Dot(MISSED), "target missed".to_owned()),
            ]);
        } else {
            legend.push((
                Swatch::Cross(FOUND),
                "target found, where it was detected".to_owned(),
            ));
        }
        legend.push((Swatch::Heading, "targets".to_owned()));
        for target in &view.targets {
            legend.push((target_swatch(target.outcome), target.describe()));
        }
        if !view.notes.is_empty() {
            legend.push((Swatch::Heading, "not shown".to_owned()));
            for note in &view.notes {
                legend.extend(wrap(note, NOTE_CHARS).into_iter().map(|l| (Swatch::Note, l)));
            }
        }
        legend.extend([
            (Swatch::Heading, "axes".to_owned()),
            (
                Swatch::Note,
                "x runs right along columns, y down along".to_owned(),
            ),
            (
                Swatch::Note,
                "rows: row 0 is at the top, as in an image".to_owned(),
            ),
        ]);
        Ok(EpisodePlot {
            view,
            cell_px,
            caption,
            legend,
            furniture,
        })
    }

    fn map_px(&self) -> (u32, u32) {
        (
            self.view.width.max(1) as u32 * self.cell_px,
            self.view.height.max(1) as u32 * self.cell_px,
        )
    }

    /// Height of the map's part: margins, x labels and the cells.
    fn map_height_px(&self) -> u32 {
        2 * MAP_MARGIN + MAP_X_LABELS + self.map_px().1
    }

    fn header_px(&self) -> u32 {
        12 + LINE * self.caption.len() as u32
    }

    /// The colour of cell `s`: walls dark, furniture brown, unobserved grey; free light,
    /// tinted when looked at, then shaded towards [`BELIEF`] by the first belief over its
    /// largest free value.
    fn cell_color(&self, s: usize, belief: Option<(&[f64], f64)>) -> RGBColor {
        match self.view.cells[s] {
            Cell::Occupied if self.furniture[s] => return FURNITURE,
            Cell::Occupied => return WALL,
            Cell::Unknown => return UNKNOWN,
            Cell::Free => {}
        }
        let looked = self.view.looked.as_ref().is_some_and(|l| l[s]);
        let base = if looked { LOOKED } else { FREE };
        match belief {
            Some((values, top)) if top > 0.0 && values[s] > 0.0 => {
                // (quantised to 32 levels, so runs of equal cells merge into one rectangle)
                let t = ((values[s] / top).clamp(0.0, 1.0) * 32.0).round() / 32.0;
                mix(base, BELIEF, 0.85 * t)
            }
            _ => base,
        }
    }
}

/// `a` moved a share `t` (0..1) of the way to `b`.
fn mix(a: RGBColor, b: RGBColor, t: f64) -> RGBColor {
    let channel = |x: u8, y: u8| (f64::from(x) + (f64::from(y) - f64::from(x)) * t).round() as u8;
    RGBColor(channel(a.0, b.0), channel(a.1, b.1), channel(a.2, b.2))
}

/// A cross (×) of half-size `r` at `(x, y)`, drawn over a white one so it shows on any cell.
fn cross<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    (x, y): (i32, i32),
    r: i32,
    color: RGBColor,
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    for (style, grow) in [(WHITE.stroke_width(4), 1), (color.stroke_width(2), 0)] {
        let r = r + grow;
        area.draw(&PathElement::new(vec![(x - r, y - r), (x + r, y + r)], style))
            .and_then(|()| area.draw(&PathElement::new(vec![(x - r, y + r), (x + r, y - r)], style)))
            .map_err(draw_error)?;
    }
    Ok(())
}

/// A label's box, pixels: left, top, right, bottom.
type Bounds = (i32, i32, i32, i32);

fn overlap(a: Bounds, b: Bounds) -> i64 {
    let w = (a.2.min(b.2) - a.0.max(b.0)).max(0);
    let h = (a.3.min(b.3) - a.1.max(b.1)).max(0);
    i64::from(w) * i64::from(h)
}

/// Where to put a `w`×`h` label beside a dot of radius `r` at `(x, y)`: the first of eight
/// places around it, then eight farther out, that overlaps nothing in `taken` and stays
/// inside `inside`; else the place that overlaps least. Returns the box and whether it is a
/// far place (which gets a leader line).
fn place_label(
    (x, y): (i32, i32),
    r: i32,
    (w, h): (i32, i32),
    taken: &[Bounds],
    inside: Bounds,
) -> (Bounds, bool) {
    let mut best: Option<(i64, Bounds, bool)> = None;
    for ring in 0..3 {
        let d = r + 3 + ring * (h + 2);
        let places = [
            (x + d, y - h / 2),
            (x - d - w, y - h / 2),
            (x - w / 2, y - d - h),
            (x - w / 2, y + d),
            (x + d, y - d - h / 2),
            (x + d, y + d - h / 2),
            (x - d - w, y - d - h / 2),
            (x - d - w, y + d - h / 2),
        ];
        for (left, top) in places {
            let bounds = (left, top, left + w, top + h);
            let outside = i64::from((inside.0 - bounds.0).max(0) + (bounds.2 - inside.2).max(0))
                * i64::from(h)
                + i64::from((inside.1 - bounds.1).max(0) + (bounds.3 - inside.3).max(0)) * i64::from(w);
            let cost = taken.iter().map(|&t| overlap(bounds, t)).sum::<i64>() + 4 * outside;
            if cost == 0 {
                return (bounds, ring > 0);
            }
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, bounds, ring > 0));
            }
        }
    }
    best.map_or(((x, y, x + w, y + h), false), |b| (b.1, b.2))
}

impl Figure for EpisodePlot<'_> {
    type Error = PlotError;

    fn size(&self) -> (u32, u32) {
        let legend_height = 10 + LINE * self.legend.len() as u32 + 10;
        (
            map_width_px(self.view, self.cell_px) + LEGEND_WIDTH,
            self.header_px() + self.map_height_px().max(legend_height),
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        let view = self.view;
        root.fill(&WHITE).map_err(draw_error)?;
        let (header, body) = root.split_vertically(self.header_px());
        for (i, line) in self.caption.iter().enumerate() {
            let style = if i == 0 { bold(15) } else { font(14) };
            header
                .draw_text(
                    line,
                    &style.into_text_style(&header),
                    (12, 8 + LINE as i32 * i as i32),
                )
                .map_err(draw_error)?;
        }
        let (map_w, map_h) = self.map_px();
        let map_width = map_width_px(view, self.cell_px);
        let (map_area, legend_area) = body.split_horizontally(map_width);
        // (exactly the map's height, so that cells stay square when the legend is taller)
        let map_area = map_area.shrink((0, 0), (map_width, self.map_height_px()));
        let res = view.resolution_m;
        let (width_m, height_m) = (view.width as f64 * res, view.height as f64 * res);
        // y runs down, so that row 0 is at the top as in an image.
        let mut chart = ChartBuilder::on(&map_area)
            .margin(MAP_MARGIN)
            .x_label_area_size(MAP_X_LABELS)
            .y_label_area_size(MAP_Y_LABELS)
            .build_cartesian_2d(0.0..width_m, height_m..0.0)
            .map_err(draw_error)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (m), along columns →")
            .y_desc("y (m), along rows ↓")
            .label_style(font(12))
            .axis_desc_style(font(13))
            .draw()
            .map_err(draw_error)?;

        // Cells, one rectangle per run of equal colour in a row.
        let belief = view.beliefs.first().map(|(_, values)| {
            let top = values
                .iter()
                .zip(&view.cells)
                .filter(|&(v, &c)| c == Cell::Free && v.is_finite())
                .map(|(&v, _)| v)
                .fold(0.0, f64::max);
            (values.as_slice(), top)
        });
        let mut runs = Vec::new();
        for row in 0..view.height {
            let mut col = 0;
            while col < view.width {
                let color = self.cell_color(row * view.width + col, belief);
                let start = col;
                while col < view.width && self.cell_color(row * view.width + col, belief) == color {
                    col += 1;
                }
                runs.push(Rectangle::new(
                    [
                        (start as f64 * res, row as f64 * res),
                        (col as f64 * res, (row + 1) as f64 * res),
                    ],
                    color.filled(),
                ));
            }
        }
        chart.draw_series(runs).map_err(draw_error)?;

        // The path, start and end.
        let centre = |cell: usize| {
            (
                ((cell % view.width.max(1)) as f64 + 0.5) * res,
                ((cell / view.width.max(1)) as f64 + 0.5) * res,
            )
        };
        let mut points: Vec<(f64, f64)> = view.path.iter().map(|&c| centre(c)).collect();
        points.dedup();
        let px = |p: (f64, f64)| chart.backend_coord(&p);
        let marker = (self.cell_px as i32 / 2).clamp(5, 9);
        let mut taken: Vec<Bounds> = Vec::new();
        if let (Some(&first), Some(&last)) = (points.first(), points.last()) {
            // One element per step, each drawn once: a thick polyline's joins spike where the
            // robot turns back.
            let mut steps: Vec<((i32, i32), (i32, i32))> = points
                .windows(2)
                .map(|w| {
                    let (a, b) = (px(w[0]), px(w[1]));
                    if a <= b { (a, b) } else { (b, a) }
                })
                .collect();
            steps.sort_unstable();
            steps.dedup();
            for (a, b) in steps {
                root.draw(&PathElement::new(vec![a, b], PATH.stroke_width(3)))
                    .map_err(draw_error)?;
            }
            let (sx, sy) = px(first);
            let (ex, ey) = px(last);
            root.draw(&Circle::new((sx, sy), marker, WHITE.filled()))
                .map_err(draw_error)?;
            root.draw(&Circle::new((sx, sy), marker, PATH.stroke_width(3)))
                .map_err(draw_error)?;
            root.draw(&Rectangle::new(
                [(ex - marker, ey - marker), (ex + marker, ey + marker)],
                PATH.filled(),
            ))
            .map_err(draw_error)?;
            taken.push((sx - marker, sy - marker, sx + marker, sy + marker));
            taken.push((ex - marker, ey - marker, ex + marker, ey + marker));
        }

        // Objects: targets first, so that their labels get the best places; then a cross
        // where each found target was detected (labelled when no object shows the class).
        let target_of = |class: &str| view.targets.iter().find(|t| t.class == class);
        let mut objects: Vec<(&str, (i32, i32), Option<Outcome>)> = view
            .objects
            .iter()
            .flatten()
            .map(|(class, p)| {
                (
                    class.as_str(),
                    px((p[0], p[1])),
                    target_of(class).map(|t| t.outcome),
                )
            })
            .collect();
        objects.sort_by_key(|o| o.2.is_none());
        let dot = |target: bool| if target { 7 } else { 4 };
        for &(_, (x, y), outcome) in &objects {
            let r = dot(outcome.is_some());
            taken.push((x - r, y - r, x + r, y + r));
        }
        let crosses: Vec<(&str, (i32, i32))> = view
            .targets
            .iter()
            .filter_map(|t| Some((t.class.as_str(), px(t.detected_m.map(|p| (p[0], p[1]))?))))
            .collect();
        let arm = 8;
        for &(_, (x, y)) in &crosses {
            taken.push((x - arm, y - arm, x + arm, y + arm));
        }
        let (plot_x, plot_y) = chart.plotting_area().get_base_pixel();
        let inside = (plot_x, plot_y, plot_x + map_w as i32, plot_y + map_h as i32);
        let mut labels: Vec<(&str, (i32, i32), i32, TextStyle<'_>)> = Vec::new();
        // (the crosses first: a detection on its object shows its arms around the dot)
        for &(_, (x, y)) in &crosses {
            cross(root, (x, y), arm, FOUND)?;
        }
        for &(class, (x, y), outcome) in &objects {
            let r = dot(outcome.is_some());
            match outcome {
                None => root.draw(&Circle::new((x, y), r, OBJECT.filled())),
                Some(Outcome::FalseAbsent) => root
                    .draw(&Circle::new((x, y), r, WHITE.filled()))
                    .and_then(|()| root.draw(&Circle::new((x, y), r, DECLARED.stroke_width(3)))),
                Some(o) => root
                    .draw(&Circle::new((x, y), r, outcome_color(o).filled()))
                    .and_then(|()| root.draw(&Circle::new((x, y), r, BLACK.stroke_width(1)))),
            }
            .map_err(draw_error)?;
            let style = match outcome {
                None => font(12).color(&RGBColor(40, 40, 40)),
                Some(o) => bold(13).color(&mix(outcome_color(o), BLACK, 0.35)),
            };
            labels.push((class, (x, y), r, style));
        }
        for &(class, (x, y)) in &crosses {
            if !objects.iter().any(|o| o.0 == class) {
                labels.push((class, (x, y), arm, bold(13).color(&mix(FOUND, BLACK, 0.35))));
            }
        }
        for (class, (x, y), r, style) in labels {
            let (w, h) = root.estimate_text_size(class, &style).map_err(draw_error)?;
            let (bounds, far) = place_label((x, y), r, (w as i32 + 4, h as i32 + 2), &taken, inside);
            taken.push(bounds);
            if far {
                let to = (x.clamp(bounds.0, bounds.2), y.clamp(bounds.1, bounds.3));
                root.draw(&PathElement::new(
                    vec![(x, y), to],
                    RGBColor(90, 90, 90).stroke_width(1),
                ))
                .map_err(draw_error)?;
            }
            // (a white box behind the text keeps it readable over the path and the heat)
            root.draw(&Rectangle::new(
                [(bounds.0, bounds.1), (bounds.2, bounds.3)],
                WHITE.mix(0.8).filled(),
            ))
            .map_err(draw_error)?;
            root.draw(&Text::new(class.to_owned(), (bounds.0 + 2, bounds.1 + 1), style))
                .map_err(draw_error)?;
        }

        self.draw_legend(&legend_area)
    }
}

impl EpisodePlot<'_> {
    fn draw_legend<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), PlotError>
    where
        DB::ErrorType: 'static,
    {
        let x = 10;
        for (i, (swatch, text)) in self.legend.iter().enumerate() {
            let y = 14 + LINE as i32 * i as i32;
            let mid = y + 7;
            let shape = match *swatch {
                Swatch::Fill(c) => area
                    .draw(&Rectangle::new([(x, y), (x + 22, y + 14)], c.filled()))
                    .and_then(|()| {
                        area.draw(&Rectangle::new(
                            [(x, y), (x + 22, y + 14)],
                            RGBColor(150, 150, 150),
                        ))
                    }),
                Swatch::Gradient(c) => (0..22).try_for_each(|k| {
                    area.draw(&Rectangle::new(
                        [(x + k, y), (x + k + 1, y + 14)],
                        mix(FREE, c, 0.85 * f64::from(k) / 21.0).filled(),
                    ))
                }),
                Swatch::Line(c) => area.draw(&PathElement::new(
                    vec![(x, mid), (x + 22, mid)],
                    c.stroke_width(3),
                )),
                Swatch::Start => area
                    .draw(&Circle::new((x + 11, mid), 6, WHITE.filled()))
                    .and_then(|()| area.draw(&Circle::new((x + 11, mid), 6, PATH.stroke_width(3)))),
                Swatch::End => area.draw(&Rectangle::new(
                    [(x + 5, mid - 6), (x + 17, mid + 6)],
                    PATH.filled(),
                )),
                Swatch::Dot(c) => area
                    .draw(&Circle::new((x + 11, mid), 6, c.filled()))
                    .and_then(|()| area.draw(&Circle::new((x + 11, mid), 6, BLACK.stroke_width(1)))),
                Swatch::Ring(c) => area.draw(&Circle::new((x + 11, mid), 6, c.stroke_width(3))),
                Swatch::Cross(c) => {
                    cross(area, (x + 11, mid), 6, c)?;
                    Ok(())
                }
                Swatch::Heading | Swatch::Note => Ok(()),
            };
            shape.map_err(draw_error)?;
            let (style, left) = match swatch {
                Swatch::Heading => (bold(14), x),
                Swatch::Note => (font(13), x),
                _ => (font(13), x + 32),
            };
            area.draw_text(text, &style.into_text_style(area), (left, y))
                .map_err(draw_error)?;
        }
        Ok(())
    }
}

/// Draws one episode to `path`, SVG or PNG by its extension ([`episode_view`] of
/// [`EpisodeView::from_episode`]).
///
/// The file is written whole or not at all (a temporary file renamed into place).
pub fn episode(trace: &Trace, episode: &Episode, path: &Path) -> Result<(), PlotError> {
    episode_view(&EpisodeView::from_episode(trace, episode), path)
}

/// Draws the view of an episode to `path`, SVG or PNG by its extension: the map (walls dark,
/// furniture brown, free cells light, those the camera looked at tinted blue), the first open
/// target's belief ([`EpisodeView::beliefs`]) as a purple heat over the free cells (scaled to
/// its largest free value), every object as a dot with its class (targets larger and coloured
/// by outcome: found green, declared absent though present a red ring, missed orange), a
/// green cross where each found target was detected, and the robot's path from start (open
/// circle) to end (filled square). A caption gives the view's title and each target's outcome
/// and frame; a legend beside the map explains the marks and says what the view could not
/// show ([`EpisodeView::notes`]: no ground truth, no looks).
///
/// Cells are square, 720 pixels over the map's longer side (2 to 40 pixels each). The x axis
/// runs right along columns and the y axis down along rows, both in metres: row 0 is at the
/// top, as in an image.
///
/// The file is written whole or not at all (a temporary file renamed into place).
pub fn episode_view(view: &EpisodeView, path: &Path) -> Result<(), PlotError> {
    render(&EpisodePlot::new(view)?, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::TargetResult;
    use std::path::PathBuf;

    fn rows() -> Vec<Row> {
        let row = |policy: &str, success: f64, spl: f64| Row {
            policy: policy.to_owned(),
            episodes: 6,
            success_rate: success,
            success_interval: ((success - 0.3).max(0.0), (success + 0.2).min(1.0)),
            spl,
            spl_interval: ((spl - 0.1).max(0.0), (spl + 0.15).min(1.0)),
            mean_steps: 120.0,
            targets_found: 3,
            targets_present: 4,
            targets_absent: 2,
            absent_declared: 1,
            false_absent: 0,
            no_targets: 0,
        };
        vec![
            row("lfd", 0.67, 0.41),
            row("frontier", 0.5, 0.22),
            row("oracle", 1.0, 0.93),
        ]
    }

    /// A 6 × 4 map with a wall, a cup (found), a plant (present, missed) and a chair.
    fn trace_and_episode() -> (Trace, Episode) {
        let (width, height) = (6, 4);
        let mut occupied = vec![false; width * height];
        occupied[2 * width + 3] = true;
        occupied[3 * width + 3] = true;
        let mut looked = vec![false; width * height];
        looked[..width].fill(true);
        let belief: Vec<f64> = (0..width * height).map(|s| s as f64 / 24.0).collect();
        let trace = Trace {
            width,
            height,
            resolution_m: 0.5,
            occupied,
            objects: vec![
                ("cup".to_owned(), [0.75, 0.25]),
                ("plant".to_owned(), [2.75, 1.75]),
                ("chair".to_owned(), [1.25, 1.25]),
            ],
            furniture: Vec::new(),
            detected: vec![("cup".to_owned(), [0.8, 0.3])],
            looked,
            beliefs: vec![("plant".to_owned(), belief)],
        };
        let episode = Episode {
            seed: 7,
            steps: 5,
            ended: "step budget",
            actions: Vec::new(),
            path: vec![0, 1, 2, 8, 8, 9],
            objects_in_world: vec!["chair".to_owned(), "cup".to_owned(), "plant".to_owned()],
            targets: vec![
                TargetResult {
                    class: "cup".to_owned(),
                    in_world: true,
                    outcome: Outcome::Found,
                    frame: Some(2),
                },
                TargetResult {
                    class: "plant".to_owned(),
                    in_world: true,
                    outcome: Outcome::Missed,
                    frame: None,
                },
            ],
            concepts: Vec::new(),
            success: false,
            taken_m: 2.0,
            shortest_m: 1.0,
        };
        (trace, episode)
    }

    /// A file name of this test process's own in the temporary directory.
    fn scratch(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("sarex-eval-plot-{}-{name}", std::process::id()))
    }

    /// Decodes the PNG at `path`: width, height and RGB pixels, row-major.
    fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
        let file = std::fs::File::open(path).unwrap();
        let mut reader = png::Decoder::new(std::io::BufReader::new(file))
            .read_info()
            .unwrap();
        let mut pixels = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut pixels).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        (info.width, info.height, pixels)
    }

    fn png_size(path: &Path) -> (u32, u32) {
        let (width, height, _) = decode(path);
        (width, height)
    }

    #[test]
    fn plot_results_svg_names_every_policy() {
        let path = scratch("results.svg");
        results(&rows(), &path).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        for policy in ["lfd", "frontier", "oracle"] {
            assert!(svg.lines().any(|l| l.trim() == policy), "no label {policy}");
        }
        assert!(svg.contains("6 episodes per policy"));
    }

    #[test]
    fn plot_results_png_decodes_at_its_size() {
        let rows = rows();
        let path = scratch("results.png");
        results(&rows, &path).unwrap();
        let size = png_size(&path);
        std::fs::remove_file(&path).unwrap();
        assert_eq!(size, Results { rows: &rows }.size());
        assert_eq!(size, (900, RESULTS_HEIGHT));
    }

    #[test]
    fn plot_episode_svg_names_the_targets() {
        let (trace, episode) = trace_and_episode();
        let path = scratch("episode.svg");
        super::episode(&trace, &episode, &path).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        for class in ["cup", "plant", "chair"] {
            assert!(svg.lines().any(|l| l.trim() == class), "no label {class}");
        }
        assert!(svg.contains("cup: found at frame 2"));
        assert!(svg.contains("seed 7"));
    }

    #[test]
    fn plot_episode_png_decodes_at_its_size_with_square_cells() {
        let (trace, episode) = trace_and_episode();
        let path = scratch("episode.png");
        super::episode(&trace, &episode, &path).unwrap();
        let size = png_size(&path);
        std::fs::remove_file(&path).unwrap();
        let view = EpisodeView::from_episode(&trace, &episode);
        let plot = EpisodePlot::new(&view).unwrap();
        assert_eq!(size, plot.size());
        // 720 px over the longer side (6 cells), clamped to 40 px a cell.
        assert_eq!(plot.cell_px, 40);
        assert_eq!(plot.map_px(), (6 * 40, 4 * 40));
    }

    #[test]
    fn plot_episode_puts_row_0_at_the_top_in_square_cells() {
        let (trace, episode) = trace_and_episode();
        let path = scratch("orientation.png");
        super::episode(&trace, &episode, &path).unwrap();
        let (width, _, pixels) = decode(&path);
        std::fs::remove_file(&path).unwrap();
        let view = EpisodeView::from_episode(&trace, &episode);
        let plot = EpisodePlot::new(&view).unwrap();
        // The centre pixel of cell (col, row): the cells start after the margin and the y
        // labels, below the caption.
        let at = |col: u32, row: u32| {
            let x = MAP_MARGIN + MAP_Y_LABELS + col * 40 + 20;
            let y = plot.header_px() + MAP_MARGIN + row * 40 + 20;
            let i = 3 * (y * width + x) as usize;
            RGBColor(pixels[i], pixels[i + 1], pixels[i + 2])
        };
        // The wall is column 3, rows 2 and 3: the lower half of the map.
        assert_eq!(at(3, 2), WALL);
        assert_eq!(at(3, 3), WALL);
        assert_ne!(at(3, 1), WALL);
        assert_ne!(at(3, 0), WALL);
        // Free cells shade towards the belief's colour as the belief grows (it grows with
        // the cell index, so down the rows): row 3 of column 0 more than row 1.
        let purple = |c: RGBColor| i32::from(c.0) + i32::from(c.2) - 2 * i32::from(c.1);
        assert!(
            purple(at(0, 3)) > purple(at(0, 1)),
            "{:?} {:?}",
            at(0, 3),
            at(0, 1)
        );
    }

    #[test]
    fn plot_episode_caption_wraps_four_targets() {
        let (trace, mut episode) = trace_and_episode();
        for class in ["keyboard", "cutting_board"] {
            episode.targets.push(TargetResult {
                class: class.to_owned(),
                in_world: false,
                outcome: Outcome::Absent,
                frame: Some(123),
            });
        }
        let view = EpisodeView::from_episode(&trace, &episode);
        let plot = EpisodePlot::new(&view).unwrap();
        let room = (plot.size().0 as usize - 24) / 8;
        assert!(plot.caption.len() > 2, "{:?}", plot.caption);
        // (the first line, seed and outcome, is not wrapped)
        let targets = &plot.caption[1..];
        assert!(targets.iter().all(|l| l.chars().count() <= room), "{targets:?}");
        let text = plot.caption.join(" ");
        for class in ["cup", "plant", "keyboard", "cutting_board"] {
            assert!(text.contains(&format!("{class}: ")), "{class} not in {text}");
        }
    }

    #[test]
    fn plot_rejects_a_trace_whose_maps_do_not_fit() {
        let (mut trace, episode) = trace_and_episode();
        trace.looked.pop();
        let error = super::episode(&trace, &episode, &scratch("bad.svg")).unwrap_err();
        assert!(
            matches!(
                error,
                PlotError::Shape {
                    len: 23,
                    cells: 24,
                    ..
                }
            ),
            "{error}"
        );
    }

    #[test]
    fn plot_rejects_other_extensions() {
        let error = results(&rows(), Path::new("table.jpg")).unwrap_err();
        assert!(matches!(
            error,
            PlotError::Canvas(CanvasError::UnsupportedExtension { .. })
        ));
    }
}
