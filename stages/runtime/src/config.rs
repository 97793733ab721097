//! What a stage process is told when it starts.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// Where one input comes from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct InputSource {
    /// The publish-subscribe service, `"stage.output"`.
    pub service: String,
    /// Subscriber queue depth (samples); older samples are dropped (and counted) past it.
    pub queue: usize,
}

/// A stage's identity and settings: everything a stage process is told, resolved by the
/// launcher (the file's section with the command line's overrides applied and checked) and
/// handed over as a file ([`crate::process`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageConfig {
    /// Stage name in the pipeline file.
    pub name: String,
    /// Index of the stage in the pipeline file (the `stage` field of trace hops).
    pub index: u32,
    /// The stage's `[stages.NAME.params]` table.
    pub params: toml::Table,
    /// Input name → source.
    pub inputs: BTreeMap<String, InputSource>,
    /// The run's iceoryx2 prefix: keeps two pipelines on one machine apart.
    pub prefix: String,
    /// Directory for the stage's summary file.
    pub run_dir: PathBuf,
    /// The run's seed.
    pub seed: u64,
    /// The run's step budget (used by source stages).
    pub max_steps: u64,
    /// Spin on the inputs instead of waiting on events (lowest latency, one busy core).
    pub busy_poll: bool,
    /// A synthetic delay (ms) added to the processing of every input, for profiling: the
    /// stage sleeps this long before the first publish derived from each [`crate::Stamp`], so
    /// it lands in the stage's processing time (publish − start). 0: none.
    pub debug_delay_ms: u64,
    /// Directory the pipeline file lives in: relative paths in params resolve against it.
    pub base_dir: PathBuf,
}

/// A configuration problem found at stage start-up.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The parameters do not deserialise into the stage's parameter type.
    #[error("[stages.{stage}.params]: {message}")]
    Params {
        /// Stage name.
        stage: String,
        /// What the deserialiser said.
        message: String,
    },
    /// The stage needs an input the pipeline does not connect.
    #[error("stage `{stage}`: input `{input}` is not connected")]
    MissingInput {
        /// Stage name.
        stage: String,
        /// Input name.
        input: String,
    },
}

impl StageConfig {
    /// A configuration for tests and tools: no params, no inputs, the given prefix.
    pub fn new(name: &str, index: u32, prefix: &str, run_dir: PathBuf) -> StageConfig {
        StageConfig {
            name: name.to_owned(),
            index,
            params: toml::Table::new(),
            inputs: BTreeMap::new(),
            prefix: prefix.to_owned(),
            run_dir,
            seed: 0,
            max_steps: u64::MAX,
            busy_poll: false,
            debug_delay_ms: 0,
            base_dir: PathBuf::from("."),
        }
    }

    /// Connects input `name` to `service` ("stage.output") with queue depth `queue`.
    pub fn with_input(mut self, name: &str, service: &str, queue: usize) -> StageConfig {
        self.inputs.insert(
            name.to_owned(),
            InputSource {
                service: service.to_owned(),
                queue,
            },
        );
        self
    }

    /// The parameters as the stage's own type (missing keys take the type's serde defaults).
    pub fn params<P: DeserializeOwned>(&self) -> Result<P, ConfigError> {
        self.params
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Params {
                stage: self.name.clone(),
                message: e.message().to_owned(),
            })
    }

    /// A path parameter resolved against the pipeline file's directory.
    pub fn resolve(&self, path: &str) -> PathBuf {
        let p = PathBuf::from(path);
        if p.is_absolute() { p } else { self.base_dir.join(p) }
    }
}
