//! Object–affordance relationships (method.md §2, eq. 3.7–3.23).
//!
//! *Learning* fits one linear map from object evidence to concept (affordance / activity)
//! evidence over all training scenes at once: with `X` (s × m) the objects present in each
//! scene and `Y` (s × n) each scene's concept labels normalised to sum 1,
//! `W = argmin ‖X W − Y‖_F = X⁺ Y`, the minimum-norm least-squares solution, and
//! `M = Wᵀ` (n × m) is the object–affordance matrix ([`AffordanceModel::learn`],
//! [`normalise_labels`]). The seed also states that each row of `M` is a distribution over
//! classes (eq. 3.7); [`Fit::Simplex`] fits under that constraint instead
//! ([`AffordanceModel::learn_simplex`]), and [`AffordanceModel::learn_with`] takes the choice
//! as an argument.
//!
//! *Querying* turns the current detection confidences `x` into concept probabilities
//! `y = M x`, correlated objects `x* = Mᵀ y`, "neediness" `z = x* − x`, and an order in which
//! to search for the objects not yet found ([`AffordanceModel::query`]).
//!
//! ```
//! use nalgebra::DMatrix;
//! use sarex_core::affordance::{normalise_labels, AffordanceModel, DEFAULT_TAU};
//!
//! // Classes: 0 plate, 1 fork, 2 book. Concepts: 0 eating, 1 reading.
//! let objects = DMatrix::from_row_slice(4, 3, &[
//!     1.0, 1.0, 0.0, //
//!     1.0, 1.0, 0.0, //
//!     0.0, 0.0, 1.0, //
//!     1.0, 0.0, 0.0, // a plate alone, no label: skipped
//! ]);
//! let labels = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
//! let data = normalise_labels(&objects, &labels).unwrap();
//! assert_eq!(data.skipped, vec![3]);
//! let model = AffordanceModel::learn(&data.x, &data.y).unwrap();
//! // A plate is seen: eating is likely, so the fork is the most needed object.
//! let q = model.query(&[0.9, 0.0, 0.0], DEFAULT_TAU).unwrap();
//! assert_eq!(q.search_order, vec![1, 2]); // the plate (0.9 ≥ τ) is left out
//! ```
//!
//! # References
//!
//! * The seed thesis draft, §3.4 (eq. 3.7–3.23).
//! * G. H. Golub, C. F. Van Loan, *Matrix Computations*, 4th ed., §5.5 (rank-deficient least
//!   squares, the SVD solution) and §5.4.5 (R-SVD: QR first when s ≫ m; T. F. Chan, "An
//!   improved algorithm for computing the singular value decomposition", ACM TOMS 8 (1982)).
//! * `numpy.linalg.lstsq` / LAPACK `dgelsd`, for the relative singular-value cut-off.
//! * M. R. Hestenes, "Inversion of matrices by biorthogonalization and related results",
//!   J. SIAM 6 (1958); J. Demmel, K. Veselić, "Jacobi's method is more accurate than QR",
//!   SIAM J. Matrix Anal. Appl. 13 (1992); Z. Drmač, K. Veselić, "New fast and accurate Jacobi
//!   SVD algorithm I", SIAM J. Matrix Anal. Appl. 29 (2008) (QR, then one-sided Jacobi on `R`:
//!   LAPACK `dgejsv`). The SVD here; see [`AffordanceModel::learn`] for why not nalgebra's.
//! * C. L. Lawson, R. J. Hanson, *Solving Least Squares Problems*, Prentice-Hall 1974, ch. 23
//!   (the NNLS active-set method); J. Nocedal, S. J. Wright, *Numerical Optimization*, 2nd ed.,
//!   §16.5 (primal active-set methods for convex QP). The simplex fit.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Default confidence from which a detected class counts as found and is left out of the
/// search order (method.md §2).
pub const DEFAULT_TAU: f64 = 0.5;

/// Training data ready for [`AffordanceModel::learn`]: the scenes that carry at least one
/// concept label, with their labels normalised (eq. 3.9).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingSet {
    /// Object evidence of the kept scenes, s' × m (rows of the input `x`, in input order).
    pub x: DMatrix<f64>,
    /// Normalised concept labels of the kept scenes, s' × n; every row sums to 1.
    pub y: DMatrix<f64>,
    /// Input indices of the kept scenes (row `k` of `x`, `y` is input scene `kept[k]`).
    pub kept: Vec<usize>,
    /// Input indices of the scenes skipped for having no concept label: warn about these.
    pub skipped: Vec<usize>,
}

/// Error of [`normalise_labels`].
#[derive(Clone, Debug, PartialEq, Error)]
pub enum LabelError {
    /// `x` and `labels` do not have one row per scene each.
    #[error("object matrix has {x_rows} scenes but the label matrix has {label_rows}")]
    RowCountMismatch {
        /// Rows of the object matrix.
        x_rows: usize,
        /// Rows of the label matrix.
        label_rows: usize,
    },
    /// A label is negative, `NaN` or infinite.
    #[error("scene {scene}, concept {concept}: label {value} must be finite and non-negative")]
    InvalidLabel {
        /// Scene (row) index.
        scene: usize,
        /// Concept (column) index.
        concept: usize,
        /// The rejected value.
        value: f64,
    },
}

/// Normalises per-scene concept labels to sum 1 across concepts (eq. 3.9), skipping scenes
/// without any label.
///
/// ```text
/// y_j^k = ℓ_j^k / Σ_j' ℓ_j'^k     for every scene k with Σ_j' ℓ_j'^k > 0
/// ```
///
/// Labels are normally 0/1 (concept `j` occurs in scene `k`); non-negative weights are
/// accepted and normalised the same way. A scene whose labels are all 0 carries no concept
/// information; it is dropped (from `x` too, keeping rows aligned) and listed in
/// [`TrainingSet::skipped`], for the caller to report as a warning.
///
/// # Arguments
/// * `x` — object evidence, s × m: `x_i^k` = 1 if class `i` is in scene `k` (or a detector
///   confidence in [0, 1]). Not inspected here; [`AffordanceModel::learn`] validates it.
/// * `labels` — concept labels, s × n.
///
/// # Returns
/// The kept scenes' `x` rows and normalised `y` rows, and which scenes were kept / skipped.
///
/// # Errors
/// [`LabelError::RowCountMismatch`] if the row counts differ;
/// [`LabelError::InvalidLabel`] for a negative or non-finite label.
///
/// # Complexity
/// O(s · (m + n)).
///
/// # Example
/// ```
/// use nalgebra::DMatrix;
/// use sarex_core::affordance::normalise_labels;
/// let x = DMatrix::from_row_slice(3, 1, &[1.0, 1.0, 0.0]);
/// let labels = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
/// let t = normalise_labels(&x, &labels).unwrap();
/// assert_eq!(t.y, DMatrix::from_row_slice(2, 2, &[0.5, 0.5, 0.0, 1.0]));
/// assert_eq!((t.kept, t.skipped), (vec![0, 2], vec![1]));
/// assert_eq!(t.x, DMatrix::from_row_slice(2, 1, &[1.0, 0.0]));
/// ```
pub fn normalise_labels(x: &DMatrix<f64>, labels: &DMatrix<f64>) -> Result<TrainingSet, LabelError> {
    if x.nrows() != labels.nrows() {
        return Err(LabelError::RowCountMismatch {
            x_rows: x.nrows(),
            label_rows: labels.nrows(),
        });
    }
    let mut kept = Vec::with_capacity(labels.nrows());
    let mut skipped = Vec::new();
    let mut sums = Vec::with_capacity(labels.nrows());
    for (scene, row) in labels.row_iter().enumerate() {
        if let Some((concept, &value)) = row
            .iter()
            .enumerate()
            .find(|&(_, v)| !(v.is_finite() && *v >= 0.0))
        {
            return Err(LabelError::InvalidLabel {
                scene,
                concept,
                value,
            });
        }
        let sum = row.sum();
        if sum > 0.0 {
            kept.push(scene);
            sums.push(sum);
        } else {
            skipped.push(scene);
        }
    }
    let x_kept = x.select_rows(&kept);
    let mut y = labels.select_rows(&kept);
    for (mut row, sum) in y.row_iter_mut().zip(&sums) {
        row /= *sum;
    }
    Ok(TrainingSet {
        x: x_kept,
        y,
        kept,
        skipped,
    })
}

/// How the object–affordance matrix `M` is fitted to the training scenes.
///
/// Stored in the model file as `"least_squares"` or `"simplex"`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fit {
    /// The minimum-norm least-squares `M` of eq. 3.11–3.14 ([`AffordanceModel::learn`]): rows
    /// need not be non-negative nor sum to 1.
    #[default]
    LeastSquares,
    /// Least squares with every row of `M` on the probability simplex, as eq. 3.7 states
    /// ([`AffordanceModel::learn_simplex`]).
    Simplex,
}

impl Fit {
    /// The name used in the model file: `least_squares` or `simplex`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Fit::LeastSquares => "least_squares",
            Fit::Simplex => "simplex",
        }
    }
}

impl std::fmt::Display for Fit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// How the fit behind an [`AffordanceModel`] went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum FitReport {
    /// [`Fit::LeastSquares`].
    LeastSquares(LeastSquaresReport),
    /// [`Fit::Simplex`].
    Simplex(SimplexReport),
}

/// How the simplex fit ([`AffordanceModel::learn_simplex`]) went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimplexReport {
    /// Number of training scenes `s`.
    pub scenes: usize,
    /// Residual `‖X W − Y‖_F` of the solution.
    pub residual_norm: f64,
    /// Active-set iterations (solves of a KKT system), one entry per concept.
    pub iterations: Vec<usize>,
    /// Largest violation of the KKT conditions over all concepts, in the units of the
    /// gradient `Gw − c`: `max(|μ_i|` on the support, `max(0, −μ_i)` off it`)`.
    pub kkt_residual: f64,
    /// The tolerance `τ` below which a negative multiplier counted as zero (the largest over
    /// the concepts; see [`AffordanceModel::learn_simplex`]).
    pub kkt_tolerance: f64,
}

/// How the least-squares fit ([`AffordanceModel::learn`]) went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LeastSquaresReport {
    /// Number of training scenes `s`.
    pub scenes: usize,
    /// Singular values of `X`, descending (`min(s, m)` of them).
    pub singular_values: Vec<f64>,
    /// The cut-off `max(s, m) · ε · σ_max`: singular values at or below it were dropped.
    pub cutoff: f64,
    /// Numerical rank of `X`: the number of singular values above `cutoff`.
    pub rank: usize,
    /// Residual `‖X W − Y‖_F` of the solution.
    pub residual_norm: f64,
}

/// The object–affordance matrix `M` (method.md §2) and its queries.
#[derive(Clone, Debug, PartialEq)]
pub struct AffordanceModel {
    /// `M = Wᵀ`, n concepts × m classes (eq. 3.13–3.14): `M[(j, i)]` is the weight of class
    /// `i`'s evidence in concept `j`. With [`Fit::LeastSquares`] the raw least-squares
    /// solution, whose rows need not sum to 1 (see [`AffordanceModel::row_sums`]); with
    /// [`Fit::Simplex`] every row is non-negative and sums to 1.
    pub matrix: DMatrix<f64>,
    /// How `matrix` was fitted. [`AffordanceModel::from_matrix`] sets
    /// [`Fit::LeastSquares`]; a caller that knows better (a model file) sets it.
    pub fit: Fit,
    /// Diagnostics of the fit; `None` for a model made by [`AffordanceModel::from_matrix`].
    pub report: Option<FitReport>,
}

/// Error of [`AffordanceModel::learn`].
#[derive(Clone, Debug, PartialEq, Error)]
pub enum LearnError {
    /// `x` and `y` do not have one row per scene each.
    #[error("object matrix has {x_rows} scenes but the concept matrix has {y_rows}")]
    RowCountMismatch {
        /// Rows of `x`.
        x_rows: usize,
        /// Rows of `y`.
        y_rows: usize,
    },
    /// There are no scenes, no classes or no concepts to learn from.
    #[error("nothing to learn from: {scenes} scenes, {classes} classes, {concepts} concepts")]
    Empty {
        /// Rows of `x` (scenes).
        scenes: usize,
        /// Columns of `x` (classes).
        classes: usize,
        /// Columns of `y` (concepts).
        concepts: usize,
    },
    /// An entry of `x` is `NaN` or infinite.
    #[error("object matrix entry (scene {scene}, class {class}) is not finite")]
    NonFiniteObjects {
        /// Row.
        scene: usize,
        /// Column.
        class: usize,
    },
    /// An entry of `y` is `NaN` or infinite.
    #[error("concept matrix entry (scene {scene}, concept {concept}) is not finite")]
    NonFiniteConcepts {
        /// Row.
        scene: usize,
        /// Column.
        concept: usize,
    },
    /// The SVD iteration did not converge (not expected for finite input).
    #[error("the singular value decomposition did not converge")]
    SvdDidNotConverge,
    /// The simplex fit's active-set method did not terminate (not expected: each step
    /// lowers the objective, and a support set never repeats).
    #[error("the simplex fit of concept {concept} did not terminate")]
    SimplexDidNotConverge {
        /// Concept (column of `y`).
        concept: usize,
    },
}

/// Error of [`AffordanceModel::from_matrix`].
#[derive(Clone, Debug, PartialEq, Error)]
pub enum FromMatrixError {
    /// The data does not hold `n · m` entries.
    #[error("{len} entries given for a {n} × {m} matrix")]
    LengthMismatch {
        /// Rows (concepts).
        n: usize,
        /// Columns (classes).
        m: usize,
        /// Entries given.
        len: usize,
    },
    /// An entry is `NaN` or infinite.
    #[error("entry (concept {concept}, class {class}) is not finite")]
    NonFinite {
        /// Row.
        concept: usize,
        /// Column.
        class: usize,
    },
}

/// Error of [`AffordanceModel::query`].
#[derive(Clone, Debug, PartialEq, Error)]
pub enum QueryError {
    /// The confidence vector does not have one entry per class.
    #[error("{found} confidences given for {expected} classes")]
    WrongLength {
        /// The model's `m`.
        expected: usize,
        /// Entries given.
        found: usize,
    },
    /// A confidence is `NaN` or infinite.
    #[error("confidence of class {class} is not finite")]
    NonFiniteConfidence {
        /// Class index.
        class: usize,
    },
    /// `tau` is `NaN`.
    #[error("tau must not be NaN")]
    InvalidTau,
}

/// Result of [`AffordanceModel::query`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Query {
    /// Concept probabilities `y = M x` (eq. 3.16), one per concept.
    pub y: Vec<f64>,
    /// Correlated objects `x* = Mᵀ y` (eq. 3.17), one per class.
    pub x_star: Vec<f64>,
    /// Neediness `z = x* − x = (MᵀM − I) x` (eq. 3.19–3.22), one per class.
    pub z: Vec<f64>,
    /// Classes to search for, most needed first (eq. 3.23): by `z` descending, ties by lower
    /// class index, leaving out classes already detected with confidence ≥ τ.
    pub search_order: Vec<usize>,
}

impl AffordanceModel {
    /// Learns the object–affordance matrix from training scenes (eq. 3.11–3.14).
    ///
    /// ```text
    /// W = argmin_W ‖X W − Y‖_F = X⁺ Y  (minimum-norm),   M = Wᵀ
    /// X⁺ = V Σ⁺ Uᵀ,   Σ⁺ᵢᵢ = 1/σᵢ if σᵢ > max(s, m) · ε · σ_max, else 0
    /// ```
    ///
    /// All concepts are solved at once (the seed solves them one at a time; the columns of
    /// `W` are the same). The cut-off is numpy's (`lstsq`/`pinv` with the default `rcond`):
    /// relative to the largest singular value, so scaling `X` does not change the rank.
    /// A rank-deficient `X` (two classes that always appear together, a class that never
    /// appears) is not an error: the dropped directions get zero weight, which is the
    /// minimum-norm solution, and classes that always co-occur share their weight equally.
    /// The seed's normal-equations form (eq. 3.13) agrees with this whenever `XᵀX` is
    /// invertible, but squares the condition number; it is not used.
    ///
    /// For `s ≥ m`, `X` is first reduced by a Householder QR, `X = Q R`, and the SVD taken
    /// of the m × m `R` (same singular values; Chan's R-SVD), with `QᵀY` formed by applying
    /// the reflections, never `Q` itself. For `s < m` the SVD is taken of `Xᵀ`.
    ///
    /// The SVD is one-sided Jacobi (Hestenes; Demmel–Veselić), swept until every pair of
    /// columns is orthogonal to `√rows · ε` relative to their norms (LAPACK `dgesvj`'s test).
    /// It is not nalgebra's bidiagonal QR SVD: on a (nearly) singular `R`, which is what a
    /// rank-deficient `X` gives, that one can return orthonormal `U`, `V` whose product with
    /// `Σ` is not `R` (relative error about 1e-3 measured here on generated scenes; nalgebra
    /// issue #1172), and the solution then misses the least-squares fit by as much.
    ///
    /// # Arguments
    /// * `x` — object evidence, s × m (1 if class `i` is in scene `k`, or a confidence).
    /// * `y` — concept labels, s × n, each row normalised to sum 1 (see
    ///   [`normalise_labels`]; not re-checked here).
    ///
    /// # Returns
    /// The model ([`Fit::LeastSquares`]), with a [`LeastSquaresReport`] (singular values,
    /// cut-off, rank, residual).
    ///
    /// # Errors
    /// [`LearnError::RowCountMismatch`], [`LearnError::Empty`] (s, m or n is 0),
    /// [`LearnError::NonFiniteObjects`], [`LearnError::NonFiniteConcepts`],
    /// [`LearnError::SvdDidNotConverge`] (more than 100 Jacobi sweeps; Jacobi converges
    /// quadratically, typically in under 10).
    ///
    /// # Complexity
    /// O(s m² + s m n + m³ · sweeps) time: the QR, `QᵀY` and the residual, and the Jacobi
    /// sweeps over `R`; O(s (m + n)) memory. (For s < m: O(m s² · sweeps) for the SVD.)
    ///
    /// # Example
    /// ```
    /// use nalgebra::DMatrix;
    /// use sarex_core::affordance::{AffordanceModel, Fit};
    /// // Class 0 ↔ concept 0, class 1 ↔ concept 1; a scene with both splits its label.
    /// let x = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
    /// let y = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 0.5, 0.5]);
    /// let model = AffordanceModel::learn(&x, &y).unwrap();
    /// // Normal equations by hand: M = [[5/6, −1/6]; [−1/6, 5/6]].
    /// let want = DMatrix::from_row_slice(2, 2, &[5.0, -1.0, -1.0, 5.0]) / 6.0;
    /// assert!((&model.matrix - want).abs().max() < 1e-15);
    /// assert_eq!((model.fit, model.rank()), (Fit::LeastSquares, Some(2)));
    /// // Rows sum to 2/3, not 1: eq. 3.7 does not hold for least squares.
    /// assert!(model.row_sums().iter().all(|s| (s - 2.0 / 3.0).abs() < 1e-15));
    /// ```
    pub fn learn(x: &DMatrix<f64>, y: &DMatrix<f64>) -> Result<Self, LearnError> {
        check_training_set(x, y)?;
        let (s, m) = x.shape();

        // The SVD of X as left vectors, singular values, right vectors, and the matching
        // right-hand side B, so that W = right_r Σ_r⁻¹ left_rᵀ B.
        let (left, singular_values, right, b) = if s >= m {
            // R = U Σ Vᵀ, so X = (Q U) Σ Vᵀ, and (Q U)ᵀ Y = Uᵀ (QᵀY)₁..ₘ.
            let qr = x.clone().qr();
            let mut qt_y = y.clone();
            qr.q_tr_mul(&mut qt_y);
            let svd = jacobi_svd(qr.r()).ok_or(LearnError::SvdDidNotConverge)?;
            (svd.u, svd.singular_values, svd.v, qt_y.rows(0, m).into_owned())
        } else {
            // Xᵀ = P Σ Tᵀ, so X = T Σ Pᵀ: T is on the left, P on the right.
            let svd = jacobi_svd(x.transpose()).ok_or(LearnError::SvdDidNotConverge)?;
            (svd.v, svd.singular_values, svd.u, y.clone())
        };
        let sigma_max = singular_values.first().copied().unwrap_or(0.0);
        let cutoff = s.max(m) as f64 * f64::EPSILON * sigma_max;
        let rank = singular_values.iter().filter(|&&v| v > cutoff).count();

        // W = V_r Σ_r⁻¹ U_rᵀ B over the kept singular triplets (sorted descending).
        let mut ut_b = left.columns(0, rank).tr_mul(&b);
        for (mut row, &sv) in ut_b.row_iter_mut().zip(&singular_values) {
            row /= sv;
        }
        let w = right.columns(0, rank) * ut_b;

        let residual_norm = (x * &w - y).norm();
        Ok(Self {
            matrix: w.transpose(),
            fit: Fit::LeastSquares,
            report: Some(FitReport::LeastSquares(LeastSquaresReport {
                scenes: s,
                singular_values,
                cutoff,
                rank,
                residual_norm,
            })),
        })
    }

    /// Learns the object–affordance matrix with the given [`Fit`]: [`AffordanceModel::learn`]
    /// for [`Fit::LeastSquares`], [`AffordanceModel::learn_simplex`] for [`Fit::Simplex`].
    ///
    /// # Errors
    /// Those of the learner chosen.
    ///
    /// # Example
    /// ```
    /// use nalgebra::DMatrix;
    /// use sarex_core::affordance::{AffordanceModel, Fit};
    /// let x = DMatrix::<f64>::identity(2, 2);
    /// let y = DMatrix::from_row_slice(2, 1, &[1.0, 0.5]);
    /// let ls = AffordanceModel::learn_with(&x, &y, Fit::LeastSquares).unwrap();
    /// let simplex = AffordanceModel::learn_with(&x, &y, Fit::Simplex).unwrap();
    /// assert_eq!((ls.fit, simplex.fit), (Fit::LeastSquares, Fit::Simplex));
    /// assert_eq!(ls.matrix, AffordanceModel::learn(&x, &y).unwrap().matrix);
    /// ```
    pub fn learn_with(x: &DMatrix<f64>, y: &DMatrix<f64>, fit: Fit) -> Result<Self, LearnError> {
        match fit {
            Fit::LeastSquares => Self::learn(x, y),
            Fit::Simplex => Self::learn_simplex(x, y),
        }
    }

    /// Learns the object–affordance matrix with every row of `M` on the probability simplex
    /// (eq. 3.7 imposed on eq. 3.11), one concept at a time.
    ///
    /// ```text
    /// w_j = argmin_w ‖X w − y_j‖²   subject to   w ≥ 0,  Σ_i w_i = 1        (3.7, 3.11)
    ///     = argmin_w ½ wᵀ G w − c_jᵀ w   with   G = XᵀX (m × m),  c_j = Xᵀ y_j
    /// M = Wᵀ,   W = [w_1 … w_n]
    /// ```
    ///
    /// A convex quadratic programme per concept, solved exactly (to rounding) by a primal
    /// active-set method: Lawson and Hanson's NNLS, with the equality constraint carried in
    /// every subproblem. Start at the best single class (the vertex `e_i` with the least
    /// objective, ties to the lower index). On the current support `P`, the KKT conditions
    /// are
    ///
    /// ```text
    /// G_PP w_P − c_P = λ 1,   1ᵀ w_P = 1,   μ = G w − c − λ 1 ≥ 0 off P
    /// ```
    ///
    /// While some class `t ∉ P` has `μ_t < −τ` (moving weight to it lowers the objective),
    /// bring in the most negative one and solve the bordered system
    /// `[[G_PP, 1], [1ᵀ, 0]] [z; −λ] = [c_P; 1]`; if some `z_i ≤ 0`, step from `w` towards
    /// `z` until the first weight reaches 0, drop it from `P`, and solve again. A class whose
    /// entry makes no progress (its own `z_t ≤ 0`, or a singular system: a rounding-level
    /// tie) is set aside until the next successful step. The number of steps is finite: the
    /// objective falls at each, so no support repeats.
    ///
    /// `τ = 16 · m · ε · (max|G| + max|c|)` is the rounding level of `μ`: the method does
    /// not iterate to a tolerance, `τ` only decides whether a multiplier is negative. The
    /// KKT residual actually reached is reported ([`SimplexReport::kkt_residual`]). Each
    /// row is divided by its sum at the end (a change of order ε), so it sums to 1 to
    /// rounding; entries outside the support are exactly 0.
    ///
    /// Where the unconstrained least-squares `W` already has its columns on the simplex,
    /// this is that `W`. When `X` is rank-deficient the fitted values `X w_j` are still
    /// unique but `w_j` need not be: of two classes that always appear together, the
    /// method's entering rule brings in only the first (a second one with the same column
    /// cannot lower the objective), so it carries the weight the least-squares fit would
    /// split between them.
    ///
    /// # Arguments
    /// * `x` — object evidence, s × m, as for [`AffordanceModel::learn`].
    /// * `y` — concept labels, s × n, as for [`AffordanceModel::learn`].
    ///
    /// # Returns
    /// The model ([`Fit::Simplex`]), with a [`SimplexReport`].
    ///
    /// # Errors
    /// [`LearnError::RowCountMismatch`], [`LearnError::Empty`] (s, m or n is 0),
    /// [`LearnError::NonFiniteObjects`], [`LearnError::NonFiniteConcepts`],
    /// [`LearnError::SimplexDidNotConverge`] (more than `10 m + 100` steps for a concept).
    ///
    /// # Complexity
    /// O(s m² + s m n) to form `G`, `XᵀY` and the residual; then per concept
    /// O(k · (m² + p³)) for k steps with supports of at most p classes (k is typically
    /// about p; the worst case bound is O(n m⁴)), independent of s. O(m² + s (m + n)) memory.
    ///
    /// # Example
    /// ```
    /// use nalgebra::DMatrix;
    /// use sarex_core::affordance::{AffordanceModel, Fit};
    /// // Two scenes, one class each. Concept 0 is labelled 1 and 0.5, concept 1 is 2 and 0.
    /// let x = DMatrix::<f64>::identity(2, 2);
    /// let y = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 0.5, 0.0]);
    /// let model = AffordanceModel::learn_simplex(&x, &y).unwrap();
    /// // Concept 0: min (t − 1)² + (1 − t − 0.5)² over t gives t = 3/4.
    /// // Concept 1: (t − 2)² + (1 − t)² is least at t = 3/2 > 1: the vertex t = 1.
    /// let want = DMatrix::from_row_slice(2, 2, &[0.75, 0.25, 1.0, 0.0]);
    /// assert!((&model.matrix - want).abs().max() < 1e-15);
    /// assert_eq!(model.fit, Fit::Simplex);
    /// // Least squares would give M = Yᵀ = [[1, 0.5], [2, 0]].
    /// assert_eq!(AffordanceModel::learn(&x, &y).unwrap().matrix[(1, 0)], 2.0);
    /// ```
    pub fn learn_simplex(x: &DMatrix<f64>, y: &DMatrix<f64>) -> Result<Self, LearnError> {
        check_training_set(x, y)?;
        let (s, m) = x.shape();
        let n = y.ncols();
        let g = x.tr_mul(x);
        let c = x.tr_mul(y);
        let mut w = DMatrix::zeros(m, n);
        let mut iterations = Vec::with_capacity(n);
        let (mut kkt_residual, mut kkt_tolerance) = (0.0_f64, 0.0_f64);
        for concept in 0..n {
            let solution = simplex_least_squares(&g, &c.column(concept).into_owned())
                .ok_or(LearnError::SimplexDidNotConverge { concept })?;
            w.set_column(concept, &solution.w);
            iterations.push(solution.iterations);
            kkt_residual = kkt_residual.max(solution.kkt_residual);
            kkt_tolerance = kkt_tolerance.max(solution.tolerance);
        }
        let residual_norm = (x * &w - y).norm();
        Ok(Self {
            matrix: w.transpose(),
            fit: Fit::Simplex,
            report: Some(FitReport::Simplex(SimplexReport {
                scenes: s,
                residual_norm,
                iterations,
                kkt_residual,
                kkt_tolerance,
            })),
        })
    }

    /// A model from a stored matrix `M` (n × m), e.g. loaded from a model file.
    ///
    /// # Arguments
    /// * `n` — number of concepts (rows).
    /// * `m` — number of classes (columns).
    /// * `rows` — the entries row by row: `rows[j · m + i] = M[(j, i)]`, the layout of
    ///   [`AffordanceModel::to_row_major`].
    ///
    /// # Returns
    /// A model without a [`FitReport`], marked [`Fit::LeastSquares`] (set
    /// [`AffordanceModel::fit`] if the matrix came from another fit).
    ///
    /// # Errors
    /// [`FromMatrixError::LengthMismatch`] unless `rows.len() == n · m`;
    /// [`FromMatrixError::NonFinite`] for a `NaN` or infinite entry.
    ///
    /// # Complexity
    /// O(n m).
    ///
    /// # Example
    /// ```
    /// use sarex_core::affordance::AffordanceModel;
    /// let model = AffordanceModel::from_matrix(1, 2, &[0.25, 0.75]).unwrap();
    /// assert_eq!(model.matrix[(0, 1)], 0.75);
    /// assert_eq!(model.to_row_major(), vec![0.25, 0.75]);
    /// assert!(AffordanceModel::from_matrix(2, 2, &[0.25, 0.75]).is_err());
    /// ```
    pub fn from_matrix(n: usize, m: usize, rows: &[f64]) -> Result<Self, FromMatrixError> {
        if n.checked_mul(m) != Some(rows.len()) {
            return Err(FromMatrixError::LengthMismatch {
                n,
                m,
                len: rows.len(),
            });
        }
        let matrix = DMatrix::from_row_slice(n, m, rows);
        if let Some((concept, class)) = first_non_finite(&matrix) {
            return Err(FromMatrixError::NonFinite { concept, class });
        }
        Ok(Self {
            matrix,
            fit: Fit::LeastSquares,
            report: None,
        })
    }

    /// The entries of `M` row by row (the input layout of [`AffordanceModel::from_matrix`]).
    #[must_use]
    pub fn to_row_major(&self) -> Vec<f64> {
        self.matrix.transpose().as_slice().to_vec()
    }

    /// Number of concepts `n` (rows of `M`).
    #[must_use]
    pub fn n(&self) -> usize {
        self.matrix.nrows()
    }

    /// Number of classes `m` (columns of `M`).
    #[must_use]
    pub fn m(&self) -> usize {
        self.matrix.ncols()
    }

    /// Sum of each row of `M`, one per concept.
    ///
    /// The seed states that every row sums to 1 (eq. 3.7); the least-squares `M` of
    /// eq. 3.13–3.14 (which method.md makes operative) does not guarantee it, so this is
    /// reported as a diagnostic rather than enforced ([`Fit::Simplex`] enforces it). (When some combination of the
    /// columns of `X` is the all-ones vector — e.g. every scene has a "floor" class — the
    /// normalisation of `Y` forces the sum over concepts of the fitted `y` to 1 instead.)
    ///
    /// # Complexity
    /// O(n m).
    #[must_use]
    pub fn row_sums(&self) -> Vec<f64> {
        self.matrix.row_iter().map(|row| row.sum()).collect()
    }

    /// Singular values of the training `X`, descending; `None` without a least-squares fit.
    #[must_use]
    pub fn singular_values(&self) -> Option<&[f64]> {
        match &self.report {
            Some(FitReport::LeastSquares(r)) => Some(r.singular_values.as_slice()),
            _ => None,
        }
    }

    /// Numerical rank of the training `X` used in the solution; `None` without a
    /// least-squares fit.
    #[must_use]
    pub fn rank(&self) -> Option<usize> {
        match &self.report {
            Some(FitReport::LeastSquares(r)) => Some(r.rank),
            _ => None,
        }
    }

    /// Concepts, correlated objects, neediness and search order for the current detections
    /// (eq. 3.16–3.23).
    ///
    /// ```text
    /// y  = M x               (3.16)    concept probabilities
    /// x* = Mᵀ y              (3.17)    correlated objects
    /// z  = x* − x = (MᵀM − I) x   (3.19–3.22)   neediness
    /// search order = argsort(−z) over {i : x_i < τ}, ties by lower i   (3.23)
    /// ```
    ///
    /// # Arguments
    /// * `x` — detection confidences `p(x_i)`, one per class, normally in [0, 1] (0 for a
    ///   class not detected).
    /// * `tau` — confidence from which a class counts as found and is left out of the search
    ///   order ([`DEFAULT_TAU`]); `+∞` keeps every class, `−∞` none.
    ///
    /// # Returns
    /// A [`Query`].
    ///
    /// # Errors
    /// [`QueryError::WrongLength`] unless `x.len() == m`;
    /// [`QueryError::NonFiniteConfidence`]; [`QueryError::InvalidTau`] for a `NaN` τ.
    ///
    /// # Complexity
    /// O(n m + m log m).
    ///
    /// # Example
    /// ```
    /// use sarex_core::affordance::AffordanceModel;
    /// // One concept needing classes 0 and 1 equally.
    /// let model = AffordanceModel::from_matrix(1, 2, &[0.5, 0.5]).unwrap();
    /// let q = model.query(&[1.0, 0.0], 0.5).unwrap();
    /// assert_eq!(q.y, vec![0.5]);
    /// assert_eq!(q.x_star, vec![0.25, 0.25]);
    /// assert_eq!(q.z, vec![-0.75, 0.25]);
    /// assert_eq!(q.search_order, vec![1]);
    /// ```
    pub fn query(&self, x: &[f64], tau: f64) -> Result<Query, QueryError> {
        let m = self.m();
        if x.len() != m {
            return Err(QueryError::WrongLength {
                expected: m,
                found: x.len(),
            });
        }
        if let Some(class) = x.iter().position(|v| !v.is_finite()) {
            return Err(QueryError::NonFiniteConfidence { class });
        }
        if tau.is_nan() {
            return Err(QueryError::InvalidTau);
        }
        let x_vec = DVector::from_column_slice(x);
        let y = &self.matrix * &x_vec;
        let x_star = self.matrix.tr_mul(&y);
        let z: Vec<f64> = x_star.iter().zip(x).map(|(s, v)| s - v).collect();

        let mut search_order: Vec<usize> = (0..m).filter(|&i| x[i] < tau).collect();
        // z is finite (finite M and x), so partial_cmp never fails; it also treats −0 and
        // +0 as equal, leaving such ties to the class index.
        search_order.sort_by(|&a, &b| {
            z[b].partial_cmp(&z[a])
                .unwrap_or(std::cmp::Ordering::Equal)
                .then(a.cmp(&b))
        });
        Ok(Query {
            y: y.iter().copied().collect(),
            x_star: x_star.iter().copied().collect(),
            z,
            search_order,
        })
    }
}

/// The checks shared by both learners: shapes, emptiness, finiteness.
fn check_training_set(x: &DMatrix<f64>, y: &DMatrix<f64>) -> Result<(), LearnError> {
    let (s, m) = x.shape();
    let n = y.ncols();
    if y.nrows() != s {
        return Err(LearnError::RowCountMismatch {
            x_rows: s,
            y_rows: y.nrows(),
        });
    }
    if s == 0 || m == 0 || n == 0 {
        return Err(LearnError::Empty {
            scenes: s,
            classes: m,
            concepts: n,
        });
    }
    if let Some((scene, class)) = first_non_finite(x) {
        return Err(LearnError::NonFiniteObjects { scene, class });
    }
    if let Some((scene, concept)) = first_non_finite(y) {
        return Err(LearnError::NonFiniteConcepts { scene, concept });
    }
    Ok(())
}

/// Most Jacobi sweeps before [`jacobi_svd`] gives up (LAPACK `dgesvj` allows 30; the
/// convergence is quadratic and a sweep rarely follows the sixth).
const MAX_JACOBI_SWEEPS: usize = 100;

/// Squared column norm, relative to max|A|², below which [`jacobi_svd`] zeroes a column:
/// √(smallest normal f64) ≈ 1.5e-154, a norm of about 1e-77 · max|A|, far below any
/// singular value that the relative cut-off of [`AffordanceModel::learn`] keeps.
const NEGLIGIBLE_SQUARED_NORM: f64 = 1.4916681462400413e-154;

/// A thin SVD `A = U Σ Vᵀ` of a rows × cols matrix with rows ≥ cols.
struct ThinSvd {
    /// σ, descending (cols of them).
    singular_values: Vec<f64>,
    /// rows × cols; column i is the unit left vector of σ_i (zero where σ_i = 0).
    u: DMatrix<f64>,
    /// cols × cols, orthogonal.
    v: DMatrix<f64>,
}

/// One-sided Jacobi SVD (Hestenes 1958): rotate pairs of columns of `A V` until every pair
/// is orthogonal, `|a_pᵀ a_q| ≤ rows · ε · ‖a_p‖ ‖a_q‖` (the rounding level of the dot
/// product); then σ_i = ‖a_i‖ and u_i = a_i / σ_i. Each rotation diagonalises the 2 × 2 Gram
/// matrix of its pair (Golub–Van Loan §8.5.2, the symmetric Schur rotation with the smaller
/// angle). A column whose squared norm falls below [`NEGLIGIBLE_SQUARED_NORM`] (relative to
/// max|A|) is set to zero: it is rounding, and rotating it against a column of norm 1 would
/// never meet the relative test once its squared norm underflows. `None` after
/// [`MAX_JACOBI_SWEEPS`] sweeps. Requires rows ≥ cols (a wide matrix cannot have all its
/// columns orthogonal).
fn jacobi_svd(mut a: DMatrix<f64>) -> Option<ThinSvd> {
    let (rows, cols) = a.shape();
    debug_assert!(rows >= cols, "jacobi_svd needs a tall matrix");
    // Work on A / max|A|, so squared norms neither overflow nor underflow.
    let scale = a.amax();
    if scale > 0.0 {
        a /= scale;
    }
    let mut v = DMatrix::<f64>::identity(cols, cols);
    let tol = rows as f64 * f64::EPSILON;
    let mut converged = false;
    for _ in 0..MAX_JACOBI_SWEEPS {
        let mut rotated = false;
        for p in 0..cols {
            for q in p + 1..cols {
                let (ap, aq) = (a.column(p), a.column(q));
                let (alpha, beta, gamma) = (ap.norm_squared(), aq.norm_squared(), ap.dot(&aq));
                if gamma == 0.0 {
                    continue;
                }
                if alpha < NEGLIGIBLE_SQUARED_NORM || beta < NEGLIGIBLE_SQUARED_NORM {
                    let negligible = if alpha < beta { p } else { q };
                    a.column_mut(negligible).fill(0.0);
                    rotated = true;
                    continue;
                }
                if gamma.abs() <= tol * alpha.sqrt() * beta.sqrt() {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + zeta.hypot(1.0));
                let cos = 1.0 / t.hypot(1.0);
                let sin = cos * t;
                rotate_columns(&mut a, p, q, cos, sin);
                rotate_columns(&mut v, p, q, cos, sin);
            }
        }
        if !rotated {
            converged = true;
            break;
        }
    }
    if !converged {
        return None;
    }
    let norms: Vec<f64> = a.column_iter().map(|col| col.norm()).collect();
    let mut order: Vec<usize> = (0..cols).collect();
    order.sort_by(|&i, &j| norms[j].total_cmp(&norms[i]).then(i.cmp(&j)));
    let mut u = DMatrix::zeros(rows, cols);
    let mut v_sorted = DMatrix::zeros(cols, cols);
    for (k, &i) in order.iter().enumerate() {
        if norms[i] > 0.0 {
            u.set_column(k, &(a.column(i) / norms[i]));
        }
        v_sorted.set_column(k, &v.column(i));
    }
    Some(ThinSvd {
        singular_values: order.iter().map(|&i| norms[i] * scale).collect(),
        u,
        v: v_sorted,
    })
}

/// `[a_p, a_q] ← [c a_p − s a_q, s a_p + c a_q]` for columns p < q.
fn rotate_columns(a: &mut DMatrix<f64>, p: usize, q: usize, cos: f64, sin: f64) {
    let rows = a.nrows();
    let (head, tail) = a.as_mut_slice().split_at_mut(q * rows);
    let (col_p, col_q) = (&mut head[p * rows..(p + 1) * rows], &mut tail[..rows]);
    for (xp, xq) in col_p.iter_mut().zip(col_q.iter_mut()) {
        let (vp, vq) = (*xp, *xq);
        *xp = cos * vp - sin * vq;
        *xq = sin * vp + cos * vq;
    }
}

/// One concept's solution of the simplex-constrained least squares.
struct SimplexSolution {
    /// The weights, on the simplex.
    w: DVector<f64>,
    /// KKT systems solved.
    iterations: usize,
    /// Largest KKT violation at `w` (see [`SimplexReport::kkt_residual`]).
    kkt_residual: f64,
    /// The τ used.
    tolerance: f64,
}

/// `argmin ½ wᵀ G w − cᵀ w` over the simplex by the primal active-set method of
/// [`AffordanceModel::learn_simplex`]; `None` if it takes more than `10 m + 100` steps.
fn simplex_least_squares(g: &DMatrix<f64>, c: &DVector<f64>) -> Option<SimplexSolution> {
    let m = c.len();
    let tolerance = 16.0 * m as f64 * f64::EPSILON * (g.amax() + c.amax());
    // Start at the best vertex: f(e_i) = ½ G_ii − c_i.
    let start = (0..m)
        .min_by(|&i, &j| (0.5 * g[(i, i)] - c[i]).total_cmp(&(0.5 * g[(j, j)] - c[j])))
        .expect("m > 0");
    let mut w = DVector::zeros(m);
    w[start] = 1.0;
    let mut support = vec![start];
    let mut lambda = g[(start, start)] - c[start];
    let mut set_aside = vec![false; m];
    let mut iterations = 0;
    let max_iterations = 10 * m + 100;
    let multipliers =
        |w: &DVector<f64>, lambda: f64| -> DVector<f64> { g * w - c - DVector::from_element(m, lambda) };
    loop {
        let mu = multipliers(&w, lambda);
        let entering = (0..m)
            .filter(|&t| w[t] == 0.0 && !set_aside[t] && mu[t] < -tolerance)
            .min_by(|&a, &b| mu[a].total_cmp(&mu[b]));
        let Some(t) = entering else { break };
        support.push(t);
        let mut first = true;
        loop {
            iterations += 1;
            if iterations > max_iterations {
                return None;
            }
            let (z, z_lambda) = match solve_on_support(g, c, &support) {
                Some((z, _)) if first && z[support.len() - 1] <= 0.0 => {
                    // A tie at rounding level: leave w as it was and try the next class.
                    support.pop();
                    set_aside[t] = true;
                    break;
                }
                None if first => {
                    support.pop();
                    set_aside[t] = true;
                    break;
                }
                None => {
                    // Not expected (a subset of a regular support is regular): keep the
                    // feasible w reached, with λ the mean gradient on its support.
                    let gradient = g * &w - c;
                    lambda = support.iter().map(|&i| gradient[i]).sum::<f64>() / support.len() as f64;
                    break;
                }
                Some(solved) => solved,
            };
            first = false;
            if z.iter().all(|&v| v > 0.0) {
                for (k, &i) in support.iter().enumerate() {
                    w[i] = z[k];
                }
                lambda = z_lambda;
                set_aside.iter_mut().for_each(|a| *a = false);
                break;
            }
            // Step towards z until the first weight reaches 0; drop it (and any other at 0).
            let (mut alpha, mut blocking) = (f64::INFINITY, support[0]);
            for (k, &i) in support.iter().enumerate() {
                if z[k] <= 0.0 {
                    let step = w[i] / (w[i] - z[k]);
                    if step < alpha {
                        (alpha, blocking) = (step, i);
                    }
                }
            }
            for (k, &i) in support.iter().enumerate() {
                w[i] += alpha * (z[k] - w[i]);
            }
            w[blocking] = 0.0;
            support.retain(|&i| {
                if w[i] <= 0.0 {
                    w[i] = 0.0;
                    false
                } else {
                    true
                }
            });
        }
    }
    let sum = w.sum();
    w /= sum;
    let mu = multipliers(&w, lambda);
    let kkt_residual = (0..m).fold(0.0_f64, |acc, i| {
        acc.max(if w[i] > 0.0 {
            mu[i].abs()
        } else {
            (-mu[i]).max(0.0)
        })
    });
    Some(SimplexSolution {
        w,
        iterations,
        kkt_residual,
        tolerance,
    })
}

/// The equality-constrained minimiser on a support P: solves
/// `[[G_PP, 1], [1ᵀ, 0]] [z; −λ] = [c_P; 1]`, returning (z in the order of `support`, λ);
/// `None` if the system is singular.
fn solve_on_support(g: &DMatrix<f64>, c: &DVector<f64>, support: &[usize]) -> Option<(DVector<f64>, f64)> {
    let p = support.len();
    let mut kkt = DMatrix::zeros(p + 1, p + 1);
    let mut rhs = DVector::zeros(p + 1);
    for (a, &i) in support.iter().enumerate() {
        for (b, &j) in support.iter().enumerate() {
            kkt[(a, b)] = g[(i, j)];
        }
        kkt[(a, p)] = 1.0;
        kkt[(p, a)] = 1.0;
        rhs[a] = c[i];
    }
    rhs[p] = 1.0;
    let solution = kkt.full_piv_lu().solve(&rhs)?;
    if !solution.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some((solution.rows(0, p).into_owned(), -solution[p]))
}

/// `(row, column)` of the first non-finite entry, scanning row by row.
fn first_non_finite(a: &DMatrix<f64>) -> Option<(usize, usize)> {
    (0..a.nrows())
        .flat_map(|r| (0..a.ncols()).map(move |c| (r, c)))
        .find(|&(r, c)| !a[(r, c)].is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::scenes::SceneSampler;
    use crate::generate::vocabulary::Vocabulary;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Random presence matrix (s × m) and normalised labels (s × n), all scenes labelled.
    fn random_problem(rng: &mut ChaCha8Rng, s: usize, m: usize, n: usize) -> TrainingSet {
        let x = DMatrix::from_fn(s, m, |_, _| {
            if rng.random_bool(0.4) {
                rng.random_range(0.5..1.0)
            } else {
                0.0
            }
        });
        let mut labels = DMatrix::from_fn(s, n, |_, _| f64::from(rng.random_bool(0.3)));
        for mut row in labels.row_iter_mut() {
            if row.sum() == 0.0 {
                row[0] = 1.0;
            }
        }
        normalise_labels(&x, &labels).unwrap()
    }

    fn max_abs(a: &DMatrix<f64>) -> f64 {
        a.iter().fold(0.0, |acc, v| acc.max(v.abs()))
    }

    /// (AᵀA)⁻¹ AᵀB by an LU solve of the normal equations (independent of the SVD path).
    fn normal_equations(a: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
        (a.transpose() * a)
            .lu()
            .solve(&(a.transpose() * b))
            .expect("AᵀA is invertible")
    }

    #[test]
    fn full_rank_equals_normal_equations() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let data = random_problem(&mut rng, 200, 8, 4);
        let model = AffordanceModel::learn(&data.x, &data.y).unwrap();
        let w = normal_equations(&data.x, &data.y);
        let err = max_abs(&(&model.matrix - w.transpose()));
        assert!(err < 1e-12, "max |ΔM| = {err:e}");
        let Some(FitReport::LeastSquares(fit)) = &model.report else {
            panic!("a least-squares report")
        };
        assert_eq!(fit.rank, 8);
        assert_eq!(fit.scenes, 200);
        // Singular values: square roots of the eigenvalues of XᵀX.
        let mut eig: Vec<f64> = (data.x.transpose() * &data.x)
            .symmetric_eigenvalues()
            .iter()
            .map(|e| e.sqrt())
            .collect();
        eig.sort_by(|a, b| b.total_cmp(a));
        for (sv, e) in fit.singular_values.iter().zip(&eig) {
            assert!((sv - e).abs() < 1e-10 * eig[0], "{sv} vs {e}");
        }
        // The reported residual is the residual of the reported M.
        let r = (&data.x * model.matrix.transpose() - &data.y).norm();
        assert!((fit.residual_norm - r).abs() < 1e-12);
    }

    #[test]
    fn wide_problem_uses_the_direct_svd() {
        // s < m: underdetermined; the minimum-norm solution is Xᵀ (X Xᵀ)⁻¹ Y.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let data = random_problem(&mut rng, 5, 9, 3);
        let model = AffordanceModel::learn(&data.x, &data.y).unwrap();
        let x = &data.x;
        let w = x.transpose()
            * (x * x.transpose())
                .lu()
                .solve(&data.y)
                .expect("X Xᵀ is invertible");
        assert!(max_abs(&(&model.matrix - w.transpose())) < 1e-12);
        assert_eq!(model.rank(), Some(5));
        let Some(FitReport::LeastSquares(fit)) = &model.report else {
            panic!("a least-squares report")
        };
        assert!(fit.residual_norm < 1e-12);
    }

    #[test]
    fn rank_deficient_gives_the_minimum_norm_solution() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let base = random_problem(&mut rng, 120, 5, 3);
        // Classes 1 and 5 always appear together: column 5 duplicates column 1.
        let reduced = base.x.clone();
        let mut x = reduced.clone().insert_column(5, 0.0);
        x.set_column(5, &reduced.column(1));
        let y = &base.y;
        let model = AffordanceModel::learn(&x, y).unwrap();
        assert_eq!(model.rank(), Some(5));
        let w = model.matrix.transpose(); // 6 × 3

        // Fitted values are the projection of Y onto the column space of X.
        let w_reduced = normal_equations(&reduced, y);
        let projection = &reduced * &w_reduced;
        assert!(max_abs(&(&x * &w - &projection)) < 1e-12);
        // The duplicated classes share their weight equally (symmetry) ...
        assert!((w.row(1) - w.row(5)).amax() < 1e-12);
        // ... which is the closed-form minimum-norm solution: the reduced weight, halved.
        for c in 0..3 {
            assert!((w[(1, c)] - w_reduced[(1, c)] / 2.0).abs() < 1e-12);
            for i in [0, 2, 3, 4] {
                assert!((w[(i, c)] - w_reduced[(i, c)]).abs() < 1e-12);
            }
        }
        // Every other solution W + v cᵀ (v = e1 − e5 spans the null space) is longer.
        let mut null = DVector::zeros(6);
        null[1] = 1.0;
        null[5] = -1.0;
        assert!((&x * &null).norm() == 0.0);
        for _ in 0..20 {
            let c = DVector::from_fn(3, |_, _| rng.random_range(-1.0..1.0)) * 1e-3;
            let other = &w + &null * c.transpose();
            let same_residual = (&x * &other - y).norm() - (&x * &w - y).norm();
            assert!(same_residual.abs() < 1e-12);
            assert!(other.norm() > w.norm());
        }
    }

    #[test]
    fn class_never_present_gets_zero_weight() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let data = random_problem(&mut rng, 60, 4, 3);
        let x = data.x.clone().insert_column(2, 0.0);
        let model = AffordanceModel::learn(&x, &data.y).unwrap();
        assert_eq!(model.rank(), Some(4));
        assert!(
            model.matrix.column(2).amax() < 1e-14,
            "{}",
            model.matrix.column(2)
        );
        // The other classes get the weights of the fit without the empty class.
        let w = normal_equations(&data.x, &data.y).insert_row(2, 0.0);
        assert!(max_abs(&(&model.matrix - w.transpose())) < 1e-12);
    }

    /// Orthonormal columns (rows × cols) from the QR of a random matrix.
    fn random_orthonormal(rng: &mut ChaCha8Rng, rows: usize, cols: usize) -> DMatrix<f64> {
        let a = DMatrix::from_fn(rows, cols, |_, _| rng.random_range(-1.0..1.0));
        a.qr().q()
    }

    #[test]
    fn relative_cutoff_drops_a_tiny_singular_value() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (s, m, n) = (30, 4, 2);
        let u = random_orthonormal(&mut rng, s, m);
        let v = random_orthonormal(&mut rng, m, m);
        let y = DMatrix::from_fn(s, n, |_, _| rng.random_range(0.0..1.0));
        for (tiny, want_rank) in [(1e-17, 3), (1e-12, 4)] {
            let sigma = [2.0, 1.0, 0.5, 2.0 * tiny];
            let x = &u * DMatrix::from_diagonal(&DVector::from_row_slice(&sigma)) * v.transpose();
            let model = AffordanceModel::learn(&x, &y).unwrap();
            assert_eq!(model.rank(), Some(want_rank), "σ_min / σ_max = {tiny:e}");
            // Expected: the pseudo-inverse from the known factors, truncated to the rank.
            let r = want_rank;
            let inv = DMatrix::from_diagonal(&DVector::from_fn(r, |i, _| 1.0 / sigma[i]));
            let w = v.columns(0, r) * inv * u.columns(0, r).transpose() * &y;
            let scale = max_abs(&w);
            let err = max_abs(&(&model.matrix - w.transpose())) / scale;
            // Kept at 1e-12, the solution is ill-conditioned by construction (κ = 1e12).
            let tol = if r == 3 { 1e-13 } else { 1e-3 };
            assert!(err < tol, "σ_min / σ_max = {tiny:e}: relative error {err:e}");
            if r == 3 {
                // Without the cut-off the 1/σ₄ ≈ 5e16 direction would dominate.
                assert!(scale < 10.0);
            }
        }
    }

    #[test]
    fn cutoff_is_relative_to_sigma_max() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let data = random_problem(&mut rng, 50, 6, 3);
        let base = AffordanceModel::learn(&data.x, &data.y).unwrap();
        let tiny = AffordanceModel::learn(&(&data.x * 1e-20), &data.y).unwrap();
        // An absolute eps would zero every singular value of the scaled X.
        assert_eq!(tiny.rank(), Some(6));
        let err = max_abs(&(&tiny.matrix * 1e-20 - &base.matrix)) / max_abs(&base.matrix);
        assert!(err < 1e-12, "{err:e}");
    }

    #[test]
    fn query_identities() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let data = random_problem(&mut rng, 80, 6, 4);
        let model = AffordanceModel::learn(&data.x, &data.y).unwrap();
        let mm = &model.matrix;
        let x: Vec<f64> = (0..6).map(|_| rng.random_range(0.0..1.0)).collect();
        let q = model.query(&x, DEFAULT_TAU).unwrap();
        for j in 0..4 {
            let yj: f64 = (0..6).map(|i| mm[(j, i)] * x[i]).sum();
            assert!((q.y[j] - yj).abs() < 1e-14);
        }
        for i in 0..6 {
            let xs: f64 = (0..4).map(|j| mm[(j, i)] * q.y[j]).sum();
            assert!((q.x_star[i] - xs).abs() < 1e-14);
            // z = (MᵀM − I) x, written out.
            let zi: f64 = (0..6)
                .map(|k| {
                    let mtm: f64 = (0..4).map(|j| mm[(j, i)] * mm[(j, k)]).sum();
                    (mtm - f64::from(u8::from(i == k))) * x[k]
                })
                .sum();
            assert!((q.z[i] - zi).abs() < 1e-13, "z[{i}] {} vs {zi}", q.z[i]);
        }
        // The search order is a permutation of the classes below τ, sorted by z.
        let below: Vec<usize> = (0..6).filter(|&i| x[i] < DEFAULT_TAU).collect();
        let mut sorted = q.search_order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, below);
        assert!(q.search_order.windows(2).all(|p| q.z[p[0]] >= q.z[p[1]]));
    }

    #[test]
    fn search_order_ties_and_tau() {
        // M = [[0.5, 0.5, 0, 0, 0.5]]: classes 0, 1, 4 are interchangeable, 2 and 3 unused.
        let model = AffordanceModel::from_matrix(1, 5, &[0.5, 0.5, 0.0, 0.0, 0.5]).unwrap();
        let q = model.query(&[0.0; 5], 0.5).unwrap();
        assert_eq!(q.z, vec![0.0; 5]);
        assert_eq!(q.search_order, vec![0, 1, 2, 3, 4]); // all tied: by index
        // x₀ = 0.4: y = 0.2, x* = (0.1, 0.1, 0, 0, 0.1), z = (−0.3, 0.1, 0, 0, 0.1).
        let q = model.query(&[0.4, 0.0, 0.0, 0.0, 0.0], 0.5).unwrap();
        assert_eq!(q.search_order, vec![1, 4, 2, 3, 0]);
        // τ: a confidence equal to τ is "found" and left out; +∞ keeps all, −∞ none.
        let q = model.query(&[0.5, 0.49, 0.0, 0.0, 0.7], 0.5).unwrap();
        assert_eq!(q.search_order.iter().filter(|&&i| i == 0 || i == 4).count(), 0);
        assert!(q.search_order.contains(&1));
        let x = [0.5, 0.49, 0.0, 0.0, 0.7];
        assert_eq!(model.query(&x, f64::INFINITY).unwrap().search_order.len(), 5);
        assert!(
            model
                .query(&x, f64::NEG_INFINITY)
                .unwrap()
                .search_order
                .is_empty()
        );
        // −0 and +0 neediness tie, and go by index.
        let zero = AffordanceModel::from_matrix(1, 2, &[-0.0, 0.0]).unwrap();
        let q = zero.query(&[0.0, 0.0], 0.5).unwrap();
        assert_eq!(q.search_order, vec![0, 1]);
    }

    #[test]
    fn query_rejects_bad_input() {
        let model = AffordanceModel::from_matrix(1, 2, &[0.5, 0.5]).unwrap();
        assert_eq!(
            model.query(&[1.0], 0.5),
            Err(QueryError::WrongLength {
                expected: 2,
                found: 1
            })
        );
        assert_eq!(
            model.query(&[1.0, f64::NAN], 0.5),
            Err(QueryError::NonFiniteConfidence { class: 1 })
        );
        assert_eq!(model.query(&[1.0, 0.0], f64::NAN), Err(QueryError::InvalidTau));
    }

    #[test]
    fn normalise_labels_skips_unlabelled_scenes() {
        let x = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.3, 0.0]);
        let labels = DMatrix::from_row_slice(
            4,
            3,
            &[
                1.0, 1.0, 1.0, //
                0.0, 0.0, 0.0, //
                0.0, 1.0, 0.0, //
                0.0, 0.0, 0.0,
            ],
        );
        let t = normalise_labels(&x, &labels).unwrap();
        assert_eq!(t.kept, vec![0, 2]);
        assert_eq!(t.skipped, vec![1, 3]);
        assert_eq!(t.x, DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 1.0, 1.0]));
        let third = 1.0 / 3.0;
        assert_eq!(
            t.y,
            DMatrix::from_row_slice(2, 3, &[third, third, third, 0.0, 1.0, 0.0])
        );
        assert_eq!(
            normalise_labels(&x, &labels.rows(0, 3).into_owned()),
            Err(LabelError::RowCountMismatch {
                x_rows: 4,
                label_rows: 3
            })
        );
        let mut bad = labels.clone();
        bad[(2, 1)] = -1.0;
        assert!(matches!(
            normalise_labels(&x, &bad),
            Err(LabelError::InvalidLabel {
                scene: 2,
                concept: 1,
                ..
            })
        ));
    }

    #[test]
    fn learn_rejects_bad_input() {
        let x = DMatrix::from_element(3, 2, 1.0);
        let y = DMatrix::from_element(3, 1, 1.0);
        assert!(matches!(
            AffordanceModel::learn(&x, &DMatrix::from_element(2, 1, 1.0)),
            Err(LearnError::RowCountMismatch { x_rows: 3, y_rows: 2 })
        ));
        assert!(matches!(
            AffordanceModel::learn(&DMatrix::zeros(0, 2), &DMatrix::zeros(0, 1)),
            Err(LearnError::Empty { scenes: 0, .. })
        ));
        let mut bad = x.clone();
        bad[(2, 1)] = f64::INFINITY;
        assert_eq!(
            AffordanceModel::learn(&bad, &y),
            Err(LearnError::NonFiniteObjects { scene: 2, class: 1 })
        );
        let mut bad = y.clone();
        bad[(1, 0)] = f64::NAN;
        assert_eq!(
            AffordanceModel::learn(&x, &bad),
            Err(LearnError::NonFiniteConcepts { scene: 1, concept: 0 })
        );
        // An all-zero X is not an error: rank 0, M = 0.
        let model = AffordanceModel::learn(&DMatrix::zeros(3, 2), &y).unwrap();
        assert_eq!(model.rank(), Some(0));
        assert_eq!(model.matrix, DMatrix::zeros(1, 2));
    }

    #[test]
    fn row_sums_and_matrix_round_trip() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let data = random_problem(&mut rng, 40, 5, 3);
        let model = AffordanceModel::learn(&data.x, &data.y).unwrap();
        let sums = model.row_sums();
        for (j, s) in sums.iter().enumerate() {
            let by_hand: f64 = (0..5).map(|i| model.matrix[(j, i)]).sum();
            assert!((s - by_hand).abs() < 1e-15);
        }
        let flat = model.to_row_major();
        assert_eq!(flat[5], model.matrix[(1, 0)]);
        let loaded = AffordanceModel::from_matrix(3, 5, &flat).unwrap();
        assert_eq!(loaded.matrix, model.matrix);
        assert_eq!((loaded.fit, &loaded.report), (Fit::LeastSquares, &None));
        assert_eq!(loaded.rank(), None);
        assert_eq!(
            AffordanceModel::from_matrix(1, 2, &[0.0, f64::NAN]),
            Err(FromMatrixError::NonFinite { concept: 0, class: 1 })
        );
    }

    /// Presence X and normalised labels Y of generated scenes, built as
    /// `SemanticModel::learn` builds them (every sampled scene has a concept).
    fn scene_problem(
        vocabulary: &Vocabulary,
        sampler: &SceneSampler,
        count: usize,
        seed: u64,
    ) -> TrainingSet {
        let classes = vocabulary.class_names();
        let concepts = vocabulary.concept_names();
        let scenes = sampler.sample(vocabulary, count, seed);
        let mut x = DMatrix::zeros(scenes.len(), classes.len());
        let mut labels = DMatrix::zeros(scenes.len(), concepts.len());
        for (k, scene) in scenes.iter().enumerate() {
            for object in &scene.objects {
                x[(k, classes.iter().position(|c| *c == object.class).unwrap())] = 1.0;
            }
            for concept in &scene.concepts {
                labels[(k, concepts.iter().position(|c| c == concept).unwrap())] = 1.0;
            }
        }
        normalise_labels(&x, &labels).unwrap()
    }

    /// `x` with a copy of column `from` inserted at `at` (a class that always appears with
    /// class `from`).
    fn with_duplicate(x: &DMatrix<f64>, from: usize, at: usize) -> DMatrix<f64> {
        let column = x.column(from).into_owned();
        let mut out = x.clone().insert_column(at, 0.0);
        out.set_column(at, &column);
        out
    }

    #[test]
    fn rank_deficient_scenes_get_the_minimum_norm_least_squares_solution() {
        // Regression: nalgebra's SVD of the nearly singular R of these sets returned U, V
        // with U Σ Vᵀ ≠ R (relative error up to 1e-3), and M missed the least-squares fit by
        // up to 6e-4 (numpy's lstsq agreed with the properties below to 1e-13).
        let cases = [
            (SceneSampler::default(), 300, 2),
            (
                SceneSampler {
                    max_concepts: 2,
                    distractor_probability: 0.0,
                    ..SceneSampler::default()
                },
                1000,
                2,
            ),
        ];
        let vocabulary = Vocabulary::synthetic(20, 5, 2).unwrap();
        for (sampler, count, seed) in cases {
            let data = scene_problem(&vocabulary, &sampler, count, seed);
            let m = data.x.ncols();
            for (a, b) in [(0, 1), (10, 0), (m - 1, m)] {
                // Class b (inserted) always appears with class a (at a' after the insertion).
                let x = with_duplicate(&data.x, a, b);
                let a = if a >= b { a + 1 } else { a };
                let model = AffordanceModel::learn(&x, &data.y).unwrap();
                assert_eq!(model.rank(), Some(m), "duplicate ({a}, {b})");
                let w = model.matrix.transpose();
                // The null space of X is spanned by e_a − e_b; the minimum-norm W is orthogonal
                // to it, i.e. in the row space of X.
                let mut null = DVector::zeros(m + 1);
                (null[a], null[b]) = (1.0, -1.0);
                assert_eq!((&x * &null).amax(), 0.0);
                let off_row_space = (null.transpose() * &w).amax();
                assert!(
                    off_row_space < 1e-12,
                    "({a}, {b}): (e_a − e_b)ᵀ W = {off_row_space:e}"
                );
                // X W is the least-squares fit: the projection of Y on the columns of X, which
                // the reduced X (b dropped, full column rank) gives by the normal equations.
                let w_reduced = normal_equations(&data.x, &data.y);
                let projection = &data.x * &w_reduced;
                let misfit = max_abs(&(&x * &w - &projection));
                assert!(misfit < 1e-10, "({a}, {b}): max |X W − P Y| = {misfit:e}");
                // Closed form: the two copies split the reduced weight equally.
                let a_reduced = if a > b { a - 1 } else { a };
                let mut want = w_reduced.clone().insert_row(b, 0.0);
                let half = w_reduced.row(a_reduced) / 2.0;
                want.set_row(a, &half);
                want.set_row(b, &half);
                let err = max_abs(&(&w - &want));
                assert!(err < 1e-10, "({a}, {b}): max |W − W_closed| = {err:e}");
            }
        }
    }

    #[test]
    fn jacobi_svd_of_an_all_ones_matrix() {
        // 1_L 1_Kᵀ has σ₁ = √(L K), every other σ 0, u₁ = 1/√L, v₁ = 1/√K. (nalgebra 0.35's
        // svd(true, true) gets σ₁ wrong for many of these shapes, issue #1172.)
        for (rows, cols) in [(3, 3), (5, 3), (21, 6), (30, 30)] {
            let a = DMatrix::from_element(rows, cols, 1.0);
            let svd = jacobi_svd(a.clone()).unwrap();
            let sigma_1 = ((rows * cols) as f64).sqrt();
            assert!((svd.singular_values[0] - sigma_1).abs() < 1e-14 * sigma_1);
            assert!(svd.singular_values[1..].iter().all(|&s| s < 1e-14 * sigma_1));
            let u1 = DVector::from_element(rows, 1.0 / (rows as f64).sqrt());
            let v1 = DVector::from_element(cols, 1.0 / (cols as f64).sqrt());
            assert!(svd.u.column(0).dot(&u1).abs() > 1.0 - 1e-14);
            assert!(svd.v.column(0).dot(&v1).abs() > 1.0 - 1e-14);
            let sigma = DMatrix::from_diagonal(&DVector::from_row_slice(&svd.singular_values));
            let recomposed = &svd.u * sigma * svd.v.transpose();
            assert!(max_abs(&(recomposed - &a)) < 1e-14 * sigma_1, "{rows} × {cols}");
        }
    }

    #[test]
    fn jacobi_svd_recomposes_a_rank_deficient_product() {
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let b = DMatrix::from_fn(40, 3, |_, _| rng.random_range(-1.0..1.0));
        let c = DMatrix::from_fn(3, 7, |_, _| rng.random_range(-1.0..1.0));
        let a = &b * &c;
        let svd = jacobi_svd(a.clone()).unwrap();
        assert!(svd.singular_values.windows(2).all(|p| p[0] >= p[1]));
        let s = &svd.singular_values;
        assert!(s[3] < 1e-14 * s[0] && s[2] > 1e-3 * s[0], "{s:?}");
        let sigma = DMatrix::from_diagonal(&DVector::from_row_slice(s));
        assert!(max_abs(&(&svd.u * sigma * svd.v.transpose() - &a)) < 1e-13 * s[0]);
        assert!(max_abs(&(svd.v.transpose() * &svd.v - DMatrix::identity(7, 7))) < 1e-14);
        let u3 = svd.u.columns(0, 3);
        assert!(max_abs(&(u3.transpose() * u3 - DMatrix::identity(3, 3))) < 1e-13);
        // σ² are the eigenvalues of AᵀA.
        let mut eig: Vec<f64> = (a.transpose() * &a)
            .symmetric_eigenvalues()
            .iter()
            .copied()
            .collect();
        eig.sort_by(|p, q| q.total_cmp(p));
        for (sv, e) in s.iter().zip(&eig).take(3) {
            assert!((sv * sv - e).abs() < 1e-12 * eig[0]);
        }
    }

    /// The simplex fit's report, or a panic.
    fn simplex_report(model: &AffordanceModel) -> &SimplexReport {
        match &model.report {
            Some(FitReport::Simplex(report)) => report,
            other => panic!("expected a simplex report, got {other:?}"),
        }
    }

    #[test]
    fn simplex_equals_least_squares_where_that_is_feasible() {
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        let (s, m, n) = (40, 5, 3);
        let x = random_problem(&mut rng, s, m, n).x;
        // W₀: columns strictly inside the simplex.
        let mut w0 = DMatrix::from_fn(m, n, |_, _| rng.random_range(0.1..1.0));
        for mut column in w0.column_iter_mut() {
            let sum = column.sum();
            column /= sum;
        }
        // Y = X W₀ plus noise orthogonal to the columns of X: the least-squares W is still W₀.
        let q = x.clone().qr().q();
        let noise = DMatrix::from_fn(s, n, |_, _| rng.random_range(-0.2..0.2));
        let y = &x * &w0 + &noise - &q * (q.transpose() * &noise);
        let ls = AffordanceModel::learn(&x, &y).unwrap();
        assert!(max_abs(&(&ls.matrix - w0.transpose())) < 1e-12);
        let simplex = AffordanceModel::learn_simplex(&x, &y).unwrap();
        let err = max_abs(&(&simplex.matrix - &ls.matrix));
        assert!(err < 1e-9, "max |M_simplex − M_ls| = {err:e}");
        assert_eq!(simplex.fit, Fit::Simplex);
        let report = simplex_report(&simplex);
        assert_eq!(report.scenes, s);
        assert!((report.residual_norm - (&x * simplex.matrix.transpose() - &y).norm()).abs() < 1e-12);
    }

    /// The best feasible solution over every support set S: on each, the equality-
    /// constrained least squares by its KKT system, from X_S directly.
    fn brute_force_simplex(x: &DMatrix<f64>, y: &DVector<f64>) -> (DVector<f64>, f64) {
        let m = x.ncols();
        let mut best: Option<(DVector<f64>, f64)> = None;
        for mask in 1_u32..(1 << m) {
            let support: Vec<usize> = (0..m).filter(|&i| mask & (1 << i) != 0).collect();
            let p = support.len();
            let xs = x.select_columns(&support);
            let mut kkt = DMatrix::zeros(p + 1, p + 1);
            kkt.view_mut((0, 0), (p, p)).copy_from(&(xs.transpose() * &xs));
            kkt.view_mut((0, p), (p, 1)).fill(1.0);
            kkt.view_mut((p, 0), (1, p)).fill(1.0);
            let mut rhs = DVector::zeros(p + 1);
            rhs.rows_mut(0, p).copy_from(&(xs.transpose() * y));
            rhs[p] = 1.0;
            let Some(solution) = kkt.lu().solve(&rhs) else {
                continue;
            };
            if solution.rows(0, p).iter().any(|&v| v < 0.0) {
                continue;
            }
            let mut w = DVector::zeros(m);
            for (k, &i) in support.iter().enumerate() {
                w[i] = solution[k];
            }
            let objective = (x * &w - y).norm_squared();
            if best.as_ref().is_none_or(|(_, f)| objective < *f) {
                best = Some((w, objective));
            }
        }
        best.expect("every vertex is feasible")
    }

    #[test]
    fn simplex_matches_brute_force_over_all_supports() {
        let mut rng = ChaCha8Rng::seed_from_u64(43);
        let (mut interior, mut boundary) = (0, 0);
        for trial in 0..40 {
            let m = 3 + trial % 4;
            let data = random_problem(&mut rng, 25, m, 3);
            // Labels shifted and scaled so that optima fall inside and on the boundary.
            let y = data.y.map(|v| 1.5 * v - 0.2);
            let model = AffordanceModel::learn_simplex(&data.x, &y).unwrap();
            for j in 0..3 {
                let yj = y.column(j).into_owned();
                let (want, objective) = brute_force_simplex(&data.x, &yj);
                let got = model.matrix.row(j).transpose();
                let err = (&got - &want).amax();
                assert!(err < 1e-8, "trial {trial}, concept {j}: {got} vs {want}");
                assert!((&data.x * &got - &yj).norm_squared() <= objective * (1.0 + 1e-12));
                if want.iter().all(|&v| v > 0.0) {
                    interior += 1;
                } else {
                    boundary += 1;
                }
            }
        }
        assert!(
            interior >= 5 && boundary >= 20,
            "{interior} inside, {boundary} on the boundary"
        );
    }

    #[test]
    fn simplex_solution_satisfies_the_kkt_conditions() {
        let mut rng = ChaCha8Rng::seed_from_u64(47);
        let data = random_problem(&mut rng, 300, 12, 4);
        // Shifted labels, so that some weights are held at 0 by their constraint.
        let y = data.y.map(|v| 2.0 * v - 0.3);
        let model = AffordanceModel::learn_simplex(&data.x, &y).unwrap();
        let g = data.x.transpose() * &data.x;
        let c = data.x.transpose() * &y;
        let scale = g.amax() + c.amax();
        let mut held_at_zero = 0;
        for j in 0..4 {
            let w = model.matrix.row(j).transpose();
            assert!(w.iter().all(|&v| v >= 0.0));
            assert!((w.sum() - 1.0).abs() < 1e-12);
            // Stationarity: G w − c = λ 1 + μ, μ = 0 on the support, μ ≥ 0 off it.
            let gradient = &g * &w - c.column(j);
            let support: Vec<usize> = (0..12).filter(|&i| w[i] > 0.0).collect();
            held_at_zero += 12 - support.len();
            let lambda = support.iter().map(|&i| gradient[i]).sum::<f64>() / support.len() as f64;
            for i in 0..12 {
                let mu = gradient[i] - lambda;
                if w[i] > 0.0 {
                    assert!(mu.abs() < 1e-12 * scale, "concept {j}, class {i}: μ = {mu:e}");
                } else {
                    assert!(mu > -1e-12 * scale, "concept {j}, class {i}: μ = {mu:e}");
                }
            }
        }
        assert!(held_at_zero >= 4, "{held_at_zero} weights at 0");
        let report = simplex_report(&model);
        assert!(report.kkt_residual <= report.kkt_tolerance, "{report:?}");
        assert_eq!(report.iterations.len(), 4);
    }

    #[test]
    fn simplex_fit_of_degenerate_input() {
        let mut rng = ChaCha8Rng::seed_from_u64(53);
        let data = random_problem(&mut rng, 80, 5, 3);
        let reduced = AffordanceModel::learn_simplex(&data.x, &data.y).unwrap();
        // Class 5 always appears with class 2: the fitted values are unique and equal to the
        // reduced problem's, and the two copies together carry class 2's reduced weight.
        let x = with_duplicate(&data.x, 2, 5);
        let model = AffordanceModel::learn_simplex(&x, &data.y).unwrap();
        let fitted = &x * model.matrix.transpose();
        let fitted_reduced = &data.x * reduced.matrix.transpose();
        assert!(max_abs(&(fitted - fitted_reduced)) < 1e-9);
        for j in 0..3 {
            let pair = model.matrix[(j, 2)] + model.matrix[(j, 5)];
            assert!((pair - reduced.matrix[(j, 2)]).abs() < 1e-9);
            assert!((model.matrix.row(j).sum() - 1.0).abs() < 1e-12);
        }
        // One class: its weight is 1 whatever the data. No evidence at all: still a row on
        // the simplex (the first vertex), where least squares gives 0.
        let one = AffordanceModel::learn_simplex(&data.x.columns(0, 1).into_owned(), &data.y).unwrap();
        assert_eq!(one.matrix, DMatrix::from_element(3, 1, 1.0));
        let zero =
            AffordanceModel::learn_simplex(&DMatrix::zeros(4, 3), &DMatrix::from_element(4, 2, 0.5)).unwrap();
        assert_eq!(
            zero.matrix,
            DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 1.0, 0.0, 0.0])
        );
        // The same input checks as least squares.
        assert!(matches!(
            AffordanceModel::learn_with(&x, &DMatrix::zeros(3, 1), Fit::Simplex),
            Err(LearnError::RowCountMismatch {
                x_rows: 80,
                y_rows: 3
            })
        ));
    }

    #[test]
    fn fit_names_round_trip_through_serde() {
        for (fit, name) in [(Fit::LeastSquares, "least_squares"), (Fit::Simplex, "simplex")] {
            assert_eq!(fit.name(), name);
            assert_eq!(fit.to_string(), name);
            assert_eq!(serde_json::to_value(fit).unwrap(), serde_json::json!(name));
            assert_eq!(
                serde_json::from_value::<Fit>(serde_json::json!(name)).unwrap(),
                fit
            );
        }
        assert_eq!(Fit::default(), Fit::LeastSquares);
    }

    #[test]
    #[ignore = "timing, not a check; run in release"]
    fn time_learn_10000_scenes_50_classes() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let data = random_problem(&mut rng, 10_000, 50, 12);
        let start = std::time::Instant::now();
        let model = AffordanceModel::learn(&data.x, &data.y).unwrap();
        let elapsed = start.elapsed();
        let start = std::time::Instant::now();
        let simplex = AffordanceModel::learn_simplex(&data.x, &data.y).unwrap();
        let simplex_elapsed = start.elapsed();
        let Some(FitReport::Simplex(report)) = &simplex.report else {
            panic!("a simplex report")
        };
        eprintln!(
            "affordance learn_simplex 10000 × 50 → 12 concepts: {simplex_elapsed:?} (steps {:?})",
            report.iterations
        );
        let start = std::time::Instant::now();
        let x: Vec<f64> = (0..50).map(|i| f64::from(u8::from(i % 7 == 0))).collect();
        let q = model.query(&x, DEFAULT_TAU).unwrap();
        let query = start.elapsed();
        eprintln!(
            "affordance learn 10000 × 50 → 12 concepts: {elapsed:?} (rank {:?}); query {query:?} \
             (first target {:?})",
            model.rank(),
            q.search_order.first()
        );
    }
}
