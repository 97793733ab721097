//! `sarex gen demos` and `sarex learn reward`, and the basis file they share.

use std::path::Path;

use sarex_core::costmap::Basis;
use sarex_core::generate::demos::{self, DemoSpec, IrlProblem, ProblemSpec};
use sarex_core::generate::world::WorldSpec;
use sarex_core::irl::Demonstration;
use sarex_core::mdp::{GridMdp, ValueIteration};
use serde::{Deserialize, Serialize};

use crate::cli::{GenDemosArgs, LearnRewardArgs};
use crate::files::{self, FileError};

/// One basis function in the basis file.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureFile {
    /// Name, e.g. `value_fork` or `clearance_0.5m`.
    pub name: String,
    /// Values over the cells, row-major.
    pub values: Vec<f64>,
}

/// The basis file: the grid MDP and the basis functions over it.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BasisFile {
    /// Grid width in cells.
    pub width: usize,
    /// Grid height in cells.
    pub height: usize,
    /// Cell side (m).
    pub resolution: f64,
    /// 0/1 per cell, row-major; 1 = occupied.
    pub blocked: Vec<u8>,
    /// Discount factor.
    pub gamma: f64,
    /// Slip probability.
    pub slip: f64,
    /// The basis functions.
    pub features: Vec<FeatureFile>,
}

/// The ground-truth file written next to generated demonstrations.
#[derive(Debug, Serialize, Deserialize)]
pub struct TruthFile {
    /// Basis function names.
    pub names: Vec<String>,
    /// ω*.
    pub weights: Vec<f64>,
    /// The search targets behind the value maps.
    pub targets: Vec<String>,
}

/// The weights file.
#[derive(Debug, Serialize, Deserialize)]
pub struct WeightsFile {
    /// Learner used.
    pub method: String,
    /// Basis function names.
    pub names: Vec<String>,
    /// ω.
    pub weights: Vec<f64>,
    /// MDP solves performed while learning.
    pub mdp_solves: usize,
    /// Outer iterations.
    pub iterations: usize,
    /// Wall time of learning alone (s), file input and output excluded.
    pub learn_seconds: f64,
}

fn basis_file(problem: &IrlProblem) -> BasisFile {
    BasisFile {
        width: problem.world.width,
        height: problem.world.height,
        resolution: problem.world.resolution_m,
        blocked: problem.world.occupied.iter().map(|&o| u8::from(o)).collect(),
        gamma: problem.mdp.gamma(),
        slip: problem.mdp.slip(),
        features: problem
            .basis
            .names
            .iter()
            .zip(&problem.basis.features)
            .map(|(name, values)| FeatureFile {
                name: name.clone(),
                values: values.clone(),
            })
            .collect(),
    }
}

/// Most grid cells per side `gen demos` builds (as `sarex valuemap`).
const MAX_SIDE: usize = 4096;
/// Most demonstration states `gen demos` writes (count × length).
const MAX_DEMO_STATES: usize = 10_000_000;

/// Generates a problem and its demonstrations, once its sizes are within their stated limits.
pub fn gen_demos(args: &GenDemosArgs) -> anyhow::Result<()> {
    use sarex_stage_runtime::kind::{CELL_SIDE_M, MIN_WORLD_SIDE};
    let min_side = MIN_WORLD_SIDE as usize;
    for (flag, side) in [("--width", args.width), ("--height", args.height)] {
        anyhow::ensure!(
            (min_side..=MAX_SIDE).contains(&side),
            "{flag} {side}: a world side is {min_side} to {MAX_SIDE} cells"
        );
    }
    anyhow::ensure!(
        CELL_SIDE_M.contains(args.resolution),
        "--resolution {}: a cell side (m) is in {CELL_SIDE_M}",
        args.resolution
    );
    anyhow::ensure!(
        args.count >= 1 && args.length >= 1 && args.count.saturating_mul(args.length) <= MAX_DEMO_STATES,
        "--count {} --length {}: at least 1 each and at most {MAX_DEMO_STATES} states in all",
        args.count,
        args.length
    );
    anyhow::ensure!(
        (1..=sarex_ipc_types::MAX_TARGETS).contains(&args.targets),
        "--targets {}: 1 to {}",
        args.targets,
        sarex_ipc_types::MAX_TARGETS
    );
    anyhow::ensure!((0.0..1.0).contains(&args.gamma), "--gamma must be within [0, 1)");
    anyhow::ensure!((0.0..=1.0).contains(&args.slip), "--slip must be within [0, 1]");
    let spec = ProblemSpec {
        world: WorldSpec {
            width: args.width,
            height: args.height,
            resolution_m: args.resolution,
            complete_concepts: false,
            drop_probability: 0.0,
        },
        targets: args.targets,
        gamma: args.gamma,
        slip: args.slip,
        ..ProblemSpec::default()
    };
    anyhow::ensure!((0.0..=1.0).contains(&args.noise), "--noise must be within [0, 1]");
    let problem = IrlProblem::generate(&spec, args.seed)?;
    if problem.targets.len() < args.targets {
        eprintln!(
            "warning: the {} x {} world holds only {} candidate target class(es) of the {} asked for",
            args.width,
            args.height,
            problem.targets.len(),
            args.targets
        );
    }
    let policy = problem.expert_policy(&ValueIteration::default())?;
    let demo_spec = DemoSpec {
        count: args.count,
        length: args.length,
        epsilon: args.noise,
    };
    let demonstrations = demos::demonstrate(&problem.mdp, &policy, &demo_spec, args.seed);
    files::write_json(&args.basis_out, &basis_file(&problem))?;
    if let Some(path) = &args.truth_out {
        files::write_json(
            path,
            &TruthFile {
                names: problem.basis.names.clone(),
                weights: problem.true_weights.clone(),
                targets: problem.targets.clone(),
            },
        )?;
    }
    files::write_jsonl(&args.out, &demonstrations)?;
    eprintln!(
        "wrote {} demonstrations of {} steps on a {} x {} map ({} basis functions) to {}",
        demonstrations.len(),
        args.length,
        args.width,
        args.height,
        problem.basis.len(),
        args.out.display()
    );
    Ok(())
}

/// Reads a basis file into the MDP and basis it describes.
pub fn load_basis(path: &Path) -> Result<(GridMdp, Basis), FileError> {
    let (file, text): (BasisFile, String) = files::read_json(path)?;
    let key = |k: &str, m: String| files::key_error(path, &text, k, m);
    let cells = file.width * file.height;
    if file.blocked.len() != cells {
        return Err(key(
            "blocked",
            format!(
                "has {} entries, expected width * height = {cells}",
                file.blocked.len()
            ),
        ));
    }
    if let Some(i) = file.blocked.iter().position(|&b| b > 1) {
        return Err(key(
            "blocked",
            format!("entry {i} is {}, expected 0 or 1", file.blocked[i]),
        ));
    }
    let mdp = GridMdp::new(
        file.width,
        file.height,
        file.blocked.iter().map(|&b| b == 1).collect(),
        file.gamma,
        file.slip,
    )
    .map_err(|e| key("gamma", e.to_string()))?;
    for (k, feature) in file.features.iter().enumerate() {
        if feature.values.len() != cells {
            return Err(files::nth_key_error(
                path,
                &text,
                "values",
                k,
                format!(
                    "feature `{}` has {} values, expected {cells}",
                    feature.name,
                    feature.values.len()
                ),
            ));
        }
        if feature.values.iter().any(|v| !v.is_finite()) {
            return Err(files::nth_key_error(
                path,
                &text,
                "values",
                k,
                format!("feature `{}` has a non-finite value", feature.name),
            ));
        }
    }
    let (names, features) = file.features.into_iter().map(|f| (f.name, f.values)).unzip();
    let basis = Basis::from_features(file.width, file.height, names, features)
        .map_err(|e| key("features", e.to_string()))?;
    Ok((mdp, basis))
}

/// Reads demonstrations and checks each against the MDP, reporting the line of a bad one.
pub fn load_demos(path: &Path, mdp: &GridMdp) -> Result<Vec<Demonstration>, FileError> {
    let records: Vec<(usize, Demonstration)> = files::read_jsonl(path)?;
    records
        .into_iter()
        .map(|(line, demo)| {
            demo.validate(mdp).map_err(|e| FileError::At {
                path: path.to_owned(),
                line,
                column: 1,
                message: e.to_string(),
            })?;
            Ok(demo)
        })
        .collect()
}

/// Learns weights with the chosen method.
pub fn learn(args: &LearnRewardArgs) -> anyhow::Result<()> {
    let (mdp, basis) = load_basis(&args.basis)?;
    let demonstrations = load_demos(&args.demos, &mdp)?;
    let settings = sarex_core::irl::LearnerSettings {
        alpha0: args.alpha0,
        steps: args.steps,
        iterations: args.iterations,
    };
    let (learned, learn_seconds) =
        args.method
            .learner()
            .learn_timed(&settings, &mdp, &basis, &demonstrations)?;
    let method = args.method.name();
    files::write_json(
        &args.out,
        &WeightsFile {
            method: method.to_owned(),
            names: basis.names.clone(),
            weights: learned.weights,
            mdp_solves: learned.mdp_solves,
            iterations: learned.iterations,
            learn_seconds,
        },
    )?;
    eprintln!(
        "{method}: learned {} weights from {} demonstrations in {:.4} s ({} MDP solves) -> {}",
        basis.len(),
        demonstrations.len(),
        learn_seconds,
        learned.mdp_solves,
        args.out.display()
    );
    Ok(())
}
