//! The live Foxglove view of a run: [`LiveFoxglove`] serves the Foxglove WebSocket protocol
//! (the Foxglove SDK's own server) with the channels `sarex export` derives from the run's
//! topics, plus each stage's stats, and [`FoxgloveHook`] starts it for the launcher (`sarex
//! run --foxglove`).
//!
//! Three threads of its own, all below the stages' priority, and none a stage waits on:
//!
//! - `foxglove-tap` takes the run's samples (a subscriber per topic, as the recorder's), copies
//!   out of shared memory only those a viewer watches, and queues them per topic, a few deep
//!   ([`QUEUED`]): when the converter falls further behind, a topic's oldest sample gives way
//!   to the newest, so a busy machine costs a viewer frames, never the stages time;
//! - `foxglove-convert` turns what the slots hold into the derived JSON messages, with the
//!   converter `sarex export` uses, and logs them to the channels;
//! - the server's runtime (one worker) sends them, each viewer through a bounded queue that
//!   drops its oldest message when full.
//!
//! The map and the world truth are latched, as ROS latches a map: their newest message is kept
//! and sent to a viewer when it subscribes, so a viewer that connects mid-run sees the map
//! published at the start.
//!
//! A message's log time, and the `timestamp` inside it, is the sample's publish time on the
//! wall clock: what a recording of the same run stores as its publish time, so a live message
//! is byte for byte the one `sarex export` derives from the recording.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{ChannelId, Context, PartialMetadata, RawChannel, Schema, WebSocketServerHandle};
use sarex_ipc_types::{SampleHeader, StageStats};
use sarex_pipeline::{RunHooks, RunManifest};
use sarex_record::codec::{self, Decoded};
use sarex_record::foxglove::{
    Converter, DERIVED_FROM, DerivedChannel, MESSAGE_ENCODING, SCHEMA_ENCODING, derived_channels,
};
use sarex_record::tap::Taps;
use sarex_record::write::{Topic, clock_offset_ns, realtime_ns};

use crate::AttachError;

/// Where `--foxglove` serves when given no address.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:8765";
/// How often the tap thread looks at the stop flag and the stages' stats, at least.
const TICK: Duration = Duration::from_millis(50);
/// After the stop: how long the topics must stay empty before the tap ends.
const SETTLE: Duration = Duration::from_millis(100);
/// After the last message: time for the viewers' queues to drain before the server closes.
const FLUSH: Duration = Duration::from_millis(250);
/// How long the server's shutdown may take before its client tasks are aborted.
const SHUTDOWN: Duration = Duration::from_secs(2);
/// Samples queued per topic for the converter; beyond that the oldest is dropped for the newest.
pub const QUEUED: usize = 8;
/// The channel metadata key naming the sarex payload type a channel derives from.
const SOURCE_TYPE: &str = "sarex.type";

/// Where and how the view is served.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FoxgloveOptions {
    /// The address to listen on (`0.0.0.0`: every interface).
    pub host: String,
    /// The port (0: any free one; the view says which).
    pub port: u16,
    /// Messages queued per viewer before its oldest is dropped.
    pub backlog: usize,
    /// The niceness of the view's threads: above the stages' 0, so that on a loaded machine
    /// the stages win.
    pub nice: i32,
    /// Say on stderr where it serves and each subscription a viewer makes.
    pub announce: bool,
}

impl FoxgloveOptions {
    /// Serving on `host:port`, 64 messages per viewer, at niceness 10.
    pub fn new(host: impl Into<String>, port: u16) -> FoxgloveOptions {
        FoxgloveOptions {
            host: host.into(),
            port,
            backlog: 64,
            nice: 10,
            announce: true,
        }
    }

    /// The options for `HOST:PORT` (a host name, an IPv4 address or a bracketed IPv6 one).
    pub fn parse(address: &str) -> Result<FoxgloveOptions, String> {
        let bad = || {
            format!(
                "`{address}` is not HOST:PORT (e.g. {DEFAULT_ADDRESS}); put the file before --foxglove, or write --foxglove=HOST:PORT"
            )
        };
        let (host, port) = address.rsplit_once(':').ok_or_else(bad)?;
        let host = match host.strip_prefix('[') {
            Some(v6) => v6.strip_suffix(']').filter(|h| h.contains(':')).ok_or_else(bad)?,
            None if host.contains(':') => return Err(bad()),
            None => host,
        };
        let name_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | ':');
        if host.is_empty() || !host.chars().all(name_char) {
            return Err(bad());
        }
        let port = port.parse::<u16>().map_err(|_| bad())?;
        Ok(FoxgloveOptions::new(host, port))
    }

    /// The URL a viewer opens, for the port actually bound.
    fn url(&self, port: u16) -> String {
        match self.host.contains(':') {
            true => format!("ws://[{}]:{port}", self.host),
            false => format!("ws://{}:{port}", self.host),
        }
    }
}

/// One channel's traffic over the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelTraffic {
    /// The channel's topic (`sensor.map/foxglove`, ...).
    pub topic: String,
    /// Messages logged to it while a viewer watched it.
    pub messages: u64,
    /// Their bytes.
    pub bytes: u64,
}

/// What the view did over a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FoxgloveReport {
    /// The URL it served.
    pub url: String,
    /// Viewers that connected.
    pub viewers: usize,
    /// Every channel, in the order they were advertised.
    pub channels: Vec<ChannelTraffic>,
    /// Per run topic, the samples dropped for newer ones before they were converted (when the
    /// machine is too busy for the view to convert every frame, a viewer gets the newest).
    pub superseded: Vec<(String, u64)>,
    /// Samples that could not be copied or decoded.
    pub undecodable: u64,
}

impl std::fmt::Display for FoxgloveReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let watched: Vec<&ChannelTraffic> = self.channels.iter().filter(|c| c.messages > 0).collect();
        let messages: u64 = watched.iter().map(|c| c.messages).sum();
        let bytes: u64 = watched.iter().map(|c| c.bytes).sum();
        writeln!(
            f,
            "foxglove view {}: {} viewer(s); {messages} messages ({:.1} MB) on {} of {} channels",
            self.url,
            self.viewers,
            bytes as f64 / 1e6,
            watched.len(),
            self.channels.len()
        )?;
        let superseded: Vec<String> = self
            .superseded
            .iter()
            .filter(|(_, n)| *n > 0)
            .map(|(topic, n)| format!("{topic} {n}"))
            .collect();
        if !superseded.is_empty() {
            writeln!(
                f,
                "  samples dropped for newer ones before the view converted them: {}",
                superseded.join(", ")
            )?;
        }
        if self.undecodable > 0 {
            writeln!(f, "  samples the view could not decode: {}", self.undecodable)?;
        }
        writeln!(
            f,
            "  (what a viewer's own queue dropped, when it read too slowly, the server does not say)"
        )
    }
}

/// Counts the viewers and their subscriptions, says (`announce`) when one subscribes, and
/// sends a new subscriber of a latched channel its newest message.
#[derive(Default)]
struct Viewers {
    seen: AtomicUsize,
    subscriptions: AtomicUsize,
    announce: bool,
    latched: Latched,
}

/// The newest message (JSON, log time) of each latched channel, by channel id; held while
/// logging it, so that a subscriber never gets an older one after a newer.
type Latched = Mutex<std::collections::HashMap<ChannelId, (Arc<RawChannel>, Vec<u8>, u64)>>;

impl ServerListener for Viewers {
    fn on_client_connect(&self) {
        self.seen.fetch_add(1, Ordering::SeqCst);
    }

    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        self.subscriptions.fetch_add(1, Ordering::SeqCst);
        {
            let latched = self.latched.lock().unwrap_or_else(PoisonError::into_inner);
            if let Some((raw, bytes, log_time_ns)) = latched.get(&channel.id()) {
                let meta = PartialMetadata::with_log_time(*log_time_ns);
                raw.log_with_meta_to_sink(bytes, meta, client.sink_id());
            }
        }
        if self.announce {
            eprintln!(
                "[sarex] foxglove: viewer {} subscribed to {}",
                client.id(),
                channel.topic()
            );
        }
    }

    fn on_unsubscribe(&self, _client: Client, _channel: ChannelView) {
        let _ = self
            .subscriptions
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| n.checked_sub(1));
    }
}

/// A sample copied out of shared memory, waiting for the converter.
struct Pending {
    /// Its recorded encoding (header and payload).
    bytes: Vec<u8>,
    /// Its publish time on the wall clock (ns since the Unix epoch).
    publish_ns: u64,
}

/// What waits for the converter: the newest samples per topic and stats per stage.
#[derive(Default)]
struct Slots {
    samples: Vec<std::collections::VecDeque<Pending>>,
    stats: Vec<Option<(StageStats, SampleHeader, u64)>>,
    /// The tap has ended: convert what is left, then stop.
    done: bool,
}

impl Slots {
    fn is_empty(&self) -> bool {
        self.samples.iter().all(|q| q.is_empty()) && self.stats.iter().all(Option::is_none)
    }
}

/// The slots and the converter's wake-up.
#[derive(Default)]
struct Handoff {
    slots: Mutex<Slots>,
    filled: Condvar,
}

impl Handoff {
    fn lock(&self) -> MutexGuard<'_, Slots> {
        self.slots.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// The channels of one run, per tapped topic and per stage.
struct Channels {
    /// Per topic of [`Channels::topics`], its derived channels in `derived_channels` order.
    per_topic: Vec<Vec<Arc<RawChannel>>>,
    /// Per stage, its stats channel.
    stats: Vec<Arc<RawChannel>>,
    topics: Vec<Topic>,
    /// Per topic, whether its channels are latched (the map, the world truth).
    latched: Vec<bool>,
}

impl Channels {
    /// Every channel `sarex export` would derive from `run`'s topics, plus `<stage>.stats/foxglove`.
    fn create(ctx: &Arc<Context>, run: &RunManifest) -> Result<Channels, AttachError> {
        let topics = crate::record::manifest_topics(run);
        let per_topic = topics
            .iter()
            .map(|t| {
                derived_channels(&t.name, &t.type_name)
                    .iter()
                    .map(|d| channel(ctx, d, t))
                    .collect::<Result<Vec<_>, _>>()
            })
            .collect::<Result<Vec<_>, _>>()?;
        let stats = run
            .stages
            .iter()
            .map(|stage| {
                let t = Topic {
                    name: format!("{stage}.{}", sarex_pipeline::kinds::STATS_OUTPUT),
                    type_name: sarex_ipc_types::type_names::STAGE_STATS.to_owned(),
                };
                let derived = derived_channels(&t.name, &t.type_name);
                channel(ctx, &derived[0], &t)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let latched = topics.iter().map(|t| is_latched(&t.type_name)).collect();
        Ok(Channels {
            per_topic,
            stats,
            topics,
            latched,
        })
    }

    fn all(&self) -> impl Iterator<Item = &Arc<RawChannel>> {
        self.per_topic.iter().flatten().chain(&self.stats)
    }

    /// Whether the samples of `topic` are wanted: a viewer watches one of its channels, or it
    /// is latched (which also keeps the converter's map geometry, by which basis and value
    /// grids are placed, up to date).
    fn wanted(&self, topic: usize) -> bool {
        self.latched[topic] || self.per_topic[topic].iter().any(|c| c.has_sinks())
    }
}

/// The payload types sent once or seldom, whose newest message a new viewer is sent.
fn is_latched(type_name: &str) -> bool {
    use sarex_ipc_types::type_names::{OCCUPANCY_MAP, WORLD_TRUTH};
    [OCCUPANCY_MAP, WORLD_TRUTH].contains(&type_name)
}

/// The channel `derived` of `source`: JSON with its JSON schema, and metadata naming the topic
/// and type it derives from.
fn channel(
    ctx: &Arc<Context>,
    derived: &DerivedChannel,
    source: &Topic,
) -> Result<Arc<RawChannel>, AttachError> {
    ctx.channel_builder(derived.topic.clone())
        .message_encoding(MESSAGE_ENCODING)
        .schema(Schema::new(
            derived.schema_name,
            SCHEMA_ENCODING,
            derived.schema.clone().into_bytes(),
        ))
        .add_metadata(DERIVED_FROM, &source.name)
        .add_metadata(SOURCE_TYPE, &source.type_name)
        .build_raw()
        .map_err(|e| AttachError::Foxglove(format!("channel {}: {e}", derived.topic)))
}

/// Lowers this thread's priority to `nice` (Linux: a thread id names one thread); a failure
/// leaves it where it was.
fn lower_this_thread(nice: i32) {
    let _ = rustix::process::setpriority_process(Some(rustix::thread::gettid()), nice);
}

/// A running live view of one run.
pub struct LiveFoxglove {
    url: String,
    app_url: String,
    port: u16,
    stop: Arc<AtomicBool>,
    viewers: Arc<Viewers>,
    channels: Arc<Channels>,
    handoff: Arc<Handoff>,
    tap: JoinHandle<Result<TapCounts, String>>,
    convert: JoinHandle<Vec<(u64, u64)>>,
    server: WebSocketServerHandle,
    runtime: tokio::runtime::Runtime,
    _context: Arc<Context>,
}

/// What the tap thread counted.
struct TapCounts {
    superseded: Vec<u64>,
    undecodable: u64,
}

impl LiveFoxglove {
    /// Creates every channel, starts the server on `options`' address and subscribes to the
    /// run's topics; returns once a viewer can connect. The run need not have started.
    pub fn start(run: &RunManifest, options: &FoxgloveOptions) -> Result<LiveFoxglove, AttachError> {
        let nice = options.nice;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("foxglove-ws")
            .enable_all()
            .on_thread_start(move || lower_this_thread(nice))
            .build()
            .map_err(|e| AttachError::Foxglove(format!("cannot start its runtime: {e}")))?;
        let context = Context::new();
        let channels = Arc::new(Channels::create(&context, run)?);
        let viewers = Arc::new(Viewers {
            announce: options.announce,
            ..Viewers::default()
        });
        let server = context
            .websocket_server()
            .name(format!("sarex {}", run.pipeline))
            .session_id(run.id.clone())
            .bind(options.host.clone(), options.port)
            .message_backlog_size(options.backlog)
            .listener(viewers.clone());
        // (started inside our runtime, the server spawns its tasks there, not on the SDK's global one)
        let server = runtime.block_on(server.start()).map_err(|e| {
            AttachError::Foxglove(format!("cannot listen on {}:{}: {e}", options.host, options.port))
        })?;
        let port = server.port();
        let url = options.url(port);
        let app_url = server.app_url().to_string();

        let stop = Arc::new(AtomicBool::new(false));
        let handoff = Arc::new(Handoff::default());
        {
            let mut slots = handoff.lock();
            slots.samples = (0..channels.topics.len()).map(|_| Default::default()).collect();
            slots.stats = vec![None; run.stages.len()];
        }
        let tap = spawn_tap(run, nice, &stop, &channels, &handoff)?;
        let convert = {
            let (channels, handoff, viewers) = (channels.clone(), handoff.clone(), viewers.clone());
            std::thread::Builder::new()
                .name("foxglove-convert".into())
                .spawn(move || {
                    lower_this_thread(nice);
                    convert_until_done(&channels, &handoff, &viewers.latched)
                })
        };
        let convert = match convert {
            Ok(convert) => convert,
            Err(e) => {
                stop.store(true, Ordering::SeqCst);
                let _ = tap.join();
                return Err(AttachError::Foxglove(format!("cannot start its converter: {e}")));
            }
        };
        Ok(LiveFoxglove {
            url,
            app_url,
            port,
            stop,
            viewers,
            channels,
            handoff,
            tap,
            convert,
            server,
            runtime,
            _context: context,
        })
    }

    /// The URL a viewer opens (`ws://HOST:PORT`).
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The same view opened in the Foxglove app in a browser.
    pub fn app_url(&self) -> &str {
        &self.app_url
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// How many channels it advertises.
    pub fn channels(&self) -> usize {
        self.channels.all().count()
    }

    /// How many subscriptions its viewers hold now.
    pub fn subscriptions(&self) -> usize {
        self.viewers.subscriptions.load(Ordering::SeqCst)
    }

    /// Stops: takes and converts what the topics still hold, gives the viewers a moment to
    /// receive it, closes the server, and says what was sent.
    pub fn stop(self) -> Result<FoxgloveReport, AttachError> {
        self.stop.store(true, Ordering::SeqCst);
        let tapped = self.tap.join();
        self.handoff.lock().done = true;
        self.handoff.filled.notify_all();
        let converted = self.convert.join();
        if self.server.client_count() > 0 {
            std::thread::sleep(FLUSH);
        }
        let shutdown = self.server.stop();
        // (a viewer whose socket is stuck cannot hold the run: its task is aborted)
        let _ = self
            .runtime
            .block_on(async { tokio::time::timeout(SHUTDOWN, shutdown.wait()).await });
        self.runtime.shutdown_timeout(Duration::from_millis(500));

        let tapped = tapped
            .map_err(|_| AttachError::Foxglove("its tap thread panicked".into()))?
            .map_err(AttachError::Foxglove)?;
        let sent = converted.map_err(|_| AttachError::Foxglove("its converter panicked".into()))?;
        Ok(FoxgloveReport {
            url: self.url,
            viewers: self.viewers.seen.load(Ordering::SeqCst),
            channels: self
                .channels
                .all()
                .zip(sent)
                .map(|(ch, (messages, bytes))| ChannelTraffic {
                    topic: ch.topic().to_owned(),
                    messages,
                    bytes,
                })
                .collect(),
            superseded: self
                .channels
                .topics
                .iter()
                .map(|t| t.name.clone())
                .zip(tapped.superseded)
                .collect(),
            undecodable: tapped.undecodable,
        })
    }
}

/// The tap thread: takes every sample, keeps in the slots the watched ones, and the stages'
/// new stats while their channel is watched.
fn spawn_tap(
    run: &RunManifest,
    nice: i32,
    stop: &Arc<AtomicBool>,
    channels: &Arc<Channels>,
    handoff: &Arc<Handoff>,
) -> Result<JoinHandle<Result<TapCounts, String>>, AttachError> {
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<(), String>>(1);
    let (prefix, stages) = (run.prefix.clone(), run.stages.clone());
    let (stop, channels, handoff) = (stop.clone(), channels.clone(), handoff.clone());
    let thread = std::thread::Builder::new()
        .name("foxglove-tap".into())
        .spawn(move || {
            lower_this_thread(nice);
            let node = format!("foxglove{}", std::process::id());
            let mut taps = match Taps::open(&prefix, &node, &channels.topics) {
                Ok(taps) => {
                    let _ = ready_tx.send(Ok(()));
                    taps
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e.to_string()));
                    return Err(String::new());
                }
            };
            let monitor =
                crate::profile::stats_monitor(&prefix, &stages, "foxglove").map(std::cell::RefCell::new);
            let last_read = std::cell::Cell::new(None::<Instant>);
            let stats_seen = std::cell::RefCell::new(vec![None::<Instant>; stages.len()]);
            let read_stats = || {
                let Some(monitor) = &monitor else { return };
                if last_read
                    .get()
                    .is_some_and(|t| t.elapsed() < crate::profile::STATS_READ)
                {
                    return;
                }
                last_read.set(Some(Instant::now()));
                let mut monitor = monitor.borrow_mut();
                monitor.poll();
                let mut seen = stats_seen.borrow_mut();
                let mut filled = false;
                for (index, channel) in channels.stats.iter().enumerate() {
                    let (Some(&(stats, at)), Some(&header)) =
                        (monitor.latest(index), monitor.latest_header(index))
                    else {
                        continue;
                    };
                    if seen[index] == Some(at) || !channel.has_sinks() {
                        continue;
                    }
                    seen[index] = Some(at);
                    handoff.lock().stats[index] = Some((stats, header, realtime_ns()));
                    filled = true;
                }
                if filled {
                    handoff.filled.notify_one();
                }
            };
            let offset = clock_offset_ns();
            let mut counts = TapCounts {
                superseded: vec![0; channels.topics.len()],
                undecodable: 0,
            };
            let tapped = taps.run(
                TICK,
                SETTLE,
                &|| {
                    read_stats();
                    stop.load(Ordering::SeqCst)
                },
                &mut |s| {
                    if !channels.wanted(s.topic) {
                        return;
                    }
                    let mut bytes = Vec::new();
                    if s.encode(&mut bytes).is_err() {
                        counts.undecodable += 1;
                        return;
                    }
                    let pending = Pending {
                        bytes,
                        publish_ns: s.published_ns() + offset,
                    };
                    {
                        let queue = &mut handoff.lock().samples[s.topic];
                        if queue.len() == QUEUED {
                            queue.pop_front();
                            counts.superseded[s.topic] += 1;
                        }
                        queue.push_back(pending);
                    }
                    handoff.filled.notify_one();
                },
            );
            tapped.map_err(|e| e.to_string())?;
            Ok(counts)
        })
        .map_err(|e| AttachError::Foxglove(format!("cannot start its tap thread: {e}")))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(thread),
        Ok(Err(e)) => Err(AttachError::Foxglove(format!("cannot tap the run's topics: {e}"))),
        Err(_) => Err(AttachError::Foxglove(
            "its tap thread ended before subscribing".into(),
        )),
    }
}

/// The converter thread: converts and logs what the slots hold until the tap has ended and
/// they are empty; gives (messages, bytes) logged per channel, in [`Channels::all`] order.
fn convert_until_done(channels: &Channels, handoff: &Handoff, latched: &Latched) -> Vec<(u64, u64)> {
    let mut converter = Converter::new();
    let mut sent: Vec<Vec<(u64, u64)>> = channels
        .per_topic
        .iter()
        .map(|chs| vec![(0, 0); chs.len()])
        .collect();
    let mut stats_sent = vec![(0u64, 0u64); channels.stats.len()];
    loop {
        let (samples, stats, done) = {
            let mut slots = handoff.lock();
            while slots.is_empty() && !slots.done {
                slots = handoff.filled.wait(slots).unwrap_or_else(PoisonError::into_inner);
            }
            let samples: Vec<Vec<Pending>> =
                slots.samples.iter_mut().map(|q| q.drain(..).collect()).collect();
            let stats: Vec<_> = slots.stats.iter_mut().map(Option::take).collect();
            (samples, stats, slots.done)
        };
        let mut any = false;
        for (topic, pending) in samples
            .iter()
            .enumerate()
            .flat_map(|(t, q)| q.iter().map(move |p| (t, p)))
        {
            any = true;
            let type_name = &channels.topics[topic].type_name;
            let Ok((header, decoded)) = codec::decode(type_name, &pending.bytes) else {
                continue;
            };
            let messages = converter.convert(&header, &decoded, pending.publish_ns);
            for ((channel, message), count) in channels.per_topic[topic]
                .iter()
                .zip(&messages)
                .zip(&mut sent[topic])
            {
                match channels.latched[topic] {
                    true => log_latched(channel, message, pending.publish_ns, count, latched),
                    false => log(channel, message, pending.publish_ns, count),
                }
            }
        }
        for (index, stats) in stats.into_iter().enumerate() {
            let Some((stats, header, at_ns)) = stats else {
                continue;
            };
            any = true;
            let messages = converter.convert(&header, &Decoded::Stats(stats), at_ns);
            if let Some(message) = messages.first() {
                log(&channels.stats[index], message, at_ns, &mut stats_sent[index]);
            }
        }
        if done && !any {
            break;
        }
    }
    sent.into_iter().flatten().chain(stats_sent).collect()
}

/// Logs `message` to `channel` if a viewer watches it, counting it.
fn log(channel: &RawChannel, message: &serde_json::Value, log_time_ns: u64, count: &mut (u64, u64)) {
    if !channel.has_sinks() {
        return;
    }
    // (as `sarex export` writes it, so that the two are the same bytes)
    let bytes = serde_json::to_vec(message).unwrap_or_default();
    channel.log_with_meta(&bytes, PartialMetadata::with_log_time(log_time_ns));
    count.0 += 1;
    count.1 += bytes.len() as u64;
}

/// [`log`] for a latched channel: the message is also kept, for viewers that subscribe later.
fn log_latched(
    channel: &Arc<RawChannel>,
    message: &serde_json::Value,
    log_time_ns: u64,
    count: &mut (u64, u64),
    latched: &Latched,
) {
    let bytes = serde_json::to_vec(message).unwrap_or_default();
    let mut latched = latched.lock().unwrap_or_else(PoisonError::into_inner);
    if channel.has_sinks() {
        channel.log_with_meta(&bytes, PartialMetadata::with_log_time(log_time_ns));
        count.0 += 1;
        count.1 += bytes.len() as u64;
    }
    latched.insert(channel.id(), (channel.clone(), bytes, log_time_ns));
}

/// The live view as a launcher hook: serving before the first stage starts, closed after the
/// last has exited.
pub struct FoxgloveHook {
    options: FoxgloveOptions,
    live: Option<LiveFoxglove>,
    /// After the run: what the view sent (or why it failed).
    pub report: Option<Result<FoxgloveReport, AttachError>>,
}

impl FoxgloveHook {
    /// A hook serving on `options`' address.
    pub fn new(options: FoxgloveOptions) -> FoxgloveHook {
        FoxgloveHook {
            options,
            live: None,
            report: None,
        }
    }

    /// The running view (between the hook's start and stop).
    pub fn live(&self) -> Option<&LiveFoxglove> {
        self.live.as_ref()
    }
}

impl RunHooks for FoxgloveHook {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        let live = LiveFoxglove::start(run, &self.options).map_err(|e| e.to_string())?;
        if !self.options.announce {
            self.live = Some(live);
            return Ok(());
        }
        eprintln!(
            "[sarex] foxglove: {} (in Foxglove: Open connection → Foxglove WebSocket; or {})",
            live.url(),
            live.app_url()
        );
        self.live = Some(live);
        Ok(())
    }

    fn after_stages(&mut self) {
        if let Some(live) = self.live.take() {
            self.report = Some(live.stop());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_as_host_and_port_and_a_file_name_is_refused() {
        let parsed = |a: &str| FoxgloveOptions::parse(a).map(|o| (o.host, o.port));
        assert_eq!(parsed("127.0.0.1:8765"), Ok(("127.0.0.1".into(), 8765)));
        assert_eq!(parsed("localhost:0"), Ok(("localhost".into(), 0)));
        assert_eq!(parsed("[::1]:9000"), Ok(("::1".into(), 9000)));
        assert_eq!(parsed("0.0.0.0:1"), Ok(("0.0.0.0".into(), 1)));
        for bad in [
            "pipelines/default.toml",
            "8765",
            ":8765",
            "host:",
            "host:65536",
            "::1:9000",
            "[::1:9000",
            "a b:1",
        ] {
            let e = parsed(bad).expect_err(bad);
            assert!(e.contains("HOST:PORT") && e.contains(bad), "{e}");
        }
        assert_eq!(FoxgloveOptions::new("::1", 5).url(5), "ws://[::1]:5");
    }
}
