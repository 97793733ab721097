//! `sarex bench record`: what the recorder sustains, and what recording costs the pipeline.
//!
//! **Throughput.** A publisher thread with its own iceoryx2 node (a stage `Runtime` and
//! `Output`, exactly what a stage uses: loan, fill in place, send, notify) publishes N samples
//! of one payload type under a private prefix; `sarex_record::recorder::Recorder` records them
//! into a temporary file. A thread rather than a process: the shared-memory path (another
//! node's publisher, the tap's subscriber and listener, the writer thread) is the same, and
//! on a two-core machine the three threads compete for the same cores either way. The first
//! attempt publishes as fast as the publisher can; while the recorder reports lost samples
//! (sequence gaps) the next attempt is paced at 80 % of the rate the recorder achieved, then at
//! half the previous pace, so
//! every reported figure is a loss-free one (`RecordReport::lost() == 0`). The rate is
//! messages (and encoded bytes) over the time from the first publish until the file is
//! finished, less the recorder's fixed [`SETTLE`] wait.
//!
//! **Latency.** The policy stage's end-to-end latency (sensor frame → action published, its
//! summary's `latency_ms`) with and without `--record`, runs alternating, same seed.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarex_record::codec::{self, Recordable};
use sarex_record::recorder::{RecordOptions, Recorder, SETTLE};
use sarex_record::write::{Compression, Provenance, Topic};
use sarex_stage_runtime::{Output, Runtime, StageConfig, Stamp, monotonic_ns};

use crate::cli::BenchArgs;
use sarex_attach::{RecordHook, RecordingChoice};

/// Runs both parts and prints markdown tables.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.repeats > 0, "--repeats must be at least 1");
    let dir = std::env::temp_dir().join(format!("sarex-bench-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let prefix = format!("sxb{}_", std::process::id());
    let result = throughput(&dir, &prefix).and_then(|()| latency(&dir, args.repeats));
    sarex_stage_runtime::remove_prefixed_entries(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

/// One payload to publish.
struct Case {
    /// What it is, for the table.
    label: &'static str,
    /// Samples of an unpaced attempt (a paced one publishes about 2 s worth, at least 300).
    count: usize,
    /// The publisher thread's body (see [`publish_with`]).
    publish: fn(&Publish) -> anyhow::Result<()>,
    /// Its type name.
    type_name: &'static str,
    /// Encoded size of one sample (bytes).
    encoded: usize,
}

/// What a publisher thread is told: publish `count` samples on `bench.<output>` of
/// `prefix`, paced at `rate` Hz (None: as fast as it can), once `go` arrives.
struct Publish {
    prefix: String,
    run_dir: PathBuf,
    output: String,
    count: usize,
    rate: Option<f64>,
    ready: crossbeam_channel::Sender<()>,
    go: crossbeam_channel::Receiver<()>,
}

/// The publisher: a runtime (node) and an output of `P`, `count` samples filled by `fill`.
fn publish_with<P: Recordable>(job: &Publish, fill: impl Fn(&mut P, usize)) -> anyhow::Result<()> {
    let config = StageConfig::new("bench", 0, &job.prefix, job.run_dir.clone());
    let mut rt = Runtime::new(config)?;
    let mut out = Output::<P>::create(&mut rt, &job.output)?;
    let _ = job.ready.send(());
    job.go.recv().context("the recorder did not start")?;
    let start = Instant::now();
    for i in 0..job.count {
        if let Some(rate) = job.rate {
            let due = start + Duration::from_secs_f64(i as f64 / rate);
            if let Some(ahead) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(ahead);
            }
        }
        let stamp = Stamp::origin(i as u64, monotonic_ns());
        let mut loaned = out.loan()?;
        fill(loaned.payload_mut(), i);
        out.send(&mut rt, &stamp, loaned)?;
    }
    Ok(())
}

/// The encoded size of a sample filled by `fill`.
fn encoded_size<P: Recordable>(fill: impl Fn(&mut P, usize)) -> usize {
    let mut payload = sarex_ipc_types::boxed_default::<P>();
    fill(&mut payload, 0);
    let mut bytes = Vec::new();
    let _ = codec::encode(&sarex_ipc_types::SampleHeader::default(), &*payload, &mut bytes);
    bytes.len()
}

const MAP_SIDE: u32 = 100;
const GRID_SIDE: u32 = 458;

fn fill_action(a: &mut sarex_ipc_types::ActionCommand, i: usize) {
    a.action = (i % 4) as u8;
    a.num_targets = 2;
    a.targets[..2].copy_from_slice(&[3, 11]);
    a.expected_value = (i as f32 * 0.01).sin();
    a.sweeps = 20 + (i % 7) as u32;
}

/// A room-like occupancy map: free inside, walls round the edge and a few interior walls,
/// unknown beyond a frontier that moves with `i`.
fn fill_map(m: &mut sarex_ipc_types::OccupancyMap, i: usize) {
    m.width = MAP_SIDE;
    m.height = MAP_SIDE;
    m.resolution_m = 0.125;
    let side = MAP_SIDE as usize;
    for (s, cell) in m.cells[..side * side].iter_mut().enumerate() {
        let (r, c) = (s / side, s % side);
        *cell = if r == 0 || c == 0 || r == side - 1 || c == side - 1 || (c == 40 && r % 30 > 5) {
            sarex_ipc_types::CELL_OCCUPIED
        } else if c > 30 + i % 60 {
            sarex_ipc_types::CELL_UNKNOWN
        } else {
            sarex_ipc_types::CELL_FREE
        };
    }
}

/// A smooth value field (a sum of Gaussian bumps that drift with `i`) and the greedy policy
/// towards its maximum: what value iteration gives, as far as the compressor is concerned.
fn fill_grid_smooth(g: &mut sarex_ipc_types::ValueGrid, i: usize) {
    g.width = GRID_SIDE;
    g.height = GRID_SIDE;
    let side = GRID_SIDE as usize;
    let (gx, gy) = (100.0 + (i % 50) as f32, 300.0);
    for s in 0..side * side {
        let (r, c) = ((s / side) as f32, (s % side) as f32);
        let d2 = (c - gx).powi(2) + (r - gy).powi(2);
        g.values[s] = 10.0 * (-d2 / 20_000.0).exp()
            + 2.0 * (-((c - 350.0).powi(2) + (r - 80.0).powi(2)) / 5_000.0).exp();
        g.policy[s] = if (c - gx).abs() > (r - gy).abs() {
            if c < gx { 3 } else { 2 }
        } else if r < gy {
            1
        } else {
            0
        };
    }
}

/// Random values and actions: the compressor's worst case.
fn fill_grid_random(g: &mut sarex_ipc_types::ValueGrid, i: usize) {
    g.width = GRID_SIDE;
    g.height = GRID_SIDE;
    let cells = (GRID_SIDE * GRID_SIDE) as usize;
    let mut rng = ChaCha8Rng::seed_from_u64(i as u64);
    for v in &mut g.values[..cells] {
        *v = rng.random_range(-1.0..1.0);
    }
    for a in &mut g.policy[..cells] {
        *a = rng.random_range(0..4);
    }
}

fn cases() -> Vec<Case> {
    use sarex_ipc_types::{ActionCommand, OccupancyMap, ValueGrid};
    vec![
        Case {
            label: "ActionCommand",
            count: 60_000,
            publish: |j| publish_with::<ActionCommand>(j, fill_action),
            type_name: ActionCommand::TYPE_NAME,
            encoded: encoded_size::<ActionCommand>(fill_action),
        },
        Case {
            label: "OccupancyMap 100 × 100, room-like",
            count: 8_000,
            publish: |j| publish_with::<OccupancyMap>(j, fill_map),
            type_name: OccupancyMap::TYPE_NAME,
            encoded: encoded_size::<OccupancyMap>(fill_map),
        },
        Case {
            label: "ValueGrid 458 × 458, smooth",
            count: 150,
            publish: |j| publish_with::<ValueGrid>(j, fill_grid_smooth),
            type_name: ValueGrid::TYPE_NAME,
            encoded: encoded_size::<ValueGrid>(fill_grid_smooth),
        },
        Case {
            label: "ValueGrid 458 × 458, random",
            count: 150,
            publish: |j| publish_with::<ValueGrid>(j, fill_grid_random),
            type_name: ValueGrid::TYPE_NAME,
            encoded: encoded_size::<ValueGrid>(fill_grid_random),
        },
    ]
}

/// One loss-free measurement.
struct Figure {
    messages_per_s: f64,
    mb_per_s: f64,
    file_ratio: f64,
    attempts: usize,
    paced: Option<f64>,
}

/// One attempt: publish `case.count` samples at `rate`, record them; (lost, messages, bytes,
/// seconds, file bytes).
fn attempt(
    dir: &Path,
    prefix: &str,
    case: &Case,
    compression: Compression,
    rate: Option<f64>,
    n: usize,
) -> anyhow::Result<(u64, u64, u64, f64, u64)> {
    // a paced attempt lasts about 2 s
    let count = rate.map_or(case.count, |r| case.count.min(((2.0 * r) as usize).max(300)));
    let output = format!("out{n}");
    let (ready_tx, ready_rx) = crossbeam_channel::bounded(1);
    let (go_tx, go_rx) = crossbeam_channel::bounded(1);
    let job = Publish {
        prefix: prefix.to_owned(),
        run_dir: dir.to_owned(),
        output: output.clone(),
        count,
        rate,
        ready: ready_tx,
        go: go_rx,
    };
    let publish = case.publish;
    let publisher = std::thread::spawn(move || publish(&job));
    if ready_rx.recv_timeout(Duration::from_secs(30)).is_err() {
        drop(go_tx);
        return Err(publisher
            .join()
            .map_err(|_| anyhow::anyhow!("the publisher panicked"))?
            .err()
            .unwrap_or_else(|| anyhow::anyhow!("the publisher did not start")));
    }
    let path = dir.join(format!("bench{n}.mcap"));
    let recorder = Recorder::start(RecordOptions {
        prefix: prefix.to_owned(),
        topics: vec![Topic {
            name: format!("bench.{output}"),
            type_name: case.type_name.to_owned(),
        }],
        path: path.clone(),
        compression,
        provenance: Provenance::default(),
        foxglove: false,
        from_start: true,
    });
    let recorder = match recorder {
        Ok(r) => r,
        Err(e) => {
            drop(go_tx);
            let _ = publisher.join();
            return Err(e.into());
        }
    };
    let start = Instant::now();
    let _ = go_tx.send(());
    let published = publisher
        .join()
        .map_err(|_| anyhow::anyhow!("the publisher panicked"))?;
    // Let the tap take what is queued before stopping: until all are taken, or none more
    // arrive for 50 ms (a lost sample never comes).
    let (mut taken, mut since) = (recorder.messages(), Instant::now());
    while taken < count as u64 && since.elapsed() < Duration::from_millis(50) {
        std::thread::sleep(Duration::from_millis(1));
        if recorder.messages() > taken {
            (taken, since) = (recorder.messages(), Instant::now());
        }
    }
    let report = recorder.stop()?;
    let seconds = (start.elapsed().saturating_sub(SETTLE)).as_secs_f64();
    published?;
    let bytes = report.topics.iter().map(|t| t.bytes).sum();
    let _ = std::fs::remove_file(&path);
    Ok((
        report.lost(),
        report.messages(),
        bytes,
        seconds,
        report.file_bytes,
    ))
}

/// Attempts per case before giving up.
const ATTEMPTS: usize = 9;

/// The fastest loss-free rate found for `case` with `compression`.
fn measure(
    dir: &Path,
    prefix: &str,
    case: &Case,
    compression: Compression,
    n: &mut usize,
) -> anyhow::Result<Option<Figure>> {
    let mut rate = None;
    for attempts in 1..=ATTEMPTS {
        *n += 1;
        let (lost, messages, bytes, seconds, file) = attempt(dir, prefix, case, compression, rate, *n)?;
        let achieved = messages as f64 / seconds;
        eprintln!(
            "  {} ({compression:?}): paced {}: {messages} recorded, {lost} lost, {achieved:.0} msg/s",
            case.label,
            rate.map_or("no".to_owned(), |r| format!("{r:.0} Hz"))
        );
        if lost == 0 {
            return Ok(Some(Figure {
                messages_per_s: achieved,
                mb_per_s: bytes as f64 / seconds / 1e6,
                file_ratio: file as f64 / bytes.max(1) as f64,
                attempts,
                paced: rate,
            }));
        }
        // Losses at a rate the recorder sustains on average are bursts the tap did not drain
        // in time (the queue holds 8 samples): halve the rate.
        let next = 0.8 * achieved;
        rate = Some(rate.map_or(next, |r: f64| next.min(0.5 * r)));
    }
    Ok(None)
}

fn throughput(dir: &Path, prefix: &str) -> anyhow::Result<()> {
    println!("\n## Recorder throughput (publisher thread → iceoryx2 → Recorder → MCAP file)\n");
    println!(
        "| payload | encoded size | zstd msg/s | zstd MB/s | file/encoded | no compression msg/s | no compression MB/s | attempts (zstd, none) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut n = 0;
    for case in cases() {
        let zstd = measure(dir, prefix, &case, Compression::Zstd, &mut n)?;
        let none = measure(dir, prefix, &case, Compression::None, &mut n)?;
        let cells = |f: &Option<Figure>| match f {
            Some(f) => (format!("{:.0}", f.messages_per_s), format!("{:.1}", f.mb_per_s)),
            None => ("lossy".to_owned(), "—".to_owned()),
        };
        let how = |f: &Option<Figure>| match f {
            Some(Figure {
                attempts,
                paced: None,
                ..
            }) => format!("{attempts} (unpaced)"),
            Some(Figure {
                attempts,
                paced: Some(r),
                ..
            }) => format!("{attempts} (paced {r:.0} Hz)"),
            None => format!("{ATTEMPTS}, all lossy"),
        };
        let (zm, zb) = cells(&zstd);
        let (nm, nb) = cells(&none);
        println!(
            "| {} | {} B | {zm} | {zb} | {} | {nm} | {nb} | {}, {} |",
            case.label,
            case.encoded,
            zstd.as_ref()
                .map_or("—".to_owned(), |f| format!("{:.2}", f.file_ratio)),
            how(&zstd),
            how(&none)
        );
    }
    Ok(())
}

/// End-to-end latency of a pipeline (policy summary, ms): (p50, p99).
fn one_run(
    file: &Path,
    dir: &Path,
    name: &str,
    record: bool,
    max_steps: Option<u64>,
) -> anyhow::Result<(f64, f64)> {
    let pipeline = sarex_pipeline::load(file).map_err(|d| anyhow::anyhow!("{}", d.render(false)))?;
    let mut options = sarex_pipeline::LaunchOptions::new(std::env::current_exe()?);
    options.status = sarex_pipeline::StatusMode::Quiet;
    let run_dir = dir.join(name);
    options.run_dir = Some(run_dir.clone());
    options.max_steps = max_steps;
    let report = if record {
        let choice = RecordingChoice::default();
        let path = dir.join(format!("{name}.mcap"));
        let mut hook = RecordHook::new(&choice, &path);
        let report = sarex_pipeline::launch_with(&pipeline, &options, &mut hook)?;
        let recording = hook.report.context("the recorder did not report")??;
        anyhow::ensure!(
            recording.lost() == 0,
            "the recording lost {} samples",
            recording.lost()
        );
        let _ = std::fs::remove_file(&path);
        report
    } else {
        sarex_pipeline::launch(&pipeline, &options)?
    };
    anyhow::ensure!(report.outcome.is_success(), "the run ended: {}", report.outcome);
    let policy: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("policy.summary.json"))?)?;
    let _ = std::fs::remove_dir_all(&run_dir);
    let ms = |q: &str| policy["latency_ms"][q].as_f64().unwrap_or(f64::NAN);
    Ok((ms("p50"), ms("p99")))
}

fn latency(dir: &Path, repeats: usize) -> anyhow::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    println!("\n## End-to-end latency with and without recording (policy: sensor frame → action)\n");
    println!(
        "| pipeline | runs each | without: p50 | without: p99 | with --record: p50 | with --record: p99 | p50 ratio | p99 ratio |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (file, max_steps) in [
        ("pipelines/realtime.toml", Some(600)),
        ("pipelines/default.toml", None),
    ] {
        let mut without = Vec::new();
        let mut with = Vec::new();
        for i in 0..repeats {
            without.push(one_run(
                &root.join(file),
                dir,
                &format!("plain{i}"),
                false,
                max_steps,
            )?);
            with.push(one_run(
                &root.join(file),
                dir,
                &format!("rec{i}"),
                true,
                max_steps,
            )?);
        }
        let range = |xs: &[(f64, f64)], p99: bool| {
            let v: Vec<f64> = xs.iter().map(|x| if p99 { x.1 } else { x.0 }).collect();
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let med = super::bench::median(v.clone());
            (med, format!("{med:.2} ms ({lo:.2}–{hi:.2})"))
        };
        let (a50, t50) = range(&without, false);
        let (a99, t99) = range(&without, true);
        let (b50, r50) = range(&with, false);
        let (b99, r99) = range(&with, true);
        println!(
            "| `{file}`{} | {repeats} | {t50} | {t99} | {r50} | {r99} | {:.2}× | {:.2}× |",
            max_steps.map_or(String::new(), |s| format!(" ({s} steps)")),
            b50 / a50,
            b99 / a99
        );
    }
    println!("\n(medians over the runs, range in parentheses; runs alternate without/with, same seed)");
    Ok(())
}
