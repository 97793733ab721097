//! The `policy` kind's contract: its ports and parameters (read by `sarex check`; the stage
//! opens its ports through these constants). The parameters are [`crate::Params`].

use sarex_ipc_types::{ActionCommand, BasisMaps, MAX_MAP_SIDE, RobotPose, ValueGrid};
use sarex_stage_runtime::kind::{
    BELOW_ONE, CELL_SIDE_M, InputPort, KindSpec, MIN_WORLD_SIDE, NON_NEGATIVE, OutputPort, POSITIVE,
    PROBABILITY, ParamType, float, int, param,
};

/// The kind's name in a pipeline file.
pub const NAME: &str = "policy";

/// The basis maps φ the reward is built on.
pub const BASIS: InputPort<BasisMaps> = InputPort::new("basis", true);
/// The robot's pose.
pub const POSE: InputPort<RobotPose> = InputPort::new("pose", true);
/// The action taken.
pub const ACTION: OutputPort<ActionCommand> = OutputPort::new("action");
/// V and the greedy policy over the grid (recorded, not consumed).
pub const VALUES: OutputPort<ValueGrid> = OutputPort::new("values");

/// The most threads `solve_threads` may ask for.
pub const MAX_SOLVE_THREADS: i64 = 64;

/// The methods that need no learned weights.
pub const WITHOUT_WEIGHTS: &[&str] = &["greedy", "frontier", "random", "oracle"];

/// The kind.
pub const KIND: KindSpec = KindSpec {
    name: NAME,
    summary: "basis maps and pose to an action: reward, value iteration, greedy step (method.md §4)",
    inputs: &[BASIS.spec(), POSE.spec()],
    outputs: &[ACTION.spec(), VALUES.spec()],
    params: &[
        param(
            "method",
            ParamType::Enum(&[
                "lfd",
                "projection",
                "maxent",
                "greedy",
                "frontier",
                "random",
                "oracle",
            ]),
        ),
        param("weights", ParamType::Path { must_exist: true }),
        param("gamma", float(BELOW_ONE)),
        param("slip", float(PROBABILITY)),
        param("epsilon", float(POSITIVE)),
        param("stopping", ParamType::Enum(&["sup", "span"])),
        param("order", ParamType::Enum(&["jacobi", "changed"])),
        param("solve_threads", int(1, MAX_SOLVE_THREADS)),
        param("budget_ms", float(NON_NEGATIVE)),
        param("world_width", int(MIN_WORLD_SIDE, MAX_MAP_SIDE as i64)),
        param("world_height", int(MIN_WORLD_SIDE, MAX_MAP_SIDE as i64)),
        param("resolution_m", float(CELL_SIDE_M)),
        param("drop_probability", float(PROBABILITY)),
    ],
    required_unless: &[("weights", "method", WITHOUT_WEIGHTS)],
    together: None,
};

#[cfg(test)]
mod tests {
    #[test]
    fn the_kind_declares_exactly_the_params_the_stage_reads() {
        assert_eq!(super::KIND.check_params::<crate::Params>(), Ok(()));
    }
}
