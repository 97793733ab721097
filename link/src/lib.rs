//! # sarex-link: one pipeline across several hosts, over Zenoh
//!
//! A pipeline file places its stages on hosts (`[hosts.NAME]`, `host = "NAME"`); each host
//! runs its part with `sarex run FILE --host NAME`, under its own iceoryx2 prefix. This crate
//! is what links those runs: a [`ZenohLink`] is the launcher's
//! [`HostLink`] over a Zenoh peer session.
//!
//! - Every topic that crosses hosts ([`Pipeline::crossings`]) is taken off iceoryx2 on the
//!   publishing host by a tap ([`sarex_record::tap::Taps`]), sent as its recorded encoding
//!   (the sample header and the used part of the payload, [`sarex_record::codec`]) behind a
//!   16-byte link header ([`wire`]), and republished on each taking host into its iceoryx2
//!   topic of the same name, header and all ([`sarex_stage_runtime::Relay`]): stages never
//!   know where their peers run, and a bridged sample is what a recorded one is.
//! - Every stage's stats go to every other host, so each launcher shows, waits for and
//!   watches every stage of the pipeline.
//! - Each host holds a liveliness token: a host gone (its process, or the network, for the
//!   1 s lease) is said within a second and reported as an outage; the stages keep running,
//!   and the topics flow again when it is back.
//! - The host whose run ends (the source's, at the episode's end; any host whose stage fails)
//!   says so, and the others end theirs.
//! - Hosts on one machine share the monotonic clock (the same boot id); for another machine
//!   the link estimates the offset from round trips and moves bridged traces into this
//!   host's clock ([`clock`]).
//!
//! Zenoh keys, under `sarex/<pipeline name>/`: `data/<stage>/<output>`, `stats/<stage>`,
//! `host/<host>/<boot id>/<settings>/<run>` (liveliness; the run is its iceoryx2 prefix, new for
//! each `sarex run`), `end/<host>`, `clock/<host>` (a queryable).

pub mod clock;
mod counters;
mod relay;
pub mod wire;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender, unbounded};
use sarex_pipeline::launch::{HostLink, LinkEvent, LinkReport, RunManifest};
use sarex_pipeline::{Host, Pipeline};
use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

use crate::counters::{Direction, TopicCounters};
use crate::relay::{Inbound, run_outbound, run_stats_out};

/// The lease Zenoh announces for this host's links: a host whose link goes quiet for this long
/// is gone (a process that dies closes its connections at once).
pub const LEASE: Duration = Duration::from_millis(1000);

/// The environment variable Zenoh reads its runtimes' layout from, once, when its first
/// runtime starts (a RON text; `zenoh-runtime`).
pub const RUNTIME_ENV: &str = "ZENOH_RUNTIME";

/// Reads a [`RUNTIME_ENV`] layout as Zenoh will (RON with implicit `Some`, a
/// [`zenoh_runtime::RuntimeParam`] per runtime), so that a malformed one is an error naming
/// the variable and the place in it, not Zenoh's panic when its first runtime starts.
pub fn check_runtime_layout(text: &str) -> Result<(), String> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)] // (read only to be checked)
    struct Layout {
        app: Option<zenoh_runtime::RuntimeParam>,
        acc: Option<zenoh_runtime::RuntimeParam>,
        tx: Option<zenoh_runtime::RuntimeParam>,
        rx: Option<zenoh_runtime::RuntimeParam>,
        net: Option<zenoh_runtime::RuntimeParam>,
    }
    ron::Options::default()
        .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
        .from_str::<Layout>(text)
        .map(|_| ())
        .map_err(|e| {
            format!(
                "{RUNTIME_ENV} = {text:?}: Zenoh cannot read it: line {}, column {}: {} (runtimes \
                 app, acc, tx, rx, net; each `(worker_threads: N, max_blocking_threads: N, handover: RUNTIME)`)",
                e.span.start.line, e.span.start.col, e.code
            )
        })
}

/// A topic carried over the link, as this host sees it.
#[derive(Debug, Clone)]
pub(crate) struct LinkTopic {
    /// `stage.output`, or `stage.stats`.
    pub(crate) topic: String,
    pub(crate) type_name: String,
    /// The Zenoh key.
    pub(crate) key: String,
    /// The other host(s): the publisher's for a topic received, the takers' for one sent.
    pub(crate) peer: String,
    /// A stage's stats (not a data topic: not in the report's rows).
    pub(crate) stats: bool,
}

/// The state the link's threads and Zenoh callbacks share.
pub(crate) struct Shared {
    /// Per topic: the sent ones (`outbound`), then the received ones.
    pub(crate) counters: Mutex<Vec<TopicCounters>>,
    pub(crate) peers: Mutex<Vec<Peer>>,
    pub(crate) events: Sender<LinkEvent>,
    pub(crate) stop: AtomicBool,
    pub(crate) started: Instant,
    /// The session, once open (the clock estimate queries through it).
    pub(crate) session: std::sync::OnceLock<zenoh::Session>,
    /// The pipeline's Zenoh key prefix.
    pub(crate) namespace: String,
}

/// Another host of the pipeline.
pub(crate) struct Peer {
    pub(crate) name: String,
    pub(crate) up: bool,
    pub(crate) seen: bool,
    pub(crate) gone_at: Option<Instant>,
    pub(crate) outages: Vec<sarex_pipeline::launch::Outage>,
    pub(crate) clock: Option<sarex_pipeline::launch::PeerClock>,
    /// It said its run ended: its going is not an outage.
    pub(crate) ended: bool,
    /// It runs the pipeline with other settings than this host ([`fingerprint`]).
    pub(crate) differs: bool,
    /// The run whose token says it is up (its iceoryx2 prefix): another one is a new run of
    /// the host, not the old one back.
    pub(crate) run: Option<String>,
    /// Its runs a newer one has replaced: their tokens (a late delete, a put delivered again
    /// with the history) say nothing of the host.
    pub(crate) replaced: Vec<String>,
}

/// What every host of one episode must agree on, hashed (FNV-1a, 64 bits, hex): the seed and
/// each stage's name, kind, host, inputs and parameters after the overrides (a path by its
/// file name: checkouts differ between machines). Hosts started with another `--seed` or
/// `--set`, or another version of the file, would run two different episodes.
pub fn fingerprint(pipeline: &Pipeline, seed: u64) -> String {
    fn strip(value: &toml::Value) -> toml::Value {
        match value {
            toml::Value::String(s) if s.starts_with('/') => {
                let name = std::path::Path::new(s)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned());
                toml::Value::String(name.unwrap_or_default())
            }
            toml::Value::Array(items) => toml::Value::Array(items.iter().map(strip).collect()),
            toml::Value::Table(t) => {
                toml::Value::Table(t.iter().map(|(k, v)| (k.clone(), strip(v))).collect())
            }
            other => other.clone(),
        }
    }
    let mut text = format!("seed {seed}\n");
    for stage in &pipeline.stages {
        let params: toml::Table = stage.params.iter().map(|(k, v)| (k.clone(), strip(v))).collect();
        let inputs: Vec<String> = stage
            .inputs
            .iter()
            .map(|i| format!("{}={}", i.name, i.service_name()))
            .collect();
        text.push_str(&format!(
            "{} {} {:?} {:?} {}\n",
            stage.name,
            stage.kind,
            stage.host,
            inputs,
            toml::Value::Table(params)
        ));
    }
    let hash = text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    format!("{hash:016x}")
}

/// The launcher's link to the other hosts, over a Zenoh peer session: see the crate docs.
pub struct ZenohLink {
    host: Host,
    namespace: String,
    outbound: Vec<LinkTopic>,
    inbound: Vec<LinkTopic>,
    shared: Arc<Shared>,
    events: Receiver<LinkEvent>,
    session: Option<zenoh::Session>,
    /// Declared subscribers, queryable and token: held for the run.
    held: Vec<Box<dyn std::any::Any + Send>>,
    threads: Vec<JoinHandle<()>>,
    /// (samples, when) at the last status lines, per topic: the rates.
    last_status: Mutex<(Instant, Vec<u64>)>,
}

/// The Zenoh key prefix of a pipeline's links: `sarex/<name>` with every character a key may
/// not hold replaced by `_`.
pub fn namespace(pipeline: &Pipeline) -> String {
    let name: String = pipeline
        .name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("sarex/{name}")
}

impl ZenohLink {
    /// The link of host `host` of `pipeline` (not opened yet: [`HostLink::open`] does).
    pub fn new(pipeline: &Pipeline, host: &str) -> Result<ZenohLink, String> {
        let this = pipeline
            .host(host)
            .ok_or_else(|| format!("pipeline `{}` has no host `{host}`", pipeline.name))?
            .clone();
        let namespace = namespace(pipeline);
        let mut outbound = Vec::new();
        let mut inbound = Vec::new();
        for c in pipeline.crossings() {
            let (stage, output) = c.topic.split_once('.').unwrap_or((&c.topic, ""));
            let topic = LinkTopic {
                topic: c.topic.clone(),
                type_name: c.type_name.clone(),
                key: format!("{namespace}/data/{stage}/{output}"),
                peer: String::new(),
                stats: false,
            };
            if c.from_host == host {
                outbound.push(LinkTopic {
                    peer: c.to_hosts.join(","),
                    ..topic
                });
            } else if c.to_hosts.iter().any(|h| h == host) {
                inbound.push(LinkTopic {
                    peer: c.from_host.clone(),
                    ..topic
                });
            }
        }
        for stage in &pipeline.stages {
            let Some(placed) = &stage.host else { continue };
            let topic = LinkTopic {
                topic: format!("{}.stats", stage.name),
                type_name: sarex_pipeline::kinds::STAGE_STATS.to_owned(),
                key: format!("{namespace}/stats/{}", stage.name),
                peer: placed.clone(),
                stats: true,
            };
            if placed == host {
                outbound.push(LinkTopic {
                    peer: "every host".into(),
                    ..topic
                });
            } else {
                inbound.push(topic);
            }
        }
        let (tx, events) = unbounded();
        let counters = outbound
            .iter()
            .map(|_| TopicCounters::new(Direction::Out, None))
            .chain(
                inbound
                    .iter()
                    .map(|t| TopicCounters::new(Direction::In, Some(t.peer.clone()))),
            )
            .collect();
        let peers = pipeline
            .hosts
            .iter()
            .filter(|h| h.name != host)
            .map(|h| Peer {
                name: h.name.clone(),
                up: false,
                seen: false,
                gone_at: None,
                outages: Vec::new(),
                clock: None,
                ended: false,
                differs: false,
                run: None,
                replaced: Vec::new(),
            })
            .collect();
        let topics = outbound.len() + inbound.len();
        Ok(ZenohLink {
            host: this,
            namespace: namespace.clone(),
            outbound,
            inbound,
            shared: Arc::new(Shared {
                counters: Mutex::new(counters),
                peers: Mutex::new(peers),
                events: tx,
                stop: AtomicBool::new(false),
                started: Instant::now(),
                session: std::sync::OnceLock::new(),
                namespace,
            }),
            events,
            session: None,
            held: Vec::new(),
            threads: Vec::new(),
            last_status: Mutex::new((Instant::now(), vec![0; topics])),
        })
    }

    /// The Zenoh configuration of this host: a peer on its endpoints, no multicast scouting,
    /// a [`LEASE`] lease, then the file's `[hosts.NAME.zenoh]` keys over those.
    pub fn config(&self) -> Result<zenoh::Config, String> {
        let mut config = zenoh::Config::default();
        let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        let set = |config: &mut zenoh::Config, key: &str, value: &str| {
            config
                .insert_json5(key, value)
                .map_err(|e| format!("host `{}`: Zenoh refused `{key}` = {value}: {e}", self.host.name))
        };
        set(&mut config, "mode", "\"peer\"")?;
        set(&mut config, "listen/endpoints", &json(&self.host.listen))?;
        set(&mut config, "connect/endpoints", &json(&self.host.connect))?;
        // (open at once and keep trying the other hosts in the background: with a timeout
        // other than 0 and no exit on failure, Zenoh's peer connectors retry until they connect)
        set(&mut config, "connect/timeout_ms", "-1")?;
        set(&mut config, "connect/exit_on_failure", "false")?;
        set(
            &mut config,
            "connect/retry",
            "{ period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2 }",
        )?;
        set(&mut config, "scouting/multicast/enabled", "false")?;
        set(
            &mut config,
            "transport/link/tx/lease",
            &LEASE.as_millis().to_string(),
        )?;
        for (key, value) in &self.host.zenoh {
            set(&mut config, key, &value.to_string())?;
        }
        Ok(config)
    }

    fn peers_missing(&self) -> Vec<String> {
        let peers = self.shared.peers.lock().unwrap_or_else(|e| e.into_inner());
        peers.iter().filter(|p| !p.up).map(|p| p.name.clone()).collect()
    }

    fn declare(&mut self, session: &zenoh::Session, run: &RunManifest, settings: &str) -> Result<(), String> {
        let zerr = |what: &str| {
            let what = what.to_owned();
            move |e: zenoh::Error| format!("Zenoh: {what}: {e}")
        };
        let boot = clock::boot_id();
        // Who is up: every host's liveliness token (history: those already up).
        let shared = self.shared.clone();
        let own = self.host.name.clone();
        let ns = self.namespace.clone();
        let ours = settings.to_owned();
        let liveliness = session
            .liveliness()
            .declare_subscriber(format!("{}/host/**", self.namespace))
            .history(true)
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let Some(rest) = key.strip_prefix(&format!("{ns}/host/")) else {
                    return;
                };
                let mut parts = rest.split('/');
                let mut next = || parts.next().unwrap_or("");
                let (name, peer_boot, theirs, peer_run) = (next(), next(), next(), next());
                if name == own {
                    return;
                }
                let token = Token {
                    up: sample.kind() == SampleKind::Put,
                    same_machine: peer_boot == boot,
                    same_settings: theirs == ours,
                    run: peer_run,
                };
                peer_changed(&shared, name, &token);
            })
            .wait()
            .map_err(zerr("liveliness subscriber"))?;
        self.held.push(Box::new(liveliness));
        // This host's clock, for the others' offset estimates: answering before this host's
        // token says it is up, since a peer starts its estimate when it sees the token.
        let queryable = session
            .declare_queryable(format!("{}/clock/{}", self.namespace, self.host.name))
            .callback(|query| {
                let now = sarex_stage_runtime::monotonic_ns().to_le_bytes();
                let _ = query.reply(query.key_expr().clone(), now.to_vec()).wait();
            })
            .wait()
            .map_err(zerr("clock queryable"))?;
        self.held.push(Box::new(queryable));
        let boot = clock::boot_id();
        let token = session
            .liveliness()
            .declare_token(format!(
                "{}/host/{}/{boot}/{settings}/{}",
                self.namespace, self.host.name, run.prefix
            ))
            .wait()
            .map_err(zerr("liveliness token"))?;
        self.held.push(Box::new(token));
        // The end of another host's run.
        let shared = self.shared.clone();
        let prefix = format!("{}/end/", self.namespace);
        let end = session
            .declare_subscriber(format!("{}/end/*", self.namespace))
            .callback(move |sample| {
                let host = sample
                    .key_expr()
                    .as_str()
                    .strip_prefix(&prefix)
                    .unwrap_or("?")
                    .to_owned();
                let bytes = sample.payload().to_bytes();
                let said: serde_json::Value = serde_json::from_slice(&bytes).unwrap_or_default();
                let mut peers = shared.peers.lock().unwrap_or_else(|e| e.into_inner());
                if let Some(peer) = peers.iter_mut().find(|p| p.name == host) {
                    peer.ended = true;
                    // (its session may close before its end message is here: that going was
                    // the end, not an outage)
                    if peer.gone_at.take().is_some() {
                        peer.outages.pop();
                    }
                }
                drop(peers);
                let _ = shared.events.send(LinkEvent::Ended {
                    host,
                    outcome: said["outcome"].as_str().unwrap_or("?").to_owned(),
                    success: said["success"].as_bool().unwrap_or(false),
                });
            })
            .wait()
            .map_err(zerr("end subscriber"))?;
        self.held.push(Box::new(end));

        // Received topics: republished here by the callback that delivers them.
        let node = sarex_stage_runtime::relay_node(&run.prefix, "sarex-link-in")
            .map_err(|e| format!("link: no iceoryx2 node for the received topics: {e}"))?;
        let node = Arc::new(node);
        let first_in = self.outbound.len();
        for (index, topic) in self.inbound.iter().enumerate() {
            let inbound = Inbound::open(&node, topic.clone(), first_in + index, &self.shared);
            let subscriber = session
                .declare_subscriber(topic.key.clone())
                .callback(move |sample| {
                    let received_ns = sarex_stage_runtime::monotonic_ns();
                    inbound.take(&sample.payload().to_bytes(), received_ns);
                })
                .wait()
                .map_err(zerr(&format!("subscriber of `{}`", topic.topic)))?;
            self.held.push(Box::new(subscriber));
        }
        // Sent topics: one publisher each.
        let mut publishers = Vec::new();
        for topic in &self.outbound {
            let publisher = session
                .declare_publisher(topic.key.clone())
                .congestion_control(CongestionControl::Block)
                .express(true)
                .wait()
                .map_err(zerr(&format!("publisher of `{}`", topic.topic)))?;
            publishers.push(publisher);
        }
        let (data_out, stats_out): (Vec<_>, Vec<_>) = self
            .outbound
            .iter()
            .cloned()
            .zip(publishers)
            .enumerate()
            .partition(|(_, (t, _))| !t.stats);
        let prefix = run.prefix.clone();
        let shared = self.shared.clone();
        let spawn_error = |e: std::io::Error| format!("cannot start the link's threads: {e}");
        self.threads.push(
            std::thread::Builder::new()
                .name("link-out".into())
                .spawn(move || run_outbound(&prefix, data_out, &shared))
                .map_err(spawn_error)?,
        );
        let prefix = run.prefix.clone();
        let shared = self.shared.clone();
        self.threads.push(
            std::thread::Builder::new()
                .name("link-stats".into())
                .spawn(move || run_stats_out(&prefix, stats_out, &shared))
                .map_err(spawn_error)?,
        );
        Ok(())
    }
}

/// What another host's liveliness token says.
struct Token<'a> {
    /// Put (up) or deleted (gone).
    up: bool,
    /// It has this host's boot id.
    same_machine: bool,
    /// It has this host's [`fingerprint`].
    same_settings: bool,
    /// Its run (the iceoryx2 prefix of that `sarex run`).
    run: &'a str,
}

/// A liveliness change of host `name`; says so once per change. A token of another run than
/// the one up is a new run of the host: up while the old one's token is still held (its lease
/// not yet out), or back after the old one went; a replaced run's token, going later or
/// delivered again, says nothing of the host.
fn peer_changed(shared: &Arc<Shared>, name: &str, token: &Token) {
    let mut peers = shared.peers.lock().unwrap_or_else(|e| e.into_inner());
    let Some(peer) = peers.iter_mut().find(|p| p.name == name) else {
        return;
    };
    let (put, same_machine, same_settings) = (token.up, token.same_machine, token.same_settings);
    let another_run = peer.run.as_deref().is_some_and(|r| r != token.run);
    if peer.replaced.iter().any(|r| r == token.run) || (!put && another_run) {
        return; // (a run that has been replaced)
    }
    let now = Instant::now();
    if put
        && let Some(old) = peer.run.replace(token.run.to_owned())
        && another_run
    {
        peer.replaced.push(old);
    }
    if put && !same_settings && !peer.differs {
        peer.differs = true;
        let _ = shared.events.send(LinkEvent::Note(format!(
            "host `{name}` runs this pipeline with other settings (its --seed, --set or file differ): the hosts would not run one episode"
        )));
    }
    let note = match (put, peer.up) {
        (true, false) => {
            peer.up = true;
            let back = peer.gone_at.take().map(|gone| {
                let lasted = now.duration_since(gone).as_secs_f64();
                if let Some(o) = peer.outages.last_mut() {
                    o.lasted_s = Some(lasted);
                    o.new_run = another_run;
                }
                lasted
            });
            let first = !std::mem::replace(&mut peer.seen, true);
            if !same_machine && peer.clock.is_none() {
                clock::estimate_later(shared.clone(), name.to_owned());
            } else if same_machine {
                peer.clock = Some(sarex_pipeline::launch::PeerClock {
                    host: name.to_owned(),
                    same_machine: true,
                    offset_ns: 0,
                    round_trip_ns: 0,
                });
            }
            match (first, back) {
                (_, Some(lasted)) if another_run => {
                    Some(format!("host `{name}` is back after {lasted:.1} s, {NEW_RUN}"))
                }
                (_, Some(lasted)) => Some(format!("host `{name}` is back after {lasted:.1} s")),
                (true, None) => Some(format!("host `{name}` is up")),
                _ => None,
            }
        }
        (true, true) if another_run => {
            peer.outages.push(sarex_pipeline::launch::Outage {
                host: name.to_owned(),
                from_s: now.duration_since(shared.started).as_secs_f64(),
                lasted_s: Some(0.0),
                new_run: true,
            });
            Some(format!("host `{name}` has started again, {NEW_RUN}"))
        }
        (false, true) if peer.ended => {
            peer.up = false;
            None
        }
        (false, true) => {
            peer.up = false;
            peer.gone_at = Some(now);
            peer.outages.push(sarex_pipeline::launch::Outage {
                host: name.to_owned(),
                from_s: now.duration_since(shared.started).as_secs_f64(),
                lasted_s: None,
                new_run: false,
            });
            Some(format!(
                "host `{name}` is gone (its link closed or went quiet for {:.1} s): the stages here keep running; its topics resume when it is back",
                LEASE.as_secs_f64()
            ))
        }
        _ => None,
    };
    drop(peers);
    if put {
        // (a publisher that started again starts its link sequence again)
        counters::restart_from(shared, name);
    }
    if let Some(note) = note {
        let _ = shared.events.send(LinkEvent::Note(note));
    }
}

/// What the note of a host's new run says.
const NEW_RUN: &str = "as a new run: its stages start afresh (a source's frames from 0), the stages here keep what they hold from its last run; start this host's run again too for an episode afresh on every host";

impl HostLink for ZenohLink {
    fn open(
        &mut self,
        run: &RunManifest,
        pipeline: &Pipeline,
        wait: Duration,
        interrupted: &dyn Fn() -> bool,
    ) -> Result<(), String> {
        let config = self.config()?;
        if let Ok(layout) = std::env::var(RUNTIME_ENV) {
            check_runtime_layout(&layout)?;
        }
        let session = zenoh::open(config).wait().map_err(|e| {
            format!(
                "host `{}`: cannot open its Zenoh session (listen {:?}, connect {:?}): {e}",
                self.host.name, self.host.listen, self.host.connect
            )
        })?;
        let _ = self.shared.session.set(session.clone());
        self.declare(&session, run, &fingerprint(pipeline, run.seed))?;
        self.session = Some(session);
        let until = Instant::now() + wait;
        loop {
            let differing: Vec<String> = {
                let peers = self.shared.peers.lock().unwrap_or_else(|e| e.into_inner());
                peers
                    .iter()
                    .filter(|p| p.differs)
                    .map(|p| format!("`{}`", p.name))
                    .collect()
            };
            if !differing.is_empty() {
                return Err(format!(
                    "host {} runs pipeline `{}` with other settings than host `{}` (a different --seed, --set or file): give every host the same",
                    differing.join(", "),
                    pipeline.name,
                    self.host.name
                ));
            }
            let missing = self.peers_missing();
            if missing.is_empty() {
                return Ok(());
            }
            let names = || {
                missing
                    .iter()
                    .map(|m| format!("`{m}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            if interrupted() {
                return Err(format!("interrupted while waiting for host {}", names()));
            }
            if Instant::now() >= until {
                return Err(format!(
                    "host {} did not come up within {:.1} s (--wait-for-hosts); host `{}` listens on {:?} and connects to {:?}",
                    names(),
                    wait.as_secs_f64(),
                    self.host.name,
                    self.host.listen,
                    self.host.connect
                ));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn poll(&mut self) -> Vec<LinkEvent> {
        let events: Vec<LinkEvent> = self.events.try_iter().collect();
        // (a host that ended its run and closed its session in the same breath is not gone)
        let ended: Vec<String> = events
            .iter()
            .filter_map(|e| match e {
                LinkEvent::Ended { host, .. } => Some(format!("host `{host}` is gone")),
                LinkEvent::Note(_) => None,
            })
            .collect();
        events
            .into_iter()
            .filter(|e| !matches!(e, LinkEvent::Note(n) if ended.iter().any(|gone| n.starts_with(gone))))
            .collect()
    }

    fn status_lines(&self) -> Vec<String> {
        let counters = self.shared.counters.lock().unwrap_or_else(|e| e.into_inner());
        let mut last = self.last_status.lock().unwrap_or_else(|e| e.into_inner());
        let now = Instant::now();
        let period = now.duration_since(last.0).as_secs_f64().max(1e-3);
        let topics = self.outbound.iter().chain(&self.inbound);
        let mut lines = Vec::new();
        for (i, (topic, c)) in topics.zip(counters.iter()).enumerate() {
            let rate = (c.samples - last.1[i]) as f64 / period;
            last.1[i] = c.samples;
            if topic.stats {
                continue;
            }
            lines.push(c.status_line(&topic.topic, &topic.peer, rate));
        }
        *last = (now, std::mem::take(&mut last.1));
        lines
    }

    fn end_run(&mut self, outcome: &str, success: bool) {
        let Some(session) = &self.session else { return };
        let said = serde_json::json!({ "outcome": outcome, "success": success }).to_string();
        let _ = session
            .put(format!("{}/end/{}", self.namespace, self.host.name), said)
            .congestion_control(CongestionControl::Block)
            // (sent now, not batched: ahead of the session's close, which the others see too)
            .express(true)
            .wait();
    }

    fn close(&mut self) -> LinkReport {
        self.shared.stop.store(true, Ordering::SeqCst);
        self.held.clear();
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
        if let Some(session) = self.session.take() {
            let _ = session.close().wait();
        }
        let counters = self.shared.counters.lock().unwrap_or_else(|e| e.into_inner());
        let peers = self.shared.peers.lock().unwrap_or_else(|e| e.into_inner());
        let topics = self.outbound.iter().chain(&self.inbound);
        LinkReport {
            host: self.host.name.clone(),
            topics: topics
                .zip(counters.iter())
                .filter(|(t, _)| !t.stats)
                .map(|(t, c)| c.report(&t.topic, &t.peer))
                .collect(),
            outages: peers.iter().flat_map(|p| p.outages.iter().cloned()).collect(),
            clocks: peers.iter().filter_map(|p| p.clock.clone()).collect(),
        }
    }
}

impl Drop for ZenohLink {
    fn drop(&mut self) {
        if self.session.is_some() || !self.threads.is_empty() {
            self.close();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The workstation's view of the robot's liveliness tokens: the old run going and a new
    /// one coming is an outage with a new run; a new run up while the old run's token is still
    /// held is said at once and the old token's going later is not an outage; the same run
    /// gone and back (a partition) is an outage of the same run.
    #[test]
    fn a_new_run_of_a_host_is_told_from_the_same_run_back() {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../pipelines/two-hosts.toml");
        let pipeline = sarex_pipeline::load(std::path::Path::new(file)).unwrap();
        let link = ZenohLink::new(&pipeline, "workstation").unwrap();
        let token = |up: bool, run: &'static str| Token {
            up,
            same_machine: true,
            same_settings: true,
            run,
        };
        let notes = || -> Vec<String> {
            link.events
                .try_iter()
                .filter_map(|e| match e {
                    LinkEvent::Note(n) => Some(n),
                    LinkEvent::Ended { .. } => None,
                })
                .collect()
        };
        let outages = || link.shared.peers.lock().unwrap()[0].outages.clone();
        peer_changed(&link.shared, "robot", &token(true, "sx1_1_"));
        assert_eq!(notes(), ["host `robot` is up"]);
        // A partition: the same run gone and back.
        peer_changed(&link.shared, "robot", &token(false, "sx1_1_"));
        peer_changed(&link.shared, "robot", &token(true, "sx1_1_"));
        let said = notes();
        assert!(said[0].starts_with("host `robot` is gone"), "{said:?}");
        assert!(
            said[1].starts_with("host `robot` is back after") && !said[1].contains("new run"),
            "{said:?}"
        );
        assert!(!outages()[0].new_run);
        // Killed, and a new run after its lease ran out.
        peer_changed(&link.shared, "robot", &token(false, "sx1_1_"));
        peer_changed(&link.shared, "robot", &token(true, "sx2_7_"));
        let said = notes();
        assert!(
            said[1].contains("as a new run: its stages start afresh"),
            "{said:?}"
        );
        assert!(outages()[1].new_run && outages()[1].lasted_s.is_some());
        // A new run while the last one's token is still held, which goes later.
        peer_changed(&link.shared, "robot", &token(true, "sx3_9_"));
        assert_eq!(notes().len(), 1);
        peer_changed(&link.shared, "robot", &token(false, "sx2_7_"));
        assert!(notes().is_empty(), "the replaced run's going is not the host's");
        // (nor the replaced runs' tokens delivered again)
        peer_changed(&link.shared, "robot", &token(true, "sx1_1_"));
        peer_changed(&link.shared, "robot", &token(true, "sx2_7_"));
        assert!(notes().is_empty(), "the replaced runs' tokens again");
        let all = outages();
        assert_eq!(all.len(), 3);
        assert!(all[2].new_run && all[2].lasted_s == Some(0.0));
        assert!(link.shared.peers.lock().unwrap()[0].up);
        let report = LinkReport {
            outages: all,
            ..LinkReport::default()
        };
        let summary = report.to_string();
        assert!(summary.contains("host `robot` was gone"), "{summary}");
        assert!(summary.contains("and came back as a new run"), "{summary}");
        assert!(
            summary.contains("host `robot` started again as a new run"),
            "{summary}"
        );
    }

    #[test]
    fn zenohs_documented_layouts_are_read_and_malformed_ones_are_placed() {
        check_runtime_layout("()").unwrap();
        // (the example in `zenoh-runtime`'s documentation)
        check_runtime_layout(
            "(rx: (handover: app), acc: (handover: app), app: (worker_threads: 2), tx: (max_blocking_threads: 1))",
        )
        .unwrap();
        let e = check_runtime_layout("(rx: (worker_threads: two))").unwrap_err();
        assert!(e.starts_with("ZENOH_RUNTIME = "), "{e}");
        assert!(e.contains("line 1, column 22"), "{e}");
        for unknown in [
            "(gpu: (worker_threads: 1))",
            "(rx: (handover: gpu))",
            "(rx: (threads: 1))",
        ] {
            let e = check_runtime_layout(unknown).unwrap_err();
            assert!(e.contains("Zenoh cannot read it"), "{unknown}: {e}");
        }
    }
}
