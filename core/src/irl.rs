//! Learning reward weights from demonstrations (method.md §4).
//!
//! The reward is linear in the basis: R(s) = ωᵀφ(s) (eq. 4.3–4.4), φ the normalised value maps
//! and clearances of [`crate::costmap::Basis`]. Three learners share that basis and the grid
//! solver of [`crate::mdp`]:
//!
//! - [`LfdIrl`], the seed's algorithm 1 (eq. 4.5–4.9): projected gradient ascent of the
//!   discounted feature gain of each demonstration in turn, no MDP solve at all;
//! - [`Projection`], Abbeel & Ng 2004, apprenticeship learning via IRL, projection method;
//! - [`MaxEnt`], Ziebart et al. 2008, maximum-entropy IRL.
//!
//! [`evaluate`] scores learned weights against the true ones with the usual grid-world IRL
//! metrics: expected value difference, action agreement, cosine similarity.

use serde::{Deserialize, Serialize};

use crate::costmap::Basis;
use crate::mdp::{self, Action, GridMdp, PolicyRef, ValueIteration};

/// One demonstration: the states visited and the action taken in each but the last, so that
/// transition t is (`states[t]`, `actions[t]`, `states[t + 1]`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Demonstration {
    /// Cell indices (row · width + col), T + 1 of them.
    pub states: Vec<usize>,
    /// Actions 0 forward, 1 backward, 2 left, 3 right; T of them.
    pub actions: Vec<u8>,
}

/// What is wrong with a demonstration.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DemonstrationError {
    /// There must be exactly one more state than actions, and at least one action.
    #[error(
        "{states} states and {actions} actions: a demonstration has one more state than actions, and at least one action"
    )]
    Length {
        /// Number of states.
        states: usize,
        /// Number of actions.
        actions: usize,
    },
    /// A state is off the map or a blocked cell.
    #[error("state {index} (cell {cell}) is off the map or blocked")]
    InvalidState {
        /// Position in the demonstration.
        index: usize,
        /// The cell.
        cell: usize,
    },
    /// An action is not 0..=3.
    #[error("action {index} is {action}, not one of 0..=3")]
    InvalidAction {
        /// Position in the demonstration.
        index: usize,
        /// The action.
        action: u8,
    },
    /// A transition is impossible under the MDP (not the intended cell, a perpendicular
    /// neighbour or the same cell).
    #[error("transition {index} from cell {from} to cell {to} is not possible in one step")]
    Impossible {
        /// Position in the demonstration.
        index: usize,
        /// Origin cell.
        from: usize,
        /// Destination cell.
        to: usize,
    },
}

impl Demonstration {
    /// Number of transitions T.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// True when the demonstration has no transition.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Checks the demonstration against a grid: lengths, states free and on the map, actions
    /// in range, every transition possible under the MDP's motion model.
    pub fn validate(&self, mdp: &GridMdp) -> Result<(), DemonstrationError> {
        if self.actions.is_empty() || self.states.len() != self.actions.len() + 1 {
            return Err(DemonstrationError::Length {
                states: self.states.len(),
                actions: self.actions.len(),
            });
        }
        for (index, &cell) in self.states.iter().enumerate() {
            if cell >= mdp.num_cells() || mdp.is_blocked(cell) {
                return Err(DemonstrationError::InvalidState { index, cell });
            }
        }
        for (index, &action) in self.actions.iter().enumerate() {
            let Some(move_) = Action::from_index(usize::from(action)) else {
                return Err(DemonstrationError::InvalidAction { index, action });
            };
            let (from, to) = (self.states[index], self.states[index + 1]);
            let reachable = mdp
                .transitions(from, move_)
                .iter()
                .any(|&(s, p)| s == to && p > 0.0);
            if !reachable {
                return Err(DemonstrationError::Impossible { index, from, to });
            }
        }
        Ok(())
    }
}

/// Learned weights and what they cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Learned {
    /// ω, one weight per basis function.
    pub weights: Vec<f64>,
    /// MDP solves performed while learning (value iteration or soft value iteration).
    pub mdp_solves: usize,
    /// Outer iterations (demonstrations for LfD-IRL, policies for the baselines).
    pub iterations: usize,
}

/// Why a learner could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LearnError {
    /// No demonstrations were given.
    #[error("no demonstrations")]
    NoDemonstrations,
    /// The basis is empty or does not cover the MDP's grid.
    #[error("the basis has {features} functions over {cells} cells; the grid has {grid} cells")]
    BasisMismatch {
        /// Basis functions.
        features: usize,
        /// Cells the basis covers.
        cells: usize,
        /// Cells of the grid.
        grid: usize,
    },
    /// A demonstration is invalid.
    #[error("demonstration {index}: {source}")]
    Demonstration {
        /// Index of the demonstration.
        index: usize,
        /// What is wrong with it.
        source: DemonstrationError,
    },
    /// A learner parameter is out of range.
    #[error("parameter `{name}` = {value}: {expected}")]
    Parameter {
        /// Parameter name.
        name: &'static str,
        /// Given value.
        value: f64,
        /// What it must be.
        expected: &'static str,
    },
    /// The MDP solver failed.
    #[error("MDP solve: {0}")]
    Solve(String),
}

fn check_inputs(mdp: &GridMdp, basis: &Basis, demos: &[Demonstration]) -> Result<(), LearnError> {
    if demos.is_empty() {
        return Err(LearnError::NoDemonstrations);
    }
    if basis.is_empty() || basis.width * basis.height != mdp.num_cells() {
        return Err(LearnError::BasisMismatch {
            features: basis.len(),
            cells: basis.width * basis.height,
            grid: mdp.num_cells(),
        });
    }
    for (index, demo) in demos.iter().enumerate() {
        demo.validate(mdp)
            .map_err(|source| LearnError::Demonstration { index, source })?;
    }
    Ok(())
}

/// Euclidean projection of `v` onto the probability simplex {w : w ≥ 0, Σ w = 1}.
///
/// Duchi, Shalev-Shwartz, Singer & Chandra 2008, "Efficient projections onto the l1-ball for
/// learning in high dimensions", figure 1: sort v descending as u, find the largest ρ with
/// u_ρ − (Σ_{r≤ρ} u_r − 1)/ρ > 0, set θ = (Σ_{r≤ρ} u_r − 1)/ρ and w = max(v − θ, 0).
///
/// O(N log N) for N = `v.len()`. An empty `v` gives an empty result; non-finite entries are
/// treated as −∞ (weight 0), and an all-non-finite `v` gives the uniform vector.
///
/// ```
/// use sarex_core::irl::project_simplex;
/// assert_eq!(project_simplex(&[0.5, 0.5]), vec![0.5, 0.5]);
/// assert_eq!(project_simplex(&[2.0, 0.0]), vec![1.0, 0.0]);
/// assert_eq!(project_simplex(&[1.0, 0.5, -3.0]), vec![0.75, 0.25, 0.0]);
/// ```
pub fn project_simplex(v: &[f64]) -> Vec<f64> {
    let finite: Vec<f64> = v
        .iter()
        .map(|&x| if x.is_finite() { x } else { f64::NEG_INFINITY })
        .collect();
    let mut u: Vec<f64> = finite.iter().copied().filter(|x| x.is_finite()).collect();
    if u.is_empty() {
        return vec![1.0 / v.len() as f64; v.len()];
    }
    u.sort_by(|a, b| b.total_cmp(a));
    let (mut cumulative, mut theta) = (0.0, 0.0);
    for (j, &uj) in u.iter().enumerate() {
        cumulative += uj;
        let candidate = (cumulative - 1.0) / (j + 1) as f64;
        if uj - candidate > 0.0 {
            theta = candidate;
        }
    }
    finite.iter().map(|&x| (x - theta).max(0.0)).collect()
}

/// The seed's LfD-IRL (algorithm 1, eq. 4.5–4.9), as method.md §4 states it.
///
/// Each demonstration q has a discounted feature gain
/// Δ_q = Σ_{t=1..T_q} γ^t (φ(s'_t) − φ(s_t)) (eq. 4.7), and the objective U_q(ω) = ωᵀΔ_q over
/// the simplex {ω_k ∈ [0, 1], ‖ω‖₁ = 1}. Starting from ω_k = 1/N_b, for each demonstration in
/// order the learner takes `steps` projected-gradient-ascent steps ω ← Π(ω + α Δ_q) (the draft's
/// eq. 4.8 has a minus sign; the problem is a maximisation), then decays α ← `decay` · α.
///
/// Two facts a user should know (both are tests below):
/// - U_q is linear in ω, so its exact maximiser over the simplex is a vertex (one-hot ω). Only
///   the decaying step and the finite number of steps keep ω inside the simplex: the result
///   depends on `alpha0` and `steps`.
/// - With γ = 1 and s'_t = s_{t+1}, Δ_q telescopes to φ(s_end) − φ(s_start).
///
/// No MDP is solved: cost O(N_d · (T · N_b + steps · N_b log N_b)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LfdIrl {
    /// Discount γ of the feature gain.
    pub gamma: f64,
    /// Initial step size α₀.
    pub alpha0: f64,
    /// Projected-gradient steps per demonstration.
    pub steps: usize,
    /// Step-size decay per demonstration (the seed uses 0.9).
    pub decay: f64,
}

impl Default for LfdIrl {
    fn default() -> Self {
        LfdIrl {
            gamma: 0.95,
            alpha0: 0.05,
            steps: 5,
            decay: 0.9,
        }
    }
}

impl LfdIrl {
    /// Δ_q = Σ_{t=1..T} γ^t (φ(s'_t) − φ(s_t)): transition t (1-based) is
    /// (`states[t−1]`, `actions[t−1]`, `states[t]`).
    pub fn feature_gain(basis: &Basis, demo: &Demonstration, gamma: f64) -> Vec<f64> {
        let mut gain = vec![0.0; basis.len()];
        let mut discount = 1.0;
        for pair in demo.states.windows(2) {
            discount *= gamma;
            for (g, feature) in gain.iter_mut().zip(&basis.features) {
                *g += discount * (feature[pair[1]] - feature[pair[0]]);
            }
        }
        gain
    }

    /// Runs algorithm 1 over `demos` in order.
    pub fn learn(
        &self,
        mdp: &GridMdp,
        basis: &Basis,
        demos: &[Demonstration],
    ) -> Result<Learned, LearnError> {
        check_inputs(mdp, basis, demos)?;
        if !(self.alpha0 > 0.0 && self.alpha0.is_finite()) {
            return Err(LearnError::Parameter {
                name: "alpha0",
                value: self.alpha0,
                expected: "a positive step size",
            });
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.decay) {
            return Err(LearnError::Parameter {
                name: "gamma/decay",
                value: self.gamma.min(self.decay),
                expected: "within [0, 1]",
            });
        }
        let gains: Vec<Vec<f64>> = demos
            .iter()
            .map(|demo| Self::feature_gain(basis, demo, self.gamma))
            .collect();
        self.learn_gains(&gains)
    }

    /// Algorithm 1 on feature gains Δ_q computed elsewhere, in order: for a basis that changes
    /// along a demonstration (the belief of method.md §6), Δ_q = Σ_t γ^t (φ_t(s'_t) − φ_t(s_t))
    /// with φ_t the basis of step t, which [`LfdIrl::feature_gain`] cannot form from one
    /// static basis.
    ///
    /// # Errors
    /// [`LearnError::NoDemonstrations`] for no gains, [`LearnError::Parameter`] for gains of
    /// different lengths (or none), a non-finite gain, or a step size or decay out of range.
    pub fn learn_gains(&self, gains: &[Vec<f64>]) -> Result<Learned, LearnError> {
        let Some(first) = gains.first() else {
            return Err(LearnError::NoDemonstrations);
        };
        let n_b = first.len();
        if n_b == 0
            || gains
                .iter()
                .any(|g| g.len() != n_b || g.iter().any(|v| !v.is_finite()))
        {
            return Err(LearnError::Parameter {
                name: "gains",
                value: n_b as f64,
                expected: "one finite gain per basis function, the same number in every demonstration",
            });
        }
        if !(self.alpha0 > 0.0 && self.alpha0.is_finite()) {
            return Err(LearnError::Parameter {
                name: "alpha0",
                value: self.alpha0,
                expected: "a positive step size",
            });
        }
        if !(0.0..=1.0).contains(&self.decay) {
            return Err(LearnError::Parameter {
                name: "decay",
                value: self.decay,
                expected: "within [0, 1]",
            });
        }
        let mut omega = vec![1.0 / n_b as f64; n_b];
        let mut alpha = self.alpha0;
        let mut stepped = vec![0.0; n_b];
        for gain in gains {
            for _ in 0..self.steps {
                for ((s, w), g) in stepped.iter_mut().zip(&omega).zip(gain) {
                    *s = w + alpha * g;
                }
                omega = project_simplex(&stepped);
            }
            alpha *= self.decay;
        }
        Ok(Learned {
            weights: omega,
            mdp_solves: 0,
            iterations: gains.len(),
        })
    }
}

/// Discounted feature expectations of the demonstrations:
/// μ_E = (1/N_d) Σ_q Σ_{t=0}^{T_q−1} γ^t φ(s_t), over the states in which actions were taken.
pub fn empirical_feature_expectations(basis: &Basis, demos: &[Demonstration], gamma: f64) -> Vec<f64> {
    let mut mu = vec![0.0; basis.len()];
    for demo in demos {
        let mut discount = 1.0;
        for &s in &demo.states[..demo.actions.len()] {
            for (m, feature) in mu.iter_mut().zip(&basis.features) {
                *m += discount * feature[s];
            }
            discount *= gamma;
        }
    }
    let n = demos.len().max(1) as f64;
    mu.iter_mut().for_each(|m| *m /= n);
    mu
}

/// Exact discounted feature expectations μ(π) = E[Σ_{t=0}^{T−1} γ^t φ(s_t)] of a policy started
/// from the demonstrations' start states, each demonstration over its own horizon T_q, computed
/// by propagating the state distribution (no Monte-Carlo). Comparable term by term with
/// [`empirical_feature_expectations`].
///
/// Errors only if the policy or basis does not match the grid.
pub fn feature_expectations(
    mdp: &GridMdp,
    basis: &Basis,
    policy: PolicyRef<'_>,
    demos: &[Demonstration],
) -> Result<Vec<f64>, LearnError> {
    let mut by_horizon: std::collections::BTreeMap<usize, Vec<f64>> = Default::default();
    let weight = 1.0 / demos.len().max(1) as f64;
    for demo in demos {
        let start = by_horizon
            .entry(demo.actions.len())
            .or_insert_with(|| vec![0.0; mdp.num_cells()]);
        start[demo.states[0]] += weight;
    }
    let mut mu = vec![0.0; basis.len()];
    for (horizon, start) in by_horizon {
        let visits = mdp::discounted_visitation(mdp, policy, &start, horizon)
            .map_err(|e| LearnError::Solve(e.to_string()))?;
        for (m, feature) in mu.iter_mut().zip(&basis.features) {
            *m += visits.iter().zip(feature).map(|(v, f)| v * f).sum::<f64>();
        }
    }
    Ok(mu)
}

/// R = ωᵀφ over the cells, with the basis's length check mapped to a learner error.
fn reward(basis: &Basis, weights: &[f64]) -> Result<Vec<f64>, LearnError> {
    basis
        .reward(weights)
        .map_err(|e| LearnError::Solve(e.to_string()))
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// Abbeel & Ng 2004, "Apprenticeship learning via inverse reinforcement learning", the
/// projection method (section 3.1), on the same basis and solver as [`LfdIrl`].
///
/// From an initial policy (optimal for uniform weights) with feature expectations μ⁽⁰⁾ and
/// μ̄⁽⁰⁾ = μ⁽⁰⁾: set w⁽ⁱ⁾ = μ_E − μ̄⁽ⁱ⁻¹⁾ and t⁽ⁱ⁾ = ‖w⁽ⁱ⁾‖₂; stop when t⁽ⁱ⁾ ≤ `tolerance`; otherwise
/// solve the MDP for R = w⁽ⁱ⁾ᵀφ, compute μ⁽ⁱ⁾ exactly ([`feature_expectations`]) and project:
/// μ̄⁽ⁱ⁾ = μ̄⁽ⁱ⁻¹⁾ + ((μ⁽ⁱ⁾ − μ̄⁽ⁱ⁻¹⁾)ᵀ(μ_E − μ̄⁽ⁱ⁻¹⁾) / ‖μ⁽ⁱ⁾ − μ̄⁽ⁱ⁻¹⁾‖²) (μ⁽ⁱ⁾ − μ̄⁽ⁱ⁻¹⁾).
///
/// The paper returns a set of policies to mix; to give one reward, this returns the w⁽ⁱ⁾ whose
/// optimal policy's feature expectations came closest to μ_E. One MDP solve per iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct Projection {
    /// Most projection iterations (each solves one MDP); the feature expectations use the
    /// MDP's own γ.
    pub max_iterations: usize,
    /// Stop when ‖μ_E − μ̄‖₂ falls below this.
    pub tolerance: f64,
    /// The solver for each iteration's MDP.
    pub solver: ValueIteration,
}

impl Default for Projection {
    fn default() -> Self {
        Projection {
            max_iterations: 30,
            tolerance: 1e-3,
            solver: ValueIteration::default(),
        }
    }
}

impl Projection {
    /// Learns weights from `demos`.
    pub fn learn(
        &self,
        mdp: &GridMdp,
        basis: &Basis,
        demos: &[Demonstration],
    ) -> Result<Learned, LearnError> {
        check_inputs(mdp, basis, demos)?;
        let gamma = mdp.gamma();
        let mu_e = empirical_feature_expectations(basis, demos, gamma);
        let n_b = basis.len();
        let solve = |w: &[f64]| -> Result<Vec<f64>, LearnError> {
            let reward = reward(basis, w)?;
            let solution = self
                .solver
                .solve(mdp, &reward, None)
                .map_err(|e| LearnError::Solve(e.to_string()))?;
            feature_expectations(mdp, basis, PolicyRef::Deterministic(&solution.policy), demos)
        };
        let initial = vec![1.0 / n_b as f64; n_b];
        let mu0 = solve(&initial)?;
        let mut solves = 1;
        let distance = |mu: &[f64]| norm(&mu_e.iter().zip(mu).map(|(a, b)| a - b).collect::<Vec<_>>());
        let mut best = (distance(&mu0), initial);
        let mut mu_bar = mu0;
        let mut iterations = 0;
        while iterations < self.max_iterations {
            let w: Vec<f64> = mu_e.iter().zip(&mu_bar).map(|(e, b)| e - b).collect();
            if norm(&w) <= self.tolerance {
                break;
            }
            iterations += 1;
            let mu = solve(&w)?;
            solves += 1;
            let d = distance(&mu);
            if d < best.0 {
                best = (d, w.clone());
            }
            let step: Vec<f64> = mu.iter().zip(&mu_bar).map(|(m, b)| m - b).collect();
            let denominator = dot(&step, &step);
            if denominator <= f64::EPSILON * f64::EPSILON {
                break; // the new policy adds nothing: μ̄ cannot move closer
            }
            let ratio = dot(&step, &w) / denominator;
            for (b, s) in mu_bar.iter_mut().zip(&step) {
                *b += ratio * s;
            }
        }
        Ok(Learned {
            weights: best.1,
            mdp_solves: solves,
            iterations,
        })
    }
}

/// Ziebart, Maas, Bagnell & Dey 2008, "Maximum entropy inverse reinforcement learning", on the
/// same basis and grid as [`LfdIrl`], in its discounted form: a soft value iteration backward
/// (V(s) = log Σ_a exp Q(s, a), π(a|s) = exp(Q(s, a) − V(s))), the expected discounted state
/// visitation forward from the demonstrations' start states over their horizons, and gradient
/// ascent on the demonstrations' likelihood, whose gradient is the empirical minus the
/// expected feature counts: ω ← ω + `learning_rate` · (μ_E − μ(π_ω)). One soft MDP solve per
/// iteration.
#[derive(Debug, Clone, PartialEq)]
pub struct MaxEnt {
    /// Gradient steps.
    pub iterations: usize,
    /// Step size of each gradient step.
    pub learning_rate: f64,
    /// Stop when the gradient's norm falls below this.
    pub tolerance: f64,
    /// Convergence threshold of the soft value iteration (same stopping rule as
    /// [`ValueIteration`]).
    pub epsilon: f64,
    /// Iteration cap of each soft value iteration.
    pub max_sweeps: usize,
}

impl Default for MaxEnt {
    fn default() -> Self {
        MaxEnt {
            iterations: 30,
            learning_rate: 0.5,
            tolerance: 1e-4,
            epsilon: 1e-3,
            max_sweeps: 10_000,
        }
    }
}

impl MaxEnt {
    /// Learns weights from `demos`.
    pub fn learn(
        &self,
        mdp: &GridMdp,
        basis: &Basis,
        demos: &[Demonstration],
    ) -> Result<Learned, LearnError> {
        check_inputs(mdp, basis, demos)?;
        let mu_e = empirical_feature_expectations(basis, demos, mdp.gamma());
        let n_b = basis.len();
        let mut omega = vec![1.0 / n_b as f64; n_b];
        let mut solves = 0;
        let mut iterations = 0;
        for _ in 0..self.iterations {
            let reward = reward(basis, &omega)?;
            let soft = mdp::soft_value_iteration(mdp, &reward, self.epsilon, self.max_sweeps)
                .map_err(|e| LearnError::Solve(e.to_string()))?;
            solves += 1;
            iterations += 1;
            let mu = feature_expectations(mdp, basis, PolicyRef::Stochastic(&soft.action_probs), demos)?;
            let gradient: Vec<f64> = mu_e.iter().zip(&mu).map(|(e, m)| e - m).collect();
            if norm(&gradient) < self.tolerance {
                break;
            }
            for (w, g) in omega.iter_mut().zip(&gradient) {
                *w += self.learning_rate * g;
            }
        }
        Ok(Learned {
            weights: omega,
            mdp_solves: solves,
            iterations,
        })
    }
}

/// How good learned weights are, judged under the true reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Expected value difference: mean over free cells of V*(s) − V^{π_L}(s), both under the
    /// true reward, π_L the policy optimal for the learned reward. 0 is perfect.
    pub evd: f64,
    /// Fraction of free cells where π_L takes the true optimal policy's action.
    pub agreement: f64,
    /// cos(ω, ω*); 0 when either is zero.
    pub cosine: f64,
}

/// Scores `learned` against `truth` on the MDP: [`Evaluation`]'s three metrics.
pub fn evaluate(
    mdp: &GridMdp,
    basis: &Basis,
    truth: &[f64],
    learned: &[f64],
    solver: &ValueIteration,
) -> Result<Evaluation, LearnError> {
    let true_reward = reward(basis, truth)?;
    let optimal = solver
        .solve(mdp, &true_reward, None)
        .map_err(|e| LearnError::Solve(e.to_string()))?;
    let learned_policy = solver
        .solve(mdp, &reward(basis, learned)?, None)
        .map_err(|e| LearnError::Solve(e.to_string()))?
        .policy;
    let achieved = mdp::evaluate_policy(
        mdp,
        &true_reward,
        &learned_policy,
        solver.epsilon,
        solver.max_iterations,
    )
    .map_err(|e| LearnError::Solve(e.to_string()))?
    .values;
    let free: Vec<usize> = (0..mdp.num_cells()).filter(|&s| !mdp.is_blocked(s)).collect();
    let n = free.len().max(1) as f64;
    let evd = free.iter().map(|&s| optimal.values[s] - achieved[s]).sum::<f64>() / n;
    let agreement = free
        .iter()
        .filter(|&&s| optimal.policy[s] == learned_policy[s])
        .count() as f64
        / n;
    let (nt, nl) = (norm(truth), norm(learned));
    let cosine = if nt > 0.0 && nl > 0.0 {
        dot(truth, learned) / (nt * nl)
    } else {
        0.0
    };
    Ok(Evaluation {
        evd,
        agreement,
        cosine,
    })
}

/// The three reward learners, by name: what `sarex learn reward --method` and the
/// comparisons (`sarex eval irl`, `sarex bench`, `sarex demo`) choose between.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Learner {
    /// LfD-IRL, the seed's algorithm 1 ([`LfdIrl`]).
    Lfd,
    /// Abbeel & Ng 2004, the projection method ([`Projection`]).
    Projection,
    /// Ziebart et al. 2008, maximum-entropy IRL ([`MaxEnt`]).
    Maxent,
}

impl Learner {
    /// Every learner, in the order the comparisons list them.
    pub const ALL: [Learner; 3] = [Learner::Lfd, Learner::Projection, Learner::Maxent];

    /// The name used on the command line and in weights files.
    pub fn name(self) -> &'static str {
        match self {
            Learner::Lfd => "lfd",
            Learner::Projection => "projection",
            Learner::Maxent => "maxent",
        }
    }

    /// Learns ω from `demos` with this learner, `settings` over its defaults, and the MDP's
    /// discount for LfD-IRL.
    pub fn learn(
        self,
        settings: &LearnerSettings,
        mdp: &GridMdp,
        basis: &Basis,
        demos: &[Demonstration],
    ) -> Result<Learned, LearnError> {
        match self {
            Learner::Lfd => LfdIrl {
                gamma: mdp.gamma(),
                alpha0: settings.alpha0,
                steps: settings.steps,
                ..LfdIrl::default()
            }
            .learn(mdp, basis, demos),
            Learner::Projection => Projection {
                max_iterations: settings.iterations,
                ..Projection::default()
            }
            .learn(mdp, basis, demos),
            Learner::Maxent => MaxEnt {
                iterations: settings.iterations,
                ..MaxEnt::default()
            }
            .learn(mdp, basis, demos),
        }
    }

    /// [`Learner::learn`], with the wall time it took in seconds (learning only).
    pub fn learn_timed(
        self,
        settings: &LearnerSettings,
        mdp: &GridMdp,
        basis: &Basis,
        demos: &[Demonstration],
    ) -> Result<(Learned, f64), LearnError> {
        let started = std::time::Instant::now();
        let learned = self.learn(settings, mdp, basis, demos)?;
        Ok((learned, started.elapsed().as_secs_f64()))
    }
}

impl std::fmt::Display for Learner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// The learner settings a caller may change; the rest are each learner's defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnerSettings {
    /// LfD-IRL: initial step size.
    pub alpha0: f64,
    /// LfD-IRL: gradient steps per demonstration.
    pub steps: usize,
    /// Projection and max-ent: most iterations (one MDP solve each).
    pub iterations: usize,
}

impl Default for LearnerSettings {
    fn default() -> Self {
        let lfd = LfdIrl::default();
        LearnerSettings {
            alpha0: lfd.alpha0,
            steps: lfd.steps,
            iterations: Projection::default().max_iterations,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An open `w` × `h` grid with two basis functions: x position and y position, both
    /// scaled to [0, 1].
    fn ramp(w: usize, h: usize, gamma: f64) -> (GridMdp, Basis) {
        let mdp = GridMdp::new(w, h, vec![false; w * h], gamma, 0.0).unwrap();
        let x: Vec<f64> = (0..w * h).map(|s| (s % w) as f64 / (w - 1) as f64).collect();
        let y: Vec<f64> = (0..w * h).map(|s| (s / w) as f64 / (h - 1) as f64).collect();
        let basis = Basis::from_features(w, h, vec!["x".into(), "y".into()], vec![x, y]).unwrap();
        (mdp, basis)
    }

    /// A demonstration walking with `action` from `start` for `steps` steps (no slip).
    fn walk(mdp: &GridMdp, start: usize, action: u8, steps: usize) -> Demonstration {
        let mut states = vec![start];
        for _ in 0..steps {
            let s = *states.last().unwrap();
            states.push(mdp.successor(s, Action::from_index(usize::from(action)).unwrap()));
        }
        Demonstration {
            states,
            actions: vec![action; steps],
        }
    }

    /// θ of the simplex projection found by bisection on Σ max(v − θ, 0) = 1: independent of
    /// the sort-based algorithm.
    fn projection_by_bisection(v: &[f64]) -> Vec<f64> {
        let mass = |theta: f64| v.iter().map(|x| (x - theta).max(0.0)).sum::<f64>();
        let (mut lo, mut hi) = (
            v.iter().cloned().fold(f64::INFINITY, f64::min) - 1.0,
            v.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        );
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mass(mid) > 1.0 { lo = mid } else { hi = mid }
        }
        v.iter().map(|x| (x - 0.5 * (lo + hi)).max(0.0)).collect()
    }

    #[test]
    fn simplex_projection_matches_bisection_on_the_kkt_conditions() {
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 6.0 - 3.0
        };
        for n in [1, 2, 3, 5, 9] {
            for _ in 0..50 {
                let v: Vec<f64> = (0..n).map(|_| next()).collect();
                let fast = project_simplex(&v);
                let slow = projection_by_bisection(&v);
                assert!((fast.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                assert!(fast.iter().all(|&w| w >= 0.0));
                for (a, b) in fast.iter().zip(&slow) {
                    assert!((a - b).abs() < 1e-9, "{v:?}: {fast:?} vs {slow:?}");
                }
            }
        }
        // A point already on the simplex is its own projection.
        assert_eq!(project_simplex(&[0.2, 0.3, 0.5]), vec![0.2, 0.3, 0.5]);
    }

    #[test]
    fn feature_gain_telescopes_when_gamma_is_one() {
        // method.md §4: with gamma = 1 and s'_t = s_{t+1}, Delta_q = phi(s_end) - phi(s_start).
        let (mdp, basis) = ramp(6, 5, 0.9);
        let demo = Demonstration {
            states: vec![0, 1, 7, 8, 14, 13],
            actions: vec![3, 1, 3, 1, 2],
        };
        demo.validate(&mdp).unwrap();
        let gain = LfdIrl::feature_gain(&basis, &demo, 1.0);
        let (start, end) = (demo.states[0], *demo.states.last().unwrap());
        for (k, g) in gain.iter().enumerate() {
            let expected = basis.features[k][end] - basis.features[k][start];
            assert!((g - expected).abs() < 1e-12, "feature {k}: {g} vs {expected}");
        }
    }

    #[test]
    fn feature_gain_discounts_from_gamma_to_the_first_power() {
        // Walking right 3 steps on the x ramp of a 4-wide grid gains 1/3 per step:
        // Delta_x = (g + g^2 + g^3) / 3, Delta_y = 0.
        let (mdp, basis) = ramp(4, 4, 0.9);
        let g: f64 = 0.8;
        let gain = LfdIrl::feature_gain(&basis, &walk(&mdp, 0, 3, 3), g);
        assert!((gain[0] - (g + g * g + g * g * g) / 3.0).abs() < 1e-12);
        assert_eq!(gain[1], 0.0);
    }

    #[test]
    fn lfd_is_pulled_to_a_vertex_with_large_steps_and_stays_inside_with_small_ones() {
        // method.md §4: U_q is linear, so its maximiser over the simplex is the vertex of the
        // largest gain component. Demonstrations walking right (gain on x only):
        let (mdp, basis) = ramp(8, 8, 0.95);
        let demos: Vec<Demonstration> = (0..4).map(|r| walk(&mdp, r * 8, 3, 6)).collect();
        let big = LfdIrl {
            gamma: 0.95,
            alpha0: 10.0,
            steps: 20,
            decay: 0.9,
        };
        let w = big.learn(&mdp, &basis, &demos).unwrap().weights;
        assert_eq!(w, vec![1.0, 0.0], "large steps reach the vertex");
        let small = LfdIrl {
            gamma: 0.95,
            alpha0: 0.01,
            steps: 1,
            decay: 0.9,
        };
        let w = small.learn(&mdp, &basis, &demos).unwrap().weights;
        assert!(
            w[0] > 0.5 && w[0] < 1.0 && w[1] > 0.0,
            "small steps stay inside: {w:?}"
        );
        // The result depends on the step size: exactly the first step's value for one demo.
        let one = small.learn(&mdp, &basis, &demos[..1]).unwrap().weights;
        let gain = LfdIrl::feature_gain(&basis, &demos[0], 0.95);
        let expected = project_simplex(&[0.5 + 0.01 * gain[0], 0.5 + 0.01 * gain[1]]);
        assert!((one[0] - expected[0]).abs() < 1e-15);
    }

    #[test]
    fn lfd_recovers_the_direction_of_a_clear_expert() {
        // An expert that walks down (increasing y) puts all weight on y.
        let (mdp, basis) = ramp(8, 8, 0.95);
        let demos: Vec<Demonstration> = (0..8).map(|c| walk(&mdp, c, 1, 7)).collect();
        let learned = LfdIrl {
            alpha0: 1.0,
            ..LfdIrl::default()
        }
        .learn(&mdp, &basis, &demos)
        .unwrap();
        assert!(learned.weights[1] > 0.99, "{:?}", learned.weights);
        assert_eq!(learned.mdp_solves, 0);
    }

    #[test]
    fn empirical_and_exact_feature_expectations_agree_for_a_deterministic_expert() {
        // With no slip and no noise, the exact expectation of the expert's own policy from
        // the demonstrations' starts equals the empirical one.
        let (mdp, basis) = ramp(7, 5, 0.9);
        let policy = vec![3i8; 35]; // always right
        let demos: Vec<Demonstration> = [0usize, 8, 16].iter().map(|&s| walk(&mdp, s, 3, 9)).collect();
        let empirical = empirical_feature_expectations(&basis, &demos, 0.9);
        let exact = feature_expectations(&mdp, &basis, PolicyRef::Deterministic(&policy), &demos).unwrap();
        for (a, b) in empirical.iter().zip(&exact) {
            assert!((a - b).abs() < 1e-12, "{empirical:?} vs {exact:?}");
        }
    }

    #[test]
    fn baselines_and_metrics_rank_a_good_and_a_bad_reward() {
        let (mdp, basis) = ramp(8, 8, 0.9);
        let truth = [0.0, 1.0];
        let solver = ValueIteration::default();
        let perfect = evaluate(&mdp, &basis, &truth, &truth, &solver).unwrap();
        assert!(
            perfect.evd.abs() < 1e-9
                && (perfect.agreement - 1.0).abs() < 1e-12
                && (perfect.cosine - 1.0).abs() < 1e-12
        );
        let wrong = evaluate(&mdp, &basis, &truth, &[1.0, 0.0], &solver).unwrap();
        assert!(
            wrong.evd > 0.1 && wrong.agreement < 0.5 && wrong.cosine.abs() < 1e-12,
            "{wrong:?}"
        );
        // Projection and max-ent learn something at least as good as the wrong reward from
        // an expert walking down.
        let demos: Vec<Demonstration> = (0..8).map(|c| walk(&mdp, c, 1, 7)).collect();
        for learned in [
            Projection::default().learn(&mdp, &basis, &demos).unwrap(),
            MaxEnt::default().learn(&mdp, &basis, &demos).unwrap(),
        ] {
            assert!(learned.mdp_solves >= 1);
            let score = evaluate(&mdp, &basis, &truth, &learned.weights, &solver).unwrap();
            assert!(
                score.evd < wrong.evd && score.cosine > 0.5,
                "{learned:?}: {score:?}"
            );
        }
    }

    #[test]
    fn invalid_demonstrations_are_errors_not_panics() {
        let (mdp, basis) = ramp(4, 4, 0.9);
        let cases = [
            Demonstration {
                states: vec![0],
                actions: vec![],
            },
            Demonstration {
                states: vec![0, 99],
                actions: vec![3],
            },
            Demonstration {
                states: vec![0, 1],
                actions: vec![7],
            },
            Demonstration {
                states: vec![0, 10],
                actions: vec![3],
            },
        ];
        for demo in cases {
            assert!(
                LfdIrl::default()
                    .learn(&mdp, &basis, std::slice::from_ref(&demo))
                    .is_err(),
                "{demo:?}"
            );
        }
        assert!(matches!(
            LfdIrl::default().learn(&mdp, &basis, &[]),
            Err(LearnError::NoDemonstrations)
        ));
    }
}
