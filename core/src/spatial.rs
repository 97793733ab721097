//! Spatial object relationships (method.md §1, eq. 3.1–3.6).
//!
//! *Learning* reduces training scenes to, for every ordered pair of classes `(i, j)`, the
//! mean μᵢⱼ and population standard deviation σᵢⱼ of the distance from an instance of `i` to
//! the nearest instance of `j` ([`SpatialModel::learn`]). Both metrics are learned in the
//! same pass: [`Metric::ThreeD`] (the seed's) and [`Metric::Planar`] (a ground robot's map).
//!
//! *Querying* scores a sample point `p` for a target class `i` by summing, over the current
//! detections `j`, a normal density truncated to `[0, ∞)` ([`truncated_gaussian`]) of the
//! distance `‖p − r_j‖`, weighted by the detection's confidence ([`SpatialModel::value`]);
//! the best estimate of where `i` is, is the arg-max over a sample set ([`argmax`]): the
//! sensor's back-projected pixels ([`SpatialModel::value_map`], 3-D metric) or a planar grid
//! map's cell centres ([`SpatialModel::value_grid`], planar metric).
//!
//! ```
//! use sarex_core::spatial::{argmax, Detection, GridSpec, Metric, SpatialModel, DEFAULT_SIGMA_MIN};
//!
//! // Cups (class 0) sit about 1 m from the kettle (class 1).
//! let scenes = vec![
//!     vec![(0, [1.0, 0.0, 0.0]), (1, [0.0, 0.0, 0.0])],
//!     vec![(0, [0.0, 1.2, 0.0]), (1, [0.0, 0.0, 0.0])],
//! ];
//! let model = SpatialModel::learn(2, &scenes).unwrap();
//! let kettle = Detection { class: 1, position: [2.0, 2.0, 0.0], confidence: 0.9 };
//! let grid = GridSpec { width: 40, height: 40, resolution: 0.1, origin: [0.0, 0.0], z: 0.0 };
//! let v = model.value_grid(0, &grid, &[kettle], Metric::Planar, DEFAULT_SIGMA_MIN).unwrap();
//! let best = argmax(&v).unwrap();
//! let p = grid.cell_centre(best % grid.width, best / grid.width);
//! let r = Metric::Planar.distance(&p, &kettle.position);
//! assert!((r - 1.1).abs() < 0.05); // on the ring of radius μ = 1.1 m around the kettle
//! ```
//!
//! # References
//!
//! * The seed thesis draft, §3.3 (eq. 3.1–3.6).
//! * B. P. Welford, "Note on a method for calculating corrected sums of squares and
//!   products", Technometrics 4 (1962) 419–420 — the running mean and variance.
//! * N. L. Johnson, S. Kotz, N. Balakrishnan, *Continuous Univariate Distributions*, vol. 1,
//!   2nd ed., §10.1 — the truncated normal distribution.

use std::fmt;
use std::str::FromStr;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::special::{erfcx, ln_norm_sf};

/// Default floor on σ at query time, in metres (method.md §1): a pair seen once, or always
/// at the same distance, has σ = 0, which would make a zero-width Gaussian.
pub const DEFAULT_SIGMA_MIN: f64 = 0.05;

/// ln √(2π).
const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// Work (points × terms) from which value maps are evaluated in parallel.
const PARALLEL_MIN_WORK: usize = 1 << 15;

/// How distances between positions are measured.
///
/// Serialised as `"3d"` and `"planar"`; [`FromStr`] and [`fmt::Display`] use the same names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Metric {
    /// Full Euclidean distance in 3-D, as in the seed (eq. 3.1): the sensor's field of view.
    #[serde(rename = "3d")]
    ThreeD,
    /// Euclidean distance of the `x, y` components only: a ground robot's grid map.
    #[serde(rename = "planar")]
    Planar,
}

impl Metric {
    /// Both metrics, in the order [`Metric::ThreeD`], [`Metric::Planar`].
    pub const ALL: [Metric; 2] = [Metric::ThreeD, Metric::Planar];

    /// The serialised name: `"3d"` or `"planar"`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Metric::ThreeD => "3d",
            Metric::Planar => "planar",
        }
    }

    /// Distance between two positions (eq. 3.1).
    ///
    /// `‖a − b‖₂` over `x, y, z` for [`Metric::ThreeD`], over `x, y` for [`Metric::Planar`].
    ///
    /// # Arguments
    /// * `a`, `b` — positions in metres.
    ///
    /// # Returns
    /// The distance in metres (≥ 0; `NaN` if a coordinate is `NaN`).
    ///
    /// # Complexity
    /// O(1).
    ///
    /// # Example
    /// ```
    /// use sarex_core::spatial::Metric;
    /// let (a, b) = ([0.0, 0.0, 0.0], [3.0, 4.0, 12.0]);
    /// assert_eq!(Metric::ThreeD.distance(&a, &b), 13.0);
    /// assert_eq!(Metric::Planar.distance(&a, &b), 5.0);
    /// ```
    #[must_use]
    pub fn distance(self, a: &[f64; 3], b: &[f64; 3]) -> f64 {
        self.squared_distance(a, b).sqrt()
    }

    fn squared_distance(self, a: &[f64; 3], b: &[f64; 3]) -> f64 {
        let dx = a[0] - b[0];
        let dy = a[1] - b[1];
        match self {
            Metric::ThreeD => {
                let dz = a[2] - b[2];
                dx * dx + dy * dy + dz * dz
            }
            Metric::Planar => dx * dx + dy * dy,
        }
    }
}

impl fmt::Display for Metric {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Error of [`Metric::from_str`].
#[derive(Clone, Debug, PartialEq, Eq, Error)]
#[error("unknown metric `{0}` (expected `3d` or `planar`)")]
pub struct ParseMetricError(pub String);

impl FromStr for Metric {
    type Err = ParseMetricError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Metric::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| ParseMetricError(s.to_owned()))
    }
}

/// Distance statistics of every ordered class pair under one metric (eq. 3.3–3.4).
///
/// Row-major `m × m`: entry `(i, j)`, at index `i · m + j`, describes the distance from an
/// instance of class `i` to the nearest instance of class `j` in the same scene, one sample
/// per instance of `i` in every scene that also holds a `j`. The matrix is not symmetric in
/// general: with two cups and one kettle, `(cup, kettle)` has two samples per scene and
/// `(kettle, cup)` one (the nearer cup).
///
/// The diagonal `(i, i)` is the distance from each instance of `i` to the nearest *other*
/// instance of `i` ("how far apart are chairs"); scenes with a single instance of `i`
/// contribute nothing to it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairStats {
    /// Number of classes.
    pub m: usize,
    /// μᵢⱼ, the mean distance in metres (eq. 3.3); `None` where `count` is 0.
    pub mean: Vec<Option<f64>>,
    /// σᵢⱼ, the population standard deviation in metres (divisor = number of samples,
    /// numpy's `ddof = 0`, eq. 3.4); `None` where `count` is 0. Stored raw: the floor
    /// `sigma_min` is applied at query time.
    pub std: Vec<Option<f64>>,
    /// Number of distance samples behind each entry.
    pub count: Vec<u64>,
}

impl PairStats {
    /// Row-major index of entry `(i, j)`.
    ///
    /// # Panics
    /// If `i` or `j` is not below [`PairStats::m`].
    #[must_use]
    pub fn index(&self, i: usize, j: usize) -> usize {
        assert!(
            i < self.m && j < self.m,
            "class pair ({i}, {j}) out of range (m = {})",
            self.m
        );
        i * self.m + j
    }

    /// `(μᵢⱼ, σᵢⱼ)` in metres, or `None` if the pair was never observed.
    ///
    /// # Panics
    /// If `i` or `j` is not below [`PairStats::m`].
    #[must_use]
    pub fn get(&self, i: usize, j: usize) -> Option<(f64, f64)> {
        let k = self.index(i, j);
        self.mean[k].zip(self.std[k])
    }

    /// Number of samples behind entry `(i, j)`.
    ///
    /// # Panics
    /// If `i` or `j` is not below [`PairStats::m`].
    #[must_use]
    pub fn count(&self, i: usize, j: usize) -> u64 {
        self.count[self.index(i, j)]
    }

    /// `Err` with a reason if the vectors do not have `m²` entries.
    fn check_shape(&self) -> Result<(), &'static str> {
        let Some(n) = self.m.checked_mul(self.m) else {
            return Err("m² overflows usize");
        };
        if self.mean.len() != n || self.std.len() != n || self.count.len() != n {
            return Err("mean, std and count must each have m² entries");
        }
        Ok(())
    }
}

/// The learned spatial model: pair statistics under both metrics (method.md §1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpatialModel {
    /// Statistics of 3-D distances ([`Metric::ThreeD`]).
    pub three_d: PairStats,
    /// Statistics of planar (`x, y`) distances ([`Metric::Planar`]).
    pub planar: PairStats,
}

/// Error of [`SpatialModel::learn`].
#[derive(Clone, Debug, PartialEq, Error)]
pub enum LearnError {
    /// An instance names a class index that is not below `m`.
    #[error("scene {scene}, instance {instance}: class {class} is out of range (m = {m})")]
    ClassOutOfRange {
        /// Index of the scene in the input.
        scene: usize,
        /// Index of the instance within the scene.
        instance: usize,
        /// The offending class index.
        class: usize,
        /// The number of classes.
        m: usize,
    },
    /// An instance has a `NaN` or infinite coordinate.
    #[error("scene {scene}, instance {instance}: position {position:?} is not finite")]
    NonFinitePosition {
        /// Index of the scene in the input.
        scene: usize,
        /// Index of the instance within the scene.
        instance: usize,
        /// The offending position.
        position: [f64; 3],
    },
}

/// A detected object, as the query stage sees it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Class index, below the model's `m`.
    pub class: usize,
    /// Position `r_j` in metres, in the frame of the sample points.
    pub position: [f64; 3],
    /// Detector confidence `p(x_j)`, normally in `[0, 1]`; used as a weight, as given.
    pub confidence: f64,
}

/// A planar grid of sample points: cell centres of a row-major map (method.md §3).
///
/// Cell `(col, row)` covers `[origin.x + col·R, origin.x + (col+1)·R) ×
/// [origin.y + row·R, origin.y + (row+1)·R)`, `R` = `resolution`; its value is taken at its
/// centre, at height `z`. Row 0 is at `origin.y`; index = `row · width + col`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridSpec {
    /// Number of columns (cells along x).
    pub width: usize,
    /// Number of rows (cells along y).
    pub height: usize,
    /// Cell side in metres.
    pub resolution: f64,
    /// Map coordinates (x, y) of the corner of cell (0, 0), in metres.
    pub origin: [f64; 2],
    /// Height of the sample points in metres (irrelevant under [`Metric::Planar`]).
    pub z: f64,
}

impl GridSpec {
    /// Centre of cell `(col, row)`: `origin + ((col + ½)·R, (row + ½)·R)`, at height `z`.
    ///
    /// Not bounds-checked: a `col ≥ width` gives the centre of a cell beyond the map.
    ///
    /// # Example
    /// ```
    /// use sarex_core::spatial::GridSpec;
    /// let g = GridSpec { width: 4, height: 3, resolution: 0.5, origin: [1.0, -2.0], z: 0.3 };
    /// assert_eq!(g.cell_centre(0, 0), [1.25, -1.75, 0.3]);
    /// assert_eq!(g.cell_centre(3, 2), [2.75, -0.75, 0.3]);
    /// ```
    #[must_use]
    pub fn cell_centre(&self, col: usize, row: usize) -> [f64; 3] {
        [
            self.origin[0] + (col as f64 + 0.5) * self.resolution,
            self.origin[1] + (row as f64 + 0.5) * self.resolution,
            self.z,
        ]
    }

    /// Number of cells, `width · height` (`None` on overflow).
    #[must_use]
    pub fn cell_count(&self) -> Option<usize> {
        self.width.checked_mul(self.height)
    }
}

/// Error of the value queries [`SpatialModel::value`], [`SpatialModel::value_map`] and
/// [`SpatialModel::value_grid`] (one operation, V_i, over three kinds of sample set).
#[derive(Clone, Debug, PartialEq, Error)]
pub enum ValueError {
    /// The target class is not below the model's `m`.
    #[error("target class {target} is out of range (m = {m})")]
    TargetOutOfRange {
        /// The target class index.
        target: usize,
        /// The number of classes.
        m: usize,
    },
    /// A detection names a class that is not below the model's `m`.
    #[error("detection {detection}: class {class} is out of range (m = {m})")]
    DetectionClassOutOfRange {
        /// Index of the detection in the input.
        detection: usize,
        /// The offending class index.
        class: usize,
        /// The number of classes.
        m: usize,
    },
    /// A detection's position or confidence is `NaN` or infinite.
    #[error("detection {detection}: position or confidence is not finite")]
    NonFiniteDetection {
        /// Index of the detection in the input.
        detection: usize,
    },
    /// A sample point has a `NaN` or infinite coordinate.
    #[error("sample point {point} is not finite")]
    NonFinitePoint {
        /// Index of the point in the input (0 for [`SpatialModel::value`]).
        point: usize,
    },
    /// `sigma_min` is not a positive finite number of metres.
    #[error("sigma_min = {sigma_min} m must be positive and finite")]
    InvalidSigmaMin {
        /// The rejected value.
        sigma_min: f64,
    },
    /// The grid's resolution is not a positive finite number of metres.
    #[error("grid resolution {resolution} m must be positive and finite")]
    InvalidGridResolution {
        /// The rejected value.
        resolution: f64,
    },
    /// The grid's origin or height is not finite.
    #[error("grid origin {origin:?} or height {z} is not finite")]
    NonFiniteGridOrigin {
        /// The grid's origin.
        origin: [f64; 2],
        /// The grid's height.
        z: f64,
    },
    /// `width · height` overflows `usize`.
    #[error("grid of {width} × {height} cells is too large")]
    GridTooLarge {
        /// Number of columns.
        width: usize,
        /// Number of rows.
        height: usize,
    },
    /// The model's statistics are malformed (e.g. a hand-edited or truncated model file).
    #[error("malformed {metric} statistics: {detail}")]
    InconsistentModel {
        /// The metric whose statistics are malformed.
        metric: Metric,
        /// What is wrong.
        detail: &'static str,
    },
}

/// A normal density truncated to `[0, ∞)`, with its normalising constant precomputed.
#[derive(Clone, Copy, Debug)]
struct TruncatedNormal {
    mu: f64,
    sigma: f64,
    /// For `mu ≤ 0`: the exponent is written `−r (r − 2μ) / (2σ²)`, see [`Self::ln_pdf`].
    mu_nonpositive: bool,
    /// Everything in `ln G` that does not depend on `r`.
    ln_const: f64,
}

impl TruncatedNormal {
    /// `None` unless `mu` is finite and `sigma` positive and finite.
    fn new(mu: f64, sigma: f64) -> Option<Self> {
        if !(mu.is_finite() && sigma.is_finite() && sigma > 0.0) {
            return None;
        }
        let a = mu / sigma;
        let mu_nonpositive = mu <= 0.0;
        // ln G = ln φ(z) − ln σ − ln Φ(a),  z = (r − μ)/σ,  a = μ/σ,  Φ(a) = Q(−a).
        let ln_const = if mu_nonpositive {
            // −a ≥ 0: ln Q(−a) = −a²/2 + ln(erfcx(−a/√2)/2). The −a²/2 is folded into the
            // exponent, −(z² − a²)/2 = −r (r − 2μ)/(2σ²), so a large |a| causes no
            // cancellation between two huge terms (the naive Φ(a) underflows at a ≈ −38.5).
            -sigma.ln() - LN_SQRT_2PI - (0.5 * erfcx(-a * std::f64::consts::FRAC_1_SQRT_2)).ln()
        } else {
            // Φ(a) ≥ 1/2: ln Q(−a) = ln_1p(−Q(a)), accurate however close to 1 Φ(a) is.
            -sigma.ln() - LN_SQRT_2PI - ln_norm_sf(-a)
        };
        Some(Self {
            mu,
            sigma,
            mu_nonpositive,
            ln_const,
        })
    }

    #[inline]
    fn ln_pdf(&self, r: f64) -> f64 {
        if r.is_nan() {
            return r;
        }
        if r < 0.0 {
            return f64::NEG_INFINITY;
        }
        let exponent = if self.mu_nonpositive {
            -0.5 * (r / self.sigma) * ((r - 2.0 * self.mu) / self.sigma)
        } else {
            let z = (r - self.mu) / self.sigma;
            -0.5 * z * z
        };
        exponent + self.ln_const
    }

    fn pdf(&self, r: f64) -> f64 {
        self.ln_pdf(r).exp()
    }
}

/// Normal density truncated to `[0, ∞)`: the G of eq. 3.5.
///
/// ```text
/// G(r; μ, σ) = φ((r − μ)/σ) / σ / (1 − Φ(−μ/σ))   for r ≥ 0,   0 for r < 0
/// ```
///
/// φ, Φ the standard normal pdf and cdf; equal to
/// `scipy.stats.truncnorm.pdf(r, a=-mu/sigma, b=inf, loc=mu, scale=sigma)`. Evaluated as
/// `exp(`[`ln_truncated_gaussian`]`)`, so it stays accurate far into both tails and for any
/// `μ/σ`: at `μ = −50, σ = 1` the naive denominator `1 − Φ(50)` is `1 − 1 = 0`. The relative
/// error is about `(1 + z²) · 2⁻⁵³`, `z = (r − μ)/σ`, which is the conditioning of G itself
/// (a 1-ulp change of `r` moves G by `z²` ulp); over the mpmath reference table
/// (`|z| ≤ 30`, `|μ/σ| ≤ 40`) the worst is 1.2e-13, where G is a normal `f64`.
///
/// # Arguments
/// * `r` — distance in metres.
/// * `mu` — mean of the untruncated normal, in metres (any finite value, also negative).
/// * `sigma` — its standard deviation, in metres (> 0).
///
/// # Returns
/// The density in 1/m; `0` for `r < 0` and `r = +∞`; `NaN` if `r` is `NaN`, `mu` is not
/// finite, or `sigma` is not positive and finite (as scipy, which returns `nan` for
/// `scale ≤ 0`).
///
/// # Complexity
/// O(1): one `exp`, one `ln`, and an [`erfcx`].
///
/// # Example
/// ```
/// use sarex_core::spatial::truncated_gaussian;
/// // μ = 0: half the normal is cut away, so the density doubles: G(0; 0, 1) = √(2/π).
/// assert!((truncated_gaussian(0.0, 0.0, 1.0) - 0.797_884_560_802_865_4).abs() < 1e-15);
/// assert_eq!(truncated_gaussian(-0.1, 1.0, 1.0), 0.0);
/// // μ/σ = −50: G(0) ≈ |μ|/σ² (an exponential of rate |μ|/σ² in the limit).
/// assert!((truncated_gaussian(0.0, -50.0, 1.0) / 50.019_984_031_905_636 - 1.0).abs() < 1e-14);
/// ```
///
/// # Reference
/// Johnson, Kotz & Balakrishnan, *Continuous Univariate Distributions* vol. 1, §10.1.
#[must_use]
pub fn truncated_gaussian(r: f64, mu: f64, sigma: f64) -> f64 {
    TruncatedNormal::new(mu, sigma).map_or(f64::NAN, |g| g.pdf(r))
}

/// Natural logarithm of the truncated Gaussian, `ln G(r; μ, σ)` (eq. 3.5).
///
/// ```text
/// ln G = −(r − μ)²/(2σ²) − ln σ − ln √(2π) − ln Q(−μ/σ),   Q = 1 − Φ
/// ```
///
/// For `μ > 0`, `ln Q(−μ/σ) = ln_1p(−Q(μ/σ))` ([`ln_norm_sf`]). For `μ ≤ 0` the tail
/// expansion `ln Q(−a) = −a²/2 + ln(erfcx(−a/√2)/2)` is used and the `a²/2` combined with the
/// exponent, `−((r − μ)² − μ²)/(2σ²) = −r (r − 2μ)/(2σ²)`, so that two large terms never
/// cancel. Finite wherever the density is positive, even where it underflows.
///
/// # Arguments
/// As [`truncated_gaussian`].
///
/// # Returns
/// `ln G` (ln of 1/m); `−∞` for `r < 0` and `r = +∞`; `NaN` as for [`truncated_gaussian`].
///
/// # Complexity
/// O(1).
///
/// # Example
/// ```
/// use sarex_core::spatial::ln_truncated_gaussian;
/// // 40 σ into the upper tail, where G itself underflows: −40²/2 − ln √(2π) − ln Φ(1).
/// let want = -800.0 - 0.918_938_533_204_672_8 - 0.841_344_746_068_542_9_f64.ln();
/// assert!((ln_truncated_gaussian(41.0, 1.0, 1.0) - want).abs() < 1e-12);
/// assert_eq!(ln_truncated_gaussian(-1.0, 1.0, 1.0), f64::NEG_INFINITY);
/// ```
#[must_use]
pub fn ln_truncated_gaussian(r: f64, mu: f64, sigma: f64) -> f64 {
    TruncatedNormal::new(mu, sigma).map_or(f64::NAN, |g| g.ln_pdf(r))
}

/// Index of the largest value (eq. 3.6): the best estimate `z*_obj` among sample points.
///
/// # Arguments
/// * `values` — e.g. a value map from [`SpatialModel::value_map`].
///
/// # Returns
/// The first index among equal maxima; `NaN`s are skipped; `None` if `values` is empty or
/// all `NaN`.
///
/// # Complexity
/// O(n).
///
/// # Example
/// ```
/// use sarex_core::spatial::argmax;
/// assert_eq!(argmax(&[0.5, 2.0, f64::NAN, 2.0]), Some(1));
/// assert_eq!(argmax(&[f64::NAN]), None);
/// assert_eq!(argmax(&[]), None);
/// ```
#[must_use]
pub fn argmax(values: &[f64]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, &v) in values.iter().enumerate() {
        if v.is_nan() {
            continue;
        }
        match best {
            Some((_, b)) if v <= b => {}
            _ => best = Some((i, v)),
        }
    }
    best.map(|(i, _)| i)
}

/// Running count, mean and sum of squared deviations (Welford 1962).
#[derive(Clone, Copy, Debug, Default)]
struct Welford {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Welford {
    fn push(&mut self, x: f64) {
        self.n += 1;
        let delta = x - self.mean;
        self.mean += delta / self.n as f64;
        self.m2 += delta * (x - self.mean);
    }
}

/// Accumulators of one row `i` of the pair statistics, both metrics.
struct RowAccumulator {
    three_d: Vec<Welford>,
    planar: Vec<Welford>,
}

/// A run of instances of one class within one scene.
#[derive(Clone, Copy, Debug)]
struct Group {
    class: usize,
    scene: usize,
    /// Range into [`Grouped::positions`].
    start: usize,
    end: usize,
}

/// The training instances regrouped for learning: stored contiguously, scene by scene and,
/// within a scene, class by class (input order kept among instances of one class).
struct Grouped {
    positions: Vec<[f64; 3]>,
    groups: Vec<Group>,
    /// The groups of scene `k` are `groups[scene_groups[k]..scene_groups[k + 1]]`.
    scene_groups: Vec<usize>,
    /// For every class, the indices of its groups, in scene order.
    by_class: Vec<Vec<usize>>,
}

impl Grouped {
    /// Validates and regroups the scenes. O(Σ nₖ log nₖ).
    fn new(m: usize, scenes: &[Vec<(usize, [f64; 3])>]) -> Result<Self, LearnError> {
        let total: usize = scenes.iter().map(Vec::len).sum();
        let mut grouped = Grouped {
            positions: Vec::with_capacity(total),
            groups: Vec::new(),
            scene_groups: Vec::with_capacity(scenes.len() + 1),
            by_class: vec![Vec::new(); m],
        };
        let mut order: Vec<usize> = Vec::new();
        for (scene, instances) in scenes.iter().enumerate() {
            grouped.scene_groups.push(grouped.groups.len());
            for (instance, &(class, position)) in instances.iter().enumerate() {
                if class >= m {
                    return Err(LearnError::ClassOutOfRange {
                        scene,
                        instance,
                        class,
                        m,
                    });
                }
                if !position.iter().all(|c| c.is_finite()) {
                    return Err(LearnError::NonFinitePosition {
                        scene,
                        instance,
                        position,
                    });
                }
            }
            order.clear();
            order.extend(0..instances.len());
            order.sort_by_key(|&b| instances[b].0); // stable: input order within a class
            for &b in &order {
                let (class, position) = instances[b];
                let index = grouped.positions.len();
                grouped.positions.push(position);
                match grouped.groups.last_mut() {
                    Some(g) if g.scene == scene && g.class == class => g.end = index + 1,
                    _ => {
                        grouped.by_class[class].push(grouped.groups.len());
                        grouped.groups.push(Group {
                            class,
                            scene,
                            start: index,
                            end: index + 1,
                        });
                    }
                }
            }
        }
        grouped.scene_groups.push(grouped.groups.len());
        Ok(grouped)
    }

    /// Row `i` of both metrics' statistics.
    fn learn_row(&self, i: usize, m: usize) -> RowAccumulator {
        let mut row = RowAccumulator {
            three_d: vec![Welford::default(); m],
            planar: vec![Welford::default(); m],
        };
        for &g in &self.by_class[i] {
            let own = self.groups[g];
            let scene = &self.groups[self.scene_groups[own.scene]..self.scene_groups[own.scene + 1]];
            for a in own.start..own.end {
                let pa = &self.positions[a];
                for other in scene {
                    // Squared distances to the nearest instance of `other` (not `a` itself).
                    let (three_d, planar) = if other.class == i {
                        if own.end - own.start < 2 {
                            continue; // `a` is the only instance of its class here
                        }
                        let before = nearest_squared(pa, &self.positions[own.start..a]);
                        let after = nearest_squared(pa, &self.positions[a + 1..own.end]);
                        (before.0.min(after.0), before.1.min(after.1))
                    } else {
                        nearest_squared(pa, &self.positions[other.start..other.end])
                    };
                    row.three_d[other.class].push(three_d.sqrt());
                    row.planar[other.class].push(planar.sqrt());
                }
            }
        }
        row
    }
}

/// Smallest squared 3-D and planar distances from `p` to `candidates` (`∞` if empty); the
/// two minima may come from different candidates.
fn nearest_squared(p: &[f64; 3], candidates: &[[f64; 3]]) -> (f64, f64) {
    candidates
        .iter()
        .fold((f64::INFINITY, f64::INFINITY), |(best_3d, best_planar), q| {
            let planar = Metric::Planar.squared_distance(p, q);
            let dz = p[2] - q[2];
            (best_3d.min(planar + dz * dz), best_planar.min(planar))
        })
}

impl SpatialModel {
    /// Learns the pair statistics of both metrics from training scenes (eq. 3.1–3.4).
    ///
    /// For every scene, every instance `a` of class `i`, and every class `j` with at least
    /// one instance in the scene other than `a` itself, one sample
    /// `r = min over instances b ≠ a of class j of ‖a − b‖` is added to entry `(i, j)`
    /// (eq. 3.1 with method.md's nearest-instance rule); then
    ///
    /// ```text
    /// μᵢⱼ = (1/N) Σ r      (eq. 3.3)        σᵢⱼ = √((1/N) Σ (r − μᵢⱼ)²)      (eq. 3.4)
    /// ```
    ///
    /// with `N` = count. The nearest instance is chosen separately per metric (the nearest
    /// in 3-D need not be the nearest in the plane). See [`PairStats`] for the diagonal.
    ///
    /// Means and variances are accumulated with Welford's update, which is stable for
    /// samples with a large mean and a small spread. The instances are first copied into
    /// one contiguous buffer, grouped by scene and by class within a scene; then the work
    /// is split over rows `i` (rayon), each row accumulated over the scenes in input order.
    /// The result is therefore bit-for-bit the same for any number of threads, which a
    /// fold/reduce over scene chunks would not give (its floating-point merge order depends
    /// on scheduling).
    ///
    /// # Arguments
    /// * `m` — number of classes.
    /// * `scenes` — per scene, the instances present as `(class index < m, position in
    ///   metres)`; any number of instances per class, in any order.
    ///
    /// # Returns
    /// The model; pairs that never co-occur have count 0 and `None` statistics.
    ///
    /// # Errors
    /// [`LearnError::ClassOutOfRange`] for a class index ≥ `m`,
    /// [`LearnError::NonFinitePosition`] for a `NaN` or infinite coordinate (the first
    /// offending instance in input order is reported).
    ///
    /// # Complexity
    /// O(Σₖ nₖ² + m²) time for scenes of nₖ instances (one distance per ordered instance
    /// pair, one Welford update per instance and class present), O(Σₖ nₖ + m²) memory
    /// besides the output; no allocation per pair or per scene. Measured: 10,000 scenes of
    /// ~50 instances of 50 classes take ≈ 0.2 s on a 2-core VM (release build).
    ///
    /// # Example
    /// ```
    /// use sarex_core::spatial::SpatialModel;
    /// // Class 1 is 5 m from class 0 in one scene and 2 m (straight above) in another.
    /// let scenes = vec![
    ///     vec![(0, [0.0, 0.0, 0.0]), (1, [3.0, 4.0, 0.0])],
    ///     vec![(0, [0.0, 0.0, 0.0]), (1, [0.0, 0.0, 2.0])],
    /// ];
    /// let model = SpatialModel::learn(2, &scenes).unwrap();
    /// assert_eq!(model.three_d.get(0, 1), Some((3.5, 1.5)));
    /// assert_eq!(model.planar.get(0, 1), Some((2.5, 2.5)));
    /// assert_eq!(model.three_d.count(0, 1), 2);
    /// assert_eq!(model.three_d.get(0, 0), None); // one instance per scene
    /// ```
    pub fn learn(m: usize, scenes: &[Vec<(usize, [f64; 3])>]) -> Result<SpatialModel, LearnError> {
        let grouped = Grouped::new(m, scenes)?;
        let rows: Vec<RowAccumulator> = (0..m).into_par_iter().map(|i| grouped.learn_row(i, m)).collect();

        let finish = |pick: fn(&RowAccumulator) -> &[Welford]| {
            let cells = || rows.iter().flat_map(pick);
            PairStats {
                m,
                mean: cells().map(|w| (w.n > 0).then_some(w.mean)).collect(),
                std: cells()
                    .map(|w| (w.n > 0).then(|| (w.m2 / w.n as f64).sqrt()))
                    .collect(),
                count: cells().map(|w| w.n).collect(),
            }
        };
        Ok(SpatialModel {
            three_d: finish(|r| &r.three_d),
            planar: finish(|r| &r.planar),
        })
    }

    /// The statistics of one metric.
    #[must_use]
    pub fn stats(&self, metric: Metric) -> &PairStats {
        match metric {
            Metric::ThreeD => &self.three_d,
            Metric::Planar => &self.planar,
        }
    }

    /// Number of classes `m`.
    #[must_use]
    pub fn m(&self) -> usize {
        self.three_d.m
    }

    /// Value of one sample point for a target class (eq. 3.5, with method.md's reading):
    ///
    /// ```text
    /// V_i(p) = Σ_{j : class_j ≠ i, count(i, class_j) > 0}  G(‖p − r_j‖; μ_{i,j}, σ_eff) · p(x_j)
    /// σ_eff  = max(σ_{i,j}, sigma_min)
    /// ```
    ///
    /// The statistic used is entry `(i, class_j)`: the distance *from the target class* to
    /// the detected class. Detections of the target's own class, and of classes never seen
    /// with it, contribute nothing. The sum runs over the detections in input order.
    ///
    /// # Arguments
    /// * `target` — class index `i` of the object sought.
    /// * `point` — the sample point `p`, metres.
    /// * `detections` — current detections `j` (class, position `r_j` in metres, confidence).
    /// * `metric` — which distance and which learned statistics to use.
    /// * `sigma_min` — floor on σ in metres ([`DEFAULT_SIGMA_MIN`]).
    ///
    /// # Returns
    /// `V_i(p)` ≥ 0 (for non-negative confidences), in 1/m; `0` if no detection contributes.
    ///
    /// # Errors
    /// [`ValueError::TargetOutOfRange`], [`ValueError::DetectionClassOutOfRange`],
    /// [`ValueError::NonFiniteDetection`], [`ValueError::NonFinitePoint`],
    /// [`ValueError::InvalidSigmaMin`], [`ValueError::InconsistentModel`].
    ///
    /// # Complexity
    /// O(d) for d detections.
    ///
    /// # Example
    /// ```
    /// use sarex_core::spatial::{truncated_gaussian, Detection, Metric, SpatialModel};
    /// let scenes = vec![
    ///     vec![(0, [0.0, 0.0, 0.0]), (1, [1.0, 0.0, 0.0])],
    ///     vec![(0, [0.0, 0.0, 0.0]), (1, [3.0, 0.0, 0.0])],
    /// ]; // (0 → 1): μ = 2 m, σ = 1 m
    /// let model = SpatialModel::learn(2, &scenes).unwrap();
    /// let d = [Detection { class: 1, position: [0.0, 0.0, 0.0], confidence: 0.5 }];
    /// let v = model.value(0, &[0.0, 2.0, 0.0], &d, Metric::ThreeD, 0.05).unwrap();
    /// assert_eq!(v, 0.5 * truncated_gaussian(2.0, 2.0, 1.0));
    /// ```
    pub fn value(
        &self,
        target: usize,
        point: &[f64; 3],
        detections: &[Detection],
        metric: Metric,
        sigma_min: f64,
    ) -> Result<f64, ValueError> {
        let terms = ValueTerms::new(self, target, detections, metric, sigma_min)?;
        if !point.iter().all(|c| c.is_finite()) {
            return Err(ValueError::NonFinitePoint { point: 0 });
        }
        Ok(terms.eval(point))
    }

    /// Value map: [`SpatialModel::value`] at every point of a sample set (eq. 3.5), e.g. the
    /// back-projected pixels of a depth image (use [`Metric::ThreeD`]).
    ///
    /// The per-detection terms (μ, σ_eff, normalising constant, position, confidence) are
    /// computed once per call; points are evaluated in parallel (rayon) when
    /// points × contributing detections ≥ 2¹⁵. The output does not depend on the thread
    /// count: every point is summed over the detections in input order.
    ///
    /// # Arguments
    /// As [`SpatialModel::value`], with `points` in metres.
    ///
    /// # Returns
    /// One value per point, in input order. Feed it to [`argmax`] for eq. 3.6.
    ///
    /// # Errors
    /// As [`SpatialModel::value`]; [`ValueError::NonFinitePoint`] names the first bad point.
    ///
    /// # Complexity
    /// O(d + |points| · d') for d detections of which d' contribute; O(|points|) memory.
    pub fn value_map(
        &self,
        target: usize,
        points: &[[f64; 3]],
        detections: &[Detection],
        metric: Metric,
        sigma_min: f64,
    ) -> Result<Vec<f64>, ValueError> {
        let terms = ValueTerms::new(self, target, detections, metric, sigma_min)?;
        if let Some(point) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(ValueError::NonFinitePoint { point });
        }
        if terms.is_parallel_worthwhile(points.len()) {
            Ok(points
                .par_iter()
                .with_min_len(256)
                .map(|p| terms.eval(p))
                .collect())
        } else {
            Ok(points.iter().map(|p| terms.eval(p)).collect())
        }
    }

    /// Value map over the cell centres of a planar grid (eq. 3.5), the basis functions
    /// `V_i(s)` of the decision stage (use [`Metric::Planar`]).
    ///
    /// Cell `(col, row)` is evaluated at [`GridSpec::cell_centre`]; the result is
    /// row-major, index `row · width + col`, row 0 at `origin.y`.
    ///
    /// # Arguments
    /// As [`SpatialModel::value`], with `grid` giving the sample points.
    ///
    /// # Returns
    /// `width · height` values.
    ///
    /// # Errors
    /// As [`SpatialModel::value`], and [`ValueError::InvalidGridResolution`],
    /// [`ValueError::NonFiniteGridOrigin`], [`ValueError::GridTooLarge`].
    ///
    /// # Complexity
    /// O(d + width · height · d'), parallel as [`SpatialModel::value_map`].
    ///
    /// # Example
    /// ```
    /// use sarex_core::spatial::{Detection, GridSpec, Metric, SpatialModel};
    /// let scenes = vec![vec![(0, [0.0, 0.0, 0.0]), (1, [0.0, 0.25, 0.0])]];
    /// let model = SpatialModel::learn(2, &scenes).unwrap();
    /// let grid = GridSpec { width: 3, height: 2, resolution: 0.5, origin: [0.0, 0.0], z: 0.0 };
    /// let d = [Detection { class: 1, position: [0.25, 0.25, 0.0], confidence: 1.0 }];
    /// let v = model.value_grid(0, &grid, &d, Metric::Planar, 0.05).unwrap();
    /// let centre = grid.cell_centre(1, 1); // index 1 · 3 + 1 = 4
    /// assert_eq!(v[4], model.value(0, &centre, &d, Metric::Planar, 0.05).unwrap());
    /// ```
    pub fn value_grid(
        &self,
        target: usize,
        grid: &GridSpec,
        detections: &[Detection],
        metric: Metric,
        sigma_min: f64,
    ) -> Result<Vec<f64>, ValueError> {
        let terms = ValueTerms::new(self, target, detections, metric, sigma_min)?;
        if !(grid.resolution.is_finite() && grid.resolution > 0.0) {
            return Err(ValueError::InvalidGridResolution {
                resolution: grid.resolution,
            });
        }
        if !(grid.origin.iter().all(|c| c.is_finite()) && grid.z.is_finite()) {
            return Err(ValueError::NonFiniteGridOrigin {
                origin: grid.origin,
                z: grid.z,
            });
        }
        let cells = grid.cell_count().ok_or(ValueError::GridTooLarge {
            width: grid.width,
            height: grid.height,
        })?;
        let width = grid.width;
        let eval = |index: usize| terms.eval(&grid.cell_centre(index % width, index / width));
        if terms.is_parallel_worthwhile(cells) {
            Ok((0..cells).into_par_iter().with_min_len(256).map(eval).collect())
        } else {
            Ok((0..cells).map(eval).collect())
        }
    }
}

impl SpatialModel {
    /// [`SpatialModel::value_grid`] restricted to each relation's support: a detection's term
    /// is evaluated only at cells whose distance r from it satisfies |r − μ| ≤ `tail_sigmas` ·
    /// σ_eff and taken as 0 elsewhere. With `tail_sigmas` = 8 every dropped contribution is
    /// below exp(−32) ≈ 1.3·10⁻¹⁴ of its own term's peak — invisible in the `f32` basis maps
    /// of the pipeline — and the cost falls from O(cells · detections) to the cells within
    /// μ + 8σ of each detection (a few hundred on a 0.125 m grid instead of the whole map).
    ///
    /// Terms are added in detection order, as in [`SpatialModel::value_grid`], so a cell that
    /// every term reaches gets exactly the same value.
    ///
    /// # Errors
    /// As [`SpatialModel::value_grid`]; a `tail_sigmas` that is not positive is
    /// [`ValueError::InvalidSigmaMin`]-like invalid input and reported as such.
    pub fn value_grid_support(
        &self,
        target: usize,
        grid: &GridSpec,
        detections: &[Detection],
        metric: Metric,
        sigma_min: f64,
        tail_sigmas: f64,
    ) -> Result<Vec<f64>, ValueError> {
        let (terms, cells) = self.support_terms(target, grid, detections, metric, sigma_min, tail_sigmas)?;
        let w = grid.width;
        let mut values = vec![0.0; cells];
        if cells == 0 {
            return Ok(values);
        }
        let boxes: Vec<Option<SupportBox>> = terms
            .terms
            .iter()
            .map(|t| SupportBox::of(t, grid, tail_sigmas))
            .collect();
        // Rows in parallel; within a cell the terms are added in detection order.
        let fill_row = |(row, out): (usize, &mut [f64])| {
            for (t, b) in terms.terms.iter().zip(&boxes) {
                let Some(b) = *b else {
                    continue;
                };
                if row < b.r0 || row > b.r1 {
                    continue;
                }
                for (col, v) in out.iter_mut().enumerate().take(b.c1 + 1).skip(b.c0) {
                    if let Some(pdf) = b.density(terms.metric, t, grid, col, row) {
                        *v += pdf * t.confidence;
                    }
                }
            }
        };
        terms.fill_rows(&mut values, w, cells, fill_row);
        Ok(values)
    }

    /// What both support queries check first: the tail, everything
    /// [`SpatialModel::value_grid`] validates (on an empty grid: no evaluation), the terms and
    /// the grid's cell count.
    fn support_terms(
        &self,
        target: usize,
        grid: &GridSpec,
        detections: &[Detection],
        metric: Metric,
        sigma_min: f64,
        tail_sigmas: f64,
    ) -> Result<(ValueTerms, usize), ValueError> {
        if !(tail_sigmas.is_finite() && tail_sigmas > 0.0) {
            return Err(ValueError::InvalidSigmaMin {
                sigma_min: tail_sigmas,
            });
        }
        let probe = GridSpec {
            width: 0,
            height: 0,
            ..*grid
        };
        self.value_grid(target, &probe, detections, metric, sigma_min)?;
        let terms = ValueTerms::new(self, target, detections, metric, sigma_min)?;
        let cells = grid.cell_count().ok_or(ValueError::GridTooLarge {
            width: grid.width,
            height: grid.height,
        })?;
        Ok((terms, cells))
    }

    /// [`SpatialModel::value_grid_support`] with each term's densities over its support kept
    /// in `cache`: a detection seen again at the same position (the same class and bits) for
    /// the same target costs its additions only, not its densities. The result is the same
    /// bit for bit. The cache holds what the queries since its last
    /// [`TermCache::next_generation`] and the one before used.
    ///
    /// # Errors
    /// As [`SpatialModel::value_grid_support`].
    #[allow(clippy::too_many_arguments)]
    pub fn value_grid_support_cached(
        &self,
        target: usize,
        grid: &GridSpec,
        detections: &[Detection],
        metric: Metric,
        sigma_min: f64,
        tail_sigmas: f64,
        cache: &mut TermCache,
    ) -> Result<Vec<f64>, ValueError> {
        let (terms, cells) = self.support_terms(target, grid, detections, metric, sigma_min, tail_sigmas)?;
        let w = grid.width;
        let mut values = vec![0.0; cells];
        if cells == 0 {
            return Ok(values);
        }
        cache.prepare(grid, metric, sigma_min, tail_sigmas);
        let generation = cache.generation;
        // (the cache's terms for this query, in term order)
        let mut keys = Vec::with_capacity(terms.terms.len());
        for t in &terms.terms {
            let key = TermKey::new(target, t);
            let entry = cache
                .terms
                .entry(key)
                .or_insert_with(|| CachedTerm::new(&terms, t, grid, tail_sigmas));
            entry.used = generation;
            keys.push(key);
        }
        let cached: Vec<(&CachedTerm, f64)> = keys
            .iter()
            .zip(&terms.terms)
            .map(|(k, t)| (&cache.terms[k], t.confidence))
            .collect();
        let fill_row = |(row, out): (usize, &mut [f64])| {
            for &(term, confidence) in &cached {
                term.add_row(row, confidence, out);
            }
        };
        terms.fill_rows(&mut values, w, cells, fill_row);
        Ok(values)
    }
}

/// What [`SpatialModel::value_grid_support_cached`] keeps between queries: per (target,
/// detection class, position) the term's densities over its support box, for one grid, metric,
/// σ floor and tail.
#[derive(Debug, Clone, Default)]
pub struct TermCache {
    context: Option<(GridSpec, Metric, u64, u64)>,
    terms: std::collections::HashMap<TermKey, CachedTerm>,
    generation: u64,
}

impl TermCache {
    /// An empty cache.
    pub fn new() -> TermCache {
        TermCache::default()
    }

    /// Ends a generation of queries: terms no query used in the generation ending now or in the
    /// one before are dropped.
    pub fn next_generation(&mut self) {
        let generation = self.generation;
        self.terms.retain(|_, t| t.used + 1 >= generation);
        self.generation += 1;
    }

    /// Terms kept.
    pub fn len(&self) -> usize {
        self.terms.len()
    }

    /// Whether no term is kept.
    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }

    /// Empties the cache if it was filled for another grid, metric, σ floor or tail.
    fn prepare(&mut self, grid: &GridSpec, metric: Metric, sigma_min: f64, tail_sigmas: f64) {
        let context = (*grid, metric, sigma_min.to_bits(), tail_sigmas.to_bits());
        if self.context != Some(context) {
            self.terms.clear();
            self.context = Some(context);
        }
    }
}

/// A cached term's identity: the target, the detection's class and its position's bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
struct TermKey {
    target: usize,
    class: usize,
    position: [u64; 3],
}

impl TermKey {
    fn new(target: usize, t: &ValueTerm) -> TermKey {
        TermKey {
            target,
            class: t.class,
            position: t.position.map(f64::to_bits),
        }
    }
}

/// One term's densities over its support box (0 where the distance is outside [lo, hi]).
#[derive(Debug, Clone)]
struct CachedTerm {
    support: Option<SupportBox>,
    density: Vec<f64>,
    used: u64,
}

impl CachedTerm {
    fn new(terms: &ValueTerms, t: &ValueTerm, grid: &GridSpec, tail_sigmas: f64) -> CachedTerm {
        let support = SupportBox::of(t, grid, tail_sigmas);
        let density = match support {
            Some(b) => b.densities(terms.metric, t, grid),
            None => Vec::new(),
        };
        CachedTerm {
            support,
            density,
            used: 0,
        }
    }

    /// Adds density · `confidence` to `out`, row `row` of the grid, where the term reaches.
    fn add_row(&self, row: usize, confidence: f64, out: &mut [f64]) {
        let Some(b) = self.support else {
            return;
        };
        if row < b.r0 || row > b.r1 {
            return;
        }
        let n = b.c1 - b.c0 + 1;
        let densities = &self.density[(row - b.r0) * n..(row - b.r0 + 1) * n];
        for (v, &d) in out[b.c0..=b.c1].iter_mut().zip(densities) {
            // (0 outside the support: adding +0 leaves a value ≥ +0 as it was, bit for bit)
            *v += d * confidence;
        }
    }
}

/// The cells (columns c0..=c1, rows r0..=r1) and distances [lo, hi] where one term of
/// [`SpatialModel::value_grid_support`] is evaluated.
#[derive(Debug, Clone, Copy)]
struct SupportBox {
    c0: usize,
    c1: usize,
    r0: usize,
    r1: usize,
    lo: f64,
    hi: f64,
}

impl SupportBox {
    /// The cell box that can hold distances within [lo, hi] of term `t`'s position (planar
    /// distance ≤ 3-D distance, so the planar box bounds both metrics), or `None`.
    fn of(t: &ValueTerm, grid: &GridSpec, tail_sigmas: f64) -> Option<SupportBox> {
        let (w, h, res) = (grid.width, grid.height, grid.resolution);
        let hi = t.density.mu + tail_sigmas * t.density.sigma;
        if hi < 0.0 {
            return None;
        }
        let lo = (t.density.mu - tail_sigmas * t.density.sigma).max(0.0);
        let span = |centre: f64, origin: f64, n: usize| {
            let first = ((centre - hi - origin) / res - 0.5).floor().max(0.0) as usize;
            let last = (((centre + hi - origin) / res - 0.5).ceil().max(0.0) as usize).min(n - 1);
            (first, last)
        };
        let (c0, c1) = span(t.position[0], grid.origin[0], w);
        let (r0, r1) = span(t.position[1], grid.origin[1], h);
        (c0 <= c1 && r0 <= r1).then_some(SupportBox {
            c0,
            c1,
            r0,
            r1,
            lo,
            hi,
        })
    }

    /// Term `t`'s density at cell (col, row), if its distance is within [lo, hi].
    #[inline]
    fn density(&self, metric: Metric, t: &ValueTerm, grid: &GridSpec, col: usize, row: usize) -> Option<f64> {
        let r = metric.distance(&grid.cell_centre(col, row), &t.position);
        (r >= self.lo && r <= self.hi).then(|| t.density.pdf(r))
    }

    /// Term `t`'s density at every cell of the box, row by row (0 where the distance is outside
    /// [lo, hi]): [`SupportBox::density`] cell by cell, the same bits, computed in passes over
    /// a row (the columns' squared offsets once for all rows, then the distances, the
    /// log-densities and the `exp`s) rather than a cell at a time.
    fn densities(&self, metric: Metric, t: &ValueTerm, grid: &GridSpec) -> Vec<f64> {
        let n = self.c1 - self.c0 + 1;
        let centre = |col: usize, row: usize| grid.cell_centre(col, row);
        // (dx², as `Metric::squared_distance` forms it: (dx² + dy²) [+ dz²])
        let dx2: Vec<f64> = (self.c0..=self.c1)
            .map(|col| {
                let dx = centre(col, 0)[0] - t.position[0];
                dx * dx
            })
            .collect();
        let dz = grid.z - t.position[2];
        let dz2 = dz * dz;
        let mut density = vec![0.0; n * (self.r1 - self.r0 + 1)];
        for (row, out) in (self.r0..=self.r1).zip(density.chunks_exact_mut(n)) {
            let dy = centre(self.c0, row)[1] - t.position[1];
            let dy2 = dy * dy;
            match metric {
                Metric::Planar => out
                    .iter_mut()
                    .zip(&dx2)
                    .for_each(|(r, &x2)| *r = (x2 + dy2).sqrt()),
                Metric::ThreeD => out
                    .iter_mut()
                    .zip(&dx2)
                    .for_each(|(r, &x2)| *r = (x2 + dy2 + dz2).sqrt()),
            }
            let (lo, hi) = (self.lo, self.hi);
            for r in out.iter_mut() {
                let inside = *r >= lo && *r <= hi;
                *r = if inside {
                    t.density.ln_pdf(*r)
                } else {
                    f64::NEG_INFINITY
                };
            }
            for v in out.iter_mut() {
                // (exp(−∞) = +0: the cells outside, as `density`'s 0)
                *v = v.exp();
            }
        }
        density
    }
}

/// One detection's contribution to V_i, ready to evaluate.
struct ValueTerm {
    class: usize,
    position: [f64; 3],
    confidence: f64,
    density: TruncatedNormal,
}

/// The contributing detections of one value query, with their densities precomputed.
struct ValueTerms {
    metric: Metric,
    terms: Vec<ValueTerm>,
}

impl ValueTerms {
    fn new(
        model: &SpatialModel,
        target: usize,
        detections: &[Detection],
        metric: Metric,
        sigma_min: f64,
    ) -> Result<Self, ValueError> {
        let stats = model.stats(metric);
        stats
            .check_shape()
            .map_err(|detail| ValueError::InconsistentModel { metric, detail })?;
        let m = stats.m;
        if target >= m {
            return Err(ValueError::TargetOutOfRange { target, m });
        }
        if !(sigma_min.is_finite() && sigma_min > 0.0) {
            return Err(ValueError::InvalidSigmaMin { sigma_min });
        }
        let mut terms = Vec::with_capacity(detections.len());
        for (index, d) in detections.iter().enumerate() {
            if d.class >= m {
                return Err(ValueError::DetectionClassOutOfRange {
                    detection: index,
                    class: d.class,
                    m,
                });
            }
            if !(d.position.iter().all(|c| c.is_finite()) && d.confidence.is_finite()) {
                return Err(ValueError::NonFiniteDetection { detection: index });
            }
            let k = target * m + d.class;
            if d.class == target || stats.count[k] == 0 {
                continue;
            }
            let (Some(mu), Some(sigma)) = (stats.mean[k], stats.std[k]) else {
                return Err(ValueError::InconsistentModel {
                    metric,
                    detail: "an observed pair (count > 0) has no mean or std",
                });
            };
            if sigma.is_nan() || sigma < 0.0 {
                return Err(ValueError::InconsistentModel {
                    metric,
                    detail: "a standard deviation is negative or NaN",
                });
            }
            let density =
                TruncatedNormal::new(mu, sigma.max(sigma_min)).ok_or(ValueError::InconsistentModel {
                    metric,
                    detail: "a mean or standard deviation is not finite",
                })?;
            terms.push(ValueTerm {
                class: d.class,
                position: d.position,
                confidence: d.confidence,
                density,
            });
        }
        Ok(Self { metric, terms })
    }

    fn is_parallel_worthwhile(&self, points: usize) -> bool {
        points.saturating_mul(self.terms.len()) >= PARALLEL_MIN_WORK
    }

    /// Calls `fill_row` with each row of `values` (rows of `width` cells, `cells` in all): on
    /// the rayon pool when the work is worth it, else in order on this thread.
    fn fill_rows(
        &self,
        values: &mut [f64],
        width: usize,
        cells: usize,
        fill_row: impl Fn((usize, &mut [f64])) + Sync + Send,
    ) {
        if self.is_parallel_worthwhile(cells) {
            values.par_chunks_mut(width).enumerate().for_each(fill_row);
        } else {
            values.chunks_mut(width).enumerate().for_each(fill_row);
        }
    }

    fn eval(&self, point: &[f64; 3]) -> f64 {
        self.terms
            .iter()
            .map(|t| t.density.pdf(self.metric.distance(point, &t.position)) * t.confidence)
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::special::reference::{reference_table, rel_err};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A term's densities over its box, computed a row at a time, are those computed a cell at
    /// a time, bit for bit: both forms of the exponent, both metrics, a grid off the origin.
    #[test]
    fn a_support_box_densities_are_its_cell_by_cell_densities_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let grid = GridSpec {
            width: 57,
            height: 44,
            resolution: 0.125,
            origin: [-1.3, 0.7],
            z: 0.4,
        };
        let mut compared = 0;
        for case in 0..40 {
            // μ below, at and above 0 (the two forms of the exponent), narrow and wide σ
            let mu = [-0.4, 0.0, 0.3, 1.7][case % 4];
            let sigma = [0.05, 0.3, 1.1][case % 3];
            let term = ValueTerm {
                class: 0,
                position: [
                    rng.random_range(-2.0..6.5),
                    rng.random_range(0.0..6.0),
                    rng.random_range(0.0..1.0),
                ],
                confidence: 1.0,
                density: TruncatedNormal::new(mu, sigma).unwrap(),
            };
            for metric in [Metric::Planar, Metric::ThreeD] {
                let Some(b) = SupportBox::of(&term, &grid, [8.0, 2.0][case % 2]) else {
                    continue;
                };
                let rows = b.densities(metric, &term, &grid);
                let n = b.c1 - b.c0 + 1;
                assert_eq!(rows.len(), n * (b.r1 - b.r0 + 1));
                for (i, &d) in rows.iter().enumerate() {
                    let (col, row) = (b.c0 + i % n, b.r0 + i / n);
                    let one = b.density(metric, &term, &grid, col, row).unwrap_or(0.0);
                    assert_eq!(
                        d.to_bits(),
                        one.to_bits(),
                        "case {case}, {metric:?}, cell ({col}, {row})"
                    );
                    compared += usize::from(one > 0.0);
                }
            }
        }
        assert!(compared > 10_000, "{compared} cells inside a support");
    }

    /// Frame after frame, with detections that move, appear and vanish, two targets and a
    /// change of grid: the cached query gives the uncached one's values bit for bit, and the
    /// cache keeps only recent terms.
    #[test]
    fn value_grid_support_cached_equals_the_uncached_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let m = 4;
        let scenes: Vec<Vec<(usize, [f64; 3])>> = (0..200)
            .map(|_| {
                (0..6)
                    .map(|_| {
                        (
                            rng.random_range(0..m),
                            [rng.random_range(0.0..3.0), rng.random_range(0.0..3.0), 0.0],
                        )
                    })
                    .collect()
            })
            .collect();
        let model = SpatialModel::learn(m, &scenes).unwrap();
        let mut grid = GridSpec {
            width: 36,
            height: 28,
            resolution: 0.125,
            origin: [0.0, 0.0],
            z: 0.0,
        };
        let mut detections: Vec<Detection> = (0..6)
            .map(|i| Detection {
                class: i % m,
                position: [rng.random_range(0.0..4.0), rng.random_range(0.0..3.0), 0.0],
                confidence: rng.random_range(0.3..1.0),
            })
            .collect();
        let mut cache = TermCache::new();
        for frame in 0..30 {
            match frame % 5 {
                1 => detections[frame % 6].position[0] += 0.01, // one fused position moves
                2 => detections.push(Detection {
                    class: rng.random_range(0..m),
                    position: [rng.random_range(0.0..4.0), rng.random_range(0.0..3.0), 0.0],
                    confidence: 0.7,
                }),
                3 if detections.len() > 3 => {
                    detections.remove(1);
                }
                _ => {}
            }
            if frame == 20 {
                grid.width = 40; // another map: the cache starts again
            }
            for target in [0, 2] {
                let plain = model
                    .value_grid_support(target, &grid, &detections, Metric::Planar, 0.05, 8.0)
                    .unwrap();
                let cached = model
                    .value_grid_support_cached(
                        target,
                        &grid,
                        &detections,
                        Metric::Planar,
                        0.05,
                        8.0,
                        &mut cache,
                    )
                    .unwrap();
                assert!(plain.iter().any(|&v| v > 0.0));
                assert!(
                    plain.iter().zip(&cached).all(|(a, b)| a.to_bits() == b.to_bits()),
                    "frame {frame}, target {target}"
                );
            }
            cache.next_generation();
            assert!(
                cache.len() <= 4 * (detections.len() + 2),
                "frame {frame}: {} terms kept",
                cache.len()
            );
        }
    }

    #[test]
    fn value_grid_support_equals_the_full_sum_to_f32_precision() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let m = 5;
        let scenes: Vec<Vec<(usize, [f64; 3])>> = (0..200)
            .map(|_| {
                (0..8)
                    .map(|_| {
                        (
                            rng.random_range(0..m),
                            [rng.random_range(0.0..2.0), rng.random_range(0.0..2.0), 0.5],
                        )
                    })
                    .collect()
            })
            .collect();
        let model = SpatialModel::learn(m, &scenes).unwrap();
        let detections: Vec<Detection> = (0..m)
            .map(|c| Detection {
                class: c,
                position: [1.0 + 0.3 * c as f64, 2.0, 0.5],
                confidence: 0.8,
            })
            .collect();
        let grid = GridSpec {
            width: 40,
            height: 30,
            resolution: 0.125,
            origin: [0.0, 0.5],
            z: 0.5,
        };
        for metric in [Metric::Planar, Metric::ThreeD] {
            let full = model.value_grid(0, &grid, &detections, metric, 0.05).unwrap();
            let fast = model
                .value_grid_support(0, &grid, &detections, metric, 0.05, 8.0)
                .unwrap();
            let peak = full.iter().cloned().fold(0.0, f64::max);
            assert!(peak > 0.0);
            for (a, b) in full.iter().zip(&fast) {
                assert!((a - b).abs() <= 1e-12 * peak, "{a} vs {b}");
            }
        }
        assert!(
            model
                .value_grid_support(0, &grid, &detections, Metric::Planar, 0.05, 0.0)
                .is_err()
        );
    }

    // ---- truncated Gaussian ------------------------------------------------------------

    /// ∫ f over [a, b] by composite Simpson with `n` (even) panels.
    fn simpson(f: impl Fn(f64) -> f64, a: f64, b: f64, n: usize) -> f64 {
        let h = (b - a) / n as f64;
        let inner: f64 = (1..n)
            .map(|k| {
                let w = if k % 2 == 1 { 4.0 } else { 2.0 };
                w * f(a + k as f64 * h)
            })
            .sum();
        (f(a) + f(b) + inner) * h / 3.0
    }

    #[test]
    fn truncated_gaussian_integrates_to_one() {
        // (μ, σ) incl. μ < 0, μ/σ = 20 and the underflow case μ = −50, σ = 1.
        let cases: [(f64, f64); 9] = [
            (1.0, 0.5),
            (0.0, 1.0),
            (-0.5, 1.0),
            (-2.0, 0.3),
            (2.0, 0.1),
            (20.0, 1.0),
            (0.05, 0.05),
            (-50.0, 1.0),
            (-4.0, 0.1),
        ];
        for (mu, sigma) in cases {
            // The mass lies within 14σ of μ, or (μ ≤ 0) within 14σ of 0.
            let lo = (mu - 14.0 * sigma).max(0.0);
            let hi = mu.max(0.0) + 14.0 * sigma;
            let integral = simpson(|r| truncated_gaussian(r, mu, sigma), lo, hi, 200_000);
            assert!(
                (integral - 1.0).abs() < 1e-10,
                "∫G(·; {mu}, {sigma}) = {integral}"
            );
        }
    }

    #[test]
    fn truncated_gaussian_matches_mpmath() {
        let rows: Vec<_> = reference_table()
            .into_iter()
            .filter(|r| r.kind == "truncnorm")
            .collect();
        assert!(rows.len() > 500, "reference table is incomplete");
        let (mut worst, mut worst_ln) = (0.0_f64, 0.0_f64);
        for row in &rows {
            let [r, mu, sigma] = row.x;
            let ln = ln_truncated_gaussian(r, mu, sigma);
            // ln G: absolute error (a relative error of G), relative to the ln's magnitude.
            let e_ln = (ln - row.ln_value).abs() / row.ln_value.abs().max(1.0);
            worst_ln = worst_ln.max(e_ln);
            assert!(
                e_ln < 1e-13,
                "lnG({r}; {mu}, {sigma}) = {ln}, want {}",
                row.ln_value
            );
            if row.value == 0.0 {
                continue; // not a normal f64
            }
            let g = truncated_gaussian(r, mu, sigma);
            let e = rel_err(g, row.value);
            worst = worst.max(e);
            assert!(
                e < 1e-12,
                "G({r}; {mu}, {sigma}) = {g:e}, want {:e} (rel {e:e})",
                row.value
            );
        }
        eprintln!("truncated Gaussian: worst rel. error {worst:e}, ln: {worst_ln:e}");
    }

    #[test]
    fn truncated_gaussian_edge_cases() {
        assert_eq!(truncated_gaussian(-1e-300, 1.0, 1.0), 0.0);
        assert_eq!(ln_truncated_gaussian(-1.0, 1.0, 1.0), f64::NEG_INFINITY);
        assert_eq!(truncated_gaussian(f64::INFINITY, 1.0, 1.0), 0.0);
        assert!(truncated_gaussian(f64::NAN, 1.0, 1.0).is_nan());
        for sigma in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(truncated_gaussian(1.0, 1.0, sigma).is_nan(), "σ = {sigma}");
        }
        assert!(truncated_gaussian(1.0, f64::NAN, 1.0).is_nan());
        // μ = 0 from both branches' sides agrees: G(r; ±tiny, 1) → 2φ(r).
        let at_zero = truncated_gaussian(0.7, 0.0, 1.0);
        let above = truncated_gaussian(0.7, 1e-300, 1.0);
        assert!(rel_err(above, at_zero) < 1e-15);
    }

    // ---- learning ------------------------------------------------------------------------

    type Scene = Vec<(usize, [f64; 3])>;

    fn random_scenes(rng: &mut ChaCha8Rng, m: usize, s: usize, max_instances: usize) -> Vec<Scene> {
        (0..s)
            .map(|_| {
                let n = rng.random_range(0..=max_instances);
                (0..n)
                    .map(|_| {
                        let class = rng.random_range(0..m);
                        let p = [
                            rng.random_range(-5.0..5.0),
                            rng.random_range(-5.0..5.0),
                            rng.random_range(0.0..2.0),
                        ];
                        (class, p)
                    })
                    .collect()
            })
            .collect()
    }

    /// Brute force: collect every sample of (i, j) explicitly, then mean and a two-pass
    /// population std.
    fn brute_force(m: usize, scenes: &[Scene], metric: Metric) -> PairStats {
        let dist = |a: &[f64; 3], b: &[f64; 3]| match metric {
            Metric::ThreeD => ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt(),
            Metric::Planar => ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt(),
        };
        let mut samples = vec![Vec::<f64>::new(); m * m];
        for scene in scenes {
            for (a, (ci, pa)) in scene.iter().enumerate() {
                for j in 0..m {
                    let nearest = scene
                        .iter()
                        .enumerate()
                        .filter(|&(b, (cj, _))| b != a && *cj == j)
                        .map(|(_, (_, pb))| dist(pa, pb))
                        .fold(f64::INFINITY, f64::min);
                    if nearest.is_finite() {
                        samples[ci * m + j].push(nearest);
                    }
                }
            }
        }
        let mut out = PairStats {
            m,
            mean: vec![None; m * m],
            std: vec![None; m * m],
            count: vec![0; m * m],
        };
        for (k, xs) in samples.iter().enumerate() {
            out.count[k] = xs.len() as u64;
            if xs.is_empty() {
                continue;
            }
            let n = xs.len() as f64;
            let mean = xs.iter().sum::<f64>() / n;
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
            out.mean[k] = Some(mean);
            out.std[k] = Some(var.sqrt());
        }
        out
    }

    #[test]
    fn learn_matches_brute_force_both_metrics() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let m = 5;
        // Up to 12 instances of 5 classes: many classes appear several times.
        let scenes = random_scenes(&mut rng, m, 300, 12);
        let model = SpatialModel::learn(m, &scenes).unwrap();
        for metric in Metric::ALL {
            let want = brute_force(m, &scenes, metric);
            let got = model.stats(metric);
            assert_eq!(got.m, m);
            assert_eq!(got.count, want.count, "{metric} counts");
            for k in 0..m * m {
                match (got.mean[k], want.mean[k], got.std[k], want.std[k]) {
                    (Some(gm), Some(wm), Some(gs), Some(ws)) => {
                        assert!(rel_err(gm, wm) < 1e-12, "{metric} mean[{k}] {gm} vs {wm}");
                        assert!((gs - ws).abs() < 1e-12 * wm, "{metric} std[{k}] {gs} vs {ws}");
                    }
                    (None, None, None, None) => assert_eq!(got.count[k], 0),
                    other => panic!("{metric} entry {k}: {other:?}"),
                }
            }
        }
        // The test is only meaningful if it exercised the interesting cases.
        let c = &model.three_d.count;
        assert!(c.iter().all(|&n| n > 0), "some pair never co-occurred");
        assert_ne!(model.three_d.count(0, 1), scenes.len() as u64);
    }

    #[test]
    fn learn_population_std_hand_example() {
        // Distances 1 and 3 → mean 2, population std 1 (the sample std would be √2).
        let scenes = vec![
            vec![(0, [0.0, 0.0, 0.0]), (1, [1.0, 0.0, 0.0])],
            vec![(1, [0.0, 0.0, 0.0]), (0, [0.0, 3.0, 0.0])],
        ];
        let model = SpatialModel::learn(2, &scenes).unwrap();
        for metric in Metric::ALL {
            assert_eq!(model.stats(metric).get(0, 1), Some((2.0, 1.0)));
            assert_eq!(model.stats(metric).get(1, 0), Some((2.0, 1.0)));
            assert_eq!(model.stats(metric).count(0, 1), 2);
        }
    }

    #[test]
    fn learn_nearest_instance_rules() {
        // Class 0 thrice on the x axis at 0, 1, 3; class 1 once at (0, 0, 10).
        let scenes = vec![
            vec![
                (0, [0.0, 0.0, 0.0]),
                (0, [1.0, 0.0, 0.0]),
                (0, [3.0, 0.0, 0.0]),
                (1, [0.0, 0.0, 10.0]),
            ],
            vec![(0, [0.0, 0.0, 0.0]), (1, [0.0, 0.0, 1.0])], // one instance of 0: no (0,0)
        ];
        let model = SpatialModel::learn(2, &scenes).unwrap();
        let s = &model.three_d;
        // Diagonal: nearest OTHER instance: 0→1: 1, 1→0: 1, 3→1: 2.
        assert_eq!(s.count(0, 0), 3);
        let (mean, std) = s.get(0, 0).unwrap();
        assert!((mean - 4.0 / 3.0).abs() < 1e-15);
        assert!((std - (2.0f64 / 9.0).sqrt()).abs() < 1e-15);
        assert_eq!(s.count(1, 1), 0);
        assert_eq!(s.get(1, 1), None);
        // (1, 0): one sample per instance of 1, to the nearest 0: 10 (scene 1) and 1 (scene 2).
        assert_eq!(s.count(1, 0), 2);
        assert_eq!(s.get(1, 0), Some((5.5, 4.5)));
        // (0, 1): one sample per instance of 0: √100, √101, √109, and 1.
        assert_eq!(s.count(0, 1), 4);
        // Planar: 1 is straight above the origin in both scenes.
        assert_eq!(model.planar.get(1, 0), Some((0.0, 0.0)));
    }

    #[test]
    fn learn_picks_the_nearest_per_metric() {
        // Two instances of class 1: nearer in 3-D at (3, 0, 0), nearer in the plane at
        // (0, 0, 10).
        let scenes = vec![vec![
            (0, [0.0, 0.0, 0.0]),
            (1, [3.0, 0.0, 0.0]),
            (1, [0.0, 0.0, 10.0]),
        ]];
        let model = SpatialModel::learn(2, &scenes).unwrap();
        assert_eq!(model.three_d.get(0, 1), Some((3.0, 0.0)));
        assert_eq!(model.planar.get(0, 1), Some((0.0, 0.0)));
    }

    #[test]
    fn learn_is_stable_for_a_large_mean() {
        // 1e8 m + {1, 3}: naive Σx² − (Σx)²/n would lose the spread entirely.
        let scenes: Vec<Scene> = [1.0, 3.0]
            .iter()
            .map(|d| vec![(0, [0.0, 0.0, 0.0]), (1, [1e8 + d, 0.0, 0.0])])
            .collect();
        let model = SpatialModel::learn(2, &scenes).unwrap();
        assert_eq!(model.three_d.get(0, 1), Some((1e8 + 2.0, 1.0)));
    }

    #[test]
    fn learn_is_independent_of_thread_count() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let scenes = random_scenes(&mut rng, 8, 500, 20);
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| SpatialModel::learn(8, &scenes).unwrap())
        };
        let (one, two, four) = (run(1), run(2), run(4));
        let bits = |m: &SpatialModel| -> Vec<u64> {
            [&m.three_d, &m.planar]
                .iter()
                .flat_map(|s| s.mean.iter().chain(&s.std))
                .map(|v| v.map_or(u64::MAX, f64::to_bits))
                .collect()
        };
        assert_eq!(bits(&one), bits(&two));
        assert_eq!(bits(&one), bits(&four));
    }

    #[test]
    fn learn_handles_empty_input() {
        let model = SpatialModel::learn(3, &[vec![], vec![(2, [0.0; 3])]]).unwrap();
        assert_eq!(model.m(), 3);
        assert!(model.three_d.count.iter().all(|&c| c == 0));
        assert!(model.planar.mean.iter().all(Option::is_none));
        let none = SpatialModel::learn(0, &[]).unwrap();
        assert!(none.three_d.mean.is_empty());
    }

    #[test]
    fn learn_rejects_bad_input() {
        let scenes = vec![vec![(0, [0.0; 3])], vec![(0, [0.0; 3]), (2, [0.0; 3])]];
        assert_eq!(
            SpatialModel::learn(2, &scenes),
            Err(LearnError::ClassOutOfRange {
                scene: 1,
                instance: 1,
                class: 2,
                m: 2
            })
        );
        let scenes = vec![vec![(0, [0.0, f64::INFINITY, 0.0])]];
        assert!(matches!(
            SpatialModel::learn(1, &scenes),
            Err(LearnError::NonFinitePosition {
                scene: 0,
                instance: 0,
                ..
            })
        ));
    }

    // ---- value -----------------------------------------------------------------------------

    /// A model with hand-set statistics; entries not listed are unobserved.
    fn hand_model(m: usize, entries: &[(usize, usize, f64, f64)]) -> SpatialModel {
        let mut stats = PairStats {
            m,
            mean: vec![None; m * m],
            std: vec![None; m * m],
            count: vec![0; m * m],
        };
        for &(i, j, mean, std) in entries {
            stats.mean[i * m + j] = Some(mean);
            stats.std[i * m + j] = Some(std);
            stats.count[i * m + j] = 3;
        }
        SpatialModel {
            three_d: stats.clone(),
            planar: stats,
        }
    }

    /// G written out with erfc and exp, for moderate arguments where that is accurate.
    fn g_by_hand(r: f64, mu: f64, sigma: f64) -> f64 {
        let z = (r - mu) / sigma;
        let phi = (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let cdf_mu_over_sigma = 0.5 * libm::erfc(-mu / sigma / std::f64::consts::SQRT_2);
        phi / sigma / cdf_mu_over_sigma
    }

    #[test]
    fn value_equals_the_hand_sum() {
        // Target 0. (0,1): μ 1.5 σ 0.4; (0,2): μ 0.8 σ 0.3. The reverse entries differ on
        // purpose: the (target, j) entry must be used.
        let model = hand_model(
            3,
            &[
                (0, 1, 1.5, 0.4),
                (0, 2, 0.8, 0.3),
                (1, 0, 9.0, 2.0),
                (2, 0, 7.0, 1.0),
            ],
        );
        let dets = [
            Detection {
                class: 1,
                position: [1.0, 0.0, 0.5],
                confidence: 0.9,
            },
            Detection {
                class: 2,
                position: [-1.0, 2.0, 0.0],
                confidence: 0.6,
            },
        ];
        let p = [0.2, 0.7, 0.1];
        let d1 = ((0.8f64).powi(2) + 0.7f64.powi(2) + 0.4f64.powi(2)).sqrt();
        let d2 = ((1.2f64).powi(2) + 1.3f64.powi(2) + 0.1f64.powi(2)).sqrt();
        let want = g_by_hand(d1, 1.5, 0.4) * 0.9 + g_by_hand(d2, 0.8, 0.3) * 0.6;
        let got = model.value(0, &p, &dets, Metric::ThreeD, 0.05).unwrap();
        assert!(rel_err(got, want) < 1e-14, "{got} vs {want}");
        // Planar: same with dz dropped.
        let d1 = ((0.8f64).powi(2) + 0.7f64.powi(2)).sqrt();
        let d2 = ((1.2f64).powi(2) + 1.3f64.powi(2)).sqrt();
        let want = g_by_hand(d1, 1.5, 0.4) * 0.9 + g_by_hand(d2, 0.8, 0.3) * 0.6;
        let got = model.value(0, &p, &dets, Metric::Planar, 0.05).unwrap();
        assert!(rel_err(got, want) < 1e-14, "{got} vs {want}");
    }

    #[test]
    fn value_ignores_own_class_and_unseen_pairs() {
        // (0,0) is observed but the target's own class never counts; (0,2) is unobserved.
        let model = hand_model(3, &[(0, 0, 1.0, 0.5), (0, 1, 1.0, 0.5)]);
        let det = |class| Detection {
            class,
            position: [0.0; 3],
            confidence: 1.0,
        };
        let p = [1.0, 0.0, 0.0];
        let only_1 = model.value(0, &p, &[det(1)], Metric::ThreeD, 0.05).unwrap();
        let all = model
            .value(0, &p, &[det(0), det(1), det(2)], Metric::ThreeD, 0.05)
            .unwrap();
        assert_eq!(all, only_1);
        assert!(rel_err(only_1, g_by_hand(1.0, 1.0, 0.5)) < 1e-14);
        let nothing = model
            .value(0, &p, &[det(0), det(2)], Metric::ThreeD, 0.05)
            .unwrap();
        assert_eq!(nothing, 0.0);
        assert_eq!(model.value(0, &p, &[], Metric::ThreeD, 0.05).unwrap(), 0.0);
    }

    #[test]
    fn value_applies_the_sigma_floor() {
        // σ = 0 (a pair seen at one distance) is floored to sigma_min; σ above it is kept.
        let model = hand_model(3, &[(0, 1, 1.0, 0.0), (0, 2, 1.0, 0.2)]);
        let p = [1.03, 0.0, 0.0];
        let det = |class| {
            [Detection {
                class,
                position: [0.0; 3],
                confidence: 1.0,
            }]
        };
        let v = |class, floor| model.value(0, &p, &det(class), Metric::ThreeD, floor).unwrap();
        assert!(rel_err(v(1, 0.05), g_by_hand(1.03, 1.0, 0.05)) < 1e-13);
        assert!(rel_err(v(1, 0.1), g_by_hand(1.03, 1.0, 0.1)) < 1e-13);
        assert!(rel_err(v(2, 0.05), g_by_hand(1.03, 1.0, 0.2)) < 1e-13);
        assert!(rel_err(v(2, 0.3), g_by_hand(1.03, 1.0, 0.3)) < 1e-13);
    }

    #[test]
    fn value_grid_uses_cell_centres_row_major() {
        let model = hand_model(2, &[(0, 1, 0.7, 0.3)]);
        let dets = [Detection {
            class: 1,
            position: [0.4, -0.2, 5.0],
            confidence: 0.8,
        }];
        let grid = GridSpec {
            width: 5,
            height: 3,
            resolution: 0.25,
            origin: [-0.5, -1.0],
            z: 2.0,
        };
        let v = model.value_grid(0, &grid, &dets, Metric::Planar, 0.05).unwrap();
        assert_eq!(v.len(), 15);
        for row in 0..3 {
            for col in 0..5 {
                // Independent of cell_centre: the centre written out.
                let centre = [
                    -0.5 + 0.25 * col as f64 + 0.125,
                    -1.0 + 0.25 * row as f64 + 0.125,
                    2.0,
                ];
                let d = ((centre[0] - 0.4).powi(2) + (centre[1] + 0.2).powi(2)).sqrt();
                let want = g_by_hand(d, 0.7, 0.3) * 0.8;
                let got = v[row * 5 + col];
                assert!(rel_err(got, want) < 1e-13, "cell ({col}, {row})");
            }
        }
    }

    #[test]
    fn value_map_parallel_path_matches_pointwise_values() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let model = hand_model(4, &[(0, 1, 1.0, 0.3), (0, 2, 2.0, 0.5), (0, 3, 0.5, 0.1)]);
        let dets: Vec<Detection> = (1..4)
            .map(|class| Detection {
                class,
                position: [rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), 0.5],
                confidence: rng.random_range(0.2..1.0),
            })
            .collect();
        let points: Vec<[f64; 3]> = (0..20_000)
            .map(|_| {
                [
                    rng.random_range(-3.0..3.0),
                    rng.random_range(-3.0..3.0),
                    rng.random_range(0.0..1.0),
                ]
            })
            .collect();
        assert!(points.len() * dets.len() >= PARALLEL_MIN_WORK);
        let map = model.value_map(0, &points, &dets, Metric::ThreeD, 0.05).unwrap();
        for (p, v) in points.iter().zip(&map) {
            let single = model.value(0, p, &dets, Metric::ThreeD, 0.05).unwrap();
            assert_eq!(v.to_bits(), single.to_bits());
        }
        let best = argmax(&map).unwrap();
        assert!(map.iter().all(|&v| v <= map[best]));
    }

    #[test]
    fn value_rejects_bad_input() {
        let model = hand_model(2, &[(0, 1, 1.0, 0.5)]);
        let ok = Detection {
            class: 1,
            position: [0.0; 3],
            confidence: 1.0,
        };
        let p = [0.0; 3];
        let v = |target, dets: &[Detection], floor| model.value(target, &p, dets, Metric::ThreeD, floor);
        assert_eq!(
            v(2, &[ok], 0.05),
            Err(ValueError::TargetOutOfRange { target: 2, m: 2 })
        );
        let bad_class = Detection { class: 5, ..ok };
        assert_eq!(
            v(0, &[ok, bad_class], 0.05),
            Err(ValueError::DetectionClassOutOfRange {
                detection: 1,
                class: 5,
                m: 2
            })
        );
        let nan_conf = Detection {
            confidence: f64::NAN,
            ..ok
        };
        assert_eq!(
            v(0, &[nan_conf], 0.05),
            Err(ValueError::NonFiniteDetection { detection: 0 })
        );
        for floor in [0.0, -1.0, f64::NAN] {
            assert!(matches!(
                v(0, &[ok], floor),
                Err(ValueError::InvalidSigmaMin { .. })
            ));
        }
        assert_eq!(
            model.value_map(0, &[p, [f64::NAN, 0.0, 0.0]], &[ok], Metric::ThreeD, 0.05),
            Err(ValueError::NonFinitePoint { point: 1 })
        );
        let grid = GridSpec {
            width: 2,
            height: 2,
            resolution: 0.0,
            origin: [0.0; 2],
            z: 0.0,
        };
        assert!(matches!(
            model.value_grid(0, &grid, &[ok], Metric::Planar, 0.05),
            Err(ValueError::InvalidGridResolution { .. })
        ));
        let huge = GridSpec {
            width: usize::MAX,
            height: 2,
            resolution: 1.0,
            ..grid
        };
        assert!(matches!(
            model.value_grid(0, &huge, &[ok], Metric::Planar, 0.05),
            Err(ValueError::GridTooLarge { .. })
        ));
        let mut broken = model.clone();
        broken.planar.count.pop();
        assert!(matches!(
            broken.value(0, &p, &[ok], Metric::Planar, 0.05),
            Err(ValueError::InconsistentModel {
                metric: Metric::Planar,
                ..
            })
        ));
    }

    #[test]
    fn argmax_ties_and_nans() {
        assert_eq!(argmax(&[1.0, 3.0, 3.0, 2.0]), Some(1));
        assert_eq!(argmax(&[f64::NAN, 0.0, f64::NAN, 0.0]), Some(1));
        assert_eq!(argmax(&[f64::NEG_INFINITY, f64::NEG_INFINITY]), Some(0));
        assert_eq!(argmax(&[0.0, f64::INFINITY]), Some(1));
        assert_eq!(argmax(&[f64::NAN, f64::NAN]), None);
        assert_eq!(argmax(&[]), None);
    }

    #[test]
    fn metric_names_round_trip() {
        assert_eq!(serde_json::to_string(&Metric::ThreeD).unwrap(), "\"3d\"");
        assert_eq!(serde_json::to_string(&Metric::Planar).unwrap(), "\"planar\"");
        let m: Metric = serde_json::from_str("\"planar\"").unwrap();
        assert_eq!(m, Metric::Planar);
        for m in Metric::ALL {
            assert_eq!(m.to_string().parse::<Metric>(), Ok(m));
        }
        assert!("3D".parse::<Metric>().is_err());
    }

    // ---- timing (run by hand: `cargo test --release -p sarex-core -- --ignored --nocapture`)

    #[test]
    #[ignore = "timing, not a check; run in release"]
    fn time_learn_10000_scenes_50_classes() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let scenes = random_scenes(&mut rng, 50, 10_000, 100);
        let instances: usize = scenes.iter().map(Vec::len).sum();
        let start = std::time::Instant::now();
        let model = SpatialModel::learn(50, &scenes).unwrap();
        let learn = start.elapsed();
        let grid = GridSpec {
            width: 200,
            height: 200,
            resolution: 0.05,
            origin: [-5.0, -5.0],
            z: 0.0,
        };
        let dets: Vec<Detection> = (1..50)
            .map(|class| Detection {
                class,
                position: [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0), 0.5],
                confidence: 0.8,
            })
            .collect();
        let start = std::time::Instant::now();
        let v = model
            .value_grid(0, &grid, &dets, Metric::Planar, DEFAULT_SIGMA_MIN)
            .unwrap();
        let grid_time = start.elapsed();
        eprintln!(
            "learn: {} scenes, {instances} instances, m = 50: {learn:?} ({} threads); \
             value_grid 200×200 × 49 detections: {grid_time:?} (max {:e})",
            scenes.len(),
            rayon::current_num_threads(),
            v[argmax(&v).unwrap()]
        );
    }
}
