//! Object-search evaluation: intervals, SPL, shortest tours and frontiers (method.md §6).
//!
//! An object-search episode succeeds when every present target is found and every absent one
//! is declared absent within the step budget; a policy is scored by its success rate and by
//! SPL, each with a 95 % interval, over the same seeds. This module holds the arithmetic:
//!
//! | function | method.md §6 | what it computes |
//! |---|---|---|
//! | [`wilson_interval`] | "Wilson for success" | the Wilson score interval of a success rate |
//! | [`bootstrap_mean_interval`] | "bootstrap for SPL" | the percentile bootstrap interval of a mean |
//! | [`spl`], [`spl_term`] | SPL = (1/N) Σ_e S_e · ℓ_e / max(p_e, ℓ_e) | success weighted by path length |
//! | [`shortest_tour`], [`distances_from`] | ℓ_e, "in the best order (K ≤ 4)" | the shortest tour over viewpoints |
//! | [`frontier_cells`], [`nearest_frontier_step`] | the frontier baseline | Yamauchi's frontiers and the next move |
//!
//! # The robot's state space
//!
//! [`shortest_tour`] and [`distances_from`] work on the grid of [`crate::mdp`] (row-major
//! cells, `cell = row · width + col`, 4-connected) with a heading added, because a camera sees
//! along the robot's heading. A state is `(cell, heading)` with the heading one of the four
//! action indices of [`Action`] (0 forward = row − 1, 1 backward = row + 1, 2 left = col − 1,
//! 3 right = col + 1). Action `a` from `(s, h)` leads to `(s', a)`: `s'` is the neighbour of
//! `s` in direction `a` if it is on the map and free, else `s` itself (a blocked move turns
//! the robot in place). A move that changes the cell costs 1 cell of path length, a blocked
//! move (a turn) costs 0. States are numbered `cell · 4 + heading` in [`distances_from`].
//!
//! # References
//!
//! * E. B. Wilson, "Probable inference, the law of succession, and statistical inference",
//!   J. American Statistical Association 22 (1927) 209–212.
//! * B. Efron, R. J. Tibshirani, *An Introduction to the Bootstrap*, Chapman & Hall 1993,
//!   ch. 13 (the percentile interval).
//! * R. J. Hyndman, Y. Fan, "Sample quantiles in statistical packages", The American
//!   Statistician 50 (1996) 361–365 (definition 7, the interpolated quantile used here).
//! * P. Anderson et al., "On Evaluation of Embodied Navigation Agents", arXiv:1807.06757
//!   (2018) (SPL).
//! * B. Yamauchi, "A frontier-based approach for autonomous exploration", IEEE CIRA 1997.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::mdp::{Action, NUM_ACTIONS};

/// The largest number of targets [`shortest_tour`] accepts: it tries all K! orders
/// (method.md §6: "K ≤ 4: try all orders").
pub const MAX_TOUR_TARGETS: usize = 4;

/// Distance of a state that cannot be reached, in the output of [`distances_from`].
pub const UNREACHABLE: u32 = u32::MAX;

/// The Wilson score interval for a binomial proportion.
///
/// With p̂ = k / n and z the standard-normal quantile of the wanted confidence, the interval
/// is the set of p for which the score test does not reject, i.e. the two roots of
/// (p̂ − p)² = z² · p · (1 − p) / n:
///
/// ```text
/// centre     = (p̂ + z² / (2n)) / (1 + z² / n)
/// half-width = z / (1 + z² / n) · √(p̂ (1 − p̂) / n + z² / (4n²))
/// (lo, hi)   = (centre − half-width, centre + half-width)
/// ```
///
/// Unlike the normal (Wald) interval it stays inside [0, 1] and does not collapse to a point
/// at k = 0 or k = n, which matters for the small success counts of a few dozen episodes.
///
/// # Arguments
/// * `successes`: k, the number of successful episodes.
/// * `n`: the number of episodes.
/// * `z`: the standard-normal quantile, ≥ 0 (1.959964 for a 95 % interval).
///
/// # Returns
/// `(lo, hi)` with 0 ≤ lo ≤ p̂ ≤ hi ≤ 1 (proportions, not percent). `n = 0` gives (0, 1): no
/// episode says nothing. The bounds are exactly 0 at k = 0 and exactly 1 at k = n (the roots
/// there), and the result is clamped to [0, 1] against rounding.
///
/// # Complexity
/// O(1).
///
/// # Panics
/// If `successes > n`, or if `z` is negative or not finite.
///
/// # Example
/// ```
/// use sarex_core::search::metrics::wilson_interval;
/// // 8 successes in 10 episodes, 95 %: the Wald interval would be 0.8 ± 0.248.
/// let (lo, hi) = wilson_interval(8, 10, 1.959964);
/// assert!((lo - 0.4902).abs() < 1e-4 && (hi - 0.9433).abs() < 1e-4);
/// assert_eq!(wilson_interval(0, 0, 1.959964), (0.0, 1.0));
/// assert_eq!(wilson_interval(3, 3, 1.959964).1, 1.0);
/// ```
///
/// # Reference
/// E. B. Wilson, J. American Statistical Association 22 (1927) 209–212.
pub fn wilson_interval(successes: usize, n: usize, z: f64) -> (f64, f64) {
    assert!(successes <= n, "{successes} successes in {n} trials");
    assert!(
        z.is_finite() && z >= 0.0,
        "z = {z} is not a finite non-negative quantile"
    );
    if n == 0 {
        return (0.0, 1.0);
    }
    let n_f = n as f64;
    let p = successes as f64 / n_f;
    let z2 = z * z;
    let denominator = 1.0 + z2 / n_f;
    let centre = (p + z2 / (2.0 * n_f)) / denominator;
    let half_width = z / denominator * (p * (1.0 - p) / n_f + z2 / (4.0 * n_f * n_f)).sqrt();
    let lo = if successes == 0 {
        0.0
    } else {
        (centre - half_width).clamp(0.0, p)
    };
    let hi = if successes == n {
        1.0
    } else {
        (centre + half_width).clamp(p, 1.0)
    };
    (lo, hi)
}

/// The percentile bootstrap interval of a sample mean, deterministic for a seed.
///
/// Draws `resamples` samples of size n with replacement from `values` (a [`ChaCha8Rng`]
/// seeded with `seed`), takes the mean m_b of each, and returns the α/2 and 1 − α/2 sample
/// quantiles of the sorted means m_(0) ≤ … ≤ m_(B−1), with α = 1 − confidence. The quantile
/// q interpolates linearly between order statistics (Hyndman & Fan definition 7, NumPy's
/// default):
///
/// ```text
/// h = q · (B − 1),   Q(q) = m_(⌊h⌋) + (h − ⌊h⌋) · (m_(⌊h⌋+1) − m_(⌊h⌋))
/// ```
///
/// Each mean is computed about the first value, m_b = x_0 + Σ_i (x_{j_i} − x_0) / n, so a
/// constant sample gives exactly its constant, and the bounds are clamped to
/// [min values, max values], where every resampled mean lies.
///
/// # Arguments
/// * `values`: the per-episode values (e.g. SPL terms, dimensionless); any unit, kept.
/// * `resamples`: B, the number of bootstrap resamples (≥ 1; 10 000 is usual).
/// * `confidence`: the coverage, in the open interval (0, 1) (0.95 for a 95 % interval).
/// * `seed`: the resampling stream; the same inputs and seed give the same interval on
///   every platform.
///
/// # Returns
/// `(lo, hi)`, lo ≤ hi, in the unit of `values`. An empty sample, or one holding a NaN or an
/// infinity, has no mean to bracket and gives `(NaN, NaN)`.
///
/// # Complexity
/// O(B · n) time for the resampling plus O(B log B) for the sort; memory O(B).
///
/// # Panics
/// If `resamples` is 0 or `confidence` is not in (0, 1).
///
/// # Example
/// ```
/// use sarex_core::search::metrics::bootstrap_mean_interval;
/// assert_eq!(bootstrap_mean_interval(&[0.7; 5], 1000, 0.95, 1), (0.7, 0.7));
/// // Resampling {0, 1} gives the means 0, 1/2, 1 with probability 1/4, 1/2, 1/4: the
/// // central 40 % of the means are all 1/2, the central 95 % span [0, 1].
/// assert_eq!(bootstrap_mean_interval(&[0.0, 1.0], 10_000, 0.4, 7), (0.5, 0.5));
/// assert_eq!(bootstrap_mean_interval(&[0.0, 1.0], 10_000, 0.95, 7), (0.0, 1.0));
/// assert!(bootstrap_mean_interval(&[], 1000, 0.95, 1).0.is_nan());
/// ```
///
/// # Reference
/// B. Efron, R. J. Tibshirani, *An Introduction to the Bootstrap* (1993), ch. 13.
pub fn bootstrap_mean_interval(values: &[f64], resamples: usize, confidence: f64, seed: u64) -> (f64, f64) {
    assert!(resamples >= 1, "the bootstrap needs at least one resample");
    assert!(
        confidence > 0.0 && confidence < 1.0,
        "confidence {confidence} is not in the open interval (0, 1)"
    );
    if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
        return (f64::NAN, f64::NAN);
    }
    let n = values.len();
    let shift = values[0];
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| {
            let deviation: f64 = (0..n).map(|_| values[rng.random_range(0..n)] - shift).sum();
            shift + deviation / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let alpha = 1.0 - confidence;
    let lo = interpolated_quantile(&means, alpha / 2.0).clamp(min, max);
    let hi = interpolated_quantile(&means, 1.0 - alpha / 2.0).clamp(lo, max);
    (lo, hi)
}

/// The q-quantile of a sorted, non-empty slice, interpolating between order statistics
/// (Hyndman & Fan definition 7).
fn interpolated_quantile(sorted: &[f64], q: f64) -> f64 {
    let h = q * (sorted.len() - 1) as f64;
    let below = h.floor() as usize;
    let above = (below + 1).min(sorted.len() - 1);
    let fraction = h - below as f64;
    sorted[below] + fraction * (sorted[above] - sorted[below])
}

/// One evaluated episode, as [`spl`] needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplEpisode {
    /// S_e: every present target found and every absent one declared absent within the budget.
    pub success: bool,
    /// ℓ_e (metres): the shortest path from the start that sees every present target
    /// ([`shortest_tour`]'s cells times the cell size); ≥ 0.
    pub shortest_m: f64,
    /// p_e (metres): the length of the path the robot took; ≥ 0.
    pub taken_m: f64,
}

/// One episode's term of SPL: S_e · ℓ_e / max(p_e, ℓ_e).
///
/// 0 for a failed episode. For a successful one, the ratio of the shortest tour to the path
/// taken, capped at 1 when the robot took a path shorter than ℓ_e (which a shortest tour over
/// the same viewpoints cannot be, but a coarser measurement of p_e can).
///
/// Convention: a successful episode with ℓ_e = p_e = 0, one whose targets are all seen from
/// the start and in which the robot did not move, scores 1 (the 0 / 0 of the formula is
/// read as "as short as possible"). With ℓ_e = 0 and p_e > 0 the formula gives 0.
///
/// # Arguments
/// * `e`: the episode; lengths in metres (any one unit will do: the ratio is unitless).
///
/// # Returns
/// The term, in [0, 1].
///
/// # Complexity
/// O(1).
///
/// # Panics
/// If a length is negative or not finite.
///
/// # Example
/// ```
/// use sarex_core::search::metrics::{spl_term, SplEpisode};
/// let e = SplEpisode { success: true, shortest_m: 3.0, taken_m: 4.0 };
/// assert_eq!(spl_term(&e), 0.75);
/// assert_eq!(spl_term(&SplEpisode { success: false, ..e }), 0.0);
/// assert_eq!(spl_term(&SplEpisode { success: true, shortest_m: 0.0, taken_m: 0.0 }), 1.0);
/// ```
///
/// # Reference
/// P. Anderson et al., "On Evaluation of Embodied Navigation Agents" (2018), eq. 1.
pub fn spl_term(e: &SplEpisode) -> f64 {
    for (name, length) in [("shortest_m", e.shortest_m), ("taken_m", e.taken_m)] {
        assert!(
            length.is_finite() && length >= 0.0,
            "{name} = {length} is not a finite length ≥ 0"
        );
    }
    if !e.success {
        return 0.0;
    }
    let longer = e.taken_m.max(e.shortest_m);
    if longer == 0.0 { 1.0 } else { e.shortest_m / longer }
}

/// Success weighted by (normalised inverse) path length, SPL.
///
/// ```text
/// SPL = (1/N) Σ_e S_e · ℓ_e / max(p_e, ℓ_e)
/// ```
///
/// the mean of [`spl_term`] over the episodes (method.md §6). 1 means every episode
/// succeeded along a shortest tour; failures count 0.
///
/// # Arguments
/// * `episodes`: the N episodes of one policy; lengths in metres.
///
/// # Returns
/// SPL in [0, 1]; `NaN` for no episode (the mean of nothing).
///
/// # Complexity
/// O(N).
///
/// # Panics
/// As [`spl_term`].
///
/// # Example
/// ```
/// use sarex_core::search::metrics::{spl, SplEpisode};
/// let episodes = [
///     SplEpisode { success: true, shortest_m: 2.0, taken_m: 2.0 }, // 1
///     SplEpisode { success: true, shortest_m: 1.0, taken_m: 4.0 }, // 1/4
///     SplEpisode { success: false, shortest_m: 3.0, taken_m: 3.0 }, // 0
///     SplEpisode { success: true, shortest_m: 0.0, taken_m: 0.0 }, // 1
/// ];
/// assert_eq!(spl(&episodes), 0.5625);
/// ```
///
/// # Reference
/// P. Anderson et al., "On Evaluation of Embodied Navigation Agents" (2018), eq. 1.
pub fn spl(episodes: &[SplEpisode]) -> f64 {
    episodes.iter().map(spl_term).sum::<f64>() / episodes.len() as f64
}

/// A shortest tour found by [`shortest_tour`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TourLength {
    /// The tour's length in cell moves (multiply by the cell size for metres).
    pub cells: usize,
    /// The order in which the tour sees the targets (indices into `targets`); among equally
    /// short orders, the lexicographically smallest.
    pub order: Vec<usize>,
}

/// Fewest cell moves from each state to every (cell, heading) state.
///
/// A 0-1 breadth-first search over the 4 · cells states of the module's state space (moves
/// cost 1, turns in place cost 0), from a single start state.
///
/// # Arguments
/// * `width`, `height`: the grid size in cells.
/// * `free`: `width · height` flags, row-major; `true` where the robot may stand.
/// * `start`: `(cell, heading)`, a free cell and a heading 0 … 3.
///
/// # Returns
/// One distance per state, indexed `cell · 4 + heading`, in cell moves; [`UNREACHABLE`]
/// (`u32::MAX`) for a state the robot cannot reach, such as any state at a blocked cell, or
/// `(c, a)` when the move `a` from c is free but c has no free cell behind it (the robot can
/// face `a` at c only by arriving with that move or by a blocked move).
///
/// # Complexity
/// O(cells) time and memory (each state is settled once, with four out-edges).
///
/// # Panics
/// If `free` does not have `width · height` entries, the start cell is off the map or
/// blocked, or the heading is not 0 … 3.
///
/// # Example
/// ```
/// use sarex_core::search::metrics::{distances_from, UNREACHABLE};
/// // A 3 × 1 corridor, starting at cell 0 facing forward (row − 1, a wall: free to turn).
/// let d = distances_from(3, 1, &[true; 3], (0, 0));
/// assert_eq!(&d[0..4], &[0, 0, 0, UNREACHABLE]); // cell 0: facing right needs a cell to its left
/// assert_eq!(&d[4..8], &[1, 1, 3, 1]); // cell 1: arrive facing right, bump to turn; left via cell 2
/// assert_eq!(&d[8..12], &[2, 2, UNREACHABLE, 2]);
/// ```
///
/// # Reference
/// The 0-1 BFS: a deque variant of Dijkstra's algorithm for edge weights in {0, 1}
/// (E. W. Dijkstra, "A note on two problems in connexion with graphs", 1959).
pub fn distances_from(width: usize, height: usize, free: &[bool], start: (usize, u8)) -> Vec<u32> {
    let grid = Grid::new(width, height, free);
    let start = grid.state(start);
    assert!(
        free[start / NUM_ACTIONS],
        "start cell {} is blocked",
        start / NUM_ACTIONS
    );
    let mut distances = vec![UNREACHABLE; grid.states()];
    distances[start] = 0;
    grid.relax(&mut distances, &[start]);
    distances
}

/// The shortest tour that sees every target: ℓ_e of SPL (method.md §6).
///
/// Each target k is seen from any state of its viewpoint set T_k (the (cell, heading) states
/// from which the sensor would detect it). For one order π of the K targets the tour length
/// is found by a layered 0-1 BFS:
///
/// ```text
/// D_0         = distances from the start
/// D_{k+1}(x)  = min_{y ∈ T_{π_k}} D_k(y) + d(y, x)        (multi-source BFS seeded on T_{π_k})
/// length(π)   = min_{y ∈ T_{π_{K−1}}} D_{K−1}(y)
/// ```
///
/// so a target whose set holds the current state costs nothing more. The result is the
/// minimum of length(π) over all K! orders (method.md §6: "in the best order (K ≤ 4: try all
/// orders)"). The orders are walked depth first, so a prefix shared by several orders is
/// searched once.
///
/// # Arguments
/// * `width`, `height`, `free`: the grid, as in [`distances_from`].
/// * `start`: the robot's `(cell, heading)` at the start of the episode.
/// * `targets`: for each present target, its viewpoint states `(cell, heading)`; at most
///   [`MAX_TOUR_TARGETS`] targets. States at blocked cells are allowed (never reached).
///
/// # Returns
/// The fewest cell moves and the order achieving them (the lexicographically smallest among
/// ties); no target gives 0 moves and the empty order. `None` if some target's set is empty
/// or holds no reachable state.
///
/// # Complexity
/// O(Σ_{k=1}^{K−1} K! / (K − k)! · cells) time (40 searches of O(cells) for K = 4), memory
/// O(K · cells).
///
/// # Panics
/// If there are more than [`MAX_TOUR_TARGETS`] targets, a state's cell is off the map or its
/// heading is not 0 … 3, or as [`distances_from`].
///
/// # Example
/// ```
/// use sarex_core::search::metrics::{shortest_tour, TourLength};
/// // A 7 × 1 corridor, the robot at cell 3; target 0 is seen from cell 0, target 1 from
/// // cell 5 (any heading). Left first costs 3 + 5 = 8, right first 2 + 5 = 7.
/// let at = |c: usize| (0..4).map(|h| (c, h)).collect::<Vec<_>>();
/// let tour = shortest_tour(7, 1, &[true; 7], (3, 0), &[at(0), at(5)]);
/// assert_eq!(tour, Some(TourLength { cells: 7, order: vec![1, 0] }));
/// ```
///
/// # Reference
/// P. Anderson et al., "On Evaluation of Embodied Navigation Agents" (2018), §4 (ℓ_e).
pub fn shortest_tour(
    width: usize,
    height: usize,
    free: &[bool],
    start: (usize, u8),
    targets: &[Vec<(usize, u8)>],
) -> Option<TourLength> {
    assert!(
        targets.len() <= MAX_TOUR_TARGETS,
        "{} targets: the tour tries all orders of at most {MAX_TOUR_TARGETS}",
        targets.len()
    );
    let grid = Grid::new(width, height, free);
    let sets: Vec<Vec<usize>> = targets
        .iter()
        .map(|set| set.iter().map(|&state| grid.state(state)).collect())
        .collect();
    let start_distances = distances_from(width, height, free, start);
    let mut search = TourSearch {
        grid: &grid,
        sets: &sets,
        order: Vec::with_capacity(sets.len()),
        best: None,
    };
    search.extend(&start_distances);
    search.best.map(|(cells, order)| TourLength {
        cells: cells as usize,
        order,
    })
}

/// The depth-first walk over target orders of [`shortest_tour`].
struct TourSearch<'a> {
    grid: &'a Grid<'a>,
    /// Viewpoint state indices per target.
    sets: &'a [Vec<usize>],
    /// The order prefix being extended.
    order: Vec<usize>,
    /// The best complete order so far and its length.
    best: Option<(u32, Vec<usize>)>,
}

impl TourSearch<'_> {
    /// Extends the current prefix, whose tours end at the states with `distances`, by every
    /// unvisited target in index order.
    fn extend(&mut self, distances: &[u32]) {
        if self.order.len() == self.sets.len() {
            // Only reached with no target at all: the empty tour.
            self.best = Some((0, Vec::new()));
            return;
        }
        for target in 0..self.sets.len() {
            if self.order.contains(&target) {
                continue;
            }
            let set = &self.sets[target];
            let reach = set.iter().map(|&x| distances[x]).min().unwrap_or(UNREACHABLE);
            if reach == UNREACHABLE || self.best.as_ref().is_some_and(|(best, _)| reach >= *best) {
                // Unreachable, or already no shorter than the best tour (distances only grow).
                continue;
            }
            self.order.push(target);
            if self.order.len() == self.sets.len() {
                self.best = Some((reach, self.order.clone()));
            } else {
                let mut next = vec![UNREACHABLE; distances.len()];
                for &x in set {
                    next[x] = distances[x];
                }
                let seeds: Vec<usize> = set.iter().copied().filter(|&x| next[x] != UNREACHABLE).collect();
                self.grid.relax(&mut next, &seeds);
                self.extend(&next);
            }
            self.order.pop();
        }
    }
}

/// The frontier cells of a partly observed map (Yamauchi 1997).
///
/// A cell is a frontier cell when it is free and observed and has a 4-neighbour on the map
/// that is free and not observed: the border of known free space towards unknown space.
/// Walls never make a frontier, observed or not.
///
/// # Arguments
/// * `width`, `height`: the grid size in cells.
/// * `free`: `width · height` flags, row-major; `true` where the robot may stand (the true
///   map, so an unobserved wall does not count as unknown space).
/// * `observed`: `width · height` flags; `true` where the camera has seen the cell.
///
/// # Returns
/// One flag per cell, `true` at frontier cells.
///
/// # Complexity
/// O(cells).
///
/// # Panics
/// If `free` or `observed` does not have `width · height` entries.
///
/// # Example
/// ```
/// use sarex_core::search::metrics::frontier_cells;
/// // A 4 × 1 corridor seen up to cell 1: cell 1 borders the unseen cell 2.
/// let f = frontier_cells(4, 1, &[true; 4], &[true, true, false, false]);
/// assert_eq!(f, vec![false, true, false, false]);
/// ```
///
/// # Reference
/// B. Yamauchi, "A frontier-based approach for autonomous exploration", IEEE CIRA 1997, §3.
pub fn frontier_cells(width: usize, height: usize, free: &[bool], observed: &[bool]) -> Vec<bool> {
    let grid = Grid::new(width, height, free);
    assert_eq!(
        observed.len(),
        grid.cells(),
        "observed flags, expected width · height"
    );
    (0..grid.cells())
        .map(|cell| grid.unobserved_free_neighbour(observed, cell).is_some())
        .collect()
}

/// The frontier baseline's next move: the nearest frontier cell and the first action towards it.
///
/// A breadth-first search from `from` through free cells (4-connected, one step per move)
/// finds the frontier cells ([`frontier_cells`]) at the least path length d; the lowest cell
/// index among them is the goal. A second search from the goal gives each cell's distance to
/// it, and the first action is the lowest action index whose neighbour is free and d − 1 from
/// the goal. Every shortest path to the nearest frontier stays in observed space (leaving it
/// means passing a nearer frontier cell first), so searching through all free cells is the
/// same as searching through known free space, as in Yamauchi's planner.
///
/// If `from` is itself a frontier cell the goal is `from`, and the action is the lowest index
/// that faces an unobserved free neighbour (look into the unknown).
///
/// # Arguments
/// * `width`, `height`, `free`, `observed`: the map, as in [`frontier_cells`].
/// * `from`: the robot's cell (row-major index), free.
///
/// # Returns
/// `Some((goal cell, action 0 … 3))` as in [`Action`], or `None` when no frontier cell is
/// reachable (exploration is over: everything reachable has been observed).
///
/// # Complexity
/// O(cells) time and memory (two breadth-first searches).
///
/// # Panics
/// If `free` or `observed` does not have `width · height` entries, or `from` is off the map
/// or blocked.
///
/// # Example
/// ```
/// use sarex_core::search::metrics::nearest_frontier_step;
/// // A 5 × 1 corridor seen over cells 0 … 2, the robot at cell 0: go right (3) to cell 2.
/// let step = nearest_frontier_step(5, 1, &[true; 5], &[true, true, true, false, false], 0);
/// assert_eq!(step, Some((2, 3)));
/// ```
///
/// # Reference
/// B. Yamauchi, "A frontier-based approach for autonomous exploration", IEEE CIRA 1997, §3.
pub fn nearest_frontier_step(
    width: usize,
    height: usize,
    free: &[bool],
    observed: &[bool],
    from: usize,
) -> Option<(usize, u8)> {
    let grid = Grid::new(width, height, free);
    assert_eq!(
        observed.len(),
        grid.cells(),
        "observed flags, expected width · height"
    );
    assert!(
        from < grid.cells() && free[from],
        "robot cell {from} is off the map or blocked"
    );
    if let Some(action) = grid.unobserved_free_neighbour(observed, from) {
        return Some((from, action));
    }
    let from_robot = grid.cell_distances(from);
    let goal = (0..grid.cells())
        .filter(|&cell| {
            from_robot[cell] != UNREACHABLE && grid.unobserved_free_neighbour(observed, cell).is_some()
        })
        .min_by_key(|&cell| (from_robot[cell], cell))?;
    let to_goal = grid.cell_distances(goal);
    let action = (0..NUM_ACTIONS as u8).find(|&a| {
        grid.neighbour(from, a)
            .is_some_and(|n| free[n] && to_goal[n] + 1 == from_robot[goal])
    })?;
    Some((goal, action))
}

/// The grid shared by this module's searches: size and free flags, with neighbour look-ups.
struct Grid<'a> {
    width: usize,
    height: usize,
    free: &'a [bool],
}

impl<'a> Grid<'a> {
    /// Checks the size and wraps the flags.
    fn new(width: usize, height: usize, free: &'a [bool]) -> Grid<'a> {
        let cells = width.checked_mul(height).expect("width · height overflows usize");
        assert_eq!(free.len(), cells, "free flags, expected width · height");
        assert!(
            cells
                .checked_mul(NUM_ACTIONS)
                .is_some_and(|s| s < UNREACHABLE as usize),
            "grid of {width} × {height} cells is too large for u32 distances"
        );
        Grid { width, height, free }
    }

    /// Number of cells.
    fn cells(&self) -> usize {
        self.free.len()
    }

    /// Number of (cell, heading) states.
    fn states(&self) -> usize {
        self.cells() * NUM_ACTIONS
    }

    /// The state index `cell · 4 + heading`, checked.
    fn state(&self, (cell, heading): (usize, u8)) -> usize {
        assert!(
            cell < self.cells(),
            "cell {cell} is off the {} × {} map",
            self.width,
            self.height
        );
        assert!((heading as usize) < NUM_ACTIONS, "heading {heading} is not 0 … 3");
        cell * NUM_ACTIONS + heading as usize
    }

    /// The cell one move in direction `action` from `cell`, if it is on the map.
    fn neighbour(&self, cell: usize, action: u8) -> Option<usize> {
        let (dr, dc) = Action::from_index(action as usize)?.offset();
        let row = (cell / self.width).checked_add_signed(dr)?;
        let col = (cell % self.width).checked_add_signed(dc)?;
        (row < self.height && col < self.width).then_some(row * self.width + col)
    }

    /// Where action `action` from `cell` leads: the neighbour if on the map and free, else `cell`.
    fn step(&self, cell: usize, action: u8) -> usize {
        self.neighbour(cell, action)
            .filter(|&n| self.free[n])
            .unwrap_or(cell)
    }

    /// The lowest action from a free, observed `cell` towards a free, unobserved neighbour:
    /// `Some` exactly at frontier cells.
    fn unobserved_free_neighbour(&self, observed: &[bool], cell: usize) -> Option<u8> {
        if !self.free[cell] || !observed[cell] {
            return None;
        }
        (0..NUM_ACTIONS as u8).find(|&a| {
            self.neighbour(cell, a)
                .is_some_and(|n| self.free[n] && !observed[n])
        })
    }

    /// 0-1 BFS over states: lowers `distances` along moves (cost 1) and turns (cost 0) from
    /// the `seeds`, whose distances are already set and may differ.
    ///
    /// The seeds are taken in increasing distance, each when it is no farther than the front
    /// of the deque, so states leave in non-decreasing distance and the deque only ever holds
    /// the two distances d and d + 1 (the 0-1 BFS invariant); each state is expanded once.
    fn relax(&self, distances: &mut [u32], seeds: &[usize]) {
        let mut seeds: Vec<(u32, usize)> = seeds.iter().map(|&x| (distances[x], x)).collect();
        seeds.sort_unstable();
        let mut seeds = seeds.into_iter().peekable();
        let mut queue: VecDeque<(u32, usize)> = VecDeque::new();
        let mut settled = vec![false; distances.len()];
        loop {
            let from_seeds = match (seeds.peek(), queue.front()) {
                (Some(seed), Some(front)) => seed.0 <= front.0,
                (Some(_), None) => true,
                (None, Some(_)) => false,
                (None, None) => break,
            };
            let (d, x) = if from_seeds {
                seeds.next()
            } else {
                queue.pop_front()
            }
            .expect("peeked");
            if settled[x] || d > distances[x] {
                continue; // already expanded at a smaller or equal distance
            }
            settled[x] = true;
            let cell = x / NUM_ACTIONS;
            for action in 0..NUM_ACTIONS as u8 {
                let next_cell = self.step(cell, action);
                let y = next_cell * NUM_ACTIONS + action as usize;
                let cost = u32::from(next_cell != cell);
                if d + cost < distances[y] {
                    distances[y] = d + cost;
                    if cost == 0 {
                        queue.push_front((d, y));
                    } else {
                        queue.push_back((d + 1, y));
                    }
                }
            }
        }
    }

    /// Plain BFS over free cells from `source`: path lengths in moves, [`UNREACHABLE`] elsewhere.
    fn cell_distances(&self, source: usize) -> Vec<u32> {
        let mut distances = vec![UNREACHABLE; self.cells()];
        distances[source] = 0;
        let mut queue = VecDeque::from([source]);
        while let Some(cell) = queue.pop_front() {
            for action in 0..NUM_ACTIONS as u8 {
                if let Some(n) = self.neighbour(cell, action).filter(|&n| self.free[n])
                    && distances[n] == UNREACHABLE
                {
                    distances[n] = distances[cell] + 1;
                    queue.push_back(n);
                }
            }
        }
        distances
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const Z95: f64 = 1.959964;

    // ---- Wilson -------------------------------------------------------------------------

    #[test]
    fn wilson_matches_hand_computed_values() {
        // 8 / 10: centre = (0.8 + 0.192073) / 1.384146 = 0.716741,
        // half = 1.959964 / 1.384146 · √(0.016 + 0.009604) = 0.226577.
        let (lo, hi) = wilson_interval(8, 10, Z95);
        assert!((lo - 0.4902).abs() < 1e-4, "{lo}");
        assert!((hi - 0.9433).abs() < 1e-4, "{hi}");
        // 1 / 2: symmetric about 1/2; half = z / (1 + z²/2) · √(1/8 + z²/16) = 0.405469.
        let (lo, hi) = wilson_interval(1, 2, Z95);
        assert!(
            (lo - 0.094531).abs() < 1e-5 && (hi - 0.905469).abs() < 1e-5,
            "{lo} {hi}"
        );
        // 0 / 5: lo = 0, hi = z² / (n + z²) = 3.841459 / 8.841459 = 0.434482.
        let (lo, hi) = wilson_interval(0, 5, Z95);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.434482).abs() < 1e-5, "{hi}");
        // 5 / 5 mirrors 0 / 5.
        let (lo, hi) = wilson_interval(5, 5, Z95);
        assert!((lo - 0.565518).abs() < 1e-5, "{lo}");
        assert_eq!(hi, 1.0);
    }

    #[test]
    fn wilson_bounds_are_roots_of_the_score_equation_and_bracket_the_rate() {
        for n in 1..=40 {
            for k in 0..=n {
                let (lo, hi) = wilson_interval(k, n, Z95);
                let p = k as f64 / n as f64;
                assert!(0.0 <= lo && lo <= p && p <= hi && hi <= 1.0, "{k}/{n}: {lo} {hi}");
                // (p̂ − p)² · n = z² · p · (1 − p) at both ends.
                for bound in [lo, hi] {
                    let residual = (p - bound).powi(2) * n as f64 - Z95 * Z95 * bound * (1.0 - bound);
                    assert!(residual.abs() < 1e-9, "{k}/{n}: residual {residual} at {bound}");
                }
            }
        }
    }

    #[test]
    fn wilson_without_trials_is_the_unit_interval_and_zero_z_is_the_rate() {
        assert_eq!(wilson_interval(0, 0, Z95), (0.0, 1.0));
        assert_eq!(wilson_interval(3, 4, 0.0), (0.75, 0.75));
    }

    // ---- bootstrap ----------------------------------------------------------------------

    fn uniform_sample(n: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.random_range(0.0..1.0)).collect()
    }

    #[test]
    fn bootstrap_of_a_constant_is_the_constant() {
        for c in [0.1, 0.7, -3.3, 1e6 + 0.1] {
            assert_eq!(bootstrap_mean_interval(&[c; 17], 500, 0.95, 3), (c, c));
        }
    }

    #[test]
    fn bootstrap_of_two_points_matches_the_exact_resampling_distribution() {
        // Resampling {0, 1}: mean 0, 1/2, 1 with probability 1/4, 1/2, 1/4.
        assert_eq!(bootstrap_mean_interval(&[0.0, 1.0], 20_000, 0.4, 11), (0.5, 0.5));
        assert_eq!(bootstrap_mean_interval(&[0.0, 1.0], 20_000, 0.95, 11), (0.0, 1.0));
    }

    #[test]
    fn bootstrap_contains_the_mean_and_is_deterministic_for_a_seed() {
        let values = uniform_sample(50, 5);
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let (lo, hi) = bootstrap_mean_interval(&values, 4000, 0.95, 9);
        assert!(lo < mean && mean < hi, "{lo} {mean} {hi}");
        assert_eq!(bootstrap_mean_interval(&values, 4000, 0.95, 9), (lo, hi));
        assert_ne!(bootstrap_mean_interval(&values, 4000, 0.95, 10), (lo, hi));
    }

    #[test]
    fn bootstrap_narrows_with_the_sample_size_as_the_normal_approximation_says() {
        let width = |n: usize| {
            let (lo, hi) = bootstrap_mean_interval(&uniform_sample(n, 21), 4000, 0.95, 2);
            hi - lo
        };
        let (small, large) = (width(20), width(2000));
        assert!(large < small, "{large} ≥ {small}");
        // For n = 2000 the resampled mean is close to normal with sd σ̂ / √n (σ̂ with divisor n):
        // the 95 % width is about 2 · 1.96 · σ̂ / √n.
        let values = uniform_sample(2000, 21);
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let sd = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        let normal = 2.0 * Z95 * sd / n.sqrt();
        assert!((large / normal - 1.0).abs() < 0.05, "{large} vs {normal}");
    }

    #[test]
    fn bootstrap_of_no_value_or_a_nan_is_nan() {
        let (lo, hi) = bootstrap_mean_interval(&[], 100, 0.95, 1);
        assert!(lo.is_nan() && hi.is_nan());
        assert!(bootstrap_mean_interval(&[1.0, f64::NAN], 100, 0.95, 1).0.is_nan());
    }

    // ---- SPL ----------------------------------------------------------------------------

    #[test]
    fn spl_terms_follow_the_formula_and_the_zero_length_convention() {
        let e = |success, shortest_m, taken_m| SplEpisode {
            success,
            shortest_m,
            taken_m,
        };
        assert_eq!(spl_term(&e(true, 5.0, 5.0)), 1.0);
        assert_eq!(spl_term(&e(true, 5.0, 10.0)), 0.5);
        assert_eq!(spl_term(&e(true, 5.0, 4.0)), 1.0); // p < ℓ: capped
        assert_eq!(spl_term(&e(false, 5.0, 5.0)), 0.0);
        assert_eq!(spl_term(&e(true, 0.0, 0.0)), 1.0); // all targets seen from the start
        assert_eq!(spl_term(&e(true, 0.0, 2.0)), 0.0);
        assert_eq!(spl_term(&e(false, 0.0, 0.0)), 0.0);
        // (1 + 0.5 + 0 + 0.8) / 4 = 0.575.
        let episodes = [
            e(true, 2.0, 2.0),
            e(true, 3.0, 6.0),
            e(false, 1.0, 9.0),
            e(true, 4.0, 5.0),
        ];
        assert!((spl(&episodes) - 0.575).abs() < 1e-15);
        assert!(spl(&[]).is_nan());
    }

    #[test]
    #[should_panic(expected = "taken_m")]
    fn spl_rejects_a_negative_length() {
        spl_term(&SplEpisode {
            success: true,
            shortest_m: 1.0,
            taken_m: -1.0,
        });
    }

    // ---- shortest tour ------------------------------------------------------------------

    /// Parses a map picture: `#` blocked, anything else free. Returns (width, height, free).
    fn parse_free(rows: &[&str]) -> (usize, usize, Vec<bool>) {
        let width = rows[0].len();
        assert!(rows.iter().all(|r| r.len() == width));
        let free = rows.iter().flat_map(|r| r.bytes().map(|b| b != b'#')).collect();
        (width, rows.len(), free)
    }

    fn all_headings(cell: usize) -> Vec<(usize, u8)> {
        (0..4).map(|h| (cell, h)).collect()
    }

    /// Independent answer: shortest path over (state, visited-target mask) by Bellman–Ford
    /// relaxation to a fixed point, with the move rule written out from the row/col geometry.
    fn brute_force_tour(
        width: usize,
        height: usize,
        free: &[bool],
        start: (usize, u8),
        targets: &[Vec<(usize, u8)>],
    ) -> Option<usize> {
        let k = targets.len();
        let full = (1usize << k) - 1;
        let mask_of = |cell: usize, heading: u8| {
            (0..k)
                .filter(|&t| targets[t].contains(&(cell, heading)))
                .fold(0, |m, t| m | 1 << t)
        };
        let node = |cell: usize, heading: u8, mask: usize| ((cell * 4 + heading as usize) << k) | mask;
        let mut dist = vec![usize::MAX; (width * height * 4) << k];
        dist[node(start.0, start.1, mask_of(start.0, start.1))] = 0;
        loop {
            let mut changed = false;
            for cell in 0..width * height {
                let (row, col) = ((cell / width) as isize, (cell % width) as isize);
                for heading in 0..4u8 {
                    for mask in 0..=full {
                        let d = dist[node(cell, heading, mask)];
                        if d == usize::MAX {
                            continue;
                        }
                        for (action, (dr, dc)) in [(-1, 0), (1, 0), (0, -1), (0, 1)].into_iter().enumerate() {
                            let (r, c) = (row + dr, col + dc);
                            let on_map = r >= 0 && c >= 0 && (r as usize) < height && (c as usize) < width;
                            let target_cell = if on_map {
                                r as usize * width + c as usize
                            } else {
                                cell
                            };
                            let next_cell = if on_map && free[target_cell] {
                                target_cell
                            } else {
                                cell
                            };
                            let cost = usize::from(next_cell != cell);
                            let next_mask = mask | mask_of(next_cell, action as u8);
                            let y = node(next_cell, action as u8, next_mask);
                            if d + cost < dist[y] {
                                dist[y] = d + cost;
                                changed = true;
                            }
                        }
                    }
                }
            }
            if !changed {
                break;
            }
        }
        (0..width * height * 4)
            .map(|state| dist[(state << k) | full])
            .filter(|&d| d != usize::MAX)
            .min()
    }

    #[test]
    fn shortest_tour_matches_a_brute_force_over_visited_masks_on_random_small_grids() {
        let mut rng = ChaCha8Rng::seed_from_u64(2018);
        let (width, height) = (5, 4);
        let mut reachable = 0;
        for trial in 0..300 {
            let free: Vec<bool> = (0..width * height).map(|_| rng.random_bool(0.75)).collect();
            let free_cells: Vec<usize> = (0..width * height).filter(|&c| free[c]).collect();
            if free_cells.is_empty() {
                continue;
            }
            let start = (
                free_cells[rng.random_range(0..free_cells.len())],
                rng.random_range(0..4u8),
            );
            let k = rng.random_range(2..=3);
            let targets: Vec<Vec<(usize, u8)>> = (0..k)
                .map(|_| {
                    (0..rng.random_range(1..=3))
                        .map(|_| (rng.random_range(0..width * height), rng.random_range(0..4u8)))
                        .collect()
                })
                .collect();
            let tour = shortest_tour(width, height, &free, start, &targets);
            let expected = brute_force_tour(width, height, &free, start, &targets);
            assert_eq!(tour.as_ref().map(|t| t.cells), expected, "trial {trial}");
            if let Some(tour) = tour {
                reachable += 1;
                // The reported order achieves the reported length.
                let ordered: Vec<_> = tour.order.iter().map(|&t| targets[t].clone()).collect();
                let alone = shortest_tour(width, height, &free, start, &ordered[..1])
                    .unwrap()
                    .cells;
                assert!(alone <= tour.cells);
                let mut sorted = tour.order.clone();
                sorted.sort_unstable();
                assert_eq!(sorted, (0..k).collect::<Vec<_>>(), "trial {trial}");
                assert_eq!(
                    fixed_order_length(width, height, &free, start, &ordered),
                    Some(tour.cells)
                );
            }
        }
        assert!(reachable > 50, "only {reachable} trials had a tour");
    }

    /// Independent length of one fixed order: Bellman–Ford over (state, targets seen so far),
    /// advancing the count whenever the state is a viewpoint of the next target.
    fn fixed_order_length(
        width: usize,
        height: usize,
        free: &[bool],
        start: (usize, u8),
        ordered: &[Vec<(usize, u8)>],
    ) -> Option<usize> {
        let k = ordered.len();
        let advance = |mut seen: usize, state: (usize, u8)| {
            while seen < k && ordered[seen].contains(&state) {
                seen += 1;
            }
            seen
        };
        let grid = Grid::new(width, height, free);
        let node = |state: usize, seen: usize| state * (k + 1) + seen;
        let mut dist = vec![usize::MAX; width * height * 4 * (k + 1)];
        dist[node(grid.state(start), advance(0, start))] = 0;
        let mut changed = true;
        while changed {
            changed = false;
            for x in 0..width * height * 4 {
                for seen in 0..=k {
                    let d = dist[node(x, seen)];
                    if d == usize::MAX {
                        continue;
                    }
                    for a in 0..4u8 {
                        let next = grid.step(x / 4, a);
                        let y = node(next * 4 + a as usize, advance(seen, (next, a)));
                        let cost = usize::from(next != x / 4);
                        if d + cost < dist[y] {
                            dist[y] = d + cost;
                            changed = true;
                        }
                    }
                }
            }
        }
        (0..width * height * 4)
            .map(|x| dist[node(x, k)])
            .filter(|&d| d != usize::MAX)
            .min()
    }

    #[test]
    fn shortest_tour_picks_the_cheaper_order_in_a_corridor() {
        // 0 1 2 3 4 5 6 7 8, start at 3: target 0 at cell 0, target 1 at cell 5, target 2 at 8.
        // Orders: 0,1,2: 3 + 5 + 3 = 11; 1,0,2: 2 + 5 + 8 = 15; 1,2,0: 2 + 3 + 8 = 13;
        // 2,… ≥ 5 + 8 = 13. Best 0,1,2 with 11.
        let (width, height, free) = parse_free(&["........."]);
        let targets = [all_headings(0), all_headings(5), all_headings(8)];
        let tour = shortest_tour(width, height, &free, (3, 0), &targets).unwrap();
        assert_eq!(
            tour,
            TourLength {
                cells: 11,
                order: vec![0, 1, 2]
            }
        );
        // With the far target moved next to the start, going right first wins: 1, 2, 0 (2 + 1
        // + 4) and 2, 1, 0 (1 + 1 + 5) both take 7 moves, and the smaller order is reported.
        let targets = [all_headings(0), all_headings(5), all_headings(4)];
        let tour = shortest_tour(width, height, &free, (3, 0), &targets).unwrap();
        assert_eq!(
            tour,
            TourLength {
                cells: 7,
                order: vec![1, 2, 0]
            }
        );
    }

    #[test]
    fn turning_in_place_against_a_wall_costs_nothing() {
        // The robot in the top-left corner facing forward (into the edge of the map).
        let (width, height, free) = parse_free(&["..", ".."]);
        // Facing left (a blocked move: a turn) costs 0.
        let tour = shortest_tour(width, height, &free, (0, 0), &[vec![(0, 2)]]).unwrap();
        assert_eq!(
            tour,
            TourLength {
                cells: 0,
                order: vec![0]
            }
        );
        // Facing right at the corner needs a cell to its left: off the map, so never.
        assert_eq!(shortest_tour(width, height, &free, (0, 0), &[vec![(0, 3)]]), None);
        // Facing backward at cell 2 (the bottom edge): move down (1), then bump it again (0).
        let tour = shortest_tour(width, height, &free, (0, 0), &[vec![(2, 1)]]).unwrap();
        assert_eq!(tour.cells, 1);
        // Against an interior wall: at cell 0 of ".#" the right move is blocked: a turn.
        let (width, height, free) = parse_free(&[".#"]);
        let tour = shortest_tour(width, height, &free, (0, 0), &[vec![(0, 3)]]).unwrap();
        assert_eq!(tour.cells, 0);
        let d = distances_from(width, height, &free, (0, 0));
        assert_eq!(&d[0..4], &[0, 0, 0, 0]);
        assert!(d[4..8].iter().all(|&x| x == UNREACHABLE));
    }

    #[test]
    fn a_target_seen_from_the_start_costs_nothing_and_no_target_is_an_empty_tour() {
        // 0 1 2
        // 3 4 5   the robot at cell 1 facing forward (the top edge).
        let (width, height, free) = parse_free(&["...", "..."]);
        // Target 0 is seen from the start state; target 1 from cell 5 facing backward (the
        // bottom edge): 1 → 2 → 5 arrives facing backward, 2 moves. Target 1 first would cost
        // 2, then 5 → 4 and a bump backward for (4, 1): 3.
        let targets = [vec![(4, 1), (1, 0)], vec![(5, 1)]];
        let tour = shortest_tour(width, height, &free, (1, 0), &targets).unwrap();
        assert_eq!(
            tour,
            TourLength {
                cells: 2,
                order: vec![0, 1]
            }
        );
        let tour = shortest_tour(width, height, &free, (1, 0), &targets[..1]).unwrap();
        assert_eq!(
            tour,
            TourLength {
                cells: 0,
                order: vec![0]
            }
        );
        assert_eq!(
            shortest_tour(width, height, &free, (1, 0), &[]),
            Some(TourLength {
                cells: 0,
                order: vec![]
            })
        );
    }

    #[test]
    fn an_unreachable_or_empty_target_gives_none() {
        // The right room (cells 3, 7) is walled off from the left one.
        let (width, height, free) = parse_free(&["..#.", "..#."]);
        assert_eq!(
            shortest_tour(width, height, &free, (0, 1), &[all_headings(1), all_headings(3)]),
            None
        );
        assert_eq!(
            shortest_tour(width, height, &free, (0, 1), &[all_headings(2)]),
            None
        ); // a wall
        assert_eq!(
            shortest_tour(width, height, &free, (0, 1), &[all_headings(1), vec![]]),
            None
        );
        let tour = shortest_tour(width, height, &free, (0, 1), &[all_headings(5)]).unwrap();
        assert_eq!(tour.cells, 2);
    }

    #[test]
    fn distances_from_counts_cell_changes_only() {
        // 3 × 3 with the centre blocked; from the top-left corner facing forward.
        let (width, height, free) = parse_free(&["...", ".#.", "..."]);
        let d = distances_from(width, height, &free, (0, 0));
        // Every state at a free cell is reached in the cell's ring distance (0 … 4), or
        // unreachable when it needs arriving from a cell that is not there.
        let cell_distance = [0, 1, 2, 1, u32::MAX, 3, 2, 3, 4];
        for cell in 0..9 {
            let best = d[cell * 4..cell * 4 + 4].iter().copied().min().unwrap();
            assert_eq!(best, cell_distance[cell], "cell {cell}");
        }
        assert_eq!(d[8 * 4 + 1], 4); // arriving at the corner from above, facing backward
        assert_eq!(d[8 * 4 + 3], 4); // or from the left, facing right
        // Facing forward (or left) at the corner needs arriving from below (or the right):
        // off the map, and the move itself is free, so no turn in place either.
        assert_eq!(d[8 * 4], UNREACHABLE);
        assert_eq!(d[8 * 4 + 2], UNREACHABLE);
    }

    #[test]
    #[should_panic(expected = "at most 4")]
    fn more_than_four_targets_panics() {
        let targets = vec![all_headings(0); 5];
        shortest_tour(1, 1, &[true], (0, 0), &targets);
    }

    // ---- frontiers ----------------------------------------------------------------------

    /// Legend: `#` wall (never observed), `?` free and unobserved, `.` free and observed,
    /// `F` free and observed and expected to be a frontier cell.
    const SIX_BY_FIVE: [&str; 5] = [
        "...F??", //
        ".##F?#", //
        "..F?#?", //
        ".#.F??", //
        "....F?", //
    ];

    /// Parses a frontier picture into (width, height, free, observed, expected frontier).
    fn parse_frontier_map(rows: &[&str]) -> (usize, usize, Vec<bool>, Vec<bool>, Vec<bool>) {
        let (width, height, free) = parse_free(rows);
        let cells = || rows.iter().flat_map(|r| r.bytes());
        let observed = cells().map(|b| b == b'.' || b == b'F').collect();
        let expected = cells().map(|b| b == b'F').collect();
        (width, height, free, observed, expected)
    }

    #[test]
    fn frontier_cells_match_a_hand_made_picture() {
        let (width, height, free, observed, expected) = parse_frontier_map(&SIX_BY_FIVE);
        assert_eq!(frontier_cells(width, height, &free, &observed), expected);
        let listed: Vec<usize> = (0..width * height).filter(|&c| expected[c]).collect();
        assert_eq!(listed, vec![3, 9, 14, 21, 28]);
    }

    #[test]
    fn an_unobserved_wall_makes_no_frontier() {
        // Cell 0 observed, cell 1 an unobserved wall, cell 2 unobserved free: no frontier.
        let f = frontier_cells(3, 1, &[true, false, true], &[true, false, false]);
        assert_eq!(f, vec![false; 3]);
    }

    #[test]
    fn nearest_frontier_breaks_ties_by_cell_then_action() {
        let (width, height, free, observed, _) = parse_frontier_map(&SIX_BY_FIVE);
        let step = |from| nearest_frontier_step(width, height, &free, &observed, from);
        // From the bottom-left corner (cell 24) cells 14, 21 and 28 are all 4 moves away:
        // the goal is 14, reached first by forward (to 18) or right (to 25): forward, 0.
        assert_eq!(step(24), Some((14, 0)));
        // From the top-left corner: cell 3 is 3 moves right, cell 14 is 4 away.
        assert_eq!(step(0), Some((3, 3)));
        // From cell 20 (row 3, col 2): cells 14 and 21 are 1 move away: 14, forward.
        assert_eq!(step(20), Some((14, 0)));
        // From cell 26 (row 4, col 2): 14 (via 20) and 21, 28 (via 27) are 2 moves away:
        // goal 14, via forward.
        assert_eq!(step(26), Some((14, 0)));
        // On a frontier cell: stay and face the lowest unobserved free neighbour.
        assert_eq!(step(21), Some((21, 0))); // 15 above and 22 to the right are unobserved
        assert_eq!(step(14), Some((14, 3)));
    }

    #[test]
    fn nearest_frontier_step_agrees_with_brute_force_distances() {
        let (width, height, free, observed, expected) = parse_frontier_map(&SIX_BY_FIVE);
        let grid = Grid::new(width, height, &free);
        for from in (0..width * height).filter(|&c| free[c] && observed[c]) {
            let (goal, action) = nearest_frontier_step(width, height, &free, &observed, from).unwrap();
            let d = grid.cell_distances(from);
            let nearest = (0..width * height)
                .filter(|&c| expected[c])
                .map(|c| d[c])
                .min()
                .unwrap();
            assert_eq!(d[goal], nearest, "from {from}");
            assert!(expected[goal]);
            if goal != from {
                let next = grid.step(from, action);
                assert_ne!(next, from);
                assert_eq!(grid.cell_distances(goal)[next] + 1, nearest, "from {from}");
            }
        }
    }

    #[test]
    fn no_frontier_when_everything_reachable_is_observed() {
        let (width, height, free) = parse_free(&["..#", ".##", "..."]);
        let observed = vec![true; width * height];
        assert_eq!(frontier_cells(width, height, &free, &observed), vec![false; 9]);
        assert_eq!(nearest_frontier_step(width, height, &free, &observed, 0), None);
        // A frontier behind a wall is no help either.
        let (width, height, free) = parse_free(&[".#.."]);
        let observed = [true, false, true, false];
        assert!(frontier_cells(width, height, &free, &observed)[2]);
        assert_eq!(nearest_frontier_step(width, height, &free, &observed, 0), None);
    }
}
