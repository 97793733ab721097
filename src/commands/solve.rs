//! `sarex solve`.

use std::path::Path;
use std::time::Instant;

use sarex_core::mdp::{GridMdp, Threads, ValueIteration};
use serde::{Deserialize, Serialize};

use crate::cli::SolveArgs;
use crate::files::{self, FileError};

/// The MDP file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MdpFile {
    width: usize,
    height: usize,
    #[serde(default)]
    blocked: Option<Vec<u8>>,
    reward: Vec<f64>,
    gamma: f64,
    slip: f64,
    epsilon: f64,
}

/// The solution file.
#[derive(Debug, Serialize)]
struct SolutionFile<'a> {
    values: &'a [f64],
    policy: &'a [i8],
    iterations: usize,
    solve_seconds: f64,
}

fn load(path: &Path) -> Result<(GridMdp, Vec<f64>, f64), FileError> {
    let (file, text): (MdpFile, String) = files::read_json(path)?;
    let key = |k: &str, m: String| files::key_error(path, &text, k, m);
    let cells = file
        .width
        .checked_mul(file.height)
        .filter(|&c| c > 0)
        .ok_or_else(|| {
            key(
                "width",
                format!(
                    "the grid {} x {} has no cells or too many",
                    file.width, file.height
                ),
            )
        })?;
    if file.reward.len() != cells {
        return Err(key(
            "reward",
            format!(
                "has {} entries, expected width * height = {cells}",
                file.reward.len()
            ),
        ));
    }
    if let Some(i) = file.reward.iter().position(|r| !r.is_finite()) {
        return Err(key("reward", format!("entry {i} is not finite")));
    }
    let blocked = match &file.blocked {
        None => vec![false; cells],
        Some(b) if b.len() != cells => {
            return Err(key(
                "blocked",
                format!("has {} entries, expected width * height = {cells}", b.len()),
            ));
        }
        Some(b) => match b.iter().position(|&v| v > 1) {
            Some(i) => return Err(key("blocked", format!("entry {i} is {}, expected 0 or 1", b[i]))),
            None => b.iter().map(|&v| v == 1).collect(),
        },
    };
    if !(file.epsilon > 0.0 && file.epsilon.is_finite()) {
        return Err(key(
            "epsilon",
            format!("{} is not a positive number", file.epsilon),
        ));
    }
    let mdp = GridMdp::new(file.width, file.height, blocked, file.gamma, file.slip).map_err(|e| {
        let field = if e.to_string().contains("slip") {
            "slip"
        } else {
            "gamma"
        };
        key(field, e.to_string())
    })?;
    Ok((mdp, file.reward, file.epsilon))
}

/// Solves the MDP file and writes the solution.
pub fn solve(args: &SolveArgs) -> anyhow::Result<()> {
    let (mdp, reward, epsilon) = load(&args.mdp)?;
    let solver = ValueIteration {
        epsilon,
        max_iterations: args.max_iterations,
        threads: if args.threads == Some(1) {
            Threads::Single
        } else {
            Threads::Auto
        },
        ..ValueIteration::default()
    };
    let pool = super::thread_pool(args.threads)?;
    let started = Instant::now();
    let solution = pool.install(|| solver.solve(&mdp, &reward, None))?;
    let solve_seconds = started.elapsed().as_secs_f64();
    if !solution.converged {
        eprintln!(
            "warning: not converged after {} sweeps (--max-iterations); the policy may not be epsilon-optimal",
            solution.iterations
        );
    }
    files::write_json(
        &args.out,
        &SolutionFile {
            values: &solution.values,
            policy: &solution.policy,
            iterations: solution.iterations,
            solve_seconds,
        },
    )?;
    eprintln!(
        "solved {} x {} in {} sweeps, {:.4} s ({:.0} M backups/s)",
        mdp.width(),
        mdp.height(),
        solution.iterations,
        solve_seconds,
        solution.backups as f64 / solve_seconds / 1e6
    );
    Ok(())
}
