//! Object–affordance relationships (method.md §2, eq. 3.7–3.23).
//!
//! *Learning* fits one linear map from object evidence to concept (affordance / activity)
//! evidence over all training scenes at once: with `X` (s × m) the objects present in each
//! scene and `Y` (s × n) each scene's concept labels normalised to sum 1,
//! `W = argmin ‖X W − Y‖_F = X⁺ Y`, the minimum-norm least-squares solution, and
//! `M = Wᵀ` (n × m) is the object–affordance matrix ([`AffordanceModel::learn`],
//! [`normalise_labels`]).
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

use nalgebra::{DMatrix, DVector, SVD};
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

/// How the least-squares fit behind an [`AffordanceModel`] went.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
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
    /// `i`'s evidence in concept `j`. The raw least-squares solution: rows need not sum to 1
    /// (see [`AffordanceModel::row_sums`]).
    pub matrix: DMatrix<f64>,
    /// Diagnostics of the fit; `None` for a model made by [`AffordanceModel::from_matrix`].
    pub fit: Option<FitReport>,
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
    /// the reflections, never `Q` itself.
    ///
    /// # Arguments
    /// * `x` — object evidence, s × m (1 if class `i` is in scene `k`, or a confidence).
    /// * `y` — concept labels, s × n, each row normalised to sum 1 (see
    ///   [`normalise_labels`]; not re-checked here).
    ///
    /// # Returns
    /// The model, with a [`FitReport`] (singular values, cut-off, rank, residual).
    ///
    /// # Errors
    /// [`LearnError::RowCountMismatch`], [`LearnError::Empty`] (s, m or n is 0),
    /// [`LearnError::NonFiniteObjects`], [`LearnError::NonFiniteConcepts`],
    /// [`LearnError::SvdDidNotConverge`].
    ///
    /// # Complexity
    /// O(s m² + s m n + m³) time: the QR, `QᵀY` and the residual, and the SVD of `R`;
    /// O(s (m + n)) memory. (For s < m: an SVD of `X`, O(s² m).)
    ///
    /// # Example
    /// ```
    /// use nalgebra::DMatrix;
    /// use sarex_core::affordance::AffordanceModel;
    /// // Class 0 ↔ concept 0, class 1 ↔ concept 1; a scene with both splits its label.
    /// let x = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0]);
    /// let y = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, 1.0, 0.5, 0.5]);
    /// let model = AffordanceModel::learn(&x, &y).unwrap();
    /// // Normal equations by hand: M = [[5/6, −1/6]; [−1/6, 5/6]].
    /// let want = DMatrix::from_row_slice(2, 2, &[5.0, -1.0, -1.0, 5.0]) / 6.0;
    /// assert!((&model.matrix - want).abs().max() < 1e-15);
    /// assert_eq!(model.rank(), Some(2));
    /// // Rows sum to 2/3, not 1: eq. 3.7 does not hold for least squares.
    /// assert!(model.row_sums().iter().all(|s| (s - 2.0 / 3.0).abs() < 1e-15));
    /// ```
    pub fn learn(x: &DMatrix<f64>, y: &DMatrix<f64>) -> Result<Self, LearnError> {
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

        // Reduce to a small square problem A w = B with the same singular values.
        let (a, b) = if s >= m {
            let qr = x.clone().qr();
            let mut qt_y = y.clone();
            qr.q_tr_mul(&mut qt_y);
            (qr.r(), qt_y.rows(0, m).into_owned())
        } else {
            (x.clone(), y.clone())
        };

        let k = a.nrows().min(a.ncols());
        let max_iterations = 1000 + 100 * k * k;
        let svd = SVD::try_new(a, true, true, 5.0 * f64::EPSILON, max_iterations)
            .ok_or(LearnError::SvdDidNotConverge)?;
        let (Some(u), Some(v_t)) = (&svd.u, &svd.v_t) else {
            unreachable!("U and Vᵀ were requested");
        };
        let singular_values: Vec<f64> = svd.singular_values.iter().copied().collect();
        let sigma_max = singular_values.first().copied().unwrap_or(0.0);
        let cutoff = s.max(m) as f64 * f64::EPSILON * sigma_max;
        let rank = singular_values.iter().filter(|&&v| v > cutoff).count();

        // W = V_r Σ_r⁻¹ U_rᵀ B over the kept singular triplets (sorted descending).
        let mut ut_b = u.columns(0, rank).tr_mul(&b);
        for (mut row, &sv) in ut_b.row_iter_mut().zip(&singular_values) {
            row /= sv;
        }
        let w = v_t.rows(0, rank).tr_mul(&ut_b);

        let residual_norm = (x * &w - y).norm();
        Ok(Self {
            matrix: w.transpose(),
            fit: Some(FitReport {
                scenes: s,
                singular_values,
                cutoff,
                rank,
                residual_norm,
            }),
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
    /// A model without a [`FitReport`].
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
        Ok(Self { matrix, fit: None })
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
    /// reported as a diagnostic rather than enforced. (When some combination of the
    /// columns of `X` is the all-ones vector — e.g. every scene has a "floor" class — the
    /// normalisation of `Y` forces the sum over concepts of the fitted `y` to 1 instead.)
    ///
    /// # Complexity
    /// O(n m).
    #[must_use]
    pub fn row_sums(&self) -> Vec<f64> {
        self.matrix.row_iter().map(|row| row.sum()).collect()
    }

    /// Singular values of the training `X`, descending; `None` without a fit.
    #[must_use]
    pub fn singular_values(&self) -> Option<&[f64]> {
        self.fit.as_ref().map(|f| f.singular_values.as_slice())
    }

    /// Numerical rank of the training `X` used in the solution; `None` without a fit.
    #[must_use]
    pub fn rank(&self) -> Option<usize> {
        self.fit.as_ref().map(|f| f.rank)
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

/// `(row, column)` of the first non-finite entry, scanning row by row.
fn first_non_finite(a: &DMatrix<f64>) -> Option<(usize, usize)> {
    (0..a.nrows())
        .flat_map(|r| (0..a.ncols()).map(move |c| (r, c)))
        .find(|&(r, c)| !a[(r, c)].is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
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
        let fit = model.fit.as_ref().unwrap();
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
        assert!(model.fit.unwrap().residual_norm < 1e-12);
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
        // The QR path agrees with numpy's route: the SVD of X itself, same relative cut-off.
        let svd = x.clone().svd(true, true);
        let cutoff = 60.0 * f64::EPSILON * svd.singular_values.max();
        let w = svd.solve(&data.y, cutoff).unwrap();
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
        assert_eq!(loaded.fit, None);
        assert_eq!(loaded.rank(), None);
        assert_eq!(
            AffordanceModel::from_matrix(1, 2, &[0.0, f64::NAN]),
            Err(FromMatrixError::NonFinite { concept: 0, class: 1 })
        );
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
