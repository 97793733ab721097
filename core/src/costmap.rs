//! Distance transform, costmaps and the normalised basis functions (method.md §3, seed §4.5).
//!
//! The map is an occupancy grid stored row-major: cell `s = row · width + col`, each cell a
//! square of side `resolution_m` metres, distances measured between cell centres. From it:
//!
//! 1. [`distance_transform`]: d(s), the exact Euclidean distance (m) from the centre of cell s to
//!    the centre of the nearest occupied cell, in time linear in the number of cells;
//! 2. [`costmap`]: C_h(s) = exp(−d(s) / rho_h) for the radii rho_h ([`DEFAULT_RADII_M`]),
//!    high next to obstacles and falling off with distance;
//! 3. [`normalise`]: the affine map of a function over the free cells onto [−R_min, 1]
//!    ([`DEFAULT_R_MIN`]);
//! 4. [`Basis`]: phi(s) = [V_1(s) … V_K(s), 1 − C_1(s) … 1 − C_H(s)], each normalised, and the
//!    linear reward R(s) = ωᵀ phi(s) (seed eq. 4.3–4.4).
//!
//! The costmaps enter the basis as *clearances* 1 − C_h: the weights ω of the decision stage are
//! non-negative (method.md §4), so with clearances a positive weight means "prefers open space".

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Default costmap radii rho_1 … rho_H in metres (method.md §3).
pub const DEFAULT_RADII_M: [f64; 3] = [0.2, 0.5, 1.0];

/// Default R_min: the basis functions are mapped onto [−R_min, 1] (method.md §3, seed §4.5).
pub const DEFAULT_R_MIN: f64 = 0.01;

/// Why [`distance_transform`] refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DistanceTransformError {
    /// `width · height` does not fit in `usize`.
    #[error("grid of {width} × {height} cells is too large to index")]
    SizeOverflow {
        /// Requested width (cells).
        width: usize,
        /// Requested height (cells).
        height: usize,
    },
    /// The occupancy slice does not have `width · height` entries.
    #[error("occupancy grid has {actual} cells, expected width · height = {expected}")]
    LengthMismatch {
        /// `width · height`.
        expected: usize,
        /// Length of the slice passed.
        actual: usize,
    },
    /// The cell size is not a finite positive number of metres.
    #[error("cell size {resolution_m} m is not a finite positive number")]
    InvalidResolution {
        /// The cell size passed (m).
        resolution_m: f64,
    },
}

/// Why [`costmap`] refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CostmapError {
    /// The radius is not a finite positive number of metres.
    #[error("costmap radius {rho_m} m is not a finite positive number")]
    InvalidRadius {
        /// The radius passed (m).
        rho_m: f64,
    },
    /// A distance is negative or NaN (+∞ is allowed: no obstacle anywhere).
    #[error("distance {value} at cell {cell} is negative or NaN")]
    InvalidDistance {
        /// Row-major cell index.
        cell: usize,
        /// The offending value (m).
        value: f64,
    },
}

/// Why [`normalise`] refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum NormaliseError {
    /// `values` and `free` have different lengths.
    #[error("{values} values but {free} free-cell flags")]
    LengthMismatch {
        /// Length of `values`.
        values: usize,
        /// Length of `free`.
        free: usize,
    },
    /// R_min is negative or not finite.
    #[error("R_min = {r_min} is not a finite non-negative number")]
    InvalidRMin {
        /// The value passed.
        r_min: f64,
    },
    /// A free cell holds a non-finite value, so no affine map exists.
    #[error("value {value} at free cell {cell} is not finite")]
    NonFiniteValue {
        /// Row-major cell index.
        cell: usize,
        /// The offending value.
        value: f64,
    },
}

/// Why [`Basis::build`] or [`Basis::from_features`] refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum BasisError {
    /// `width · height` does not fit in `usize`.
    #[error("grid of {width} × {height} cells is too large to index")]
    SizeOverflow {
        /// Requested width (cells).
        width: usize,
        /// Requested height (cells).
        height: usize,
    },
    /// An input map does not have `width · height` entries.
    #[error("`{what}` has {actual} cells, expected width · height = {expected}")]
    LengthMismatch {
        /// Which input: `distance_m`, `free`, or the name of a value map or feature.
        what: String,
        /// `width · height`.
        expected: usize,
        /// Length of the input.
        actual: usize,
    },
    /// `names` and `features` have different lengths.
    #[error("{names} names for {features} features")]
    NameCountMismatch {
        /// Number of names.
        names: usize,
        /// Number of feature vectors.
        features: usize,
    },
    /// A costmap radius is not a finite positive number.
    #[error("costmap radius {rho_m} m is not a finite positive number")]
    InvalidRadius {
        /// The radius passed (m).
        rho_m: f64,
    },
    /// A distance is negative or NaN.
    #[error("distance {value} at cell {cell} is negative or NaN")]
    InvalidDistance {
        /// Row-major cell index.
        cell: usize,
        /// The offending value (m).
        value: f64,
    },
    /// R_min is negative or not finite.
    #[error("R_min = {r_min} is not a finite non-negative number")]
    InvalidRMin {
        /// The value passed.
        r_min: f64,
    },
    /// A value map (at a free cell) or a loaded feature holds a non-finite value.
    #[error("`{what}` is not finite at cell {cell}: {value}")]
    NonFiniteValue {
        /// Name of the value map or feature.
        what: String,
        /// Row-major cell index.
        cell: usize,
        /// The offending value.
        value: f64,
    },
}

/// Why [`Basis::reward`] refused its weights.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum WeightsError {
    /// The weight vector does not have one entry per basis function.
    #[error("{actual} weights for {expected} basis functions")]
    LengthMismatch {
        /// N_b, the number of basis functions.
        expected: usize,
        /// Length of the weight vector.
        actual: usize,
    },
    /// A weight is not finite.
    #[error("weight {index} is not finite: {value}")]
    NonFinite {
        /// Index of the weight.
        index: usize,
        /// The offending value.
        value: f64,
    },
}

/// Why [`Basis::phi_into`] refused its arguments.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PhiError {
    /// The cell index is not below `width · height`.
    #[error("cell {cell} is outside a grid of {cells} cells")]
    CellOutOfRange {
        /// The index passed.
        cell: usize,
        /// `width · height`.
        cells: usize,
    },
    /// The output buffer does not have one entry per basis function.
    #[error("buffer of {actual} entries for {expected} basis functions")]
    BufferLength {
        /// N_b.
        expected: usize,
        /// Length of the buffer passed.
        actual: usize,
    },
}

/// Columns [`distance_transform`]'s first pass takes at a time (one cache line of `f64`).
const COLUMN_BLOCK: usize = 8;

/// Exact Euclidean distance transform of an occupancy grid.
///
/// For every cell s, the distance in metres from its centre to the centre of the nearest
/// occupied cell (method.md §3):
///
/// ```text
/// d(s) = resolution_m · min over occupied o of sqrt((row_s − row_o)² + (col_s − col_o)²)
/// ```
///
/// Computed as two passes of the one-dimensional squared-distance transform of a sampled
/// function, `D(q) = min_p ((q − p)² + f(p))`, each evaluated as the lower envelope of the
/// parabolas rooted at the samples: first down every column (f = 0 at occupied cells, +∞
/// elsewhere), then along every row of the result. The squared distances are integers in cell
/// units and are computed exactly; the square root and the scaling by `resolution_m` are the
/// only roundings, so the result equals a brute-force minimum over all occupied cells bit for
/// bit.
///
/// # Arguments
/// * `width`, `height`: grid size in cells.
/// * `occupied`: `width · height` flags, row-major (`row · width + col`); `true` = obstacle.
/// * `resolution_m`: cell side length in metres.
///
/// # Returns
/// `width · height` distances in metres: 0 at occupied cells. A grid with no occupied cell at
/// all gives `f64::INFINITY` everywhere (there is nothing to be close to). A grid with zero
/// cells gives an empty vector.
///
/// # Complexity
/// O(width · height) time, O(width · height + max(width, height)) memory.
///
/// # Errors
/// [`DistanceTransformError`] if `width · height` overflows, `occupied` has the wrong length,
/// or `resolution_m` is not finite and positive.
///
/// # Example
/// ```
/// use sarex_core::costmap::distance_transform;
/// // . . .
/// // . . #     (one obstacle at row 1, column 2; cells of 0.5 m)
/// let occupied = [false, false, false, false, false, true];
/// let d = distance_transform(3, 2, &occupied, 0.5).unwrap();
/// assert_eq!(d, vec![0.5 * 5f64.sqrt(), 0.5 * 2f64.sqrt(), 0.5, 1.0, 0.5, 0.0]);
/// ```
///
/// # References
/// P. F. Felzenszwalb and D. P. Huttenlocher, "Distance Transforms of Sampled Functions",
/// *Theory of Computing* 8 (2012) 415–428 (technical report 2004).
pub fn distance_transform(
    width: usize,
    height: usize,
    occupied: &[bool],
    resolution_m: f64,
) -> Result<Vec<f64>, DistanceTransformError> {
    let cells = width
        .checked_mul(height)
        .ok_or(DistanceTransformError::SizeOverflow { width, height })?;
    if occupied.len() != cells {
        return Err(DistanceTransformError::LengthMismatch {
            expected: cells,
            actual: occupied.len(),
        });
    }
    if !(resolution_m.is_finite() && resolution_m > 0.0) {
        return Err(DistanceTransformError::InvalidResolution { resolution_m });
    }
    let mut grid: Vec<f64> = occupied
        .iter()
        .map(|&o| if o { 0.0 } else { f64::INFINITY })
        .collect();
    if cells == 0 {
        return Ok(grid);
    }
    let longest = width.max(height);
    let mut scratch = Envelope::with_capacity(longest);
    let mut transformed = vec![0.0; longest];

    // Pass 1: along each column (the 1-D transform over the rows), COLUMN_BLOCK columns at a
    // time: gathered row by row into one buffer per column and written back the same way, so
    // that each row's cache line is read and written once for the block rather than once per
    // column (a column at a time, the strided writes were most of the transform at 512²).
    let mut columns = vec![0.0; COLUMN_BLOCK * height];
    for first in (0..width).step_by(COLUMN_BLOCK) {
        let block = COLUMN_BLOCK.min(width - first);
        for (row, cells) in grid.chunks_exact(width).enumerate() {
            for (j, &value) in cells[first..first + block].iter().enumerate() {
                columns[j * height + row] = value;
            }
        }
        for column in columns.chunks_exact_mut(height).take(block) {
            scratch.squared_distance(column, &mut transformed[..height]);
            column.copy_from_slice(&transformed[..height]);
        }
        for (row, cells) in grid.chunks_exact_mut(width).enumerate() {
            for (j, value) in cells[first..first + block].iter_mut().enumerate() {
                *value = columns[j * height + row];
            }
        }
    }
    // Pass 2: along each row of the column result.
    for row in grid.chunks_exact_mut(width) {
        scratch.squared_distance(row, &mut transformed[..width]);
        row.copy_from_slice(&transformed[..width]);
    }
    for value in &mut grid {
        *value = value.sqrt() * resolution_m;
    }
    Ok(grid)
}

/// Work space of the 1-D transform: the lower envelope of parabolas.
struct Envelope {
    /// Sample positions of the parabolas in the envelope, left to right.
    roots: Vec<usize>,
    /// `bounds[k] .. bounds[k + 1]` is where parabola `k` is lowest.
    bounds: Vec<f64>,
}

impl Envelope {
    fn with_capacity(n: usize) -> Self {
        Envelope {
            roots: vec![0; n],
            bounds: vec![0.0; n + 1],
        }
    }

    /// `out[q] = min_p ((q − p)² + f[p])` over the finite samples `f[p]`; +∞ if there is none.
    ///
    /// Felzenszwalb & Huttenlocher's algorithm: keep the envelope of the parabolas
    /// `y = (x − p)² + f[p]` seen so far; a new parabola at q intersects the rightmost one, at
    /// `p`, at `x = ((f[q] + q²) − (f[p] + p²)) / (2q − 2p)`; every envelope parabola whose region
    /// starts at or right of that point is hidden and popped. Infinite samples root no parabola.
    fn squared_distance(&mut self, f: &[f64], out: &mut [f64]) {
        let n = f.len();
        debug_assert!(out.len() == n && self.roots.len() >= n);
        // Index of the rightmost parabola in the envelope, once there is one.
        let mut top: Option<usize> = None;
        for (q, &fq) in f.iter().enumerate() {
            if !fq.is_finite() {
                continue;
            }
            let qf = q as f64;
            let k = match top {
                None => {
                    self.roots[0] = q;
                    self.bounds[0] = f64::NEG_INFINITY;
                    self.bounds[1] = f64::INFINITY;
                    top = Some(0);
                    continue;
                }
                Some(k) => k,
            };
            let mut k = k;
            let mut start;
            loop {
                let p = self.roots[k];
                let pf = p as f64;
                start = ((fq + qf * qf) - (f[p] + pf * pf)) / (2.0 * (qf - pf));
                // bounds[0] = −∞ and `start` is finite, so k never underflows.
                if start <= self.bounds[k] {
                    k -= 1;
                } else {
                    break;
                }
            }
            k += 1;
            self.roots[k] = q;
            self.bounds[k] = start;
            self.bounds[k + 1] = f64::INFINITY;
            top = Some(k);
        }
        if top.is_none() {
            out.fill(f64::INFINITY);
            return;
        }
        let mut k = 0;
        for (q, value) in out.iter_mut().enumerate() {
            let qf = q as f64;
            while self.bounds[k + 1] < qf {
                k += 1;
            }
            let p = self.roots[k];
            let offset = qf - p as f64;
            *value = offset * offset + f[p];
        }
    }
}

/// Costmap C(s) = exp(−d(s) / rho) for one radius (method.md §3).
///
/// # Arguments
/// * `distance_m`: distances to the nearest obstacle in metres, e.g. from
///   [`distance_transform`]; +∞ (no obstacle) gives cost 0.
/// * `rho_m`: radius in metres; the cost falls to 1/e at `rho_m` from an obstacle.
///
/// # Returns
/// One cost in (0, 1] per cell (0 exactly where the distance is +∞): 1 at obstacles, higher
/// near obstacles, lower in open space.
///
/// # Complexity
/// O(cells).
///
/// # Errors
/// [`CostmapError::InvalidRadius`] unless `rho_m` is finite and positive;
/// [`CostmapError::InvalidDistance`] for a negative or NaN distance.
///
/// # Example
/// ```
/// use sarex_core::costmap::costmap;
/// let c = costmap(&[0.0, 0.5, f64::INFINITY], 0.5).unwrap();
/// assert_eq!(c, vec![1.0, (-1f64).exp(), 0.0]);
/// ```
pub fn costmap(distance_m: &[f64], rho_m: f64) -> Result<Vec<f64>, CostmapError> {
    if !(rho_m.is_finite() && rho_m > 0.0) {
        return Err(CostmapError::InvalidRadius { rho_m });
    }
    // (checked first, so that the map is collected at its size: collected through `Result`,
    // it grew by doubling, a reallocation and copy each time, at 512² half of the costmap's
    // time)
    if let Some(cell) = distance_m.iter().position(|&d| d.is_nan() || d < 0.0) {
        return Err(CostmapError::InvalidDistance {
            cell,
            value: distance_m[cell],
        });
    }
    Ok(distance_m.iter().map(|&d| (-d / rho_m).exp()).collect())
}

/// Maps a function affinely over the free cells onto [−R_min, 1] (method.md §3, seed §4.5).
///
/// With m and M the minimum and maximum of `values` over the free cells and
/// t = (v − m) / (M − m) ∈ [0, 1], every free cell becomes
///
/// ```text
/// v' = t − (1 − t) · R_min          (= −R_min at the minimum, 1 at the maximum)
/// ```
///
/// This form hits both ends exactly in floating point and never leaves [−R_min, 1].
/// A function that is constant over the free cells (M = m) maps to 0 (it carries no
/// information and so should add nothing to any reward). Blocked cells (`free[s] == false`) are
/// set to 0: they are not states of the MDP. With no free cell at all, everything becomes 0.
///
/// # Arguments
/// * `values`: one value per cell, modified in place; only free cells need be finite.
/// * `free`: one flag per cell, `true` where the robot may be.
/// * `r_min`: R_min ≥ 0, the small penalty at the minimum ([`DEFAULT_R_MIN`]).
///
/// # Complexity
/// O(cells).
///
/// # Errors
/// [`NormaliseError`] on a length mismatch, an invalid `r_min` or a non-finite free value;
/// `values` is then left unchanged.
///
/// # Example
/// ```
/// use sarex_core::costmap::normalise;
/// let mut v = vec![2.0, 7.0, 4.0, 3.0];
/// normalise(&mut v, &[true, false, true, true], 0.01).unwrap();
/// assert_eq!(v, vec![-0.01, 0.0, 1.0, 0.5 - 0.5 * 0.01]);
/// ```
pub fn normalise(values: &mut [f64], free: &[bool], r_min: f64) -> Result<(), NormaliseError> {
    match Normalisation::of(values, free, r_min)? {
        Some(map) => crate::simd::wide(
            #[inline(always)]
            || {
                values
                    .iter_mut()
                    .zip(free)
                    .for_each(|(v, &f)| *v = map.apply(*v, f))
            },
        ),
        None => values.fill(0.0),
    }
    Ok(())
}

/// [`normalise`] written as `f32` into `out` (at least one entry per cell), `values` left as
/// they are: the same `f64` arithmetic, then the cast, so every entry is the `f32` of what
/// [`normalise`] gives, bit for bit — one pass over the cells fewer, and no `f64` copy, for a
/// caller that stores the basis as `f32` (the value map stage's payload).
///
/// # Errors
/// As [`normalise`], and [`NormaliseError::LengthMismatch`] when `out` is shorter than
/// `values`; `out` is then left unchanged.
pub fn normalise_to_f32(
    values: &[f64],
    free: &[bool],
    r_min: f64,
    out: &mut [f32],
) -> Result<(), NormaliseError> {
    if out.len() < values.len() {
        return Err(NormaliseError::LengthMismatch {
            values: values.len(),
            free: out.len(),
        });
    }
    let out = &mut out[..values.len()];
    match Normalisation::of(values, free, r_min)? {
        Some(map) => crate::simd::wide(
            #[inline(always)]
            || {
                for ((o, &v), &f) in out.iter_mut().zip(values).zip(free) {
                    *o = map.apply(v, f) as f32;
                }
            },
        ),
        None => out.fill(0.0),
    }
    Ok(())
}

/// The affine map of [`normalise`] for one function, from its bounds over the free cells.
#[derive(Debug, Clone, Copy)]
struct Normalisation {
    /// 1, or 0.5 when the span would overflow.
    scale: f64,
    /// The scaled minimum.
    low: f64,
    /// The scaled span, > 0.
    span: f64,
    r_min: f64,
}

impl Normalisation {
    /// The map of `values` over the `free` cells; None when it is constant there (or there is
    /// no free cell): everything maps to 0.
    fn of(values: &[f64], free: &[bool], r_min: f64) -> Result<Option<Normalisation>, NormaliseError> {
        if values.len() != free.len() {
            return Err(NormaliseError::LengthMismatch {
                values: values.len(),
                free: free.len(),
            });
        }
        if !(r_min.is_finite() && r_min >= 0.0) {
            return Err(NormaliseError::InvalidRMin { r_min });
        }
        let (lo, hi) = match crate::simd::wide(
            #[inline(always)]
            || free_bounds(values, free),
        ) {
            Some(bounds) => bounds,
            None => {
                let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                for (cell, (&v, &f)) in values.iter().zip(free).enumerate() {
                    if f {
                        if !v.is_finite() {
                            return Err(NormaliseError::NonFiniteValue { cell, value: v });
                        }
                        lo = lo.min(v);
                        hi = hi.max(v);
                    }
                }
                (lo, hi)
            }
        };
        // Halve everything if the span overflows (values of opposite sign near f64::MAX).
        let scale = if (hi - lo).is_finite() { 1.0 } else { 0.5 };
        let span = hi * scale - lo * scale;
        Ok((span > 0.0).then_some(Normalisation {
            scale,
            low: lo * scale,
            span,
            r_min,
        }))
    }

    /// A cell's normalised value, 0 when blocked. (Every cell is computed and the blocked
    /// ones then set to 0: a select, so the loops vectorise.)
    #[inline(always)]
    fn apply(self, v: f64, free: bool) -> f64 {
        let t = (v * self.scale - self.low) / self.span;
        let x = t - (1.0 - t) * self.r_min;
        if free { x } else { 0.0 }
    }
}

/// The smallest and largest of `values` over the free cells, in four lanes with selects (a
/// loop that vectorises: one free cell at a time, with a test that can return, it was most
/// of [`normalise`]'s time at 512²). The same bounds as one `f64::min`/`max` at a time —
/// the minimum of a set is the same whatever the order, except for the sign of a zero — so
/// `None` sends [`normalise`] to that loop when a bound is zero and some free value is −0.0,
/// and when a free value is not finite (the loop says which).
#[inline(always)]
fn free_bounds(values: &[f64], free: &[bool]) -> Option<(f64, f64)> {
    use crate::simd::LANES;
    let (mut lo, mut hi) = ([f64::INFINITY; LANES], [f64::NEG_INFINITY; LANES]);
    let mut bad = false;
    crate::simd::for_each_in_lanes(values, free, |lane, v, f| {
        bad |= f & !v.is_finite();
        let low = if f { v } else { f64::INFINITY };
        let high = if f { v } else { f64::NEG_INFINITY };
        lo[lane] = if low < lo[lane] { low } else { lo[lane] };
        hi[lane] = if high > hi[lane] { high } else { hi[lane] };
    });
    let lo = lo
        .into_iter()
        .fold(f64::INFINITY, |a, b| if b < a { b } else { a });
    let hi = hi
        .into_iter()
        .fold(f64::NEG_INFINITY, |a, b| if b > a { b } else { a });
    // (a −0.0 among the free values matters only at a zero bound: looked for then, not in
    // the loop, where a test of the bits is not vectorised in x86-64's baseline)
    let negative_zero = || (values.iter().zip(free)).any(|(&v, &f)| f && v.to_bits() == (-0.0f64).to_bits());
    (!bad && !((lo == 0.0 || hi == 0.0) && negative_zero())).then_some((lo, hi))
}

/// The basis functions phi(s) of the decision stage and the linear reward (method.md §3).
///
/// ```text
/// phi(s) = [V_1(s) … V_K(s), 1 − C_1(s) … 1 − C_H(s)]          (seed §4.5)
/// R(s)   = ωᵀ phi(s)                                           (seed eq. 4.3–4.4)
/// ```
///
/// V_k are the value maps of the K current search targets and C_h the costmaps for the radii
/// rho_h. A costmap enters as its *clearance* 1 − C_h(s): the weights ω are non-negative
/// (method.md §4), so a positive weight on a clearance means "prefers open space" (with the
/// costmap itself, a positive weight would reward hugging obstacles). Every basis function is
/// [`normalise`]d over the free cells onto [−R_min, 1]; blocked cells hold 0 in every feature.
///
/// Features are stored as N_b full maps (`features[k][s]`), row-major like the grid. The
/// fields are public (and a deserialised basis is taken as it is); [`Basis::from_features`]
/// checks their shape. The methods never panic on a malformed basis: a feature shorter than
/// the grid makes the cells it lacks invalid for [`Basis::phi`] and contribute 0 to
/// [`Basis::reward`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Basis {
    /// Grid width (cells).
    pub width: usize,
    /// Grid height (cells).
    pub height: usize,
    /// One name per basis function: the value maps' names, then `clearance_<rho>m`.
    pub names: Vec<String>,
    /// N_b maps of `width · height` values each, row-major.
    pub features: Vec<Vec<f64>>,
}

fn grid_cells(width: usize, height: usize) -> Result<usize, BasisError> {
    width
        .checked_mul(height)
        .ok_or(BasisError::SizeOverflow { width, height })
}

fn check_len(what: &str, expected: usize, actual: usize) -> Result<(), BasisError> {
    if expected == actual {
        Ok(())
    } else {
        Err(BasisError::LengthMismatch {
            what: what.to_owned(),
            expected,
            actual,
        })
    }
}

impl Basis {
    /// Builds the normalised basis from value maps and the obstacle distances.
    ///
    /// phi = [V_1 … V_K, clearance_1 … clearance_H] with clearance_h(s) = 1 − exp(−d(s)/rho_h),
    /// each mapped by [`normalise`] over the free cells onto [−R_min, 1]. The clearances are
    /// named `clearance_<rho>m`, e.g. `clearance_0.2m`, `clearance_1.0m`.
    ///
    /// # Arguments
    /// * `width`, `height`: grid size in cells.
    /// * `value_maps`: K named value maps V_k (e.g. from the spatial model), `width · height`
    ///   values each; values at blocked cells are ignored.
    /// * `distance_m`: distance to the nearest obstacle (m) per cell, from
    ///   [`distance_transform`].
    /// * `radii_m`: costmap radii rho_h in metres ([`DEFAULT_RADII_M`]).
    /// * `free`: `true` where the robot may be (the MDP's states).
    /// * `r_min`: R_min ≥ 0 ([`DEFAULT_R_MIN`]).
    ///
    /// # Complexity
    /// O((K + H) · cells).
    ///
    /// # Errors
    /// [`BasisError`] on a size overflow, any length mismatch, an invalid radius, distance or
    /// `r_min`, or a non-finite value map entry at a free cell.
    ///
    /// # Example
    /// ```
    /// use sarex_core::costmap::Basis;
    /// // A 1 × 3 corridor, all free, no obstacle nearby (d = ∞ gives clearance 1 everywhere).
    /// let basis = Basis::build(
    ///     3, 1,
    ///     vec![("cup".to_string(), vec![0.0, 5.0, 10.0])],
    ///     &[f64::INFINITY; 3],
    ///     &[0.5],
    ///     &[true; 3],
    ///     0.01,
    /// ).unwrap();
    /// assert_eq!(basis.names, ["cup", "clearance_0.5m"]);
    /// assert_eq!(basis.features[0], [-0.01, 0.5 - 0.5 * 0.01, 1.0]);
    /// assert_eq!(basis.features[1], [0.0, 0.0, 0.0]); // constant clearance maps to 0
    /// ```
    pub fn build(
        width: usize,
        height: usize,
        value_maps: Vec<(String, Vec<f64>)>,
        distance_m: &[f64],
        radii_m: &[f64],
        free: &[bool],
        r_min: f64,
    ) -> Result<Basis, BasisError> {
        let cells = grid_cells(width, height)?;
        check_len("distance_m", cells, distance_m.len())?;
        check_len("free", cells, free.len())?;
        if !(r_min.is_finite() && r_min >= 0.0) {
            return Err(BasisError::InvalidRMin { r_min });
        }
        for (name, map) in &value_maps {
            check_len(name, cells, map.len())?;
        }
        let mut names = Vec::with_capacity(value_maps.len() + radii_m.len());
        let mut features = Vec::with_capacity(value_maps.len() + radii_m.len());
        for (name, mut map) in value_maps {
            normalise(&mut map, free, r_min).map_err(|e| match e {
                NormaliseError::NonFiniteValue { cell, value } => BasisError::NonFiniteValue {
                    what: name.clone(),
                    cell,
                    value,
                },
                // Lengths and r_min were checked above.
                NormaliseError::LengthMismatch { values, .. } => BasisError::LengthMismatch {
                    what: name.clone(),
                    expected: cells,
                    actual: values,
                },
                NormaliseError::InvalidRMin { r_min } => BasisError::InvalidRMin { r_min },
            })?;
            names.push(name);
            features.push(map);
        }
        // (the radii's clearances on the threads there are, each its own map: the same maps,
        // in the radii's order, and the first bad radius's error)
        let clearances: Vec<Result<Vec<f64>, BasisError>> = radii_m
            .par_iter()
            .map(|&rho_m| {
                let cost = costmap(distance_m, rho_m).map_err(|e| match e {
                    CostmapError::InvalidRadius { rho_m } => BasisError::InvalidRadius { rho_m },
                    CostmapError::InvalidDistance { cell, value } => {
                        BasisError::InvalidDistance { cell, value }
                    }
                })?;
                let mut clearance: Vec<f64> = cost.into_iter().map(|c| 1.0 - c).collect();
                // Clearances lie in [0, 1]: finite, so normalising cannot fail.
                normalise(&mut clearance, free, r_min).map_err(|_| BasisError::InvalidRMin { r_min })?;
                Ok(clearance)
            })
            .collect();
        for (&rho_m, clearance) in radii_m.iter().zip(clearances) {
            names.push(format!("clearance_{rho_m:?}m"));
            features.push(clearance?);
        }
        Ok(Basis {
            width,
            height,
            names,
            features,
        })
    }

    /// Assembles a basis from stored features (e.g. loaded from a file), checking its shape.
    ///
    /// The features are taken as they are: no normalisation is applied.
    ///
    /// # Errors
    /// [`BasisError::SizeOverflow`], [`BasisError::NameCountMismatch`],
    /// [`BasisError::LengthMismatch`] (a feature without `width · height` values) or
    /// [`BasisError::NonFiniteValue`].
    pub fn from_features(
        width: usize,
        height: usize,
        names: Vec<String>,
        features: Vec<Vec<f64>>,
    ) -> Result<Basis, BasisError> {
        let cells = grid_cells(width, height)?;
        if names.len() != features.len() {
            return Err(BasisError::NameCountMismatch {
                names: names.len(),
                features: features.len(),
            });
        }
        for (name, feature) in names.iter().zip(&features) {
            check_len(name, cells, feature.len())?;
            if let Some((cell, &value)) = feature.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(BasisError::NonFiniteValue {
                    what: name.clone(),
                    cell,
                    value,
                });
            }
        }
        Ok(Basis {
            width,
            height,
            names,
            features,
        })
    }

    /// N_b, the number of basis functions.
    pub fn len(&self) -> usize {
        self.features.len()
    }

    /// `true` if there is no basis function.
    pub fn is_empty(&self) -> bool {
        self.features.is_empty()
    }

    /// Number of grid cells, `width · height` (saturating).
    pub fn num_cells(&self) -> usize {
        self.width.saturating_mul(self.height)
    }

    /// `true` if `s` is a cell of the grid that every feature covers.
    fn has_cell(&self, s: usize) -> bool {
        s < self.num_cells() && self.features.iter().all(|f| s < f.len())
    }

    /// The feature vector phi(s) of one cell, or `None` if `s` is not a cell of the grid.
    pub fn phi(&self, s: usize) -> Option<Vec<f64>> {
        self.has_cell(s)
            .then(|| self.features.iter().map(|f| f[s]).collect())
    }

    /// Writes phi(s) into `out` (N_b entries) without allocating.
    ///
    /// # Errors
    /// [`PhiError`] if `s` is not a cell or `out` does not have N_b entries.
    pub fn phi_into(&self, s: usize, out: &mut [f64]) -> Result<(), PhiError> {
        if !self.has_cell(s) {
            return Err(PhiError::CellOutOfRange {
                cell: s,
                cells: self.num_cells(),
            });
        }
        if out.len() != self.len() {
            return Err(PhiError::BufferLength {
                expected: self.len(),
                actual: out.len(),
            });
        }
        for (o, f) in out.iter_mut().zip(&self.features) {
            *o = f[s];
        }
        Ok(())
    }

    /// The reward map R(s) = ωᵀ phi(s) = Σ_k ω_k · phi_k(s) (seed eq. 4.3–4.4).
    ///
    /// Per cell, the sum runs over k in ascending order starting from 0. The weights are not
    /// required to be non-negative or to sum to 1 (the IRL baselines use general weights).
    ///
    /// # Complexity
    /// O(N_b · cells).
    ///
    /// # Errors
    /// [`WeightsError`] if `weights` does not have N_b entries or one is not finite.
    ///
    /// # Example
    /// ```
    /// use sarex_core::costmap::Basis;
    /// let basis = Basis::from_features(
    ///     2, 1,
    ///     vec!["a".into(), "b".into()],
    ///     vec![vec![1.0, -0.01], vec![0.5, 1.0]],
    /// ).unwrap();
    /// assert_eq!(basis.reward(&[0.25, 0.75]).unwrap(), vec![0.625, 0.7475]);
    /// ```
    pub fn reward(&self, weights: &[f64]) -> Result<Vec<f64>, WeightsError> {
        if weights.len() != self.len() {
            return Err(WeightsError::LengthMismatch {
                expected: self.len(),
                actual: weights.len(),
            });
        }
        if let Some((index, &value)) = weights.iter().enumerate().find(|(_, w)| !w.is_finite()) {
            return Err(WeightsError::NonFinite { index, value });
        }
        let mut reward = vec![0.0; self.num_cells()];
        for (&w, feature) in weights.iter().zip(&self.features) {
            for (r, &f) in reward.iter_mut().zip(feature) {
                *r += w * f;
            }
        }
        Ok(reward)
    }
}

#[cfg(test)]
// The references index arrays the way the formulas are written.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// All-pairs minimum, written independently of the envelope algorithm.
    fn brute_force_edt(width: usize, height: usize, occupied: &[bool], res: f64) -> Vec<f64> {
        let obstacles: Vec<(i64, i64)> = (0..width * height)
            .filter(|&s| occupied[s])
            .map(|s| ((s / width) as i64, (s % width) as i64))
            .collect();
        (0..width * height)
            .map(|s| {
                let (r, c) = ((s / width) as i64, (s % width) as i64);
                obstacles
                    .iter()
                    .map(|&(orow, ocol)| (r - orow).pow(2) + (c - ocol).pow(2))
                    .min()
                    .map_or(f64::INFINITY, |d2| (d2 as f64).sqrt() * res)
            })
            .collect()
    }

    #[test]
    fn edt_matches_brute_force_on_random_grids() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let shapes = [(1, 1), (1, 9), (9, 1), (7, 13), (13, 7), (32, 5), (40, 40)];
        for &(w, h) in &shapes {
            for density in [0.0, 0.01, 0.1, 0.5, 0.9, 1.0] {
                let occ: Vec<bool> = (0..w * h).map(|_| rng.random_bool(density)).collect();
                let res = 0.05;
                let fast = distance_transform(w, h, &occ, res).unwrap();
                let slow = brute_force_edt(w, h, &occ, res);
                assert_eq!(fast, slow, "{w}×{h}, density {density}");
            }
        }
    }

    #[test]
    fn edt_single_obstacle_in_large_grid_is_exact() {
        let (w, h) = (300, 170);
        let mut occ = vec![false; w * h];
        occ[123 * w + 17] = true;
        assert_eq!(
            distance_transform(w, h, &occ, 0.1).unwrap(),
            brute_force_edt(w, h, &occ, 0.1)
        );
    }

    #[test]
    fn edt_empty_full_and_degenerate_grids() {
        assert_eq!(
            distance_transform(4, 3, &[false; 12], 0.1).unwrap(),
            vec![f64::INFINITY; 12]
        );
        assert_eq!(distance_transform(4, 3, &[true; 12], 0.1).unwrap(), vec![0.0; 12]);
        assert_eq!(distance_transform(0, 5, &[], 0.1).unwrap(), Vec::<f64>::new());
    }

    #[test]
    fn edt_rejects_bad_input() {
        assert_eq!(
            distance_transform(3, 3, &[false; 8], 0.1),
            Err(DistanceTransformError::LengthMismatch {
                expected: 9,
                actual: 8
            })
        );
        assert!(matches!(
            distance_transform(3, 3, &[false; 9], 0.0),
            Err(DistanceTransformError::InvalidResolution { .. })
        ));
        assert!(matches!(
            distance_transform(3, 3, &[false; 9], f64::NAN),
            Err(DistanceTransformError::InvalidResolution { .. })
        ));
        assert!(matches!(
            distance_transform(usize::MAX, 2, &[], 0.1),
            Err(DistanceTransformError::SizeOverflow { .. })
        ));
    }

    #[test]
    fn costmap_values_and_errors() {
        let d = [0.0, 0.2, 1.0, f64::INFINITY];
        let c = costmap(&d, 0.2).unwrap();
        assert_eq!(c[0], 1.0);
        assert_eq!(c[1], (-1.0f64).exp());
        assert_eq!(c[2], (-5.0f64).exp());
        assert_eq!(c[3], 0.0);
        assert!(c.windows(2).all(|p| p[0] > p[1]), "decreasing with distance");
        assert!(matches!(
            costmap(&d, 0.0),
            Err(CostmapError::InvalidRadius { .. })
        ));
        assert!(matches!(
            costmap(&d, f64::INFINITY),
            Err(CostmapError::InvalidRadius { .. })
        ));
        assert!(matches!(
            costmap(&[0.1, -1.0], 0.5),
            Err(CostmapError::InvalidDistance { cell: 1, .. })
        ));
        assert!(matches!(
            costmap(&[f64::NAN], 0.5),
            Err(CostmapError::InvalidDistance { cell: 0, .. })
        ));
    }

    #[test]
    fn the_lane_bounds_are_the_serial_bounds() {
        let serial = |values: &[f64], free: &[bool]| {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for (&v, &f) in values.iter().zip(free) {
                if f {
                    if !v.is_finite() {
                        return None;
                    }
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
            Some((lo.to_bits(), hi.to_bits()))
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let specials = [
            0.0,
            -0.0,
            1.5,
            -2.25,
            f64::INFINITY,
            f64::NAN,
            f64::MIN_POSITIVE,
            -7.0,
        ];
        for case in 0..4000 {
            let n = if case % 10 == 0 {
                rng.random_range(100..600)
            } else {
                rng.random_range(0..14)
            };
            let plain = case % 3 == 0;
            let values: Vec<f64> = (0..n)
                .map(|_| {
                    if !plain && rng.random::<f64>() < 0.2 {
                        specials[rng.random_range(0..specials.len())]
                    } else {
                        rng.random_range(-3.0..3.0)
                    }
                })
                .collect();
            let free: Vec<bool> = (0..n).map(|_| rng.random::<f64>() < 0.8).collect();
            match free_bounds(&values, &free) {
                Some((lo, hi)) => assert_eq!(
                    Some((lo.to_bits(), hi.to_bits())),
                    serial(&values, &free),
                    "{values:?} {free:?}"
                ),
                None => {
                    let negative_zero = values
                        .iter()
                        .zip(&free)
                        .any(|(v, &f)| f && v.to_bits() == (-0.0f64).to_bits());
                    let non_finite = values.iter().zip(&free).any(|(v, &f)| f && !v.is_finite());
                    assert!(non_finite || negative_zero, "{values:?} {free:?}");
                    assert!(!plain, "finite values without −0 take the lanes");
                }
            }
        }
    }

    #[test]
    fn normalise_range_is_exactly_minus_rmin_to_one() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for trial in 0..50 {
            let n = 1 + trial * 7;
            let free: Vec<bool> = (0..n).map(|i| i == 0 || rng.random_bool(0.7)).collect();
            let original: Vec<f64> = (0..n)
                .map(|_| rng.random_range(-1e3..1e3) * rng.random::<f64>())
                .collect();
            let mut v = original.clone();
            let r_min = [0.0, 0.01, 0.3][trial % 3];
            normalise(&mut v, &free, r_min).unwrap();
            let free_values: Vec<f64> = (0..n).filter(|&s| free[s]).map(|s| v[s]).collect();
            let lo = free_values.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = free_values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if free_values.len() > 1 {
                assert_eq!((lo, hi), (-r_min, 1.0), "trial {trial}");
            }
            for s in 0..n {
                if !free[s] {
                    assert_eq!(v[s], 0.0);
                }
            }
            // Affine: order among free cells is preserved and interior points are linear.
            let (omin, omax) = (0..n)
                .filter(|&s| free[s])
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| {
                    (a.min(original[s]), b.max(original[s]))
                });
            for s in (0..n).filter(|&s| free[s]) {
                if omax > omin {
                    let expect = -r_min + (original[s] - omin) / (omax - omin) * (1.0 + r_min);
                    assert!((v[s] - expect).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn normalise_constant_and_degenerate_inputs() {
        let mut v = vec![3.5, 3.5, -7.0, 3.5];
        normalise(&mut v, &[true, true, false, true], 0.01).unwrap();
        assert_eq!(v, vec![0.0; 4], "constant over free cells maps to 0");
        let mut all_blocked = vec![1.0, 2.0];
        normalise(&mut all_blocked, &[false, false], 0.01).unwrap();
        assert_eq!(all_blocked, vec![0.0, 0.0]);
        // Blocked cells may hold anything, even NaN.
        let mut v = vec![f64::NAN, 1.0, 2.0];
        normalise(&mut v, &[false, true, true], 0.5).unwrap();
        assert_eq!(v, vec![0.0, -0.5, 1.0]);
        // A span that overflows f64 still maps onto the range.
        let mut v = vec![-f64::MAX, 0.0, f64::MAX];
        normalise(&mut v, &[true; 3], 0.01).unwrap();
        assert_eq!(v, vec![-0.01, 0.5 - 0.5 * 0.01, 1.0]);
        let mut v = vec![1.0, f64::INFINITY];
        assert!(matches!(
            normalise(&mut v, &[true, true], 0.01),
            Err(NormaliseError::NonFiniteValue { cell: 1, .. })
        ));
        assert!(matches!(
            normalise(&mut [1.0], &[true, true], 0.01),
            Err(NormaliseError::LengthMismatch { .. })
        ));
        assert!(matches!(
            normalise(&mut [1.0], &[true], -0.1),
            Err(NormaliseError::InvalidRMin { .. })
        ));
    }

    /// `normalise_to_f32` is `normalise` then the cast, bit for bit, on random functions with
    /// blocked cells (NaN there), constant ones, no free cell, zeros of both signs at a bound
    /// and a span that overflows; `values` is not touched, cells past them are not written,
    /// and a short or bad call leaves `out` as it was.
    #[test]
    fn normalising_to_f32_is_the_cast_of_normalising() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut cases: Vec<(Vec<f64>, Vec<bool>)> = (0..20)
            .map(|i| {
                let n = 1 + i * 37;
                let free: Vec<bool> = (0..n).map(|_| rng.random_bool(0.8)).collect();
                let values = (0..n)
                    .zip(&free)
                    .map(|(_, &f)| if f { rng.random_range(-3.0..5.0) } else { f64::NAN })
                    .collect();
                (values, free)
            })
            .collect();
        cases.push((vec![2.0; 9], vec![true; 9]));
        cases.push((vec![1.0, 2.0], vec![false; 2]));
        cases.push((vec![-0.0, 0.0, 1.0, -0.0], vec![true; 4]));
        cases.push((vec![-f64::MAX, 0.0, f64::MAX], vec![true; 3]));
        for (values, free) in &cases {
            for r_min in [0.0, 0.01, 0.5] {
                let mut expected = values.clone();
                normalise(&mut expected, free, r_min).unwrap();
                let mut out = vec![7.0f32; values.len() + 3];
                let before = values.clone();
                normalise_to_f32(values, free, r_min, &mut out).unwrap();
                for (s, (&o, &e)) in out.iter().zip(&expected).enumerate() {
                    assert_eq!(o.to_bits(), (e as f32).to_bits(), "cell {s} of {values:?}");
                }
                assert_eq!(out[values.len()..], [7.0; 3]);
                assert!(
                    values
                        .iter()
                        .zip(&before)
                        .all(|(a, b)| a.to_bits() == b.to_bits())
                );
            }
        }
        let mut short = vec![7.0f32; 1];
        assert!(matches!(
            normalise_to_f32(&[1.0, 2.0], &[true, true], 0.01, &mut short),
            Err(NormaliseError::LengthMismatch { .. })
        ));
        assert!(matches!(
            normalise_to_f32(&[1.0, f64::INFINITY], &[true, true], 0.01, &mut [7.0; 2]),
            Err(NormaliseError::NonFiniteValue { cell: 1, .. })
        ));
        assert_eq!(short, [7.0]);
    }

    /// The normalisation's loops run from their AVX2 copies where the CPU has them
    /// ([`crate::simd::wide`]): the bounds, the values and their `f32` casts are the same bits
    /// as in the baseline instructions, on lengths around every multiple of the lanes, with
    /// blocked cells, zeros of both signs and spans near overflow.
    #[test]
    fn the_avx2_copies_normalise_to_the_same_bits_as_the_baseline_instructions() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let specials = [0.0, -0.0, 1e-300, -1e300, 4.5, f64::MAX, -f64::MAX];
        for n in (1..70).chain([1023, 4097]) {
            for round in 0..6 {
                let free: Vec<bool> = (0..n).map(|_| rng.random_bool(0.85)).collect();
                let values: Vec<f64> = (0..n)
                    .map(|_| match round {
                        0 | 1 => rng.random_range(-3.0..5.0),
                        2 => specials[rng.random_range(0..specials.len())],
                        _ => rng.random_range(-3.0..5.0) * 10f64.powi(rng.random_range(-5..5)),
                    })
                    .collect();
                let r_min = [0.0, 0.01, 0.5][round % 3];
                let run = |wide: bool| {
                    crate::simd::set_wide(wide);
                    let mut normalised = values.clone();
                    let in_place = normalise(&mut normalised, &free, r_min);
                    let mut cast = vec![0.0f32; n];
                    let to_f32 = normalise_to_f32(&values, &free, r_min, &mut cast);
                    crate::simd::set_wide(true);
                    (
                        in_place.is_ok() && to_f32.is_ok(),
                        normalised.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                        cast.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    )
                };
                assert_eq!(run(true), run(false), "{n} cells, round {round}");
            }
        }
    }

    #[test]
    fn basis_build_layout_and_reward_by_hand() {
        // 3 × 2 grid, obstacle at the top-right cell (index 2).
        //   . . #
        //   . . .
        let (w, h) = (3, 2);
        let occupied = [false, false, true, false, false, false];
        let free: Vec<bool> = occupied.iter().map(|o| !o).collect();
        let res = 0.5;
        let d = distance_transform(w, h, &occupied, res).unwrap();
        let v1 = vec![0.0, 1.0, 99.0, 2.0, 3.0, 4.0];
        let basis = Basis::build(w, h, vec![("cup".into(), v1)], &d, &[0.5, 1.0], &free, 0.01).unwrap();
        assert_eq!(basis.len(), 3);
        assert_eq!(basis.names, ["cup", "clearance_0.5m", "clearance_1.0m"]);
        // V: free values 0, 1, 2, 3, 4 → t = v / 4.
        let cup: Vec<f64> = [0.0, 1.0, 0.0, 2.0, 3.0, 4.0]
            .iter()
            .enumerate()
            .map(|(s, &v)| {
                if s == 2 {
                    0.0
                } else {
                    let t = v / 4.0;
                    t - (1.0 - t) * 0.01
                }
            })
            .collect();
        assert_eq!(basis.features[0], cup);
        // Distances to the obstacle at (row 0, col 2), in cells: 2, 1, 0, √5, √2, 1.
        let dist_cells = [2.0, 1.0, 0.0, 5f64.sqrt(), 2f64.sqrt(), 1.0];
        for (k, rho) in [(1, 0.5), (2, 1.0)] {
            let clear: Vec<f64> = dist_cells
                .iter()
                .map(|&dc| 1.0 - (-(dc * res) / rho).exp())
                .collect();
            let (lo, hi) = (clear[1], clear[3]); // nearest free (d = 1) and farthest (√5)
            for s in 0..6 {
                let expect = if s == 2 {
                    0.0
                } else {
                    -0.01 + (clear[s] - lo) / (hi - lo) * 1.01
                };
                assert!((basis.features[k][s] - expect).abs() < 1e-12, "k {k} s {s}");
            }
            assert_eq!(basis.features[k][1], -0.01);
            assert_eq!(basis.features[k][5], -0.01);
            assert_eq!(basis.features[k][3], 1.0);
        }
        // Reward by hand at every cell.
        let wts = [0.5, 0.3, 0.2];
        let r = basis.reward(&wts).unwrap();
        for s in 0..6 {
            let by_hand =
                0.5 * basis.features[0][s] + 0.3 * basis.features[1][s] + 0.2 * basis.features[2][s];
            assert!((r[s] - by_hand).abs() < 1e-15);
        }
        assert_eq!(r[2], 0.0, "blocked cell");
        assert_eq!(r[3], 0.5 * (0.5 - 0.5 * 0.01) + 0.3 + 0.2);
        assert_eq!(basis.phi(3).unwrap(), vec![basis.features[0][3], 1.0, 1.0]);
        assert_eq!(basis.phi(6), None);
        let mut buf = [0.0; 3];
        basis.phi_into(4, &mut buf).unwrap();
        assert_eq!(buf.to_vec(), basis.phi(4).unwrap());
        assert!(basis.phi_into(4, &mut [0.0; 2]).is_err());
        assert!(basis.phi_into(9, &mut buf).is_err());
    }

    #[test]
    fn basis_errors() {
        let d = [1.0; 4];
        let free = [true; 4];
        assert!(matches!(
            Basis::build(2, 2, vec![("v".into(), vec![0.0; 3])], &d, &[0.5], &free, 0.01),
            Err(BasisError::LengthMismatch { ref what, .. }) if what == "v"
        ));
        assert!(matches!(
            Basis::build(2, 2, vec![], &d, &[-0.5], &free, 0.01),
            Err(BasisError::InvalidRadius { .. })
        ));
        assert!(matches!(
            Basis::build(2, 2, vec![], &d[..3], &[0.5], &free, 0.01),
            Err(BasisError::LengthMismatch { .. })
        ));
        assert!(matches!(
            Basis::build(2, 2, vec![], &d, &[0.5], &free, f64::NAN),
            Err(BasisError::InvalidRMin { .. })
        ));
        assert!(matches!(
            Basis::build(
                2,
                2,
                vec![("v".into(), vec![0.0, f64::NAN, 0.0, 0.0])],
                &d,
                &[],
                &free,
                0.01
            ),
            Err(BasisError::NonFiniteValue { cell: 1, .. })
        ));
        assert!(matches!(
            Basis::from_features(2, 1, vec!["a".into()], vec![]),
            Err(BasisError::NameCountMismatch { .. })
        ));
        assert!(matches!(
            Basis::from_features(2, 1, vec!["a".into()], vec![vec![0.0]]),
            Err(BasisError::LengthMismatch { .. })
        ));
        let basis = Basis::from_features(2, 1, vec!["a".into()], vec![vec![0.0, 1.0]]).unwrap();
        assert!(matches!(
            basis.reward(&[1.0, 2.0]),
            Err(WeightsError::LengthMismatch { .. })
        ));
        assert!(matches!(
            basis.reward(&[f64::INFINITY]),
            Err(WeightsError::NonFinite { index: 0, .. })
        ));
    }
}
