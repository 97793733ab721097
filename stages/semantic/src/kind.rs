//! The `semantic` kind's contract: its ports and parameters (read by `sarex check`; the stage
//! opens its ports through these constants). The parameters are [`crate::Params`].

use sarex_ipc_types::{Detections, MAX_TARGETS, SemanticState};
use sarex_stage_runtime::kind::{InputPort, KindSpec, OutputPort, PROBABILITY, ParamType, float, int, param};

/// The kind's name in a pipeline file.
pub const NAME: &str = "semantic";

/// The objects seen.
pub const DETECTIONS: InputPort<Detections> = InputPort::new("detections", true);
/// Concepts, neediness, the search order and the episode's targets.
pub const STATE: OutputPort<SemanticState> = OutputPort::new("state");

/// The kind.
pub const KIND: KindSpec = KindSpec {
    name: NAME,
    summary: "detections to concepts, neediness and the search order (method.md §2)",
    inputs: &[DETECTIONS.spec()],
    outputs: &[STATE.spec()],
    params: &[
        param("model", ParamType::Path { must_exist: true }),
        param("tau", float(PROBABILITY)),
        param("targets", int(1, MAX_TARGETS as i64)),
    ],
    required_unless: &[],
    together: None,
};

#[cfg(test)]
mod tests {
    #[test]
    fn the_kind_declares_exactly_the_params_the_stage_reads() {
        assert_eq!(super::KIND.check_params::<crate::Params>(), Ok(()));
    }
}
