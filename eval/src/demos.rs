//! Demonstrations from the task itself (method.md §4 and §6): an expert that knows where the
//! targets are — the `oracle` policy, moving along shortest paths to viewpoints of them — in
//! generated households, recorded over the very basis the value map stage builds, and the
//! reward weights LfD-IRL learns from them.
//!
//! The basis changes along an episode (the belief falls where the robot looks), so each
//! transition's feature difference is taken in the basis of its own step:
//! Δ_q = Σ_t γ^t (φ_t(s_{t+1}) − φ_t(s_t)) over the steps t of episode q, which is what
//! [`LfdIrl::learn_gains`] takes.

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
    /// Transitions recorded.
    pub transitions: usize,
    /// Episodes whose expert found every present target.
    pub successes: usize,
}

/// One expert episode's gain, transitions and whether it succeeded.
struct Recorded {
    gain: Vec<f64>,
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
            let mut discount = 1.0;
            let mut steps = 0usize;
            let (ep, _) = episode::run_observed(setup, seed, max_steps, false, &mut |step: &Step<'_>| {
                discount *= gamma;
                let a = phi(step.basis, step.from, k, explore, h);
                let b = phi(step.basis, step.to, k, explore, h);
                for ((g, x), y) in gain.iter_mut().zip(&a).zip(&b) {
                    *g += discount * (y - x);
                }
                steps += 1;
            })?;
            Ok(Recorded {
                gain,
                steps,
                success: ep.success,
            })
        })
        .collect();
    let mut demos = TaskDemos {
        names,
        gains: Vec::new(),
        transitions: 0,
        successes: 0,
    };
    for r in per_episode {
        let r = r?;
        demos.gains.push(r.gain);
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
