//! # The policy stage
//!
//! Builds the reward R = ωᵀφ (eq. 4.3–4.4) from the basis and weights learned offline
//! (`sarex learn reward`: `lfd`, `projection` or `maxent`), solves the grid MDP by value
//! iteration warm-started from the previous decision's values, and commands the greedy
//! action of the robot's cell (method.md §4). The `greedy` method is the baseline: head for
//! the arg-max of the first value map along a shortest path.
//!
//! Weights are matched to the basis by role: the file's `value_*` weights apply to the value
//! maps in order and its `clearance_*` weights to the clearances in order; a basis with more
//! value maps or clearances than the file uses the mean weight of that role for the extra ones.

use std::collections::VecDeque;
use std::time::Duration;

use sarex_core::mdp::{Action, GridMdp, NUM_ACTIONS, Threads, ValueIteration};
use sarex_ipc_types::{
    ActionCommand, BasisMaps, MAX_TARGETS, NO_ACTION, RobotPose, STATUS_DONE, STATUS_IDLE, STATUS_MOVING,
    ValueGrid,
};
use sarex_stage_runtime::{Flow, Input, Output, Runtime, RuntimeError, StageConfig};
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
}

impl Default for Params {
    fn default() -> Self {
        Params {
            method: Method::Lfd,
            weights: None,
            gamma: 0.95,
            slip: 0.1,
            epsilon: 0.01,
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
            clearances: pick("clearance_"),
        })
    }

    /// The weight vector for a basis of `k` value maps and `h` clearances.
    pub fn for_basis(&self, k: usize, h: usize) -> Vec<f64> {
        let fill = |w: &[f64], n: usize| -> Vec<f64> {
            let mean = if w.is_empty() {
                0.0
            } else {
                w.iter().sum::<f64>() / w.len() as f64
            };
            (0..n).map(|i| w.get(i).copied().unwrap_or(mean)).collect()
        };
        let mut out = fill(&self.values, k);
        out.extend(fill(&self.clearances, h));
        out
    }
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
}

impl Policy {
    /// A policy; `weights` is required unless the method is greedy.
    pub fn new(params: &Params, weights: Option<Weights>) -> Result<Policy, String> {
        if params.method != Method::Greedy && weights.is_none() {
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
            },
            last: None,
        })
    }

    /// V and the greedy policy of the last decision, if there was one.
    pub fn last_solution(&self) -> Option<&Solved> {
        self.last.as_ref()
    }

    /// Decides the action at `cell` given the basis.
    pub fn decide(&mut self, basis: &BasisMaps, cell: usize) -> Result<Decision, String> {
        let (w, h) = (basis.width as usize, basis.height as usize);
        let cells = w * h;
        if cell >= cells {
            return Err(format!("robot cell {cell} is outside the {w} x {h} map"));
        }
        let blocked: Vec<bool> = basis.blocked[..cells].iter().map(|&b| b != 0).collect();
        let mdp = GridMdp::new(w, h, blocked, self.gamma, self.slip).map_err(|e| e.to_string())?;
        if self.method == Method::Greedy {
            let (decision, solved) = greedy(&mdp, basis, cell);
            self.last = solved;
            return Ok(decision);
        }
        let k = usize::from(basis.num_values);
        let weights = self
            .weights
            .as_ref()
            .map(|wt| wt.for_basis(k, usize::from(basis.num_costmaps)))
            .unwrap_or_default();
        let mut reward = vec![0.0; cells];
        for (feature, &wk) in basis.features[..basis.len()].iter().zip(&weights) {
            for (r, &f) in reward.iter_mut().zip(&feature[..cells]) {
                *r += wk * f64::from(f);
            }
        }
        let warm = self
            .last
            .as_ref()
            .filter(|s| s.width == basis.width && s.height == basis.height)
            .map(|s| s.values.as_slice());
        let solution = self
            .solver
            .solve(&mdp, &reward, warm)
            .map_err(|e| e.to_string())?;
        let action = usize::try_from(solution.policy[cell])
            .ok()
            .and_then(Action::from_index)
            .unwrap_or(Action::Forward);
        let decision = Decision {
            action,
            expected_value: solution.values[cell],
            sweeps: solution.iterations,
        };
        self.last = Some(Solved {
            width: basis.width,
            height: basis.height,
            values: solution.values,
            policy: solution.policy,
        });
        Ok(decision)
    }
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
        let decision = Decision {
            action: Action::Forward,
            expected_value: 0.0,
            sweeps: 0,
        };
        return (decision, None);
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
    };
    let decision = Decision {
        action,
        expected_value: f64::from(basis.features[0][goal]),
        sweeps: 0,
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

/// Runs the stage: one action per basis, for the robot's pose of the same frame.
pub fn run(config: StageConfig) -> Result<(), RuntimeError> {
    let params: Params = config.params()?;
    let weights = match &params.weights {
        Some(path) if params.method != Method::Greedy => {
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
    let mut policy = Policy::new(&params, weights).map_err(RuntimeError::Stage)?;
    let mut rt = Runtime::new(config)?;
    let mut basis_in = Input::<BasisMaps>::open(&mut rt, "basis")?;
    let mut pose_in = Input::<RobotPose>::open(&mut rt, "pose")?;
    let mut out = Output::<ActionCommand>::create(&mut rt, "action")?;
    let mut values_out = Output::<ValueGrid>::create(&mut rt, "values")?;
    let mut poses: VecDeque<(u64, RobotPose)> = VecDeque::new();
    let mut pending = None;
    let mut decisions = 0u64;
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
        let Some(basis) = pending.as_ref() else {
            return Ok(Flow::Continue);
        };
        let frame = basis.header().frame;
        let Some(&(_, pose)) = poses.iter().find(|(f, _)| *f == frame) else {
            return Ok(Flow::Continue); // the pose of this frame has not arrived yet
        };
        let stamp = basis.stamp();
        let b = basis.payload();
        let (status, decision) = if b.episode_done != 0 {
            (
                STATUS_DONE,
                Decision {
                    action: Action::Forward,
                    expected_value: 0.0,
                    sweeps: 0,
                },
            )
        } else if b.is_empty() {
            (
                STATUS_IDLE,
                Decision {
                    action: Action::Forward,
                    expected_value: 0.0,
                    sweeps: 0,
                },
            )
        } else {
            (
                STATUS_MOVING,
                policy
                    .decide(b, pose.cell as usize)
                    .map_err(RuntimeError::Stage)?,
            )
        };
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
        pending = None;
        Ok(Flow::Continue)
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
        let mut policy = Policy::new(&params, None).unwrap();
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

    #[test]
    fn weights_are_matched_by_role_and_extended_with_the_mean() {
        let w = Weights::from_json(
            r#"{"names":["value_cup","value_fork","clearance_0.2m","clearance_0.5m","clearance_1.0m"],"weights":[0.5,0.3,0.1,0.05,0.05]}"#,
        )
        .unwrap();
        assert_eq!(w.for_basis(1, 3), vec![0.5, 0.1, 0.05, 0.05]);
        assert_eq!(w.for_basis(3, 1), vec![0.5, 0.3, 0.4, 0.1]);
        assert!(Weights::from_json(r#"{"names":["a"],"weights":[1,2]}"#).is_err());
    }
}
