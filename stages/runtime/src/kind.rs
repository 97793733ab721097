//! A stage kind's contract, declared once in the stage's own crate (`stages/*/src/kind.rs`):
//! its typed ports ([`InputPort`], [`OutputPort`]: a name and a payload type) and its
//! parameters ([`ParamSpec`]: a name, a type and the values allowed), gathered in a
//! [`KindSpec`]. The stage opens its ports through the same constants the spec lists, so the
//! code and the contract cannot drift apart; the launcher's `sarex check` reads the specs of
//! every built-in kind, and a test in each stage crate checks its spec's parameters against
//! the stage's `Params` type ([`KindSpec::check_params`]).

use std::fmt::Debug;
use std::marker::PhantomData;

use iceoryx2::prelude::{PlacementDefault, ZeroCopySend};
use sarex_ipc_types::{TypeName, Validate};
use serde::de::DeserializeOwned;

use crate::ports::{Input, Output};
use crate::runtime::{Runtime, RuntimeError};

/// The output every stage has implicitly, whatever its kind: its counters for `sarex run`.
pub const STATS_OUTPUT: &str = "stats";

/// One stage kind: its port contract and parameters.
#[derive(Debug)]
pub struct KindSpec {
    /// The name used in `kind = "..."`.
    pub name: &'static str,
    /// What the stage does, one line.
    pub summary: &'static str,
    /// Its inputs.
    pub inputs: &'static [KindInput],
    /// Its outputs, without the implicit [`STATS_OUTPUT`].
    pub outputs: &'static [KindOutput],
    /// Its parameters; any may be omitted (the stage has defaults) unless
    /// [`KindSpec::required_unless`] says otherwise.
    pub params: &'static [ParamSpec],
    /// Parameters required unless another parameter has one of the given values:
    /// `(required, other, values)`; an omitted `other` counts as having none of them.
    pub required_unless: &'static [(&'static str, &'static str, &'static [&'static str])],
    /// A rule across parameters, checked once each has passed its own limits (a parameter
    /// that needs another): `Err((key, message))` blames `key`. `sarex check`, `--set` and
    /// the stage all apply it ([`KindSpec::check_values`]).
    pub together: Option<Together>,
}

/// See [`KindSpec::together`].
pub type Together = fn(&toml::Table) -> Result<(), (&'static str, String)>;

impl KindSpec {
    /// The input called `name`.
    pub fn input(&self, name: &str) -> Option<&'static KindInput> {
        self.inputs.iter().find(|i| i.name == name)
    }

    /// The parameter called `name`.
    pub fn param(&self, name: &str) -> Option<&'static ParamSpec> {
        self.params.iter().find(|p| p.name == name)
    }
}

/// An input port of a kind, as the pipeline file's checks see it (see [`InputPort`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KindInput {
    /// Input name (the key in `[stages.X.inputs]`).
    pub name: &'static str,
    /// The payload type name it expects.
    pub type_name: &'static str,
    /// Whether the pipeline is invalid without it.
    pub required: bool,
}

/// An output port of a kind, as the pipeline file's checks see it (see [`OutputPort`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KindOutput {
    /// Output name (what `"stage.output"` names).
    pub name: &'static str,
    /// The payload type name it publishes.
    pub type_name: &'static str,
}

/// One parameter of a kind.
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
    /// A string (a topic or a frame name).
    String,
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
pub const POSITIVE: FloatRange = FloatRange {
    min: 0.0,
    min_open: true,
    max: f64::INFINITY,
    max_open: true,
};
/// [0, ∞)
pub const NON_NEGATIVE: FloatRange = FloatRange {
    min: 0.0,
    min_open: false,
    max: f64::INFINITY,
    max_open: true,
};
/// A map cell's side (m): from 1 cm (a 512² map is then 5 m across) to 1 m (the generator's
/// furniture is 1 m × 0.6 m, at least 2 cells).
pub const CELL_SIDE_M: FloatRange = FloatRange {
    min: sarex_ipc_types::MIN_CELL_SIDE_M,
    min_open: false,
    max: sarex_ipc_types::MAX_CELL_SIDE_M,
    max_open: false,
};

/// A depth range (m): depth frames carry millimetres as `u16`, so at most 65.535 m.
pub const DEPTH_RANGE_M: FloatRange = FloatRange {
    min: 0.0,
    min_open: true,
    max: 65.535,
    max_open: false,
};

/// The smallest world side (cells) the household generator builds rooms in.
pub const MIN_WORLD_SIDE: i64 = 16;

/// [0, 1): a discount, a threshold that must stay below certainty.
pub const BELOW_ONE: FloatRange = FloatRange {
    min: 0.0,
    min_open: false,
    max: 1.0,
    max_open: true,
};

/// [0, 1]
pub const PROBABILITY: FloatRange = FloatRange {
    min: 0.0,
    min_open: false,
    max: 1.0,
    max_open: false,
};

impl KindSpec {
    /// Checks that the parameters declared here are exactly those the stage's parameter type
    /// `P` reads (a `#[serde(deny_unknown_fields, default)]` struct): `Err` names the ones
    /// declared but not read, and the ones read but not declared.
    pub fn check_params<P: DeserializeOwned>(&self) -> Result<(), String> {
        const PROBE: &str = "__no_such_parameter__";
        let mut probe = toml::Table::new();
        probe.insert(PROBE.into(), toml::Value::Integer(0));
        let message = match probe.try_into::<P>() {
            Ok(_) => return Err(format!("{}: the parameter type accepts unknown keys", self.name)),
            Err(e) => e.message().to_owned(),
        };
        // serde's message: "unknown field `x`, expected one of `a`, `b`" (or "expected `a`",
        // "expected `a` or `b`")
        let (_, expected) = message
            .split_once("expected")
            .ok_or_else(|| format!("{}: unexpected message `{message}`", self.name))?;
        let read: Vec<&str> = expected.split('`').skip(1).step_by(2).collect();
        let declared: Vec<&str> = self.params.iter().map(|p| p.name).collect();
        let unread: Vec<&str> = declared.iter().copied().filter(|d| !read.contains(d)).collect();
        let undeclared: Vec<&str> = read.iter().copied().filter(|r| !declared.contains(r)).collect();
        match unread.is_empty() && undeclared.is_empty() {
            true => Ok(()),
            false => Err(format!(
                "kind `{}`: declared but not read by its Params: {unread:?}; read but not declared: {undeclared:?}",
                self.name
            )),
        }
    }
}

impl ParamType {
    /// Checks `value` against this type and its allowed values: the limits `sarex check`
    /// applies to the pipeline file, applied again by the stage to the configuration it is
    /// handed (a hand-edited one included). `Err` says what is wrong, without the place.
    pub fn check(&self, value: &toml::Value) -> Result<(), String> {
        let number = |v: &toml::Value| match v {
            toml::Value::Float(f) => Some(*f),
            toml::Value::Integer(i) => Some(*i as f64),
            _ => None,
        };
        match (self, value) {
            (ParamType::Enum(allowed), toml::Value::String(s)) if allowed.contains(&s.as_str()) => Ok(()),
            (ParamType::Enum(allowed), _) => Err(format!("expected one of {allowed:?}, found {value}")),
            (ParamType::Integer { min, max }, toml::Value::Integer(i)) if (min..=max).contains(&i) => Ok(()),
            (ParamType::Integer { min, max }, _) => {
                Err(format!("expected an integer in {min}..={max}, found {value}"))
            }
            (ParamType::Float(range), v) if number(v).is_some_and(|f| range.contains(f)) => Ok(()),
            (ParamType::Float(range), _) => Err(format!("expected a number in {range}, found {value}")),
            (
                ParamType::FloatArray {
                    range,
                    min_len,
                    max_len,
                },
                toml::Value::Array(items),
            ) if (min_len..=max_len).contains(&&items.len())
                && items.iter().all(|v| number(v).is_some_and(|f| range.contains(f))) =>
            {
                Ok(())
            }
            (
                ParamType::FloatArray {
                    range,
                    min_len,
                    max_len,
                },
                _,
            ) => Err(format!(
                "expected {min_len} to {max_len} numbers, each in {range}, found {value}"
            )),
            (ParamType::Bool, toml::Value::Boolean(_)) => Ok(()),
            (ParamType::Bool, _) => Err(format!("expected true or false, found {value}")),
            (ParamType::StringArray, toml::Value::Array(items)) if items.iter().all(toml::Value::is_str) => {
                Ok(())
            }
            (ParamType::StringArray, _) => Err(format!("expected an array of strings, found {value}")),
            (ParamType::String, toml::Value::String(_)) => Ok(()),
            (ParamType::String, _) => Err(format!("expected a string, found {value}")),
            (ParamType::Path { .. }, toml::Value::String(_)) => Ok(()),
            (ParamType::Path { .. }, _) => Err(format!("expected a path, found {value}")),
        }
    }
}

impl KindSpec {
    /// Checks a stage's parameters against this kind's: each key declared, each value within
    /// its limits ([`ParamType::check`]). What the stage process does with the configuration
    /// it is handed before it runs; the first problem is the error.
    pub fn check_values(&self, stage: &str, params: &toml::Table) -> Result<(), String> {
        for (key, value) in params {
            let spec = self.param(key).ok_or_else(|| {
                format!(
                    "[stages.{stage}.params]: a `{}` stage has no parameter `{key}`",
                    self.name
                )
            })?;
            spec.ty
                .check(value)
                .map_err(|e| format!("[stages.{stage}.params] `{key}`: {e}"))?;
        }
        match self.together {
            Some(together) => {
                together(params).map_err(|(key, e)| format!("[stages.{stage}.params] `{key}`: {e}"))
            }
            None => Ok(()),
        }
    }
}

/// A typed input port: what a stage opens ([`InputPort::open`]) and what its kind's spec
/// lists ([`InputPort::spec`]), from one constant.
#[derive(Debug)]
pub struct InputPort<T> {
    /// Input name (the key in `[stages.X.inputs]`).
    pub name: &'static str,
    /// Whether the pipeline is invalid without it.
    pub required: bool,
    payload: PhantomData<fn() -> T>,
}

impl<T: TypeName> InputPort<T> {
    /// Input `name` of payload type `T`.
    pub const fn new(name: &'static str, required: bool) -> Self {
        InputPort {
            name,
            required,
            payload: PhantomData,
        }
    }

    /// The port as its kind's spec lists it.
    pub const fn spec(&self) -> KindInput {
        KindInput {
            name: self.name,
            type_name: T::TYPE_NAME,
            required: self.required,
        }
    }
}

impl<T: TypeName + Debug + ZeroCopySend + Validate + 'static> InputPort<T> {
    /// Opens the input as configured (an error if it is not connected).
    pub fn open(&self, rt: &mut Runtime) -> Result<Input<T>, RuntimeError> {
        Input::open(rt, self.name)
    }

    /// Opens the input if the pipeline connects it.
    pub fn open_optional(&self, rt: &mut Runtime) -> Result<Option<Input<T>>, RuntimeError> {
        Input::open_optional(rt, self.name)
    }
}

/// A typed output port: what a stage creates ([`OutputPort::create`]) and what its kind's
/// spec lists ([`OutputPort::spec`]), from one constant.
#[derive(Debug)]
pub struct OutputPort<T> {
    /// Output name (what `"stage.output"` names).
    pub name: &'static str,
    payload: PhantomData<fn() -> T>,
}

impl<T: TypeName> OutputPort<T> {
    /// Output `name` of payload type `T`.
    pub const fn new(name: &'static str) -> Self {
        OutputPort {
            name,
            payload: PhantomData,
        }
    }

    /// The port as its kind's spec lists it.
    pub const fn spec(&self) -> KindOutput {
        KindOutput {
            name: self.name,
            type_name: T::TYPE_NAME,
        }
    }
}

impl<T: TypeName + Debug + ZeroCopySend + PlacementDefault + 'static> OutputPort<T> {
    /// Creates the output: service `"<stage>.<name>"`.
    pub fn create(&self, rt: &mut Runtime) -> Result<Output<T>, RuntimeError> {
        Output::create(rt, self.name)
    }
}

/// Parameter `name` of type `ty`.
pub const fn param(name: &'static str, ty: ParamType) -> ParamSpec {
    ParamSpec { name, ty }
}

/// A float parameter type in `range`.
pub const fn float(range: FloatRange) -> ParamType {
    ParamType::Float(range)
}

/// An integer parameter type in `min..=max`.
pub const fn int(min: i64, max: i64) -> ParamType {
    ParamType::Integer { min, max }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields, default)]
    #[allow(dead_code)]
    #[derive(Default)]
    struct Two {
        rate_hz: f64,
        stride: u32,
    }

    fn spec(params: &'static [ParamSpec]) -> KindSpec {
        KindSpec {
            name: "probe",
            summary: "",
            inputs: &[],
            outputs: &[],
            params,
            required_unless: &[],
            together: None,
        }
    }

    #[test]
    fn the_declared_params_must_be_the_ones_the_stage_reads() {
        const BOTH: &[ParamSpec] = &[param("rate_hz", float(POSITIVE)), param("stride", int(1, 9))];
        assert_eq!(spec(BOTH).check_params::<Two>(), Ok(()));
        const ONE: &[ParamSpec] = &[param("rate_hz", float(POSITIVE))];
        let error = spec(ONE).check_params::<Two>().unwrap_err();
        assert!(error.contains("read but not declared: [\"stride\"]"), "{error}");
        const EXTRA: &[ParamSpec] = &[
            param("rate_hz", float(POSITIVE)),
            param("stride", int(1, 9)),
            param("gamma", float(PROBABILITY)),
        ];
        let error = spec(EXTRA).check_params::<Two>().unwrap_err();
        assert!(
            error.contains("declared but not read by its Params: [\"gamma\"]"),
            "{error}"
        );
    }

    #[test]
    fn values_are_checked_against_the_declared_limits() {
        const PARAMS: &[ParamSpec] = &[
            param("rate_hz", float(POSITIVE)),
            param("stride", int(1, 9)),
            param("clock", ParamType::Enum(&["lockstep", "realtime"])),
            param(
                "radii_m",
                ParamType::FloatArray {
                    range: POSITIVE,
                    min_len: 1,
                    max_len: 2,
                },
            ),
        ];
        let kind = spec(PARAMS);
        let table = |text: &str| -> toml::Table { text.parse().unwrap() };
        let ok = table("rate_hz = 30\nstride = 9\nclock = \"realtime\"\nradii_m = [0.5, 1]");
        assert_eq!(kind.check_values("s", &ok), Ok(()));
        for (bad, says) in [
            ("rate_hz = 0.0", "`rate_hz`: expected a number in (0, inf)"),
            ("rate_hz = inf", "`rate_hz`"),
            ("stride = 10", "`stride`: expected an integer in 1..=9"),
            ("stride = 2.0", "`stride`"),
            ("clock = \"slow\"", "`clock`: expected one of"),
            ("radii_m = []", "`radii_m`: expected 1 to 2 numbers"),
            ("radii_m = [1.0, -1.0]", "`radii_m`"),
            ("gamma = 0.5", "has no parameter `gamma`"),
        ] {
            let error = kind.check_values("s", &table(bad)).unwrap_err();
            assert!(
                error.contains(says) && error.starts_with("[stages.s.params]"),
                "{bad}: {error}"
            );
        }
    }

    #[test]
    fn a_typed_port_lists_its_payload_s_type_name() {
        const DEPTH: InputPort<sarex_ipc_types::DepthFrame> = InputPort::new("depth", false);
        const ACTION: OutputPort<sarex_ipc_types::ActionCommand> = OutputPort::new("action");
        assert_eq!(
            DEPTH.spec(),
            KindInput {
                name: "depth",
                type_name: "sarex/DepthFrame/v1",
                required: false
            }
        );
        assert_eq!(
            ACTION.spec().type_name,
            sarex_ipc_types::type_names::ACTION_COMMAND
        );
    }
}
