//! The validated, typed pipeline.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::kinds::{self, KindSpec};

/// Step budget when neither the file nor the command line gives one.
pub const DEFAULT_MAX_STEPS: u64 = 300;
/// Wall-time limit (s) when neither the file nor the command line gives one.
pub const DEFAULT_WALL_TIME_S: f64 = 120.0;
/// Seed when neither the file nor the command line gives one.
pub const DEFAULT_SEED: u64 = 0;
/// Restarts allowed when a stage gives none.
pub const DEFAULT_MAX_RESTARTS: u32 = 3;
/// First restart delay (ms) when a stage gives none.
pub const DEFAULT_BACKOFF_MS: u64 = 200;
/// Most restarts a stage may allow.
pub const MAX_RESTARTS_LIMIT: u32 = 100;
/// Longest delay between restarts: the backoff doubles up to this.
pub const MAX_BACKOFF: Duration = Duration::from_secs(5);
/// Most stages a pipeline may have: each is an OS process with its own iceoryx2 node.
pub const MAX_STAGES: usize = 64;
/// Largest input queue (samples buffered by the subscriber).
pub const MAX_QUEUE: u32 = 256;
/// Largest `debug_delay_ms` of a stage: 10 s.
pub const MAX_DEBUG_DELAY_MS: u64 = 10_000;

/// A validated pipeline: what [`crate::load`] returns.
#[derive(Debug, Clone)]
pub struct Pipeline {
    /// The pipeline file, absolute.
    pub path: PathBuf,
    /// `[pipeline] name`.
    pub name: String,
    /// `[pipeline] description`.
    pub description: Option<String>,
    /// Step budget (`max_steps`, default [`DEFAULT_MAX_STEPS`]).
    pub max_steps: u64,
    /// Wall-time limit in seconds (`wall_time_s`, default [`DEFAULT_WALL_TIME_S`]).
    pub wall_time_s: f64,
    /// Seed passed to every stage (`seed`, default [`DEFAULT_SEED`]).
    pub seed: u64,
    /// The stages in file order; `stages[i].index == i`.
    pub stages: Vec<Stage>,
    /// `[hosts.NAME]`, in file order: the machines the stages are placed on (each stage names
    /// one with `host`). Empty: every stage runs on the machine that runs the file.
    pub hosts: Vec<Host>,
    pub(crate) by_name: HashMap<String, usize>,
}

impl Pipeline {
    /// The stage called `name` (a hash lookup).
    pub fn stage(&self, name: &str) -> Option<&Stage> {
        self.by_name.get(name).map(|&i| &self.stages[i])
    }

    /// The pipeline's source: the first stage of kind [`kinds::SOURCE_KIND`]. The episode
    /// ends when it exits with status 0.
    pub fn source(&self) -> Option<&Stage> {
        self.stages.iter().find(|s| s.kind == kinds::SOURCE_KIND)
    }

    /// The directory of the pipeline file: relative paths in it are relative to this.
    pub fn dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("/"))
    }

    /// The host called `name`.
    pub fn host(&self, name: &str) -> Option<&Host> {
        self.hosts.iter().find(|h| h.name == name)
    }

    /// Whether stage `stage` runs on host `host` (every stage does when the file places none).
    pub fn runs_on(&self, stage: &Stage, host: Option<&str>) -> bool {
        match (&stage.host, host) {
            (Some(placed), Some(host)) => placed == host,
            _ => true,
        }
    }

    /// Every data topic that crosses hosts: an output of a stage on one host that a stage on
    /// another host takes as input, with the hosts that take it, in file order.
    pub fn crossings(&self) -> Vec<Crossing> {
        let mut out: Vec<Crossing> = Vec::new();
        for stage in &self.stages {
            for input in &stage.inputs {
                let from = &self.stages[input.stage_index];
                let (Some(from_host), Some(to_host)) = (&from.host, &stage.host) else {
                    continue;
                };
                if from_host == to_host {
                    continue;
                }
                let topic = input.service_name();
                match out.iter_mut().find(|c| c.topic == topic) {
                    Some(c) if !c.to_hosts.contains(to_host) => c.to_hosts.push(to_host.clone()),
                    Some(_) => {}
                    None => out.push(Crossing {
                        topic,
                        type_name: input.type_name.clone(),
                        stage: input.stage_index,
                        from_host: from_host.clone(),
                        to_hosts: vec![to_host.clone()],
                    }),
                }
            }
        }
        out.sort_by_key(|c| (c.stage, c.topic.clone()));
        out
    }
}

/// A machine of a pipeline placed on several (`[hosts.NAME]`): how its Zenoh session is
/// reached and reaches the others.
#[derive(Debug, Clone, PartialEq)]
pub struct Host {
    /// The host's name (`[hosts.NAME]`).
    pub name: String,
    /// `listen`: Zenoh endpoints (`tcp/ADDRESS:PORT`) this host's session listens on.
    pub listen: Vec<String>,
    /// `connect`: Zenoh endpoints of other hosts this host's session connects to.
    pub connect: Vec<String>,
    /// `[hosts.NAME.zenoh]`: further Zenoh configuration, each key a path in Zenoh's
    /// configuration (`"transport/link/tx/lease" = 2000`) with its value as JSON.
    pub zenoh: Vec<(String, serde_json::Value)>,
}

/// A data topic published on one host and taken on others: what a host link bridges.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Crossing {
    /// `stage.output`.
    pub topic: String,
    /// Its payload type name.
    pub type_name: String,
    /// The publishing stage's index.
    pub stage: usize,
    /// The publishing stage's host.
    pub from_host: String,
    /// The hosts whose stages take it.
    pub to_hosts: Vec<String>,
}

/// One stage of a pipeline.
#[derive(Debug, Clone)]
pub struct Stage {
    /// Position in the file, from 0 (what stages put in `TraceHop::stage`).
    pub index: usize,
    /// The stage name (`[stages.NAME]`).
    pub name: String,
    /// `kind`: a built-in kind, or a custom kind's free name.
    pub kind: String,
    /// The built-in kind's contract; None for a custom kind.
    pub spec: Option<&'static KindSpec>,
    /// `binary`, resolved to an absolute path: run this instead of the built-in stage.
    pub binary: Option<PathBuf>,
    /// `[stages.NAME.params]`. For a built-in kind every parameter has been checked; floats
    /// given as integers are stored as floats and paths are resolved to absolute paths.
    pub params: toml::Table,
    /// The connected inputs, in file order.
    pub inputs: Vec<StageInput>,
    /// The outputs, including the implicit `stats` (last).
    pub outputs: Vec<StageOutput>,
    /// What to do when the stage's process exits.
    pub restart: RestartPolicy,
    /// `busy_poll = true`: the stage spins on its inputs instead of waiting on events
    /// (lowest latency; it keeps one core busy).
    pub busy_poll: bool,
    /// `debug_delay_ms = N`: the stage's runtime sleeps N ms in the processing of every input
    /// (before its first publish from it), a synthetic delay for checking where the profiler
    /// attributes latency; 0 (the default): none. At most [`MAX_DEBUG_DELAY_MS`].
    pub debug_delay_ms: u64,
    /// `host = "NAME"`: the machine it runs on, one of the pipeline's `[hosts]` (None when the
    /// file places no stage).
    pub host: Option<String>,
}

impl Stage {
    /// The input called `name`.
    pub fn input(&self, name: &str) -> Option<&StageInput> {
        self.inputs.iter().find(|i| i.name == name)
    }

    /// The output called `name`.
    pub fn output(&self, name: &str) -> Option<&StageOutput> {
        self.outputs.iter().find(|o| o.name == name)
    }

    /// Whether the kind is not a built-in one (the stage declared its own outputs).
    pub fn is_custom(&self) -> bool {
        self.spec.is_none()
    }
}

/// One connected input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StageInput {
    /// Input name (the key in `[stages.X.inputs]`).
    pub name: String,
    /// The source stage's name.
    pub stage: String,
    /// The source stage's index.
    pub stage_index: usize,
    /// The source stage's output name.
    pub output: String,
    /// The payload type name of that output.
    pub type_name: String,
    /// `queue`: how many samples to buffer (None: the stage's default).
    pub queue: Option<u32>,
}

impl StageInput {
    /// The iceoryx2 service name of the source output: `"{stage}.{output}"`.
    pub fn service_name(&self) -> String {
        format!("{}.{}", self.stage, self.output)
    }
}

/// One output.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StageOutput {
    /// Output name.
    pub name: String,
    /// The payload type name it publishes.
    pub type_name: String,
}

/// When a stage's process is restarted after it exits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Restart {
    /// Never (`"never"`, the default).
    #[default]
    Never,
    /// After a non-zero exit or a death by signal (`"on-failure"`).
    OnFailure,
    /// After any exit (`"always"`).
    Always,
}

impl Restart {
    /// The names used in the file, in order.
    pub const NAMES: [&'static str; 3] = ["never", "on-failure", "always"];

    /// The value called `name` in the file.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "never" => Some(Restart::Never),
            "on-failure" => Some(Restart::OnFailure),
            "always" => Some(Restart::Always),
            _ => None,
        }
    }

    /// Whether an exit (`success`: status 0) calls for a restart.
    pub fn wants_restart(self, success: bool) -> bool {
        match self {
            Restart::Never => false,
            Restart::OnFailure => !success,
            Restart::Always => true,
        }
    }
}

/// A stage's restart policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RestartPolicy {
    /// When to restart.
    pub mode: Restart,
    /// Most restarts over the run (`max_restarts`, default [`DEFAULT_MAX_RESTARTS`]).
    pub max_restarts: u32,
    /// First restart delay in ms (`backoff_ms`, default [`DEFAULT_BACKOFF_MS`]).
    pub backoff_ms: u64,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        RestartPolicy {
            mode: Restart::Never,
            max_restarts: DEFAULT_MAX_RESTARTS,
            backoff_ms: DEFAULT_BACKOFF_MS,
        }
    }
}

impl RestartPolicy {
    /// The delay before restart number `consecutive` (1 for the first of a series):
    /// `backoff_ms · 2^(consecutive − 1)`, capped at [`MAX_BACKOFF`].
    pub fn delay(&self, consecutive: u32) -> Duration {
        let doublings = consecutive.saturating_sub(1).min(32);
        let ms = self.backoff_ms.saturating_mul(1u64 << doublings);
        Duration::from_millis(ms).min(MAX_BACKOFF)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_per_consecutive_restart_up_to_five_seconds() {
        let policy = RestartPolicy {
            mode: Restart::OnFailure,
            max_restarts: 10,
            backoff_ms: 200,
        };
        let ms: Vec<u128> = (1..=7).map(|n| policy.delay(n).as_millis()).collect();
        assert_eq!(ms, [200, 400, 800, 1600, 3200, 5000, 5000]);
        assert_eq!(policy.delay(0).as_millis(), 200);
        assert_eq!(policy.delay(u32::MAX), MAX_BACKOFF);
        let zero = RestartPolicy {
            backoff_ms: 0,
            ..policy
        };
        assert_eq!(zero.delay(5), Duration::ZERO);
    }

    #[test]
    fn restart_modes() {
        assert!(!Restart::Never.wants_restart(false));
        assert!(Restart::OnFailure.wants_restart(false));
        assert!(!Restart::OnFailure.wants_restart(true));
        assert!(Restart::Always.wants_restart(true));
        for name in Restart::NAMES {
            assert!(Restart::from_name(name).is_some());
        }
    }
}
