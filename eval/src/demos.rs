//! Demonstrations from the task itself (method.md §4 and §6): an expert that knows where the
//! targets are — the `oracle` policy, moving along shortest paths to viewpoints of them — in
//! generated households, recorded over the very basis the value map stage builds, and the
//! reward weights LfD-IRL learns from them.
//!
//! The basis changes along an episode (the belief falls where the robot looks), so each
//! transition's feature difference is taken in the basis of its own step:
//! Δ_q = Σ_t γ^t (φ_t(s_{t+1}) − φ_t(s_t)) over the steps t of episode q, which is what
//! [`LfdIrl::learn_gains`] takes.
//!
//! The projection method and max-ent IRL match feature expectations instead,
//! μ = E[Σ_t γ^t φ_t(s_t)], the expert's against the learner's. Neither can solve for the
//! learner's μ in closed form here (the basis changes with every look), so both estimate it by
//! running the policy the stage runs, with the candidate weights, on the demonstrations'
//! households ([`feature_expectations`]).

use std::ops::Range;

use rayon::prelude::*;
use sarex_core::irl::{Learned, LfdIrl};
use sarex_ipc_types::{BasisMaps, MAX_COSTMAPS, MAX_TARGETS};
use serde::Serialize;

use crate::episode::{self, EpisodeError, Setup, Step};

/// The feature layout of the weights: `value_0 … value_{K−1}`, `explore`, then the
/// clearances, with K the value map stage's `targets`. A step with fewer value maps open
/// contributes 0 to the missing ones.
pub fn feature_names(setup: &Setup) -> Vec<String> {
    let mut names: Vec<String> = (0..setup.valuemap.targets.min(MAX_TARGETS))
        .map(|k| format!("value_{k}"))
        .collect();
    if setup.valuemap.explore {
        names.push("explore".into());
    }
    for rho in setup.valuemap.radii_m.iter().take(MAX_COSTMAPS) {
        names.push(format!("clearance_{rho}m"));
    }
    names
}

/// φ(s) of a basis payload in the layout of [`feature_names`].
fn phi(basis: &BasisMaps, s: usize, k: usize, explore: bool, h: usize) -> Vec<f64> {
    let mut out = vec![0.0; k + usize::from(explore) + h];
    let kv = usize::from(basis.num_values).min(k);
    for (i, o) in out.iter_mut().enumerate().take(kv) {
        *o = f64::from(basis.features[i][s]);
    }
    let mut row = usize::from(basis.num_values);
    if explore && basis.num_explore > 0 {
        out[k] = f64::from(basis.features[row][s]);
        row += 1;
    }
    let base = k + usize::from(explore);
    for c in 0..h.min(usize::from(basis.num_costmaps)) {
        out[base + c] = f64::from(basis.features[row + c][s]);
    }
    out
}

/// The recorded demonstrations.
#[derive(Debug, Clone, Serialize)]
pub struct TaskDemos {
    /// The feature layout.
    pub names: Vec<String>,
    /// Δ_q per episode, in seed order.
    pub gains: Vec<Vec<f64>>,
    /// μ_q = Σ_t γ^t φ_t(s_t) per episode, in seed order.
    pub expectations: Vec<Vec<f64>>,
    /// Transitions recorded.
    pub transitions: usize,
    /// Episodes whose expert found every present target.
    pub successes: usize,
}

/// One expert episode's gain, transitions and whether it succeeded.
struct Recorded {
    gain: Vec<f64>,
    expectation: Vec<f64>,
    steps: usize,
    success: bool,
}

/// Records the expert (`setup` with the `oracle` method) on `seeds`, discount `gamma`.
pub fn record(
    setup: &Setup,
    seeds: Range<u64>,
    max_steps: u64,
    gamma: f64,
) -> Result<TaskDemos, EpisodeError> {
    let names = feature_names(setup);
    let k = setup.valuemap.targets.min(MAX_TARGETS);
    let explore = setup.valuemap.explore;
    let h = setup.valuemap.radii_m.len().min(MAX_COSTMAPS);
    let per_episode: Vec<Result<Recorded, EpisodeError>> = seeds
        .into_par_iter()
        .map(|seed| {
            let mut gain = vec![0.0; names.len()];
            let mut expectation = vec![0.0; names.len()];
            let mut discount = 1.0;
            let mut steps = 0usize;
            let (ep, _) = episode::run_observed(setup, seed, max_steps, false, &mut |step: &Step<'_>| {
                let a = phi(step.basis, step.from, k, explore, h);
                for (m, x) in expectation.iter_mut().zip(&a) {
                    *m += discount * x;
                }
                discount *= gamma;
                let b = phi(step.basis, step.to, k, explore, h);
                for ((g, x), y) in gain.iter_mut().zip(&a).zip(&b) {
                    *g += discount * (y - x);
                }
                steps += 1;
            })?;
            Ok(Recorded {
                gain,
                expectation,
                steps,
                success: ep.success,
            })
        })
        .collect();
    let mut demos = TaskDemos {
        names,
        gains: Vec::new(),
        expectations: Vec::new(),
        transitions: 0,
        successes: 0,
    };
    for r in per_episode {
        let r = r?;
        demos.gains.push(r.gain);
        demos.expectations.push(r.expectation);
        demos.transitions += r.steps;
        demos.successes += usize::from(r.success);
    }
    Ok(demos)
}

/// LfD-IRL (the seed's algorithm 1) on the recorded gains.
pub fn learn_lfd(demos: &TaskDemos, learner: &LfdIrl) -> Result<Learned, EpisodeError> {
    learner
        .learn_gains(&demos.gains)
        .map_err(|e| EpisodeError::Stage {
            stage: "policy",
            message: e.to_string(),
        })
}

/// The mean of `rows` (all of one length), or zeros of `len` without any.
fn mean(rows: &[Vec<f64>], len: usize) -> Vec<f64> {
    let mut out = vec![0.0; len];
    for row in rows {
        for (o, x) in out.iter_mut().zip(row) {
            *o += x / rows.len() as f64;
        }
    }
    out
}

/// `weights` (in the layout of [`feature_names`]) as the policy stage takes them.
pub fn policy_weights(setup: &Setup, weights: &[f64]) -> sarex_policy_stage::Weights {
    let k = setup.valuemap.targets.min(MAX_TARGETS);
    let explore = usize::from(setup.valuemap.explore);
    sarex_policy_stage::Weights {
        values: weights[..k].to_vec(),
        explore: (explore == 1).then(|| weights[k]),
        clearances: weights[k + explore..].to_vec(),
    }
}

/// Where and how the learner's policy is run to estimate its feature expectations: the
/// households (seeds), the step budget and the discount γ.
#[derive(Debug, Clone)]
pub struct Rollouts {
    /// The households, normally the demonstrations' own.
    pub seeds: Range<u64>,
    /// Step budget per episode.
    pub max_steps: u64,
    /// Discount γ.
    pub gamma: f64,
}

/// μ of the policy `setup` runs with `weights` (its method's greedy step on R = ωᵀφ), the
/// mean over the rollouts' seeds of Σ_t γ^t φ_t(s_t).
pub fn feature_expectations(
    setup: &Setup,
    weights: &[f64],
    rollouts: &Rollouts,
) -> Result<Vec<f64>, EpisodeError> {
    let mut learner = setup.clone();
    learner.policy.method = sarex_policy_stage::Method::Lfd;
    learner.weights = Some(policy_weights(setup, weights));
    let names = feature_names(setup);
    let recorded = record(
        &learner,
        rollouts.seeds.clone(),
        rollouts.max_steps,
        rollouts.gamma,
    )?;
    Ok(mean(&recorded.expectations, names.len()))
}

/// What the projection method or max-ent IRL learned: the weights, and ‖μ_E − μ(ω)‖ of every
/// iteration's candidate.
#[derive(Debug, Clone, Serialize)]
pub struct Matched {
    /// The weights (unit L2 norm) whose policy came closest to the expert's μ.
    pub weights: Vec<f64>,
    /// ‖μ_E − μ(ω_i)‖ per iteration i.
    pub distances: Vec<f64>,
}

fn unit(v: &[f64]) -> Vec<f64> {
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if norm > 0.0 {
        v.iter().map(|x| x / norm).collect()
    } else {
        v.to_vec()
    }
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}

/// The projection method (Abbeel & Ng 2004, §3.1): ω_i = μ_E − μ̄_{i−1}, μ_i the policy's
/// feature expectations under ω_i ([`feature_expectations`] on the rollouts' households, normally
/// the demonstrations'), and μ̄_i the projection of μ_E onto the line through μ̄_{i−1} and μ_i.
/// Starts from μ̄_0 = μ of the uniform weights, runs `iterations` candidates and keeps the one
/// whose μ came closest to μ_E.
pub fn learn_projection(
    setup: &Setup,
    demos: &TaskDemos,
    rollouts: &Rollouts,
    iterations: usize,
) -> Result<Matched, EpisodeError> {
    let n = demos.names.len();
    let expert = mean(&demos.expectations, n);
    let uniform = vec![1.0 / n as f64; n];
    let mut bar = feature_expectations(setup, &uniform, rollouts)?;
    let mut best = (distance(&expert, &bar), uniform);
    let mut distances = vec![best.0];
    for _ in 0..iterations {
        let w: Vec<f64> = unit(&expert.iter().zip(&bar).map(|(e, b)| e - b).collect::<Vec<_>>());
        let mu = feature_expectations(setup, &w, rollouts)?;
        let d = distance(&expert, &mu);
        distances.push(d);
        if d < best.0 {
            best = (d, w);
        }
        let step: Vec<f64> = mu.iter().zip(&bar).map(|(m, b)| m - b).collect();
        let len2: f64 = step.iter().map(|x| x * x).sum();
        if len2 <= f64::EPSILON {
            break;
        }
        let along: f64 = step
            .iter()
            .zip(expert.iter().zip(&bar))
            .map(|(s, (e, b))| s * (e - b))
            .sum::<f64>()
            / len2;
        for (b, s) in bar.iter_mut().zip(&step) {
            *b += along.clamp(0.0, 1.0) * s;
        }
    }
    Ok(Matched {
        weights: best.1,
        distances,
    })
}

/// Max-ent IRL (Ziebart et al. 2008): gradient ascent on the demonstrations' log-likelihood,
/// whose gradient is μ_E − E_ω μ; E_ω μ is estimated by the rollouts of
/// [`feature_expectations`] (the stage's greedy policy, not the soft-optimal one the model
/// defines: an approximation, stated so). Steps of `rate` / √(i + 1) from the uniform
/// weights; keeps the candidate whose μ came closest to μ_E.
pub fn learn_maxent(
    setup: &Setup,
    demos: &TaskDemos,
    rollouts: &Rollouts,
    iterations: usize,
    rate: f64,
) -> Result<Matched, EpisodeError> {
    let n = demos.names.len();
    let expert = mean(&demos.expectations, n);
    let mut w = vec![1.0 / n as f64; n];
    let mut best = (f64::INFINITY, w.clone());
    let mut distances = Vec::new();
    for i in 0..=iterations {
        let mu = feature_expectations(setup, &w, rollouts)?;
        let d = distance(&expert, &mu);
        distances.push(d);
        if d < best.0 {
            best = (d, w.clone());
        }
        let scale = rate / ((i + 1) as f64).sqrt();
        w = unit(
            &w.iter()
                .zip(expert.iter().zip(&mu))
                .map(|(w, (e, m))| w + scale * (e - m))
                .collect::<Vec<_>>(),
        );
    }
    Ok(Matched {
        weights: best.1,
        distances,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// The learners' bookkeeping on a tiny run (two households, ten steps): one distance per
    /// candidate, unit weights, and the kept candidate is the closest one.
    #[test]
    fn projection_and_maxent_keep_their_closest_candidate() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/default.toml");
        let expert = [("policy", "method", toml::Value::String("oracle".into()))];
        let demos = record(
            &Setup::from_pipeline(&path, &expert).unwrap(),
            10_000..10_002,
            10,
            0.95,
        )
        .unwrap();
        assert_eq!(demos.expectations.len(), 2);
        let setup = Setup::from_pipeline(&path, &[]).unwrap();
        let rollouts = Rollouts {
            seeds: 10_000..10_002,
            max_steps: 10,
            gamma: 0.95,
        };
        let projection = learn_projection(&setup, &demos, &rollouts, 2).unwrap();
        let maxent = learn_maxent(&setup, &demos, &rollouts, 2, 0.5).unwrap();
        for m in [&projection, &maxent] {
            assert_eq!(m.distances.len(), 3);
            assert_eq!(m.weights.len(), demos.names.len());
            assert!(m.distances.iter().all(|d| d.is_finite() && *d >= 0.0));
        }
        // The kept weights reproduce the smallest distance.
        let expert_mu = mean(&demos.expectations, demos.names.len());
        let mu = feature_expectations(&setup, &projection.weights, &rollouts).unwrap();
        let best = projection.distances.iter().copied().fold(f64::INFINITY, f64::min);
        assert!((distance(&expert_mu, &mu) - best).abs() < 1e-9);
        // The layout the policy stage takes: K values, the exploration weight, the clearances.
        let w = policy_weights(&setup, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(
            (w.values, w.explore, w.clearances),
            (vec![1.0, 2.0], Some(3.0), vec![4.0, 5.0, 6.0])
        );
    }
}
