//! Grid MDP and value iteration as an implicit stencil (method.md §4, seed §4.2–4.5).
//!
//! The states are the free cells of an occupancy grid (row-major, `s = row · width + col`).
//! Four actions move the robot one cell ([`Action`]): the intended move happens with
//! probability 1 − slip, each of the two perpendicular moves with slip / 2, and a move into an
//! occupied cell or off the map leaves the robot where it is. The reward R(s) is received in
//! the state where the action is taken:
//!
//! ```text
//! Q(s, a) = R(s) + gamma · Σ_s' P(s' | s, a) · V(s')
//! ```
//!
//! No transition matrix is ever built: P(· | s, a) is read off the grid neighbours of s, using
//! a per-cell bit mask of which of the four moves stays on the map and off obstacles
//! ([`GridMdp`]). Every operation here is a sweep of that stencil over the grid, so memory is
//! O(cells) and a sweep touches each cell once:
//!
//! * [`ValueIteration::solve`]: optimal values and the greedy policy (Bellman 1957);
//! * [`evaluate_policy`]: the values of a fixed deterministic policy;
//! * [`soft_value_iteration`]: the maximum-entropy (soft) values and stochastic policy of
//!   Ziebart et al. 2008;
//! * [`discounted_visitation`]: exact discounted state-visitation counts of a policy, by
//!   propagating the state distribution (no Monte Carlo);
//! * [`q_values`], [`greedy_policy`]: one-state and whole-grid read-outs of a value function.

use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Number of actions: forward, backward, left, right.
pub const NUM_ACTIONS: usize = 4;

/// Grids with at least this many cells (128 × 128) are swept in parallel under
/// [`Threads::Auto`] (below it, the cost of dispatching a sweep to the thread pool outweighs
/// the gain).
pub const AUTO_PARALLEL_MIN_CELLS: usize = 1 << 14;

/// Smallest number of cells a parallel work item (a band of rows) holds.
const MIN_BAND_CELLS: usize = 1 << 12;

/// [`Order::Changed`]'s in-place sweeps go in bands of about this many rows
/// ([`in_place_band_rows`]) on grids of at least [`IN_PLACE_BANDS_FROM_ROWS`] rows.
const IN_PLACE_BAND_ROWS: usize = 32;

/// Grids of fewer rows are swept in place as one band (the bundled 64 × 64 maps among them).
const IN_PLACE_BANDS_FROM_ROWS: usize = 128;

/// Mask bit 4: the cell itself is free. (Bit `a` = `1 << a`: the move of action `a` is valid.)
const FREE: u8 = 1 << 4;

/// One of the four moves of the grid robot. The discriminant is the action index used in
/// policies (`Vec<i8>`) and in `[f64; 4]` arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[repr(u8)]
pub enum Action {
    /// Index 0: one row up (row − 1).
    Forward = 0,
    /// Index 1: one row down (row + 1).
    Backward = 1,
    /// Index 2: one column left (col − 1).
    Left = 2,
    /// Index 3: one column right (col + 1).
    Right = 3,
}

impl Action {
    /// All actions in index order.
    pub const ALL: [Action; NUM_ACTIONS] = [Action::Forward, Action::Backward, Action::Left, Action::Right];

    /// The action's index, 0 … 3.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The action with this index, or `None` if `index ≥ 4`.
    pub const fn from_index(index: usize) -> Option<Action> {
        match index {
            0 => Some(Action::Forward),
            1 => Some(Action::Backward),
            2 => Some(Action::Left),
            3 => Some(Action::Right),
            _ => None,
        }
    }

    /// The two moves a slip can turn this action into, in index order.
    pub const fn perpendicular(self) -> [Action; 2] {
        match self {
            Action::Forward | Action::Backward => [Action::Left, Action::Right],
            Action::Left | Action::Right => [Action::Forward, Action::Backward],
        }
    }

    /// The move as (row offset, column offset).
    pub const fn offset(self) -> (isize, isize) {
        match self {
            Action::Forward => (-1, 0),
            Action::Backward => (1, 0),
            Action::Left => (0, -1),
            Action::Right => (0, 1),
        }
    }
}

/// Why [`GridMdp::new`] refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MdpError {
    /// The grid has no cell (width or height is 0).
    #[error("grid of {width} × {height} cells is empty")]
    Empty {
        /// Requested width (cells).
        width: usize,
        /// Requested height (cells).
        height: usize,
    },
    /// `width · height` does not fit in `usize`.
    #[error("grid of {width} × {height} cells is too large to index")]
    SizeOverflow {
        /// Requested width (cells).
        width: usize,
        /// Requested height (cells).
        height: usize,
    },
    /// The blocked-cell flags do not have `width · height` entries.
    #[error("{actual} blocked-cell flags, expected width · height = {expected}")]
    BlockedLengthMismatch {
        /// `width · height`.
        expected: usize,
        /// Length of the vector passed.
        actual: usize,
    },
    /// The discount factor is not in the open interval (0, 1).
    #[error("discount factor {gamma} is not in (0, 1)")]
    InvalidGamma {
        /// The value passed.
        gamma: f64,
    },
    /// The slip probability is not in [0, 1].
    #[error("slip probability {slip} is not in [0, 1]")]
    InvalidSlip {
        /// The value passed.
        slip: f64,
    },
}

/// Why [`ValueIteration::solve`] or [`soft_value_iteration`] refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SolveError {
    /// The reward does not have one entry per cell.
    #[error("reward has {actual} entries, expected one per cell ({expected})")]
    RewardLengthMismatch {
        /// `width · height`.
        expected: usize,
        /// Length of the reward passed.
        actual: usize,
    },
    /// The reward at a free cell is NaN or infinite.
    #[error("reward at free cell {cell} is not finite: {value}")]
    NonFiniteReward {
        /// Row-major cell index.
        cell: usize,
        /// The offending value.
        value: f64,
    },
    /// max |R| / (1 − gamma), the bound on the values, overflows f64.
    #[error("reward up to {max_abs} in magnitude with gamma = {gamma} overflows the values")]
    RewardOverflow {
        /// max |R(s)| over the free cells.
        max_abs: f64,
        /// The MDP's discount factor.
        gamma: f64,
    },
    /// The warm start does not have one entry per cell.
    #[error("warm start has {actual} entries, expected one per cell ({expected})")]
    WarmStartLengthMismatch {
        /// `width · height`.
        expected: usize,
        /// Length of the warm start passed.
        actual: usize,
    },
    /// The warm start at a free cell is NaN or infinite.
    #[error("warm start at free cell {cell} is not finite: {value}")]
    NonFiniteWarmStart {
        /// Row-major cell index.
        cell: usize,
        /// The offending value.
        value: f64,
    },
    /// epsilon is not a finite positive number.
    #[error("epsilon {epsilon} is not a finite positive number")]
    InvalidEpsilon {
        /// The value passed.
        epsilon: f64,
    },
}

/// Why [`greedy_policy`] refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GreedyError {
    /// The reward does not have one entry per cell.
    #[error("reward has {actual} entries, expected one per cell ({expected})")]
    RewardLengthMismatch {
        /// `width · height`.
        expected: usize,
        /// Length of the reward passed.
        actual: usize,
    },
    /// The values do not have one entry per cell.
    #[error("values have {actual} entries, expected one per cell ({expected})")]
    ValuesLengthMismatch {
        /// `width · height`.
        expected: usize,
        /// Length of the values passed.
        actual: usize,
    },
}

/// Why [`evaluate_policy`] refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EvaluateError {
    /// The reward does not have one entry per cell.
    #[error("reward has {actual} entries, expected one per cell ({expected})")]
    RewardLengthMismatch {
        /// `width · height`.
        expected: usize,
        /// Length of the reward passed.
        actual: usize,
    },
    /// The reward at a free cell is NaN or infinite.
    #[error("reward at free cell {cell} is not finite: {value}")]
    NonFiniteReward {
        /// Row-major cell index.
        cell: usize,
        /// The offending value.
        value: f64,
    },
    /// max |R| / (1 − gamma), the bound on the values, overflows f64.
    #[error("reward up to {max_abs} in magnitude with gamma = {gamma} overflows the values")]
    RewardOverflow {
        /// max |R(s)| over the free cells.
        max_abs: f64,
        /// The MDP's discount factor.
        gamma: f64,
    },
    /// The policy does not have one entry per cell.
    #[error("policy has {actual} entries, expected one per cell ({expected})")]
    PolicyLengthMismatch {
        /// `width · height`.
        expected: usize,
        /// Length of the policy passed.
        actual: usize,
    },
    /// The policy at a free cell is not an action index 0 … 3.
    #[error("policy at free cell {cell} is {action}, not an action index 0 … 3")]
    InvalidAction {
        /// Row-major cell index.
        cell: usize,
        /// The offending entry.
        action: i8,
    },
    /// epsilon is not a finite positive number.
    #[error("epsilon {epsilon} is not a finite positive number")]
    InvalidEpsilon {
        /// The value passed.
        epsilon: f64,
    },
}

/// Why [`discounted_visitation`] refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum VisitationError {
    /// The start distribution does not have one entry per cell.
    #[error("start distribution has {actual} entries, expected one per cell ({expected})")]
    StartLengthMismatch {
        /// `width · height`.
        expected: usize,
        /// Length of the start distribution passed.
        actual: usize,
    },
    /// A start mass is negative, NaN or infinite.
    #[error("start mass at cell {cell} is not a finite non-negative number: {value}")]
    InvalidStartMass {
        /// Row-major cell index.
        cell: usize,
        /// The offending value.
        value: f64,
    },
    /// A blocked cell carries start mass (it is not a state).
    #[error("start mass {value} on blocked cell {cell}")]
    StartOnBlockedCell {
        /// Row-major cell index.
        cell: usize,
        /// The mass found there.
        value: f64,
    },
    /// The policy does not have one entry per cell.
    #[error("policy has {actual} entries, expected one per cell ({expected})")]
    PolicyLengthMismatch {
        /// `width · height`.
        expected: usize,
        /// Length of the policy passed.
        actual: usize,
    },
    /// A deterministic policy at a free cell is not an action index 0 … 3.
    #[error("policy at free cell {cell} is {action}, not an action index 0 … 3")]
    InvalidAction {
        /// Row-major cell index.
        cell: usize,
        /// The offending entry.
        action: i8,
    },
    /// A stochastic policy at a free cell is not a probability vector (entries finite and
    /// non-negative, summing to 1 within 1e-9).
    #[error("action probabilities at free cell {cell} are not a distribution: {probs:?}")]
    InvalidActionProbabilities {
        /// Row-major cell index.
        cell: usize,
        /// The offending entry.
        probs: [f64; NUM_ACTIONS],
    },
}

/// A grid MDP: the free cells of an occupancy grid as states, four slipping moves as actions
/// (method.md §4).
///
/// Besides the parameters it holds one byte per cell: bit `a` is set if action `a`'s move
/// from that cell lands on a free cell of the map, and bit 4 if the cell itself is free. This
/// mask is the whole transition model: the intended move of action `a` from s happens with
/// probability 1 − slip and each perpendicular move ([`Action::perpendicular`]) with slip / 2;
/// an invalid move leaves the robot at s. Beside it, one f64 per cell for the sweeps' change
/// range (see `change_range`).
#[derive(Debug, Clone, PartialEq)]
pub struct GridMdp {
    width: usize,
    height: usize,
    blocked: Vec<bool>,
    mask: Vec<u8>,
    /// −0.0 at a free cell, +∞ at a blocked one.
    pad: Vec<f64>,
    num_free: usize,
    gamma: f64,
    slip: f64,
}

impl GridMdp {
    /// Builds the MDP of a `width × height` grid.
    ///
    /// # Arguments
    /// * `width`, `height`: grid size in cells, both ≥ 1.
    /// * `blocked`: `width · height` flags, row-major; `true` = occupied (not a state). A grid
    ///   with every cell blocked is allowed: it has no state, and every solver returns zeros.
    /// * `gamma`: discount factor in (0, 1).
    /// * `slip`: probability in [0, 1] that the move goes sideways instead (half to each side).
    ///
    /// # Complexity
    /// O(cells) time and memory.
    ///
    /// # Errors
    /// [`MdpError`] for an empty or oversized grid, a wrong `blocked` length, or `gamma` /
    /// `slip` out of range.
    ///
    /// # Example
    /// ```
    /// use sarex_core::mdp::{Action, GridMdp};
    /// // . #
    /// // . .
    /// let mdp = GridMdp::new(2, 2, vec![false, true, false, false], 0.9, 0.2).unwrap();
    /// assert_eq!(mdp.num_free(), 3);
    /// assert_eq!(mdp.successor(0, Action::Right), 0); // into the obstacle: stays
    /// assert_eq!(mdp.successor(0, Action::Backward), 2);
    /// assert_eq!(mdp.transitions(0, Action::Backward), [(2, 0.8), (0, 0.1), (0, 0.1)]);
    /// ```
    pub fn new(
        width: usize,
        height: usize,
        blocked: Vec<bool>,
        gamma: f64,
        slip: f64,
    ) -> Result<GridMdp, MdpError> {
        if width == 0 || height == 0 {
            return Err(MdpError::Empty { width, height });
        }
        let cells = width
            .checked_mul(height)
            .ok_or(MdpError::SizeOverflow { width, height })?;
        if blocked.len() != cells {
            return Err(MdpError::BlockedLengthMismatch {
                expected: cells,
                actual: blocked.len(),
            });
        }
        if !(gamma > 0.0 && gamma < 1.0) {
            return Err(MdpError::InvalidGamma { gamma });
        }
        if !(0.0..=1.0).contains(&slip) {
            return Err(MdpError::InvalidSlip { slip });
        }
        let free = |r: usize, c: usize| !blocked[r * width + c];
        let mut mask = vec![0u8; cells];
        for r in 0..height {
            for c in 0..width {
                if !free(r, c) {
                    continue;
                }
                let mut m = FREE;
                if r > 0 && free(r - 1, c) {
                    m |= 1 << Action::Forward.index();
                }
                if r + 1 < height && free(r + 1, c) {
                    m |= 1 << Action::Backward.index();
                }
                if c > 0 && free(r, c - 1) {
                    m |= 1 << Action::Left.index();
                }
                if c + 1 < width && free(r, c + 1) {
                    m |= 1 << Action::Right.index();
                }
                mask[r * width + c] = m;
            }
        }
        let num_free = blocked.iter().filter(|&&b| !b).count();
        let pad = blocked
            .iter()
            .map(|&b| if b { f64::INFINITY } else { -0.0 })
            .collect();
        Ok(GridMdp {
            width,
            height,
            blocked,
            mask,
            pad,
            num_free,
            gamma,
            slip,
        })
    }

    /// Grid width (cells).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Grid height (cells).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Discount factor gamma, in (0, 1).
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// Slip probability, in [0, 1].
    pub fn slip(&self) -> f64 {
        self.slip
    }

    /// Number of cells, `width · height` (free and blocked).
    pub fn num_cells(&self) -> usize {
        self.mask.len()
    }

    /// Number of free cells: the number of states.
    pub fn num_free(&self) -> usize {
        self.num_free
    }

    /// The blocked-cell flags, row-major.
    pub fn blocked(&self) -> &[bool] {
        &self.blocked
    }

    /// `true` if cell `s` is occupied or outside the grid (`s ≥ num_cells()`): not a state.
    pub fn is_blocked(&self, s: usize) -> bool {
        self.blocked.get(s).copied().unwrap_or(true)
    }

    /// `true` if the move of `a` from the free cell `s` lands on a free cell; `false` for a
    /// blocked or out-of-range `s`.
    pub fn is_move_valid(&self, s: usize, a: Action) -> bool {
        self.mask.get(s).is_some_and(|&m| m & (1 << a.index()) != 0)
    }

    /// The cell a deterministic move of `direction` from `s` reaches: the neighbour if the move
    /// is valid, otherwise `s` itself (into an obstacle, off the map, or from a cell that is
    /// not a state; an out-of-range `s` is returned unchanged).
    pub fn successor(&self, s: usize, direction: Action) -> usize {
        if !self.is_move_valid(s, direction) {
            return s;
        }
        match direction {
            Action::Forward => s - self.width,
            Action::Backward => s + self.width,
            Action::Left => s - 1,
            Action::Right => s + 1,
        }
    }

    /// The three outcomes of taking `a` in `s`, as (cell, probability): the intended move with
    /// 1 − slip, then the two perpendicular moves ([`Action::perpendicular`]) with slip / 2
    /// each. Outcomes can coincide (e.g. both at `s`); their probabilities then add up.
    pub fn transitions(&self, s: usize, a: Action) -> [(usize, f64); 3] {
        let [p1, p2] = a.perpendicular();
        let side = self.slip / 2.0;
        [
            (self.successor(s, a), 1.0 - self.slip),
            (self.successor(s, p1), side),
            (self.successor(s, p2), side),
        ]
    }

    /// Simulates one step: the cell reached by taking `a` in `s` given a uniform sample
    /// `u ∈ [0, 1)`.
    ///
    /// `u < 1 − slip` gives the intended move, `u < 1 − slip / 2` the first perpendicular move,
    /// anything else the second. `u` is clamped to [0, 1] (NaN counts as 0); with slip = 0 the
    /// intended move always happens.
    pub fn sample_step(&self, s: usize, a: Action, u: f64) -> usize {
        let u = if u.is_nan() { 0.0 } else { u.clamp(0.0, 1.0) };
        let [p1, p2] = a.perpendicular();
        let direction = if self.slip == 0.0 || u < 1.0 - self.slip {
            a
        } else if u < 1.0 - self.slip / 2.0 {
            p1
        } else {
            p2
        };
        self.successor(s, direction)
    }

    fn coefficients(&self) -> Stencil {
        Stencil {
            gamma: self.gamma,
            intended: 1.0 - self.slip,
            side: self.slip / 2.0,
        }
    }
}

/// How a solver spreads a sweep over threads. Results are bitwise identical either way: each
/// cell's update reads only the previous sweep, and the convergence test is a maximum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Threads {
    /// Sweep on the calling thread.
    Single,
    /// Sweep in bands of rows on the current rayon thread pool.
    Rayon,
    /// [`Threads::Rayon`] for grids of at least [`AUTO_PARALLEL_MIN_CELLS`] cells when the pool
    /// has more than one thread, [`Threads::Single`] otherwise.
    #[default]
    Auto,
}

impl Threads {
    fn parallel(self, cells: usize) -> bool {
        match self {
            Threads::Single => false,
            Threads::Rayon => true,
            Threads::Auto => cells >= AUTO_PARALLEL_MIN_CELLS && rayon::current_num_threads() > 1,
        }
    }
}

/// When value iteration stops. Both leave the greedy policy of the returned values
/// epsilon-optimal and the values within epsilon / 2 of V*; they differ in how soon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stopping {
    /// ||V_{k+1} − V_k||_∞ < epsilon · (1 − gamma) / (2 · gamma) (Puterman 1994, Theorem
    /// 6.3.1; pymdptoolbox's rule).
    #[default]
    Sup,
    /// sp(V_{k+1} − V_k) < epsilon · (1 − gamma) / gamma, with sp(x) = max x − min x over the
    /// free cells, and the values then moved by gamma / (1 − gamma) times the middle of the
    /// change (the MacQueen bounds; Puterman 1994, §6.6.3). A change that is the same at every
    /// cell does not hold it up: after a small change of the reward a warm-started solve stops
    /// as soon as the change has the same size everywhere. With [`Order::Jacobi`] it never
    /// needs more sweeps than [`Stopping::Sup`] (sp(x) ≤ 2 ||x||_∞); with [`Order::Changed`]
    /// the sweeps between the tests differ, and so may their number.
    Span,
}

/// Which cells a sweep updates, and from which values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Order {
    /// Synchronous (Jacobi) sweeps of every cell from the previous sweep's values.
    #[default]
    Jacobi,
    /// Sweeps of only the cells whose inputs changed: after a Jacobi sweep, the cells that
    /// changed by more than the stopping threshold and their four neighbours are
    /// swept again, in place, row by row (a row from the rows above as this sweep left them),
    /// and so on while any cell changes that much; then a Jacobi sweep of every cell takes the
    /// stopping test, so the guarantees are the Jacobi ones. After a small change of the reward
    /// (a look changes a few hundred cells) the sweeps between the tests touch a few hundred
    /// cells, not the whole grid. A grid of 128 rows or more is swept in place in bands of
    /// about 32 rows, each band's edge rows reading the next band's as the last sweep left
    /// them; the bands (when there is enough to sweep) and the Jacobi sweeps run on the
    /// threads [`ValueIteration::threads`] allows, and the result does not depend on them.
    Changed,
}

/// Value iteration on a [`GridMdp`] (method.md §4): the solver's settings.
///
/// Defaults: epsilon = 0.01 (as pymdptoolbox), at most 10 000 sweeps, [`Threads::Auto`],
/// [`Stopping::Sup`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValueIteration {
    /// Target accuracy epsilon > 0 of the returned policy: the sweeps stop once
    /// ||V_{k+1} − V_k||_∞ < epsilon · (1 − gamma) / (2 · gamma).
    pub epsilon: f64,
    /// Largest number of sweeps; [`Solution::converged`] tells whether the test was met.
    pub max_iterations: usize,
    /// How sweeps use threads.
    pub threads: Threads,
    /// The stopping test.
    pub stopping: Stopping,
    /// The sweeps' order.
    pub order: Order,
}

impl Default for ValueIteration {
    fn default() -> Self {
        ValueIteration {
            epsilon: 0.01,
            max_iterations: 10_000,
            threads: Threads::Auto,
            stopping: Stopping::Sup,
            order: Order::Jacobi,
        }
    }
}

/// The result of [`ValueIteration::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// V after the last sweep, one per cell; 0 at blocked cells.
    pub values: Vec<f64>,
    /// The greedy action index 0 … 3 per cell ([`Action`]), −1 at blocked cells.
    pub policy: Vec<i8>,
    /// Number of sweeps performed.
    pub iterations: usize,
    /// `true` if the stopping test was met within `max_iterations` sweeps.
    pub converged: bool,
    /// State-action backups performed in the sweeps: 4 · free cells · sweeps.
    pub backups: u64,
}

/// The result of [`ValueIteration::solve_values`]: a [`Solution`] without the policy.
#[derive(Debug, Clone, PartialEq)]
pub struct Values {
    /// V after the last sweep, one per cell; 0 at blocked cells.
    pub values: Vec<f64>,
    /// Number of sweeps performed.
    pub iterations: usize,
    /// `true` if the stopping test was met within `max_iterations` sweeps.
    pub converged: bool,
    /// State-action backups performed in the sweeps.
    pub backups: u64,
}

/// The result of [`evaluate_policy`].
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyValues {
    /// V^π after the last sweep, one per cell; 0 at blocked cells.
    pub values: Vec<f64>,
    /// Number of sweeps performed.
    pub iterations: usize,
    /// `true` if the stopping test was met within `max_iterations` sweeps.
    pub converged: bool,
}

/// The result of [`soft_value_iteration`].
#[derive(Debug, Clone, PartialEq)]
pub struct SoftSolution {
    /// Soft values V(s) = log Σ_a exp Q(s, a) after the last sweep; 0 at blocked cells.
    pub values: Vec<f64>,
    /// π(a | s) = exp(Q(s, a) − V(s)) from the final values; all 0 at blocked cells.
    pub action_probs: Vec<[f64; NUM_ACTIONS]>,
    /// Number of sweeps performed.
    pub iterations: usize,
    /// `true` if the stopping test was met within `max_iterations` sweeps.
    pub converged: bool,
}

/// A policy for [`discounted_visitation`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PolicyRef<'a> {
    /// One action index 0 … 3 per cell, e.g. [`Solution::policy`] (blocked entries ignored).
    Deterministic(&'a [i8]),
    /// π(a | s) per cell, e.g. [`SoftSolution::action_probs`] (blocked entries ignored).
    Stochastic(&'a [[f64; NUM_ACTIONS]]),
}

/// The stencil's coefficients: Q(s, a) = R + gamma · (intended · X_a + side · (Y_a + Z_a)).
#[derive(Debug, Clone, Copy)]
struct Stencil {
    gamma: f64,
    intended: f64,
    side: f64,
}

/// The values reached by the four moves from a cell with mask `m`: (up, down, left, right),
/// each the neighbour's value if the move is valid and the cell's own value otherwise.
/// Branch-free selects, so that row loops vectorise.
#[inline(always)]
fn resolve(m: u8, centre: f64, up: f64, down: f64, left: f64, right: f64) -> [f64; 4] {
    [
        if m & 1 != 0 { up } else { centre },
        if m & 2 != 0 { down } else { centre },
        if m & 4 != 0 { left } else { centre },
        if m & 8 != 0 { right } else { centre },
    ]
}

/// `a > b ? a : b`: one instruction (`maxpd`) per vector; the inputs are never NaN here.
#[inline(always)]
fn fmax(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

impl Stencil {
    /// The four Q values. Every solver's arithmetic is this expression, so the maximum in
    /// [`Stencil::best`] equals the maximum of these bit for bit.
    #[inline(always)]
    fn q(self, r: f64, [u, d, l, rt]: [f64; 4]) -> [f64; 4] {
        let (a, b, g) = (self.intended, self.side, self.gamma);
        [
            r + g * (a * u + b * (l + rt)),
            r + g * (a * d + b * (l + rt)),
            r + g * (a * l + b * (u + d)),
            r + g * (a * rt + b * (u + d)),
        ]
    }

    /// max_a Q(s, a) without forming the four Q values (see [`ValueIteration::solve`]).
    #[inline(always)]
    fn best(self, r: f64, [u, d, l, rt]: [f64; 4]) -> f64 {
        let (a, b, g) = (self.intended, self.side, self.gamma);
        let vertical = a * fmax(u, d) + b * (l + rt);
        let horizontal = a * fmax(l, rt) + b * (u + d);
        r + g * fmax(vertical, horizontal)
    }

    /// Q(s, action) alone.
    #[inline(always)]
    fn q_action(self, r: f64, [u, d, l, rt]: [f64; 4], action: u8) -> f64 {
        let (a, b, g) = (self.intended, self.side, self.gamma);
        let inner = match action {
            0 => a * u + b * (l + rt),
            1 => a * d + b * (l + rt),
            2 => a * l + b * (u + d),
            _ => a * rt + b * (u + d),
        };
        r + g * inner
    }
}

/// Index of the first maximum (exact comparisons; ties go to the lowest index), with
/// selects rather than branches, so that row loops vectorise.
#[inline(always)]
fn argmax(q: [f64; 4]) -> i8 {
    let (mut best, mut top) = (0i8, q[0]);
    for (a, &qa) in q.iter().enumerate().skip(1) {
        let better = qa > top;
        best = if better { a as i8 } else { best };
        top = if better { qa } else { top };
    }
    best
}

/// The smallest and largest change over a sweep: min and max of `next − prev` over the free
/// cells (+∞, −∞ when there are none).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Change {
    lo: f64,
    hi: f64,
}

impl Change {
    const NONE: Change = Change {
        lo: f64::INFINITY,
        hi: f64::NEG_INFINITY,
    };

    fn merge(self, other: Change) -> Change {
        Change {
            lo: fmin(self.lo, other.lo),
            hi: fmax(self.hi, other.hi),
        }
    }

    /// max |change| (0 without free cells).
    fn sup(self) -> f64 {
        fmax(fmax(self.hi, -self.lo), 0.0)
    }

    /// max change − min change (0 without free cells).
    fn span(self) -> f64 {
        if self.hi >= self.lo {
            self.hi - self.lo
        } else {
            0.0
        }
    }

    /// The middle of the range (0 without free cells).
    fn middle(self) -> f64 {
        if self.hi >= self.lo {
            0.5 * (self.lo + self.hi)
        } else {
            0.0
        }
    }
}

/// `a < b ? a : b` (see [`fmax`]).
#[inline(always)]
fn fmin(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// The [`Change`] from `prev` to `next` over the free cells, given the MDP's `pad` (−0.0 at a
/// free cell, +∞ at a blocked one): min(d + pad) and max(−(pad − d)) are exactly min and max
/// of d = next − prev over the free cells (d + (−0.0) and −(−0.0 − d) are d, signed zeros
/// included; a blocked cell gives +∞ and −∞), with no mask to widen per value. Eight
/// independent accumulators, so that the reduction vectorises.
#[inline(always)]
fn change_range(next: &[f64], prev: &[f64], pad: &[f64]) -> Change {
    const LANES: usize = 8;
    let mut lo = [f64::INFINITY; LANES];
    let mut hi = [f64::NEG_INFINITY; LANES];
    let (cn, cp, cq) = (
        next.chunks_exact(LANES),
        prev.chunks_exact(LANES),
        pad.chunks_exact(LANES),
    );
    let (rn, rp, rq) = (cn.remainder(), cp.remainder(), cq.remainder());
    for ((n, p), q) in cn.zip(cp).zip(cq) {
        for i in 0..LANES {
            let d = n[i] - p[i];
            lo[i] = fmin(lo[i], d + q[i]);
            hi[i] = fmax(hi[i], -(q[i] - d));
        }
    }
    let mut change = Change {
        lo: lo.iter().copied().fold(f64::INFINITY, fmin),
        hi: hi.iter().copied().fold(f64::NEG_INFINITY, fmax),
    };
    for ((n, p), q) in rn.iter().zip(rp).zip(rq) {
        let d = n - p;
        change = change.merge(Change {
            lo: d + q,
            hi: -(q - d),
        });
    }
    change
}

/// Rows per parallel work item: about four items per pool thread, none smaller than
/// [`MIN_BAND_CELLS`] cells. (It only balances load: results do not depend on it.)
fn band_rows(width: usize, height: usize) -> usize {
    let target = height.div_ceil(4 * rayon::current_num_threads()).max(1);
    target.max(MIN_BAND_CELLS.div_ceil(width)).min(height)
}

/// The rows above and below `row` in `values`, or the row itself at the grid's edge (where the
/// mask makes the move invalid anyway).
#[inline(always)]
fn row_neighbourhood(values: &[f64], width: usize, height: usize, row: usize) -> [&[f64]; 3] {
    let cur = &values[row * width..(row + 1) * width];
    let up = if row > 0 {
        &values[(row - 1) * width..row * width]
    } else {
        cur
    };
    let down = if row + 1 < height {
        &values[(row + 1) * width..(row + 2) * width]
    } else {
        cur
    };
    [up, cur, down]
}

/// One synchronous sweep: `next[row]` = `kernel(row, up, cur, down, next_row)` over all rows,
/// where the three input rows come from `prev`; returns the range of next(s) − prev(s) over
/// the free cells.
fn sweep<K>(mdp: &GridMdp, prev: &[f64], next: &mut [f64], parallel: bool, kernel: &K) -> Change
where
    K: Fn(usize, [&[f64]; 3], &mut [f64]) + Sync,
{
    let (w, h) = (mdp.width, mdp.height);
    let run_band = |first_row: usize, band: &mut [f64]| -> Change {
        crate::simd::wide(
            #[inline(always)]
            || {
                let mut change = Change::NONE;
                for (i, out) in band.chunks_exact_mut(w).enumerate() {
                    let row = first_row + i;
                    let rows = row_neighbourhood(prev, w, h, row);
                    kernel(row, rows, out);
                    change = change.merge(change_range(out, rows[1], &mdp.pad[row * w..(row + 1) * w]));
                }
                change
            },
        )
    };
    if parallel {
        let rows = band_rows(w, h);
        next.par_chunks_mut(rows * w)
            .enumerate()
            .map(|(band, chunk)| run_band(band * rows, chunk))
            .reduce(|| Change::NONE, Change::merge)
    } else {
        run_band(0, next)
    }
}

/// Calls `f(row, out_row)` for every row of `out` (rows of `width` entries), in parallel
/// bands or not.
fn for_each_row<T, F>(out: &mut [T], width: usize, height: usize, parallel: bool, f: &F)
where
    T: Send,
    F: Fn(usize, &mut [T]) + Sync,
{
    if parallel {
        let rows = band_rows(width, height);
        out.par_chunks_mut(rows * width)
            .enumerate()
            .for_each(|(band, chunk)| {
                for (i, row_out) in chunk.chunks_exact_mut(width).enumerate() {
                    f(band * rows + i, row_out);
                }
            });
    } else {
        for (row, row_out) in out.chunks_exact_mut(width).enumerate() {
            f(row, row_out);
        }
    }
}

/// The row kernel of the optimality sweeps: [`bellman_row`] of grid row `row` under `reward`,
/// compiled for AVX2 where the CPU has it ([`crate::simd::wide`]).
fn bellman_kernel<'a>(
    mdp: &'a GridMdp,
    reward: &'a [f64],
) -> impl Fn(usize, [&[f64]; 3], &mut [f64]) + Sync + 'a {
    let (k, w) = (mdp.coefficients(), mdp.width);
    move |row, rows, out| {
        let span = row * w..(row + 1) * w;
        crate::simd::wide(
            #[inline(always)]
            || bellman_row(k, rows, &reward[span.clone()], &mdp.mask[span], out),
        );
    }
}

/// The Bellman optimality backup of one row: `out[c] = max_a Q(s, a)`, 0 at blocked cells.
#[inline(always)]
fn bellman_row(k: Stencil, rows: [&[f64]; 3], reward: &[f64], mask: &[u8], out: &mut [f64]) {
    bellman_cols(k, rows, reward, mask, out, 0..rows[1].len());
}

/// [`bellman_row`] for the columns `cols` only (the rest of `out` is left as it is).
///
/// Written with equal-length slices and branch-free selects so that LLVM vectorises the
/// interior columns; the two edge columns are done separately.
#[inline(always)]
fn bellman_cols(
    k: Stencil,
    [up, cur, down]: [&[f64]; 3],
    reward: &[f64],
    mask: &[u8],
    out: &mut [f64],
    cols: std::ops::Range<usize>,
) {
    let w = cur.len();
    let cell = |m: u8, r: f64, c: f64, u: f64, d: f64, l: f64, rt: f64| -> f64 {
        let v = k.best(r, resolve(m, c, u, d, l, rt));
        if m & FREE != 0 { v } else { 0.0 }
    };
    let edge = |c: usize| {
        let left = if c > 0 { cur[c - 1] } else { cur[c] };
        let right = if c + 1 < w { cur[c + 1] } else { cur[c] };
        cell(mask[c], reward[c], cur[c], up[c], down[c], left, right)
    };
    if cols.is_empty() {
        return;
    }
    if cols.start == 0 {
        out[0] = edge(0);
    }
    if cols.end == w && w > 1 {
        out[w - 1] = edge(w - 1);
    }
    let (a, b) = (cols.start.max(1), cols.end.min(w - 1));
    if a >= b {
        return;
    }
    let (left, centre, right) = (&cur[a - 1..b - 1], &cur[a..b], &cur[a + 1..b + 1]);
    let (up, down) = (&up[a..b], &down[a..b]);
    let (reward, mask) = (&reward[a..b], &mask[a..b]);
    let out = &mut out[a..b];
    for i in 0..b - a {
        out[i] = cell(mask[i], reward[i], centre[i], up[i], down[i], left[i], right[i]);
    }
}

/// Calls `f(col, [up, down, left, right])`, the values the four moves reach, for each free
/// cell of one row (the scalar path of the solvers that are not throughput-critical).
#[inline(always)]
fn for_each_free_cell([up, cur, down]: [&[f64]; 3], mask: &[u8], mut f: impl FnMut(usize, [f64; 4])) {
    let w = cur.len();
    for c in 0..w {
        let m = mask[c];
        if m & FREE == 0 {
            continue;
        }
        let left = if c > 0 { cur[c - 1] } else { cur[c] };
        let right = if c + 1 < w { cur[c + 1] } else { cur[c] };
        f(c, resolve(m, cur[c], up[c], down[c], left, right));
    }
}

/// epsilon · (1 − gamma) / (2 · gamma): the sup-norm change below which value iteration stops
/// (Puterman 1994, Theorem 6.3.1).
fn stopping_threshold(epsilon: f64, gamma: f64) -> f64 {
    epsilon * (1.0 - gamma) / (2.0 * gamma)
}

/// What is wrong with a reward map (shared by the solvers' error enums).
enum RewardIssue {
    Length { expected: usize, actual: usize },
    NonFinite { cell: usize, value: f64 },
    Overflow { max_abs: f64, gamma: f64 },
}

/// Checks a reward map: one entry per cell, finite at free cells, and small enough that the
/// (soft) values, bounded by (max |R| + log 4) / (1 − gamma), stay finite with room to spare.
fn check_reward(mdp: &GridMdp, reward: &[f64]) -> Result<(), RewardIssue> {
    if reward.len() != mdp.num_cells() {
        return Err(RewardIssue::Length {
            expected: mdp.num_cells(),
            actual: reward.len(),
        });
    }
    let (max_abs, finite) = crate::simd::wide(
        #[inline(always)]
        || free_abs_max(reward, &mdp.blocked),
    );
    if !finite {
        let bad = (reward.iter().zip(&mdp.blocked)).position(|(r, &b)| !b && !r.is_finite());
        if let Some(cell) = bad {
            return Err(RewardIssue::NonFinite {
                cell,
                value: reward[cell],
            });
        }
    }
    let bound = (max_abs + 2.0) / (1.0 - mdp.gamma);
    if !(4.0 * bound).is_finite() {
        return Err(RewardIssue::Overflow {
            max_abs,
            gamma: mdp.gamma,
        });
    }
    Ok(())
}

/// The largest |r| over the cells not `blocked` (0 if none) and whether each of them is
/// finite, in four lanes with selects and no early exit, so that the loop vectorises (a test a
/// cell that could return was one of the solver's largest costs at 512²: perf). The maximum of
/// absolute values is the same whatever the order (no signed zeros, no NaN among the finite).
#[inline(always)]
fn free_abs_max(values: &[f64], blocked: &[bool]) -> (f64, bool) {
    use crate::simd::LANES;
    let (mut top, mut finite) = ([0.0f64; LANES], [true; LANES]);
    crate::simd::for_each_in_lanes(values, blocked, |lane, v, b| {
        let a = if b { 0.0 } else { v.abs() };
        finite[lane] &= a <= f64::MAX;
        top[lane] = if a > top[lane] { a } else { top[lane] };
    });
    let max = top.into_iter().fold(0.0, |m, a| if a > m { a } else { m });
    (max, finite.into_iter().all(|f| f))
}

impl From<RewardIssue> for SolveError {
    fn from(issue: RewardIssue) -> Self {
        match issue {
            RewardIssue::Length { expected, actual } => SolveError::RewardLengthMismatch { expected, actual },
            RewardIssue::NonFinite { cell, value } => SolveError::NonFiniteReward { cell, value },
            RewardIssue::Overflow { max_abs, gamma } => SolveError::RewardOverflow { max_abs, gamma },
        }
    }
}

impl From<RewardIssue> for EvaluateError {
    fn from(issue: RewardIssue) -> Self {
        match issue {
            RewardIssue::Length { expected, actual } => {
                EvaluateError::RewardLengthMismatch { expected, actual }
            }
            RewardIssue::NonFinite { cell, value } => EvaluateError::NonFiniteReward { cell, value },
            RewardIssue::Overflow { max_abs, gamma } => EvaluateError::RewardOverflow { max_abs, gamma },
        }
    }
}

impl ValueIteration {
    fn schedule(&self, parallel: bool, deadline: Option<Instant>) -> Schedule {
        Schedule {
            epsilon: self.epsilon,
            stopping: self.stopping,
            max_iterations: self.max_iterations,
            parallel,
            deadline,
        }
    }

    /// Solves the grid MDP by value iteration: optimal values and the greedy policy.
    ///
    /// Synchronous (Jacobi) sweeps of the Bellman optimality operator (method.md §4):
    ///
    /// ```text
    /// Q_k(s, a)  = R(s) + gamma · Σ_s' P(s' | s, a) · V_k(s')
    /// V_{k+1}(s) = max_a Q_k(s, a)
    /// ```
    ///
    /// from V_0 = 0 (or `warm_start`), until ||V_{k+1} − V_k||_∞ < epsilon · (1 − gamma) /
    /// (2 · gamma). Then ||V_{k+1} − V*||_∞ < epsilon / 2 and the greedy policy of V_{k+1} is
    /// epsilon-optimal (Puterman 1994, Theorem 6.3.1; the stopping rule of pymdptoolbox's
    /// `ValueIteration`). [`Stopping::Span`] tests the change's spread instead, with the same
    /// guarantees; [`Order::Changed`] sweeps only the cells whose inputs changed between the
    /// Jacobi sweeps that take the test. The policy is the arg-max of Q computed from the returned values,
    /// ties (exactly equal Q) to the lowest action index.
    ///
    /// The sweep is a stencil: with U, D, L, Rt the values the four moves reach (the cell's own
    /// value where a move is invalid), p = slip,
    ///
    /// ```text
    /// Q(s, F) = R + gamma · ((1 − p) · U  + (p/2) · (L + Rt))
    /// Q(s, B) = R + gamma · ((1 − p) · D  + (p/2) · (L + Rt))
    /// Q(s, L) = R + gamma · ((1 − p) · L  + (p/2) · (U + D))
    /// Q(s, R) = R + gamma · ((1 − p) · Rt + (p/2) · (U + D))
    /// ```
    ///
    /// F and B share the term (p/2)(L + Rt) and the factor (1 − p) ≥ 0, so max(Q_F, Q_B) =
    /// R + gamma · ((1 − p) · max(U, D) + (p/2)(L + Rt)), and likewise for L and R; the sweep
    /// evaluates
    ///
    /// ```text
    /// V(s) = R + gamma · max((1 − p) · max(U, D) + (p/2)(L + Rt),
    ///                        (1 − p) · max(L, Rt) + (p/2)(U + D))
    /// ```
    ///
    /// Because floating-point rounding is monotone, this equals the maximum of the four Q
    /// values above bit for bit; each of the four is still determined, and a sweep counts as
    /// 4 backups per free cell. Rows are processed as slices (previous, current, next row of
    /// V_k) with branch-free selects, so the compiler vectorises them; with
    /// [`Threads::Rayon`] the rows are split into bands, one rayon task each, and the
    /// convergence test is a max-reduction. Values and policy do not depend on the threading.
    ///
    /// # Arguments
    /// * `mdp`: the grid MDP (gamma and slip included).
    /// * `reward`: R(s), one per cell (entries at blocked cells are ignored).
    /// * `warm_start`: initial V_0, one per cell (blocked entries ignored), e.g. the values of
    ///   a previous solve on a similar reward; `None` starts from 0.
    ///
    /// # Returns
    /// [`Solution`]: values (0 at blocked cells), policy (−1 at blocked cells), sweeps, whether
    /// the test was met, backups. If `max_iterations` sweeps do not meet the test, the last
    /// values are returned with `converged == false`.
    ///
    /// # Complexity
    /// O(cells) per sweep, and from V = 0 at most about
    /// log(epsilon (1 − gamma) / (2 gamma max|R|)) / log gamma sweeps (the change shrinks by
    /// gamma per sweep). Memory: two value buffers and the policy, besides the reward and the
    /// MDP's byte mask and f64 pad: O(cells), 25 bytes per cell of working memory (e.g. 26 MB at
    /// 1024²).
    ///
    /// # Errors
    /// [`SolveError`] for a reward or warm start of the wrong length or with a non-finite free
    /// entry, a reward so large that the values overflow, or epsilon not finite and positive.
    ///
    /// # Example
    /// ```
    /// use sarex_core::mdp::{GridMdp, ValueIteration};
    /// // A 1 × 3 corridor, reward 1 at the right end, no slip, gamma = 0.5:
    /// // V = (gamma² , gamma, 1) / (1 − gamma) = (0.5, 1, 2).
    /// let mdp = GridMdp::new(3, 1, vec![false; 3], 0.5, 0.0).unwrap();
    /// let vi = ValueIteration { epsilon: 1e-12, ..ValueIteration::default() };
    /// let sol = vi.solve(&mdp, &[0.0, 0.0, 1.0], None).unwrap();
    /// assert!(sol.converged);
    /// for (v, exact) in sol.values.iter().zip([0.5, 1.0, 2.0]) {
    ///     assert!((v - exact).abs() < 1e-12);
    /// }
    /// assert_eq!(sol.policy, vec![3, 3, 0]); // right, right; at the goal every action ties
    /// assert_eq!(sol.backups, 4 * 3 * sol.iterations as u64);
    /// ```
    ///
    /// # References
    /// R. Bellman, *Dynamic Programming*, Princeton University Press, 1957.
    /// M. L. Puterman, *Markov Decision Processes*, Wiley, 1994, §6.3.
    pub fn solve(
        &self,
        mdp: &GridMdp,
        reward: &[f64],
        warm_start: Option<&[f64]>,
    ) -> Result<Solution, SolveError> {
        let solved = self.solve_values(mdp, reward, warm_start)?;
        let mut policy = vec![-1i8; mdp.num_cells()];
        fill_greedy(
            mdp,
            reward,
            &solved.values,
            &mut policy,
            self.threads.parallel(mdp.num_cells()),
        );
        Ok(Solution {
            values: solved.values,
            policy,
            iterations: solved.iterations,
            converged: solved.converged,
            backups: solved.backups,
        })
    }

    /// [`ValueIteration::solve`] without the greedy policy over the grid (a decision that
    /// needs the action of one cell takes it from [`q_values`]; [`greedy_policy`] gives the
    /// rest later, the same as `solve`'s).
    ///
    /// # Errors
    /// As [`ValueIteration::solve`].
    pub fn solve_values(
        &self,
        mdp: &GridMdp,
        reward: &[f64],
        warm_start: Option<&[f64]>,
    ) -> Result<Values, SolveError> {
        self.solve_values_reusing(mdp, reward, warm_start.map(<[f64]>::to_vec), Vec::new())
            .map(|(values, _)| values)
    }

    /// [`ValueIteration::solve_values`] in buffers the caller keeps: the warm start is taken
    /// by value and becomes [`Values::values`], and `spare` (any length, any content) is the
    /// sweeps' second buffer, handed back for the next solve. A stage that solves every frame
    /// then allocates nothing per solve (at 512², two 2 MB buffers it would otherwise fault
    /// in each time). The results are `solve_values`'s, bit for bit.
    ///
    /// # Errors
    /// As [`ValueIteration::solve`].
    pub fn solve_values_reusing(
        &self,
        mdp: &GridMdp,
        reward: &[f64],
        warm_start: Option<Vec<f64>>,
        spare: Vec<f64>,
    ) -> Result<(Values, Vec<f64>), SolveError> {
        self.solve_values_until(mdp, reward, warm_start, spare, None)
    }

    /// [`ValueIteration::solve_values_reusing`] that also stops at `deadline`: once it has
    /// passed, the solve returns after the sweep under way with the values reached
    /// ([`Values::converged`] false unless that sweep met the test). At least one sweep is
    /// done. The values are an iterate, not a guarantee: a warm start from them goes on where
    /// this solve stopped, and a solve that meets the test before the deadline is
    /// `solve_values_reusing`'s, bit for bit.
    ///
    /// # Errors
    /// As [`ValueIteration::solve`].
    pub fn solve_values_until(
        &self,
        mdp: &GridMdp,
        reward: &[f64],
        warm_start: Option<Vec<f64>>,
        spare: Vec<f64>,
        deadline: Option<Instant>,
    ) -> Result<(Values, Vec<f64>), SolveError> {
        let cells = mdp.num_cells();
        check_reward(mdp, reward)?;
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return Err(SolveError::InvalidEpsilon {
                epsilon: self.epsilon,
            });
        }
        let values = match warm_start {
            Some(start) => checked_start(mdp, start)?,
            None => vec![0.0; cells],
        };
        let parallel = self.threads.parallel(cells);
        let kernel = bellman_kernel(mdp, reward);
        let schedule = self.schedule(parallel, deadline);
        let (values, spare, iterations, converged, backups) = match self.order {
            Order::Jacobi => {
                let (values, spare, iterations, converged) = iterate(mdp, values, spare, schedule, &kernel);
                let backups = (NUM_ACTIONS * mdp.num_free) as u64 * iterations as u64;
                (values, spare, iterations, converged, backups)
            }
            Order::Changed => iterate_changed(
                mdp,
                values,
                spare,
                schedule,
                reward,
                in_place_band_rows(mdp.height),
            ),
        };
        let solved = Values {
            values,
            iterations,
            converged,
            backups,
        };
        Ok((solved, spare))
    }
}

/// How much [`coarse_start`] coarsens the grid: blocks of `COARSE_FACTOR` × `COARSE_FACTOR`
/// cells.
pub const COARSE_FACTOR: usize = 4;

/// A warm start for a solve that has none: the values of the same problem on a grid
/// coarsened into blocks of [`COARSE_FACTOR`]² cells, each cell given its block's value.
///
/// A coarse cell is free when at least half its block is; its reward is the mean reward of
/// the block's free cells times (1 − gamma^f) / (1 − gamma), its discount gamma^f (one
/// coarse move stands for f moves), the slip the same, so a reward that is the same
/// everywhere gives exactly R / (1 − gamma), as on the fine grid. The coarse problem is
/// solved by `solver` from 0 (f² times fewer cells, and f times fewer moves to carry a value
/// across the map). A fine cell whose block is blocked on the coarse grid starts from its
/// block's mean reward / (1 − gamma). The start is only a start: the fine solve's stopping
/// test gives its guarantees whatever it is. (0 everywhere if gamma^f underflows.)
///
/// # Errors
/// As [`ValueIteration::solve`] (the reward is checked against `mdp`).
pub fn coarse_start(mdp: &GridMdp, reward: &[f64], solver: &ValueIteration) -> Result<Vec<f64>, SolveError> {
    check_reward(mdp, reward)?;
    let f = COARSE_FACTOR;
    let (w, h) = (mdp.width, mdp.height);
    let cw = w.div_ceil(f);
    let block = |s: usize| (s / w / f) * cw + (s % w) / f;
    let mut sum = vec![0.0; cw * h.div_ceil(f)];
    let mut free = vec![0usize; sum.len()];
    for s in (0..w * h).filter(|&s| !mdp.blocked[s]) {
        sum[block(s)] += reward[s];
        free[block(s)] += 1;
    }
    let mean: Vec<f64> = sum
        .iter()
        .zip(&free)
        .map(|(&r, &n)| r / n.max(1) as f64)
        .collect();
    let gamma = mdp.gamma;
    let coarse_gamma = gamma.powi(f as i32);
    let scale = (1.0 - coarse_gamma) / (1.0 - gamma);
    let coarse_blocked = free.iter().map(|&n| 2 * n < f * f).collect();
    let coarse_reward: Vec<f64> = mean.iter().map(|&r| r * scale).collect();
    let Ok(coarse) = GridMdp::new(cw, h.div_ceil(f), coarse_blocked, coarse_gamma, mdp.slip) else {
        // (gamma^f underflowed to 0: the values are the rewards, a start no better than 0)
        return Ok(vec![0.0; w * h]);
    };
    let solved = solver.solve_values(&coarse, &coarse_reward, None)?;
    let mut start = vec![0.0; w * h];
    for s in (0..w * h).filter(|&s| !mdp.blocked[s]) {
        let c = block(s);
        start[s] = if coarse.blocked[c] {
            mean[c] / (1.0 - gamma)
        } else {
            solved.values[c]
        };
    }
    Ok(start)
}

/// A warm start made ready: one entry per cell, finite at the free cells, 0 at the blocked
/// ones.
fn checked_start(mdp: &GridMdp, mut start: Vec<f64>) -> Result<Vec<f64>, SolveError> {
    if start.len() != mdp.num_cells() {
        return Err(SolveError::WarmStartLengthMismatch {
            expected: mdp.num_cells(),
            actual: start.len(),
        });
    }
    // (branch-free, so that it vectorises; the bad cell looked for only if there is one)
    let finite = crate::simd::wide(
        #[inline(always)]
        || {
            let mut finite = true;
            for (v, &b) in start.iter_mut().zip(&mdp.blocked) {
                finite &= b | v.is_finite();
                *v = if b { 0.0 } else { *v };
            }
            finite
        },
    );
    if !finite {
        let bad = (start.iter().zip(&mdp.blocked)).position(|(v, &b)| !b && !v.is_finite());
        if let Some(cell) = bad {
            return Err(SolveError::NonFiniteWarmStart {
                cell,
                value: start[cell],
            });
        }
    }
    Ok(start)
}

/// How [`iterate`] runs: the test, the limit, the threads.
#[derive(Debug, Clone, Copy)]
struct Schedule {
    epsilon: f64,
    stopping: Stopping,
    max_iterations: usize,
    parallel: bool,
    /// When to stop whether or not the test is met.
    deadline: Option<Instant>,
}

impl Schedule {
    /// Jacobi sweeps to the sup-norm test (the evaluators' and soft value iteration's).
    fn jacobi(epsilon: f64, max_iterations: usize, parallel: bool) -> Schedule {
        Schedule {
            epsilon,
            stopping: Stopping::Sup,
            max_iterations,
            parallel,
            deadline: None,
        }
    }
}

impl Schedule {
    /// Whether another sweep may start, `iterations` done: below the sweep limit, and before
    /// the deadline unless none was done yet (a solve does at least one).
    fn may_sweep(&self, iterations: usize) -> bool {
        iterations < self.max_iterations
            && (iterations == 0 || self.deadline.is_none_or(|d| Instant::now() < d))
    }

    /// Whether a Jacobi sweep's change passes the stopping test.
    fn passes(&self, change: Change, threshold: f64) -> bool {
        match self.stopping {
            Stopping::Sup => change.sup() < threshold,
            // (sp < 2 · threshold is epsilon (1 − gamma) / gamma)
            Stopping::Span => change.span() < 2.0 * threshold,
        }
    }

    /// With [`Stopping::Span`], moves the free cells' values by gamma / (1 − gamma) times the
    /// middle of the last change (the test was met).
    fn finish(&self, mdp: &GridMdp, values: &mut [f64], change: Change) {
        if self.stopping == Stopping::Span {
            let shift = mdp.gamma / (1.0 - mdp.gamma) * change.middle();
            for (v, &b) in values.iter_mut().zip(&mdp.blocked) {
                if !b {
                    *v += shift;
                }
            }
        }
    }
}

/// Runs Jacobi sweeps of `kernel` from `values` until the stopping test or the sweep limit,
/// with `next` (any content) as the second buffer; returns (values, the other buffer, sweeps,
/// converged).
fn iterate<K>(
    mdp: &GridMdp,
    mut values: Vec<f64>,
    mut next: Vec<f64>,
    schedule: Schedule,
    kernel: &K,
) -> (Vec<f64>, Vec<f64>, usize, bool)
where
    K: Fn(usize, [&[f64]; 3], &mut [f64]) + Sync,
{
    let threshold = stopping_threshold(schedule.epsilon, mdp.gamma);
    next.resize(values.len(), 0.0); // (every entry is written before it is read)
    let mut iterations = 0;
    while schedule.may_sweep(iterations) {
        let change = sweep(mdp, &values, &mut next, schedule.parallel, kernel);
        std::mem::swap(&mut values, &mut next);
        iterations += 1;
        if schedule.passes(change, threshold) {
            schedule.finish(mdp, &mut values, change);
            return (values, next, iterations, true);
        }
    }
    (values, next, iterations, false)
}

/// The columns within `cols` where `next` and `prev` differ by more than `tolerance`, as one
/// range from the first to the last (empty if none).
///
/// Scanned in blocks of [`SCAN_BLOCK`] columns tested whole (no early exit inside a block, so
/// the test vectorises), then the first block with a change column by column: the same
/// columns as a scan one column at a time, which this was, and which took 1 ns a cell at 512²
/// after every Jacobi test.
#[inline(always)]
fn changed_cols(
    next: &[f64],
    prev: &[f64],
    cols: std::ops::Range<usize>,
    tolerance: f64,
) -> std::ops::Range<usize> {
    let offset = cols.start;
    let (next, prev) = (&next[cols.clone()], &prev[cols]);
    let over = |i: &usize| (next[*i] - prev[*i]).abs() > tolerance;
    let block_over = |(a, b): (&[f64], &[f64])| {
        (a.iter().zip(b)).fold(false, |any, (x, y)| any | ((x - y).abs() > tolerance))
    };
    let n = next.len();
    let Some(first_block) = (next.chunks(SCAN_BLOCK).zip(prev.chunks(SCAN_BLOCK))).position(block_over)
    else {
        return offset..offset;
    };
    let start = first_block * SCAN_BLOCK;
    let first = (start..n).find(over).unwrap_or(start);
    // (from the end: the k-th block from the right covers the columns n − (k + 1)·B .. n − k·B)
    let last_block = (next.rchunks(SCAN_BLOCK).zip(prev.rchunks(SCAN_BLOCK)))
        .position(block_over)
        .unwrap_or(0);
    let end = n - last_block * SCAN_BLOCK;
    let last = (first..end).rev().find(over).unwrap_or(first);
    offset + first..offset + last + 1
}

/// Columns [`changed_cols`] tests at a time.
const SCAN_BLOCK: usize = 16;

/// The columns of each row a [`Order::Changed`] sweep updates: one range per row (empty when
/// the row has none).
struct Changed {
    width: usize,
    /// Per row, the columns that changed by more than the tolerance in the last sweep.
    changed: Vec<std::ops::Range<usize>>,
}

impl Changed {
    fn new(width: usize, height: usize) -> Changed {
        Changed {
            width,
            changed: vec![0..0; height],
        }
    }

    fn any(&self) -> bool {
        self.changed.iter().any(|r| !r.is_empty())
    }

    /// The columns of `row` whose inputs changed: the changed columns of the row and of the
    /// rows above and below, each widened by one column.
    fn inputs_changed(&self, row: usize) -> std::ops::Range<usize> {
        let h = self.changed.len();
        let mut lo = usize::MAX;
        let mut hi = 0;
        for r in row.saturating_sub(1)..(row + 2).min(h) {
            let c = &self.changed[r];
            if !c.is_empty() {
                lo = lo.min(c.start.saturating_sub(1));
                hi = hi.max((c.end + 1).min(self.width));
            }
        }
        if lo < hi { lo..hi } else { 0..0 }
    }
}

/// Rows per band of [`Order::Changed`]'s in-place sweeps: a grid of at least
/// [`IN_PLACE_BANDS_FROM_ROWS`] rows is split into bands of [`IN_PLACE_BAND_ROWS`] rows (the
/// last one taking the rest), swept independently of each other, so that they may run on
/// different threads; a smaller grid is one band.
fn in_place_band_rows(height: usize) -> usize {
    if height < IN_PLACE_BANDS_FROM_ROWS {
        return height.max(1);
    }
    height.div_ceil(height / IN_PLACE_BAND_ROWS)
}

/// Value iteration with [`Order::Changed`]: Jacobi sweeps for the stopping test, and between
/// them in-place sweeps of the cells whose inputs changed by more than the threshold, with
/// `next` (any content) as the Jacobi sweeps' second buffer. The in-place sweeps go row by row
/// within bands of `band_rows` rows; a band's edge rows read the neighbouring band's rows as
/// the last sweep left them, so the bands are independent and the result does not depend on
/// how many threads sweep them. Returns (values, the other buffer, sweeps, converged, backups).
fn iterate_changed(
    mdp: &GridMdp,
    mut values: Vec<f64>,
    mut next: Vec<f64>,
    schedule: Schedule,
    reward: &[f64],
    band_rows: usize,
) -> (Vec<f64>, Vec<f64>, usize, bool, u64) {
    let (w, h) = (mdp.width, mdp.height);
    let k = mdp.coefficients();
    let threshold = stopping_threshold(schedule.epsilon, mdp.gamma);
    let tolerance = threshold;
    let kernel = bellman_kernel(mdp, reward);
    next.resize(values.len(), 0.0); // (every entry is written before it is read)
    let band_rows = band_rows.clamp(1, h.max(1));
    let bands = h.div_ceil(band_rows);
    let mut changed = Changed::new(w, h);
    let mut old_changed = Changed::new(w, h);
    // (per band its own scratch row, and the rows beyond its edges as the last sweep left them)
    let mut scratch = vec![0.0; w * bands];
    let mut edges = vec![0.0; 2 * w * bands];
    let mut iterations = 0;
    let mut backups = 0u64;
    while schedule.may_sweep(iterations) {
        // The test: a Jacobi sweep of every cell.
        let change = sweep(mdp, &values, &mut next, schedule.parallel, &kernel);
        iterations += 1;
        backups += (NUM_ACTIONS * mdp.num_free) as u64;
        if schedule.passes(change, threshold) {
            std::mem::swap(&mut values, &mut next);
            schedule.finish(mdp, &mut values, change);
            return (values, next, iterations, true, backups);
        }
        crate::simd::wide(
            #[inline(always)]
            || {
                for row in 0..h {
                    let span = row * w..(row + 1) * w;
                    changed.changed[row] = changed_cols(&next[span.clone()], &values[span], 0..w, tolerance);
                }
            },
        );
        std::mem::swap(&mut values, &mut next);
        // Then only what changed, until nothing changes by more than the tolerance.
        while changed.any() && schedule.may_sweep(iterations) {
            std::mem::swap(&mut changed, &mut old_changed);
            if bands > 1 {
                for (band, edge) in edges.chunks_exact_mut(2 * w).enumerate() {
                    let (above, below) = edge.split_at_mut(w);
                    let (first, last) = (band * band_rows, ((band + 1) * band_rows).min(h) - 1);
                    if first > 0 {
                        above.copy_from_slice(&values[(first - 1) * w..first * w]);
                    }
                    if last + 1 < h {
                        below.copy_from_slice(&values[(last + 1) * w..(last + 2) * w]);
                    }
                }
            }
            let sweep_band = |band: usize,
                              out: &mut [f64],
                              rows_changed: &mut [std::ops::Range<usize>],
                              scratch: &mut [f64],
                              edge: &[f64]| {
                let edge = (bands > 1).then(|| edge.split_at(w));
                let work = InPlaceBand {
                    k,
                    reward,
                    mask: &mdp.mask,
                    width: w,
                    height: h,
                    first_row: band * band_rows,
                    edge,
                    tolerance,
                };
                work.sweep(out, rows_changed, &old_changed, scratch)
            };
            // (threads only where there is enough to split: the bits are the same either way;
            // the cells to update counted only where threads could take them)
            let split = schedule.parallel
                && bands > 1
                && (0..h)
                    .map(|row| old_changed.inputs_changed(row).len())
                    .sum::<usize>()
                    >= MIN_BAND_CELLS;
            let updated: usize = if split {
                values
                    .par_chunks_mut(band_rows * w)
                    .zip(changed.changed.par_chunks_mut(band_rows))
                    .zip(scratch.par_chunks_exact_mut(w))
                    .zip(edges.par_chunks_exact(2 * w))
                    .enumerate()
                    .map(|(band, (((out, rows), scratch), edge))| sweep_band(band, out, rows, scratch, edge))
                    .sum()
            } else {
                values
                    .chunks_mut(band_rows * w)
                    .zip(changed.changed.chunks_mut(band_rows))
                    .zip(scratch.chunks_exact_mut(w))
                    .zip(edges.chunks_exact(2 * w))
                    .enumerate()
                    .map(|(band, (((out, rows), scratch), edge))| sweep_band(band, out, rows, scratch, edge))
                    .sum()
            };
            iterations += 1;
            backups += (NUM_ACTIONS * updated) as u64;
        }
    }
    (values, next, iterations, false, backups)
}

/// One band of an [`Order::Changed`] in-place sweep: what it reads.
struct InPlaceBand<'a> {
    k: Stencil,
    reward: &'a [f64],
    mask: &'a [u8],
    width: usize,
    height: usize,
    /// The grid row of the band's first row.
    first_row: usize,
    /// The rows above and below the band as the last sweep left them (`None`: one band).
    edge: Option<(&'a [f64], &'a [f64])>,
    tolerance: f64,
}

impl InPlaceBand<'_> {
    /// Sweeps the band's rows (`out`, rows of the grid from `first_row`) in place where their
    /// inputs changed in the last sweep (`old`), recording in `rows_changed` the columns that
    /// changed by more than the tolerance; returns the cells updated.
    fn sweep(
        &self,
        out: &mut [f64],
        rows_changed: &mut [std::ops::Range<usize>],
        old: &Changed,
        scratch: &mut [f64],
    ) -> usize {
        crate::simd::wide(
            #[inline(always)]
            || self.sweep_rows(out, rows_changed, old, scratch),
        )
    }

    /// [`InPlaceBand::sweep`]'s loop.
    #[inline(always)]
    fn sweep_rows(
        &self,
        out: &mut [f64],
        rows_changed: &mut [std::ops::Range<usize>],
        old: &Changed,
        scratch: &mut [f64],
    ) -> usize {
        let w = self.width;
        let n = out.len() / w;
        let mut updated = 0;
        for i in 0..n {
            let row = self.first_row + i;
            let cols = old.inputs_changed(row);
            if cols.is_empty() {
                rows_changed[i] = 0..0;
                continue;
            }
            let cur = &out[i * w..(i + 1) * w];
            let up = match (i, self.edge) {
                (0, Some((above, _))) if row > 0 => above,
                (0, _) => cur,
                _ => &out[(i - 1) * w..i * w],
            };
            let down = match self.edge {
                _ if i + 1 < n => &out[(i + 1) * w..(i + 2) * w],
                Some((_, below)) if row + 1 < self.height => below,
                _ => cur,
            };
            let span = row * w..(row + 1) * w;
            bellman_cols(
                self.k,
                [up, cur, down],
                &self.reward[span.clone()],
                &self.mask[span],
                scratch,
                cols.clone(),
            );
            let current = &mut out[i * w..(i + 1) * w];
            rows_changed[i] = changed_cols(scratch, current, cols.clone(), self.tolerance);
            current[cols.clone()].copy_from_slice(&scratch[cols.clone()]);
            updated += cols.len();
        }
        updated
    }
}

/// Writes the greedy policy of `values` into `policy` (−1 at blocked cells).
fn fill_greedy(mdp: &GridMdp, reward: &[f64], values: &[f64], policy: &mut [i8], parallel: bool) {
    let (w, h) = (mdp.width, mdp.height);
    let k = mdp.coefficients();
    let row_policy = |row: usize, out: &mut [i8]| {
        let span = row * w..(row + 1) * w;
        crate::simd::wide(
            #[inline(always)]
            || {
                greedy_row(
                    k,
                    row_neighbourhood(values, w, h, row),
                    &reward[span.clone()],
                    &mdp.mask[span],
                    out,
                );
            },
        );
    };
    for_each_row(policy, w, h, parallel, &row_policy);
}

/// One row of [`fill_greedy`]: the arg-max of the four Q values per free cell ([`argmax`]),
/// −1 elsewhere. The two edge cells take the scalar path; the others run as slices with
/// selects, so the loop vectorises like [`bellman_cols`].
#[inline(always)]
fn greedy_row(k: Stencil, [up, cur, down]: [&[f64]; 3], reward: &[f64], mask: &[u8], out: &mut [i8]) {
    let w = cur.len();
    let cell = |m: u8, r: f64, c: f64, u: f64, d: f64, l: f64, rt: f64| -> i8 {
        let best = argmax(k.q(r, resolve(m, c, u, d, l, rt)));
        if m & FREE != 0 { best } else { -1 }
    };
    let edge = |c: usize| {
        let left = if c > 0 { cur[c - 1] } else { cur[c] };
        let right = if c + 1 < w { cur[c + 1] } else { cur[c] };
        cell(mask[c], reward[c], cur[c], up[c], down[c], left, right)
    };
    if w == 0 {
        return;
    }
    out[0] = edge(0);
    if w > 1 {
        out[w - 1] = edge(w - 1);
    }
    if w < 3 {
        return;
    }
    let (left, centre, right) = (&cur[..w - 2], &cur[1..w - 1], &cur[2..]);
    let (up, down, reward, mask) = (&up[1..w - 1], &down[1..w - 1], &reward[1..w - 1], &mask[1..w - 1]);
    for (i, o) in out[1..w - 1].iter_mut().enumerate() {
        *o = cell(mask[i], reward[i], centre[i], up[i], down[i], left[i], right[i]);
    }
}

/// The four action values Q(s, a) = R(s) + gamma · Σ_s' P(s' | s, a) · V(s') of one state.
///
/// Uses the same arithmetic as the solvers, so max over these equals the value
/// [`ValueIteration::solve`] computes for `s` from `values` bit for bit.
///
/// # Returns
/// `None` if `s` is not a state (blocked or `≥ num_cells()`) or if `reward` or `values` does
/// not have one entry per cell.
///
/// # Complexity
/// O(1).
///
/// # Example
/// ```
/// use sarex_core::mdp::{q_values, GridMdp};
/// let mdp = GridMdp::new(3, 1, vec![false; 3], 0.5, 0.0).unwrap();
/// let q = q_values(&mdp, &[0.0, 0.0, 1.0], &[0.5, 1.0, 2.0], 1).unwrap();
/// assert_eq!(q, [0.5, 0.5, 0.25, 1.0]); // up and down stay; left 0.5 · 0.5; right 0.5 · 2
/// ```
pub fn q_values(mdp: &GridMdp, reward: &[f64], values: &[f64], s: usize) -> Option<[f64; NUM_ACTIONS]> {
    let cells = mdp.num_cells();
    if reward.len() != cells || values.len() != cells || mdp.is_blocked(s) {
        return None;
    }
    Some(mdp.coefficients().q(reward[s], neighbour_values(mdp, values, s)))
}

/// The greedy action of free cell `s` under `values`: the arg-max of [`q_values`], ties to
/// the lowest action index (as [`greedy_policy`] and [`ValueIteration::solve`]'s policy).
/// `None` where `q_values` gives none.
pub fn greedy_action(mdp: &GridMdp, reward: &[f64], values: &[f64], s: usize) -> Option<Action> {
    q_values(mdp, reward, values, s).map(|q| Action::ALL[argmax(q) as usize])
}

/// The resolved (up, down, left, right) values of a free cell.
fn neighbour_values(mdp: &GridMdp, values: &[f64], s: usize) -> [f64; 4] {
    let c = values[s];
    Action::ALL.map(|a| {
        let t = mdp.successor(s, a);
        if t == s { c } else { values[t] }
    })
}

/// The greedy policy of a value function: arg-max_a Q(s, a) per cell, ties to the lowest
/// action index, −1 at blocked cells.
///
/// # Complexity
/// O(cells).
///
/// # Errors
/// [`GreedyError`] if `reward` or `values` does not have one entry per cell.
///
/// # Example
/// ```
/// use sarex_core::mdp::{greedy_policy, GridMdp};
/// let mdp = GridMdp::new(3, 1, vec![false, false, true], 0.9, 0.0).unwrap();
/// let policy = greedy_policy(&mdp, &[0.0, 1.0, 0.0], &[9.0, 10.0, 0.0]).unwrap();
/// assert_eq!(policy, vec![3, 0, -1]);
/// ```
pub fn greedy_policy(mdp: &GridMdp, reward: &[f64], values: &[f64]) -> Result<Vec<i8>, GreedyError> {
    let cells = mdp.num_cells();
    if reward.len() != cells {
        return Err(GreedyError::RewardLengthMismatch {
            expected: cells,
            actual: reward.len(),
        });
    }
    if values.len() != cells {
        return Err(GreedyError::ValuesLengthMismatch {
            expected: cells,
            actual: values.len(),
        });
    }
    let mut policy = vec![-1i8; cells];
    fill_greedy(mdp, reward, values, &mut policy, Threads::Auto.parallel(cells));
    Ok(policy)
}

/// Iterative policy evaluation: the values V^π of a deterministic policy.
///
/// Synchronous sweeps of the policy's Bellman operator on the same stencil as
/// [`ValueIteration::solve`]:
///
/// ```text
/// V_{k+1}(s) = R(s) + gamma · Σ_s' P(s' | s, π(s)) · V_k(s')
/// ```
///
/// from V_0 = 0, until ||V_{k+1} − V_k||_∞ < epsilon · (1 − gamma) / (2 · gamma), which
/// leaves ||V_{k+1} − V^π||_∞ < epsilon / 2 (the operator is a gamma-contraction).
///
/// # Arguments
/// * `policy`: an action index 0 … 3 per cell (entries at blocked cells are ignored).
/// * `epsilon`, `max_iterations`: as in [`ValueIteration`].
///
/// # Returns
/// [`PolicyValues`]: values (0 at blocked cells), sweeps, whether the test was met.
///
/// # Complexity
/// O(cells) per sweep; memory O(cells). Sweeps run in parallel as under [`Threads::Auto`].
///
/// # Errors
/// [`EvaluateError`] on a length mismatch, a non-finite or overflowing reward, an invalid
/// action at a free cell, or an invalid epsilon.
///
/// # Example
/// ```
/// use sarex_core::mdp::{evaluate_policy, GridMdp};
/// // Always "left" on a 1 × 2 corridor with reward 1 on the right cell, gamma = 0.5:
/// // the right cell earns 1 once, then sits at the left cell forever (reward 0).
/// let mdp = GridMdp::new(2, 1, vec![false; 2], 0.5, 0.0).unwrap();
/// let v = evaluate_policy(&mdp, &[0.0, 1.0], &[2, 2], 1e-9, 1000).unwrap();
/// assert_eq!(v.values, vec![0.0, 1.0]);
/// ```
pub fn evaluate_policy(
    mdp: &GridMdp,
    reward: &[f64],
    policy: &[i8],
    epsilon: f64,
    max_iterations: usize,
) -> Result<PolicyValues, EvaluateError> {
    let cells = mdp.num_cells();
    check_reward(mdp, reward)?;
    if policy.len() != cells {
        return Err(EvaluateError::PolicyLengthMismatch {
            expected: cells,
            actual: policy.len(),
        });
    }
    let mut actions = vec![0u8; cells];
    for (cell, (&a, &b)) in policy.iter().zip(&mdp.blocked).enumerate() {
        if !b {
            if !(0..NUM_ACTIONS as i8).contains(&a) {
                return Err(EvaluateError::InvalidAction { cell, action: a });
            }
            actions[cell] = a as u8;
        }
    }
    if !(epsilon.is_finite() && epsilon > 0.0) {
        return Err(EvaluateError::InvalidEpsilon { epsilon });
    }
    let k = mdp.coefficients();
    let w = mdp.width;
    let kernel = |row: usize, rows: [&[f64]; 3], out: &mut [f64]| {
        let base = row * w;
        out.fill(0.0);
        for_each_free_cell(rows, &mdp.mask[base..base + w], |c, n| {
            out[c] = k.q_action(reward[base + c], n, actions[base + c]);
        });
    };
    let schedule = Schedule::jacobi(epsilon, max_iterations, Threads::Auto.parallel(cells));
    let (values, _, iterations, converged) = iterate(mdp, vec![0.0; cells], Vec::new(), schedule, &kernel);
    Ok(PolicyValues {
        values,
        iterations,
        converged,
    })
}

/// log Σ exp q, computed as m + log Σ exp(q − m) with m = max q (no overflow, no underflow of
/// the largest term).
#[inline(always)]
fn log_sum_exp(q: [f64; 4]) -> f64 {
    let m = q.iter().copied().fold(f64::NEG_INFINITY, fmax);
    m + q.iter().map(|&x| (x - m).exp()).sum::<f64>().ln()
}

/// Soft (maximum-entropy) value iteration: the values and stochastic policy of the
/// maximum-entropy model of behaviour (Ziebart et al. 2008), discounted.
///
/// Synchronous sweeps of the soft Bellman operator, with the Q of [`ValueIteration::solve`]:
///
/// ```text
/// Q_k(s, a)  = R(s) + gamma · Σ_s' P(s' | s, a) · V_k(s')
/// V_{k+1}(s) = log Σ_a exp Q_k(s, a)            (computed as m + log Σ exp(Q − m), m = max Q)
/// π(a | s)   = exp(Q(s, a) − V(s))
/// ```
///
/// from V_0 = 0, until ||V_{k+1} − V_k||_∞ < epsilon · (1 − gamma) / (2 · gamma) (the soft
/// operator is a gamma-contraction too, so ||V_{k+1} − V_soft||_∞ < epsilon / 2). π is then
/// computed from Q of the returned values (one more backup) as
/// exp(Q(s, a) − m) / Σ_b exp(Q(s, b) − m), m = max_b Q(s, b), which is exp(Q − log Σ exp Q)
/// without its cancellation error: each row sums to 1 within a few ulps even when the values
/// are large.
///
/// # Returns
/// [`SoftSolution`]: soft values (0 at blocked cells), action probabilities (all 0 at blocked
/// cells), sweeps, whether the test was met.
///
/// # Complexity
/// O(cells) per sweep (4 exponentials and a logarithm per free cell); memory O(cells).
/// Sweeps run in parallel as under [`Threads::Auto`].
///
/// # Errors
/// [`SolveError`] for a reward of the wrong length, non-finite or overflowing, or an invalid
/// epsilon (the warm-start variants do not occur).
///
/// # Example
/// ```
/// use sarex_core::mdp::{soft_value_iteration, GridMdp};
/// // One free cell: all four actions stay, V = log 4 + gamma · V, so V = log 4 / (1 − gamma).
/// let mdp = GridMdp::new(1, 1, vec![false], 0.5, 0.3).unwrap();
/// let soft = soft_value_iteration(&mdp, &[0.0], 1e-12, 1000).unwrap();
/// assert!((soft.values[0] - 2.0 * 4f64.ln()).abs() < 1e-12);
/// assert_eq!(soft.action_probs[0], [0.25; 4]);
/// ```
///
/// # References
/// B. D. Ziebart, A. Maas, J. A. Bagnell and A. K. Dey, "Maximum Entropy Inverse
/// Reinforcement Learning", AAAI 2008.
pub fn soft_value_iteration(
    mdp: &GridMdp,
    reward: &[f64],
    epsilon: f64,
    max_iterations: usize,
) -> Result<SoftSolution, SolveError> {
    let cells = mdp.num_cells();
    check_reward(mdp, reward)?;
    if !(epsilon.is_finite() && epsilon > 0.0) {
        return Err(SolveError::InvalidEpsilon { epsilon });
    }
    let parallel = Threads::Auto.parallel(cells);
    let (w, h) = (mdp.width, mdp.height);
    let k = mdp.coefficients();
    let kernel = |row: usize, rows: [&[f64]; 3], out: &mut [f64]| {
        let base = row * w;
        out.fill(0.0);
        for_each_free_cell(rows, &mdp.mask[base..base + w], |c, n| {
            out[c] = log_sum_exp(k.q(reward[base + c], n));
        });
    };
    let (values, _, iterations, converged) = iterate(
        mdp,
        vec![0.0; cells],
        Vec::new(),
        Schedule::jacobi(epsilon, max_iterations, parallel),
        &kernel,
    );
    let mut action_probs = vec![[0.0; NUM_ACTIONS]; cells];
    let row_probs = |row: usize, out: &mut [[f64; NUM_ACTIONS]]| {
        let base = row * w;
        let rows = row_neighbourhood(&values, w, h, row);
        for_each_free_cell(rows, &mdp.mask[base..base + w], |c, n| {
            let q = k.q(reward[base + c], n);
            let m = q.iter().copied().fold(f64::NEG_INFINITY, fmax);
            let e = q.map(|x| (x - m).exp());
            let z: f64 = e.iter().sum();
            out[c] = e.map(|x| x / z);
        });
    };
    for_each_row(&mut action_probs, w, h, parallel, &row_probs);
    Ok(SoftSolution {
        values,
        action_probs,
        iterations,
        converged,
    })
}

/// Exact discounted state-visitation counts of a policy, by propagating the state
/// distribution forward (no Monte Carlo).
///
/// ```text
/// d_0 = start
/// d_{t+1}(s') = Σ_s Σ_a π(a | s) · d_t(s) · P(s' | s, a)
/// D(s) = Σ_{t=0}^{horizon−1} gamma^t · d_t(s)
/// ```
///
/// Push-style stencil: each free cell sends its mass along the four moves with
/// P(move up) = (1 − p) π(F) + (p/2)(π(L) + π(R)), P(move down) = (1 − p) π(B) + (p/2)(π(L) +
/// π(R)), P(move left) = (1 − p) π(L) + (p/2)(π(F) + π(B)), P(move right) = (1 − p) π(R) +
/// (p/2)(π(F) + π(B)); the mass of an invalid move stays in the cell. Mass is conserved:
/// Σ_s D(s) = Σ_s start(s) · Σ_{t<horizon} gamma^t. Feature expectations follow as
/// mu = Σ_s D(s) · phi(s) (Abbeel & Ng 2004); D is the expected state-visitation frequency of
/// maximum-entropy IRL (Ziebart et al. 2008).
///
/// # Arguments
/// * `mdp`: the grid MDP (its gamma discounts the counts).
/// * `policy`: deterministic or stochastic, one entry per cell (blocked entries ignored).
/// * `start`: non-negative mass per cell, e.g. a distribution over start states (any total;
///   D is linear in it); 0 at blocked cells.
/// * `horizon`: number of time steps t = 0 … horizon − 1 counted (0 gives all zeros).
///
/// # Complexity
/// O(horizon · cells) time, O(cells) memory; single-threaded.
///
/// # Errors
/// [`VisitationError`] on a length mismatch, a negative or non-finite start mass, start mass
/// on a blocked cell, an invalid action or an action distribution that is not one.
///
/// # Example
/// ```
/// use sarex_core::mdp::{discounted_visitation, GridMdp, PolicyRef};
/// // 1 × 3 corridor, always "right", no slip, gamma = 0.5, start at the left end:
/// // t = 0 at cell 0, t = 1 at cell 1, t ≥ 2 at cell 2.
/// let mdp = GridMdp::new(3, 1, vec![false; 3], 0.5, 0.0).unwrap();
/// let d = discounted_visitation(&mdp, PolicyRef::Deterministic(&[3, 3, 3]), &[1.0, 0.0, 0.0], 4)
///     .unwrap();
/// assert_eq!(d, vec![1.0, 0.5, 0.25 + 0.125]);
/// ```
pub fn discounted_visitation(
    mdp: &GridMdp,
    policy: PolicyRef<'_>,
    start: &[f64],
    horizon: usize,
) -> Result<Vec<f64>, VisitationError> {
    let cells = mdp.num_cells();
    if start.len() != cells {
        return Err(VisitationError::StartLengthMismatch {
            expected: cells,
            actual: start.len(),
        });
    }
    for (cell, (&x, &b)) in start.iter().zip(&mdp.blocked).enumerate() {
        if !(x.is_finite() && x >= 0.0) {
            return Err(VisitationError::InvalidStartMass { cell, value: x });
        }
        if b && x != 0.0 {
            return Err(VisitationError::StartOnBlockedCell { cell, value: x });
        }
    }
    // P(move in direction d | s) for every free cell.
    let (a, b) = (1.0 - mdp.slip, mdp.slip / 2.0);
    let move_probs = |pi: [f64; 4]| -> [f64; 4] {
        [
            a * pi[0] + b * (pi[2] + pi[3]),
            a * pi[1] + b * (pi[2] + pi[3]),
            a * pi[2] + b * (pi[0] + pi[1]),
            a * pi[3] + b * (pi[0] + pi[1]),
        ]
    };
    let mut moves = vec![[0.0; 4]; cells];
    match policy {
        PolicyRef::Deterministic(p) => {
            if p.len() != cells {
                return Err(VisitationError::PolicyLengthMismatch {
                    expected: cells,
                    actual: p.len(),
                });
            }
            for (cell, &act) in p.iter().enumerate() {
                if mdp.blocked[cell] {
                    continue;
                }
                if !(0..NUM_ACTIONS as i8).contains(&act) {
                    return Err(VisitationError::InvalidAction { cell, action: act });
                }
                let mut pi = [0.0; 4];
                pi[act as usize] = 1.0;
                moves[cell] = move_probs(pi);
            }
        }
        PolicyRef::Stochastic(p) => {
            if p.len() != cells {
                return Err(VisitationError::PolicyLengthMismatch {
                    expected: cells,
                    actual: p.len(),
                });
            }
            for (cell, &pi) in p.iter().enumerate() {
                if mdp.blocked[cell] {
                    continue;
                }
                let valid = pi.iter().all(|x| x.is_finite() && *x >= 0.0)
                    && (pi.iter().sum::<f64>() - 1.0).abs() <= 1e-9;
                if !valid {
                    return Err(VisitationError::InvalidActionProbabilities { cell, probs: pi });
                }
                moves[cell] = move_probs(pi);
            }
        }
    }
    let mut total = vec![0.0; cells];
    if horizon == 0 {
        return Ok(total);
    }
    let w = mdp.width;
    let mut d = start.to_vec();
    let mut next = vec![0.0; cells];
    let mut discount = 1.0;
    for t in 0..horizon {
        for (acc, &x) in total.iter_mut().zip(&d) {
            *acc += discount * x;
        }
        if t + 1 == horizon {
            break;
        }
        next.fill(0.0);
        for s in 0..cells {
            let mass = d[s];
            if mass == 0.0 {
                continue;
            }
            let m = mdp.mask[s];
            let p = moves[s];
            let mut stay = 0.0;
            let targets = [s.wrapping_sub(w), s + w, s.wrapping_sub(1), s + 1];
            for dir in 0..NUM_ACTIONS {
                let flow = mass * p[dir];
                if m & (1 << dir) != 0 {
                    next[targets[dir]] += flow;
                } else {
                    stay += flow;
                }
            }
            next[s] += stay;
        }
        std::mem::swap(&mut d, &mut next);
        discount *= mdp.gamma;
    }
    Ok(total)
}

#[cfg(test)]
// The references index arrays the way the formulas are written.
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::time::Duration;

    /// A dense model written from the grid geometry alone (not from `GridMdp`'s mask):
    /// `p[s][a]` = list of (s', P(s' | s, a)) over all cells, free states only.
    struct Dense {
        n: usize,
        free: Vec<bool>,
        p: Vec<[Vec<f64>; 4]>,
        gamma: f64,
    }

    impl Dense {
        fn new(w: usize, h: usize, blocked: &[bool], gamma: f64, slip: f64) -> Dense {
            let n = w * h;
            let target = |s: usize, dr: i64, dc: i64| -> usize {
                let (r, c) = ((s / w) as i64 + dr, (s % w) as i64 + dc);
                if r < 0 || c < 0 || r >= h as i64 || c >= w as i64 {
                    return s;
                }
                let t = r as usize * w + c as usize;
                if blocked[t] { s } else { t }
            };
            let dirs = [(-1, 0), (1, 0), (0, -1), (0, 1)];
            let sides = [[2, 3], [2, 3], [0, 1], [0, 1]];
            let mut p = Vec::with_capacity(n);
            for s in 0..n {
                let mut row: [Vec<f64>; 4] = std::array::from_fn(|_| vec![0.0; n]);
                if !blocked[s] {
                    for a in 0..4 {
                        let (dr, dc) = dirs[a];
                        row[a][target(s, dr, dc)] += 1.0 - slip;
                        for side in sides[a] {
                            let (dr, dc) = dirs[side];
                            row[a][target(s, dr, dc)] += slip / 2.0;
                        }
                    }
                }
                p.push(row);
            }
            Dense {
                n,
                free: blocked.iter().map(|b| !b).collect(),
                p,
                gamma,
            }
        }

        fn q(&self, reward: &[f64], v: &[f64], s: usize) -> [f64; 4] {
            std::array::from_fn(|a| {
                reward[s] + self.gamma * (0..self.n).map(|t| self.p[s][a][t] * v[t]).sum::<f64>()
            })
        }

        /// Textbook value iteration to (near) machine precision.
        fn value_iteration(&self, reward: &[f64]) -> Vec<f64> {
            let mut v = vec![0.0; self.n];
            loop {
                let next: Vec<f64> = (0..self.n)
                    .map(|s| {
                        if self.free[s] {
                            self.q(reward, &v, s).into_iter().fold(f64::MIN, f64::max)
                        } else {
                            0.0
                        }
                    })
                    .collect();
                let diff = (0..self.n).map(|s| (next[s] - v[s]).abs()).fold(0.0, f64::max);
                v = next;
                if diff < 1e-14 {
                    return v;
                }
            }
        }

        /// Greedy policy with ties (within `tol`) to the lowest index.
        fn greedy(&self, reward: &[f64], v: &[f64], tol: f64) -> Vec<i8> {
            (0..self.n)
                .map(|s| {
                    if !self.free[s] {
                        return -1;
                    }
                    let q = self.q(reward, v, s);
                    let m = q.iter().copied().fold(f64::MIN, f64::max);
                    q.iter().position(|&x| x >= m - tol).unwrap() as i8
                })
                .collect()
        }

        /// V^π by iterating the policy's operator to machine precision.
        fn evaluate(&self, reward: &[f64], policy: &[i8]) -> Vec<f64> {
            let mut v = vec![0.0; self.n];
            loop {
                let next: Vec<f64> = (0..self.n)
                    .map(|s| {
                        if self.free[s] {
                            self.q(reward, &v, s)[policy[s] as usize]
                        } else {
                            0.0
                        }
                    })
                    .collect();
                let diff = (0..self.n).map(|s| (next[s] - v[s]).abs()).fold(0.0, f64::max);
                v = next;
                if diff < 1e-14 {
                    return v;
                }
            }
        }
    }

    fn random_grid(rng: &mut ChaCha8Rng, w: usize, h: usize, density: f64) -> Vec<bool> {
        (0..w * h).map(|_| rng.random_bool(density)).collect()
    }

    fn random_reward(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
        (0..n).map(|_| rng.random_range(-0.01..1.0)).collect()
    }

    fn single(epsilon: f64) -> ValueIteration {
        ValueIteration {
            epsilon,
            max_iterations: 100_000,
            threads: Threads::Single,
            ..ValueIteration::default()
        }
    }

    #[test]
    fn new_validates_input() {
        let ok = |w, h, b: Vec<bool>, g, p| GridMdp::new(w, h, b, g, p);
        assert!(matches!(ok(0, 3, vec![], 0.9, 0.1), Err(MdpError::Empty { .. })));
        assert!(matches!(
            ok(2, 2, vec![false; 3], 0.9, 0.1),
            Err(MdpError::BlockedLengthMismatch {
                expected: 4,
                actual: 3
            })
        ));
        for g in [0.0, 1.0, -0.5, f64::NAN] {
            assert!(matches!(
                ok(1, 1, vec![false], g, 0.1),
                Err(MdpError::InvalidGamma { .. })
            ));
        }
        for p in [-0.1, 1.1, f64::NAN] {
            assert!(matches!(
                ok(1, 1, vec![false], 0.9, p),
                Err(MdpError::InvalidSlip { .. })
            ));
        }
        assert!(matches!(
            ok(usize::MAX, 2, vec![], 0.9, 0.1),
            Err(MdpError::SizeOverflow { .. })
        ));
        let mdp = ok(3, 2, vec![false, true, false, false, false, false], 0.9, 0.1).unwrap();
        assert_eq!((mdp.width(), mdp.height(), mdp.num_cells()), (3, 2, 6));
        assert_eq!(mdp.num_free(), 5);
        assert_eq!((mdp.gamma(), mdp.slip()), (0.9, 0.1));
        assert!(mdp.is_blocked(1) && mdp.is_blocked(6) && !mdp.is_blocked(0));
    }

    #[test]
    fn moves_match_grid_geometry() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (w, h) = (7, 5);
        let blocked = random_grid(&mut rng, w, h, 0.3);
        let mdp = GridMdp::new(w, h, blocked.clone(), 0.9, 0.3).unwrap();
        let dense = Dense::new(w, h, &blocked, 0.9, 0.3);
        for s in 0..w * h {
            for a in Action::ALL {
                let mut p = vec![0.0; w * h];
                for (t, q) in mdp.transitions(s, a) {
                    p[t] += q;
                }
                if !blocked[s] {
                    for t in 0..w * h {
                        assert!((p[t] - dense.p[s][a.index()][t]).abs() < 1e-15);
                    }
                }
                let (dr, dc) = a.offset();
                let (r, c) = ((s / w) as isize + dr, (s % w) as isize + dc);
                let inside = r >= 0 && c >= 0 && (r as usize) < h && (c as usize) < w;
                let expect = if !blocked[s] && inside && !blocked[r as usize * w + c as usize] {
                    r as usize * w + c as usize
                } else {
                    s
                };
                assert_eq!(mdp.successor(s, a), expect);
            }
        }
        assert_eq!(mdp.successor(99, Action::Left), 99);
    }

    #[test]
    fn sample_step_frequencies_follow_transitions() {
        let mdp = GridMdp::new(3, 3, vec![false; 9], 0.9, 0.4).unwrap();
        let (s, a) = (4, Action::Forward);
        let mut counts = [0usize; 9];
        let n = 10_000;
        for i in 0..n {
            counts[mdp.sample_step(s, a, (i as f64 + 0.5) / n as f64)] += 1;
        }
        assert_eq!((counts[1], counts[3], counts[5]), (6000, 2000, 2000));
        assert_eq!(mdp.sample_step(s, a, 1.0), 5);
        assert_eq!(mdp.sample_step(s, a, f64::NAN), 1);
        let no_slip = GridMdp::new(3, 3, vec![false; 9], 0.9, 0.0).unwrap();
        assert_eq!(no_slip.sample_step(s, a, 1.0), 1);
        assert_eq!(no_slip.sample_step(s, a, 0.999), 1);
    }

    #[test]
    fn value_iteration_matches_dense_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        for (trial, &(w, h, slip, gamma)) in [
            (6, 5, 0.0, 0.9),
            (5, 6, 0.2, 0.95),
            (8, 3, 0.5, 0.8),
            (1, 7, 0.3, 0.9),
            (7, 1, 1.0, 0.7),
        ]
        .iter()
        .enumerate()
        {
            let blocked = random_grid(&mut rng, w, h, 0.25);
            let reward = random_reward(&mut rng, w * h);
            let mdp = GridMdp::new(w, h, blocked.clone(), gamma, slip).unwrap();
            let dense = Dense::new(w, h, &blocked, gamma, slip);
            let exact = dense.value_iteration(&reward);
            let sol = single(1e-10).solve(&mdp, &reward, None).unwrap();
            assert!(sol.converged);
            for s in 0..w * h {
                assert!(
                    (sol.values[s] - exact[s]).abs() < 1e-9,
                    "trial {trial} cell {s}: {} vs {}",
                    sol.values[s],
                    exact[s]
                );
            }
            assert_eq!(sol.policy, dense.greedy(&reward, &exact, 1e-9), "trial {trial}");
            assert_eq!(sol.backups, 4 * mdp.num_free() as u64 * sol.iterations as u64);
        }
    }

    #[test]
    fn one_sweep_equals_max_of_q_values_bit_for_bit() {
        // The sweep's max((1 − p)·max(U, D) + …, …) form against the four Q values.
        let mut rng = ChaCha8Rng::seed_from_u64(77);
        for slip in [0.0, 0.15, 0.5, 1.0] {
            let (w, h) = (23, 17);
            let blocked = random_grid(&mut rng, w, h, 0.3);
            let reward = random_reward(&mut rng, w * h);
            let values: Vec<f64> = (0..w * h)
                .map(|s| {
                    if blocked[s] {
                        0.0
                    } else {
                        rng.random_range(-5.0..5.0)
                    }
                })
                .collect();
            let mdp = GridMdp::new(w, h, blocked, 0.93, slip).unwrap();
            let vi = ValueIteration {
                epsilon: 1e-12,
                max_iterations: 1,
                threads: Threads::Single,
                ..ValueIteration::default()
            };
            let one = vi.solve(&mdp, &reward, Some(&values)).unwrap();
            assert_eq!(one.iterations, 1);
            for s in 0..w * h {
                match q_values(&mdp, &reward, &values, s) {
                    Some(q) => {
                        let best = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                        assert_eq!(one.values[s].to_bits(), best.to_bits(), "slip {slip} s {s}");
                    }
                    None => assert_eq!(one.values[s], 0.0),
                }
            }
        }
    }

    #[test]
    fn symmetric_ties_go_to_lowest_action() {
        // 3 × 3 open grid, reward at the centre: from each corner two moves tie exactly.
        let mut reward = vec![0.0; 9];
        reward[4] = 1.0;
        for slip in [0.0, 0.2] {
            let mdp = GridMdp::new(3, 3, vec![false; 9], 0.9, slip).unwrap();
            let sol = single(1e-10).solve(&mdp, &reward, None).unwrap();
            let q = q_values(&mdp, &reward, &sol.values, 0).unwrap();
            assert_eq!(
                q[1], q[3],
                "backward and right tie exactly at the top-left corner"
            );
            // top-left: backward(1) = right(3) → 1; top-right: backward(1) = left(2) → 1;
            // bottom-left: forward(0) = right(3) → 0; bottom-right: forward(0) = left(2) → 0.
            assert_eq!(
                [sol.policy[0], sol.policy[2], sol.policy[6], sol.policy[8]],
                [1, 1, 0, 0]
            );
            // Edge centres head straight in; the centre's four moves all leave it (slip 0)
            // or are symmetric: forward wins the tie.
            assert_eq!(
                [sol.policy[1], sol.policy[3], sol.policy[5], sol.policy[7]],
                [1, 3, 2, 0]
            );
            assert_eq!(sol.policy[4], 0);
        }
    }

    #[test]
    fn corridor_closed_form() {
        let n = 20;
        let gamma: f64 = 0.9;
        let mdp = GridMdp::new(n, 1, vec![false; n], gamma, 0.0).unwrap();
        let mut reward = vec![0.0; n];
        reward[n - 1] = 1.0;
        let sol = single(1e-11).solve(&mdp, &reward, None).unwrap();
        for s in 0..n {
            let k = (n - 1 - s) as i32;
            let exact = gamma.powi(k) / (1.0 - gamma);
            assert!((sol.values[s] - exact).abs() < 1e-10, "cell {s}");
        }
        let mut expect = vec![3i8; n];
        expect[n - 1] = 0;
        assert_eq!(sol.policy, expect);
    }

    #[test]
    fn stopping_rule_gives_epsilon_optimal_policy() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (w, h, gamma, slip) = (9, 7, 0.95, 0.2);
        for epsilon in [1.0, 0.1, 0.01] {
            let blocked = random_grid(&mut rng, w, h, 0.2);
            let reward = random_reward(&mut rng, w * h);
            let mdp = GridMdp::new(w, h, blocked.clone(), gamma, slip).unwrap();
            let dense = Dense::new(w, h, &blocked, gamma, slip);
            let optimal = dense.value_iteration(&reward);
            let sol = single(epsilon).solve(&mdp, &reward, None).unwrap();
            assert!(sol.converged);
            let achieved = dense.evaluate(&reward, &sol.policy);
            let loss = (0..w * h).map(|s| optimal[s] - achieved[s]).fold(0.0, f64::max);
            assert!(loss < epsilon, "epsilon {epsilon}: loss {loss}");
            let value_error = (0..w * h)
                .map(|s| (optimal[s] - sol.values[s]).abs())
                .fold(0.0, f64::max);
            assert!(value_error < epsilon / 2.0, "epsilon {epsilon}: {value_error}");
        }
    }

    /// The sweeps' AVX2 copies ([`crate::simd::wide`]) against the baseline instructions: the
    /// same values bit for bit, the same policy, sweeps and backups, cold and warm.
    #[test]
    fn the_avx2_copies_give_the_same_values_policy_and_sweeps_as_the_baseline_instructions() {
        // (on a CPU without AVX2 both runs take the baseline path and the test shows nothing)
        let mut rng = ChaCha8Rng::seed_from_u64(43);
        // 130 rows: the in-place sweeps go in bands; 150 × 130 cells: two threads may split them
        let (w, h) = (150, 130);
        let blocked = random_grid(&mut rng, w, h, 0.15);
        let mdp = GridMdp::new(w, h, blocked, 0.95, 0.1).unwrap();
        let reward = random_reward(&mut rng, w * h);
        let mut changed = reward.clone();
        (0..40).for_each(|i| changed[(i * 977) % (w * h)] += 0.7);
        for stopping in [Stopping::Sup, Stopping::Span] {
            for order in [Order::Jacobi, Order::Changed] {
                for threads in [Threads::Single, Threads::Rayon] {
                    let vi = ValueIteration {
                        stopping,
                        order,
                        threads,
                        ..ValueIteration::default()
                    };
                    let run = |wide: bool| {
                        crate::simd::set_wide(wide);
                        let cold = vi.solve(&mdp, &reward, None).unwrap();
                        let warm = vi.solve(&mdp, &changed, Some(&cold.values)).unwrap();
                        crate::simd::set_wide(true);
                        (cold, warm)
                    };
                    let (wide, baseline) = (run(true), run(false));
                    let what = format!("{stopping:?}, {order:?}, {threads:?}");
                    for (a, b) in [(&wide.0, &baseline.0), (&wide.1, &baseline.1)] {
                        assert!(a.converged && b.converged, "{what}");
                        assert_eq!((a.iterations, a.backups), (b.iterations, b.backups), "{what}");
                        assert_eq!(a.policy, b.policy, "{what}");
                        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        assert_eq!(bits(&a.values), bits(&b.values), "{what}");
                    }
                }
            }
        }
    }

    /// Every stopping test and order, from cold and from warm starts that are off by a
    /// constant, by a local change of the reward or by a change everywhere: the greedy policy
    /// is epsilon-optimal and the values within epsilon / 2 of V*, against the dense model.
    #[test]
    fn every_stopping_test_and_order_gives_epsilon_optimal_policy_and_values() {
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        let (w, h, gamma, slip) = (11, 8, 0.95, 0.1);
        let mut tried = 0;
        for case in 0..12 {
            let epsilon = [0.5, 0.05, 0.01][case % 3];
            let blocked = random_grid(&mut rng, w, h, 0.15);
            let mdp = GridMdp::new(w, h, blocked.clone(), gamma, slip).unwrap();
            let dense = Dense::new(w, h, &blocked, gamma, slip);
            let before = random_reward(&mut rng, w * h);
            let mut after = before.clone();
            match case % 4 {
                0 => {}
                1 => after.iter_mut().for_each(|r| *r += 0.3),
                2 => (0..6).for_each(|i| after[(i * 7) % (w * h)] -= 0.8),
                _ => after.iter_mut().for_each(|r| *r *= 0.9),
            }
            let optimal = dense.value_iteration(&after);
            let previous = dense.value_iteration(&before);
            for stopping in [Stopping::Sup, Stopping::Span] {
                for order in [Order::Jacobi, Order::Changed] {
                    for warm in [None, Some(previous.as_slice())] {
                        let vi = ValueIteration {
                            stopping,
                            order,
                            ..single(epsilon)
                        };
                        let sol = vi.solve(&mdp, &after, warm).unwrap();
                        let what = format!("case {case}, {stopping:?}, {order:?}, warm {}", warm.is_some());
                        assert!(sol.converged, "{what}");
                        let achieved = dense.evaluate(&after, &sol.policy);
                        let loss = (0..w * h).map(|s| optimal[s] - achieved[s]).fold(0.0, f64::max);
                        assert!(loss < epsilon, "{what}: policy loss {loss}");
                        let error = (0..w * h)
                            .map(|s| (optimal[s] - sol.values[s]).abs())
                            .fold(0.0, f64::max);
                        assert!(error < epsilon / 2.0, "{what}: value error {error}");
                        assert!(
                            sol.values.iter().zip(&blocked).all(|(&v, &b)| !b || v == 0.0),
                            "{what}"
                        );
                        tried += 1;
                    }
                }
            }
        }
        assert_eq!(tried, 12 * 8);
    }

    /// [`Order::Changed`] with its in-place sweeps in bands of `band_rows` rows.
    fn solve_in_bands(
        vi: &ValueIteration,
        mdp: &GridMdp,
        reward: &[f64],
        warm: Option<&[f64]>,
        band_rows: usize,
    ) -> (Vec<f64>, bool) {
        let start = warm.map_or_else(|| vec![0.0; mdp.num_cells()], <[f64]>::to_vec);
        let schedule = vi.schedule(false, None);
        let (values, _, _, converged, _) =
            iterate_changed(mdp, start, Vec::new(), schedule, reward, band_rows);
        (values, converged)
    }

    /// In-place sweeps in bands of any height (one row to the whole grid) give what the solver
    /// guarantees, against the dense reference, cold and warm; and where the bands start.
    #[test]
    fn in_place_sweeps_in_bands_give_epsilon_optimal_policy_and_values() {
        let mut rng = ChaCha8Rng::seed_from_u64(43);
        let (w, h, gamma, slip) = (9, 13, 0.95, 0.1);
        for case in 0..6 {
            let epsilon = [0.05, 0.01][case % 2];
            let blocked = random_grid(&mut rng, w, h, 0.15);
            let mdp = GridMdp::new(w, h, blocked.clone(), gamma, slip).unwrap();
            let dense = Dense::new(w, h, &blocked, gamma, slip);
            let before = random_reward(&mut rng, w * h);
            let mut after = before.clone();
            (0..5).for_each(|i| after[(i * 11) % (w * h)] -= 0.8);
            let optimal = dense.value_iteration(&after);
            let previous = dense.value_iteration(&before);
            for stopping in [Stopping::Sup, Stopping::Span] {
                let vi = ValueIteration {
                    stopping,
                    order: Order::Changed,
                    ..single(epsilon)
                };
                for band_rows in [1, 2, 4, 5, 13] {
                    for warm in [None, Some(previous.as_slice())] {
                        let what = format!(
                            "case {case}, {stopping:?}, bands of {band_rows}, warm {}",
                            warm.is_some()
                        );
                        let (values, converged) = solve_in_bands(&vi, &mdp, &after, warm, band_rows);
                        assert!(converged, "{what}");
                        let policy = greedy_policy(&mdp, &after, &values).unwrap();
                        let achieved = dense.evaluate(&after, &policy);
                        let loss = (0..w * h).map(|s| optimal[s] - achieved[s]).fold(0.0, f64::max);
                        assert!(loss < epsilon, "{what}: policy loss {loss}");
                        let error = (0..w * h)
                            .map(|s| (optimal[s] - values[s]).abs())
                            .fold(0.0, f64::max);
                        assert!(error < epsilon / 2.0, "{what}: value error {error}");
                    }
                }
            }
        }
        // one band is the solver's own order on a grid of fewer than 128 rows
        assert_eq!(in_place_band_rows(127), 127);
        assert_eq!(in_place_band_rows(128), 32);
        assert_eq!(in_place_band_rows(300), 34); // 9 bands, the last of 28 rows
        assert_eq!(in_place_band_rows(512), 32);
        assert_eq!(in_place_band_rows(1), 1);
    }

    #[test]
    fn the_span_test_stops_at_once_on_a_constant_offset_and_never_later_than_the_sup_test() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let (w, h) = (30, 20);
        let blocked = random_grid(&mut rng, w, h, 0.2);
        let reward = random_reward(&mut rng, w * h);
        let mdp = GridMdp::new(w, h, blocked, 0.95, 0.1).unwrap();
        let sup = single(1e-3);
        let span = ValueIteration {
            stopping: Stopping::Span,
            ..sup
        };
        let exact = single(1e-9).solve(&mdp, &reward, None).unwrap();
        // V* + 5: every cell's change is the same −5 (1 − gamma), so the span is 0.
        let offset: Vec<f64> = exact.values.iter().map(|v| v + 5.0).collect();
        let by_span = span.solve(&mdp, &reward, Some(&offset)).unwrap();
        assert_eq!(by_span.iterations, 1);
        let error = by_span
            .values
            .iter()
            .zip(&exact.values)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(error < 1e-6, "moved back onto V*: {error}");
        assert!(sup.solve(&mdp, &reward, Some(&offset)).unwrap().iterations > 50);
        for start in [None, Some(offset.as_slice())] {
            let (a, b) = (
                span.solve(&mdp, &reward, start).unwrap(),
                sup.solve(&mdp, &reward, start).unwrap(),
            );
            assert!(
                a.iterations <= b.iterations,
                "{} > {}",
                a.iterations,
                b.iterations
            );
        }
    }

    #[test]
    fn changed_cells_after_a_local_change_sweep_a_fraction_of_the_grid() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let (w, h) = (96, 96);
        let blocked = random_grid(&mut rng, w, h, 0.1);
        let mdp = GridMdp::new(w, h, blocked, 0.95, 0.1).unwrap();
        let before = random_reward(&mut rng, w * h);
        let jacobi = single(1e-2);
        let changed = ValueIteration {
            order: Order::Changed,
            ..jacobi
        };
        let previous = jacobi.solve(&mdp, &before, None).unwrap();
        // a look: 40 cells in one corner lose most of their reward
        let mut after = before.clone();
        for r in 10..15 {
            for c in 20..28 {
                after[r * w + c] *= 0.1;
            }
        }
        let by_jacobi = jacobi.solve(&mdp, &after, Some(&previous.values)).unwrap();
        let by_changed = changed.solve(&mdp, &after, Some(&previous.values)).unwrap();
        assert!(by_jacobi.converged && by_changed.converged);
        let whole = (NUM_ACTIONS * mdp.num_free()) as u64;
        assert!(
            by_changed.backups * 2 < by_jacobi.backups,
            "changed cells {} backups against Jacobi's {} ({} a sweep)",
            by_changed.backups,
            by_jacobi.backups,
            whole
        );
        // A sweep's backups are counted as done: at least one whole sweep (the test).
        assert!(by_changed.backups >= whole);
    }

    #[test]
    fn warm_start_from_solution_stops_at_once() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (w, h) = (40, 30);
        let blocked = random_grid(&mut rng, w, h, 0.2);
        let reward = random_reward(&mut rng, w * h);
        let mdp = GridMdp::new(w, h, blocked, 0.95, 0.1).unwrap();
        let vi = single(1e-3);
        let cold = vi.solve(&mdp, &reward, None).unwrap();
        let warm = vi.solve(&mdp, &reward, Some(&cold.values)).unwrap();
        assert!(warm.converged && warm.iterations <= 2, "{}", warm.iterations);
        assert!(cold.iterations > 10);
        assert_eq!(warm.policy, cold.policy);
    }

    /// Whether two value arrays are the same bit for bit.
    fn same_bits(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    #[test]
    fn parallel_and_single_are_bitwise_identical() {
        let mut rng = ChaCha8Rng::seed_from_u64(300);
        // (300 rows: Order::Changed's in-place sweeps in nine bands, on three threads)
        let (w, h) = (300, 300);
        let blocked = random_grid(&mut rng, w, h, 0.2);
        let reward = random_reward(&mut rng, w * h);
        let mdp = GridMdp::new(w, h, blocked, 0.95, 0.2).unwrap();
        // (a warm start after a change of the reward at a few cells, as a decision's)
        let mut changed = reward.clone();
        for cell in (0..w * h).step_by(997) {
            changed[cell] += 0.5;
        }
        let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
        for order in [Order::Jacobi, Order::Changed] {
            for stopping in [Stopping::Sup, Stopping::Span] {
                let base = ValueIteration {
                    epsilon: 1e-2,
                    max_iterations: 10_000,
                    threads: Threads::Single,
                    stopping,
                    order,
                };
                let par = ValueIteration {
                    threads: Threads::Rayon,
                    ..base
                };
                let one = base.solve(&mdp, &reward, None).unwrap();
                let many = pool.install(|| par.solve(&mdp, &reward, None).unwrap());
                let one_warm = base.solve(&mdp, &changed, Some(&one.values)).unwrap();
                let many_warm = pool.install(|| par.solve(&mdp, &changed, Some(&many.values)).unwrap());
                for (a, b) in [(&one, &many), (&one_warm, &many_warm)] {
                    assert_eq!(a.iterations, b.iterations, "{order:?} {stopping:?}");
                    assert!(same_bits(&a.values, &b.values), "{order:?} {stopping:?}");
                    assert_eq!(a.policy, b.policy, "{order:?} {stopping:?}");
                }
            }
        }
    }

    #[test]
    fn the_coarse_start_of_a_uniform_reward_is_its_exact_value() {
        // V* = r / (1 − gamma) everywhere; 37 × 23 leaves partial blocks at two edges (their
        // coarse cells blocked: under half free), which start from the same value.
        let (w, h, r, gamma) = (37, 23, 0.7, 0.9);
        let mdp = GridMdp::new(w, h, vec![false; w * h], gamma, 0.1).unwrap();
        let vi = ValueIteration {
            epsilon: 1e-9,
            ..ValueIteration::default()
        };
        let start = coarse_start(&mdp, &vec![r; w * h], &vi).unwrap();
        for (s, v) in start.iter().enumerate() {
            assert!((v - r / (1.0 - gamma)).abs() < 1e-8, "cell {s}: {v}");
        }
    }

    #[test]
    fn a_solve_from_the_coarse_start_is_as_good_and_needs_fewer_backups() {
        let mut rng = ChaCha8Rng::seed_from_u64(302);
        let (w, h) = (160, 120);
        let blocked = random_grid(&mut rng, w, h, 0.1);
        // (a smooth reward, as the basis maps are, and a little noise)
        let reward: Vec<f64> = (0..w * h)
            .map(|s| {
                let (r, c) = ((s / w) as f64, (s % w) as f64);
                (-((r - 90.0).powi(2) + (c - 30.0).powi(2)) / 800.0).exp() + 0.05 * rng.random::<f64>()
            })
            .collect();
        let mdp = GridMdp::new(w, h, blocked, 0.95, 0.1).unwrap();
        for order in [Order::Jacobi, Order::Changed] {
            let vi = ValueIteration {
                epsilon: 1e-3,
                order,
                ..ValueIteration::default()
            };
            let cold = vi.solve_values(&mdp, &reward, None).unwrap();
            let start = coarse_start(&mdp, &reward, &vi).unwrap();
            let warm = vi.solve_values(&mdp, &reward, Some(&start)).unwrap();
            assert!(cold.converged && warm.converged);
            // (both within epsilon / 2 of V*)
            for (a, b) in cold.values.iter().zip(&warm.values) {
                assert!((a - b).abs() <= vi.epsilon, "{order:?}: {a} against {b}");
            }
            assert!(
                warm.backups < cold.backups,
                "{order:?}: {} backups from the coarse start, {} from 0",
                warm.backups,
                cold.backups
            );
        }
    }

    #[test]
    fn solving_in_reused_buffers_gives_the_fresh_solves_bits() {
        // Buffers with another grid's length and leftover values, a warm start with values
        // at blocked cells: the solve must not read any of it.
        let mut rng = ChaCha8Rng::seed_from_u64(301);
        let (w, h) = (40, 30);
        let blocked = random_grid(&mut rng, w, h, 0.2);
        let mdp = GridMdp::new(w, h, blocked, 0.95, 0.1).unwrap();
        for order in [Order::Jacobi, Order::Changed] {
            let vi = ValueIteration {
                epsilon: 1e-3,
                stopping: Stopping::Span,
                order,
                ..ValueIteration::default()
            };
            let mut spare: Vec<f64> = (0..3 * w * h).map(|i| i as f64 * 1e3).collect();
            let mut kept: Option<Vec<f64>> = None;
            let mut fresh_warm: Option<Vec<f64>> = None;
            for step in 0..4 {
                let reward = random_reward(&mut rng, w * h);
                let fresh = vi.solve_values(&mdp, &reward, fresh_warm.as_deref()).unwrap();
                let start = kept.take().map(|mut v| {
                    for (x, &b) in v.iter_mut().zip(mdp.blocked()) {
                        if b {
                            *x = 1e6; // (ignored: blocked)
                        }
                    }
                    v
                });
                let (reused, back) = vi.solve_values_reusing(&mdp, &reward, start, spare).unwrap();
                assert_eq!(reused.iterations, fresh.iterations, "{order:?}, step {step}");
                assert!(same_bits(&reused.values, &fresh.values), "{order:?}, step {step}");
                spare = back;
                kept = Some(reused.values);
                fresh_warm = Some(fresh.values);
            }
        }
        let vi = ValueIteration::default();
        let short = vi.solve_values_reusing(&mdp, &vec![0.0; w * h], Some(vec![0.0; 5]), Vec::new());
        assert_eq!(
            short.err(),
            Some(SolveError::WarmStartLengthMismatch {
                expected: w * h,
                actual: 5
            })
        );
    }

    /// A solve whose deadline has passed does one sweep and returns its values unsettled; a
    /// chain of such solves, each from the last one's values, is the uninterrupted Jacobi
    /// solve sweep for sweep (the same bits, the same number of sweeps), and with the changed
    /// order it ends as a solve that meets the test: an epsilon-optimal policy (against the
    /// dense reference). A deadline that does not come changes nothing.
    #[test]
    fn a_solve_cut_at_its_deadline_goes_on_from_its_values() {
        let mut rng = ChaCha8Rng::seed_from_u64(77);
        let (w, h, gamma, slip, epsilon) = (13, 9, 0.95, 0.1, 0.01);
        let blocked = random_grid(&mut rng, w, h, 0.15);
        let mdp = GridMdp::new(w, h, blocked.clone(), gamma, slip).unwrap();
        let dense = Dense::new(w, h, &blocked, gamma, slip);
        let reward = random_reward(&mut rng, w * h);
        let optimal = dense.value_iteration(&reward);
        let passed = Some(Instant::now());
        for order in [Order::Jacobi, Order::Changed] {
            let vi = ValueIteration {
                order,
                ..single(epsilon)
            };
            let whole = vi.solve_values(&mdp, &reward, None).unwrap();
            assert!(
                whole.converged && whole.iterations > 20,
                "{order:?}: {}",
                whole.iterations
            );
            let late = vi.solve_values_until(
                &mdp,
                &reward,
                None,
                Vec::new(),
                Some(Instant::now() + Duration::from_secs(3600)),
            );
            let (late, _) = late.unwrap();
            assert_eq!(late, whole, "{order:?}: a deadline that does not come");

            let (mut values, mut sweeps, mut spare) = (None, 0, Vec::new());
            let last = loop {
                let (cut, back) = vi
                    .solve_values_until(&mdp, &reward, values.take(), spare, passed)
                    .unwrap();
                assert_eq!(cut.iterations, 1, "{order:?}: one sweep after the deadline");
                sweeps += 1;
                spare = back;
                if cut.converged || sweeps > 10 * whole.iterations {
                    break cut;
                }
                values = Some(cut.values);
            };
            assert!(last.converged, "{order:?}: the chain meets the test");
            if order == Order::Jacobi {
                assert_eq!(sweeps, whole.iterations);
                assert!(same_bits(&last.values, &whole.values));
            }
            let policy = greedy_policy(&mdp, &reward, &last.values).unwrap();
            let achieved = dense.evaluate(&reward, &policy);
            let loss = (0..w * h).map(|s| optimal[s] - achieved[s]).fold(0.0, f64::max);
            assert!(loss < epsilon, "{order:?}: policy loss {loss}");
        }
    }

    #[test]
    fn megacell_grid_solves() {
        // 1024 × 1024 = 1 048 576 cells with obstacles; moderate epsilon.
        let (w, h) = (1024, 1024);
        let mut rng = ChaCha8Rng::seed_from_u64(1024);
        let blocked = random_grid(&mut rng, w, h, 0.1);
        let reward = random_reward(&mut rng, w * h);
        let mdp = GridMdp::new(w, h, blocked, 0.9, 0.1).unwrap();
        let vi = ValueIteration {
            epsilon: 0.1,
            max_iterations: 1000,
            threads: Threads::Auto,
            ..ValueIteration::default()
        };
        let sol = vi.solve(&mdp, &reward, None).unwrap();
        assert!(sol.converged && sol.iterations > 20, "{} sweeps", sol.iterations);
        assert_eq!(sol.values.len(), w * h);
        // Bellman residual |max_a Q(s, a) − V(s)| ≤ gamma · (last change) < the threshold.
        let threshold = 0.1 * (1.0 - 0.9) / (2.0 * 0.9);
        for s in (0..w * h).step_by(9_973) {
            if let Some(q) = q_values(&mdp, &reward, &sol.values, s) {
                let best = q.iter().copied().fold(f64::MIN, f64::max);
                assert!((best - sol.values[s]).abs() < threshold);
            }
        }
    }

    #[test]
    fn evaluate_policy_of_optimal_policy_gives_optimal_values() {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let (w, h) = (12, 9);
        let blocked = random_grid(&mut rng, w, h, 0.2);
        let reward = random_reward(&mut rng, w * h);
        let mdp = GridMdp::new(w, h, blocked.clone(), 0.9, 0.25).unwrap();
        let dense = Dense::new(w, h, &blocked, 0.9, 0.25);
        let exact = dense.value_iteration(&reward);
        let sol = single(1e-10).solve(&mdp, &reward, None).unwrap();
        let eval = evaluate_policy(&mdp, &reward, &sol.policy, 1e-10, 100_000).unwrap();
        assert!(eval.converged);
        for s in 0..w * h {
            assert!((eval.values[s] - exact[s]).abs() < 1e-9, "cell {s}");
            assert!((eval.values[s] - sol.values[s]).abs() < 1e-9, "cell {s}");
        }
        // An arbitrary policy against the dense evaluation.
        let arbitrary: Vec<i8> = (0..w * h)
            .map(|s| if blocked[s] { -1 } else { (s % 4) as i8 })
            .collect();
        let eval = evaluate_policy(&mdp, &reward, &arbitrary, 1e-10, 100_000).unwrap();
        let exact = dense.evaluate(&reward, &arbitrary);
        for s in 0..w * h {
            assert!((eval.values[s] - exact[s]).abs() < 1e-9, "cell {s}");
        }
    }

    fn dense_soft(dense: &Dense, reward: &[f64]) -> (Vec<f64>, Vec<[f64; 4]>) {
        let mut v = vec![0.0; dense.n];
        loop {
            let next: Vec<f64> = (0..dense.n)
                .map(|s| {
                    if dense.free[s] {
                        // Plain log of a sum of exponentials: fine for small rewards.
                        dense.q(reward, &v, s).iter().map(|q| q.exp()).sum::<f64>().ln()
                    } else {
                        0.0
                    }
                })
                .collect();
            let diff = (0..dense.n).map(|s| (next[s] - v[s]).abs()).fold(0.0, f64::max);
            v = next;
            if diff < 1e-13 {
                break;
            }
        }
        let probs = (0..dense.n)
            .map(|s| {
                if !dense.free[s] {
                    return [0.0; 4];
                }
                let q = dense.q(reward, &v, s);
                let z: f64 = q.iter().map(|x| x.exp()).sum();
                q.map(|x| x.exp() / z)
            })
            .collect();
        (v, probs)
    }

    #[test]
    fn soft_value_iteration_matches_dense_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        for &(w, h, slip) in &[(6, 5, 0.1), (4, 4, 0.0), (1, 5, 0.5)] {
            let blocked = random_grid(&mut rng, w, h, 0.2);
            let reward = random_reward(&mut rng, w * h);
            let gamma = 0.8;
            let mdp = GridMdp::new(w, h, blocked.clone(), gamma, slip).unwrap();
            let dense = Dense::new(w, h, &blocked, gamma, slip);
            let (v, probs) = dense_soft(&dense, &reward);
            let soft = soft_value_iteration(&mdp, &reward, 1e-11, 100_000).unwrap();
            assert!(soft.converged);
            for s in 0..w * h {
                assert!((soft.values[s] - v[s]).abs() < 1e-9, "cell {s}");
                for a in 0..4 {
                    assert!((soft.action_probs[s][a] - probs[s][a]).abs() < 1e-9);
                }
                let sum: f64 = soft.action_probs[s].iter().sum();
                if blocked[s] {
                    assert_eq!(soft.action_probs[s], [0.0; 4]);
                    assert_eq!(soft.values[s], 0.0);
                } else {
                    assert!((sum - 1.0).abs() < 1e-14, "cell {s}: {sum}");
                }
            }
        }
    }

    #[test]
    fn soft_value_iteration_is_stable_for_large_rewards() {
        let mdp = GridMdp::new(5, 5, vec![false; 25], 0.9, 0.1).unwrap();
        let reward: Vec<f64> = (0..25).map(|s| 800.0 + s as f64).collect();
        let soft = soft_value_iteration(&mdp, &reward, 1e-6, 100_000).unwrap();
        assert!(soft.values.iter().all(|v| v.is_finite()));
        for p in &soft.action_probs {
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        }
    }

    /// Dense forward propagation d_{t+1} = d_t P_π, written from `Dense`.
    fn dense_visitation(dense: &Dense, pi: &[[f64; 4]], start: &[f64], horizon: usize) -> Vec<f64> {
        let mut d = start.to_vec();
        let mut total = vec![0.0; dense.n];
        let mut disc = 1.0;
        for _ in 0..horizon {
            for s in 0..dense.n {
                total[s] += disc * d[s];
            }
            let mut next = vec![0.0; dense.n];
            for s in 0..dense.n {
                if !dense.free[s] {
                    continue;
                }
                for a in 0..4 {
                    for t in 0..dense.n {
                        next[t] += d[s] * pi[s][a] * dense.p[s][a][t];
                    }
                }
            }
            d = next;
            disc *= dense.gamma;
        }
        total
    }

    #[test]
    fn visitation_matches_dense_propagation_and_conserves_mass() {
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let (w, h, gamma, slip) = (7, 6, 0.9, 0.3);
        let blocked = random_grid(&mut rng, w, h, 0.2);
        let mdp = GridMdp::new(w, h, blocked.clone(), gamma, slip).unwrap();
        let dense = Dense::new(w, h, &blocked, gamma, slip);
        let mut start = vec![0.0; w * h];
        let free: Vec<usize> = (0..w * h).filter(|&s| !blocked[s]).collect();
        for &s in free.iter().take(3) {
            start[s] = 1.0 / 3.0;
        }
        let horizon = 25;
        let geometric: f64 = (0..horizon).map(|t| gamma.powi(t as i32)).sum();
        // Stochastic policy: random distributions.
        let pi: Vec<[f64; 4]> = (0..w * h)
            .map(|_| {
                let x: [f64; 4] = std::array::from_fn(|_| rng.random_range(0.01..1.0));
                let z: f64 = x.iter().sum();
                x.map(|v| v / z)
            })
            .collect();
        let d = discounted_visitation(&mdp, PolicyRef::Stochastic(&pi), &start, horizon).unwrap();
        let reference = dense_visitation(&dense, &pi, &start, horizon);
        for s in 0..w * h {
            assert!((d[s] - reference[s]).abs() < 1e-12, "cell {s}");
        }
        assert!((d.iter().sum::<f64>() - geometric).abs() < 1e-12);
        // Deterministic policy: the same as its one-hot stochastic form.
        let det: Vec<i8> = (0..w * h).map(|s| ((s * 7) % 4) as i8).collect();
        let one_hot: Vec<[f64; 4]> = det
            .iter()
            .map(|&a| std::array::from_fn(|i| if i == a as usize { 1.0 } else { 0.0 }))
            .collect();
        let d = discounted_visitation(&mdp, PolicyRef::Deterministic(&det), &start, horizon).unwrap();
        let reference = dense_visitation(&dense, &one_hot, &start, horizon);
        for s in 0..w * h {
            assert!((d[s] - reference[s]).abs() < 1e-12, "cell {s}");
        }
        assert!((d.iter().sum::<f64>() - geometric).abs() < 1e-12);
        assert_eq!(
            discounted_visitation(&mdp, PolicyRef::Deterministic(&det), &start, 0).unwrap(),
            vec![0.0; w * h]
        );
    }

    /// The input checks and the changed-columns scan, written to vectorise (lanes, blocks, no
    /// early exit), against the same questions asked a cell at a time: the largest |r| and
    /// whether all are finite over the free cells, the first bad cell named, and the first to
    /// last changed column of any sub-range of a row, on lengths around the lanes and blocks.
    #[test]
    fn the_vectorised_checks_and_scan_answer_as_a_cell_at_a_time() {
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        let specials = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -0.0,
            f64::MAX,
            -f64::MAX,
        ];
        for n in (0..80).chain([255, 256, 257, 1000]) {
            for round in 0..8 {
                let blocked: Vec<bool> = (0..n).map(|_| rng.random_bool(0.3)).collect();
                let values: Vec<f64> = (0..n)
                    .map(|_| match round {
                        0..=3 => rng.random_range(-50.0..50.0),
                        _ if rng.random_bool(0.05) => specials[rng.random_range(0..specials.len())],
                        _ => rng.random_range(-50.0..50.0),
                    })
                    .collect();
                let free = || values.iter().zip(&blocked).filter(|(_, b)| !**b).map(|(v, _)| *v);
                let finite = free().all(f64::is_finite);
                let (max, all_finite) = free_abs_max(&values, &blocked);
                assert_eq!(all_finite, finite, "{n} cells, round {round}");
                if finite {
                    let serial = free().fold(0.0f64, |m, v| m.max(v.abs()));
                    assert_eq!(max.to_bits(), serial.to_bits(), "{n} cells, round {round}");
                }
                // The solver's checks name the first bad free cell, a reward's and a start's.
                if n > 0 && n % 4 == 0 && round >= 4 {
                    let mdp = GridMdp::new(4, n / 4, blocked.clone(), 0.9, 0.1).unwrap();
                    let first = (0..n).find(|&s| !blocked[s] && !values[s].is_finite());
                    let vi = ValueIteration::default();
                    let zero = vec![0.0; n];
                    match (vi.solve(&mdp, &values, None), first) {
                        (Err(SolveError::NonFiniteReward { cell, .. }), Some(bad)) => assert_eq!(cell, bad),
                        (Err(SolveError::RewardOverflow { .. }), None) => {}
                        (result, first) => assert!(result.is_ok() && first.is_none(), "{first:?}"),
                    }
                    match (vi.solve(&mdp, &zero, Some(&values)), first) {
                        (Err(SolveError::NonFiniteWarmStart { cell, .. }), Some(bad)) => {
                            assert_eq!(cell, bad)
                        }
                        (result, first) => assert!(result.is_ok() && first.is_none(), "{first:?}"),
                    }
                }
                // Rows that changed a little almost everywhere, at a few columns, or nowhere.
                let prev: Vec<f64> = (0..n).map(|_| rng.random_range(-5.0..5.0)).collect();
                let share = [0.0, 0.01, 0.1, 0.9][round % 4];
                let next: Vec<f64> = (prev.iter())
                    .map(|&p| p + if rng.random_bool(share) { 0.5 } else { 1e-9 })
                    .collect();
                let a = rng.random_range(0..=n);
                let b = rng.random_range(a..=n);
                let over = |i: &usize| (next[*i] - prev[*i]).abs() > 1e-3;
                let expected = match (a..b).find(over) {
                    Some(first) => first..(a..b).rev().find(over).map_or(first, |l| l + 1),
                    None => a..a,
                };
                assert_eq!(
                    changed_cols(&next, &prev, a..b, 1e-3),
                    expected,
                    "{n} cells, {a}..{b}"
                );
            }
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let blocked = vec![false, true, false, false];
        let mdp = GridMdp::new(2, 2, blocked, 0.9, 0.1).unwrap();
        let vi = ValueIteration::default();
        assert!(matches!(
            vi.solve(&mdp, &[0.0; 3], None),
            Err(SolveError::RewardLengthMismatch { .. })
        ));
        assert!(matches!(
            vi.solve(&mdp, &[0.0, 0.0, f64::NAN, 0.0], None),
            Err(SolveError::NonFiniteReward { cell: 2, .. })
        ));
        // A NaN at a blocked cell is ignored.
        assert!(vi.solve(&mdp, &[0.0, f64::NAN, 1.0, 0.0], None).is_ok());
        assert!(matches!(
            vi.solve(&mdp, &[f64::MAX, 0.0, 0.0, 0.0], None),
            Err(SolveError::RewardOverflow { .. })
        ));
        assert!(matches!(
            vi.solve(&mdp, &[0.0; 4], Some(&[0.0; 5])),
            Err(SolveError::WarmStartLengthMismatch { .. })
        ));
        assert!(matches!(
            vi.solve(&mdp, &[0.0; 4], Some(&[0.0, 0.0, 0.0, f64::INFINITY])),
            Err(SolveError::NonFiniteWarmStart { cell: 3, .. })
        ));
        let bad_eps = ValueIteration { epsilon: 0.0, ..vi };
        assert!(matches!(
            bad_eps.solve(&mdp, &[0.0; 4], None),
            Err(SolveError::InvalidEpsilon { .. })
        ));
        assert!(matches!(
            greedy_policy(&mdp, &[0.0; 4], &[0.0; 2]),
            Err(GreedyError::ValuesLengthMismatch { .. })
        ));
        assert!(matches!(
            evaluate_policy(&mdp, &[0.0; 4], &[0, -1, 4, 0], 0.01, 10),
            Err(EvaluateError::InvalidAction { cell: 2, action: 4 })
        ));
        assert!(matches!(
            evaluate_policy(&mdp, &[0.0; 4], &[0, -1, 0], 0.01, 10),
            Err(EvaluateError::PolicyLengthMismatch { .. })
        ));
        assert!(matches!(
            soft_value_iteration(&mdp, &[0.0; 4], -1.0, 10),
            Err(SolveError::InvalidEpsilon { .. })
        ));
        let det = [0i8, -1, 0, 0];
        assert!(matches!(
            discounted_visitation(&mdp, PolicyRef::Deterministic(&det), &[0.0, 1.0, 0.0, 0.0], 5),
            Err(VisitationError::StartOnBlockedCell { cell: 1, .. })
        ));
        assert!(matches!(
            discounted_visitation(&mdp, PolicyRef::Deterministic(&det), &[-1.0, 0.0, 0.0, 0.0], 5),
            Err(VisitationError::InvalidStartMass { cell: 0, .. })
        ));
        let probs = [[0.5, 0.5, 0.5, 0.0]; 4];
        assert!(matches!(
            discounted_visitation(&mdp, PolicyRef::Stochastic(&probs), &[1.0, 0.0, 0.0, 0.0], 5),
            Err(VisitationError::InvalidActionProbabilities { cell: 0, .. })
        ));
        assert_eq!(q_values(&mdp, &[0.0; 4], &[0.0; 4], 1), None);
        assert_eq!(q_values(&mdp, &[0.0; 4], &[0.0; 4], 4), None);
        assert_eq!(q_values(&mdp, &[0.0; 3], &[0.0; 4], 0), None);
    }

    #[test]
    fn edge_cases_all_blocked_and_zero_iterations() {
        let mdp = GridMdp::new(3, 2, vec![true; 6], 0.9, 0.1).unwrap();
        let sol = ValueIteration::default().solve(&mdp, &[1.0; 6], None).unwrap();
        assert_eq!(sol.values, vec![0.0; 6]);
        assert_eq!(sol.policy, vec![-1; 6]);
        assert!(sol.converged);
        assert_eq!(sol.backups, 0);
        let mdp = GridMdp::new(3, 2, vec![false; 6], 0.9, 0.1).unwrap();
        let vi = ValueIteration {
            max_iterations: 0,
            ..ValueIteration::default()
        };
        let sol = vi.solve(&mdp, &[1.0; 6], Some(&[2.0; 6])).unwrap();
        assert_eq!((sol.iterations, sol.converged), (0, false));
        assert_eq!(sol.values, vec![2.0; 6]);
    }
}
