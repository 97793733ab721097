//! What the camera saw: the free cells of a depth frame's view, and the viewpoints of an object
//! (method.md §6, "the free cells the camera saw (inside the field of view and range, not
//! occluded)").
//!
//! # Frames
//!
//! The map frame of [`crate::mdp`] and [`crate::generate::world`]: x along the columns, y
//! along the rows, cell (col, row) centred at origin + ((col + 0.5) · res, (row + 0.5) · res).
//! A yaw turns from +x towards +y; the four headings of a grid robot are those of its last
//! action ([`heading_yaw`]).
//!
//! # From a depth frame
//!
//! The camera's optical axis is horizontal along the yaw, x to the right (map direction
//! (sin yaw, −cos yaw)), y down. Each image column u has one horizontal bearing,
//! yaw − atan((u + 0.5 − cx) / fx). Along it, a pixel with depth d (along the optical axis)
//! lies at horizontal distance d · sqrt(1 + x_n²) and height camera_height − y_n · d. The
//! column is clear up to the nearest pixel above `floor_m` (a wall, furniture or an object);
//! pixels with no return (depth 0) and floor pixels do not stop it. The cells the column saw
//! are the free cells its horizontal ray crosses between `near_m` and the nearer of that
//! distance and `far_m` ([`ViewModel`]). Counting a cell only up to the first obstacle of its
//! column is conservative: an object standing above low furniture can be seen past it, but
//! the cells behind the furniture are not counted as looked at.

use crate::mdp::Action;

/// The map's geometry: size, cell side and where cell (0, 0)'s corner is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridGeometry {
    /// Width (cells).
    pub width: usize,
    /// Height (cells).
    pub height: usize,
    /// Cell side (m).
    pub resolution_m: f64,
    /// Map-frame position (m) of the corner of cell (0, 0).
    pub origin_m: [f64; 2],
}

impl GridGeometry {
    /// The cell containing planar point `p` (m), if on the map.
    pub fn cell_at(&self, p: [f64; 2]) -> Option<usize> {
        // (in cells; on the map exactly when 0 ≤ x < width, where floor(x) = x as usize: no
        // `floor`, which x86-64's baseline makes a libm call, on the rays' hot path)
        let col = (p[0] - self.origin_m[0]) / self.resolution_m;
        let row = (p[1] - self.origin_m[1]) / self.resolution_m;
        if !(col >= 0.0 && row >= 0.0 && col < self.width as f64 && row < self.height as f64) {
            return None;
        }
        Some(row as usize * self.width + col as usize)
    }

    /// Centre (m) of cell `s`.
    pub fn centre(&self, s: usize) -> [f64; 2] {
        let (row, col) = (s / self.width, s % self.width);
        [
            self.origin_m[0] + (col as f64 + 0.5) * self.resolution_m,
            self.origin_m[1] + (row as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.width * self.height
    }
}

/// Where a look counts, and how likely it finds a target that is there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewModel {
    /// Nearer than this (m, horizontal) a target may be below the image's lower edge: cells
    /// there are looked at with `p_near`, and are no viewpoint of an object.
    pub near_m: f64,
    /// Cells farther than this (m) are not counted: the detector needs a target this close.
    pub far_m: f64,
    /// Probability p_d that the detector reports a target standing in a counted cell between
    /// `near_m` and `far_m`.
    pub p_detect: f64,
    /// The same for a cell nearer than `near_m` (the robot's own cell included).
    pub p_near: f64,
    /// The most it is on an obstacle's top (`surface_m`), where the objects standing together
    /// on a table hide one another more often than on the floor.
    pub p_surface: f64,
    /// Points higher than this (m) above the floor stop a column.
    pub floor_m: f64,
    /// How far (m) a look that reaches an obstacle sees across it: the top of furniture
    /// lower than the camera, where objects stand on a table. The obstacle's cells up to this
    /// far past the first one count as seen; 0 counts free cells only.
    pub surface_m: f64,
}

impl Default for ViewModel {
    /// Defaults for the simulator's 320 × 240, 70° camera and its labeller with the adapter's
    /// `min_pixels` = 8 at stride 2, measured on random walks in generated households (seeds
    /// 2000–2029, 150 frames each): of the objects standing in a free cell the look counted,
    /// the adapter reported 0.94, 0.87, 0.96 and 0.98 in the range bins 0.5–1, 1–1.5, 1.5–2
    /// and 2–2.5 m, 0.79 at 2.5–3 m and 0.16–0.32 beyond; 0.62 below 0.5 m; of the small
    /// objects (≤ 8 cm) on a table's top 0.73–0.84 at 0.5–2.5 m (`p_surface`). These are the
    /// flat model; the per-class one (`eval/examples/calibrate.rs`,
    /// `pipelines/models/detector.json`) replaces them where a pipeline names it.
    /// `surface_m` is the depth of the generator's furniture (0.6 m), whose tops (at most
    /// 0.76 m) are below the camera (1 m).
    fn default() -> Self {
        ViewModel {
            near_m: 0.5,
            far_m: 2.5,
            p_detect: 0.9,
            p_near: 0.6,
            p_surface: 0.75,
            floor_m: 0.1,
            surface_m: 0.6,
        }
    }
}

/// A pinhole camera on the robot: intrinsics (pixels) and pose in the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraView {
    /// Image width (pixels).
    pub width: usize,
    /// Image height (pixels).
    pub height: usize,
    /// Focal length along x (pixels).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point x (pixels).
    pub cx: f64,
    /// Principal point y (pixels).
    pub cy: f64,
    /// Camera position x (m).
    pub x_m: f64,
    /// Camera position y (m).
    pub y_m: f64,
    /// Yaw (rad), from +x towards +y.
    pub yaw_rad: f64,
    /// Camera height above the floor (m).
    pub height_m: f64,
}

/// One image column's horizontal ray: its bearing in the map frame and how far it is clear.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColumnRay {
    /// Bearing (rad), from +x towards +y.
    pub bearing_rad: f64,
    /// Horizontal distance (m) to the nearest point above the floor; infinite if none.
    pub clear_m: f64,
}

/// The horizontal rays of every `stride`-th column of a depth image (millimetres along the
/// optical axis, 0 = no return, row-major `width · height`).
///
/// The image is read row by row (the way it is stored), each row's pixels of the chosen
/// columns lowering their column's clear distance; a column's result is the nearest point
/// above `floor_m` whatever the order, since the minimum does not depend on it.
///
/// # Complexity
/// O(pixels / stride).
pub fn column_rays(camera: &CameraView, depth_mm: &[u16], stride: usize, floor_m: f64) -> Vec<ColumnRay> {
    let (w, h) = (camera.width, camera.height);
    let stride = stride.max(1);
    if depth_mm.len() < w * h {
        return Vec::new();
    }
    let xn: Vec<f64> = (0..w)
        .step_by(stride)
        .map(|u| (u as f64 + 0.5 - camera.cx) / camera.fx)
        .collect();
    let stretch: Vec<f64> = xn.iter().map(|x| (1.0 + x * x).sqrt()).collect();
    let mut clear = vec![f64::INFINITY; xn.len()];
    for (v, row) in depth_mm[..w * h].chunks_exact(w.max(1)).enumerate() {
        let yn = (v as f64 + 0.5 - camera.cy) / camera.fy;
        let pixels = row.iter().step_by(stride);
        for ((c, &mm), &stretch) in clear.iter_mut().zip(pixels).zip(&stretch) {
            let d = f64::from(mm) / 1000.0;
            // (no return, or a point on the floor: the column stays as it is)
            if mm != 0 && camera.height_m - yn * d > floor_m {
                *c = c.min(d * stretch);
            }
        }
    }
    xn.iter()
        .zip(clear)
        .map(|(x, clear_m)| ColumnRay {
            bearing_rad: camera.yaw_rad - x.atan(),
            clear_m,
        })
        .collect()
}

/// The cells the rays saw, each once, with its distance (m) from the camera (the nearest
/// sample in it): along each ray, the free cells crossed from the camera up to
/// min(`clear_m`, `view.far_m`), sampled every quarter cell. A ray that reaches an occupied
/// cell there (or within one cell past `clear_m`, where the depth return was the obstacle's
/// edge) also sees the obstacle's cells up to `view.surface_m` past the first, and stops at
/// the next free cell; a ray also stops at an occupied cell the map knows before its depth
/// return (a wall beyond which the return lies). Weigh each by the detection model
/// ([`super::detector::DetectorModel::range_code`]).
///
/// # Complexity
/// O(rays · far_m / resolution) time, O(cells) scratch for the de-duplication.
pub fn seen_cells(
    grid: &GridGeometry,
    free: &[bool],
    from_m: [f64; 2],
    rays: &[ColumnRay],
    view: &ViewModel,
) -> Vec<(usize, f64)> {
    let mut marked = vec![false; grid.cells()];
    let mut seen = Vec::new();
    let step = grid.resolution_m / 4.0;
    for ray in rays {
        let (sin, cos) = ray.bearing_rad.sin_cos();
        let at = |t: f64| grid.cell_at([from_m[0] + t * cos, from_m[1] + t * sin]);
        let end = ray.clear_m.min(view.far_m);
        // The free part, up to the depth return.
        let mut t = 0.0;
        let mut entry = None;
        while t <= end {
            let Some(s) = at(t) else { break };
            if free.get(s) != Some(&true) {
                entry = Some(t);
                break;
            }
            if !marked[s] {
                marked[s] = true;
                seen.push((s, t));
            }
            t += step;
        }
        if view.surface_m <= 0.0 {
            continue;
        }
        // The return was an obstacle's edge: look for it just past the return.
        if entry.is_none() && ray.clear_m <= view.far_m {
            while t <= end + grid.resolution_m {
                match at(t) {
                    Some(s) if free.get(s) == Some(&true) => t += step,
                    Some(_) => {
                        entry = Some(t);
                        break;
                    }
                    None => break,
                }
            }
        }
        // Across the obstacle's top.
        let Some(first) = entry else { continue };
        let mut t = first;
        while t <= (first + view.surface_m).min(view.far_m) {
            let Some(s) = at(t) else { break };
            if free.get(s) == Some(&true) {
                break;
            }
            if !marked[s] {
                marked[s] = true;
                seen.push((s, t));
            }
            t += step;
        }
    }
    seen
}

/// The yaw (rad) a grid robot faces after action `heading` (the sensor bridge's table):
/// forward −π/2, backward π/2, left π, right 0.
pub fn heading_yaw(heading: Action) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    match heading {
        Action::Forward => -FRAC_PI_2,
        Action::Backward => FRAC_PI_2,
        Action::Left => PI,
        Action::Right => 0.0,
    }
}

/// Whether the straight segment from `a` to `b` (m) crosses no opaque cell (`opaque[s]`; a wall
/// taller than the camera, say, where furniture below the camera's height is not: an object
/// standing on or behind a table is seen over it), except the cell containing `b` itself,
/// sampled every quarter cell.
pub fn line_of_sight(grid: &GridGeometry, opaque: &[bool], a: [f64; 2], b: [f64; 2]) -> bool {
    let target = grid.cell_at(b);
    let length = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    let steps = (length / (grid.resolution_m / 4.0)).ceil() as usize;
    (0..=steps).all(|k| {
        let f = if steps == 0 { 0.0 } else { k as f64 / steps as f64 };
        let p = [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
        match grid.cell_at(p) {
            Some(s) => Some(s) == target || opaque.get(s) == Some(&false),
            None => false,
        }
    })
}

/// The viewpoints of an object at planar position `object_m`: every (free cell, heading) from
/// whose centre the object lies within `view.near_m ..= view.far_m`, within `half_fov_rad` of
/// the heading's yaw, and in line of sight past the `opaque` cells ([`line_of_sight`]).
/// Headings are action indices.
///
/// # Complexity
/// O(cells within far_m · far_m / resolution).
pub fn viewpoints(
    grid: &GridGeometry,
    free: &[bool],
    opaque: &[bool],
    object_m: [f64; 2],
    view: &ViewModel,
    half_fov_rad: f64,
) -> Vec<(usize, u8)> {
    let mut out = Vec::new();
    let reach = (view.far_m / grid.resolution_m).ceil() as isize + 1;
    let Some(centre) = grid.cell_at(object_m) else {
        return out;
    };
    let (row0, col0) = ((centre / grid.width) as isize, (centre % grid.width) as isize);
    for row in (row0 - reach).max(0)..=(row0 + reach).min(grid.height as isize - 1) {
        for col in (col0 - reach).max(0)..=(col0 + reach).min(grid.width as isize - 1) {
            let s = row as usize * grid.width + col as usize;
            if !free[s] {
                continue;
            }
            let c = grid.centre(s);
            let (dx, dy) = (object_m[0] - c[0], object_m[1] - c[1]);
            let distance = (dx * dx + dy * dy).sqrt();
            if distance < view.near_m || distance > view.far_m || !line_of_sight(grid, opaque, c, object_m) {
                continue;
            }
            let bearing = dy.atan2(dx);
            for a in Action::ALL {
                let off = angle_difference(bearing, heading_yaw(a));
                if off.abs() <= half_fov_rad {
                    out.push((s, a.index() as u8));
                }
            }
        }
    }
    out
}

/// a − b wrapped to (−π, π].
fn angle_difference(a: f64, b: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let d = (a - b).rem_euclid(TAU);
    if d > PI { d - TAU } else { d }
}

/// For every free cell, the free cells a look from there could see, turning all the way
/// round: those crossed by `rays` evenly spaced horizontal rays from the cell's centre between
/// `near_m` and `far_m`, each ray stopping at the first occupied cell (as [`seen_cells`] does
/// for one frame). Built once per map; [`VisibleSets::sum`] then turns a per-cell map (a
/// belief, the unlooked cells) into what a look from each cell could see of it, so a reward
/// built on it pays for standing where a target can be seen — not for standing on it, nor
/// next to a wall with the belief on its far side.
#[derive(Debug, Clone, PartialEq)]
pub struct VisibleSets {
    /// Per cell, where its runs start in `runs` (one more entry than cells).
    start: Vec<u32>,
    /// Each set as runs of consecutive cell indices `[first, end)`, in order.
    runs: Vec<(u32, u32)>,
}

impl VisibleSets {
    /// The sets of every free cell of `grid`; with `surface_m` > 0 a ray that meets an
    /// occupied cell also holds the obstacle's cells up to `surface_m` past it, as
    /// [`seen_cells`] counts them.
    ///
    /// # Complexity
    /// O(free cells · rays · far_m / resolution) time; O(runs) memory, about
    /// 4 far / resolution runs per free cell in open space.
    pub fn new(
        grid: &GridGeometry,
        free: &[bool],
        near_m: f64,
        far_m: f64,
        surface_m: f64,
        rays: usize,
    ) -> VisibleSets {
        let cells = grid.cells();
        let (w, h) = (grid.width as i64, grid.height as i64);
        // Every cell's centre sits at the same place within its cell, so the cells a ray
        // from a centre crosses are the same (column, row) offsets whatever the cell: walk
        // each ray once, from a centre at the origin, and keep its offsets in order (with the
        // distance of the first sample in each).
        let step = grid.resolution_m / 2.0;
        let rays = rays.max(1);
        let offsets: Vec<Vec<(i64, i64, f64)>> = (0..rays)
            .map(|k| {
                let (sin, cos) = (std::f64::consts::TAU * k as f64 / rays as f64).sin_cos();
                let mut ray: Vec<(i64, i64, f64)> = Vec::new();
                let mut t = step;
                while t <= far_m {
                    let dx = (0.5 + t * cos / grid.resolution_m).floor() as i64;
                    let dy = (0.5 + t * sin / grid.resolution_m).floor() as i64;
                    if ray.last().is_none_or(|last| (last.0, last.1) != (dx, dy)) {
                        ray.push((dx, dy, t));
                    }
                    t += step;
                }
                ray
            })
            .collect();
        // (a cell counts where some sample in it is at least `near_m` away: the last one is)
        let reaches_near =
            |ray: &[(i64, i64, f64)], i: usize| ray.get(i + 1).map_or(far_m, |next| next.2 - step) >= near_m;
        let mut start = Vec::with_capacity(cells + 1);
        let mut runs: Vec<(u32, u32)> = Vec::new();
        let (mut list, mut set) = (Vec::new(), Vec::new());
        let mut mark = vec![u32::MAX; cells];
        for s in 0..cells {
            start.push(runs.len() as u32);
            if free.get(s) != Some(&true) {
                continue;
            }
            let (col, row) = ((s % grid.width) as i64, (s / grid.width) as i64);
            let first = runs.len();
            for ray in &offsets {
                let mut entry: Option<f64> = None;
                for (i, &(dx, dy, t)) in ray.iter().enumerate() {
                    let (c, r) = (col + dx, row + dy);
                    if c < 0 || r < 0 || c >= w || r >= h {
                        break;
                    }
                    let cell = (r * w + c) as usize;
                    match (free[cell], entry) {
                        (true, None) => {}
                        (true, Some(_)) => break,
                        (false, None) if surface_m > 0.0 => entry = Some(t),
                        (false, None) => break,
                        (false, Some(first)) if t > first + surface_m => break,
                        (false, Some(_)) => {}
                    }
                    if reaches_near(ray, i) && mark[cell] != s as u32 {
                        mark[cell] = s as u32;
                        list.push(cell as u32);
                    }
                }
            }
            // As runs of consecutive indices: a disc of r cells' radius is about 2r runs
            // rather than π r² cells, and a sum over a run is a difference of prefix sums.
            set.clear();
            set.append(&mut list);
            set.sort_unstable();
            for &c in &set {
                let extends = runs.len() > first && runs.last().is_some_and(|run| run.1 == c);
                match runs.last_mut() {
                    Some(run) if extends => run.1 = c + 1,
                    _ => runs.push((c, c + 1)),
                }
            }
        }
        start.push(runs.len() as u32);
        VisibleSets { start, runs }
    }

    /// The number of cells the sets are over.
    pub fn cells(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    /// The cells a look from `s` could see, in increasing order.
    pub fn of(&self, s: usize) -> Vec<u32> {
        self.runs_of(s).iter().flat_map(|&(a, b)| a..b).collect()
    }

    fn runs_of(&self, s: usize) -> &[(u32, u32)] {
        match (self.start.get(s), self.start.get(s + 1)) {
            (Some(&a), Some(&b)) => &self.runs[a as usize..b as usize],
            _ => &[],
        }
    }

    /// Per cell s, Σ `values` over the cells a look from s could see (0 at occupied cells);
    /// `values` shorter than the grid counts as 0 beyond its end.
    ///
    /// # Complexity
    /// O(cells + runs): one prefix sum, then a difference of it per run.
    pub fn sum(&self, values: &[f64]) -> Vec<f64> {
        let cells = self.cells();
        let mut prefix = Vec::with_capacity(cells + 1);
        let mut total = 0.0;
        prefix.push(0.0);
        for c in 0..cells {
            total += values.get(c).copied().unwrap_or(0.0);
            prefix.push(total);
        }
        (0..cells)
            .map(|s| {
                self.runs_of(s)
                    .iter()
                    .map(|&(a, b)| prefix[b as usize] - prefix[a as usize])
                    .sum()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn open_grid(w: usize, h: usize) -> (GridGeometry, Vec<bool>) {
        (
            GridGeometry {
                width: w,
                height: h,
                resolution_m: 0.5,
                origin_m: [0.0, 0.0],
            },
            vec![true; w * h],
        )
    }

    #[test]
    fn a_ray_sees_the_free_cells_up_to_the_nearer_of_clear_and_far() {
        let (grid, free) = open_grid(10, 3);
        let view = ViewModel {
            near_m: 0.5,
            far_m: 3.0,
            p_detect: 0.8,
            p_near: 0.5,
            p_surface: 0.5,
            floor_m: 0.1,
            surface_m: 0.0,
        };
        // From the centre of cell (0, 1) along +x: the robot's own cell 10, then cells
        // (1..=6, 1) up to 3.0 m.
        let from = grid.centre(10);
        let ray = ColumnRay {
            bearing_rad: 0.0,
            clear_m: f64::INFINITY,
        };
        let cells: Vec<usize> = seen_cells(&grid, &free, from, &[ray], &view)
            .iter()
            .map(|c| c.0)
            .collect();
        assert_eq!(cells, vec![10, 11, 12, 13, 14, 15, 16]);
        // An obstacle return at 1.6 m (x = 1.85 m, in cell col 3) stops it there.
        let short = ColumnRay { clear_m: 1.6, ..ray };
        let cells: Vec<usize> = seen_cells(&grid, &free, from, &[short], &view)
            .iter()
            .map(|c| c.0)
            .collect();
        assert_eq!(cells, vec![10, 11, 12, 13]);
        // An occupied cell of the map stops it too.
        let mut walled = free.clone();
        walled[13] = false;
        let cells: Vec<usize> = seen_cells(&grid, &walled, from, &[ray], &view)
            .iter()
            .map(|c| c.0)
            .collect();
        assert_eq!(cells, vec![10, 11, 12]);
    }

    #[test]
    fn a_ray_that_reaches_furniture_sees_its_top_up_to_surface_m() {
        let (grid, mut free) = open_grid(12, 3);
        // A table two cells (1 m) deep at columns 4 and 5 of row 1, free floor behind it.
        free[12 + 4] = false;
        free[12 + 5] = false;
        let view = ViewModel {
            near_m: 0.5,
            far_m: 4.0,
            surface_m: 0.6,
            ..ViewModel::default()
        };
        let from = grid.centre(12);
        let cells = |clear_m: f64, view: &ViewModel| -> Vec<usize> {
            let ray = ColumnRay {
                bearing_rad: 0.0,
                clear_m,
            };
            seen_cells(&grid, &free, from, &[ray], view)
                .iter()
                .map(|c| c.0)
                .collect()
        };
        // The depth return is the table's edge at x = 2.0 m (1.75 m from the camera): the
        // floor up to it, then the table's cells up to 0.6 m past its edge (x ≤ 2.6 m: both),
        // and not the floor behind it.
        assert_eq!(cells(1.75, &view), vec![12, 13, 14, 15, 16, 17]);
        // A return a little short of the edge (the depth's rounding) finds the edge too.
        assert_eq!(cells(1.6, &view), vec![12, 13, 14, 15, 16, 17]);
        // A shallower surface: only the first of the two table cells.
        let shallow = ViewModel {
            surface_m: 0.3,
            ..view
        };
        assert_eq!(cells(1.75, &shallow), vec![12, 13, 14, 15, 16]);
        // Without it, the floor only; and a return well before the table (a chair at 1 m)
        // sees no table at all.
        let off = ViewModel {
            surface_m: 0.0,
            ..view
        };
        assert_eq!(cells(1.75, &off), vec![12, 13, 14, 15]);
        assert_eq!(cells(1.0, &view), vec![12, 13, 14]);
        // The visible sets agree: from cell 12, the table cells within 0.6 m of the edge, not
        // the floor beyond.
        let sets = VisibleSets::new(&grid, &free, 0.0, 4.0, 0.6, 720);
        let from_12 = sets.of(12);
        assert!(from_12.contains(&16) && from_12.contains(&17));
        assert!(!from_12.contains(&18) && !from_12.contains(&19));
        let without = VisibleSets::new(&grid, &free, 0.0, 4.0, 0.0, 720);
        assert!(!without.of(12).contains(&16));
    }

    /// The rays as first written: each column read top to bottom.
    fn column_rays_by_column(
        camera: &CameraView,
        depth_mm: &[u16],
        stride: usize,
        floor_m: f64,
    ) -> Vec<ColumnRay> {
        let (w, h) = (camera.width, camera.height);
        (0..w)
            .step_by(stride.max(1))
            .map(|u| {
                let xn = (u as f64 + 0.5 - camera.cx) / camera.fx;
                let stretch = (1.0 + xn * xn).sqrt();
                let mut clear = f64::INFINITY;
                for v in 0..h {
                    let mm = depth_mm[v * w + u];
                    if mm == 0 {
                        continue;
                    }
                    let d = f64::from(mm) / 1000.0;
                    let yn = (v as f64 + 0.5 - camera.cy) / camera.fy;
                    if camera.height_m - yn * d > floor_m {
                        clear = clear.min(d * stretch);
                    }
                }
                ColumnRay {
                    bearing_rad: camera.yaw_rad - xn.atan(),
                    clear_m: clear,
                }
            })
            .collect()
    }

    #[test]
    fn column_rays_read_by_rows_are_the_columns_read_one_by_one() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for (w, h) in [(320usize, 240usize), (17, 9), (1, 5), (6, 1)] {
            let camera = CameraView {
                width: w,
                height: h,
                fx: 0.7 * w as f64,
                fy: 0.7 * w as f64,
                cx: w as f64 / 2.0,
                cy: h as f64 / 2.0,
                x_m: 1.0,
                y_m: 2.0,
                yaw_rad: 0.3,
                height_m: 1.0,
            };
            // returns from 0.3 to 6 m, a fifth of the pixels without one
            let depth: Vec<u16> = (0..w * h)
                .map(|_| {
                    if rng.random_bool(0.2) {
                        0
                    } else {
                        rng.random_range(300..6000)
                    }
                })
                .collect();
            for stride in [1, 2, 3, 8] {
                let rows = column_rays(&camera, &depth, stride, 0.1);
                let columns = column_rays_by_column(&camera, &depth, stride, 0.1);
                assert_eq!(rows.len(), columns.len(), "{w} × {h}, stride {stride}");
                for (a, b) in rows.iter().zip(&columns) {
                    assert_eq!(a.bearing_rad.to_bits(), b.bearing_rad.to_bits());
                    assert_eq!(
                        a.clear_m.to_bits(),
                        b.clear_m.to_bits(),
                        "{w} × {h}, stride {stride}"
                    );
                }
            }
        }
        let camera = CameraView {
            width: 4,
            height: 3,
            fx: 2.0,
            fy: 2.0,
            cx: 2.0,
            cy: 1.5,
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
            height_m: 1.0,
        };
        assert!(
            column_rays(&camera, &[0; 11], 1, 0.1).is_empty(),
            "a short image has no rays"
        );
    }

    #[test]
    fn cell_at_is_the_floor_of_the_position_in_cells() {
        let grid = GridGeometry {
            width: 7,
            height: 5,
            resolution_m: 0.125,
            origin_m: [-0.3, 0.2],
        };
        let by_floor = |p: [f64; 2]| {
            let col = ((p[0] - grid.origin_m[0]) / grid.resolution_m).floor();
            let row = ((p[1] - grid.origin_m[1]) / grid.resolution_m).floor();
            (col >= 0.0 && row >= 0.0 && col < 7.0 && row < 5.0).then(|| row as usize * 7 + col as usize)
        };
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut points: Vec<[f64; 2]> = (0..100_000)
            .map(|_| [rng.random_range(-0.6..1.3), rng.random_range(-0.1..1.0)])
            .collect();
        // every cell edge, a hair either side, and what is not a position
        for k in -2..=9 {
            for e in [-1e-12, 0.0, 1e-12] {
                let x = grid.origin_m[0] + f64::from(k) * grid.resolution_m + e;
                let y = grid.origin_m[1] + f64::from(k) * grid.resolution_m + e;
                points.extend([[x, 0.4], [0.1, y], [x, y]]);
            }
        }
        points.extend([
            [f64::NAN, 0.4],
            [0.1, f64::INFINITY],
            [f64::NEG_INFINITY, 0.4],
            [-0.0, 0.2],
        ]);
        for p in points {
            assert_eq!(grid.cell_at(p), by_floor(p), "{p:?}");
        }
    }

    #[test]
    fn column_rays_stop_at_the_first_point_above_the_floor() {
        // A 3 × 4 image, camera 1 m up facing +x, fx = fy = 2, principal point at the centre.
        let camera = CameraView {
            width: 3,
            height: 4,
            fx: 2.0,
            fy: 2.0,
            cx: 1.5,
            cy: 2.0,
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
            height_m: 1.0,
        };
        // Column 1 (x_n = 0): row 3 (y_n = 0.75) sees the floor at d = 1/0.75; row 0
        // (y_n = −0.75) a wall at 2 m; row 1 (y_n = −0.25) nothing.
        let mut depth = vec![0u16; 12];
        depth[3 * 3 + 1] = 1333; // floor: height 1 − 0.75 · 1.333 ≈ 0
        depth[1] = 2000; // wall: height 1 + 0.75 · 2 = 2.5
        let rays = column_rays(&camera, &depth, 1, 0.1);
        assert_eq!(rays.len(), 3);
        assert!((rays[1].clear_m - 2.0).abs() < 1e-12);
        assert_eq!(rays[1].bearing_rad, 0.0);
        assert!(rays[0].clear_m.is_infinite() && rays[2].clear_m.is_infinite());
        // Column 0 has x_n = −0.5: it looks to the left of the axis, bearing +atan(0.5).
        assert!((rays[0].bearing_rad - 0.5f64.atan()).abs() < 1e-15);
    }

    #[test]
    fn visible_sets_hold_the_cells_in_range_and_stop_at_walls() {
        let (grid, mut free) = open_grid(12, 9);
        // A wall across column 7, rows 0..=8 except none: the right part is out of sight.
        for row in 0..9 {
            free[row * 12 + 7] = false;
        }
        let sets = VisibleSets::new(&grid, &free, 0.5, 2.0, 0.0, 360);
        let from = 4 * 12 + 4; // centre (2.25, 2.25)
        let seen = sets.of(from);
        let c = grid.centre(from);
        for (s, &is_free) in free.iter().enumerate() {
            let p = grid.centre(s);
            let d = (p[0] - c[0]).hypot(p[1] - c[1]);
            let listed = seen.contains(&(s as u32));
            if listed {
                assert!(is_free && s % 12 < 7, "cell {s} behind the wall or blocked");
                // (a cell is listed where a ray sample falls in it: its centre may be up to
                // half a diagonal outside the range)
                assert!((0.5 - 0.36..=2.0 + 0.36).contains(&d), "cell {s} at {d} m");
            } else if is_free && s % 12 < 7 && (0.9..=1.9).contains(&d) {
                panic!("cell {s} at {d} m in open sight is missing");
            }
        }
        // The sum is the sum over the set.
        let values: Vec<f64> = (0..grid.cells()).map(|s| s as f64).collect();
        let want: f64 = seen.iter().map(|&s| f64::from(s)).sum();
        assert_eq!(sets.sum(&values)[from], want);
        assert!(sets.of(7).is_empty(), "a wall cell sees nothing");
    }

    #[test]
    fn a_sum_over_runs_is_the_sum_over_each_set() {
        let (grid, mut free) = open_grid(14, 11);
        for row in 2..9 {
            free[row * 14 + 6] = false;
        }
        let sets = VisibleSets::new(&grid, &free, 0.0, 2.5, 0.0, 180);
        // Values of every magnitude, so a prefix-sum cancellation would show.
        let values: Vec<f64> = (0..grid.cells())
            .map(|c| ((c * 7919) % 101) as f64 * 10f64.powi((c % 9) as i32 - 6))
            .collect();
        let sums = sets.sum(&values);
        for (s, got) in sums.iter().enumerate() {
            let want: f64 = sets.of(s).iter().map(|&c| values[c as usize]).sum();
            assert!(
                (got - want).abs() <= 1e-12 * want.abs().max(1.0),
                "cell {s}: {got} vs {want}"
            );
        }
        // Beside the wall: no wall cell, and not the cell straight behind it.
        let beside = sets.of(5 * 14 + 5);
        assert!(beside.iter().all(|&c| free[c as usize]));
        assert!(beside.contains(&(5 * 14 + 3)) && !beside.contains(&(5 * 14 + 8)));
    }

    #[test]
    fn viewpoints_face_the_object_within_range_and_sight() {
        let (grid, mut free) = open_grid(9, 9);
        // A wall column at col 6 from row 0 to row 7.
        for row in 0..8 {
            free[row * 9 + 6] = false;
        }
        let view = ViewModel {
            near_m: 0.5,
            far_m: 1.5,
            ..ViewModel::default()
        };
        let object = grid.centre(4 * 9 + 4);
        let half = 35f64.to_radians();
        let opaque: Vec<bool> = free.iter().map(|f| !f).collect();
        let vps = viewpoints(&grid, &free, &opaque, object, &view, half);
        // Cell (1, 4) is 1.5 m to the left of the object: seen facing right only.
        assert!(vps.contains(&(4 * 9 + 1, Action::Right.index() as u8)));
        assert!(!vps.contains(&(4 * 9 + 1, Action::Left.index() as u8)));
        // Cell (4, 4) itself is nearer than near_m; cell (7, 4) is behind the wall.
        assert!(vps.iter().all(|&(s, _)| s != 4 * 9 + 4 && s != 4 * 9 + 7));
        // Every viewpoint is within range and faces the object.
        for &(s, h) in &vps {
            let c = grid.centre(s);
            let d = ((c[0] - object[0]).powi(2) + (c[1] - object[1]).powi(2)).sqrt();
            assert!((0.5..=1.5).contains(&d));
            let bearing = (object[1] - c[1]).atan2(object[0] - c[0]);
            let yaw = heading_yaw(Action::from_index(usize::from(h)).unwrap());
            assert!(angle_difference(bearing, yaw).abs() <= half + 1e-12);
        }
    }
}
