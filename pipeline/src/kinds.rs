//! The built-in stage kinds as data: each kind's port contract (inputs and outputs with their
//! payload type names) and its parameter list.
//!
//! The type names are the `#[type_name(..)]` of the payloads in `sarex-ipc-types`; a test checks
//! that every name used here is declared there.

use sarex_ipc_types::{
    MAX_COSTMAPS, MAX_IMAGE_HEIGHT, MAX_IMAGE_WIDTH, MAX_MAP_SIDE, MAX_PIXELS, MAX_TARGETS,
};

/// `sarex/DepthFrame/v1`
pub const DEPTH_FRAME: &str = sarex_ipc_types::type_names::DEPTH_FRAME;
/// `sarex/SegmentationFrame/v1`
pub const SEGMENTATION_FRAME: &str = sarex_ipc_types::type_names::SEGMENTATION_FRAME;
/// `sarex/RobotPose/v1`
pub const ROBOT_POSE: &str = sarex_ipc_types::type_names::ROBOT_POSE;
/// `sarex/OccupancyMap/v1`
pub const OCCUPANCY_MAP: &str = sarex_ipc_types::type_names::OCCUPANCY_MAP;
/// `sarex/WorldTruth/v1`
pub const WORLD_TRUTH: &str = sarex_ipc_types::type_names::WORLD_TRUTH;
/// `sarex/Detections/v1`
pub const DETECTIONS: &str = sarex_ipc_types::type_names::DETECTIONS;
/// `sarex/SemanticState/v1`
pub const SEMANTIC_STATE: &str = sarex_ipc_types::type_names::SEMANTIC_STATE;
/// `sarex/BasisMaps/v2`
pub const BASIS_MAPS: &str = sarex_ipc_types::type_names::BASIS_MAPS;
/// `sarex/TargetEstimates/v1`
pub const TARGET_ESTIMATES: &str = sarex_ipc_types::type_names::TARGET_ESTIMATES;
/// `sarex/ActionCommand/v1`
pub const ACTION_COMMAND: &str = sarex_ipc_types::type_names::ACTION_COMMAND;
/// `sarex/ValueGrid/v1`
pub const VALUE_GRID: &str = sarex_ipc_types::type_names::VALUE_GRID;
/// `sarex/StageStats/v1`
pub const STAGE_STATS: &str = sarex_ipc_types::type_names::STAGE_STATS;

/// The output every stage has implicitly, whatever its kind: its counters for `sarex run`.
pub const STATS_OUTPUT: &str = "stats";

/// The kind of the pipeline's source: the first stage of this kind ends the episode when it
/// exits with status 0.
pub const SOURCE_KIND: &str = "sensor-bridge";

/// One built-in stage kind: its port contract and parameters.
#[derive(Debug)]
pub struct KindSpec {
    /// The name used in `kind = "..."`.
    pub name: &'static str,
    /// What the stage does, one line.
    pub summary: &'static str,
    /// Its inputs.
    pub inputs: &'static [InputSpec],
    /// Its outputs, without the implicit [`STATS_OUTPUT`].
    pub outputs: &'static [OutputSpec],
    /// Its parameters; any may be omitted (the stage has defaults) unless
    /// [`KindSpec::required_unless`] says otherwise.
    pub params: &'static [ParamSpec],
    /// Parameters required unless another parameter has one of the given values:
    /// `(required, other, values)`; an omitted `other` counts as having none of them.
    pub required_unless: &'static [(&'static str, &'static str, &'static [&'static str])],
}

impl KindSpec {
    /// The input called `name`.
    pub fn input(&self, name: &str) -> Option<&'static InputSpec> {
        self.inputs.iter().find(|i| i.name == name)
    }

    /// The parameter called `name`.
    pub fn param(&self, name: &str) -> Option<&'static ParamSpec> {
        self.params.iter().find(|p| p.name == name)
    }
}

/// An input port of a built-in kind.
#[derive(Debug)]
pub struct InputSpec {
    /// Input name (the key in `[stages.X.inputs]`).
    pub name: &'static str,
    /// The payload type name it expects.
    pub type_name: &'static str,
    /// Whether the pipeline is invalid without it.
    pub required: bool,
}

/// An output port of a built-in kind.
#[derive(Debug)]
pub struct OutputSpec {
    /// Output name (what `"stage.output"` names).
    pub name: &'static str,
    /// The payload type name it publishes.
    pub type_name: &'static str,
}

/// One parameter of a built-in kind.
#[derive(Debug)]
pub struct ParamSpec {
    /// Parameter name (the key in `[stages.X.params]`).
    pub name: &'static str,
    /// Its type and allowed values.
    pub ty: ParamType,
}

/// The type and the allowed values of a parameter.
#[derive(Debug, Clone, Copy)]
pub enum ParamType {
    /// A string, one of these values.
    Enum(&'static [&'static str]),
    /// An integer in `min..=max`.
    Integer {
        /// Smallest allowed value.
        min: i64,
        /// Largest allowed value.
        max: i64,
    },
    /// A finite float (an integer is accepted and stored as a float) in the range.
    Float(FloatRange),
    /// An array of floats, each in the range, with `min_len..=max_len` elements.
    FloatArray {
        /// Range of each element.
        range: FloatRange,
        /// Fewest elements.
        min_len: usize,
        /// Most elements.
        max_len: usize,
    },
    /// `true` or `false`.
    Bool,
    /// An array of strings (e.g. topic names).
    StringArray,
    /// A file path relative to the pipeline file (stored resolved to an absolute path);
    /// with `must_exist`, the file must exist and be readable when the pipeline is checked.
    Path {
        /// Whether `sarex check` requires a readable file there.
        must_exist: bool,
    },
}

/// A range of floats; each end open or closed.
#[derive(Debug, Clone, Copy)]
pub struct FloatRange {
    /// Lower end.
    pub min: f64,
    /// Whether `min` itself is excluded.
    pub min_open: bool,
    /// Upper end.
    pub max: f64,
    /// Whether `max` itself is excluded.
    pub max_open: bool,
}

impl FloatRange {
    /// Whether `value` lies in the range.
    pub fn contains(&self, value: f64) -> bool {
        let above = if self.min_open {
            value > self.min
        } else {
            value >= self.min
        };
        let below = if self.max_open {
            value < self.max
        } else {
            value <= self.max
        };
        value.is_finite() && above && below
    }
}

impl std::fmt::Display for FloatRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let open = if self.min_open { "(" } else { "[" };
        let close = if self.max_open { ")" } else { "]" };
        let max = if self.max.is_infinite() {
            "inf".to_owned()
        } else {
            self.max.to_string()
        };
        write!(f, "{open}{}, {max}{close}", self.min)
    }
}

/// (0, ∞)
const POSITIVE: FloatRange = FloatRange {
    min: 0.0,
    min_open: true,
    max: f64::INFINITY,
    max_open: true,
};
/// [0, ∞)
const NON_NEGATIVE: FloatRange = FloatRange {
    min: 0.0,
    min_open: false,
    max: f64::INFINITY,
    max_open: true,
};
/// [0, 1]
/// A map cell's side (m): from 1 cm (a 512² map is then 5 m across) to 1 m (the generator's
/// furniture is 1 m × 0.6 m, at least 2 cells).
const CELL_SIDE_M: FloatRange = FloatRange {
    min: 0.01,
    min_open: false,
    max: 1.0,
    max_open: false,
};

/// A depth range (m): depth frames carry millimetres as `u16`, so at most 65.535 m.
const DEPTH_RANGE_M: FloatRange = FloatRange {
    min: 0.0,
    min_open: true,
    max: 65.535,
    max_open: false,
};

/// The smallest world side (cells) the household generator builds rooms in.
const MIN_WORLD_SIDE: i64 = 16;

const PROBABILITY: FloatRange = FloatRange {
    min: 0.0,
    min_open: false,
    max: 1.0,
    max_open: false,
};

const fn p(name: &'static str, ty: ParamType) -> ParamSpec {
    ParamSpec { name, ty }
}
const fn float(range: FloatRange) -> ParamType {
    ParamType::Float(range)
}
const fn int(min: i64, max: i64) -> ParamType {
    ParamType::Integer { min, max }
}
const fn input(name: &'static str, type_name: &'static str, required: bool) -> InputSpec {
    InputSpec {
        name,
        type_name,
        required,
    }
}
const fn output(name: &'static str, type_name: &'static str) -> OutputSpec {
    OutputSpec { name, type_name }
}

/// Every built-in kind, in pipeline order.
pub const KINDS: &[KindSpec] = &[
    KindSpec {
        name: "sensor-bridge",
        summary: "the robot or the simulator: depth, segmentation, pose, map and the world's truth out, actions in",
        inputs: &[input("action", ACTION_COMMAND, false)],
        outputs: &[
            output("depth", DEPTH_FRAME),
            output("segmentation", SEGMENTATION_FRAME),
            output("pose", ROBOT_POSE),
            output("map", OCCUPANCY_MAP),
            output("truth", WORLD_TRUTH),
        ],
        params: &[
            p("source", ParamType::Enum(&["sim", "replay"])),
            p("clock", ParamType::Enum(&["lockstep", "realtime"])),
            p(
                "rate_hz",
                float(FloatRange {
                    min: 0.0,
                    min_open: true,
                    max: 1000.0,
                    max_open: false,
                }),
            ),
            p("image_width", int(1, MAX_IMAGE_WIDTH as i64)),
            p("image_height", int(1, MAX_IMAGE_HEIGHT as i64)),
            p(
                "fov_deg",
                float(FloatRange {
                    min: 1.0,
                    min_open: false,
                    max: 180.0,
                    max_open: true,
                }),
            ),
            p("max_range_m", float(DEPTH_RANGE_M)),
            p("depth_noise_m", float(NON_NEGATIVE)),
            p("label_confusion", float(PROBABILITY)),
            p("slip", float(PROBABILITY)),
            p("world_width", int(MIN_WORLD_SIDE, MAX_MAP_SIDE as i64)),
            p("world_height", int(MIN_WORLD_SIDE, MAX_MAP_SIDE as i64)),
            p("resolution_m", float(CELL_SIDE_M)),
            p("drop_probability", float(PROBABILITY)),
            p("recording", ParamType::Path { must_exist: false }),
            p("replay_rate", float(NON_NEGATIVE)),
            p("replay_loop", ParamType::Bool),
            p("replay_topics", ParamType::StringArray),
            p("start_offset_s", float(NON_NEGATIVE)),
            p("start_paused", ParamType::Bool),
        ],
        required_unless: &[],
    },
    KindSpec {
        name: "segmentation-adapter",
        summary: "depth and per-pixel labels to object detections in the map frame",
        inputs: &[
            input("depth", DEPTH_FRAME, true),
            input("segmentation", SEGMENTATION_FRAME, true),
        ],
        outputs: &[output("detections", DETECTIONS)],
        params: &[
            p("min_pixels", int(0, MAX_PIXELS as i64)),
            p("stride", int(1, 64)),
            p("max_depth_m", float(POSITIVE)),
            p("min_confidence", float(PROBABILITY)),
        ],
        required_unless: &[],
    },
    KindSpec {
        name: "semantic",
        summary: "detections to concepts, neediness and the search order (method.md §2)",
        inputs: &[input("detections", DETECTIONS, true)],
        outputs: &[output("state", SEMANTIC_STATE)],
        params: &[
            p("model", ParamType::Path { must_exist: true }),
            p("tau", float(PROBABILITY)),
            p("targets", int(1, MAX_TARGETS as i64)),
        ],
        required_unless: &[],
    },
    KindSpec {
        name: "valuemap",
        summary: "semantic state and map to the basis maps and target estimates (method.md §3)",
        inputs: &[
            input("state", SEMANTIC_STATE, true),
            input("map", OCCUPANCY_MAP, true),
            input("depth", DEPTH_FRAME, false),
        ],
        outputs: &[output("basis", BASIS_MAPS), output("targets", TARGET_ESTIMATES)],
        params: &[
            p("model", ParamType::Path { must_exist: true }),
            p("sigma_min", float(POSITIVE)),
            p("r_min", float(NON_NEGATIVE)),
            p(
                "radii_m",
                ParamType::FloatArray {
                    range: POSITIVE,
                    min_len: 1,
                    max_len: MAX_COSTMAPS,
                },
            ),
            p("targets", int(1, MAX_TARGETS as i64)),
            p("fov_stride", int(1, 64)),
            p("belief", ParamType::Bool),
            p("explore", ParamType::Bool),
            p(
                "prior_in_house",
                float(FloatRange {
                    min: 0.0,
                    min_open: true,
                    max: 1.0,
                    max_open: false,
                }),
            ),
            p("uniform_share", float(PROBABILITY)),
            p(
                "absent_below",
                float(FloatRange {
                    min: 0.0,
                    min_open: false,
                    max: 1.0,
                    max_open: true,
                }),
            ),
            p("absence", ParamType::Enum(&["posterior", "mass"])),
            p("absent_when_covered", ParamType::Bool),
            p("miss_floor", float(PROBABILITY)),
            p("p_detect", float(PROBABILITY)),
            p("p_near", float(PROBABILITY)),
            p("p_surface", float(PROBABILITY)),
            p("view_near_m", float(NON_NEGATIVE)),
            p("view_far_m", float(POSITIVE)),
            p("view_surface_m", float(NON_NEGATIVE)),
            p("view_stride", int(1, 64)),
            p("look_sectors", int(0, 16)),
            p("detector", ParamType::Path { must_exist: true }),
            p("view_value", ParamType::Bool),
        ],
        required_unless: &[],
    },
    KindSpec {
        name: "policy",
        summary: "basis maps and pose to an action: reward, value iteration, greedy step (method.md §4)",
        inputs: &[input("basis", BASIS_MAPS, true), input("pose", ROBOT_POSE, true)],
        outputs: &[output("action", ACTION_COMMAND), output("values", VALUE_GRID)],
        params: &[
            p(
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
            p("weights", ParamType::Path { must_exist: true }),
            p(
                "gamma",
                float(FloatRange {
                    min: 0.0,
                    min_open: false,
                    max: 1.0,
                    max_open: true,
                }),
            ),
            p("slip", float(PROBABILITY)),
            p("epsilon", float(POSITIVE)),
            p("world_width", int(MIN_WORLD_SIDE, MAX_MAP_SIDE as i64)),
            p("world_height", int(MIN_WORLD_SIDE, MAX_MAP_SIDE as i64)),
            p("resolution_m", float(CELL_SIDE_M)),
            p("drop_probability", float(PROBABILITY)),
        ],
        required_unless: &[("weights", "method", &["greedy", "frontier", "random", "oracle"])],
    },
];

/// The built-in kind called `name`.
pub fn kind(name: &str) -> Option<&'static KindSpec> {
    KINDS.iter().find(|k| k.name == name)
}

/// Whether `name` looks like a payload type name: `owner/Name/vN` (three non-empty parts
/// without spaces, the last `v` and digits).
pub fn is_type_name(name: &str) -> bool {
    let parts: Vec<&str> = name.split('/').collect();
    let [owner, ty, version] = parts.as_slice() else {
        return false;
    };
    let clean = |s: &str| !s.is_empty() && !s.chars().any(char::is_whitespace);
    clean(owner)
        && clean(ty)
        && version
            .strip_prefix('v')
            .is_some_and(|d| !d.is_empty() && d.chars().all(|c| c.is_ascii_digit()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_port_carries_a_payload_type_of_ipc_types() {
        let mut names: Vec<&str> = vec![STAGE_STATS];
        for kind in KINDS {
            names.extend(kind.inputs.iter().map(|i| i.type_name));
            names.extend(kind.outputs.iter().map(|o| o.type_name));
        }
        for name in names {
            assert!(
                sarex_ipc_types::type_names::ALL.contains(&name),
                "{name} is not a type name in sarex-ipc-types"
            );
        }
    }

    #[test]
    fn every_required_unless_names_real_params() {
        for kind in KINDS {
            for (required, other, values) in kind.required_unless {
                assert!(kind.param(required).is_some());
                match kind.param(other).map(|p| p.ty) {
                    Some(ParamType::Enum(allowed)) => assert!(values.iter().all(|v| allowed.contains(v))),
                    other => panic!("{}: {other:?}", kind.name),
                }
            }
        }
    }

    #[test]
    fn type_name_shape() {
        assert!(is_type_name("sarex/DepthFrame/v1"));
        assert!(is_type_name("lab/MyThing/v12"));
        assert!(!is_type_name("sarex/DepthFrame"));
        assert!(!is_type_name("sarex/Depth Frame/v1"));
        assert!(!is_type_name("sarex/DepthFrame/1"));
        assert!(!is_type_name("a/b/v"));
    }

    #[test]
    fn float_ranges() {
        assert!(POSITIVE.contains(1e-9));
        assert!(!POSITIVE.contains(0.0));
        assert!(!POSITIVE.contains(f64::INFINITY));
        assert!(PROBABILITY.contains(0.0) && PROBABILITY.contains(1.0));
        assert!(!PROBABILITY.contains(f64::NAN));
        assert_eq!(PROBABILITY.to_string(), "[0, 1]");
        assert_eq!(POSITIVE.to_string(), "(0, inf)");
    }
}
