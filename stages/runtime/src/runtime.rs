//! The node, the event loop, the stats topic and the summary file.

use std::time::{Duration, Instant};

use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use sarex_ipc_types::{CapacityError, SampleHeader, StageStats, loan_default};

use crate::config::{ConfigError, StageConfig};
use crate::stats::Counters;

thread_local! {
    /// This thread's clock reads ([`monotonic_ns`]) and its stage's steps so far: while it is
    /// unchanged, nothing was timed, received, sent or waited for on the thread
    /// ([`crate::Received::stamp`]).
    static CLOCK_EPOCH: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// See [`CLOCK_EPOCH`].
#[inline]
pub(crate) fn clock_epoch() -> u64 {
    CLOCK_EPOCH.with(std::cell::Cell::get)
}

/// Moves [`CLOCK_EPOCH`] on: a clock read, or a step of the stage's loop.
#[inline]
fn advance_clock_epoch() {
    CLOCK_EPOCH.with(|e| e.set(e.get().wrapping_add(1)));
}

/// Monotonic clock (CLOCK_MONOTONIC), nanoseconds: comparable across the processes of one
/// machine, which is what the trace hops need.
#[inline]
pub fn monotonic_ns() -> u64 {
    advance_clock_epoch();
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

/// An iceoryx2 node called `name` in the run whose prefix is `prefix`: what a stage, or a tool
/// attaching to a running pipeline (recorder, profiler), talks through. SIGINT and SIGTERM
/// are recorded as termination requests (`Node::wait` returns an error after one).
pub fn run_node(prefix: &str, name: &str) -> Result<Node<ipc::Service>, RuntimeError> {
    node_of(prefix, name)
}

/// [`run_node`] for any service variant.
pub(crate) fn node_of<S: iceoryx2::service::Service>(
    prefix: &str,
    name: &str,
) -> Result<Node<S>, RuntimeError> {
    let mut ice = Config::default();
    ice.global.prefix = FileName::new(prefix.as_bytes()).map_err(ipc("run prefix"))?;
    let node_name = NodeName::new(name).map_err(ipc("node name"))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&ice)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<S>()
        .map_err(ipc("create node"))
}

/// A stage's summary file: `<run-dir>/<stage>.summary.json`.
pub fn summary_path(run_dir: &std::path::Path, stage: &str) -> std::path::PathBuf {
    run_dir.join(format!("{stage}.summary.json"))
}

/// The counts of the earlier processes of a stage in this run, from the summary the last of
/// them wrote (the launcher removes summaries when a run starts, so one found at start-up is
/// an earlier process's).
#[derive(Debug, Default)]
struct Earlier {
    /// Processes before this one.
    instances: u64,
    counters: serde_json::Map<String, serde_json::Value>,
    sent: serde_json::Map<String, serde_json::Value>,
}

impl Earlier {
    /// The counters summed over processes (the latency figures are the last process's).
    const COUNTS: [&str; 4] = ["received", "published", "dropped", "malformed"];

    fn read(path: &std::path::Path) -> Earlier {
        let Some(serde_json::Value::Object(mut doc)) = std::fs::read(path)
            .ok()
            .and_then(|b| serde_json::from_slice(&b).ok())
        else {
            return Earlier::default();
        };
        let mut take = |key: &str| match doc.remove(key) {
            Some(serde_json::Value::Object(map)) => map,
            _ => serde_json::Map::new(),
        };
        let (counters, sent) = (take("counters"), take("sent"));
        let instances = doc
            .get("instances")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(1);
        Earlier {
            instances,
            counters,
            sent,
        }
    }

    fn count(&self, key: &str) -> u64 {
        self.counters
            .get(key)
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0)
    }
}

/// The file a stage keeps its state in for a restart ([`Runtime::remember`]):
/// `<run-dir>/<stage>.resume.json`.
pub fn resume_path(run_dir: &std::path::Path, stage: &str) -> std::path::PathBuf {
    run_dir.join(format!("{stage}.resume.json"))
}

/// What a step asks the loop to do next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep waiting for samples.
    Continue,
    /// The step has work in hand (e.g. a solve to finish): call it again as soon as what has
    /// arrived meanwhile is taken in, without waiting (a stop request still stops the loop).
    Again,
    /// Stop the stage (e.g. the episode is over); the stage exits 0.
    Stop,
}

/// Why the runtime failed.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// The stage's configuration is unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// iceoryx2 refused an operation (node, service, port or wait).
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// A payload to send does not fit its fixed capacity.
    #[error("send-side capacity exceeded: {0}")]
    Capacity(#[from] CapacityError),
    /// A file the stage writes (its summary, its restart state) could not be written.
    #[error("writing {path}: {source}")]
    Summary {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The stage's own processing failed.
    #[error("{0}")]
    Stage(String),
}

pub(crate) fn ipc<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> RuntimeError + '_ {
    move |e| RuntimeError::Ipc(format!("{what}: {e:?}"))
}

/// Publish-subscribe services are created with these settings by whichever side comes
/// first, so every opener asks for the same (settings are minimum requirements on open).
pub(crate) const MAX_SUBSCRIBERS: usize = 8;
pub(crate) const MAX_PUBLISHERS: usize = 2;
pub(crate) const MAX_BUFFER: usize = 8;
pub(crate) const MAX_BORROWED: usize = 4;
pub(crate) const MAX_NODES: usize = 16;

/// A stage's connection to the run: node, counters, stats topic, loop.
pub struct Runtime {
    /// Who the stage is and how it is configured.
    pub config: StageConfig,
    pub(crate) node: Node<ipc::Service>,
    pub(crate) listeners: Vec<Listener<ipc::Service>>,
    /// The outputs' publishers, refreshed on every tick so that a subscriber that connects
    /// late (a restarted stage) gets the last sample as history without waiting for the
    /// next send.
    pub(crate) publishers: Vec<std::rc::Rc<dyn UpdateConnections>>,
    /// Samples each output has sent (its next sequence number), for the summary's `sent`.
    pub(crate) sent: Vec<(String, std::rc::Rc<std::cell::Cell<u64>>)>,
    /// The stage's counters and histograms.
    pub counters: Counters,
    stats: Publisher<ipc::Service, StageStats, SampleHeader>,
    stats_sequence: u64,
    summary: serde_json::Map<String, serde_json::Value>,
    /// What the earlier processes of this stage in this run counted (a restart's summary
    /// counts every process, not only the last).
    earlier: Earlier,
    /// The stamp (frame, start time) the debug delay was last slept for.
    delayed_stamp: Option<(u64, u64)>,
    /// The file [`Runtime::remember`] writes, kept open, and its length.
    resume: Option<(std::fs::File, usize)>,
}

impl Runtime {
    /// Creates the stage's node under the run's prefix and its stats topic.
    pub fn new(config: StageConfig) -> Result<Runtime, RuntimeError> {
        let node = run_node(&config.prefix, &config.name)?;
        let name = ServiceName::new(&format!("{}.stats", config.name)).map_err(ipc("stats service name"))?;
        let service = node
            .service_builder(&name)
            .publish_subscribe::<StageStats>()
            .user_header::<SampleHeader>()
            // Default QoS: the launcher may create this service first, with the defaults.
            .open_or_create()
            .map_err(ipc("stats service"))?;
        let stats = service
            .publisher_builder()
            .create()
            .map_err(ipc("stats publisher"))?;
        let earlier = Earlier::read(&summary_path(&config.run_dir, &config.name));
        // The pid file lets tests and tools find the process (and check it is gone later).
        let pid_file = config.run_dir.join(format!("{}.pid", config.name));
        let _ = std::fs::write(pid_file, std::process::id().to_string());
        let mut counters = Counters::default();
        counters.inputs = config.inputs.len().min(sarex_ipc_types::MAX_STATS_INPUTS) as u32;
        Ok(Runtime {
            config,
            node,
            listeners: Vec::new(),
            publishers: Vec::new(),
            sent: Vec::new(),
            counters,
            stats,
            stats_sequence: 0,
            summary: serde_json::Map::new(),
            earlier,
            delayed_stamp: None,
            resume: None,
        })
    }

    /// The node (for stages that need more than ports).
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Adds (or replaces) a key of the stage's summary file.
    pub fn set_summary(&mut self, key: &str, value: serde_json::Value) {
        self.summary.insert(key.to_owned(), value);
    }

    /// What an earlier process of this stage in this run left with [`Runtime::remember`]:
    /// `Some` only in a stage restarted by the launcher (which removes the file when a run
    /// starts). A file that does not parse as `S` is none (said on stderr): the stage then
    /// starts afresh.
    pub fn recall<S: serde::de::DeserializeOwned>(&self) -> Option<S> {
        let path = resume_path(&self.config.run_dir, &self.config.name);
        let bytes = std::fs::read(&path).ok()?;
        match serde_json::from_slice(&bytes) {
            Ok(state) => Some(state),
            Err(e) => {
                eprintln!("{}: {e}; starting afresh", path.display());
                None
            }
        }
    }

    /// Keeps `state` for a restart of this stage ([`Runtime::recall`]): one write of the whole
    /// JSON at the file's start, padded with spaces to the file's length, so the file holds
    /// the previous state or this one (a process killed mid-call does not tear a write of a few
    /// hundred bytes), and JSON ignores the padding. (It used to be a new file renamed over the
    /// old: on ext4 that renaming flushes the file to disk, about a millisecond a frame.)
    pub fn remember<S: serde::Serialize>(&mut self, state: &S) -> Result<(), RuntimeError> {
        use std::os::unix::fs::FileExt;
        let path = resume_path(&self.config.run_dir, &self.config.name);
        let failed = |source: std::io::Error| RuntimeError::Summary {
            path: path.display().to_string(),
            source,
        };
        let mut bytes = serde_json::to_vec(state).map_err(|e| failed(std::io::Error::other(e)))?;
        if self.resume.is_none() {
            let file = std::fs::OpenOptions::new()
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(failed)?;
            let len = file.metadata().map_err(failed)?.len() as usize;
            self.resume = Some((file, len));
        }
        let Some((file, len)) = self.resume.as_mut() else {
            return Ok(());
        };
        if bytes.len() < *len {
            bytes.resize(*len, b' ');
        }
        file.write_all_at(&bytes, 0).map_err(failed)?;
        *len = bytes.len();
        Ok(())
    }

    /// Sleeps [`StageConfig::debug_delay_ms`] once per stamp (`frame`, `start_ns`): called by
    /// [`crate::Output::send`] before it takes the publish time, so the delay is counted in
    /// the stage's processing time and a stage publishing several outputs from one input (the
    /// sensor's depth, segmentation, pose and map) is delayed once, not once per output.
    #[inline]
    pub(crate) fn debug_delay(&mut self, frame: u64, start_ns: u64) {
        if self.config.debug_delay_ms == 0 || self.delayed_stamp == Some((frame, start_ns)) {
            return;
        }
        self.delayed_stamp = Some((frame, start_ns));
        std::thread::sleep(Duration::from_millis(self.config.debug_delay_ms));
    }

    fn publish_stats(&mut self, state: u32, period_s: f64) {
        let report = self.counters.report(self.config.index, state, period_s);
        // Stats are best effort: a full or missing subscriber never stops the stage.
        if let Ok(mut sample) = loan_default(&self.stats) {
            *sample.payload_mut() = report;
            sample.user_header_mut().sequence = self.stats_sequence;
            sample.user_header_mut().origin_ns = monotonic_ns();
            self.stats_sequence += 1;
            let _ = sample.send();
        }
    }

    /// Runs the loop: calls `step` whenever an input's event arrives, and at least every
    /// `tick` (so a sample whose event was missed, e.g. one delivered as history to a
    /// restarted stage, is still taken), and at once again after it returned [`Flow::Again`],
    /// until `step` returns [`Flow::Stop`] or SIGTERM/SIGINT arrives. Publishes stats every
    /// 500 ms. In busy-poll mode it spins on `step` instead of waiting. Writes the summary file
    /// at the end, also after an error.
    pub fn run(
        &mut self,
        tick: Duration,
        mut step: impl FnMut(&mut Runtime) -> Result<Flow, RuntimeError>,
    ) -> Result<(), RuntimeError> {
        let listeners = std::mem::take(&mut self.listeners);
        let result = self.run_with(&listeners, tick, &mut step);
        self.listeners = listeners;
        self.publish_stats(2, 0.0);
        let written = self.write_summary();
        result.and(written)
    }

    fn run_with(
        &mut self,
        listeners: &[Listener<ipc::Service>],
        tick: Duration,
        step: &mut dyn FnMut(&mut Runtime) -> Result<Flow, RuntimeError>,
    ) -> Result<(), RuntimeError> {
        let period = Duration::from_millis(500);
        let mut last_report = Instant::now();
        self.publish_stats(1, 0.0);
        // (at once too: a process killed before its first period still counts as one)
        let _ = self.write_summary();
        if self.config.busy_poll {
            // No listeners to drain: a busy-polling stage's inputs open none.
            let mut spins = 0u32;
            loop {
                advance_clock_epoch();
                if step(self)? == Flow::Stop {
                    return Ok(());
                }
                // (the clock is read every 256 spins, not on every one: it is the loop's cost)
                spins = spins.wrapping_add(1);
                if spins.is_multiple_of(256) && last_report.elapsed() >= period {
                    self.refresh_connections();
                    // (an interrupted wait, after SIGSTOP/SIGCONT for one, is not a stop)
                    if let Err(NodeWaitFailure::TerminationRequest) = self.node.wait(Duration::ZERO) {
                        return Ok(());
                    }
                    self.publish_stats(1, last_report.elapsed().as_secs_f64());
                    // (a process killed later leaves its counts this fresh for its restart)
                    let _ = self.write_summary();
                    last_report = Instant::now();
                }
                std::hint::spin_loop();
            }
        }
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
            .map_err(ipc("create waitset"))?;
        let mut guards = Vec::with_capacity(listeners.len());
        for l in listeners {
            guards.push(waitset.attach_notification(l).map_err(ipc("attach listener"))?);
        }
        let tick = tick.min(period);
        let _tick = waitset.attach_interval(tick).map_err(ipc("attach interval"))?;
        let mut last_refresh = Instant::now();
        // Anything already queued (history, or samples sent before we attached).
        let mut flow = step(self)?;
        loop {
            if flow == Flow::Stop {
                return Ok(());
            }
            // (a step with work in hand only looks for what has arrived)
            let timeout = if flow == Flow::Again {
                Duration::ZERO
            } else {
                Duration::MAX
            };
            let outcome = waitset
                .wait_and_process_once_with_timeout(
                    |_| {
                        // Drain every listener: an undrained one would wake us again at once.
                        for l in listeners {
                            let _ = l.try_wait(|_| {});
                        }
                        CallbackProgression::Continue
                    },
                    timeout,
                )
                .map_err(ipc("wait"))?;
            // A stop is SIGTERM or SIGINT only. `Interrupt` is a wait cut short by any other
            // signal: a stage paused (SIGSTOP, Ctrl-Z) and resumed (SIGCONT) takes up where it
            // was, and the step below takes what arrived meanwhile.
            if matches!(outcome, WaitSetRunResult::TerminationRequest) {
                return Ok(());
            }
            advance_clock_epoch(); // (it waited)
            flow = step(self)?;
            if last_refresh.elapsed() >= tick {
                self.refresh_connections();
                last_refresh = Instant::now();
            }
            if last_report.elapsed() >= period {
                self.publish_stats(1, last_report.elapsed().as_secs_f64());
                // (a process killed later leaves its counts this fresh for its restart)
                let _ = self.write_summary();
                last_report = Instant::now();
            }
        }
    }

    fn refresh_connections(&self) {
        for publisher in &self.publishers {
            let _ = publisher.update_connections();
        }
    }

    fn write_summary(&mut self) -> Result<(), RuntimeError> {
        let mut doc = self.summary.clone();
        doc.insert("stage".into(), self.config.name.clone().into());
        let mut counters = self.counters.to_json();
        for key in Earlier::COUNTS {
            counters[key] = (counters[key].as_u64().unwrap_or(0) + self.earlier.count(key)).into();
        }
        doc.insert("latency_ms".into(), counters["latency_ms"].clone());
        doc.insert("counters".into(), counters);
        let mut sent = self.earlier.sent.clone();
        for (name, n) in &self.sent {
            let before = sent.get(name).and_then(serde_json::Value::as_u64).unwrap_or(0);
            sent.insert(name.clone(), (before + n.get()).into());
        }
        doc.insert("sent".into(), serde_json::Value::Object(sent));
        doc.insert("instances".into(), (self.earlier.instances + 1).into());
        let path = summary_path(&self.config.run_dir, &self.config.name);
        let text = serde_json::to_string_pretty(&serde_json::Value::Object(doc)).unwrap_or_default();
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text)
            .and_then(|()| std::fs::rename(&tmp, &path))
            .map_err(|source| RuntimeError::Summary {
                path: path.display().to_string(),
                source,
            })
    }
}
