//! Running a pipeline: one child process per stage, supervised.
//!
//! [`launch()`] does, in order:
//!
//! 1. applies and checks the overrides ([`crate::Pipeline::with_overrides`]), chooses a
//!    unique iceoryx2 prefix ([`unique_prefix`]) and a run directory (a new temporary one,
//!    removed at the end, unless [`LaunchOptions::run_dir`] is given), and writes each
//!    stage's resolved configuration into it ([`crate::resolve`]);
//! 2. removes the iceoryx2 resources of dead processes ([`clean_stale_resources`]);
//! 3. starts every stage, in file order, as a child process in its own process group, with no
//!    shell and stdin closed, as `PROGRAM --config <run-dir>/config/<stage>.json`; each line a child
//!    writes to stdout or stderr is printed to the same stream prefixed `[stage] `. The
//!    source starts last, once every other stage has published stats (so its ports exist),
//!    or after [`LaunchOptions::source_wait`];
//! 4. subscribes to every stage's `"{stage}.stats"` topic and shows per stage its state, rate,
//!    latency p50/p99, drops and restarts ([`StatusMode`]);
//! 5. supervises: when a child exits, its [`crate::RestartPolicy`] decides
//!    (never; on-failure: restart after a non-zero exit or a death by signal; always: after
//!    any exit), at most `max_restarts` times over the run, each after
//!    `backoff_ms · 2^(k−1)` ms (capped at 5 s) for the k-th consecutive restart (the series
//!    starts over once a process has run for [`STABLE_AFTER`]); a stage that fails without a
//!    restart left fails the run;
//! 6. ends the run when the source (the first `sensor-bridge` stage) exits with status 0 (a
//!    pipeline without one ends when every stage has exited cleanly), on
//!    [`LaunchOptions::interrupt`] or SIGINT/SIGTERM (with [`LaunchOptions::handle_signals`]),
//!    at the wall-time limit, or when a stage fails;
//! 7. stops: SIGTERM to every child's process group, [`LaunchOptions::grace`] to exit, then
//!    SIGKILL; every child is reaped. A guard does the same (SIGKILL) if the launcher itself
//!    panics, so no child outlives it;
//! 8. removes every `/dev/shm` and iceoryx2 entry whose name contains the prefix, reads each
//!    stage's `<run-dir>/<stage>.summary.json`, and returns a [`RunReport`].

mod ipc;
mod manifest;
mod stats;

use std::collections::VecDeque;
use std::ffi::OsString;
use std::fmt;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rustix::process::{Pid, Signal, kill_process_group};
use sarex_ipc_types::StageStats;

pub use ipc::{
    PREFIX_HEAD, SHM_DIR, StaleCleanup, clean_stale_resources, iceoryx_config, parse_prefix,
    prefixed_entries, remove_prefixed_entries, unique_prefix,
};

pub use manifest::{ManifestTopic, RunManifest, find_running, running_pipelines, runs_dir};

use crate::model::{Pipeline, RestartPolicy};
use crate::overrides::ParamOverride;
use crate::resolve::{RunPlace, write_stage_configs};
pub use stats::StatsMonitor;

/// How long a process must have run for its next restart to count as the first of a new
/// series (the backoff starts over at `backoff_ms`).
pub const STABLE_AFTER: Duration = Duration::from_secs(10);
/// Default time between SIGTERM and SIGKILL when stopping.
pub const DEFAULT_GRACE: Duration = Duration::from_secs(3);
/// How often the live status area is redrawn.
pub const LIVE_STATUS_PERIOD: Duration = Duration::from_millis(500);
/// How often headless mode prints the status lines.
pub const HEADLESS_STATUS_PERIOD: Duration = Duration::from_secs(5);
/// A stage that publishes no stats counts as running after this long alive.
const RUNNING_AFTER: Duration = Duration::from_secs(1);
/// How long the source waits for the other stages to report running before it starts anyway.
pub const SOURCE_WAIT: Duration = Duration::from_secs(5);
/// The supervision loop's period.
const TICK: Duration = Duration::from_millis(20);
/// How long to wait after the stop for the children's last output lines.
const OUTPUT_DRAIN: Duration = Duration::from_secs(1);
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
}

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
        }
    }
}

/// Why [`launch`] could not run the pipeline at all.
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
    /// A [`RunHooks::before_stages`] hook refused to start the run.
    #[error("{0}")]
    Hook(String),
}

/// Removes the run's registry entry when the run ends, however it ends.
struct Registered<'a>(&'a RunManifest);
impl Drop for Registered<'_> {
    fn drop(&mut self) {
        self.0.withdraw();
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// The source stage exited with status 0 (or, without a source, every stage exited
    /// cleanly).
    EpisodeEnd,
    /// The source exited with status 0 after using the whole step budget (its summary's
    /// `steps` reached `max_steps`).
    StepBudget,
    /// The wall-time limit was reached.
    WallTime,
    /// Stopped by SIGINT/SIGTERM or [`LaunchOptions::interrupt`].
    Interrupted,
    /// A stage failed with no restart left.
    StageFailed {
        /// The stage.
        stage: String,
    },
}

impl Outcome {
    /// Whether the episode ended normally (episode end or step budget): exit code 0.
    pub fn is_success(&self) -> bool {
        matches!(self, Outcome::EpisodeEnd | Outcome::StepBudget)
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Outcome::EpisodeEnd => f.write_str("episode end"),
            Outcome::StepBudget => f.write_str("step budget"),
            Outcome::WallTime => f.write_str("wall time"),
            Outcome::Interrupted => f.write_str("interrupted"),
            Outcome::StageFailed { stage } => write!(f, "stage `{stage}` failed"),
        }
    }
}

/// What a stage is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageState {
    /// Not started yet: the source waits for the other stages (or the run ended first).
    NotStarted,
    /// Started; no stats yet and alive for less than a second.
    Starting,
    /// Running (publishing stats, or alive for a second).
    Running,
    /// Exited; waiting out the backoff before it is started again.
    Restarting,
    /// Exited and not restarted (a clean exit, or its policy says so).
    Exited,
    /// Failed with no restart left (or could not be started).
    Failed,
    /// Stopped by the launcher at the end of the run.
    Stopped,
}

impl fmt::Display for StageState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(match self {
            StageState::NotStarted => "not started",
            StageState::Starting => "starting",
            StageState::Running => "running",
            StageState::Restarting => "restarting",
            StageState::Exited => "exited",
            StageState::Failed => "failed",
            StageState::Stopped => "stopped",
        })
    }
}

/// One stage's part of a [`RunReport`].
#[derive(Debug, Clone)]
pub struct StageReport {
    /// Stage name.
    pub name: String,
    /// State at the end.
    pub state: StageState,
    /// Restarts over the run.
    pub restarts: u32,
    /// How its last process ended.
    pub last_exit: Option<ExitStatus>,
    /// The pid of every process started for it, in order.
    pub pids: Vec<u32>,
    /// Why it could not be started, if so.
    pub error: Option<String>,
    /// `<run-dir>/<stage>.summary.json`, if the stage wrote one (a JSON object).
    pub summary: Option<serde_json::Map<String, serde_json::Value>>,
    /// Why the summary could not be read, if it exists but is not a JSON object.
    pub summary_error: Option<String>,
    /// The last `StageStats` the stage published, if any arrived.
    pub last_stats: Option<StageStats>,
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The pipeline's name.
    pub pipeline: String,
    /// How the run ended.
    pub outcome: Outcome,
    /// Launch to the end of cleanup.
    pub wall_time: Duration,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The run directory.
    pub run_dir: PathBuf,
    /// Whether the run directory was kept (given by the caller).
    pub run_dir_kept: bool,
    /// The stages, in file order.
    pub stages: Vec<StageReport>,
    /// iceoryx2 and shared-memory entries with the prefix that could not be removed (empty
    /// after a clean run).
    pub leftovers: Vec<PathBuf>,
}

impl RunReport {
    /// The first stage summary's value under `key`, in file order.
    fn summary_value(&self, key: &str) -> Option<&serde_json::Value> {
        self.stages.iter().find_map(|s| s.summary.as_ref()?.get(key))
    }

    /// The episode as a person reads it, from the stages' summaries (none if no stage
    /// reported targets): how it ended, each target's outcome with its frame, the inferred
    /// activities.
    pub fn episode_lines(&self) -> Option<String> {
        use std::fmt::Write as _;
        let targets = self.summary_value("targets_found")?.as_array()?;
        let absent = self.summary_value("absent").and_then(|a| a.as_array());
        let in_world: Option<Vec<&str>> = self
            .summary_value("objects_in_world")
            .and_then(|o| o.as_array())
            .map(|o| o.iter().filter_map(|v| v.as_str()).collect());
        let mut out = String::new();
        let ended = self
            .summary_value("outcome")
            .and_then(|o| o.as_str())
            .unwrap_or("?");
        let steps = self
            .summary_value("steps")
            .map_or_else(|| "?".to_owned(), |s| s.to_string());
        let _ = writeln!(out, "episode: {ended}, {steps} steps");
        if targets.is_empty() {
            let _ = writeln!(out, "  no search target was chosen");
        } else {
            let _ = writeln!(
                out,
                "  {:<14} {:<8} {:>6}  in the world",
                "target", "outcome", "frame"
            );
        }
        for t in targets {
            let class = t["class"].as_str().unwrap_or("?");
            let declared = absent.and_then(|a| a.iter().find(|d| d["class"].as_str() == Some(class)));
            let (outcome, frame) = match (t["frame"].as_u64(), declared) {
                (Some(f), _) => ("found", f.to_string()),
                (None, Some(d)) => (
                    "absent",
                    d["frame"].as_u64().map_or("?".into(), |f| f.to_string()),
                ),
                (None, None) => ("missed", "-".into()),
            };
            let there = in_world
                .as_ref()
                .map_or("?", |w| if w.contains(&class) { "yes" } else { "no" });
            let _ = writeln!(out, "  {class:<14} {outcome:<8} {frame:>6}  {there}");
        }
        if let Some(concepts) = self.summary_value("concepts").and_then(|c| c.as_array()) {
            let list: Vec<String> = concepts
                .iter()
                .filter_map(|c| Some(format!("{} {:.2}", c["name"].as_str()?, c["p"].as_f64()?)))
                .collect();
            if !list.is_empty() {
                let _ = writeln!(out, "  activities: {}", list.join(", "));
            }
        }
        Some(out)
    }

    /// The report as JSON, for scripts (`sarex run --json`): every stage with its state,
    /// restarts, last exit, last stats and whole summary.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "pipeline": self.pipeline,
            "outcome": self.outcome.to_string(),
            "wall_time_s": self.wall_time.as_secs_f64(),
            "prefix": self.prefix,
            "run_dir": self.run_dir,
            "stages": self.stages.iter().map(|s| serde_json::json!({
                "name": s.name,
                "state": s.state.to_string(),
                "restarts": s.restarts,
                "last_exit": s.last_exit.map(|e| describe_exit(&e)),
                "error": s.error,
                "stats": s.last_stats.map(|st| serde_json::json!({
                    "rate_hz": st.rate_hz,
                    "latency_p50_ms": st.latency_p50_ns as f64 / 1e6,
                    "latency_p99_ms": st.latency_p99_ns as f64 / 1e6,
                    "dropped": st.dropped,
                })),
                "summary": s.summary,
            })).collect::<Vec<_>>(),
            "leftovers": self.leftovers,
        })
    }
}

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "run `{}` ended: {} after {:.1} s",
            self.pipeline,
            self.outcome,
            self.wall_time.as_secs_f64()
        )?;
        if let Some(episode) = self.episode_lines() {
            write!(f, "{episode}")?;
        }
        let width = self.stages.iter().map(|s| s.name.len()).max().unwrap_or(0).max(5);
        writeln!(
            f,
            "  {:<width$}  {:<11} {:>8}  {:>8} {:>8} {:>8} {:>6}  last exit",
            "stage", "state", "restarts", "rate Hz", "p50 ms", "p99 ms", "drops"
        )?;
        for stage in &self.stages {
            let exit = stage
                .last_exit
                .map_or_else(|| "never ran".to_owned(), |s| describe_exit(&s));
            let stats = stage.last_stats.map_or_else(
                || format!("{:>8} {:>8} {:>8} {:>6}", "-", "-", "-", "-"),
                |st| {
                    format!(
                        "{:>8.1} {:>8.2} {:>8.2} {:>6}",
                        st.rate_hz,
                        st.latency_p50_ns as f64 / 1e6,
                        st.latency_p99_ns as f64 / 1e6,
                        st.dropped
                    )
                },
            );
            writeln!(
                f,
                "  {:<width$}  {:<11} {:>8}  {stats}  {exit}",
                stage.name,
                stage.state.to_string(),
                stage.restarts
            )?;
            let pad = " ".repeat(width + 4);
            if let Some(error) = &stage.error {
                writeln!(f, "{pad}error: {error}")?;
            }
            match (&stage.summary, &stage.summary_error) {
                (Some(_), _) => {}
                (None, Some(error)) => writeln!(f, "{pad}summary: {error}")?,
                (None, None) => writeln!(f, "{pad}summary: none")?,
            }
        }
        if self.run_dir_kept {
            writeln!(
                f,
                "run directory: {} (every stage's whole summary: <stage>.summary.json)",
                self.run_dir.display()
            )?;
        }
        if self.leftovers.is_empty() {
            writeln!(f, "iceoryx2 prefix {}: nothing left", self.prefix)
        } else {
            writeln!(
                f,
                "iceoryx2 prefix {}: {} entries could not be removed",
                self.prefix,
                self.leftovers.len()
            )?;
            for path in &self.leftovers {
                writeln!(f, "  {}", path.display())?;
            }
            Ok(())
        }
    }
}

/// "exit status 3", "killed by signal 9 (SIGKILL)".
pub fn describe_exit(status: &ExitStatus) -> String {
    if let Some(code) = status.code() {
        return format!("exit status {code}");
    }
    match status.signal() {
        Some(signal) => {
            let name = match signal {
                1 => " (SIGHUP)",
                2 => " (SIGINT)",
                6 => " (SIGABRT)",
                9 => " (SIGKILL)",
                11 => " (SIGSEGV)",
                13 => " (SIGPIPE)",
                15 => " (SIGTERM)",
                _ => "",
            };
            format!("killed by signal {signal}{name}")
        }
        None => format!("{status}"),
    }
}

/// Runs `pipeline` to its end (see the module docs) and reports how it went.
///
/// Errors only when the run cannot start at all; a stage that cannot be started fails the
/// run like a stage that crashes, and is reported in the [`RunReport`].
pub fn launch(pipeline: &Pipeline, options: &LaunchOptions) -> Result<RunReport, LaunchError> {
    launch_with(pipeline, options, &mut NoHooks)
}

/// What a caller of [`launch_with`] does around the stages: a recorder or a profiler that
/// must see every sample starts before the first stage and stops after the last.
pub trait RunHooks {
    /// Called once the run's prefix exists and its manifest is written, before any stage
    /// starts; an error ends the run before it starts (as a failed launch).
    fn before_stages(&mut self, _run: &RunManifest) -> Result<(), String> {
        Ok(())
    }
    /// Called once every stage has stopped, before the run's shared memory is removed (the
    /// stages' last samples are still there).
    fn after_stages(&mut self) {}
}

/// No hooks.
#[derive(Debug, Default)]
pub struct NoHooks;
impl RunHooks for NoHooks {}

/// [`launch`] with hooks around the stages.
pub fn launch_with(
    pipeline: &Pipeline,
    options: &LaunchOptions,
    hooks: &mut dyn RunHooks,
) -> Result<RunReport, LaunchError> {
    let started = Instant::now();
    // (the one place the overrides are applied: every stage, the manifest and the hooks see
    // the resolved pipeline)
    let resolved = pipeline
        .with_overrides(&options.overrides)
        .map_err(|d| LaunchError::Override(d.render(false)))?;
    let pipeline = &resolved;
    let wall_time = match options.wall_time {
        Some(limit) => limit,
        None => Duration::try_from_secs_f64(pipeline.wall_time_s)
            .map_err(|_| LaunchError::WallTime(pipeline.wall_time_s))?,
    };
    let max_steps = options.max_steps.unwrap_or(pipeline.max_steps);
    let seed = options.seed.unwrap_or(pipeline.seed);
    let prefix = unique_prefix();
    let config = iceoryx_config(&prefix)?;
    let (run_dir, kept) = match &options.run_dir {
        Some(dir) => (dir.clone(), true),
        None => (std::env::temp_dir().join(format!("sarex-run-{prefix}")), false),
    };
    if !kept {
        let _ = std::fs::remove_dir_all(&run_dir);
    }
    std::fs::create_dir_all(&run_dir).map_err(|source| LaunchError::RunDir {
        path: run_dir.clone(),
        source,
    })?;
    let run_dir = std::fs::canonicalize(&run_dir).unwrap_or(run_dir);
    let _temp_dir = (!kept).then(|| TempDir(run_dir.clone()));
    // A kept run directory may hold an earlier run's summaries: they are not this run's.
    for stage in &pipeline.stages {
        let _ = std::fs::remove_file(summary_path(&run_dir, &stage.name));
    }
    let place = RunPlace {
        prefix: prefix.clone(),
        run_dir: run_dir.clone(),
        seed,
        max_steps,
    };
    let configs = write_stage_configs(pipeline, &place).map_err(|source| LaunchError::RunDir {
        path: run_dir.clone(),
        source,
    })?;

    let out = Output::new(options.status, pipeline, options.progress.as_ref());
    let stale = clean_stale_resources();
    if stale.dead_nodes > 0 || !stale.stale_prefixes.is_empty() {
        out.note(&format!(
            "removed stale iceoryx2 resources: {} dead nodes, {} earlier runs ({} entries)",
            stale.dead_nodes,
            stale.stale_prefixes.len(),
            stale.removed.len()
        ));
    }
    if options.handle_signals {
        // Installs iceoryx2's handler for SIGINT and SIGTERM (it records them).
        let _ = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
    }

    let names: Vec<String> = pipeline.stages.iter().map(|s| s.name.clone()).collect();
    let mut monitor = match StatsMonitor::new(&config, "sarex-run", &names) {
        Ok((monitor, warnings)) => {
            for warning in warnings {
                out.note(&warning);
            }
            Some(monitor)
        }
        Err(e) => {
            out.note(&format!("no stage stats: {e}"));
            None
        }
    };

    let manifest = RunManifest::new(pipeline, &prefix, &run_dir, seed);
    if let Err(e) = manifest.publish() {
        out.note(&format!(
            "cannot register the run for `sarex record`/`sarex profile`: {e}"
        ));
    }
    let _registered = Registered(&manifest);
    if let Err(e) = hooks.before_stages(&manifest) {
        drop(monitor);
        remove_prefixed_entries(&prefix);
        return Err(LaunchError::Hook(e));
    }
    let mut children = Children::new(pipeline, options, &configs);
    // (a limit too far away to represent is no limit)
    let deadline = started
        .checked_add(wall_time)
        .unwrap_or_else(|| started + Duration::from_secs(100 * 365 * 24 * 3600));
    let ending = supervise(&mut children, &mut monitor, pipeline, options, &out, deadline);
    children.stop(options.grace, &out);
    children.drain_output(&out, OUTPUT_DRAIN);
    out.finish();
    hooks.after_stages();

    let mut stages: Vec<StageReport> = children.slots.iter().map(Slot::report).collect();
    if let Some(monitor) = monitor.as_mut() {
        monitor.poll();
        for (index, stage) in stages.iter_mut().enumerate() {
            stage.last_stats = monitor.latest(index).map(|(stats, _)| *stats);
        }
    }
    drop(monitor);
    remove_prefixed_entries(&prefix);
    let leftovers = prefixed_entries(&prefix);

    for stage in &mut stages {
        let path = summary_path(&run_dir, &stage.name);
        match std::fs::read_to_string(&path) {
            Ok(text) => match serde_json::from_str::<serde_json::Value>(&text) {
                Ok(serde_json::Value::Object(map)) => stage.summary = Some(map),
                Ok(_) => stage.summary_error = Some(format!("{} is not a JSON object", path.display())),
                Err(e) => stage.summary_error = Some(format!("{}: {e}", path.display())),
            },
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => stage.summary_error = Some(format!("{}: {e}", path.display())),
        }
    }
    let outcome = match ending {
        Ending::Source(index) => {
            let steps = stages[index]
                .summary
                .as_ref()
                .and_then(|s| s.get("steps"))
                .and_then(serde_json::Value::as_u64);
            if steps.is_some_and(|s| s >= max_steps) {
                Outcome::StepBudget
            } else {
                Outcome::EpisodeEnd
            }
        }
        Ending::AllExited => Outcome::EpisodeEnd,
        Ending::WallTime => Outcome::WallTime,
        Ending::Interrupted => Outcome::Interrupted,
        Ending::Failed(index) => Outcome::StageFailed {
            stage: stages[index].name.clone(),
        },
    };
    drop(children);
    Ok(RunReport {
        pipeline: pipeline.name.clone(),
        outcome,
        wall_time: started.elapsed(),
        prefix,
        run_dir,
        run_dir_kept: kept,
        stages,
        leftovers,
    })
}

/// Why the supervision loop ended.
enum Ending {
    Source(usize),
    AllExited,
    WallTime,
    Interrupted,
    Failed(usize),
}

fn supervise(
    children: &mut Children,
    monitor: &mut Option<StatsMonitor>,
    pipeline: &Pipeline,
    options: &LaunchOptions,
    out: &Output,
    deadline: Instant,
) -> Ending {
    let source = pipeline.source().map(|s| s.index);
    // The source starts last, once every other stage has reported running (its ports exist).
    // Started first, its first frame would reach subscribers that join later only as history,
    // on its next connection refresh, so which stage saw which frame first would be timing.
    for index in (0..children.slots.len()).filter(|&i| Some(i) != source) {
        if let Err(e) = children.start(index) {
            out.note(&format!("cannot start `{}`: {e}", children.slots[index].name));
            return Ending::Failed(index);
        }
    }
    let mut source_waits = source.map(|index| (index, Instant::now() + options.source_wait));
    let mut next_status = Instant::now();
    loop {
        children.print_output(out, TICK);
        let now = Instant::now();
        if options
            .interrupt
            .as_ref()
            .is_some_and(|flag| flag.load(Ordering::SeqCst))
            || (options.handle_signals && iceoryx2_bb_posix::signal::SignalHandler::termination_requested())
        {
            out.note("interrupted: stopping the stages");
            return Ending::Interrupted;
        }
        if now >= deadline {
            out.note("wall-time limit reached: stopping the stages");
            return Ending::WallTime;
        }
        for index in 0..children.slots.len() {
            let Some(status) = children.try_reap(index) else {
                continue;
            };
            let slot = &mut children.slots[index];
            let success = status.success();
            let what = describe_exit(&status);
            if Some(index) == source && success {
                slot.state = StageState::Exited;
                out.note(&format!(
                    "source `{}` exited with status 0: episode over",
                    slot.name
                ));
                return Ending::Source(index);
            }
            if slot
                .started_at
                .is_some_and(|t| now.duration_since(t) >= STABLE_AFTER)
            {
                slot.consecutive = 0;
            }
            if slot.policy.mode.wants_restart(success) {
                if slot.restarts < slot.policy.max_restarts {
                    slot.restarts += 1;
                    slot.consecutive += 1;
                    let delay = slot.policy.delay(slot.consecutive);
                    slot.restart_at = Some(now + delay);
                    slot.state = StageState::Restarting;
                    out.note(&format!(
                        "`{}` {what}: restart {} of {} in {} ms",
                        slot.name,
                        slot.restarts,
                        slot.policy.max_restarts,
                        delay.as_millis()
                    ));
                } else {
                    slot.state = StageState::Failed;
                    out.note(&format!(
                        "`{}` {what}: no restart left (max_restarts = {})",
                        slot.name, slot.policy.max_restarts
                    ));
                    return Ending::Failed(index);
                }
            } else if success {
                slot.state = StageState::Exited;
                out.note(&format!("`{}` exited with status 0", slot.name));
            } else {
                slot.state = StageState::Failed;
                out.note(&format!("`{}` {what}; its restart policy is `never`", slot.name));
                return Ending::Failed(index);
            }
        }
        for index in 0..children.slots.len() {
            let slot = &children.slots[index];
            if slot.state == StageState::Restarting
                && slot.restart_at.is_some_and(|t| t <= now)
                && let Err(e) = children.start(index)
            {
                let slot = &mut children.slots[index];
                slot.state = StageState::Failed;
                out.note(&format!("cannot restart `{}`: {e}", slot.name));
                return Ending::Failed(index);
            }
        }
        if source.is_none() && children.slots.iter().all(|s| s.state == StageState::Exited) {
            out.note("every stage exited cleanly");
            return Ending::AllExited;
        }
        if let Some(monitor) = monitor.as_mut() {
            monitor.poll();
        }
        for (index, slot) in children.slots.iter_mut().enumerate() {
            let Some(since) = slot.started_at else { continue };
            // (also once it counts as running by the time alive alone)
            slot.reported |= monitor
                .as_ref()
                .and_then(|m| m.latest(index))
                .is_some_and(|(stats, at)| *at >= since && stats.state >= 1);
            if slot.state == StageState::Starting
                && (slot.reported || now.duration_since(since) >= RUNNING_AFTER)
            {
                slot.state = StageState::Running;
            }
        }
        if let Some((index, give_up)) = source_waits {
            let waiting: Vec<&str> = children
                .slots
                .iter()
                .filter(|s| s.index != index && !s.reported && s.state != StageState::Exited)
                .map(|s| s.name.as_str())
                .collect();
            if waiting.is_empty() || monitor.is_none() || now >= give_up {
                if !waiting.is_empty() && monitor.is_some() {
                    out.note(&format!(
                        "starting the source `{}` although {} did not report running within {:.1} s",
                        children.slots[index].name,
                        waiting.join(", "),
                        options.source_wait.as_secs_f64()
                    ));
                }
                if let Err(e) = children.start(index) {
                    out.note(&format!("cannot start `{}`: {e}", children.slots[index].name));
                    return Ending::Failed(index);
                }
                source_waits = None;
            }
        }
        if now >= next_status {
            let mut lines: Vec<String> = children
                .slots
                .iter()
                .enumerate()
                .map(|(i, slot)| status_line(slot, monitor.as_ref().and_then(|m| m.latest(i)).map(|l| &l.0)))
                .collect();
            let published = options
                .progress
                .as_ref()
                .and_then(|p| monitor.as_ref().and_then(|m| m.latest(p.stage)))
                .map(|(stats, _)| stats.published);
            if let Some(line) = out.progress(published) {
                lines.push(line);
            }
            next_status = now + out.status(&lines);
        }
    }
}

/// The per-stage status line.
fn status_line(slot: &Slot, stats: Option<&StageStats>) -> String {
    let ms = |ns: u64| format!("{:.1}", ns as f64 / 1e6);
    let (rate, p50, p99, drops) = match stats {
        Some(s) => (
            format!("{:.1}", s.rate_hz),
            ms(s.latency_p50_ns),
            ms(s.latency_p99_ns),
            s.dropped.to_string(),
        ),
        None => ("-".into(), "-".into(), "-".into(), "-".into()),
    };
    format!(
        "[{}] {:<10} {rate:>7} Hz  latency p50 {p50:>7} ms  p99 {p99:>7} ms  drops {drops:>5}  restarts {}",
        slot.name, slot.state, slot.restarts
    )
}

/// Removes the temporary run directory when dropped.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// One stage's process and bookkeeping.
struct Slot {
    index: usize,
    name: String,
    program: PathBuf,
    args: Vec<OsString>,
    policy: RestartPolicy,
    child: Option<Child>,
    state: StageState,
    restarts: u32,
    consecutive: u32,
    started_at: Option<Instant>,
    /// Its current process has published stats (so its ports exist).
    reported: bool,
    restart_at: Option<Instant>,
    last_exit: Option<ExitStatus>,
    error: Option<String>,
    pids: Vec<u32>,
}

impl Slot {
    /// A slot not yet started: stage `index` called `name`, run as `program args`.
    fn new(index: usize, name: String, program: PathBuf, args: Vec<OsString>, policy: RestartPolicy) -> Slot {
        Slot {
            index,
            name,
            program,
            args,
            policy,
            child: None,
            state: StageState::NotStarted,
            restarts: 0,
            consecutive: 0,
            started_at: None,
            reported: false,
            restart_at: None,
            last_exit: None,
            error: None,
            pids: Vec::new(),
        }
    }

    fn report(&self) -> StageReport {
        StageReport {
            name: self.name.clone(),
            state: self.state,
            restarts: self.restarts,
            last_exit: self.last_exit,
            pids: self.pids.clone(),
            error: self.error.clone(),
            summary: None,
            summary_error: None,
            last_stats: None,
        }
    }
}

/// A line of output from a child, or the end of one of its streams.
enum Event {
    Line { slot: usize, stderr: bool, text: String },
    Closed,
}

/// Every child of the run. Dropping it kills (SIGKILL) and reaps every child still running:
/// the guard that keeps a launcher error or panic from leaving children behind.
struct Children {
    slots: Vec<Slot>,
    tx: Sender<Event>,
    rx: Receiver<Event>,
    open_streams: usize,
    pending: VecDeque<Event>,
}

impl Children {
    /// The slots of `pipeline`'s stages, not yet started: each runs as
    /// `PROGRAM --config FILE` with its file of `configs` (in stage order).
    fn new(pipeline: &Pipeline, options: &LaunchOptions, configs: &[PathBuf]) -> Self {
        let slots = pipeline
            .stages
            .iter()
            .zip(configs)
            .map(|(stage, config)| {
                let mut argv: Vec<OsString> = Vec::new();
                let program = match &stage.binary {
                    Some(binary) => binary.clone(),
                    None => {
                        argv.push("stage".into());
                        argv.push(stage.kind.clone().into());
                        options.stage_exe.clone()
                    }
                };
                argv.extend(["--config".into(), config.clone().into()]);
                Slot::new(stage.index, stage.name.clone(), program, argv, stage.restart)
            })
            .collect();
        let (tx, rx) = mpsc::channel();
        Children {
            slots,
            tx,
            rx,
            open_streams: 0,
            pending: VecDeque::new(),
        }
    }

    /// Starts stage `index`'s process, in its own process group, with reader threads on its
    /// stdout and stderr.
    fn start(&mut self, index: usize) -> std::io::Result<()> {
        let slot = &mut self.slots[index];
        let result = Command::new(&slot.program)
            .args(&slot.args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .process_group(0)
            .spawn();
        let mut child = match result {
            Ok(child) => child,
            Err(e) => {
                slot.error = Some(format!("{}: {e}", slot.program.display()));
                slot.state = StageState::Failed;
                return Err(e);
            }
        };
        slot.pids.push(child.id());
        slot.started_at = Some(Instant::now());
        slot.reported = false;
        slot.restart_at = None;
        slot.state = StageState::Starting;
        if let Some(stdout) = child.stdout.take()
            && spawn_reader(stdout, slot.index, false, self.tx.clone())
        {
            self.open_streams += 1;
        }
        if let Some(stderr) = child.stderr.take()
            && spawn_reader(stderr, slot.index, true, self.tx.clone())
        {
            self.open_streams += 1;
        }
        slot.child = Some(child);
        Ok(())
    }

    /// If stage `index`'s process has exited: reaps it, kills what it left in its process
    /// group, and returns its status.
    fn try_reap(&mut self, index: usize) -> Option<ExitStatus> {
        let slot = &mut self.slots[index];
        let child = slot.child.as_mut()?;
        let status = match child.try_wait() {
            Ok(Some(status)) => status,
            Ok(None) => return None,
            // Cannot happen for our own unreaped child; treat as gone.
            Err(_) => ExitStatus::from_raw(1 << 8),
        };
        let pid = child.id();
        slot.child = None;
        slot.last_exit = Some(status);
        signal_group(pid, Signal::KILL);
        Some(status)
    }

    /// SIGTERM to every running child's group, `grace` to exit, then SIGKILL; reaps all.
    fn stop(&mut self, grace: Duration, out: &Output) {
        // Those that exited on their own since the last look were not stopped.
        for index in 0..self.slots.len() {
            if self.try_reap(index).is_some() {
                self.slots[index].state = StageState::Exited;
            }
        }
        for slot in &mut self.slots {
            if slot.state == StageState::Restarting {
                slot.state = StageState::Stopped;
            }
            if let Some(child) = &slot.child {
                signal_group(child.id(), Signal::TERM);
            }
        }
        let deadline = Instant::now() + grace;
        loop {
            for index in 0..self.slots.len() {
                if self.try_reap(index).is_some() {
                    let slot = &mut self.slots[index];
                    if matches!(slot.state, StageState::Starting | StageState::Running) {
                        slot.state = StageState::Stopped;
                    }
                }
            }
            if self.slots.iter().all(|s| s.child.is_none()) {
                return;
            }
            if Instant::now() >= deadline {
                break;
            }
            self.print_output(out, Duration::from_millis(10));
        }
        for slot in &mut self.slots {
            if let Some(mut child) = slot.child.take() {
                out.note(&format!(
                    "`{}` did not stop within {:.1} s of SIGTERM: SIGKILL",
                    slot.name,
                    grace.as_secs_f64()
                ));
                signal_group(child.id(), Signal::KILL);
                slot.last_exit = child.wait().ok();
                slot.state = StageState::Stopped;
            }
        }
    }

    /// Prints the children's output lines that arrive within `wait` (at least the ones
    /// already there).
    fn print_output(&mut self, out: &Output, wait: Duration) {
        let mut batch = Vec::new();
        match self.rx.recv_timeout(wait) {
            Ok(event) => self.pending.push_back(event),
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => {}
        }
        while let Ok(event) = self.rx.try_recv() {
            self.pending.push_back(event);
        }
        while let Some(event) = self.pending.pop_front() {
            match event {
                Event::Line { slot, stderr, text } => {
                    batch.push((stderr, format!("[{}] {text}", self.slots[slot].name)));
                }
                Event::Closed => self.open_streams = self.open_streams.saturating_sub(1),
            }
        }
        out.lines(&batch);
    }

    /// Prints the remaining output, until every stream is closed or `limit` has passed (a
    /// stream stays open while something the child started still holds it).
    fn drain_output(&mut self, out: &Output, limit: Duration) {
        let deadline = Instant::now() + limit;
        while self.open_streams > 0 && Instant::now() < deadline {
            self.print_output(out, Duration::from_millis(20));
        }
        self.print_output(out, Duration::ZERO);
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for slot in &mut self.slots {
            if let Some(mut child) = slot.child.take() {
                signal_group(child.id(), Signal::KILL);
                let _ = child.kill();
                let _ = child.wait();
            }
        }
    }
}

/// Sends `signal` to the process group led by `pid` (a child started with its own group);
/// a group that no longer exists is fine.
fn signal_group(pid: u32, signal: Signal) {
    if let Some(pid) = i32::try_from(pid).ok().and_then(Pid::from_raw) {
        let _ = kill_process_group(pid, signal);
    }
}

/// Starts a thread sending `stream`'s lines; returns whether it started.
fn spawn_reader<R: Read + Send + 'static>(stream: R, slot: usize, stderr: bool, tx: Sender<Event>) -> bool {
    std::thread::Builder::new()
        .name(format!("sarex-output-{slot}"))
        .spawn(move || {
            let mut reader = BufReader::new(stream);
            let mut buffer = Vec::new();
            loop {
                buffer.clear();
                match reader.read_until(b'\n', &mut buffer) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {
                        while buffer.last().is_some_and(|&b| b == b'\n' || b == b'\r') {
                            buffer.pop();
                        }
                        let text = String::from_utf8_lossy(&buffer).into_owned();
                        if tx.send(Event::Line { slot, stderr, text }).is_err() {
                            break;
                        }
                    }
                }
            }
            let _ = tx.send(Event::Closed);
        })
        .is_ok()
}

/// Where the launcher's messages, the children's lines and the status go.
struct Output {
    mode: StatusMode,
    multi: Option<(MultiProgress, Vec<ProgressBar>)>,
    progress: Option<(Progress, Option<ProgressBar>)>,
}

impl Output {
    fn new(mode: StatusMode, pipeline: &Pipeline, progress: Option<&Progress>) -> Self {
        let multi = (mode == StatusMode::Live).then(|| {
            let multi = MultiProgress::with_draw_target(ProgressDrawTarget::stderr_with_hz(4));
            let style =
                ProgressStyle::with_template("{msg}").unwrap_or_else(|_| ProgressStyle::default_bar());
            let bars = pipeline
                .stages
                .iter()
                .map(|stage| {
                    let bar = multi.add(ProgressBar::new(0));
                    bar.set_style(style.clone());
                    bar.set_message(format!("[{}] starting", stage.name));
                    bar
                })
                .collect();
            (multi, bars)
        });
        let progress = progress.map(|p| {
            let bar = multi.as_ref().map(|(multi, _)| {
                let bar = multi.add(ProgressBar::new(p.total));
                let template = format!(
                    "{} [{{bar:40}}] {{pos}}/{{len}} ({{percent}}%, eta {{eta}})",
                    p.label
                );
                if let Ok(style) = ProgressStyle::with_template(&template) {
                    bar.set_style(style.progress_chars("=> "));
                }
                bar
            });
            (p.clone(), bar)
        });
        Output {
            mode,
            multi,
            progress,
        }
    }

    /// Updates the progress bar (or line) from the stage's published count.
    fn progress(&self, published: Option<u64>) -> Option<String> {
        let (p, bar) = self.progress.as_ref()?;
        let done = published.unwrap_or(0).min(p.total);
        if let Some(bar) = bar {
            bar.set_position(done);
            return None;
        }
        let percent = (done * 100).checked_div(p.total).unwrap_or(100);
        Some(format!("{} {done}/{} ({percent}%)", p.label, p.total))
    }

    /// A message of the launcher's own, on stderr.
    fn note(&self, message: &str) {
        let line = format!("[sarex] {message}");
        match &self.multi {
            Some((multi, _)) => multi.suspend(|| eprintln!("{line}")),
            None => eprintln!("{line}"),
        }
    }

    /// Children's lines, each to the stream it came from.
    fn lines(&self, lines: &[(bool, String)]) {
        if lines.is_empty() {
            return;
        }
        let print = || {
            let mut stdout = std::io::stdout().lock();
            let mut stderr = std::io::stderr().lock();
            for (is_err, line) in lines {
                let _ = if *is_err {
                    writeln!(stderr, "{line}")
                } else {
                    writeln!(stdout, "{line}")
                };
            }
            let _ = stdout.flush();
        };
        match &self.multi {
            Some((multi, _)) => multi.suspend(print),
            None => print(),
        }
    }

    /// Shows the status lines; returns when to show them next.
    fn status(&self, lines: &[String]) -> Duration {
        match (&self.multi, self.mode) {
            (Some((_, bars)), _) => {
                for (bar, line) in bars.iter().zip(lines) {
                    bar.set_message(line.clone());
                }
                LIVE_STATUS_PERIOD
            }
            (None, StatusMode::Headless) => {
                let mut stdout = std::io::stdout().lock();
                for line in lines {
                    let _ = writeln!(stdout, "[sarex] status {line}");
                }
                HEADLESS_STATUS_PERIOD
            }
            _ => HEADLESS_STATUS_PERIOD,
        }
    }

    /// Removes the status area.
    fn finish(&self) {
        if let Some((multi, bars)) = &self.multi {
            for bar in bars
                .iter()
                .chain(self.progress.iter().filter_map(|(_, b)| b.as_ref()))
            {
                bar.finish_and_clear();
            }
            let _ = multi.clear();
        }
    }
}

/// The path of a stage's summary file in a run directory.
pub fn summary_path(run_dir: &Path, stage: &str) -> PathBuf {
    run_dir.join(format!("{stage}.summary.json"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slot(index: usize, program: &str, args: &[&str]) -> Slot {
        Slot::new(
            index,
            format!("s{index}"),
            program.into(),
            args.iter().map(OsString::from).collect(),
            RestartPolicy::default(),
        )
    }

    fn children(slots: Vec<Slot>) -> Children {
        let (tx, rx) = mpsc::channel();
        Children {
            slots,
            tx,
            rx,
            open_streams: 0,
            pending: VecDeque::new(),
        }
    }

    #[test]
    fn dropping_the_children_kills_and_reaps_them() {
        let mut children = children(vec![slot(0, "sleep", &["30"]), slot(1, "sleep", &["30"])]);
        children.start(0).unwrap();
        children.start(1).unwrap();
        let pids: Vec<u32> = children.slots.iter().flat_map(|s| s.pids.clone()).collect();
        assert_eq!(pids.len(), 2);
        assert!(pids.iter().all(|&pid| ipc::process_exists(pid)));
        drop(children); // what happens when the launcher errors or panics
        for pid in pids {
            assert!(!ipc::process_exists(pid), "{pid} is still there");
        }
    }

    #[test]
    fn a_program_that_does_not_exist_is_a_start_error() {
        let mut children = children(vec![slot(0, "/nonexistent/stage", &[])]);
        assert!(children.start(0).is_err());
        assert_eq!(children.slots[0].state, StageState::Failed);
        assert!(
            children.slots[0]
                .error
                .as_deref()
                .unwrap()
                .starts_with("/nonexistent/stage: ")
        );
    }

    #[test]
    fn exits_are_described_by_code_or_signal() {
        assert_eq!(describe_exit(&ExitStatus::from_raw(3 << 8)), "exit status 3");
        assert_eq!(
            describe_exit(&ExitStatus::from_raw(9)),
            "killed by signal 9 (SIGKILL)"
        );
        assert_eq!(
            describe_exit(&ExitStatus::from_raw(15)),
            "killed by signal 15 (SIGTERM)"
        );
    }

    #[test]
    fn the_status_line_shows_the_stats_or_dashes() {
        let mut s = slot(0, "x", &[]);
        s.name = "policy".into();
        s.state = StageState::Running;
        s.restarts = 2;
        let stats = StageStats {
            rate_hz: 9.96,
            latency_p50_ns: 3_250_000,
            latency_p99_ns: 12_000_000,
            dropped: 4,
            ..StageStats::default()
        };
        assert_eq!(
            status_line(&s, Some(&stats)),
            "[policy] running       10.0 Hz  latency p50     3.2 ms  p99    12.0 ms  drops     4  restarts 2"
        );
        assert_eq!(
            status_line(&s, None),
            "[policy] running          - Hz  latency p50       - ms  p99       - ms  drops     -  restarts 2"
        );
    }

    #[test]
    fn outcomes_that_count_as_success() {
        assert!(Outcome::EpisodeEnd.is_success());
        assert!(Outcome::StepBudget.is_success());
        assert!(!Outcome::WallTime.is_success());
        assert!(!Outcome::Interrupted.is_success());
        assert!(!Outcome::StageFailed { stage: "a".into() }.is_success());
        assert_eq!(
            Outcome::StageFailed { stage: "a".into() }.to_string(),
            "stage `a` failed"
        );
    }
}
