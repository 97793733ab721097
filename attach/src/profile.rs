//! The live profiler: taps on a run's data topics feeding a [`Profiler`] on their own thread
//! ([`LiveProfile`], [`ProfileHook`]), and the profiler's configuration for a run.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sarex_pipeline::{RunHooks, RunManifest, RunReport};
use sarex_profile::{Profiler, ProfilerConfig, Report};
use sarex_record::tap::Taps;
use sarex_sensor_bridge::bridge::{Clock, Params as SensorParams};
use sarex_stage_runtime::process::StageLaunch;

use crate::AttachError;

/// The policy's action: the payload type whose topic gives the end-to-end row.
pub const ACTION_TYPE: &str = sarex_ipc_types::type_names::ACTION_COMMAND;
/// The sensor-bridge kind, whose realtime clock gives the default deadline.
const SENSOR_KIND: &str = sarex_sensor_bridge::kind::NAME;
/// How often a live profile reads the stages' stats topics, at most.
pub(crate) const STATS_READ: Duration = Duration::from_millis(100);

/// The frame period (ns) of the first sensor-bridge stage with the realtime clock, with its
/// rate in Hz; `None` for a lockstep sensor (frames wait for actions: no period to meet).
/// `stages` are (kind, params) pairs.
pub fn realtime_period<'a>(
    mut stages: impl Iterator<Item = (&'a str, &'a toml::Table)>,
) -> Option<(u64, f64)> {
    let (_, sensor) = stages.find(|(kind, _)| *kind == SENSOR_KIND)?;
    // (the stage's own parameter type, so an omitted rate_hz takes the stage's default)
    let params: SensorParams = sensor.clone().try_into().ok()?;
    (params.clock == Clock::Realtime && params.rate_hz > 0.0)
        .then(|| ((1e9 / params.rate_hz).round() as u64, params.rate_hz))
}

/// The deadline: the one asked for, else a realtime sensor's period (said on stderr).
pub fn choose_deadline<'a>(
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
pub fn handed(stages: &[StageLaunch]) -> impl Iterator<Item = (&str, &toml::Table)> {
    stages.iter().map(|s| (s.kind.as_str(), &s.config.params))
}

/// The profiler's configuration for a run described by `manifest`. The default deadline
/// comes from the configuration the run handed its sensor, so that `--set sensor.rate_hz=60`
/// moves it with the rate.
pub fn manifest_config(manifest: &RunManifest, deadline_ns: Option<u64>) -> ProfilerConfig {
    // (a configuration that cannot be read just means no default deadline)
    let stages = sarex_pipeline::resolve::read_stage_configs(&manifest.run_dir, &manifest.stages);
    ProfilerConfig {
        stage_names: manifest.stages.clone(),
        linked_hops: sarex_pipeline::launch::named_linked_hops(manifest.linked_hops.iter().copied()),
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
    ) -> Result<LiveProfile, AttachError> {
        let topics = crate::record::manifest_topics(run);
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
                        .then(|| stats_monitor(&prefix, &stages, "profiler"))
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
                .map_err(|e| AttachError::Profiler(format!("cannot start its thread: {e}")))?
        };
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(AttachError::Profiler(e)),
            Err(_) => {
                return Err(AttachError::Profiler(
                    "its thread ended before subscribing".into(),
                ));
            }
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

    /// A copy of the profiler as it is now (without the stages' drops), and the stages'
    /// drops so far: for figures over a window of a run still going.
    pub fn snapshot(&self) -> (Profiler, StageDrops) {
        let profiler = lock(&self.profiler).clone();
        (profiler, lock(&self.stage_drops).clone())
    }

    /// Stops: takes what is still queued on the topics, then hands over the profiler (without
    /// the stages' drops) and the stages' drops as their last stats gave them.
    pub fn stop(self) -> Result<(Profiler, StageDrops), AttachError> {
        self.stop.store(true, Ordering::SeqCst);
        let tapped = self
            .thread
            .join()
            .map_err(|_| AttachError::Profiler("its thread panicked".into()))?;
        tapped.map_err(AttachError::Profiler)?;
        let profiler = Arc::try_unwrap(self.profiler)
            .map(|m| m.into_inner().unwrap_or_else(PoisonError::into_inner))
            .unwrap_or_else(|shared| lock(&shared).clone());
        let drops = lock(&self.stage_drops).clone();
        Ok((profiler, drops))
    }
}

/// A node of the tool `tool` subscribed to the stages' `stats` topics, or `None` (with a
/// warning) if it cannot be made: the tool then goes without the stages' own figures.
pub(crate) fn stats_monitor(
    prefix: &str,
    stages: &[String],
    tool: &str,
) -> Option<sarex_pipeline::StatsMonitor> {
    let made = sarex_pipeline::launch::iceoryx_config(prefix)
        .map_err(|e| e.to_string())
        .and_then(|config| {
            let node = format!("{tool}{}-stats", std::process::id());
            sarex_pipeline::StatsMonitor::new(&config, &node, stages)
        });
    match made {
        Ok((monitor, warnings)) => {
            for w in warnings {
                eprintln!("{tool}: {w}");
            }
            Some(monitor)
        }
        Err(e) => {
            eprintln!("{tool}: the stages' own stats are left out: {e}");
            None
        }
    }
}

fn lock<T>(shared: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // (a panic while observing leaves a usable profiler: observe never leaves it half-updated
    // in a way that matters for a report; the drop counts are replaced whole)
    shared.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The profiler as launcher hooks, for `sarex run --profile`: subscribes before the first
/// stage starts, stops after the last has exited.
#[derive(Default)]
pub struct ProfileHook {
    live: Option<LiveProfile>,
    /// The profiler, once the run is over (or why profiling failed).
    profiler: Option<Result<Profiler, AttachError>>,
}

impl ProfileHook {
    /// After the run: the profiler, with the stages' own input drops added (see
    /// [`with_stage_drops`]) from the last stats the launcher saw of each stage.
    pub fn into_profiler(self, run: &RunReport) -> Result<Profiler, AttachError> {
        let profiler = match self.profiler {
            Some(profiler) => profiler?,
            None => return Err(AttachError::Profiler("it did not run".into())),
        };
        let drops: StageDrops = run
            .stages
            .iter()
            .filter_map(|stage| Some((stage.name.clone(), stage.last_stats.as_ref()?.dropped)))
            .collect();
        Ok(with_stage_drops(profiler, &drops))
    }
}

impl RunHooks for ProfileHook {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        let config = manifest_config(run, None);
        let live = LiveProfile::start(run, config, false).map_err(|e| e.to_string())?;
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

#[cfg(test)]
mod tests {
    use std::path::Path;

    use sarex_pipeline::{ParamOverride, RunPlace};

    use super::*;

    /// The configurations a run of `pipelines/realtime.toml` (a 30 Hz realtime sensor) hands
    /// its stages, with `sets` over the file's parameters.
    fn run(sets: &[&str]) -> Vec<StageLaunch> {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/realtime.toml");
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
        let lockstep = run(&["sensor.clock=\"lockstep\""]);
        assert_eq!(realtime_period(handed(&lockstep)), None);
    }
}
