//! The `valuemap` kind's contract: its ports and parameters (read by `sarex check`; the stage
//! opens its ports through these constants). The parameters are [`crate::Params`].

use sarex_ipc_types::{
    BasisMaps, DepthFrame, MAX_COSTMAPS, MAX_TARGETS, OccupancyMap, SemanticState, TargetEstimates,
};
use sarex_stage_runtime::kind::{
    BELOW_ONE, FloatRange, InputPort, KindSpec, NON_NEGATIVE, OutputPort, POSITIVE, PROBABILITY, ParamType,
    float, int, param,
};

/// The kind's name in a pipeline file.
pub const NAME: &str = "valuemap";

/// The semantic state: the targets and what is known of them.
pub const STATE: InputPort<SemanticState> = InputPort::new("state", true);
/// The occupancy map.
pub const MAP: InputPort<OccupancyMap> = InputPort::new("map", true);
/// The depth image: what each frame saw (the looks of the belief, §6); optional.
pub const DEPTH: InputPort<DepthFrame> = InputPort::new("depth", false);
/// The normalised basis maps φ the policy's reward is built on.
pub const BASIS: OutputPort<BasisMaps> = OutputPort::new("basis");
/// Where each target is likely to be.
pub const TARGETS: OutputPort<TargetEstimates> = OutputPort::new("targets");

/// The floor of a spatial spread (m): (0, 100], wider than any map (512 cells of 0.125 m).
const SIGMA_MIN_M: FloatRange = FloatRange {
    min: 0.0,
    min_open: true,
    max: 100.0,
    max_open: false,
};

/// (0, 1]
const PRIOR: FloatRange = FloatRange {
    min: 0.0,
    min_open: true,
    max: 1.0,
    max_open: false,
};

/// The kind.
pub const KIND: KindSpec = KindSpec {
    name: NAME,
    summary: "semantic state and map to the basis maps and target estimates (method.md §3)",
    inputs: &[STATE.spec(), MAP.spec(), DEPTH.spec()],
    outputs: &[BASIS.spec(), TARGETS.spec()],
    params: &[
        param("model", ParamType::Path { must_exist: true }),
        param("sigma_min", float(SIGMA_MIN_M)),
        param("r_min", float(PROBABILITY)),
        param(
            "radii_m",
            ParamType::FloatArray {
                range: POSITIVE,
                min_len: 1,
                max_len: MAX_COSTMAPS,
            },
        ),
        param("targets", int(1, MAX_TARGETS as i64)),
        param("fov_stride", int(1, 64)),
        param("belief", ParamType::Bool),
        param("explore", ParamType::Bool),
        param("prior_in_house", float(PRIOR)),
        param("uniform_share", float(PROBABILITY)),
        param("absent_below", float(BELOW_ONE)),
        param("absence", ParamType::Enum(&["posterior", "mass"])),
        param("absent_when_covered", ParamType::Bool),
        param("miss_floor", float(PROBABILITY)),
        param("p_detect", float(PROBABILITY)),
        param("p_near", float(PROBABILITY)),
        param("p_surface", float(PROBABILITY)),
        param("view_near_m", float(NON_NEGATIVE)),
        param("view_far_m", float(POSITIVE)),
        param("view_surface_m", float(NON_NEGATIVE)),
        param("view_stride", int(1, 64)),
        param("look_sectors", int(0, 16)),
        param("detector", ParamType::Path { must_exist: true }),
        param("view_value", ParamType::Bool),
    ],
    required_unless: &[],
    together: Some(together),
};

/// The rule across the parameters: a detection model file needs `look_sectors` ≥ 1. Values
/// that do not make a [`crate::Params`] were refused one by one already.
fn together(params: &toml::Table) -> Result<(), (&'static str, String)> {
    match params.clone().try_into::<crate::Params>() {
        Ok(p) => p.check_together(),
        Err(_) => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_kind_declares_exactly_the_params_the_stage_reads() {
        assert_eq!(super::KIND.check_params::<crate::Params>(), Ok(()));
    }
}
