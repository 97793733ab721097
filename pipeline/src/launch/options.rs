//! What a caller chooses about a run ([`LaunchOptions`]) and why a run could not start
//! ([`LaunchError`]).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use super::{DEFAULT_GRACE, SOURCE_WAIT};
use crate::overrides::ParamOverride;

/// How the launcher shows the stages' status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatusMode {
    /// A status area redrawn twice a second (stderr, when it is a terminal).
    Live,
    /// One status line per stage every 5 s, on stdout.
    Headless,
    /// No status (the children's output and the launcher's messages only).
    Quiet,
}

/// How to run a pipeline.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// The executable that runs built-in stages as `<exe> stage <kind> ARGS` (`sarex` itself).
    pub stage_exe: PathBuf,
    /// Step budget, instead of the file's.
    pub max_steps: Option<u64>,
    /// Wall-time limit, instead of the file's.
    pub wall_time: Option<Duration>,
    /// Seed, instead of the file's.
    pub seed: Option<u64>,
    /// Run directory to use and keep (created if missing); None: a temporary one, removed at
    /// the end.
    pub run_dir: Option<PathBuf>,
    /// How to show the status.
    pub status: StatusMode,
    /// Time between SIGTERM and SIGKILL when stopping.
    pub grace: Duration,
    /// How long the source waits for every other stage to report running ([`SOURCE_WAIT`]).
    pub source_wait: Duration,
    /// Whether SIGINT and SIGTERM to this process stop the run (as interrupted). This installs
    /// iceoryx2's process-wide signal handler; leave it off in a library or a test.
    pub handle_signals: bool,
    /// Set this flag (from another thread) to stop the run as interrupted.
    pub interrupt: Option<Arc<AtomicBool>>,
    /// Parameters set on the command line, over the file's (`sarex run --set stage.key=value`).
    pub overrides: Vec<ParamOverride>,
    /// A progress bar (live status) or line (headless) for one stage's work of known size.
    pub progress: Option<Progress>,
    /// Say so when a stage has published nothing for this long after the source started
    /// ([`STALL_AFTER`] by default; `None`: never). The run goes on.
    pub stall_after: Option<Duration>,
    /// On a pipeline placed on several hosts, the host this run is (`sarex run --host NAME`):
    /// only its stages run here.
    pub host: Option<String>,
    /// How long a host waits at the start for the other hosts ([`WAIT_FOR_HOSTS`]).
    pub wait_for_hosts: Duration,
}

/// How long a host waits for the other hosts of its pipeline at the start, by default.
pub const WAIT_FOR_HOSTS: Duration = Duration::from_secs(30);

/// How long a stage may publish nothing before the run says the pipeline stalled.
pub const STALL_AFTER: Duration = Duration::from_secs(5);

/// A stage's progress through work of known size (`sarex play`: the messages of a recording),
/// measured by the samples it has published.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Progress {
    /// The stage's index.
    pub stage: usize,
    /// Samples it will publish in all.
    pub total: u64,
    /// What the bar shows before the counts.
    pub label: String,
}

impl LaunchOptions {
    /// Options with the file's budgets, a temporary run directory, the live status, a 3 s
    /// grace period and no signal handling.
    pub fn new(stage_exe: impl Into<PathBuf>) -> Self {
        LaunchOptions {
            stage_exe: stage_exe.into(),
            max_steps: None,
            wall_time: None,
            seed: None,
            run_dir: None,
            status: StatusMode::Live,
            grace: DEFAULT_GRACE,
            source_wait: SOURCE_WAIT,
            handle_signals: false,
            interrupt: None,
            overrides: Vec::new(),
            progress: None,
            stall_after: Some(STALL_AFTER),
            host: None,
            wait_for_hosts: WAIT_FOR_HOSTS,
        }
    }
}

/// Why [`launch`](super::launch()) could not run the pipeline at all.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A `--set` override is refused (as the same value in the file would be).
    #[error("{0}")]
    Override(String),
    /// The run directory could not be created.
    #[error("cannot create the run directory {}: {source}", path.display())]
    RunDir {
        /// The directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The prefix is not a valid iceoryx2 file-name prefix.
    #[error("invalid iceoryx2 prefix `{prefix}`: {reason}")]
    Prefix {
        /// The prefix.
        prefix: String,
        /// Why.
        reason: String,
    },
    /// The wall-time limit is not a positive, finite number of seconds.
    #[error("invalid wall-time limit {0} s")]
    WallTime(f64),
    /// A [`RunHooks::before_stages`](super::RunHooks::before_stages) hook refused to start the run.
    #[error("{0}")]
    Hook(String),
    /// The host is not one of the pipeline's, or the other hosts did not come up.
    #[error("{0}")]
    Host(String),
}
