//! # sarex-pipeline
//!
//! The pipeline file: its format, its validator (every problem reported, each located at a key
//! or value, [`load`]), and the supervisor that runs a pipeline as one child process per stage
//! ([`launch()`]).
//!
//! ## The pipeline file
//!
//! ```toml
//! [pipeline]
//! name = "default"                 # required, non-empty
//! description = "closed-loop sim in the bundled household scene"
//! max_steps = 300                  # step budget, ≥ 1 (default 300; CLI --max-steps overrides)
//! wall_time_s = 120.0              # wall-time limit, > 0 (default 120; CLI --wall-time overrides)
//! seed = 1                         # seed passed to every stage, ≥ 0 (default 0; CLI --seed overrides)
//!
//! [stages.sensor]                  # stage name: 1–48 ASCII letters, digits, `_`, `-`
//! kind = "sensor-bridge"           # required: a built-in kind (its port contract), or a custom kind
//! # binary = "path/to/exe"         # run this executable instead of the built-in stage
//!                                  # (relative to the pipeline file's directory; must be executable)
//! restart = "on-failure"           # never | on-failure | always   (default never)
//! max_restarts = 3                 # 0..=100, default 3 (restarts over the whole run)
//! backoff_ms = 200                 # 0..=5000, default 200; doubles per consecutive restart, capped at 5 s
//! busy_poll = false                # true: spin on the inputs instead of waiting on events (lowest latency, one busy core)
//! debug_delay_ms = 0               # 0..=10000: a synthetic delay slept in the processing of every input (profiler checks)
//! [stages.sensor.params]           # kind-specific, checked against the kind's parameter list
//! clock = "lockstep"
//! [stages.sensor.inputs]           # input name -> "stage.output" or { from = "stage.output", queue = 4 }
//! action = "policy.action"         # queue: 1..=256 samples (default: the stage's own)
//! ```
//!
//! Unknown keys are errors at every level (with a did-you-mean suggestion). The built-in
//! kinds are listed in [`kinds::KINDS`]; each declares its ports and parameters once, in its
//! stage's crate (`stages/<crate>/src/kind.rs`), and opens its ports through the same
//! constants (a test checks this table against the declarations):
//!
//! | kind | inputs (optional ones in parentheses) | outputs |
//! |---|---|---|
//! | `sensor-bridge` | (`action`) | `depth`, `segmentation`, `pose`, `map`, `truth` |
//! | `segmentation-adapter` | `depth`, `segmentation` | `detections` |
//! | `semantic` | `detections` | `state` |
//! | `valuemap` | `state`, `map`, (`depth`) | `basis`, `targets` |
//! | `policy` | `basis`, `pose` | `action`, `values` |
//!
//! Every stage also has the output `stats` (`sarex/StageStats/v2`), which `sarex run` reads.
//! An input must name an existing stage and output, must not name its own stage, and the
//! output's payload type must be the one the input expects; every required input must be
//! connected. A parameter may be omitted (the stage has a default), except `weights` of
//! `policy`, required unless `method` is `greedy`, `frontier`, `random` or `oracle`. `model` and `weights` must be readable
//! files, relative to the pipeline file's directory; in the loaded [`Pipeline`], path
//! parameters are absolute and floats given as integers are floats.
//!
//! **Custom stages.** A stage with `binary` and a `kind` that is not built in is a custom
//! stage: it must declare its outputs, `outputs = { name = "owner/Type/vN", ... }` (not
//! `stats`); its params are free-form and its inputs are only checked to name existing
//! outputs (a built-in stage reading a custom output still checks the type). A built-in kind
//! with `binary` keeps the kind's contract and parameter checks.
//!
//! ## Running
//!
//! [`launch()`] applies the command line's overrides, writes each stage's resolved
//! configuration to `<run-dir>/config/<stage>.json` ([`resolve`]) and starts every stage as
//! a child process in its own process group: a built-in kind runs
//! `<sarex> stage <kind> --config FILE`, a `binary` runs `<binary> --config FILE`. A stage
//! reads nothing else ([`sarex_stage_runtime::process`]).
//! See the [`launch`](mod@launch) module for supervision, stopping and cleanup.

pub mod diagnostics;
pub mod kinds;
pub mod launch;
mod model;
mod outline;
mod overrides;
pub mod resolve;
mod validate;
pub use validate::file_keys;
pub use validate::hosts::{LINK_PROTOCOLS, endpoint_problem};

use std::path::Path;

pub use diagnostics::{Diagnostics, Location, Problem, ProblemKind};
pub use launch::{
    LaunchError, LaunchOptions, NoHooks, Outcome, Progress, RunHooks, RunManifest, RunReport, StageReport,
    StageState, StatsMonitor, StatusMode, find_running, launch, launch_with, running_pipelines,
};
pub use model::{
    Crossing, DEFAULT_BACKOFF_MS, DEFAULT_MAX_RESTARTS, DEFAULT_MAX_STEPS, DEFAULT_SEED, DEFAULT_WALL_TIME_S,
    Host, MAX_BACKOFF, MAX_DEBUG_DELAY_MS, MAX_QUEUE, MAX_RESTARTS_LIMIT, MAX_STAGES, Pipeline, Restart,
    RestartPolicy, Stage, StageInput, StageOutput,
};
pub use outline::{StageOutline, outline};
pub use overrides::{ParamOverride, parse_toml_value};
pub use resolve::RunPlace;

/// Reads and validates the pipeline file at `path`: the typed pipeline, or every problem
/// found, each located (`file:line:column`, as `path` is written) at the key or value.
///
/// Relative paths in the file (`binary`, `model`, `weights`, `recording`) are resolved against
/// the file's directory; `model` and `weights` must be readable files.
pub fn load(path: impl AsRef<Path>) -> Result<Pipeline, Diagnostics> {
    validate::load(path.as_ref())
}

/// Validates `text` as if it were the contents of the pipeline file at `path` (which need not
/// exist; its directory is used to resolve relative paths, and its name in diagnostics).
pub fn parse(text: &str, path: impl AsRef<Path>) -> Result<Pipeline, Diagnostics> {
    validate::parse(text, path.as_ref())
}
