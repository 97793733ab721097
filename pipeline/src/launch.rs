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

mod children;
mod ipc;
mod link;
mod manifest;
mod options;
mod report;
mod stats;
mod status;
mod watchdog;

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

pub use ipc::{
    PREFIX_HEAD, SHM_DIR, StaleCleanup, clean_stale_resources, iceoryx_config, parse_prefix,
    prefixed_entries, remove_prefixed_entries, unique_prefix,
};
pub use link::{BridgedTopic, HostLink, LinkEvent, LinkReport, Outage, PeerClock};
pub use manifest::{
    LINK_NAME, ManifestTopic, RECORDED_HOST, RECORDED_LINKED_HOPS, RunManifest, find_running,
    named_linked_hops, parse_linked_hops, running_pipelines, runs_dir,
};
pub use options::{LaunchError, LaunchOptions, Progress, STALL_AFTER, StatusMode, WAIT_FOR_HOSTS};
pub use report::{Outcome, RunReport, StageReport, StageState, describe_exit, summary_path};
pub use stats::StatsMonitor;
pub use watchdog::MIN_STALL_AFTER;

use children::{Children, Slot};
use status::{StatusView, status_line};
use watchdog::{Watchdog, WatchedStage};

use crate::model::Pipeline;
use crate::resolve::{RunPlace, write_stage_configs};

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
/// Removes the run's registry entry when the run ends, however it ends.
struct Registered<'a>(&'a RunManifest);
impl Drop for Registered<'_> {
    fn drop(&mut self) {
        self.0.withdraw();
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
    launch_linked(pipeline, options, hooks, None)
}

/// [`launch_with`] on one host of a pipeline placed on several ([`LaunchOptions::host`]):
/// only that host's stages run here, and `link` carries what crosses hosts. A pipeline placed
/// on hosts needs both the host and a link; one that is not needs neither.
pub fn launch_linked(
    pipeline: &Pipeline,
    options: &LaunchOptions,
    hooks: &mut dyn RunHooks,
    mut link: Option<&mut dyn HostLink>,
) -> Result<RunReport, LaunchError> {
    let started = Instant::now();
    let host = this_host(pipeline, options, link.is_some())?;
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
    let (run_dir, kept) = run_directory(pipeline, options, &prefix)?;
    let _temp_dir = (!kept).then(|| TempDir(run_dir.clone()));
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

    let out = StatusView::new(options.status, pipeline, options.progress.as_ref());
    let stale = clean_stale_resources();
    // (and the registry entries of dead launchers: listing the runs drops them)
    let _ = running_pipelines();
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

    let mut monitor = stats_monitor(pipeline, &config, &out);

    let manifest = RunManifest::for_host(pipeline, &prefix, &run_dir, seed, host.as_deref());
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
    if let Some(link) = link.as_mut()
        && let Err(e) = link.open(&manifest, pipeline, options.wait_for_hosts, &|| {
            interrupted(options)
        })
    {
        link.close();
        hooks.after_stages();
        drop(monitor);
        remove_prefixed_entries(&prefix);
        return Err(LaunchError::Host(e));
    }
    // (iceoryx2 makes one management segment of the prefix world-writable: not ours)
    sarex_stage_runtime::restrict_shm(&prefix);
    let mut children = Children::new(pipeline, options, &configs);
    let local: Vec<bool> = pipeline
        .stages
        .iter()
        .map(|s| pipeline.runs_on(s, host.as_deref()))
        .collect();
    for (slot, _) in children
        .slots
        .iter_mut()
        .zip(&local)
        .filter(|(_, local)| !**local)
    {
        slot.state = StageState::Remote;
    }
    // (a limit too far away to represent is no limit)
    let deadline = started
        .checked_add(wall_time)
        .unwrap_or_else(|| started + Duration::from_secs(100 * 365 * 24 * 3600));
    let mut watchdog = options.stall_after.map(|after| {
        // (a replay paused on purpose, `start_paused`, holds every stage: no stall)
        let pause = pipeline
            .source()
            .map(|s| sarex_sensor_bridge::replay::pause_file(&run_dir, &s.name));
        Watchdog::new(
            after,
            pipeline.stages.iter().map(WatchedStage::of).collect(),
            pause,
        )
    });
    let ending = supervise(
        &mut children,
        &mut monitor,
        &mut watchdog,
        &mut link,
        Run {
            pipeline,
            options,
            local: &local,
            out: &out,
            deadline,
        },
    );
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
    for stage in &mut stages {
        read_summary(stage, &run_dir);
    }
    let outcome = outcome_of(ending, &stages, max_steps);
    let link = link.map(|link| {
        if !matches!(outcome, Outcome::HostEnded { .. }) {
            link.end_run(&outcome.to_string(), outcome.is_success());
        }
        link.close()
    });
    remove_prefixed_entries(&prefix);
    let leftovers = prefixed_entries(&prefix);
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
        stalls: watchdog.map(|w| w.stalls).unwrap_or_default(),
        host,
        link,
    })
}

/// The host this run is, checked against the pipeline's placement: none for a pipeline that
/// places no stage, one of its hosts (and a link to the others) for one that does.
fn this_host(
    pipeline: &Pipeline,
    options: &LaunchOptions,
    linked: bool,
) -> Result<Option<String>, LaunchError> {
    let names: Vec<String> = pipeline.hosts.iter().map(|h| format!("`{}`", h.name)).collect();
    match &options.host {
        None if names.is_empty() => Ok(None),
        None => Err(LaunchError::Host(format!(
            "pipeline `{}` places its stages on hosts {}: run each host's part with --host NAME",
            pipeline.name,
            names.join(", ")
        ))),
        Some(host) if names.is_empty() => Err(LaunchError::Host(format!(
            "--host {host}: pipeline `{}` places no stage on hosts (the file has no [hosts] table)",
            pipeline.name
        ))),
        Some(host) if pipeline.host(host).is_none() => Err(LaunchError::Host(format!(
            "--host {host}: pipeline `{}` has no host `{host}`; its hosts are {}",
            pipeline.name,
            names.join(", ")
        ))),
        Some(_) if !linked => Err(LaunchError::Host(
            "this sarex is built without the link between hosts (the cargo feature `zenoh`)".into(),
        )),
        Some(host) => Ok(Some(host.clone())),
    }
}

/// The run directory, created (a temporary one, emptied first, unless the options name one to
/// keep), canonical, without an earlier run's summaries; and whether it is kept.
fn run_directory(
    pipeline: &Pipeline,
    options: &LaunchOptions,
    prefix: &str,
) -> Result<(PathBuf, bool), LaunchError> {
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
    // A kept run directory may hold an earlier run's summaries and restart states: they are
    // not this run's.
    for stage in &pipeline.stages {
        let _ = std::fs::remove_file(summary_path(&run_dir, &stage.name));
        let _ = std::fs::remove_file(sarex_stage_runtime::resume_path(&run_dir, &stage.name));
    }
    Ok((run_dir, kept))
}

/// The launcher's subscriber to every stage's stats, or `None` (said) if it cannot be made.
fn stats_monitor(
    pipeline: &Pipeline,
    config: &iceoryx2::config::Config,
    out: &StatusView,
) -> Option<StatsMonitor> {
    let names: Vec<String> = pipeline.stages.iter().map(|s| s.name.clone()).collect();
    match StatsMonitor::new(config, "sarex-run", &names) {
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
    }
}

/// Reads the stage's `<run-dir>/<stage>.summary.json` into its report (none written: none).
fn read_summary(stage: &mut StageReport, run_dir: &std::path::Path) {
    let path = summary_path(run_dir, &stage.name);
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

/// How the run ended, from what ended the supervision: a source that stopped after its whole
/// step budget (its summary's `steps`) used it up.
fn outcome_of(ending: Ending, stages: &[StageReport], max_steps: u64) -> Outcome {
    match ending {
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
        Ending::Host {
            host,
            outcome,
            success,
        } => Outcome::HostEnded {
            host,
            outcome,
            success,
        },
    }
}

/// What stage `index` exiting with `status` means: the source's clean exit ends the episode;
/// otherwise its restart policy restarts it (after its backoff), lets it rest, or fails the
/// run. `None`: the run goes on.
fn on_exit(
    slot: &mut Slot,
    index: usize,
    status: std::process::ExitStatus,
    source: Option<usize>,
    now: Instant,
    out: &StatusView,
) -> Option<Ending> {
    let success = status.success();
    let what = describe_exit(&status);
    if Some(index) == source && success {
        slot.state = StageState::Exited;
        out.note(&format!(
            "source `{}` exited with status 0: episode over",
            slot.name
        ));
        return Some(Ending::Source(index));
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
            slot.exited_at = Some(now);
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
            return Some(Ending::Failed(index));
        }
    } else if success {
        slot.state = StageState::Exited;
        out.note(&format!("`{}` exited with status 0", slot.name));
    } else {
        slot.state = StageState::Failed;
        out.note(&format!("`{}` {what}; its restart policy is `never`", slot.name));
        return Some(Ending::Failed(index));
    }
    None
}

/// Why the supervision loop ended.
enum Ending {
    Source(usize),
    AllExited,
    WallTime,
    Interrupted,
    Failed(usize),
    Host {
        host: String,
        outcome: String,
        success: bool,
    },
}

/// What the supervision loop reads and does not change.
struct Run<'a> {
    pipeline: &'a Pipeline,
    options: &'a LaunchOptions,
    /// Per stage, whether it runs on this host.
    local: &'a [bool],
    out: &'a StatusView,
    deadline: Instant,
}

/// Whether the user stopped the run: [`LaunchOptions::interrupt`] set, or SIGINT/SIGTERM
/// taken (with [`LaunchOptions::handle_signals`]).
fn interrupted(options: &LaunchOptions) -> bool {
    options
        .interrupt
        .as_ref()
        .is_some_and(|flag| flag.load(Ordering::SeqCst))
        || (options.handle_signals && iceoryx2_bb_posix::signal::SignalHandler::termination_requested())
}

fn supervise(
    children: &mut Children,
    monitor: &mut Option<StatsMonitor>,
    watchdog: &mut Option<Watchdog>,
    link: &mut Option<&mut dyn HostLink>,
    run: Run<'_>,
) -> Ending {
    let Run {
        pipeline,
        options,
        local,
        out,
        deadline,
    } = run;
    // (a source on another host ends this run through the link)
    let any_source = pipeline.source().map(|s| s.index);
    let source = any_source.filter(|&i| local[i]);
    let started = Instant::now();
    for slot in children.slots.iter_mut().filter(|s| !local[s.index]) {
        // (a remote stage counts as reported once its stats arrive over the link)
        slot.started_at = Some(started);
    }
    // The source starts last, once every other stage has reported running (its ports exist).
    // Started first, its first frame would reach subscribers that join later only as history,
    // on its next connection refresh, so which stage saw which frame first would be timing.
    for index in (0..children.slots.len()).filter(|&i| Some(i) != source && local[i]) {
        if let Err(e) = children.start(index) {
            out.note(&format!("cannot start `{}`: {e}", children.slots[index].name));
            return Ending::Failed(index);
        }
    }
    let mut source_waits = source.map(|index| (index, Instant::now() + options.source_wait));
    if source.is_none()
        && let Some(watchdog) = watchdog.as_mut()
    {
        watchdog.arm(Instant::now());
    }
    let mut next_status = Instant::now();
    loop {
        children.print_output(out, TICK);
        let now = Instant::now();
        if interrupted(options) {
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
            if let Some(ending) = on_exit(&mut children.slots[index], index, status, source, now, out) {
                return ending;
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
        for event in link.as_mut().map(|l| l.poll()).unwrap_or_default() {
            match event {
                LinkEvent::Note(note) => out.note(&note),
                LinkEvent::Ended {
                    host,
                    outcome,
                    success,
                } => {
                    out.note(&format!(
                        "host `{host}` ended its run ({outcome}): stopping the stages"
                    ));
                    return Ending::Host {
                        host,
                        outcome,
                        success,
                    };
                }
            }
        }
        if any_source.is_none()
            && children
                .slots
                .iter()
                .all(|s| s.state == StageState::Exited || s.state == StageState::Remote)
        {
            out.note("every stage exited cleanly");
            return Ending::AllExited;
        }
        if let Some(monitor) = monitor.as_mut() {
            monitor.poll();
            if let Some(watchdog) = watchdog.as_mut() {
                for index in 0..children.slots.len() {
                    if let Some((stats, received)) = monitor.latest(index) {
                        watchdog.observe(index, stats, *received, now);
                    }
                }
                if let Some(stall) = watchdog.check(now) {
                    out.note(&stall);
                }
            }
        }
        for (index, slot) in children.slots.iter_mut().enumerate() {
            let Some(since) = slot.started_at else { continue };
            // (also once it counts as running by the time alive alone)
            slot.reported |= monitor
                .as_ref()
                .and_then(|m| m.latest(index))
                .is_some_and(|(stats, at)| *at >= since && stats.state >= 1);
            // (a restarted process that reported: not the dead one, in the loop that saw it go)
            if slot.reported
                && let Some(exited) = slot.exited_at
                && since > exited
            {
                slot.exited_at = None;
                let down = now.duration_since(exited);
                slot.recoveries.push(down);
                out.note(&format!(
                    "`{}` running again {:.2} s after its exit",
                    slot.name,
                    down.as_secs_f64()
                ));
            }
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
                if let Some(watchdog) = watchdog.as_mut() {
                    watchdog.arm(now);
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
            lines.extend(link.as_ref().map(|l| l.status_lines()).unwrap_or_default());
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

/// Removes the temporary run directory when dropped.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
