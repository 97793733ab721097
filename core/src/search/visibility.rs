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
        let col = ((p[0] - self.origin_m[0]) / self.resolution_m).floor();
        let row = ((p[1] - self.origin_m[1]) / self.resolution_m).floor();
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
    /// Cells nearer than this (m, horizontal) are not counted: below the image's lower edge.
    pub near_m: f64,
    /// Cells farther than this (m) are not counted: the detector needs a target this close.
    pub far_m: f64,
    /// Probability p_d that the detector reports a target standing in a counted cell.
    pub p_detect: f64,
    /// Points higher than this (m) above the floor stop a column.
    pub floor_m: f64,
}

impl Default for ViewModel {
    /// Defaults for the simulator's 320 × 240, 70° camera and its labeller with the adapter's
    /// `min_pixels` = 8 at stride 2, measured (`eval/examples/calibrate.rs`, 30 random-walk
    /// episodes of seeds 2000–2029, 150 frames each): of the objects standing in a cell the
    /// look counted, the adapter reported 0.94, 0.87, 0.96 and 0.98 in the range bins
    /// 0.5–1, 1–1.5, 1.5–2 and 2–2.5 m, 0.79 at 2.5–3 m and 0.16–0.32 beyond; 0.62 below 0.5 m.
    fn default() -> Self {
        ViewModel {
            near_m: 0.5,
            far_m: 2.5,
            p_detect: 0.9,
            floor_m: 0.1,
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
/// # Complexity
/// O(pixels / stride).
pub fn column_rays(camera: &CameraView, depth_mm: &[u16], stride: usize, floor_m: f64) -> Vec<ColumnRay> {
    let (w, h) = (camera.width, camera.height);
    let stride = stride.max(1);
    let mut rays = Vec::with_capacity(w / stride + 1);
    if depth_mm.len() < w * h {
        return rays;
    }
    for u in (0..w).step_by(stride) {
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
        rays.push(ColumnRay {
            bearing_rad: camera.yaw_rad - xn.atan(),
            clear_m: clear,
        });
    }
    rays
}

/// The free cells the rays saw, each once, with its distance (m) from the camera: along each
/// ray, the cells crossed between `view.near_m` and min(`clear_m`, `view.far_m`), sampled every
/// quarter cell; a ray stops at the first occupied cell (the map's own occlusion, for rays
/// whose depth return lies beyond a wall the map knows).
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
        let end = ray.clear_m.min(view.far_m);
        let mut t = 0.0;
        while t <= end {
            let p = [from_m[0] + t * cos, from_m[1] + t * sin];
            let Some(s) = grid.cell_at(p) else { break };
            if free.get(s) != Some(&true) {
                break;
            }
            if t >= view.near_m && !marked[s] {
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

/// What a look from each cell could see of `values`: the sum of `values` over the square
/// annulus of cells s' with max(|Δrow|, |Δcol|) ≤ `outer` and not max(|Δrow|, |Δcol|) < `inner`
/// around s (the cells between the look's near and far range, squared off; walls and heading
/// are not modelled). A belief turned into this map rewards standing where the belief can be
/// looked at, rather than standing on it — a cell the robot stands on is nearer than the
/// look's near range and is never looked at from there.
///
/// # Complexity
/// O(cells) with a summed-area table (Crow 1984), whatever the radii.
///
/// # Example
/// ```
/// use sarex_core::search::visibility::ring_sum;
/// // A 5 × 1 row of ones: from cell 2, the ring 1 ≤ d ≤ 2 holds cells 0, 1, 3, 4.
/// assert_eq!(ring_sum(5, 1, &[1.0; 5], 1, 2), vec![2.0, 3.0, 4.0, 3.0, 2.0]);
/// ```
pub fn ring_sum(width: usize, height: usize, values: &[f64], inner: usize, outer: usize) -> Vec<f64> {
    let stride = width + 1;
    let mut table = vec![0.0; stride * (height + 1)];
    for row in 0..height {
        let mut line = 0.0;
        for col in 0..width {
            line += values.get(row * width + col).copied().unwrap_or(0.0);
            table[(row + 1) * stride + col + 1] = table[row * stride + col + 1] + line;
        }
    }
    // Sum over rows r0..r1 and cols c0..c1 (exclusive ends), clamped to the map.
    let square = |row: usize, col: usize, radius: usize| {
        let (r0, c0) = (row.saturating_sub(radius), col.saturating_sub(radius));
        let (r1, c1) = ((row + radius + 1).min(height), (col + radius + 1).min(width));
        table[r1 * stride + c1] - table[r0 * stride + c1] - table[r1 * stride + c0] + table[r0 * stride + c0]
    };
    (0..width * height)
        .map(|s| {
            let (row, col) = (s / width, s % width);
            let all = square(row, col, outer);
            if inner == 0 {
                all
            } else {
                all - square(row, col, inner - 1)
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn a_ray_sees_the_free_cells_between_near_and_the_nearer_of_clear_and_far() {
        let (grid, free) = open_grid(10, 3);
        let view = ViewModel {
            near_m: 0.5,
            far_m: 3.0,
            p_detect: 0.8,
            floor_m: 0.1,
        };
        // From the centre of cell (0, 1) along +x: cells (1..=6, 1) lie between 0.5 and 3.0 m.
        let from = grid.centre(10);
        let ray = ColumnRay {
            bearing_rad: 0.0,
            clear_m: f64::INFINITY,
        };
        let cells: Vec<usize> = seen_cells(&grid, &free, from, &[ray], &view)
            .iter()
            .map(|c| c.0)
            .collect();
        assert_eq!(cells, vec![11, 12, 13, 14, 15, 16]);
        // An obstacle return at 1.6 m (x = 1.85 m, in cell col 3) stops it there.
        let short = ColumnRay { clear_m: 1.6, ..ray };
        let cells: Vec<usize> = seen_cells(&grid, &free, from, &[short], &view)
            .iter()
            .map(|c| c.0)
            .collect();
        assert_eq!(cells, vec![11, 12, 13]);
        // An occupied cell of the map stops it too.
        let mut walled = free.clone();
        walled[13] = false;
        let cells: Vec<usize> = seen_cells(&grid, &walled, from, &[ray], &view)
            .iter()
            .map(|c| c.0)
            .collect();
        assert_eq!(cells, vec![11, 12]);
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
    fn ring_sums_match_a_brute_force() {
        let (w, h) = (9, 7);
        let values: Vec<f64> = (0..w * h).map(|s| ((s * 37) % 11) as f64 - 3.0).collect();
        for (inner, outer) in [(0, 0), (0, 2), (1, 1), (2, 3), (3, 10)] {
            let fast = ring_sum(w, h, &values, inner, outer);
            for (s, &got) in fast.iter().enumerate() {
                let (r, c) = ((s / w) as isize, (s % w) as isize);
                let mut want = 0.0;
                for (t, &v) in values.iter().enumerate() {
                    let (rt, ct) = ((t / w) as isize, (t % w) as isize);
                    let d = (r - rt).abs().max((c - ct).abs()) as usize;
                    if d >= inner && d <= outer {
                        want += v;
                    }
                }
                assert!((got - want).abs() < 1e-9, "cell {s}, ring {inner}..={outer}");
            }
        }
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
