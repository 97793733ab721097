//! # The policy stage
//!
//! Builds the reward R = ωᵀφ (eq. 4.3–4.4) from the basis and weights learned offline
//! (`sarex learn reward`: `lfd`, `projection` or `maxent`), solves the grid MDP by value
//! iteration warm-started from the previous decision's values, and commands the greedy
//! action of the robot's cell (method.md §4). Baselines, on the same basis (method.md §6):
//! - `greedy`: head for the arg-max of the first value map along a shortest path;
//! - `frontier`: head for the nearest frontier cell, a free cell looked at next to a free
//!   cell not looked at (Yamauchi 1997), read off the basis's looked-at cells;
//! - `random`: a random walk, seeded by the run's seed;
//! - `oracle`: knows the world (regenerated from the run's seed and the sensor's world
//!   parameters, which its own `world_*`, `resolution_m` and `drop_probability` must repeat)
//!   and moves along the shortest tour to viewpoints of the open targets that are there; it
//!   ends the episode when every open target left is one the world does not hold. The SPL
//!   upper bound, and a check of the metric.
//!
//! Weights are matched to the basis by role: the file's `value_*` weights apply to the value
//! maps in order, `explore` to the exploration function and its `clearance_*` weights to the
//! clearances in order; a basis with more value maps or clearances than the file uses the mean
//! weight of that role for the extra ones, and an exploration function the file has no weight
//! for gets 0.

pub mod kind;

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarex_core::generate::vocabulary::Vocabulary;
use sarex_core::generate::world::{World, WorldSpec};
use sarex_core::mdp::{
    AUTO_PARALLEL_MIN_CELLS, Action, GridMdp, NUM_ACTIONS, Order, SolveError, Stopping, Threads,
    ValueIteration, coarse_start, greedy_action, greedy_policy,
};
use sarex_core::search::metrics;
use sarex_core::search::visibility::{self, GridGeometry, ViewModel};
use sarex_ipc_types::{
    BasisMaps, MAX_TARGETS, NO_ACTION, RobotPose, STATUS_DONE, STATUS_IDLE, STATUS_MOVING, ValueGrid,
};
use sarex_stage_runtime::{Flow, Runtime, RuntimeError, StageConfig};
use serde::Deserialize;

/// How the action is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Weights from LfD-IRL.
    Lfd,
    /// Weights from the projection method.
    Projection,
    /// Weights from maximum-entropy IRL.
    Maxent,
    /// No MDP: a shortest path to the arg-max of the first value map.
    Greedy,
    /// No MDP: a shortest path to the nearest frontier cell (Yamauchi 1997).
    Frontier,
    /// A seeded random walk.
    Random,
    /// The shortest tour to viewpoints of the true targets (knows the world).
    Oracle,
}

impl Method {
    /// Whether the method needs a weights file.
    pub fn needs_weights(self) -> bool {
        matches!(self, Method::Lfd | Method::Projection | Method::Maxent)
    }
}

/// The stage's parameters.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// The method.
    pub method: Method,
    /// The weights file (`sarex learn reward`), relative to the pipeline file; unused by
    /// `greedy`.
    pub weights: Option<String>,
    /// Discount γ.
    pub gamma: f64,
    /// Slip probability of the motion model.
    pub slip: f64,
    /// Value-iteration accuracy epsilon.
    pub epsilon: f64,
    /// Value iteration's stopping test: `sup` (the change's largest magnitude, pymdptoolbox's;
    /// the default) or `span` (its spread: after a small change of the reward the fewer
    /// sweeps, but with the changed-cells order a longer tail on large maps: `sarex bench
    /// decide`). Both give an epsilon-optimal policy.
    pub stopping: Stopping,
    /// Which cells value iteration sweeps: `jacobi` (every cell, every sweep) or `changed`
    /// (between full sweeps, only the cells whose inputs changed, in place; on maps of 128
    /// rows or more in bands of rows that `solve_threads` share).
    pub order: Order,
    /// Threads for value iteration's sweeps (the full ones, and the `changed` order's bands)
    /// and the grid's greedy policy, on a pool of the stage's own, on maps of at least
    /// [`AUTO_PARALLEL_MIN_CELLS`] cells (smaller
    /// ones stay on one thread). The decisions and values do not depend on the number.
    pub solve_threads: usize,
    /// A decision's time budget (ms) from its start, 0 for none (the default): a
    /// solve that has not met the stopping test by then stops after the sweep under way, the
    /// action is the greedy action of the values reached ([`Decision::settled`] false), and the
    /// solve goes on after the action ([`Policy::refine`], in the stage while no new input is
    /// waiting), so the next decision starts from values that met the test, or from as far as
    /// the solve got. For realtime pipelines: it bounds the decision's
    /// latency on the frames where the reward changes everywhere, at the price of an action
    /// from values not yet within epsilon (`sarex bench decide` counts how often that action
    /// differs). With a budget, decisions depend on the machine's speed, so a lockstep episode
    /// is no longer the same on every machine: lockstep files leave it 0.
    pub budget_ms: f64,
    /// `oracle`: the sensor's world width (cells).
    pub world_width: usize,
    /// `oracle`: the sensor's world height (cells).
    pub world_height: usize,
    /// `oracle`: the sensor's cell side (m).
    pub resolution_m: f64,
    /// `oracle`: the sensor's probability of leaving a needed object out.
    pub drop_probability: f64,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            method: Method::Lfd,
            weights: None,
            gamma: 0.95,
            slip: 0.1,
            epsilon: 0.01,
            stopping: Stopping::Sup,
            order: Order::Changed,
            solve_threads: 2,
            budget_ms: 0.0,
            world_width: 64,
            world_height: 64,
            resolution_m: 0.125,
            drop_probability: 0.0,
        }
    }
}

#[derive(Debug, Deserialize)]
struct WeightsFile {
    names: Vec<String>,
    weights: Vec<f64>,
}

/// Weights split by role.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// For the value maps, in order.
    pub values: Vec<f64>,
    /// For the exploration function, if the file has one.
    pub explore: Option<f64>,
    /// For the clearances, in order.
    pub clearances: Vec<f64>,
}

impl Weights {
    /// Parses a `weights.json` document.
    pub fn from_json(text: &str) -> Result<Weights, String> {
        let file: WeightsFile = serde_json::from_str(text).map_err(|e| e.to_string())?;
        if file.names.len() != file.weights.len() || file.weights.iter().any(|w| !w.is_finite()) {
            return Err("`names` and `weights` must have the same length and finite weights".into());
        }
        let pick = |prefix: &str| -> Vec<f64> {
            file.names
                .iter()
                .zip(&file.weights)
                .filter(|(n, _)| n.starts_with(prefix))
                .map(|(_, &w)| w)
                .collect()
        };
        Ok(Weights {
            values: pick("value_"),
            explore: pick("explore").first().copied(),
            clearances: pick("clearance_"),
        })
    }

    /// The weight vector for a basis of `k` value maps, `e` exploration functions and `h`
    /// clearances.
    pub fn for_basis(&self, k: usize, e: usize, h: usize) -> Vec<f64> {
        let fill = |w: &[f64], n: usize| -> Vec<f64> {
            let mean = if w.is_empty() {
                0.0
            } else {
                w.iter().sum::<f64>() / w.len() as f64
            };
            (0..n).map(|i| w.get(i).copied().unwrap_or(mean)).collect()
        };
        let mut out = fill(&self.values, k);
        out.extend((0..e).map(|_| self.explore.unwrap_or(0.0)));
        out.extend(fill(&self.clearances, h));
        out
    }
}

/// The smallest map whose first solve (no warm start) starts from a coarse grid's values
/// ([`coarse_start`]) rather than from 0: at 512² that halves the first decision's sweeps
/// (`sarex bench decide`); on smaller maps a cold solve takes a few milliseconds.
pub const COARSE_START_MIN_CELLS: usize = 1 << 15;

/// The start of a solve that has no warm start, as the stage makes it: [`coarse_start`] on
/// maps of [`COARSE_START_MIN_CELLS`] and more, `None` (from 0) below.
///
/// # Errors
/// As [`coarse_start`].
pub fn first_start(
    mdp: &GridMdp,
    reward: &[f64],
    solver: &ValueIteration,
) -> Result<Option<Vec<f64>>, SolveError> {
    if mdp.num_cells() >= COARSE_START_MIN_CELLS {
        coarse_start(mdp, reward, solver).map(Some)
    } else {
        Ok(None)
    }
}

/// The start of a decision's solve, as the stage makes it, from the last decision's values
/// (`last`) and whether that decision had the same search targets (`same_targets`, the
/// basis's value maps for the same classes in the same order): a warm start from the last
/// values while the targets stay; when they change (a target found, declared absent or newly
/// chosen) the reward changes at every cell by as much as a whole value map, and the last
/// values are a start no better than a cold one, so [`first_start`] is taken where it is the
/// coarse grid's (at 512² the frame a target is found took 102 whole sweeps from the last
/// values, 40 from the coarse start: `sarex bench decide`); below [`COARSE_START_MIN_CELLS`]
/// the last values still.
///
/// # Errors
/// As [`coarse_start`].
pub fn decision_start(
    mdp: &GridMdp,
    reward: &[f64],
    solver: &ValueIteration,
    last: Option<Vec<f64>>,
    same_targets: bool,
) -> Result<Option<Vec<f64>>, SolveError> {
    match last {
        Some(values) if same_targets => Ok(Some(values)),
        last => Ok(first_start(mdp, reward, solver)?.or(last)),
    }
}

/// The basis's search targets: the class of each value map, in the basis's order.
pub fn value_targets(basis: &BasisMaps) -> &[u16] {
    &basis.targets[..usize::from(basis.num_values).min(basis.targets.len())]
}

/// The decision maker (the stage's algorithm, without IPC).
#[derive(Debug)]
pub struct Policy {
    method: Method,
    weights: Option<Weights>,
    gamma: f64,
    slip: f64,
    solver: ValueIteration,
    last: Option<Solved>,
    /// The last decision's MDP, used again while the map is the same, and the basis's
    /// `blocked` bytes it was built from (compared as bytes: a memcmp, not a loop per cell).
    mdp: Option<GridMdp>,
    mdp_blocked: Vec<u8>,
    rng: ChaCha8Rng,
    truth: Option<Truth>,
    /// The robot's heading (action index) at the last step.
    heading: u8,
    /// The oracle's viewpoint states it stood in without detecting the target (a viewpoint
    /// from which the detector missed is not tried again).
    tried: std::collections::HashSet<(usize, u8)>,
    /// `solve_threads`, and their pool once a map large enough has been seen.
    solve_threads: usize,
    pool: Option<rayon::ThreadPool>,
    /// `budget_ms`, if not 0.
    budget: Option<Duration>,
    /// The solver's second value buffer, kept between decisions (megabytes at 512², which
    /// allocated anew each frame were page faults each frame; the reward's buffer goes round
    /// through [`Solved`]).
    spare_values: Vec<f64>,
}

/// What the oracle knows: where each object of the world is.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// (class id, planar position (m)) of every object.
    pub objects: Vec<(usize, [f64; 2])>,
    /// The look whose viewpoints the oracle heads for.
    pub view: ViewModel,
    /// Half the camera's horizontal field of view (rad).
    pub half_fov_rad: f64,
    /// Cell side (m) of the world's grid (origin at its corner).
    pub resolution_m: f64,
    /// Cells that block the camera's line of sight: walls (furniture is lower than the camera).
    pub opaque: Vec<bool>,
}

impl Truth {
    /// The objects of the household world the sensor bridge simulates for `seed` with these
    /// world parameters (as [`World::generate`] with complete concepts).
    pub fn household(
        params: &Params,
        seed: u64,
        view: ViewModel,
        half_fov_rad: f64,
    ) -> Result<Truth, String> {
        let spec = WorldSpec::complete(
            params.world_width,
            params.world_height,
            params.resolution_m,
            params.drop_probability,
        );
        let world = World::generate(&Vocabulary::household(), &spec, seed).map_err(|e| e.to_string())?;
        let mut opaque = world.occupied.clone();
        for f in &world.furniture {
            let [c0, r0, c1, r1] = f.cells;
            for row in r0..r1.min(world.height) {
                for col in c0..c1.min(world.width) {
                    opaque[row * world.width + col] = false;
                }
            }
        }
        Ok(Truth {
            opaque,
            objects: world
                .objects
                .iter()
                .map(|o| (o.class, [o.position[0], o.position[1]]))
                .collect(),
            view,
            half_fov_rad,
            resolution_m: params.resolution_m,
        })
    }

    /// Whether the world holds an object of `class`.
    pub fn holds(&self, class: usize) -> bool {
        self.objects.iter().any(|&(c, _)| c == class)
    }
}

/// V and the greedy policy over the whole grid, as of the last decision (what the stage
/// publishes on its `values` output).
#[derive(Debug, Clone, PartialEq)]
pub struct Solved {
    /// Width (cells).
    pub width: u32,
    /// Height (cells).
    pub height: u32,
    /// V(s) per cell, row-major (0 at blocked cells); for `greedy`, −(shortest-path steps to
    /// the goal), 0 where the goal cannot be reached.
    pub values: Vec<f64>,
    /// The greedy action index per cell, −1 at blocked cells (and, for `greedy`, where the
    /// goal cannot be reached).
    pub policy: Vec<i8>,
    /// The reward V was solved for (a learned method's; empty for `greedy`): the grid's
    /// policy is derived from it after the decision, a cut solve goes on with it, and the
    /// next decision fills its buffer anew.
    reward: Vec<f64>,
    /// Whether `policy` is that of `values` (a learned method decides from the robot's cell
    /// alone; [`Policy::last_solution`] derives the rest).
    policy_derived: bool,
    /// Whether `values` met the stopping test.
    settled: bool,
    /// The search targets of the basis `values` were solved for ([`value_targets`]).
    targets: Vec<u16>,
}

/// One decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The action.
    pub action: Action,
    /// V of the robot's cell.
    pub expected_value: f64,
    /// Value-iteration sweeps (0 for greedy).
    pub sweeps: usize,
    /// The method ends the episode (the oracle, when no open target is in the world).
    pub finished: bool,
    /// The values the action comes from met the stopping test (false: the solve was cut at
    /// the `budget_ms`; true for the methods that do not solve).
    pub settled: bool,
}

impl Decision {
    fn plain(action: Action) -> Decision {
        Decision {
            action,
            expected_value: 0.0,
            sweeps: 0,
            finished: false,
            settled: true,
        }
    }
}

impl Policy {
    /// A policy; `weights` is required by the learned methods, `seed` seeds the random walk.
    pub fn new(params: &Params, weights: Option<Weights>, seed: u64) -> Result<Policy, String> {
        if params.method.needs_weights() && weights.is_none() {
            return Err(format!("method {:?} needs a weights file", params.method));
        }
        Ok(Policy {
            method: params.method,
            weights,
            gamma: params.gamma,
            slip: params.slip,
            solver: ValueIteration {
                epsilon: params.epsilon,
                max_iterations: 100_000,
                threads: Threads::Auto,
                stopping: params.stopping,
                order: params.order,
            },
            last: None,
            mdp: None,
            mdp_blocked: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x7a11),
            truth: None,
            heading: 0,
            tried: std::collections::HashSet::new(),
            solve_threads: params.solve_threads.max(1),
            pool: None,
            // (a budget too long for a Duration is no limit)
            budget: (params.budget_ms > 0.0)
                .then(|| Duration::try_from_secs_f64(params.budget_ms / 1e3).ok())
                .flatten(),
            spare_values: Vec::new(),
        })
    }

    /// Gives the oracle its knowledge of the world.
    pub fn with_truth(mut self, truth: Truth) -> Policy {
        self.truth = Some(truth);
        self
    }

    /// V and the greedy policy of the last decision, if there was one (the policy over the
    /// grid is derived here, after the decision, for a learned method).
    pub fn last_solution(&mut self) -> Option<&Solved> {
        if let (Some(solved), Some(mdp)) = (self.last.as_mut(), self.mdp.as_ref())
            && !solved.policy_derived
        {
            let (reward, values) = (&solved.reward, &solved.values);
            solved.policy = on_pool(solve_pool(&self.pool, mdp), || greedy_policy(mdp, reward, values))
                .unwrap_or_default();
            solved.policy_derived = true;
        }
        self.last.as_ref()
    }

    /// Whether the last decision's solve was cut at the budget and has not met the stopping
    /// test since: [`Policy::refine`] has work to do. (Without a budget a solve that stopped
    /// unsettled reached the solver's sweep limit, which going on would not mend.)
    pub fn unsettled(&self) -> bool {
        self.budget.is_some() && self.last.as_ref().is_some_and(|s| !s.settled)
    }

    /// Goes on with the last decision's solve if it was cut at the budget, for about `slice`
    /// (at least one sweep, as a decision's solve: the same reward, from the values reached);
    /// returns the sweeps done and whether the values now meet the stopping test. The
    /// decision's action stays what it was; the next decision starts from these values, and
    /// the grid's policy ([`Policy::last_solution`]) is derived from them. With nothing to go
    /// on with, `(0, true)`; a slice longer than the clock holds (`Duration::MAX`) solves on to
    /// the test.
    ///
    /// # Errors
    /// As [`Policy::decide`] (the solver refused its input); the last solution is then dropped
    /// and the next decision starts afresh.
    pub fn refine(&mut self, slice: Duration) -> Result<(usize, bool), String> {
        if !self.unsettled() {
            return Ok((0, true));
        }
        let (Some(solved), Some(mdp)) = (self.last.as_mut(), self.mdp.as_ref()) else {
            return Ok((0, true));
        };
        let deadline = Instant::now().checked_add(slice);
        let start = std::mem::take(&mut solved.values);
        let spare = std::mem::take(&mut self.spare_values);
        let (solver, reward) = (&self.solver, &solved.reward);
        let result = on_pool(solve_pool(&self.pool, mdp), || {
            solver.solve_values_until(mdp, reward, Some(start), spare, deadline)
        });
        match result {
            Ok((solution, spare)) => {
                self.spare_values = spare;
                solved.values = solution.values;
                solved.settled = solution.converged;
                solved.policy_derived = false;
                Ok((solution.iterations, solution.converged))
            }
            Err(e) => {
                self.last = None;
                Err(e.to_string())
            }
        }
    }

    /// Builds the solver's thread pool the first time a map is large enough to use it.
    fn prepare_pool(&mut self, cells: usize) -> Result<(), String> {
        if self.pool.is_none() && self.solve_threads > 1 && cells >= AUTO_PARALLEL_MIN_CELLS {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(self.solve_threads)
                .thread_name(|i| format!("solve-{i}"))
                .build()
                .map_err(|e| format!("solve threads: {e}"))?;
            self.pool = Some(pool);
        }
        Ok(())
    }

    /// R = ωᵀφ over the basis's cells (eq. 4.3–4.4): the learned methods' reward, 0 everywhere
    /// for the others.
    pub fn reward(&self, basis: &BasisMaps) -> Vec<f64> {
        let mut reward = Vec::new();
        self.fill_reward(basis, &mut reward);
        reward
    }

    /// [`Policy::reward`] into `reward` (resized to the basis's cells).
    fn fill_reward(&self, basis: &BasisMaps, reward: &mut Vec<f64>) {
        let cells = basis.width as usize * basis.height as usize;
        let weights = self
            .weights
            .as_ref()
            .map(|wt| {
                wt.for_basis(
                    usize::from(basis.num_values),
                    usize::from(basis.num_explore),
                    usize::from(basis.num_costmaps),
                )
            })
            .unwrap_or_default();
        reward.clear();
        reward.resize(cells, 0.0);
        // A block of the reward at a time, every feature added to it in order (each cell's sum
        // is the same, term by term; the block stays in L1 rather than 2 MB at 512² being
        // read and written once per feature).
        // (in AVX2 where the CPU has it: the same multiply and add per cell, four at a time)
        const BLOCK: usize = 2048;
        sarex_core::simd::wide(
            #[inline(always)]
            || {
                for (start, out) in (0..cells).step_by(BLOCK).zip(reward.chunks_mut(BLOCK)) {
                    let end = start + out.len();
                    for (feature, &wk) in basis.features[..basis.len()].iter().zip(&weights) {
                        for (r, &f) in out.iter_mut().zip(&feature[start..end]) {
                            *r += wk * f64::from(f);
                        }
                    }
                }
            },
        );
    }

    /// Decides the action at `cell` given the basis.
    pub fn decide(&mut self, basis: &BasisMaps, cell: usize) -> Result<Decision, String> {
        let deadline = self.budget.and_then(|b| Instant::now().checked_add(b));
        let (w, h) = (basis.width as usize, basis.height as usize);
        let cells = w * h;
        if cell >= cells {
            return Err(format!("robot cell {cell} is outside the {w} x {h} map"));
        }
        if basis.blocked[cell] != 0 {
            return Err(format!("robot cell {cell} is blocked"));
        }
        let same_map = self
            .mdp
            .as_ref()
            .is_some_and(|m| m.width() == w && m.height() == h)
            && self.mdp_blocked[..] == basis.blocked[..cells];
        if !same_map {
            let blocked = basis.blocked[..cells].iter().map(|&b| b != 0).collect();
            self.mdp = Some(GridMdp::new(w, h, blocked, self.gamma, self.slip).map_err(|e| e.to_string())?);
            self.mdp_blocked.clear();
            self.mdp_blocked.extend_from_slice(&basis.blocked[..cells]);
        }
        self.prepare_pool(cells)?;
        let mdp = self.mdp.take().ok_or("no MDP")?;
        let decision = self.decide_on(&mdp, basis, cell, deadline);
        self.mdp = Some(mdp);
        decision
    }

    /// [`Policy::decide`] on the basis's MDP.
    fn decide_on(
        &mut self,
        mdp: &GridMdp,
        basis: &BasisMaps,
        cell: usize,
        deadline: Option<Instant>,
    ) -> Result<Decision, String> {
        match self.method {
            Method::Greedy => {
                let (decision, solved) = greedy(mdp, basis, cell);
                self.last = solved;
                return Ok(decision);
            }
            Method::Frontier => {
                self.last = None;
                return self.frontier(mdp, basis, cell).map(Decision::plain);
            }
            Method::Random => {
                self.last = None;
                let action = self.random_action();
                return Ok(Decision::plain(action));
            }
            Method::Oracle => {
                self.last = None;
                if basis.num_values == 0 {
                    // (no target chosen yet: explore as frontier does)
                    return self.frontier(mdp, basis, cell).map(Decision::plain);
                }
                return self.oracle(mdp, basis, cell);
            }
            Method::Lfd | Method::Projection | Method::Maxent => {}
        }
        // (the last decision's buffers are this one's: its reward's, its values as the warm
        // start)
        let mut reward = (self.last.as_mut())
            .map(|s| std::mem::take(&mut s.reward))
            .unwrap_or_default();
        self.fill_reward(basis, &mut reward);
        // (and its targets' buffer this one's targets')
        let (last, same_targets, mut targets) = match self.last.take() {
            Some(s) if s.width == basis.width && s.height == basis.height => {
                let same_targets = s.targets == value_targets(basis);
                (Some(s.values), same_targets, s.targets)
            }
            _ => (None, false, Vec::new()),
        };
        targets.clear();
        targets.extend_from_slice(value_targets(basis));
        let spare = std::mem::take(&mut self.spare_values);
        let solver = &self.solver;
        let (solution, spare) = on_pool(solve_pool(&self.pool, mdp), || {
            let start = decision_start(mdp, &reward, solver, last, same_targets)?;
            solver.solve_values_until(mdp, &reward, start, spare, deadline)
        })
        .map_err(|e| e.to_string())?;
        self.spare_values = spare;
        // (the greedy action of the robot's cell alone: the grid's policy is derived after
        // the action has gone out, by `last_solution`)
        let action = greedy_action(mdp, &reward, &solution.values, cell).unwrap_or(Action::Forward);
        let decision = Decision {
            action,
            expected_value: solution.values[cell],
            sweeps: solution.iterations,
            finished: false,
            settled: solution.converged,
        };
        self.last = Some(Solved {
            width: basis.width,
            height: basis.height,
            values: solution.values,
            policy: Vec::new(),
            reward,
            policy_derived: false,
            settled: solution.converged,
            targets,
        });
        Ok(decision)
    }

    /// The stage's step: done when the basis says the episode is over (or the method ends
    /// it), idle while there is no basis function, else [`Policy::decide`]. Returns the
    /// action's status (`STATUS_*`) and the decision.
    pub fn step(&mut self, basis: &BasisMaps, pose: &RobotPose) -> Result<(u8, Decision), String> {
        self.heading = heading_of(pose.yaw_rad);
        let cell = pose.cell as usize;
        if basis.episode_done != 0 {
            return Ok((STATUS_DONE, Decision::plain(Action::Forward)));
        }
        if basis.is_empty() {
            return Ok((STATUS_IDLE, Decision::plain(Action::Forward)));
        }
        let decision = self.decide(basis, cell)?;
        let status = if decision.finished {
            STATUS_DONE
        } else {
            STATUS_MOVING
        };
        Ok((status, decision))
    }

    /// The first step towards the nearest frontier cell, read off the basis's looked-at
    /// cells; a random step when no frontier is left (or nothing was looked at yet).
    fn frontier(&mut self, mdp: &GridMdp, basis: &BasisMaps, cell: usize) -> Result<Action, String> {
        let cells = mdp.num_cells();
        let free: Vec<bool> = (0..cells).map(|s| !mdp.is_blocked(s)).collect();
        let observed: Vec<bool> = basis.looked[..cells].iter().map(|&l| l != 0).collect();
        Ok(
            metrics::nearest_frontier_step(mdp.width(), mdp.height(), &free, &observed, cell)
                .and_then(|(_, a)| Action::from_index(usize::from(a)))
                .unwrap_or_else(|| self.random_action()),
        )
    }

    fn random_action(&mut self) -> Action {
        Action::ALL[self.rng.random_range(0..NUM_ACTIONS)]
    }

    /// The oracle's step: of the four actions, the one whose intended successor state starts
    /// the shortest tour to viewpoints of the open targets the world holds (a move costs one
    /// cell, a blocked move turns in place for nothing), ties to the lowest index; finished
    /// when no open target is in the world.
    fn oracle(&mut self, mdp: &GridMdp, basis: &BasisMaps, cell: usize) -> Result<Decision, String> {
        let Some(truth) = self.truth.as_ref() else {
            return Err("`oracle` needs the world's truth".into());
        };
        let (w, h) = (mdp.width(), mdp.height());
        let free: Vec<bool> = (0..mdp.num_cells()).map(|s| !mdp.is_blocked(s)).collect();
        let grid = GridGeometry {
            width: w,
            height: h,
            resolution_m: truth.resolution_m,
            origin_m: [0.0, 0.0],
        };
        let targets: Vec<Vec<(usize, u8)>> = basis.targets[..usize::from(basis.num_values)]
            .iter()
            .filter_map(|&t| {
                let objects: Vec<[f64; 2]> = truth
                    .objects
                    .iter()
                    .filter(|&&(c, _)| c == usize::from(t))
                    .map(|&(_, p)| p)
                    .collect();
                (!objects.is_empty()).then(|| {
                    objects
                        .iter()
                        .flat_map(|&p| {
                            visibility::viewpoints(
                                &grid,
                                &free,
                                &truth.opaque,
                                p,
                                &truth.view,
                                truth.half_fov_rad,
                            )
                        })
                        .collect::<Vec<_>>()
                })
            })
            .take(metrics::MAX_TOUR_TARGETS)
            .collect();
        // No open target is in the world: the rest are absent, and the oracle knows it.
        if targets.is_empty() {
            return Ok(Decision {
                finished: true,
                ..Decision::plain(Action::Forward)
            });
        }
        // Standing in a viewpoint of a target still open: the detector missed it from here.
        let here = (cell, self.heading);
        if targets.iter().any(|vps| vps.contains(&here)) {
            self.tried.insert(here);
        }
        let targets: Vec<Vec<(usize, u8)>> = targets
            .into_iter()
            .map(|vps| {
                vps.into_iter()
                    .filter(|v| !self.tried.contains(v))
                    .collect::<Vec<_>>()
            })
            .filter(|vps| !vps.is_empty())
            .collect();
        if targets.is_empty() {
            // (every viewpoint of the present targets tried: look around as frontier does)
            return self.frontier(mdp, basis, cell).map(Decision::plain);
        }
        let best = Action::ALL
            .iter()
            .filter_map(|&a| {
                let next = mdp.successor(cell, a);
                let moved = usize::from(next != cell);
                let tour = metrics::shortest_tour(w, h, &free, (next, a.index() as u8), &targets)?;
                Some((moved + tour.cells, a.index(), a))
            })
            .min();
        match best {
            Some((_, _, a)) => Ok(Decision::plain(a)),
            // (every viewpoint left tried or out of reach: look around as frontier does)
            None => self.frontier(mdp, basis, cell).map(Decision::plain),
        }
    }
}

/// The pool a solve on `mdp` runs on: the stage's own when the map is large enough for
/// [`Threads::Auto`] to split the sweeps.
fn solve_pool<'a>(pool: &'a Option<rayon::ThreadPool>, mdp: &GridMdp) -> Option<&'a rayon::ThreadPool> {
    pool.as_ref()
        .filter(|_| mdp.num_cells() >= AUTO_PARALLEL_MIN_CELLS)
}

/// Runs `f` on `pool` (its rayon calls then use the pool's threads), or here without one.
fn on_pool<R: Send>(pool: Option<&rayon::ThreadPool>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(pool) => pool.install(f),
        None => f(),
    }
}

/// The grid heading (action index) whose yaw is nearest `yaw_rad`.
pub fn heading_of(yaw_rad: f64) -> u8 {
    Action::ALL
        .iter()
        .max_by(|a, b| {
            let c = |x: &Action| (visibility::heading_yaw(*x) - yaw_rad).cos();
            c(a).total_cmp(&c(b))
        })
        .map_or(0, |a| a.index() as u8)
}

/// Shortest path (4-connected, free cells) towards the arg-max of the first value map; the
/// action whose intended neighbour is closest to the goal, ties to the lowest index. Also
/// that rule's action and −(steps to the goal) for every cell.
fn greedy(mdp: &GridMdp, basis: &BasisMaps, cell: usize) -> (Decision, Option<Solved>) {
    let cells = mdp.num_cells();
    let goal = if basis.num_values > 0 {
        (0..cells).filter(|&s| !mdp.is_blocked(s)).max_by(|&a, &b| {
            basis.features[0][a]
                .total_cmp(&basis.features[0][b])
                .then(b.cmp(&a))
        })
    } else {
        None
    };
    let Some(goal) = goal else {
        return (Decision::plain(Action::Forward), None);
    };
    let mut distance = vec![usize::MAX; cells];
    let mut queue = VecDeque::from([goal]);
    distance[goal] = 0;
    while let Some(s) = queue.pop_front() {
        for a in Action::ALL {
            let n = mdp.successor(s, a);
            if n != s && distance[n] == usize::MAX {
                distance[n] = distance[s] + 1;
                queue.push_back(n);
            }
        }
    }
    let step = |s: usize| {
        (0..NUM_ACTIONS)
            .filter_map(Action::from_index)
            .min_by_key(|&a| (distance[mdp.successor(s, a)], a.index()))
    };
    let action = step(cell).unwrap_or(Action::Forward);
    let reachable = |s: usize| !mdp.is_blocked(s) && distance[s] != usize::MAX;
    let solved = Solved {
        width: basis.width,
        height: basis.height,
        values: (0..cells)
            .map(|s| if reachable(s) { -(distance[s] as f64) } else { 0.0 })
            .collect(),
        policy: (0..cells)
            .map(|s| match step(s) {
                Some(a) if reachable(s) => a.index() as i8,
                _ => -1,
            })
            .collect(),
        reward: Vec::new(),
        policy_derived: true,
        settled: true,
        targets: value_targets(basis).to_vec(),
    };
    let decision = Decision {
        expected_value: f64::from(basis.features[0][goal]),
        ..Decision::plain(action)
    };
    (decision, Some(solved))
}

/// Writes `solved` into a loaned [`ValueGrid`] (only the used cells).
fn fill_values(grid: &mut ValueGrid, solved: &Solved) {
    grid.width = solved.width;
    grid.height = solved.height;
    for (dst, &v) in grid.values.iter_mut().zip(&solved.values) {
        *dst = v as f32;
    }
    for (dst, &a) in grid.policy.iter_mut().zip(&solved.policy) {
        *dst = u8::try_from(a).unwrap_or(NO_ACTION);
    }
}

/// How long a cut solve goes on at a time between the stage's looks for a new input (at
/// least one sweep): what a basis arriving meanwhile waits at most, beyond a sweep.
pub const REFINE_SLICE: Duration = Duration::from_micros(500);

/// Runs the stage: one action per basis, for the robot's pose of the same frame; a decision
/// cut at the budget is solved on after its action while no new basis is waiting.
pub fn run(config: StageConfig) -> Result<(), RuntimeError> {
    let params: Params = config.params()?;
    let weights = match &params.weights {
        Some(path) if params.method.needs_weights() => {
            let path = config.resolve(path);
            let text = std::fs::read_to_string(&path)
                .map_err(|e| RuntimeError::Stage(format!("{}: {e}", path.display())))?;
            Some(
                Weights::from_json(&text)
                    .map_err(|e| RuntimeError::Stage(format!("{}: {e}", path.display())))?,
            )
        }
        _ => None,
    };
    let mut policy = Policy::new(&params, weights, config.seed).map_err(RuntimeError::Stage)?;
    if params.method == Method::Oracle {
        // (the sensor bridge's defaults: a 70° camera; the value map stage's look)
        let truth = Truth::household(&params, config.seed, ViewModel::default(), 35f64.to_radians())
            .map_err(RuntimeError::Stage)?;
        policy = policy.with_truth(truth);
    }
    let mut rt = Runtime::new(config)?;
    let mut basis_in = kind::BASIS.open(&mut rt)?;
    let mut pose_in = kind::POSE.open(&mut rt)?;
    let mut out = kind::ACTION.create(&mut rt)?;
    let mut values_out = kind::VALUES.create(&mut rt)?;
    let mut poses: VecDeque<(u64, RobotPose)> = VecDeque::new();
    let mut pending = None;
    let (mut decisions, mut cut, mut refined, mut refine_sweeps) = (0u64, 0u64, 0u64, 0u64);
    rt.run(Duration::from_millis(100), |rt| {
        while let Some(p) = pose_in.receive(rt)? {
            poses.push_back((p.header().frame, *p.payload()));
            if poses.len() > 16 {
                poses.pop_front();
            }
        }
        if let Some(b) = basis_in.latest(rt)? {
            pending = Some(b);
        }
        // (the pose of the basis's frame may not have arrived yet)
        let ready = pending.as_ref().and_then(|b| {
            let frame = b.header().frame;
            poses
                .iter()
                .find(|(f, _)| *f == frame)
                .map(|&(_, pose)| (b, pose))
        });
        // While nothing is to be decided, a cut solve goes on a slice at a time, so a new
        // input waits for one slice at most.
        let Some((basis, pose)) = ready else {
            if !policy.unsettled() {
                return Ok(Flow::Continue);
            }
            let (sweeps, settled) = policy.refine(REFINE_SLICE).map_err(RuntimeError::Stage)?;
            refine_sweeps += sweeps as u64;
            rt.set_summary("sweeps_after_action", refine_sweeps.into());
            if !settled {
                return Ok(Flow::Again);
            }
            refined += 1;
            rt.set_summary("cut_settled_after", refined.into());
            return Ok(Flow::Continue);
        };
        let stamp = basis.stamp();
        let b = basis.payload();
        let (status, decision) = policy.step(b, &pose).map_err(RuntimeError::Stage)?;
        let num_targets = usize::from(b.num_values).min(MAX_TARGETS);
        let targets = b.targets;
        out.publish(rt, &stamp, |cmd| {
            cmd.action = decision.action.index() as u8;
            cmd.status = status;
            cmd.num_targets = num_targets as u8;
            cmd.expected_value = decision.expected_value as f32;
            cmd.targets = targets;
            cmd.sweeps = decision.sweeps as u32;
            Ok(())
        })?;
        // The values go out after the action, so the loop waits on nothing here (and
        // unmetered: the stage's latency stays that of its action).
        if status == STATUS_MOVING
            && let Some(solved) = policy.last_solution()
        {
            let mut loaned = values_out.loan_recycled()?; // (every used cell is written)
            fill_values(loaned.payload_mut(), solved);
            values_out.send_unmetered(rt, &stamp, loaned)?;
        }
        decisions += 1;
        rt.set_summary("decisions", decisions.into());
        // (unsettled without a budget would be the sweep limit, which is not a cut)
        if !decision.settled && params.budget_ms > 0.0 {
            cut += 1;
            rt.set_summary("decisions_cut", cut.into());
            rt.set_summary("budget_ms", params.budget_ms.into());
        }
        pending = None;
        Ok(if policy.unsettled() {
            Flow::Again
        } else {
            Flow::Continue
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_gives_minus_the_steps_to_the_goal_and_a_step_towards_it_per_cell() {
        // 4 x 1 corridor, cell 1 blocked: 0 | # | 2 | 3, goal (value maximum) at cell 3
        let mut basis = sarex_ipc_types::boxed_default::<BasisMaps>();
        basis.width = 4;
        basis.height = 1;
        basis.num_values = 1;
        basis.blocked[1] = 1;
        basis.features[0][..4].copy_from_slice(&[0.9, 0.0, 0.5, 1.0]);
        let params = Params {
            method: Method::Greedy,
            ..Params::default()
        };
        let mut policy = Policy::new(&params, None, 0).unwrap();
        let decision = policy.decide(&basis, 2).unwrap();
        assert_eq!(decision.action, Action::Right);
        let solved = policy.last_solution().unwrap();
        // cell 0 cannot reach the goal; cell 1 is blocked
        assert_eq!(solved.values, vec![0.0, 0.0, -1.0, 0.0]);
        assert_eq!(solved.policy[..3], [-1, -1, Action::Right.index() as i8]);

        let mut grid = sarex_ipc_types::boxed_default::<ValueGrid>();
        fill_values(&mut grid, solved);
        assert_eq!((grid.width, grid.height), (4, 1));
        assert_eq!(grid.policy[..3], [NO_ACTION, NO_ACTION, 3]);
        assert_eq!(grid.values[2], -1.0);
    }

    /// A learned method's decisions, frame after frame on one map with a reward that moves
    /// (warm starts, the MDP reused), then on another map, then for another search target:
    /// each action is the greedy action of a full solve from the same start, and the grid's
    /// policy handed out afterwards is that solve's.
    #[test]
    fn a_learned_decision_takes_the_full_solves_action_and_policy() {
        // On a small map, and on one large enough for two solve threads; the grid's policy
        // not asked for at every frame (the stage skips it when the episode stops).
        for (w, h, solve_threads) in [(24usize, 18usize, 1usize), (200, 170, 2)] {
            assert_eq!(w * h >= AUTO_PARALLEL_MIN_CELLS, solve_threads > 1);
            decisions_match_full_solves(w, h, solve_threads);
        }
    }

    fn decisions_match_full_solves(w: usize, h: usize, solve_threads: usize) {
        let weights =
            Weights::from_json(r#"{"names":["value_a","explore","clearance_0.2m"],"weights":[0.7,0.4,0.1]}"#)
                .unwrap();
        let params = Params {
            order: Order::Changed,
            stopping: Stopping::Span,
            solve_threads,
            ..Params::default()
        };
        let mut policy = Policy::new(&params, Some(weights), 0).unwrap();
        let reference = ValueIteration {
            epsilon: params.epsilon,
            max_iterations: 100_000,
            threads: Threads::Single,
            stopping: params.stopping,
            order: params.order,
        };
        let mut basis = sarex_ipc_types::boxed_default::<BasisMaps>();
        (basis.width, basis.height) = (w as u32, h as u32);
        (basis.num_values, basis.num_explore, basis.num_costmaps) = (1, 1, 1);
        let mut warm: Option<Vec<f64>> = None;
        for frame in 0..8usize {
            if frame == 5 {
                basis.blocked[3 * w + 5] = 1; // another map
            }
            // another search target (its value map as the last one's): a start from the
            // coarse grid on the large map, from the last values on the small one
            let new_target = frame == 6;
            if new_target {
                basis.targets[0] = 7;
            }
            for s in 0..w * h {
                let (r, c) = ((s / w) as f64, (s % w) as f64);
                basis.features[0][s] =
                    (-((r - 9.0).powi(2) + (c - 4.0 - frame as f64).powi(2)) / 30.0).exp() as f32;
                basis.features[1][s] = if c > 2.0 * frame as f64 { 1.0 } else { 0.0 };
                basis.features[2][s] = ((r + c) / 40.0) as f32;
            }
            let cell = 9 * w + 12;
            let decision = policy.decide(&basis, cell).unwrap();
            let blocked = basis.blocked[..w * h].iter().map(|&b| b != 0).collect();
            let mdp = GridMdp::new(w, h, blocked, params.gamma, params.slip).unwrap();
            let reward = policy.reward(&basis);
            let coarse =
                (w * h >= COARSE_START_MIN_CELLS).then(|| coarse_start(&mdp, &reward, &reference).unwrap());
            let start = if new_target {
                coarse.or(warm.clone())
            } else {
                warm.clone().or(coarse)
            };
            let full = reference.solve(&mdp, &reward, start.as_deref()).unwrap();
            let at = format!("{w} x {h}, frame {frame}");
            assert_eq!(decision.action.index() as i8, full.policy[cell], "{at}");
            if frame % 3 != 2 {
                let solved = policy.last_solution().unwrap();
                assert_eq!(solved.policy, full.policy, "{at}");
                assert_eq!(solved.values, full.values, "{at}");
            }
            warm = Some(full.values);
        }
    }

    /// A 30 × 20 basis of one value map and one clearance, the robot's cell, and the weights.
    fn budget_case() -> (Box<BasisMaps>, usize, Weights) {
        let (w, h) = (30usize, 20usize);
        let weights =
            Weights::from_json(r#"{"names":["value_a","clearance_0.2m"],"weights":[0.8,0.2]}"#).unwrap();
        let mut basis = sarex_ipc_types::boxed_default::<BasisMaps>();
        (basis.width, basis.height) = (w as u32, h as u32);
        (basis.num_values, basis.num_costmaps) = (1, 1);
        for s in 0..w * h {
            let (r, c) = ((s / w) as f64, (s % w) as f64);
            basis.features[0][s] = (-((r - 4.0).powi(2) + (c - 25.0).powi(2)) / 20.0).exp() as f32;
            basis.features[1][s] = ((r + c) / 50.0) as f32;
        }
        (basis, 15 * w + 3, weights)
    }

    /// Jacobi sweeps (a cut solve's chain is then the whole solve, sweep for sweep).
    fn jacobi_with_budget(budget_ms: f64) -> Params {
        Params {
            order: Order::Jacobi,
            budget_ms,
            ..Params::default()
        }
    }

    /// With a budget too small for any solve, each decision is one sweep from the last
    /// decision's values, unsettled, its action the greedy action of the values it reached;
    /// decisions on the same basis go on from there until one meets the test, and its action
    /// and values are then those of a full solve from the same start (the Jacobi sweeps it
    /// consists of). Without a budget every decision is settled.
    #[test]
    fn a_decision_over_its_budget_acts_on_the_values_reached_and_the_next_goes_on() {
        let (basis, cell, weights) = budget_case();
        let (w, h) = (basis.width as usize, basis.height as usize);
        let params = jacobi_with_budget;
        let mut unbudgeted = Policy::new(&params(0.0), Some(weights.clone()), 0).unwrap();
        let whole = unbudgeted.decide(&basis, cell).unwrap();
        assert!(whole.settled && whole.sweeps > 10, "{whole:?}");
        // (a budget longer than any clock holds is none, not a panic)
        for huge in [1e308, f64::MAX, 1e19] {
            let mut endless = Policy::new(&params(huge), Some(weights.clone()), 0).unwrap();
            assert_eq!(endless.decide(&basis, cell).unwrap(), whole, "{huge}");
        }

        let mut policy = Policy::new(&params(1e-6), Some(weights), 0).unwrap();
        let blocked = vec![false; w * h];
        let mdp = GridMdp::new(w, h, blocked, 0.95, 0.1).unwrap();
        let reward = policy.reward(&basis);
        let mut decisions = 0;
        loop {
            let decision = policy.decide(&basis, cell).unwrap();
            decisions += 1;
            assert_eq!(decision.sweeps, 1, "decision {decisions}");
            let values = &policy.last_solution().unwrap().values;
            assert_eq!(Some(decision.action), greedy_action(&mdp, &reward, values, cell));
            if decision.settled {
                assert_eq!(decision.action, whole.action);
                assert_eq!(decision.expected_value, whole.expected_value);
                break;
            }
            assert!(decisions < whole.sweeps, "decision {decisions} not settled");
        }
        assert_eq!(decisions, whole.sweeps);
    }

    /// A decision cut at its budget is solved on after its action: slice by slice, the
    /// refinements do the sweeps the uninterrupted solve does (Jacobi sweeps: the same number
    /// in all, and the same values and grid policy bit for bit), and the next decision on the
    /// same basis starts from settled values. Without a budget there is nothing to go on with.
    #[test]
    fn a_cut_decision_is_solved_on_after_its_action_to_the_full_solve() {
        let (basis, cell, weights) = budget_case();
        let mut unbudgeted = Policy::new(&jacobi_with_budget(0.0), Some(weights.clone()), 0).unwrap();
        let whole = unbudgeted.decide(&basis, cell).unwrap();
        let full = unbudgeted.last_solution().unwrap().clone();
        assert!(!unbudgeted.unsettled());
        assert_eq!(unbudgeted.refine(Duration::ZERO), Ok((0, true)));

        let mut policy = Policy::new(&jacobi_with_budget(1e-6), Some(weights), 0).unwrap();
        let first = policy.decide(&basis, cell).unwrap();
        assert!(!first.settled && first.sweeps == 1, "{first:?}");
        let cut_values = policy.last_solution().unwrap().values.clone();
        let mut sweeps = first.sweeps;
        while policy.unsettled() {
            let (done, settled) = policy.refine(Duration::ZERO).unwrap();
            assert_eq!(done, 1, "a zero slice is one sweep");
            sweeps += done;
            assert_eq!(settled, !policy.unsettled());
            assert!(
                sweeps <= whole.sweeps,
                "{sweeps} sweeps, the whole solve {}",
                whole.sweeps
            );
        }
        assert_eq!(sweeps, whole.sweeps);
        let solved = policy.last_solution().unwrap();
        assert_ne!(solved.values, cut_values);
        assert_eq!((&solved.values, &solved.policy), (&full.values, &full.policy));
        assert_eq!(policy.refine(Duration::ZERO), Ok((0, true)));
        let next = policy.decide(&basis, cell).unwrap();
        assert!(next.settled, "{next:?}");
        assert_eq!(next.action, whole.action);
    }

    #[test]
    fn the_reward_is_the_weighted_sum_of_the_features_at_every_cell() {
        // 61 × 47 cells: not a whole number of the reward's blocks.
        let (w, h) = (61usize, 47usize);
        let weights = Weights::from_json(
            r#"{"names":["value_a","value_b","explore","clearance_0.2m"],"weights":[0.7,-0.3,0.4,0.1]}"#,
        )
        .unwrap();
        let policy = Policy::new(&Params::default(), Some(weights), 0).unwrap();
        let mut basis = sarex_ipc_types::boxed_default::<BasisMaps>();
        (basis.width, basis.height) = (w as u32, h as u32);
        (basis.num_values, basis.num_explore, basis.num_costmaps) = (2, 1, 1);
        for s in 0..w * h {
            for k in 0..4 {
                basis.features[k][s] = ((s * 7 + k * 13) % 101) as f32 / 100.0;
            }
        }
        // Through the AVX2 copy where the CPU has it, and in the baseline instructions: each
        // cell the same sum, term by term in the basis's order, to the bit.
        for wide in [true, false] {
            sarex_core::simd::set_wide(wide);
            let reward = policy.reward(&basis);
            sarex_core::simd::set_wide(true);
            assert_eq!(reward.len(), w * h);
            for (s, &r) in reward.iter().enumerate() {
                let f = |k: usize| f64::from(basis.features[k][s]);
                let expected = 0.0 + 0.7 * f(0) + -0.3 * f(1) + 0.4 * f(2) + 0.1 * f(3);
                assert_eq!(
                    r.to_bits(),
                    expected.to_bits(),
                    "cell {s}: {r} against {expected}"
                );
            }
        }
    }

    #[test]
    fn weights_are_matched_by_role_and_extended_with_the_mean() {
        let w = Weights::from_json(
            r#"{"names":["value_cup","value_fork","clearance_0.2m","clearance_0.5m","clearance_1.0m"],"weights":[0.5,0.3,0.1,0.05,0.05]}"#,
        )
        .unwrap();
        assert_eq!(w.for_basis(1, 0, 3), vec![0.5, 0.1, 0.05, 0.05]);
        assert_eq!(w.for_basis(3, 0, 1), vec![0.5, 0.3, 0.4, 0.1]);
        // A file without an exploration weight gives the exploration function 0.
        assert_eq!(w.for_basis(1, 1, 1), vec![0.5, 0.0, 0.1]);
        let e = Weights::from_json(
            r#"{"names":["value_cup","explore","clearance_0.2m"],"weights":[0.6,0.3,0.1]}"#,
        )
        .unwrap();
        assert_eq!(e.for_basis(2, 1, 1), vec![0.6, 0.6, 0.3, 0.1]);
        assert!(Weights::from_json(r#"{"names":["a"],"weights":[1,2]}"#).is_err());
    }
}
