//! Expert demonstrations with ground truth: a generated world, its basis functions, a known
//! weight vector ω*, and trajectories that follow the optimal policy for R* = ω*ᵀφ.

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::scenes::SceneSampler;
use super::vocabulary::Vocabulary;
use super::world::{World, WorldError, WorldSpec};
use crate::costmap::{self, Basis};
use crate::irl::Demonstration;
use crate::mdp::{self, Action, GridMdp, ValueIteration};
use crate::semantics::{NamedDetection, SemanticModel};
use crate::spatial::{DEFAULT_SIGMA_MIN, GridSpec, Metric};

/// How to sample demonstrations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoSpec {
    /// Number of demonstrations.
    pub count: usize,
    /// Transitions per demonstration.
    pub length: usize,
    /// Probability that the expert takes a uniformly random action instead of the optimal one
    /// (epsilon noise; the MDP's slip acts on top of it).
    pub epsilon: f64,
}

impl Default for DemoSpec {
    fn default() -> Self {
        DemoSpec {
            count: 16,
            length: 40,
            epsilon: 0.1,
        }
    }
}

/// Samples demonstrations of `policy` on `mdp`: start cells uniform over the free cells, the
/// policy's action with probability 1 − ε (else a uniform action), successors drawn from the
/// MDP's slip model. Demonstration q depends only on (`seed`, q).
pub fn demonstrate(mdp: &GridMdp, policy: &[i8], spec: &DemoSpec, seed: u64) -> Vec<Demonstration> {
    let free: Vec<usize> = (0..mdp.num_cells()).filter(|&s| !mdp.is_blocked(s)).collect();
    if free.is_empty() {
        return Vec::new();
    }
    (0..spec.count)
        .map(|q| {
            let mut rng = super::rng(seed, (2 << 32) + q as u64);
            let mut s = free[rng.random_range(0..free.len())];
            let mut states = Vec::with_capacity(spec.length + 1);
            let mut actions = Vec::with_capacity(spec.length);
            states.push(s);
            for _ in 0..spec.length {
                let greedy = usize::try_from(policy[s]).ok().and_then(Action::from_index);
                let a = match greedy {
                    Some(a) if !rng.random_bool(spec.epsilon.clamp(0.0, 1.0)) => a,
                    _ => Action::ALL[rng.random_range(0..mdp::NUM_ACTIONS)],
                };
                s = mdp.sample_step(s, a, rng.random::<f64>());
                actions.push(a.index() as u8);
                states.push(s);
            }
            Demonstration { states, actions }
        })
        .collect()
}

/// Parameters of a ground-truth IRL problem.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProblemSpec {
    /// The map.
    pub world: WorldSpec,
    /// Number of search targets K (value-map basis functions).
    pub targets: usize,
    /// Discount γ.
    pub gamma: f64,
    /// Slip probability of the motion model.
    pub slip: f64,
    /// Costmap radii (m); each gives one clearance basis function.
    pub radii_m: Vec<f64>,
    /// Lower end of the basis range [−R_min, 1].
    pub r_min: f64,
    /// Training scenes for the spatial model behind the value maps.
    pub training_scenes: usize,
}

impl Default for ProblemSpec {
    fn default() -> Self {
        ProblemSpec {
            world: WorldSpec {
                width: 32,
                height: 32,
                resolution_m: 0.25,
                complete_concepts: false,
                drop_probability: 0.0,
            },
            targets: 3,
            gamma: 0.95,
            slip: 0.1,
            radii_m: costmap::DEFAULT_RADII_M.to_vec(),
            r_min: costmap::DEFAULT_R_MIN,
            training_scenes: 2000,
        }
    }
}

/// A ground-truth IRL problem: world, MDP, basis and the true weights.
#[derive(Debug, Clone)]
pub struct IrlProblem {
    /// The generated world.
    pub world: World,
    /// The grid MDP over its free cells.
    pub mdp: GridMdp,
    /// φ: K value maps (targets hidden in the world, valued from the other objects) and H
    /// clearances.
    pub basis: Basis,
    /// ω*, on the simplex.
    pub true_weights: Vec<f64>,
    /// Class names of the K targets, in basis order.
    pub targets: Vec<String>,
}

/// Why a problem could not be generated.
#[derive(Debug, thiserror::Error)]
pub enum ProblemError {
    /// The world could not be generated.
    #[error(transparent)]
    World(#[from] WorldError),
    /// A building block rejected its input.
    #[error("{0}")]
    Build(String),
}

impl IrlProblem {
    /// Generates a problem: a world of the household vocabulary; a spatial model learned from
    /// `training_scenes` sampled scenes; K targets, the world's non-anchor classes (distinct,
    /// chosen at random); each target's value map over the cell centres from every other
    /// object of the world detected with confidence 0.9 (planar metric); H clearances; and
    /// ω* drawn uniformly from the simplex.
    pub fn generate(spec: &ProblemSpec, seed: u64) -> Result<IrlProblem, ProblemError> {
        let build = |e: &dyn std::fmt::Display| ProblemError::Build(e.to_string());
        let vocabulary = Vocabulary::household();
        let world = World::generate(&vocabulary, &spec.world, seed)?;
        let scenes = SceneSampler::default().sample(&vocabulary, spec.training_scenes, seed ^ 0x5eed);
        let names = vocabulary.class_names();
        let concepts = vocabulary.concept_names();
        let (model, _) =
            SemanticModel::learn(&scenes, Some(&names), Some(&concepts)).map_err(|e| build(&e))?;
        let mut rng = super::rng(seed, 3 << 32);
        let anchors: Vec<usize> = world.furniture.iter().map(|f| f.class).collect();
        let mut candidates: Vec<usize> = world
            .objects
            .iter()
            .map(|o| o.class)
            .filter(|c| !anchors.contains(c))
            .collect();
        candidates.sort_unstable();
        candidates.dedup();
        let mut targets = Vec::new();
        while targets.len() < spec.targets && !candidates.is_empty() {
            targets.push(candidates.swap_remove(rng.random_range(0..candidates.len())));
        }
        let grid = GridSpec {
            width: world.width,
            height: world.height,
            resolution: world.resolution_m,
            origin: [0.0, 0.0],
            z: 0.0,
        };
        let mut value_maps = Vec::with_capacity(targets.len());
        for &target in &targets {
            let detections: Vec<NamedDetection> = world
                .objects
                .iter()
                .filter(|o| o.class != target)
                .map(|o| NamedDetection {
                    class: names[o.class].clone(),
                    position: o.position,
                    confidence: 0.9,
                })
                .collect();
            let values = model
                .value_grid(
                    &names[target],
                    &detections,
                    &grid,
                    Metric::Planar,
                    DEFAULT_SIGMA_MIN,
                )
                .map_err(|e| build(&e))?;
            value_maps.push((format!("value_{}", names[target]), values));
        }
        let distance =
            costmap::distance_transform(world.width, world.height, &world.occupied, world.resolution_m)
                .map_err(|e| build(&e))?;
        let free = world.free();
        let basis = Basis::build(
            world.width,
            world.height,
            value_maps,
            &distance,
            &spec.radii_m,
            &free,
            spec.r_min,
        )
        .map_err(|e| build(&e))?;
        let mdp = GridMdp::new(
            world.width,
            world.height,
            world.occupied.clone(),
            spec.gamma,
            spec.slip,
        )
        .map_err(|e| build(&e))?;
        // Uniform on the simplex: normalised exponential deviates.
        let raw: Vec<f64> = (0..basis.len())
            .map(|_| -(1.0 - rng.random::<f64>()).ln())
            .collect();
        let total: f64 = raw.iter().sum();
        let true_weights = raw.iter().map(|r| r / total).collect();
        Ok(IrlProblem {
            world,
            mdp,
            basis,
            true_weights,
            targets: targets.iter().map(|&t| names[t].clone()).collect(),
        })
    }

    /// The expert: the optimal policy for the true reward.
    pub fn expert_policy(&self, solver: &ValueIteration) -> Result<Vec<i8>, ProblemError> {
        let reward = self
            .basis
            .reward(&self.true_weights)
            .map_err(|e| ProblemError::Build(e.to_string()))?;
        Ok(solver
            .solve(&self.mdp, &reward, None)
            .map_err(|e| ProblemError::Build(e.to_string()))?
            .policy)
    }
}
