//! `sarex profile` (attached to a running pipeline, or over a recording) and the profiler
//! behind `sarex run --profile`: sample headers into a [`Profiler`], the table (or JSON) and
//! plot out.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{IsTerminal, Write};
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use sarex_pipeline::{RunHooks, RunManifest, RunReport, StageOutline};
use sarex_profile::{Profiler, ProfilerConfig, Report};
use sarex_record::codec::{MESSAGE_ENCODING, decode_header};
use sarex_record::read::{Channel, DamageKind, read_attachments_and_metadata, read_messages};
use sarex_record::tap::Taps;
use sarex_sensor_bridge::bridge::{Clock, Params as SensorParams};
use sarex_stage_runtime::process::StageLaunch;

use crate::cli::{ProfileArgs, RunProfileArgs};

/// The policy's action: the payload type whose topic gives the end-to-end row.
const ACTION_TYPE: &str = sarex_ipc_types::type_names::ACTION_COMMAND;
/// Stage statistics: not a data topic (no trace), skipped in recordings.
const STATS_TYPE: &str = sarex_ipc_types::type_names::STAGE_STATS;
/// The sensor-bridge kind, whose realtime clock gives the default deadline.
const SENSOR_KIND: &str = "sensor-bridge";
/// How often a live profile reads the stages' stats topics, at most.
const STATS_READ: Duration = Duration::from_millis(100);
/// How often the live table is redrawn.
const REDRAW: Duration = Duration::from_secs(1);

/// `sarex profile`: a recording's report, or a running pipeline's until Ctrl-C or its end.
pub fn profile(args: &ProfileArgs) -> anyhow::Result<()> {
    let deadline_ns = deadline_arg(args.deadline_ms)?;
    if let Some(plot) = &args.plot {
        check_plot_path(plot)?;
    }
    match &args.file {
        Some(file) => from_file(args, file, deadline_ns),
        None => live(args, deadline_ns),
    }
}

/// `--deadline-ms` in ns: a positive, finite number of ms.
fn deadline_arg(ms: Option<f64>) -> anyhow::Result<Option<u64>> {
    ms.map(|ms| {
        anyhow::ensure!(
            ms.is_finite() && ms > 0.0 && ms * 1e6 < u64::MAX as f64,
            "--deadline-ms must be a positive number of milliseconds"
        );
        Ok((ms * 1e6).round() as u64)
    })
    .transpose()
}

/// Fails early (before a run) on a plot file whose extension the plotter cannot write.
pub(crate) fn check_plot_path(path: &Path) -> anyhow::Result<()> {
    sarex_profile::canvas::check_path(path)?;
    Ok(())
}

/// The frame period (ns) of the first sensor-bridge stage with the realtime clock, with its
/// rate in Hz; `None` for a lockstep sensor (frames wait for actions: no period to meet).
/// `stages` are (kind, params) pairs.
fn realtime_period<'a>(mut stages: impl Iterator<Item = (&'a str, &'a toml::Table)>) -> Option<(u64, f64)> {
    let (_, sensor) = stages.find(|(kind, _)| *kind == SENSOR_KIND)?;
    // (the stage's own parameter type, so an omitted rate_hz takes the stage's default)
    let params: SensorParams = sensor.clone().try_into().ok()?;
    (params.clock == Clock::Realtime && params.rate_hz > 0.0)
        .then(|| ((1e9 / params.rate_hz).round() as u64, params.rate_hz))
}

/// The deadline: the one asked for, else a realtime sensor's period (said on stderr).
fn choose_deadline<'a>(
    asked_ns: Option<u64>,
    stages: impl Iterator<Item = (&'a str, &'a toml::Table)>,
) -> Option<u64> {
    if asked_ns.is_some() {
        return asked_ns;
    }
    let (period_ns, rate_hz) = realtime_period(stages)?;
    eprintln!(
        "deadline: {:.3} ms, the realtime sensor's frame period ({rate_hz} Hz); set another with --deadline-ms",
        period_ns as f64 / 1e6
    );
    Some(period_ns)
}

/// The (kind, params) of each stage as its configuration file has them.
fn handed(stages: &[StageLaunch]) -> impl Iterator<Item = (&str, &toml::Table)> {
    stages.iter().map(|s| (s.kind.as_str(), &s.config.params))
}

/// The profiler's configuration for a run described by `manifest`. The default deadline
/// comes from the configuration the run handed its sensor, so that `--set sensor.rate_hz=60`
/// moves it with the rate.
fn manifest_config(manifest: &RunManifest, deadline_ns: Option<u64>) -> ProfilerConfig {
    // (a configuration that cannot be read just means no default deadline)
    let stages = sarex_pipeline::resolve::read_stage_configs(&manifest.run_dir, &manifest.stages);
    ProfilerConfig {
        stage_names: manifest.stages.clone(),
        end_to_end_topics: manifest
            .topics
            .iter()
            .filter(|t| t.type_name == ACTION_TYPE)
            .map(|t| t.topic.clone())
            .collect(),
        deadline_ns: choose_deadline(deadline_ns, handed(&stages)),
        ..ProfilerConfig::default()
    }
}

/// The table on stdout, or the JSON with `json`; the plot to `plot`.
fn emit(profiler: &Profiler, json: bool, plot: Option<&Path>) -> anyhow::Result<()> {
    let report = profiler.report();
    let text = match json {
        true => format!("{}\n", serde_json::to_string_pretty(&report.to_json())?),
        false => report.to_string(),
    };
    std::io::stdout()
        .lock()
        .write_all(text.as_bytes())
        .context("stdout")?;
    if let Some(path) = plot {
        profiler.plot(path).context("plot")?;
        eprintln!("plot written to {}", path.display());
    }
    Ok(())
}

/// Taps on every data topic of a run, feeding a profiler on their own thread; and the
/// stages' own drop counts, from their `stats` topics.
pub struct LiveProfile {
    stop: Arc<AtomicBool>,
    profiler: Arc<Mutex<Profiler>>,
    stage_drops: Arc<Mutex<StageDrops>>,
    thread: JoinHandle<Result<(), String>>,
}

/// Per stage name, the samples it lost on all its inputs together (sequence gaps of its
/// subscribers), as its latest stats say.
pub type StageDrops = BTreeMap<String, u64>;

/// `profiler` with each stage's input drops added under the pseudo-topic `"<stage> (inputs)"`:
/// the report's topic rows then show, next to the profiler's own gaps per topic, what each
/// stage lost.
pub fn with_stage_drops(mut profiler: Profiler, drops: &StageDrops) -> Profiler {
    for (stage, &dropped) in drops {
        if dropped > 0 {
            profiler.add_dropped(&format!("{stage} (inputs)"), dropped);
        }
    }
    profiler
}

impl LiveProfile {
    /// Subscribes to every topic of `run` (returns once the subscribers exist) and starts
    /// feeding their samples' headers to a profiler made with `config`. With `stage_stats`, it
    /// also reads the stages' `stats` topics for their input drops (a launcher that reads
    /// them itself passes `false`).
    pub fn start(
        run: &RunManifest,
        config: ProfilerConfig,
        stage_stats: bool,
    ) -> anyhow::Result<LiveProfile> {
        let topics = crate::commands::record::manifest_topics(run);
        let stop = Arc::new(AtomicBool::new(false));
        let profiler = Arc::new(Mutex::new(Profiler::new(config)));
        let stage_drops = Arc::new(Mutex::new(StageDrops::new()));
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<(), String>>(1);
        let prefix = run.prefix.clone();
        let stages = if stage_stats {
            run.stages.clone()
        } else {
            Vec::new()
        };
        let thread = {
            let stop = stop.clone();
            let profiler = profiler.clone();
            let stage_drops = stage_drops.clone();
            std::thread::Builder::new()
                .name("profiler-tap".into())
                .spawn(move || {
                    let node_name = format!("profiler{}", std::process::id());
                    let mut taps = match Taps::open(&prefix, &node_name, &topics) {
                        Ok(taps) => {
                            let _ = ready_tx.send(Ok(()));
                            taps
                        }
                        Err(e) => {
                            let _ = ready_tx.send(Err(e.to_string()));
                            return Ok(());
                        }
                    };
                    let names: Vec<String> = taps.topics().iter().map(|t| t.name.clone()).collect();
                    let monitor = (!stages.is_empty())
                        .then(|| stats_monitor(&prefix, &stages))
                        .flatten()
                        .map(std::cell::RefCell::new);
                    // Stats come twice a second: read them at most every 100 ms, not on every
                    // wake-up of the taps.
                    let last_read = std::cell::Cell::new(None::<Instant>);
                    let read_stats = |force: bool| {
                        let due = last_read.get().is_none_or(|t| t.elapsed() >= STATS_READ);
                        if let Some(monitor) = &monitor
                            && (force || due)
                        {
                            last_read.set(Some(Instant::now()));
                            let mut monitor = monitor.borrow_mut();
                            monitor.poll();
                            let mut drops = lock(&stage_drops);
                            for (index, stage) in stages.iter().enumerate() {
                                if let Some((stats, _)) = monitor.latest(index) {
                                    drops.insert(stage.clone(), stats.dropped);
                                }
                            }
                        }
                    };
                    let tapped = taps
                        .run(
                            Duration::from_millis(50),
                            Duration::from_millis(200),
                            &|| {
                                read_stats(false);
                                stop.load(Ordering::SeqCst)
                            },
                            &mut |s| {
                                if let Some(topic) = names.get(s.topic) {
                                    lock(&profiler).observe(topic, s.header);
                                }
                            },
                        )
                        .map_err(|e| e.to_string());
                    // (the stages' final stats, published as they exit)
                    read_stats(true);
                    tapped
                })
                .context("cannot start the profiler's thread")?
        };
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => bail!("profiler: {e}"),
            Err(_) => bail!("profiler: its thread ended before subscribing"),
        }
        Ok(LiveProfile {
            stop,
            profiler,
            stage_drops,
            thread,
        })
    }

    /// What was measured so far, with the stages' input drops so far.
    pub fn report(&self) -> Report {
        let profiler = lock(&self.profiler).clone();
        with_stage_drops(profiler, &lock(&self.stage_drops)).report()
    }

    /// Stops: takes what is still queued on the topics, then hands over the profiler (without
    /// the stages' drops) and the stages' drops as their last stats gave them.
    pub fn stop(self) -> anyhow::Result<(Profiler, StageDrops)> {
        self.stop.store(true, Ordering::SeqCst);
        let tapped = self
            .thread
            .join()
            .map_err(|_| anyhow::anyhow!("the profiler's thread panicked"))?;
        tapped.map_err(|e| anyhow::anyhow!("profiler: {e}"))?;
        let profiler = Arc::try_unwrap(self.profiler)
            .map(|m| m.into_inner().unwrap_or_else(PoisonError::into_inner))
            .unwrap_or_else(|shared| lock(&shared).clone());
        let drops = lock(&self.stage_drops).clone();
        Ok((profiler, drops))
    }
}

/// A node subscribed to the stages' `stats` topics, or `None` (with a warning) if it cannot
/// be made: the profile then lacks only the stages' own drop counts.
fn stats_monitor(prefix: &str, stages: &[String]) -> Option<sarex_pipeline::StatsMonitor> {
    let made = sarex_pipeline::launch::iceoryx_config(prefix)
        .map_err(|e| e.to_string())
        .and_then(|config| {
            let node = format!("profiler{}-stats", std::process::id());
            sarex_pipeline::StatsMonitor::new(&config, &node, stages)
        });
    match made {
        Ok((monitor, warnings)) => {
            for w in warnings {
                eprintln!("profiler: {w}");
            }
            Some(monitor)
        }
        Err(e) => {
            eprintln!("profiler: the stages' drop counts are left out: {e}");
            None
        }
    }
}

fn lock<T>(shared: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // (a panic while observing leaves a usable profiler: observe never leaves it half-updated
    // in a way that matters for a report; the drop counts are replaced whole)
    shared.lock().unwrap_or_else(PoisonError::into_inner)
}

/// `sarex profile` attached to a running pipeline.
fn live(args: &ProfileArgs, deadline_ns: Option<u64>) -> anyhow::Result<()> {
    let manifest = sarex_pipeline::find_running(args.pipeline_run.as_deref()).map_err(anyhow::Error::msg)?;
    // Installs iceoryx2's SIGINT/SIGTERM handler, which records Ctrl-C for the loop below.
    let _ = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
    let live = LiveProfile::start(&manifest, manifest_config(&manifest, deadline_ns), true)?;
    eprintln!(
        "profiling {} topics of `{}` (run {}); Ctrl-C to stop",
        manifest.topics.len(),
        manifest.pipeline,
        manifest.id
    );
    let redraw = std::io::stderr().is_terminal();
    let mut drawn = Instant::now();
    crate::commands::record::until_stopped(&manifest, || {
        if redraw && drawn.elapsed() >= REDRAW {
            // Home, clear to the end of the screen, the table so far.
            eprint!(
                "\x1b[H\x1b[J`{}` (run {}), Ctrl-C to stop\n{}",
                manifest.pipeline,
                manifest.id,
                live.report()
            );
            drawn = Instant::now();
        }
    });
    let (profiler, stage_drops) = live.stop()?;
    emit(
        &with_stage_drops(profiler, &stage_drops),
        args.json,
        args.plot.as_deref(),
    )
}

/// The stage names of a recording, by index: from its `pipeline.toml` attachment, else the
/// pipeline file its `sarex.run` record names (if it is still there); empty if neither.
fn recording_stages(bytes: &[u8]) -> Vec<StageOutline> {
    let extras = read_attachments_and_metadata(bytes);
    let attached = extras
        .attachments
        .iter()
        .find(|a| a.name == "pipeline.toml")
        .and_then(|a| std::str::from_utf8(a.data).ok())
        .map(str::to_owned);
    let named = || {
        let run = extras.metadata.iter().find(|m| m.name == "sarex.run")?;
        std::fs::read_to_string(run.entries.get("pipeline_path")?).ok()
    };
    attached
        .or_else(named)
        .and_then(|text| sarex_pipeline::outline(&text).ok())
        .unwrap_or_default()
}

/// Whether messages of `channel` are sarex samples with a trace (bincode, a `sarex/...`
/// schema, not stage statistics).
fn profiled(channel: &Channel) -> bool {
    channel.message_encoding == MESSAGE_ENCODING
        && channel
            .schema
            .as_ref()
            .is_some_and(|s| s.name.starts_with("sarex/") && s.name != STATS_TYPE)
}

/// What the first pass over a recording learns: the action topics, and each topic's stage
/// index (the stage of its samples' last hop).
#[derive(Default)]
struct Survey {
    action_topics: BTreeSet<String>,
    stage_of_topic: BTreeMap<u32, String>,
}

fn survey(bytes: &[u8]) -> Survey {
    let mut survey = Survey::default();
    read_messages(bytes, |m| {
        if profiled(m.channel) {
            if m.channel.schema.as_ref().is_some_and(|s| s.name == ACTION_TYPE) {
                survey.action_topics.insert(m.channel.topic.clone());
            }
            if let Ok(header) = decode_header(m.data)
                && let Some(last) = header.trace().last()
                && let Some((stage, _)) = m.channel.topic.split_once('.')
            {
                survey
                    .stage_of_topic
                    .entry(last.stage)
                    .or_insert_with(|| stage.to_owned());
            }
        }
        ControlFlow::Continue(())
    });
    survey
}

/// `sarex profile FILE.mcap`: two passes over the file (the first finds the action topics,
/// so the second can feed a profiler configured with them).
fn from_file(args: &ProfileArgs, path: &Path, deadline_ns: Option<u64>) -> anyhow::Result<()> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let stages = recording_stages(&bytes);
    let survey = survey(&bytes);
    let mut stage_names: Vec<String> = stages.iter().map(|s| s.name.clone()).collect();
    if stage_names.is_empty() {
        // No pipeline file: a topic `stage.output` names the stage of its samples' last hop.
        let count = survey
            .stage_of_topic
            .keys()
            .next_back()
            .map_or(0, |&i| i as usize + 1);
        stage_names = (0..count as u32)
            .map(|i| {
                survey
                    .stage_of_topic
                    .get(&i)
                    .cloned()
                    .unwrap_or_else(|| format!("stage {i}"))
            })
            .collect();
    }
    let mut profiler = Profiler::new(ProfilerConfig {
        stage_names,
        end_to_end_topics: survey.action_topics.into_iter().collect(),
        deadline_ns: choose_deadline(
            deadline_ns,
            stages
                .iter()
                .filter_map(|s| Some((s.kind.as_deref()?, &s.params))),
        ),
        // A file is read in log-time order, but nothing needs bounding here: remember every
        // hop, so that no amount of reordering in the file makes one stale.
        dedup_window_ns: None,
    });
    let mut skipped: BTreeSet<String> = BTreeSet::new();
    let mut undecodable: BTreeMap<String, u64> = BTreeMap::new();
    let outcome = read_messages(&bytes, |m| {
        if !profiled(m.channel) {
            skipped.insert(m.channel.topic.clone());
        } else {
            match decode_header(m.data) {
                Ok(header) => profiler.observe(&m.channel.topic, &header),
                Err(_) => *undecodable.entry(m.channel.topic.clone()).or_default() += 1,
            }
        }
        ControlFlow::Continue(())
    });
    if let Some(damage) = &outcome.damage
        && damage.kind == DamageKind::NotMcap
    {
        bail!("{}: {}", path.display(), damage.message);
    }
    emit(&profiler, args.json, args.plot.as_deref())?;
    if !skipped.is_empty() {
        let list: Vec<&str> = skipped.iter().map(String::as_str).collect();
        eprintln!(
            "not profiled (not sarex samples with a trace): {}",
            list.join(", ")
        );
    }
    for (topic, n) in &undecodable {
        eprintln!("warning: {n} messages on `{topic}` have no readable sample header (not profiled)");
    }
    for note in &outcome.skipped {
        eprintln!("note: {note}");
    }
    if let Some(damage) = &outcome.damage {
        bail!(
            "{}: damaged at byte {}: {}; the profile covers what was readable before it",
            path.display(),
            damage.offset,
            damage.message
        );
    }
    if let Some(first) = outcome.bad_records.first() {
        let n = outcome.bad_records.len();
        bail!(
            "{}: {n} unreadable record{} (the profile covers the rest), the first at byte {}: {}",
            path.display(),
            if n == 1 { "" } else { "s" },
            first.offset,
            first.message
        );
    }
    Ok(())
}

/// The profiler as launcher hooks, for `sarex run --profile`: subscribes before the first
/// stage starts, stops after the last has exited.
pub struct ProfileHook<'a> {
    args: &'a RunProfileArgs,
    live: Option<LiveProfile>,
    /// The profiler, once the run is over (or why profiling failed).
    profiler: Option<anyhow::Result<Profiler>>,
}

impl<'a> ProfileHook<'a> {
    /// A hook profiling as `args` say; fails on a plot file it cannot write.
    pub fn new(args: &'a RunProfileArgs) -> anyhow::Result<Self> {
        if let Some(plot) = &args.profile_plot {
            check_plot_path(plot)?;
        }
        Ok(ProfileHook {
            args,
            live: None,
            profiler: None,
        })
    }

    /// After the run: the report, with the stages' own input drops added (see
    /// [`with_stage_drops`]) from the last stats the launcher saw of each stage. Prints and
    /// writes nothing (see [`ProfileHook::finish`]).
    pub fn into_profiler(self, run: &RunReport) -> anyhow::Result<Profiler> {
        let profiler = match self.profiler {
            Some(profiler) => profiler?,
            None => bail!("the profiler did not run"),
        };
        let drops: StageDrops = run
            .stages
            .iter()
            .filter_map(|stage| Some((stage.name.clone(), stage.last_stats.as_ref()?.dropped)))
            .collect();
        Ok(with_stage_drops(profiler, &drops))
    }

    /// After the run: [`ProfileHook::into_profiler`], then prints the table and writes
    /// `--profile-json` and `--profile-plot`; returns the report.
    pub fn finish(self, run: &RunReport) -> anyhow::Result<Report> {
        let args = self.args;
        let profiler = self.into_profiler(run)?;
        let report = profiler.report();
        print!("{report}");
        if let Some(path) = &args.profile_json {
            crate::files::write_json(path, &report.to_json())?;
        }
        if let Some(path) = &args.profile_plot {
            profiler.plot(path).context("plot")?;
        }
        Ok(report)
    }
}

impl RunHooks for ProfileHook<'_> {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        let config = manifest_config(run, None);
        let live = LiveProfile::start(run, config, false).map_err(|e| format!("{e:#}"))?;
        self.live = Some(live);
        Ok(())
    }

    fn after_stages(&mut self) {
        if let Some(live) = self.live.take() {
            // (started without stage stats: the launcher's give the drops, see into_profiler)
            self.profiler = Some(live.stop().map(|(profiler, _)| profiler));
        }
    }
}

/// Hooks run in order (before the stages) and in reverse (after them): `sarex run --record
/// --profile` runs both. If one refuses to start, those already started are stopped again.
pub struct Hooks<'h>(pub Vec<&'h mut dyn RunHooks>);

impl RunHooks for Hooks<'_> {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        for i in 0..self.0.len() {
            if let Err(e) = self.0[i].before_stages(run) {
                for started in self.0[..i].iter_mut().rev() {
                    started.after_stages();
                }
                return Err(e);
            }
        }
        Ok(())
    }

    fn after_stages(&mut self) {
        for hook in self.0.iter_mut().rev() {
            hook.after_stages();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use sarex_pipeline::{ParamOverride, RunPlace};

    /// The configurations a run of `pipelines/realtime.toml` (a 30 Hz realtime sensor) hands
    /// its stages, with `sets` over the file's parameters.
    fn run(sets: &[&str]) -> Vec<StageLaunch> {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/realtime.toml");
        let pipeline = sarex_pipeline::load(file).expect("the bundled pipeline");
        let sets: Vec<ParamOverride> = sets
            .iter()
            .map(|s| ParamOverride::parse(s).expect("an override"))
            .collect();
        let pipeline = pipeline.with_overrides(&sets).expect("accepted overrides");
        let dir = tempfile::tempdir().expect("a directory");
        let place = RunPlace {
            prefix: "sxp_".into(),
            run_dir: dir.path().to_path_buf(),
            seed: 0,
            max_steps: 1,
        };
        sarex_pipeline::resolve::write_stage_configs(&pipeline, &place).expect("written");
        let names: Vec<String> = pipeline.stages.iter().map(|s| s.name.clone()).collect();
        sarex_pipeline::resolve::read_stage_configs(dir.path(), &names)
    }

    #[test]
    fn a_rate_override_moves_the_realtime_deadline() {
        assert_eq!(
            realtime_period(handed(&run(&[]))).map(|(ns, _)| ns),
            Some(33_333_333)
        );
        assert_eq!(
            realtime_period(handed(&run(&["sensor.rate_hz=120.0"]))),
            Some((8_333_333, 120.0))
        );
        // (`--set sensor.rate_hz=60`: a TOML integer)
        let stages = run(&["sensor.rate_hz=60"]);
        assert_eq!(
            realtime_period(handed(&stages)).map(|(ns, _)| ns),
            Some(16_666_667)
        );
    }

    #[test]
    fn an_override_of_another_parameter_leaves_the_deadline() {
        let stages = run(&["policy.method=\"random\"", "sensor.slip=0.2"]);
        assert_eq!(
            realtime_period(handed(&stages)).map(|(ns, _)| ns),
            Some(33_333_333)
        );
    }
}
