//! `sarex bench record`: what the recorder sustains, and what recording costs the pipeline.
//!
//! **Throughput.** A publisher thread with its own iceoryx2 node (a stage `Runtime` and
//! `Output`, exactly what a stage uses: loan, copy the used part in, send, notify) publishes
//! samples of one payload type under a private prefix; `sarex_record::recorder::Recorder`
//! records them into a file in `--dir`. The publisher makes its [`VARIANTS`] payloads before
//! the clock starts, so the making of content is not what is measured. A thread rather than a
//! process: the shared-memory path (another node's publisher, the tap's subscriber and
//! listener, the writer thread) is the same, and on a two-core machine the three threads
//! compete for the same cores either way. Attempts of about 2 s search for the fastest rate at
//! which the recorder loses no sample (no sequence gap, `RecordReport::lost() == 0`; see
//! [`measure`]): every reported figure is a loss-free one. The rate is messages (and
//! encoded bytes) over the time from the first publish until the file is finished (fsync
//! included), less the recorder's fixed [`SETTLE`] wait. Beside each, in the same run and to
//! the same directory, the same bytes written from memory by the MCAP writer alone and as
//! plain file writes: the ceiling the file system sets.
//!
//! **Latency.** The policy stage's end-to-end latency (sensor frame → action published, its
//! summary's `latency_ms`) with and without `--record`, runs alternating, same seed.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarex_attach::{RecordHook, RecordingChoice};
use sarex_ipc_types::SampleHeader;
use sarex_record::codec::{self, Recordable};
use sarex_record::recorder::{RecordOptions, Recorder, SETTLE};
use sarex_record::write::{Compression, Provenance, RecordingWriter, Topic};
use sarex_stage_runtime::{Output, Runtime, StageConfig, Stamp, monotonic_ns};

use crate::cli::{BenchArgs, RecordPart, RecordPayload};

/// Runs the parts asked for (both by default) and prints markdown tables.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.repeats > 0, "--repeats must be at least 1");
    let base = args.dir.clone().unwrap_or_else(std::env::temp_dir);
    let dir = base.join(format!("sarex-bench-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let prefix = format!("sxb{}_", std::process::id());
    let parts = if args.parts.is_empty() {
        vec![RecordPart::Throughput, RecordPart::Latency]
    } else {
        args.parts.clone()
    };
    let scale = if args.quick { Scale::Quick } else { Scale::Full };
    let mut result = Ok(());
    if parts.contains(&RecordPart::Throughput) {
        result = throughput(&dir, &prefix, &cases(scale, &args.payloads), &compressions(args));
    }
    if result.is_ok() && parts.contains(&RecordPart::Latency) {
        let repeats = if args.quick { 1 } else { args.repeats };
        result = latency(&dir, repeats, scale);
    }
    sarex_stage_runtime::remove_prefixed_entries(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

/// How much to measure: the figures, or only that the machinery works (`--quick`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scale {
    Full,
    Quick,
}

/// Distinct payloads a publisher cycles through: enough that a compressor's window (zstd's
/// is at most 8 MiB at the levels used) never holds two copies of a megabyte sample.
const VARIANTS: usize = 16;

/// One payload to publish.
struct Case {
    /// What it is, for the table.
    label: &'static str,
    /// Its type name.
    type_name: &'static str,
    /// Samples of an unpaced attempt (about 2 s at the target rate; a paced one
    /// publishes about 2 s worth, at least 300).
    count: usize,
    /// The recorded encoding of each variant (header and payload): what the publisher
    /// decodes its payloads from, what the writer-alone baselines write, and the size.
    encoded: Arc<Vec<Vec<u8>>>,
    /// The publisher thread's body (see [`publish_with`]).
    publish: fn(&Publish) -> anyhow::Result<()>,
}

impl Case {
    fn new<P: Recordable>(label: &'static str, count: usize, make: fn(&mut P, usize)) -> Case {
        let encoded = (0..VARIANTS)
            .map(|v| {
                let mut payload = sarex_ipc_types::boxed_default::<P>();
                make(&mut payload, v);
                let mut bytes = Vec::new();
                let _ = codec::encode(&SampleHeader::default(), &*payload, &mut bytes);
                bytes
            })
            .collect();
        Case {
            label,
            type_name: P::TYPE_NAME,
            count,
            encoded: Arc::new(encoded),
            publish: publish_with::<P>,
        }
    }

    /// Encoded size of one sample (bytes; the variants differ in content only).
    fn size(&self) -> usize {
        self.encoded.first().map_or(0, Vec::len)
    }
}

/// What a publisher thread is told: publish `count` samples on `bench.<output>` of
/// `prefix`, paced at `rate` Hz (None: as fast as it can), once `go` arrives.
struct Publish {
    /// The encodings of the payloads to cycle through.
    variants: Arc<Vec<Vec<u8>>>,
    prefix: String,
    run_dir: PathBuf,
    output: String,
    count: usize,
    rate: Option<f64>,
    ready: crossbeam_channel::Sender<()>,
    go: crossbeam_channel::Receiver<()>,
}

/// The publisher: a runtime (node) and an output of `P`, as a stage has. Its payloads are
/// decoded from the case's encodings before it reports ready, so that what it does per sample
/// is what any publisher of that content must: loan (recycled, for the megabyte payloads),
/// copy the used part in, send and notify. The recorder, not the making of content, is what
/// is measured.
fn publish_with<P: Recordable>(job: &Publish) -> anyhow::Result<()> {
    let variants = job
        .variants
        .iter()
        .map(|bytes| {
            let mut payload = sarex_ipc_types::boxed_default::<P>();
            codec::decode_into(bytes, &mut *payload)?;
            Ok(payload)
        })
        .collect::<Result<Vec<Box<P>>, codec::CodecError>>()?;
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
        let mut loaned = P::loan_to_fill(&out)?;
        loaned.payload_mut().fill(variants[i % variants.len()].wire())?;
        out.send(&mut rt, &stamp, loaned)?;
    }
    Ok(())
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

/// The cases of `payloads` (all for none).
fn cases(scale: Scale, payloads: &[RecordPayload]) -> Vec<Case> {
    use sarex_ipc_types::{ActionCommand, OccupancyMap, ValueGrid};
    // about 2 s each at the targets (0.5 M msg/s small, 1 GB/s at 1 MiB)
    let n = |full: usize| {
        if scale == Scale::Quick {
            (full / 200).max(20)
        } else {
            full
        }
    };
    let all = [
        RecordPayload::Action,
        RecordPayload::Map,
        RecordPayload::GridSmooth,
        RecordPayload::GridRandom,
    ];
    let chosen = if payloads.is_empty() { &all[..] } else { payloads };
    chosen
        .iter()
        .map(|p| match p {
            RecordPayload::Action => Case::new::<ActionCommand>("ActionCommand", n(1_000_000), fill_action),
            RecordPayload::Map => {
                Case::new::<OccupancyMap>("OccupancyMap 100 × 100, room-like", n(100_000), fill_map)
            }
            RecordPayload::GridSmooth => {
                Case::new::<ValueGrid>("ValueGrid 458 × 458, smooth", n(2_000), fill_grid_smooth)
            }
            RecordPayload::GridRandom => {
                Case::new::<ValueGrid>("ValueGrid 458 × 458, random", n(2_000), fill_grid_random)
            }
        })
        .collect()
}

/// One loss-free measurement.
struct Figure {
    messages_per_s: f64,
    mb_per_s: f64,
    file_ratio: f64,
    attempts: usize,
    paced: Option<f64>,
}

/// What one attempt gave.
struct Attempt {
    lost: u64,
    messages: u64,
    bytes: u64,
    seconds: f64,
    file_bytes: u64,
}

/// One attempt: publish `case.count` samples at `rate`, record them.
fn attempt(
    dir: &Path,
    prefix: &str,
    case: &Case,
    compression: Compression,
    rate: Option<f64>,
    n: usize,
) -> anyhow::Result<Attempt> {
    // a paced attempt lasts about 2 s
    let count = rate.map_or(case.count, |r| case.count.min(((2.0 * r) as usize).max(300)));
    let output = format!("out{n}");
    let (ready_tx, ready_rx) = crossbeam_channel::bounded(1);
    let (go_tx, go_rx) = crossbeam_channel::bounded(1);
    let job = Publish {
        variants: case.encoded.clone(),
        prefix: prefix.to_owned(),
        run_dir: dir.to_owned(),
        output: output.clone(),
        count,
        rate,
        ready: ready_tx,
        go: go_rx,
    };
    let publish = case.publish;
    let publisher = std::thread::Builder::new()
        .name("bench-publisher".into())
        .spawn(move || publish(&job))?;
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
    let _ = std::fs::remove_file(&path);
    Ok(Attempt {
        lost: report.lost(),
        messages: report.messages(),
        bytes: report.topics.iter().map(|t| t.bytes).sum(),
        seconds,
        file_bytes: report.file_bytes,
    })
}

/// Attempts per case before giving up.
const ATTEMPTS: usize = 9;

/// The fastest loss-free rate found for `case` with `compression`: an unpaced attempt first;
/// after a loss, paced at 80 % of what the recorder managed (and again lower, by a fifth each
/// time, until none is lost); then between the fastest loss-free and the slowest lossy rate,
/// at their geometric mean, until they are within 10 % or the attempts run out.
fn measure(
    dir: &Path,
    prefix: &str,
    case: &Case,
    compression: Compression,
    n: &mut usize,
) -> anyhow::Result<Option<Figure>> {
    let mut rate: Option<f64> = None;
    let mut best: Option<Figure> = None;
    let mut lossy: Option<f64> = None;
    for attempts in 1..=ATTEMPTS {
        *n += 1;
        let a = attempt(dir, prefix, case, compression, rate, *n)?;
        let achieved = a.messages as f64 / a.seconds;
        eprintln!(
            "  {} ({compression}): paced {}: {} recorded, {} lost, {achieved:.0} msg/s",
            case.label,
            rate.map_or("no".to_owned(), |r| format!("{r:.0} Hz")),
            a.messages,
            a.lost
        );
        if a.lost == 0 {
            if best.as_ref().is_none_or(|b| achieved > b.messages_per_s) {
                best = Some(Figure {
                    messages_per_s: achieved,
                    mb_per_s: a.bytes as f64 / a.seconds / 1e6,
                    file_ratio: a.file_bytes as f64 / a.bytes.max(1) as f64,
                    attempts,
                    paced: rate,
                });
            }
        } else {
            // the recorder could not take more than it did, nor all of what was offered
            let bound = rate.unwrap_or(achieved);
            lossy = Some(lossy.map_or(bound, |l: f64| l.min(bound)));
        }
        let (Some(hi), Some(r)) = (lossy, rate.or(Some(achieved))) else {
            break; // unpaced and loss-free: the publisher is the limit
        };
        rate = Some(match &best {
            Some(b) if hi / b.messages_per_s < 1.1 => break,
            Some(b) => (b.messages_per_s * hi).sqrt(),
            None => 0.8 * r.min(hi),
        });
    }
    Ok(best)
}

/// The baselines, in the same run and to the same directory: the case's encoded messages
/// written from memory (a) as plain file writes of the same bytes, the file system's speed,
/// and (b) through the recorder's own MCAP writer, one thread, no shared memory. Both
/// include the final fsync, as the recorder's figure does. (MB/s of (a), MB/s of (b).)
fn writers_alone(dir: &Path, case: &Case, compression: Compression) -> anyhow::Result<(f64, f64)> {
    let count = case.count;
    let bytes = (0..count)
        .map(|i| case.encoded[i % VARIANTS].len() as f64)
        .sum::<f64>();
    let path = dir.join("alone.bin");
    let start = Instant::now();
    {
        use std::io::Write;
        let mut file = std::io::BufWriter::with_capacity(1 << 20, std::fs::File::create(&path)?);
        for i in 0..count {
            file.write_all(&case.encoded[i % VARIANTS])?;
        }
        file.into_inner().map_err(|e| e.into_error())?.sync_all()?;
    }
    let plain = bytes / start.elapsed().as_secs_f64() / 1e6;
    let topics = [Topic {
        name: "bench.alone".to_owned(),
        type_name: case.type_name.to_owned(),
    }];
    let start = Instant::now();
    let mut writer = RecordingWriter::create(&path, compression, &topics, &Provenance::default())?;
    let t0 = sarex_record::write::realtime_ns();
    for i in 0..count {
        let t = t0 + i as u64 * 1_000;
        writer.write(0, i as u64, t, t, &case.encoded[i % VARIANTS])?;
    }
    writer.finish()?;
    let mcap = bytes / start.elapsed().as_secs_f64() / 1e6;
    let _ = std::fs::remove_file(&path);
    Ok((plain, mcap))
}

/// The compressions `--compressions` names (default: none, zstd, zstd:-3, lz4).
fn compressions(args: &BenchArgs) -> Vec<Compression> {
    if args.compressions.is_empty() {
        vec![
            Compression::None,
            Compression::ZSTD,
            Compression::Zstd { level: -3 },
            Compression::Lz4,
        ]
    } else {
        args.compressions.clone()
    }
}

fn throughput(dir: &Path, prefix: &str, cases: &[Case], compressions: &[Compression]) -> anyhow::Result<()> {
    println!("\n## Recorder throughput (publisher thread → iceoryx2 → Recorder → MCAP file)\n");
    println!("recordings in {} ({})\n", dir.display(), file_system(dir));
    println!(
        "| payload | encoded | compression | recorder msg/s | recorder MB/s | file/encoded | MCAP writer alone MB/s | plain file writes MB/s | recorder / writer alone | attempts |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut n = 0;
    for case in cases {
        for &compression in compressions {
            let (plain, alone) = writers_alone(dir, case, compression)?;
            let figure = measure(dir, prefix, case, compression, &mut n)?;
            let (rate, mb, ratio, versus) = match &figure {
                Some(f) => (
                    format!("{:.0}", f.messages_per_s),
                    format!("{:.0}", f.mb_per_s),
                    format!("{:.2}", f.file_ratio),
                    format!("{:.2}", f.mb_per_s / alone),
                ),
                None => ("lossy".to_owned(), "—".to_owned(), "—".to_owned(), "—".to_owned()),
            };
            let how = match &figure {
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
            println!(
                "| {} | {} B | {compression} | {rate} | {mb} | {ratio} | {alone:.0} | {plain:.0} | {versus} | {how} |",
                case.label,
                case.size(),
            );
        }
    }
    Ok(())
}

/// The file system `dir` is on (its type from /proc/mounts, longest matching mount point).
fn file_system(dir: &Path) -> String {
    let dir = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_owned());
    let mounts = std::fs::read_to_string("/proc/mounts").unwrap_or_default();
    mounts
        .lines()
        .filter_map(|line| {
            let mut fields = line.split_whitespace();
            let (device, point, kind) = (fields.next()?, fields.next()?, fields.next()?);
            dir.starts_with(point)
                .then(|| (point.len(), format!("{kind} on {device}")))
        })
        .max_by_key(|(len, _)| *len)
        .map_or_else(|| "file system unknown".to_owned(), |(_, what)| what)
}

/// End-to-end latency of a pipeline (policy summary, ms): (p50, p99).
fn one_run(
    file: &Path,
    dir: &Path,
    name: &str,
    record: bool,
    max_steps: Option<u64>,
) -> anyhow::Result<(f64, f64)> {
    let pipeline = super::pipeline::load(file, &[])?;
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

fn latency(dir: &Path, repeats: usize, scale: Scale) -> anyhow::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    println!("\n## End-to-end latency with and without recording (policy: sensor frame → action)\n");
    println!(
        "| pipeline | runs each | without: p50 | without: p99 | with --record: p50 | with --record: p99 | p50 ratio | p99 ratio |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let files = match scale {
        Scale::Full => vec![
            ("pipelines/realtime.toml", Some(600)),
            ("pipelines/default.toml", None),
        ],
        Scale::Quick => vec![("pipelines/realtime.toml", Some(30))],
    };
    for (file, max_steps) in files {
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
            let med = super::median(v.clone());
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
