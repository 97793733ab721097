//! `sarex eval explore`: seeded episodes per policy, and the object-search table (method.md §6).

use std::path::Path;

use rayon::prelude::*;
use sarex_core::search::metrics::{self, SplEpisode};
use serde::Serialize;

use crate::episode::{self, Episode, EpisodeError, Outcome, Setup};

/// The policies `sarex eval explore` knows, in table order, with what each changes in the
/// pipeline file: the policy stage's method and weights, and for `lfd-static` the value map
/// stage's belief (the seed's static value maps).
pub const POLICIES: &[(&str, &str)] = &[
    (
        "lfd",
        "LfD-IRL weights (the seed's learner) over the belief basis",
    ),
    (
        "lfd-static",
        "LfD-IRL weights over the seed's static value maps (belief = false)",
    ),
    (
        "projection",
        "projection-method weights (Abbeel & Ng 2004) from the task's demonstrations",
    ),
    (
        "projection-static",
        "projection-method weights from the seed's static-basis demonstrations",
    ),
    (
        "maxent",
        "max-ent IRL weights (Ziebart et al. 2008) from the task's demonstrations",
    ),
    (
        "maxent-static",
        "max-ent IRL weights from the seed's static-basis demonstrations",
    ),
    ("greedy", "shortest path to the first value map's arg-max"),
    ("frontier", "nearest frontier (Yamauchi 1997)"),
    ("random", "seeded random walk"),
    ("oracle", "shortest tour to the true targets' viewpoints"),
];

/// The overrides of the pipeline file that make `policy`.
pub fn overrides(policy: &str) -> Option<Vec<(&'static str, &'static str, toml::Value)>> {
    let s = |v: &str| toml::Value::String(v.to_owned());
    let method = |m: &str| ("policy", "method", s(m));
    let weights = |w: &str| ("policy", "weights", s(w));
    Some(match policy {
        "lfd" => vec![method("lfd"), weights("models/weights-lfd.json")],
        "lfd-static" => vec![
            method("lfd"),
            weights("models/weights-lfd.json"),
            ("valuemap", "belief", toml::Value::Boolean(false)),
            ("valuemap", "explore", toml::Value::Boolean(false)),
        ],
        "projection" => vec![method("projection"), weights("models/weights-projection.json")],
        "projection-static" => vec![
            method("projection"),
            weights("models/weights-projection-static.json"),
        ],
        "maxent" => vec![method("maxent"), weights("models/weights-maxent.json")],
        "maxent-static" => vec![method("maxent"), weights("models/weights-maxent-static.json")],
        "greedy" | "frontier" | "random" | "oracle" => vec![method(policy)],
        _ => return None,
    })
}

/// One policy's row of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// Policy name.
    pub policy: String,
    /// Episodes run.
    pub episodes: usize,
    /// Share of episodes where every present target was found and every absent one declared
    /// absent (0..1).
    pub success_rate: f64,
    /// 95 % Wilson interval of the success rate.
    pub success_interval: (f64, f64),
    /// Success weighted by path length (Anderson et al. 2018).
    pub spl: f64,
    /// 95 % percentile-bootstrap interval of the SPL.
    pub spl_interval: (f64, f64),
    /// Mean steps per episode.
    pub mean_steps: f64,
    /// Targets found.
    pub targets_found: usize,
    /// Targets the world held.
    pub targets_present: usize,
    /// Targets the world did not hold.
    pub targets_absent: usize,
    /// Targets correctly declared absent.
    pub absent_declared: usize,
    /// Targets declared absent that the world held.
    pub false_absent: usize,
    /// Episodes in which no target was chosen.
    pub no_targets: usize,
}

/// The table's rows and every episode behind them.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// One row per policy, in the order asked for.
    pub rows: Vec<Row>,
    /// Every episode, per policy.
    pub episodes: Vec<(String, Vec<Episode>)>,
}

/// What to run.
#[derive(Debug, Clone)]
pub struct Options<'a> {
    /// The pipeline file whose stages' parameters the episodes use.
    pub pipeline: &'a Path,
    /// Policy names ([`POLICIES`]).
    pub policies: Vec<String>,
    /// Episodes per policy.
    pub episodes: usize,
    /// Seed of the first episode; episode e has seed `first_seed + e`.
    pub first_seed: u64,
    /// Step budget per episode.
    pub max_steps: u64,
}

/// Runs every policy on the same seeds (episodes in parallel over rayon's pool), calling
/// `tick` after each episode.
pub fn run(options: &Options<'_>, tick: &(dyn Fn() + Sync)) -> Result<Report, EpisodeError> {
    let mut setups = Vec::new();
    for name in &options.policies {
        let over = overrides(name).ok_or_else(|| EpisodeError::Stage {
            stage: "policy",
            message: format!(
                "unknown policy `{name}` (one of {})",
                POLICIES.iter().map(|p| p.0).collect::<Vec<_>>().join(", ")
            ),
        })?;
        setups.push((name.clone(), Setup::from_pipeline(options.pipeline, &over)?));
    }
    let jobs: Vec<(usize, u64)> = (0..setups.len())
        .flat_map(|p| (0..options.episodes as u64).map(move |e| (p, e)))
        .collect();
    let results: Vec<Result<(usize, Episode), EpisodeError>> = jobs
        .par_iter()
        .map(|&(p, e)| {
            let seed = options.first_seed + e;
            let (episode, _) = episode::run(&setups[p].1, seed, options.max_steps, false)?;
            tick();
            Ok((p, episode))
        })
        .collect();
    let mut per_policy: Vec<Vec<Episode>> = vec![Vec::new(); setups.len()];
    for r in results {
        let (p, episode) = r?;
        per_policy[p].push(episode);
    }
    let rows = setups
        .iter()
        .zip(&per_policy)
        .map(|((name, _), episodes)| row(name, episodes))
        .collect();
    Ok(Report {
        rows,
        episodes: setups.into_iter().map(|(n, _)| n).zip(per_policy).collect(),
    })
}

/// The table row of `episodes`.
pub fn row(policy: &str, episodes: &[Episode]) -> Row {
    let n = episodes.len();
    let successes = episodes.iter().filter(|e| e.success).count();
    let spl_terms: Vec<f64> = episodes
        .iter()
        .map(|e| {
            metrics::spl_term(&SplEpisode {
                success: e.success && e.shortest_m.is_finite(),
                shortest_m: if e.shortest_m.is_finite() {
                    e.shortest_m
                } else {
                    0.0
                },
                taken_m: e.taken_m,
            })
        })
        .collect();
    let count = |f: &dyn Fn(&episode::TargetResult) -> bool| {
        episodes.iter().flat_map(|e| &e.targets).filter(|t| f(t)).count()
    };
    Row {
        policy: policy.to_owned(),
        episodes: n,
        success_rate: if n > 0 { successes as f64 / n as f64 } else { 0.0 },
        success_interval: metrics::wilson_interval(successes, n, 1.959_964),
        spl: if n > 0 {
            spl_terms.iter().sum::<f64>() / n as f64
        } else {
            0.0
        },
        spl_interval: metrics::bootstrap_mean_interval(&spl_terms, 2000, 0.95, 0x5b1),
        mean_steps: if n > 0 {
            episodes.iter().map(|e| f64::from(e.steps)).sum::<f64>() / n as f64
        } else {
            0.0
        },
        targets_found: count(&|t| t.outcome == Outcome::Found),
        targets_present: count(&|t| t.in_world),
        targets_absent: count(&|t| !t.in_world),
        absent_declared: count(&|t| t.outcome == Outcome::Absent),
        false_absent: count(&|t| t.outcome == Outcome::FalseAbsent),
        no_targets: episodes.iter().filter(|e| e.targets.is_empty()).count(),
    }
}

/// The CSV of the rows, header first.
pub fn csv(rows: &[Row]) -> String {
    let mut out = String::from(
        "policy,episodes,success_rate,success_lo,success_hi,spl,spl_lo,spl_hi,mean_steps,targets_found,targets_present,targets_absent,absent_declared,false_absent,no_targets\n",
    );
    for r in rows {
        out.push_str(&format!(
            "{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.1},{},{},{},{},{},{}\n",
            r.policy,
            r.episodes,
            r.success_rate,
            r.success_interval.0,
            r.success_interval.1,
            r.spl,
            r.spl_interval.0,
            r.spl_interval.1,
            r.mean_steps,
            r.targets_found,
            r.targets_present,
            r.targets_absent,
            r.absent_declared,
            r.false_absent,
            r.no_targets
        ));
    }
    out
}

/// The table a person reads.
pub fn table(rows: &[Row]) -> String {
    let mut out = format!(
        "{:<17} {:>4} {:>22} {:>22} {:>6} {:>13} {:>13} {:>6}\n",
        "policy",
        "eps",
        "success [95% CI]",
        "SPL [95% CI]",
        "steps",
        "found/present",
        "absent ok/all",
        "false"
    );
    for r in rows {
        out.push_str(&format!(
            "{:<17} {:>4} {:>6.2} [{:>5.2}, {:>5.2}]   {:>6.3} [{:>5.3}, {:>5.3}] {:>6.1} {:>13} {:>13} {:>6}\n",
            r.policy,
            r.episodes,
            r.success_rate,
            r.success_interval.0,
            r.success_interval.1,
            r.spl,
            r.spl_interval.0,
            r.spl_interval.1,
            r.mean_steps,
            format!("{}/{}", r.targets_found, r.targets_present),
            format!("{}/{}", r.absent_declared, r.targets_absent),
            r.false_absent
        ));
    }
    out
}
