//! The belief over a target's position, and when to call it absent (method.md §6).
//!
//! # Model
//!
//! For a target class i and the free cells s of the map:
//!
//! - **Prior.** b₀(s) = π · [(1 − ε) · V_i(s) / Σ_s' V_i(s') + ε / N_free], with V_i the value
//!   map of eq. 3.5, π the prior probability that i is in the house at all, and ε the share of
//!   the prior spread uniformly over the free cells. method.md §6 states the prior with ε = 0;
//!   ε > 0 is our choice, written down here: V_i rests only on what has been detected, so with
//!   ε = 0 a target whose related objects are in a room not yet seen has no prior there, and
//!   looking around the detected objects alone would declare it absent. With ε > 0 the
//!   target cannot be declared absent before most of the house has been looked at.
//!   A value map that is 0 everywhere gives the uniform prior.
//! - **Observation.** A look at cell s that does not detect i multiplies b(s) by 1 − p_d(s).
//!   The looks are kept as one product per cell, m(s) = Π (1 − p_d(s)) over every look at s
//!   ([`Looks`]), and the posterior is b_t(s) = b₀(s) · m(s). Every target shares the looks:
//!   a class the camera would have detected is in the detection vector and is never a search
//!   target, so every look so far counts against each target not yet found, also the looks
//!   made before the target was chosen. When V_i changes (new detections) the prior changes
//!   and the evidence is applied to the new prior; with a fixed V_i this is exactly the
//!   update b_{t+1}(s) = b_t(s) · (1 − p_d(s)) of method.md §6.
//! - **Absence.** Σ_s b_t(s) is the joint probability P(i in house ∧ not detected so far)
//!   (method.md §6 calls it "P(i in house | not found so far)"); the conditional probability
//!   that i is in the house given that it was not detected is, by Bayes' rule,
//!   Σ b_t / (Σ b_t + 1 − π) ([`Posterior::in_house`]). [`Absence::Posterior`] declares i
//!   absent when that falls below the threshold; [`Absence::Mass`] (the default) applies the
//!   threshold to Σ b_t itself, method.md's literal reading. Either rule also declares i
//!   absent once every free cell with prior weight has been looked at.
//!
//! The basis uses the normalised posterior b_t / Σ b_t in place of V_i ([`Posterior::belief`]).

use serde::{Deserialize, Serialize};

use super::detector::RANGE_CODES;

/// Which quantity the absence threshold applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Absence {
    /// P(i in house | not detected so far) = Σ b_t / (Σ b_t + 1 − π) (Bayes' rule).
    Posterior,
    /// Σ b_t, as method.md §6 writes it (the default: with the posterior rule at 0.05 the
    /// robot had to look at nearly the whole house twice, and declared no target absent
    /// within 300 steps on the tuning seeds 2000–2019).
    #[default]
    Mass,
}

/// Parameters of the belief (method.md §6).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BeliefParams {
    /// π: prior probability that a target is in the house at all, in (0, 1].
    pub prior_in_house: f64,
    /// ε: share of the prior spread uniformly over the free cells, in [0, 1]. With π ε below
    /// `absent_below` (0.04 < 0.05 by default) a target can be declared absent once the
    /// region its value map points to has been looked at from enough sides, without the rest
    /// of the house (ε = 0.1 left about twice as many absent targets undeclared at 300 steps
    /// on the tuning seeds 2000–2199, and ε = 0.03 more false absences).
    pub uniform_share: f64,
    /// Threshold below which a target is declared absent, in [0, 1).
    pub absent_below: f64,
    /// What the threshold applies to.
    pub absence: Absence,
    /// Also declare a target absent once every free cell with prior weight has been looked
    /// at (at least once), whatever the threshold says. (On the tuning seeds 2000–2039 it
    /// never decided an episode: with ε > 0 the threshold is crossed first.)
    pub absent_when_covered: bool,
    /// Floor on a cell's miss product m(s), in [0, 1]: the looks are not independent (an
    /// object hidden behind a plate from one side stays hidden on the next look from there),
    /// so however often a cell was looked at, a share of its prior stays. 0 (the default):
    /// the independent looks of method.md §6. Measured on the tuning seeds 2000–2039 with the
    /// default pipeline: success 0.93 at 0, 0.72 at 0.02 and 0.33 at 0.05 — with a floor the
    /// absent targets are no longer declared within 300 steps.
    pub miss_floor: f64,
}

impl Default for BeliefParams {
    fn default() -> Self {
        BeliefParams {
            prior_in_house: 0.8,
            uniform_share: 0.05,
            absent_below: 0.05,
            absence: Absence::Mass,
            absent_when_covered: true,
            miss_floor: 0.0,
        }
    }
}

/// Why a belief could not be formed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BeliefError {
    /// A parameter is outside its range.
    #[error("belief parameter `{name}` = {value} is outside {range}")]
    Parameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The range it must be in.
        range: &'static str,
    },
    /// The value map, the free mask and the looks do not have one entry per cell each.
    #[error("{what} has {actual} cells, expected {expected}")]
    Length {
        /// Which input.
        what: &'static str,
        /// Cells expected (the looks' grid).
        expected: usize,
        /// Cells given.
        actual: usize,
    },
    /// A value is negative, NaN or infinite.
    #[error("value map entry {cell} is {value}: values must be finite and non-negative")]
    Value {
        /// The cell.
        cell: usize,
        /// Its value.
        value: f64,
    },
    /// No cell is free.
    #[error("the map has no free cell")]
    NoFreeCell,
}

impl BeliefParams {
    /// Checks every parameter's range.
    ///
    /// # Errors
    /// [`BeliefError::Parameter`] naming the first parameter outside its range.
    pub fn validate(&self) -> Result<(), BeliefError> {
        let check = |name, value: f64, ok: bool, range| {
            if ok {
                Ok(())
            } else {
                Err(BeliefError::Parameter { name, value, range })
            }
        };
        let p = self.prior_in_house;
        check("prior_in_house", p, p > 0.0 && p <= 1.0, "(0, 1]")?;
        let e = self.uniform_share;
        check("uniform_share", e, (0.0..=1.0).contains(&e), "[0, 1]")?;
        let t = self.absent_below;
        check("absent_below", t, (0.0..1.0).contains(&t), "[0, 1)")?;
        let f = self.miss_floor;
        check("miss_floor", f, (0.0..=1.0).contains(&f), "[0, 1]")
    }
}

/// The looks so far: per cell the product of the miss probabilities of every look at it, and
/// whether it was looked at at all.
///
/// With direction bins ([`Looks::with_bins`]) a look is kept as its range code
/// ([`DetectorModel::range_code`](super::detector::DetectorModel::range_code)) per cell and bin (a side the cell is seen from, and a range
/// band), and a cell's looks from one bin count once, with the best detection probability
/// among their range codes: looks from the same side miss for the same reason (the same
/// object in front, the same angle on a small one), so treating them as independent makes
/// the belief certain of an absence after one pass. The miss product is then per class
/// ([`Looks::miss_with`]), from the class's row of the detection model.
#[derive(Debug, Clone, PartialEq)]
pub struct Looks {
    miss: Vec<f64>,
    looked: Vec<bool>,
    count: usize,
    /// Bins per cell (0: every look counts).
    bins: usize,
    /// Per cell and bin, the range codes looked from it, as bits (cells · bins).
    codes: Vec<u16>,
    /// Calls of [`Looks::observe_from`] and [`Looks::observe`] so far.
    epoch: u64,
    /// Per cell, the epoch at which its looks last changed (0: never).
    changed_at: Vec<u64>,
}

/// The largest clamped p of the range codes in a bin's mask, for every mask, as two tables of
/// the mask's bytes: the maximum of the codes set is the larger of the two bytes' maxima (the
/// maximum of a set does not depend on how it is split, but for the sign of a zero, which
/// 1 − max does not see). Built once a class and call: a bin's 1 − max is then a lookup, not a
/// pass over its 16 codes (the miss products of a newly chosen target were a third of that
/// frame's value map at 512²: perf).
struct BestOfCodes {
    low: [f64; 256],
    high: [f64; 256],
}

impl BestOfCodes {
    fn new(p: &[f64; RANGE_CODES]) -> BestOfCodes {
        let table = |first: usize| {
            std::array::from_fn(|byte| {
                (0..8)
                    .filter(|&bit| byte & (1 << bit) != 0)
                    .filter_map(|bit| p.get(first + bit))
                    .map(|v| v.clamp(0.0, 1.0))
                    .fold(0.0, f64::max)
            })
        };
        BestOfCodes {
            low: table(0),
            high: table(8),
        }
    }

    /// The largest clamped p of the codes set in `mask` (0 if none).
    #[inline]
    fn of(&self, mask: u16) -> f64 {
        let [low, high] = mask.to_le_bytes();
        self.low[usize::from(low)].max(self.high[usize::from(high)])
    }
}

/// One class's miss products m(s) ([`Looks::miss_with`]) kept up to date across frames:
/// [`Looks::update_misses`] recomputes only the cells whose looks changed since.
#[derive(Debug, Clone, PartialEq)]
pub struct MissProducts {
    p: [f64; RANGE_CODES],
    epoch: u64,
    miss: Vec<f64>,
}

impl MissProducts {
    /// m(s), one per cell.
    pub fn values(&self) -> &[f64] {
        &self.miss
    }
}

impl Looks {
    /// No look yet over a grid of `cells` cells.
    pub fn new(cells: usize) -> Looks {
        Looks {
            miss: vec![1.0; cells],
            looked: vec![false; cells],
            count: 0,
            bins: 0,
            codes: Vec::new(),
            epoch: 0,
            changed_at: vec![0; cells],
        }
    }

    /// No look yet, with `bins` direction bins per cell ([`Looks::observe_from`]).
    pub fn with_bins(cells: usize, bins: usize) -> Looks {
        Looks {
            bins,
            codes: vec![0; cells * bins],
            ..Looks::new(cells)
        }
    }

    /// Direction bins per cell (0: none, every look counts).
    pub fn bins(&self) -> usize {
        self.bins
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.miss.len()
    }

    /// One frame's looks: each (cell, p_d) multiplies the cell's miss product by 1 − p_d
    /// (p_d clamped to [0, 1]). Cells off the grid are ignored. A cell listed twice in one
    /// frame counts twice: list each seen cell once, with its detection probability.
    ///
    /// # Complexity
    /// O(cells looked at).
    pub fn observe(&mut self, looks: impl IntoIterator<Item = (usize, f64)>) {
        self.epoch += 1;
        for (s, p_detect) in looks {
            if let Some(m) = self.miss.get_mut(s) {
                *m *= 1.0 - p_detect.clamp(0.0, 1.0);
                self.changed_at[s] = self.epoch;
                if !self.looked[s] {
                    self.looked[s] = true;
                    self.count += 1;
                }
            }
        }
    }

    /// One frame's looks, each (cell, range code, bin): records the code for the cell's bin
    /// (a bin ≥ [`Looks::bins`] counts as the last one). Without bins this only marks the
    /// cells looked at; use [`Looks::observe`].
    ///
    /// # Complexity
    /// O(cells looked at).
    pub fn observe_from(&mut self, looks: impl IntoIterator<Item = (usize, usize, usize)>) {
        let bins = self.bins;
        self.epoch += 1;
        for (s, code, bin) in looks {
            if s >= self.looked.len() || code >= RANGE_CODES {
                continue;
            }
            if bins > 0 {
                let slot = &mut self.codes[s * bins + bin.min(bins - 1)];
                if *slot & (1 << code) == 0 {
                    *slot |= 1 << code;
                    self.changed_at[s] = self.epoch;
                }
            }
            if !self.looked[s] {
                self.looked[s] = true;
                self.count += 1;
            }
        }
    }

    /// m(s) for a class whose p_d per range code is `p`: with bins, Π over the cell's bins of
    /// (1 − the largest p of the codes looked from the bin); without bins, the product
    /// [`Looks::observe`] kept (`p` unused).
    ///
    /// # Complexity
    /// O(cells · bins · codes looked from a bin).
    pub fn miss_with(&self, p: &[f64; RANGE_CODES]) -> Vec<f64> {
        if self.bins == 0 {
            return self.miss.clone();
        }
        // (a cell never looked at has no code in any bin: the empty product, 1)
        let best = BestOfCodes::new(p);
        (self.looked.iter().enumerate())
            .map(|(s, &looked)| if looked { self.miss_at(s, &best) } else { 1.0 })
            .collect()
    }

    /// m(s) of one cell ([`Looks::miss_with`]), with bins. (A bin with no code gives 1 − 0 = 1,
    /// and multiplying by 1 is exact: every bin is multiplied in, without a branch.)
    fn miss_at(&self, s: usize, best: &BestOfCodes) -> f64 {
        self.codes[s * self.bins..(s + 1) * self.bins]
            .iter()
            .fold(1.0, |m, &mask| m * (1.0 - best.of(mask)))
    }

    /// [`Looks::miss_with`] as [`MissProducts`], to keep up to date with
    /// [`Looks::update_misses`].
    pub fn misses(&self, p: &[f64; RANGE_CODES]) -> MissProducts {
        MissProducts {
            p: *p,
            epoch: self.epoch,
            miss: self.miss_with(p),
        }
    }

    /// Brings `products` up to date with these looks: recomputes the cells whose looks changed
    /// since they were last computed, or all of them when they are of another class or grid
    /// (or of another `Looks`' later epoch). Afterwards they equal [`Looks::miss_with`] of
    /// their class.
    ///
    /// # Complexity
    /// O(cells) comparisons, and O(bins · codes) for each cell looked at since.
    pub fn update_misses(&self, products: &mut MissProducts, p: &[f64; RANGE_CODES]) {
        if products.p != *p || products.miss.len() != self.looked.len() || products.epoch > self.epoch {
            *products = self.misses(p);
            return;
        }
        if self.bins == 0 {
            products.miss.copy_from_slice(&self.miss);
        } else {
            let best = BestOfCodes::new(p);
            for (s, &at) in self.changed_at.iter().enumerate() {
                if at > products.epoch {
                    products.miss[s] = self.miss_at(s, &best);
                }
            }
        }
        products.epoch = self.epoch;
    }

    /// m(s) = Π (1 − p_d(s)) over the looks at s (1 for a cell never looked at), as
    /// [`Looks::observe`] kept it. With bins the probabilities are per class: this stays 1
    /// everywhere, and [`Looks::miss_with`] gives the product.
    pub fn miss(&self) -> &[f64] {
        &self.miss
    }

    /// Whether cell s was looked at at least once.
    pub fn looked(&self) -> &[bool] {
        &self.looked
    }

    /// Cells looked at at least once.
    pub fn looked_count(&self) -> usize {
        self.count
    }
}

/// A target's posterior over the free cells.
#[derive(Debug, Clone, PartialEq)]
pub struct Posterior {
    /// b_t(s) = b₀(s) · m(s), unnormalised; 0 at occupied cells.
    pub joint: Vec<f64>,
    /// Σ_s b_t(s) = P(in house ∧ not detected so far).
    pub mass: f64,
    /// π, the prior probability of being in the house.
    pub prior_in_house: f64,
    /// Whether every free cell with prior weight has been looked at.
    pub covered: bool,
}

impl Posterior {
    /// P(in house | not detected so far) = Σ b_t / (Σ b_t + 1 − π).
    pub fn in_house(&self) -> f64 {
        let rest = 1.0 - self.prior_in_house;
        if self.mass + rest > 0.0 {
            self.mass / (self.mass + rest)
        } else {
            0.0
        }
    }

    /// The normalised posterior b_t / Σ b_t over the free cells (all 0 if Σ b_t = 0): what
    /// replaces V_i in the basis.
    pub fn belief(&self) -> Vec<f64> {
        if self.mass > 0.0 {
            self.joint.iter().map(|b| b / self.mass).collect()
        } else {
            vec![0.0; self.joint.len()]
        }
    }

    /// Whether the target is declared absent under `params`: the thresholded quantity is below
    /// `absent_below`, or every free cell with prior weight has been looked at.
    pub fn is_absent(&self, params: &BeliefParams) -> bool {
        let p = match params.absence {
            Absence::Posterior => self.in_house(),
            Absence::Mass => self.mass,
        };
        p < params.absent_below || (params.absent_when_covered && self.covered)
    }
}

/// The posterior of one target: prior b₀ from its value map (see the module documentation),
/// times the miss products of the looks.
///
/// # Arguments
/// * `values` — V_i(s) per cell (eq. 3.5), finite and non-negative; occupied cells are ignored.
/// * `free` — free-cell mask, one per cell.
/// * `looks` — the looks so far, over the same cells.
/// * `params` — π, ε and the absence rule.
///
/// # Returns
/// The [`Posterior`]; its `covered` is true when every free cell with b₀(s) > 0 has been
/// looked at.
///
/// # Errors
/// [`BeliefError`] for a parameter out of range, inputs of different lengths, a negative or
/// non-finite value, or a map without a free cell.
///
/// # Complexity
/// O(cells).
///
/// # Example
/// ```
/// use sarex_core::search::belief::{posterior, BeliefParams, Looks};
/// // Three free cells; all the value map's weight on cell 0.
/// let params = BeliefParams { prior_in_house: 0.9, uniform_share: 0.0, ..BeliefParams::default() };
/// let mut looks = Looks::new(3);
/// looks.observe([(0, 0.75)]); // cell 0 looked at once, detector misses with 1/4
/// let p = posterior(&[2.0, 0.0, 0.0], &[true; 3], &looks, &params).unwrap();
/// assert_eq!(p.joint, vec![0.225, 0.0, 0.0]); // 0.9 · 1 · 0.25
/// assert!((p.in_house() - 0.225 / 0.325).abs() < 1e-15);
/// assert_eq!(p.belief(), vec![1.0, 0.0, 0.0]);
/// ```
pub fn posterior(
    values: &[f64],
    free: &[bool],
    looks: &Looks,
    params: &BeliefParams,
) -> Result<Posterior, BeliefError> {
    posterior_given(values, free, looks.miss(), looks.looked(), params)
}

/// [`posterior`] from a class's miss products `miss` ([`Looks::miss_with`]) and the cells
/// looked at, one of each per cell.
///
/// # Errors
/// As [`posterior`], and for `miss` or `looked` of another length than `values`.
pub fn posterior_given(
    values: &[f64],
    free: &[bool],
    miss: &[f64],
    looked: &[bool],
    params: &BeliefParams,
) -> Result<Posterior, BeliefError> {
    params.validate()?;
    let cells = looked.len();
    for (what, actual) in [
        ("value map", values.len()),
        ("free mask", free.len()),
        ("miss products", miss.len()),
    ] {
        if actual != cells {
            return Err(BeliefError::Length {
                what,
                expected: cells,
                actual,
            });
        }
    }
    let mut total = 0.0;
    let mut free_count = 0usize;
    for (s, (&v, &f)) in values.iter().zip(free).enumerate() {
        if !(v.is_finite() && v >= 0.0) {
            return Err(BeliefError::Value { cell: s, value: v });
        }
        if f {
            total += v;
            free_count += 1;
        }
    }
    if free_count == 0 {
        return Err(BeliefError::NoFreeCell);
    }
    let pi = params.prior_in_house;
    // With no value anywhere, the whole prior is uniform.
    let (shaped, uniform) = if total > 0.0 {
        (
            (1.0 - params.uniform_share) * pi / total,
            params.uniform_share * pi / free_count as f64,
        )
    } else {
        (0.0, pi / free_count as f64)
    };
    let mut joint = vec![0.0; cells];
    let mut mass = 0.0;
    let mut covered = true;
    for s in 0..cells {
        if !free[s] {
            continue;
        }
        let prior = shaped * values[s] + uniform;
        if prior > 0.0 && !looked[s] {
            covered = false;
        }
        joint[s] = prior * miss[s].max(params.miss_floor);
        mass += joint[s];
    }
    Ok(Posterior {
        joint,
        mass,
        prior_in_house: pi,
        covered,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn looks_from_one_bin_count_once_with_their_best_probability() {
        let mut p = [0.0; RANGE_CODES];
        (p[0], p[1], p[2]) = (0.5, 0.8, 0.3);
        let mut looks = Looks::with_bins(3, 4);
        looks.observe_from([(0, 0, 1), (1, 1, 2)]);
        looks.observe_from([(0, 0, 1), (0, 1, 1), (2, 2, 9)]);
        // Cell 0: bin 1 three times, best code 1 (0.8); cell 1: one look; cell 2: bin 9 is 3.
        let miss = looks.miss_with(&p);
        assert!((miss[0] - 0.2).abs() < 1e-15);
        assert!((miss[1] - 0.2).abs() < 1e-15);
        assert!((miss[2] - 0.7).abs() < 1e-15);
        // Another bin multiplies: cell 0 from bin 0 with code 0 (0.5).
        looks.observe_from([(0, 0, 0), (0, 2, 1)]);
        assert!((looks.miss_with(&p)[0] - 0.2 * 0.5).abs() < 1e-15);
        assert_eq!(looks.looked_count(), 3);
        // Another class reads the same looks with its own probabilities.
        let mut q = [0.0; RANGE_CODES];
        (q[0], q[1], q[2]) = (0.1, 0.2, 0.9);
        let miss = looks.miss_with(&q);
        assert!(
            (miss[0] - 0.9 * 0.1).abs() < 1e-15,
            "bin 0: 1 − 0.1; bin 1: 1 − 0.9"
        );
        // Without bins every look counts, as `observe` kept it.
        let mut plain = Looks::new(1);
        plain.observe([(0, 0.5), (0, 0.5)]);
        assert!((plain.miss_with(&p)[0] - 0.25).abs() < 1e-15);
    }

    /// Products kept up to date frame by frame, for two classes read in turn (one of them
    /// skipping frames), equal those computed from scratch after every frame, bit for bit —
    /// and from scratch here means the product over each cell's bins of the best probability
    /// looked from the bin, written out again below without `Looks`.
    #[test]
    fn miss_products_kept_up_to_date_equal_those_computed_afresh() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let (cells, bins) = (60, 4);
        // (the third class with probabilities outside [0, 1] and zeros of both signs, which
        // the products clamp)
        let specials = [-0.5, 1.5, -0.0, 0.0, 1.0, 0.25];
        let classes: [[f64; RANGE_CODES]; 3] = [
            std::array::from_fn(|_| rng.random_range(0.0..1.0)),
            std::array::from_fn(|_| rng.random_range(0.0..1.0)),
            std::array::from_fn(|c| specials[c % specials.len()]),
        ];
        let mut looks = Looks::with_bins(cells, bins);
        let mut kept: Vec<MissProducts> = classes.iter().map(|p| looks.misses(p)).collect();
        let mut codes = vec![0u16; cells * bins];
        for frame in 0..40 {
            let frame_looks: Vec<(usize, usize, usize)> = (0..rng.random_range(0..15))
                .map(|_| {
                    (
                        rng.random_range(0..cells),
                        rng.random_range(0..RANGE_CODES),
                        rng.random_range(0..bins),
                    )
                })
                .collect();
            for &(s, code, bin) in &frame_looks {
                codes[s * bins + bin] |= 1 << code;
            }
            looks.observe_from(frame_looks);
            for (k, p) in classes.iter().enumerate() {
                if k == 1 && frame % 3 != 0 {
                    continue; // read every third frame only
                }
                looks.update_misses(&mut kept[k], p);
                let afresh: Vec<f64> = (0..cells)
                    .map(|s| {
                        codes[s * bins..(s + 1) * bins]
                            .iter()
                            .map(|&mask| {
                                let best = (0..RANGE_CODES)
                                    .filter(|c| mask & (1 << c) != 0)
                                    .map(|c| p[c].clamp(0.0, 1.0))
                                    .fold(0.0, f64::max);
                                1.0 - best
                            })
                            .product()
                    })
                    .collect();
                assert_eq!(kept[k].values(), afresh.as_slice(), "class {k}, frame {frame}");
            }
        }
        // Products of one class handed another class's probabilities are recomputed.
        let mut swapped = kept[0].clone();
        looks.update_misses(&mut swapped, &classes[1]);
        assert_eq!(swapped.values(), looks.miss_with(&classes[1]).as_slice());
    }

    /// Brute-force Bayes on a small grid: the hypotheses "target at s" (prior b₀(s)) and
    /// "target not in the house" (1 − π); each frame's looks are independent Bernoulli misses.
    /// The likelihood of "no detection in any frame" under each hypothesis is the product over
    /// frames of (1 − p_d,t(s)) if s was looked at in frame t, else 1. Computed frame by frame
    /// over the hypotheses, with no use of [`Looks`].
    #[test]
    fn the_posterior_matches_brute_force_bayes_on_a_small_grid() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (w, h) = (5, 4);
        let cells = w * h;
        let free: Vec<bool> = (0..cells).map(|s| s % 7 != 3).collect();
        let values: Vec<f64> = (0..cells).map(|_| rng.random_range(0.0..2.0)).collect();
        let params = BeliefParams {
            prior_in_house: 0.85,
            uniform_share: 0.3,
            ..BeliefParams::default()
        };
        // Prior by hand.
        let n_free = free.iter().filter(|&&f| f).count() as f64;
        let v_free: f64 = (0..cells).filter(|&s| free[s]).map(|s| values[s]).sum();
        let prior: Vec<f64> = (0..cells)
            .map(|s| {
                if free[s] {
                    0.85 * (0.7 * values[s] / v_free + 0.3 / n_free)
                } else {
                    0.0
                }
            })
            .collect();
        let mut looks = Looks::new(cells);
        let mut likelihood = vec![1.0; cells];
        for _frame in 0..6 {
            let mut seen: Vec<(usize, f64)> = Vec::new();
            for s in 0..cells {
                if rng.random_bool(0.4) {
                    seen.push((s, rng.random_range(0.3..0.95)));
                }
            }
            for &(s, p) in &seen {
                likelihood[s] *= 1.0 - p;
            }
            looks.observe(seen);
        }
        let p = posterior(&values, &free, &looks, &params).unwrap();
        // P(no detection) = Σ_s b₀(s) L(s) + (1 − π) · 1.
        let evidence: f64 = (0..cells).map(|s| prior[s] * likelihood[s]).sum::<f64>() + 0.15;
        let in_house = (evidence - 0.15) / evidence;
        assert!((p.in_house() - in_house).abs() < 1e-12);
        let normalised = p.belief();
        for s in 0..cells {
            // P(at s | no detection, in house) = b₀(s) L(s) / Σ b₀ L
            let want = prior[s] * likelihood[s] / (evidence - 0.15);
            assert!((normalised[s] - want).abs() < 1e-12, "cell {s}");
            assert!((p.joint[s] - prior[s] * likelihood[s]).abs() < 1e-15);
        }
    }

    #[test]
    fn absence_is_declared_exactly_when_the_threshold_is_crossed() {
        // One free cell with all the prior: each look with p_d = 0.5 halves the mass.
        // π = 0.8: mass after k looks 0.8 / 2^k, in_house = mass / (mass + 0.2).
        let params = BeliefParams {
            prior_in_house: 0.8,
            uniform_share: 0.0,
            absent_below: 0.05,
            absence: Absence::Posterior,
            absent_when_covered: true,
            miss_floor: 0.0,
        };
        let free = [true, false];
        let mut looks = Looks::new(2);
        let mut declared_at = None;
        for k in 1..=10 {
            looks.observe([(0, 0.5)]);
            // (the cell has been looked at, so coverage is complete: test the threshold alone
            // through a second, never-seen free cell with no value but uniform prior 0)
            let p = posterior(&[1.0, 0.0], &free, &looks, &params).unwrap();
            let mass = 0.8 / f64::powi(2.0, k);
            assert!((p.mass - mass).abs() < 1e-15);
            let in_house = mass / (mass + 0.2);
            let below = in_house < 0.05;
            if below && declared_at.is_none() {
                declared_at = Some(k);
            }
            // Here every prior-weighted cell has been seen, so coverage declares it at once;
            // without the coverage rule, the threshold alone.
            assert!(p.covered && p.is_absent(&params));
            let threshold_only = BeliefParams {
                absent_when_covered: false,
                ..params
            };
            assert_eq!(p.is_absent(&threshold_only), k >= 7, "look {k}");
        }
        // 0.8/2^k / (0.8/2^k + 0.2) < 0.05  ⇔  2^k > 76  ⇔  k ≥ 7.
        assert_eq!(declared_at, Some(7));

        // Without coverage (a second free cell keeps a little uniform prior, never looked
        // at), the threshold alone decides: below at exactly the look that crosses it.
        let params = BeliefParams {
            uniform_share: 1e-9,
            ..params
        };
        let free = [true, true];
        let mut looks = Looks::new(2);
        for k in 1..=10 {
            looks.observe([(0, 0.5)]);
            let p = posterior(&[1.0, 0.0], &free, &looks, &params).unwrap();
            assert!(!p.covered);
            assert_eq!(p.is_absent(&params), p.in_house() < 0.05, "look {k}");
            assert_eq!(p.is_absent(&params), k >= 7, "look {k}");
        }
        // The literal rule thresholds the mass: 0.8 / 2^k < 0.05 ⇔ k ≥ 5.
        let mass_rule = BeliefParams {
            absence: Absence::Mass,
            ..params
        };
        let mut looks = Looks::new(2);
        for k in 1..=10 {
            looks.observe([(0, 0.5)]);
            let p = posterior(&[1.0, 0.0], &free, &looks, &mass_rule).unwrap();
            assert_eq!(p.is_absent(&mass_rule), k >= 5, "look {k}");
        }
    }

    #[test]
    fn a_value_map_of_zeros_gives_the_uniform_prior_and_bad_input_is_refused() {
        let params = BeliefParams::default();
        let looks = Looks::new(4);
        let p = posterior(&[0.0; 4], &[true, true, false, true], &looks, &params).unwrap();
        let each = params.prior_in_house / 3.0;
        assert_eq!(p.joint, vec![each, each, 0.0, each]);
        assert!(!p.covered);
        assert!(matches!(
            posterior(&[0.0; 3], &[true; 4], &looks, &params),
            Err(BeliefError::Length { .. })
        ));
        assert!(matches!(
            posterior(&[0.0, -1.0, 0.0, 0.0], &[true; 4], &looks, &params),
            Err(BeliefError::Value { cell: 1, .. })
        ));
        assert!(matches!(
            posterior(&[0.0; 4], &[false; 4], &looks, &params),
            Err(BeliefError::NoFreeCell)
        ));
        let bad = BeliefParams {
            prior_in_house: 0.0,
            ..params
        };
        assert!(matches!(
            posterior(&[0.0; 4], &[true; 4], &looks, &bad),
            Err(BeliefError::Parameter {
                name: "prior_in_house",
                ..
            })
        ));
    }
}
