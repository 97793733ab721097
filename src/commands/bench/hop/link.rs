//! `sarex bench hop --zenoh`: one hop bridged between two hosts' runs over the Zenoh link,
//! against the local iceoryx2 hop of the same samples.
//!
//! The path measured is the product's: `pipelines/two-hosts.toml` on two ports of 127.0.0.1,
//! this process as host `workstation` and a child (`sarex bench-peer --transport zenoh`) as
//! host `robot`, each with its own iceoryx2 prefix and its own [`ZenohLink`] — the link a
//! `sarex run --host` opens. Here a stand-in for the value-map stage publishes
//! `valuemap.basis` (`sarex/BasisMaps/v2`, the pipeline's megabyte payload, with its used part
//! sized to each row: 64 B to 4 MiB), paced so that no sample waits for the one before it.
//! The link taps it, sends its recorded encoding over Zenoh (TCP on loopback) and republishes
//! it into the robot's prefix, where the child takes it as the policy would (an event-driven
//! [`Input`] inside [`Runtime::run`]). The same child also takes every sample straight from
//! this host's prefix: the local hop, sample for sample, at the same moment.
//!
//! Both hops are timed one way, from the publisher's send (the last trace hop's `publish_ns`,
//! which the link carries unchanged) to the taker's receive, on the one monotonic clock both
//! processes share.

use std::time::Duration;

use hdrhistogram::Histogram;
use sarex_ipc_types::{BasisMaps, MAX_MAP_SIDE, MAX_TARGETS};
use sarex_link::ZenohLink;
use sarex_pipeline::Pipeline;
use sarex_pipeline::launch::{HostLink, RunManifest};
use sarex_stage_runtime::{Flow, Input, Output, Runtime, RuntimeError, StageConfig, Stamp, monotonic_ns};

use super::{PEER_TIMEOUT, Peer, STOP, say_ready};
use crate::cli::{BenchArgs, BenchPeerArgs, HopMode, HopTransport};

/// The host this process plays, publishing the topic.
const PUBLISHER_HOST: &str = "workstation";
/// The host the child plays, taking it.
const TAKER_HOST: &str = "robot";
/// The stage whose output is bridged, and the output.
const STAGE: &str = "valuemap";
const OUTPUT: &str = "basis";
/// The stage and input that take it on the other host.
const TAKER: &str = "policy";
const TAKER_INPUT: &str = "basis";
/// How long each host waits for the other at the start.
const WAIT_FOR_PEER: Duration = Duration::from_secs(20);
/// After both links are up: time for the Zenoh subscription to reach the publisher.
const SETTLE: Duration = Duration::from_millis(500);

/// The pipeline whose link is measured, with its hosts on `ports` (robot, workstation).
fn two_hosts(ports: (u16, u16)) -> anyhow::Result<Pipeline> {
    let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/two-hosts.toml");
    let mut pipeline = crate::commands::bench::pipeline::load(&file, &[])?;
    for host in &mut pipeline.hosts {
        match host.name.as_str() {
            TAKER_HOST => {
                host.listen = vec![format!("tcp/127.0.0.1:{}", ports.0)];
                host.connect.clear();
            }
            PUBLISHER_HOST => {
                host.listen = vec![format!("tcp/127.0.0.1:{}", ports.1)];
                host.connect = vec![format!("tcp/127.0.0.1:{}", ports.0)];
            }
            other => anyhow::bail!("{}: unexpected host `{other}`", file.display()),
        }
    }
    anyhow::ensure!(
        pipeline
            .crossings()
            .iter()
            .any(|c| c.topic == format!("{STAGE}.{OUTPUT}")
                && c.from_host == PUBLISHER_HOST
                && c.to_hosts.iter().any(|h| h == TAKER_HOST)),
        "{}: `{STAGE}.{OUTPUT}` no longer crosses from `{PUBLISHER_HOST}` to `{TAKER_HOST}`",
        file.display()
    );
    Ok(pipeline)
}

/// Two free TCP ports of 127.0.0.1 (bound, then released for Zenoh to take).
fn free_ports() -> anyhow::Result<(u16, u16)> {
    let a = std::net::TcpListener::bind("127.0.0.1:0")?;
    let b = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok((a.local_addr()?.port(), b.local_addr()?.port()))
}

/// The used part of a basis sample near `bytes`: (side, rows) of a square map of `side`²
/// cells with `rows` feature rows (its encoding is ~48 B + 2 B per cell for the occupancy
/// and looks + 4 B per cell and row).
fn shape(bytes: usize) -> (u32, u16) {
    let mut best = (1u32, 1u16, usize::MAX);
    for rows in 1..=MAX_TARGETS as u16 {
        for side in 1..=MAX_MAP_SIDE as u32 {
            let cells = (side * side) as usize;
            let size = 48 + cells * (2 + 4 * usize::from(rows));
            let off = size.abs_diff(bytes);
            if off < best.2 {
                best = (side, rows, off);
            }
        }
    }
    (best.0, best.1)
}

/// How many samples a row sends, and how far apart: far enough that one has been taken on the
/// other host before the next is sent (a 4 MiB sample takes a few ms on loopback).
fn pacing(bytes: usize, quick: bool) -> (u64, Duration) {
    let gap = Duration::from_micros((2_000 + bytes as u64 / 200).min(30_000));
    if quick {
        // (a quick run checks the machinery, often on a loaded machine: samples far enough
        // apart that a taker off the CPU for a while still finds each in its queue)
        return (30, gap.max(QUICK_GAP));
    }
    ((8_000_000 / gap.as_micros() as u64).clamp(300, 3_000), gap)
}

/// The least gap between two samples of a `--quick` row: with [`TAKER_QUEUE`] samples queued,
/// a taker may be off the CPU for 80 ms without losing one.
const QUICK_GAP: Duration = Duration::from_millis(10);

/// The taker's queue: the deepest a stage input takes.
const TAKER_QUEUE: usize = 8;

/// Samples sent before timing starts (the links' start, the first allocations).
fn warmup(count: u64) -> u64 {
    (count / 10).max(10)
}

/// One hop's one-way latency, as the child measured it.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
struct HopFigures {
    samples: u64,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
}

impl HopFigures {
    fn of(histogram: &Histogram<u64>) -> HopFigures {
        let us = |q: f64| histogram.value_at_quantile(q) as f64 / 1e3;
        HopFigures {
            samples: histogram.len(),
            p50_us: us(0.5),
            p99_us: us(0.99),
            max_us: histogram.max() as f64 / 1e3,
        }
    }
}

/// What the child says at the end of a row.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct PeerSaid {
    local: HopFigures,
    bridged: HopFigures,
    /// The receiving link's own figures (every sample, the warm-up's too), p50 µs: from the
    /// publisher's send to Zenoh's delivery here, and to the republication here.
    link_delivered_p50_us: Option<f64>,
    link_republished_p50_us: Option<f64>,
}

/// One row of the table.
#[derive(Debug, serde::Serialize)]
struct Row {
    size: usize,
    /// The encoded sample the link carries (its header and the used part of the payload).
    encoded_bytes: usize,
    sent: u64,
    gap_ms: f64,
    local: HopFigures,
    bridged: HopFigures,
    link_delivered_p50_us: Option<f64>,
    link_republished_p50_us: Option<f64>,
    lost_on_link: u64,
}

/// Runs the bridged-hop table over `sizes` (event-driven takers, as the stages are).
pub fn run(args: &BenchArgs, sizes: &[usize]) -> anyhow::Result<()> {
    let prefix = sarex_pipeline::launch::unique_prefix();
    let peer_prefix = sarex_pipeline::launch::unique_prefix();
    let dir = std::env::temp_dir().join(format!("sarex-bench-link-{prefix}"));
    std::fs::create_dir_all(&dir)?;
    let _resources = (
        super::RunResources {
            prefix: prefix.clone(),
            dir: dir.clone(),
        },
        super::RunResources {
            prefix: peer_prefix.clone(),
            dir: dir.join("peer"),
        },
    );
    println!(
        "\n## One hop across hosts: `{STAGE}.{OUTPUT}` bridged over the Zenoh link (TCP, loopback) against the local iceoryx2 hop, one way, µs{}\n",
        if args.quick {
            " — QUICK: too few samples to mean anything"
        } else {
            ""
        }
    );
    println!(
        "| size | encoded sample | samples (gap) | local hop p50 / p99 / max | bridged hop p50 / p99 / max | bridged/local p50 / p99 | bridged p50: Zenoh delivered / republished / taken | lost on the link |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for &size in sizes {
        let row = measure(size, args.quick, &prefix, &peer_prefix, &dir)?;
        let f = |h: HopFigures| format!("{:.1} / {:.1} / {:.0}", h.p50_us, h.p99_us, h.max_us);
        let us = |v: Option<f64>| v.map_or_else(|| "?".to_owned(), |v| format!("{v:.1}"));
        println!(
            "| {} | {} B | {} ({:.1} ms) | {} | {} | {:.2}× / {:.2}× | {} / {} / {:.1} | {} |",
            super::size_name(size),
            row.encoded_bytes,
            row.sent,
            row.gap_ms,
            f(row.local),
            f(row.bridged),
            row.bridged.p50_us / row.local.p50_us,
            row.bridged.p99_us / row.local.p99_us,
            us(row.link_delivered_p50_us),
            us(row.link_republished_p50_us),
            row.bridged.p50_us,
            row.lost_on_link
        );
        rows.push(row);
    }
    println!(
        "\nboth hops of a row are the same samples: the taker reads each from this host's prefix (local) and from its own, where the link republished it (bridged); the bridged p50 split: from the send to Zenoh's delivery on the taking host (the tap, the encoding, Zenoh), to the link's republication there (the decoding, the validation and the send, in the Zenoh callback that delivered it), to the taker's receive (the receiving link's own histograms, every sample)"
    );
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "hop_zenoh": rows, "prefixes": [prefix, peer_prefix] })
        );
    }
    Ok(())
}

/// One row: a fresh pair of links and a fresh child.
fn measure(
    size: usize,
    quick: bool,
    prefix: &str,
    peer_prefix: &str,
    dir: &std::path::Path,
) -> anyhow::Result<Row> {
    let ports = free_ports()?;
    let pipeline = two_hosts(ports)?;
    let stage = pipeline
        .stage(STAGE)
        .ok_or_else(|| anyhow::anyhow!("no stage `{STAGE}`"))?;
    let mut rt = Runtime::new(StageConfig::new(
        STAGE,
        stage.index as u32,
        prefix,
        dir.to_path_buf(),
    ))?;
    let mut output = Output::<BasisMaps>::create(&mut rt, OUTPUT)?;
    let run = RunManifest::for_host(&pipeline, prefix, dir, pipeline.seed, Some(PUBLISHER_HOST));
    let mut link = ZenohLink::new(&pipeline, PUBLISHER_HOST).map_err(anyhow::Error::msg)?;
    let (side, rows) = shape(size);
    let (count, gap) = pacing(size, quick);
    let mut peer = Peer::spawn_with(
        HopTransport::Zenoh,
        HopMode::Event,
        size,
        peer_prefix,
        &dir.join("peer"),
        &[
            "--local-prefix".into(),
            prefix.into(),
            "--ports".into(),
            format!("{},{}", ports.0, ports.1),
            "--timed-from".into(),
            warmup(count).to_string(),
        ],
    )?;
    link.open(&run, &pipeline, WAIT_FOR_PEER, &|| false)
        .map_err(|e| anyhow::anyhow!("the bench's link: {e}"))?;
    peer.ready_within(WAIT_FOR_PEER + PEER_TIMEOUT)?;
    std::thread::sleep(SETTLE);
    let mut encoded_bytes = 0;
    let send = |rt: &mut Runtime,
                output: &mut Output<BasisMaps>,
                frame: u64,
                encoded: &mut usize|
     -> anyhow::Result<()> {
        let mut loaned = output.loan_recycled()?;
        let basis = loaned.payload_mut();
        fill(basis, side, rows, frame);
        if *encoded == 0 {
            let mut bytes = Vec::new();
            sarex_record::codec::encode(&sarex_ipc_types::SampleHeader::default(), &*basis, &mut bytes)?;
            *encoded = bytes.len();
        }
        output.send(rt, &Stamp::origin(frame, monotonic_ns()), loaned)?;
        Ok(())
    };
    let mut next = std::time::Instant::now();
    for frame in 0..count {
        send(&mut rt, &mut output, frame, &mut encoded_bytes)?;
        next += gap;
        std::thread::sleep(next.saturating_duration_since(std::time::Instant::now()));
        anyhow::ensure!(!peer.exited(), "the bench peer exited during the run");
    }
    send(&mut rt, &mut output, STOP, &mut encoded_bytes)?;
    let said: PeerSaid = match peer.line_within(3 * PEER_TIMEOUT) {
        Some(line) => {
            serde_json::from_str(&line).map_err(|e| anyhow::anyhow!("the bench peer said `{line}`: {e}"))?
        }
        None => anyhow::bail!("the bench peer said nothing after the last sample"),
    };
    peer.finish()?;
    let report = link.close();
    let lost_on_link = report
        .topics
        .iter()
        .map(|t| t.lost_on_link + t.lost_before_link + t.malformed)
        .sum();
    let timed = count - warmup(count);
    anyhow::ensure!(
        said.local.samples == timed && said.bridged.samples == timed,
        "of {timed} timed samples the taker got {} locally and {} over the link",
        said.local.samples,
        said.bridged.samples
    );
    Ok(Row {
        size,
        encoded_bytes,
        sent: timed,
        gap_ms: gap.as_secs_f64() * 1e3,
        local: said.local,
        bridged: said.bridged,
        link_delivered_p50_us: said.link_delivered_p50_us,
        link_republished_p50_us: said.link_republished_p50_us,
        lost_on_link,
    })
}

/// Writes a valid basis sample of `side`² cells and `rows` value maps (every used entry).
fn fill(basis: &mut BasisMaps, side: u32, rows: u16, frame: u64) {
    let cells = (side * side) as usize;
    basis.width = side;
    basis.height = side;
    basis.num_values = rows;
    basis.num_explore = 0;
    basis.num_costmaps = 0;
    basis.num_absent = 0;
    basis.episode_done = 0;
    basis.targets = [0; MAX_TARGETS];
    basis.in_house = [1.0; MAX_TARGETS];
    basis.blocked[..cells].fill(0);
    basis.looked[..cells].fill(0);
    let value = (frame % 100) as f32 / 100.0;
    for row in &mut basis.features[..usize::from(rows)] {
        row[..cells].fill(value);
    }
}

/// `sarex bench-peer --transport zenoh`: host `robot` of a row, taking every sample both from
/// the publisher's prefix (`--local-prefix`) and from its own, where its link republishes it;
/// prints both hops' figures as one JSON line after the stop sample.
pub fn peer(args: &BenchPeerArgs) -> anyhow::Result<()> {
    let local_prefix = args
        .local_prefix
        .clone()
        .ok_or_else(|| anyhow::anyhow!("--transport zenoh needs --local-prefix"))?;
    let ports = match args.ports.as_slice() {
        [a, b] => (*a, *b),
        _ => anyhow::bail!("--transport zenoh needs --ports ROBOT,WORKSTATION"),
    };
    let pipeline = two_hosts(ports)?;
    std::fs::create_dir_all(&args.path)?;
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let taker = |prefix: String, name: &'static str| {
        let (dir, ready, timed_from) = (args.path.clone(), ready_tx.clone(), args.timed_from);
        std::thread::spawn(move || take(&prefix, name, &dir, timed_from, &ready))
    };
    let local = taker(local_prefix, "probe");
    let bridged = taker(args.prefix.clone(), TAKER);
    drop(ready_tx);
    for _ in 0..2 {
        ready_rx
            .recv_timeout(PEER_TIMEOUT)
            .map_err(|_| anyhow::anyhow!("a taker did not start"))??;
    }
    let run = RunManifest::for_host(
        &pipeline,
        &args.prefix,
        &args.path,
        pipeline.seed,
        Some(TAKER_HOST),
    );
    let mut link = ZenohLink::new(&pipeline, TAKER_HOST).map_err(anyhow::Error::msg)?;
    link.open(&run, &pipeline, WAIT_FOR_PEER, &|| false)
        .map_err(|e| anyhow::anyhow!("the peer's link: {e}"))?;
    say_ready();
    let join = |h: std::thread::JoinHandle<anyhow::Result<Histogram<u64>>>| {
        h.join().map_err(|_| anyhow::anyhow!("a taker panicked"))?
    };
    let (local, bridged) = (join(local)?, join(bridged)?);
    let report = link.close();
    let topic = report
        .topics
        .iter()
        .find(|t| t.topic == format!("{STAGE}.{OUTPUT}"));
    let p50 = |q: Option<[u64; 3]>| q.map(|[p50, _, _]| p50 as f64 / 1e3);
    println!(
        "{}",
        serde_json::to_string(&PeerSaid {
            local: HopFigures::of(&local),
            bridged: HopFigures::of(&bridged),
            link_delivered_p50_us: p50(topic.and_then(|t| t.delivered_latency_ns)),
            link_republished_p50_us: p50(topic.and_then(|t| t.added_latency_ns)),
        })?
    );
    Ok(())
}

/// Takes `valuemap.basis` on `prefix` as stage `name` until the stop sample; the one-way
/// latency of every sample from frame `timed_from` on.
fn take(
    prefix: &str,
    name: &str,
    dir: &std::path::Path,
    timed_from: u64,
    ready: &std::sync::mpsc::Sender<anyhow::Result<()>>,
) -> anyhow::Result<Histogram<u64>> {
    let service = format!("{STAGE}.{OUTPUT}");
    let opened = (|| -> anyhow::Result<(Runtime, Input<BasisMaps>)> {
        let config = StageConfig::new(name, 4, prefix, dir.to_path_buf()).with_input(
            TAKER_INPUT,
            &service,
            TAKER_QUEUE,
        );
        let mut rt = Runtime::new(config)?;
        let input = Input::<BasisMaps>::open(&mut rt, TAKER_INPUT)?;
        Ok((rt, input))
    })();
    let (mut rt, mut input) = match opened {
        Ok(opened) => {
            let _ = ready.send(Ok(()));
            opened
        }
        Err(e) => {
            let said = anyhow::anyhow!("{e}");
            let _ = ready.send(Err(e));
            return Err(said);
        }
    };
    let mut histogram = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
    let mut last_ns = monotonic_ns();
    rt.run(Duration::from_millis(100), |rt| {
        while let Some(sample) = input.receive(rt)? {
            let header = sample.header();
            if header.frame == STOP {
                return Ok(Flow::Stop);
            }
            last_ns = sample.receive_ns;
            let sent_ns = header
                .trace()
                .last()
                .map_or(header.origin_ns, |hop| hop.publish_ns);
            if header.frame >= timed_from {
                histogram.saturating_record(sample.receive_ns.saturating_sub(sent_ns).max(1));
            }
        }
        if monotonic_ns().saturating_sub(last_ns) > (3 * PEER_TIMEOUT).as_nanos() as u64 {
            return Err(RuntimeError::Stage(format!(
                "no `{service}` sample for {:?}: is `sarex bench hop` gone?",
                3 * PEER_TIMEOUT
            )));
        }
        Ok(Flow::Continue)
    })?;
    Ok(histogram)
}
