//! `sarex bench hop`: the latency of one hop between two processes, for three transports side
//! by side in one run, and the cost of the header stamping a sarex output adds to a send.
//!
//! Each measurement is a ping-pong between this process and a child (`sarex bench-peer`,
//! started from [`std::env::current_exe`]) that echoes every sample; the one-way latency is
//! half the round trip, timed here from before the ping's loan (or encode) to the receipt of
//! its echo. The transports:
//!
//! - **bare**: an iceoryx2 publisher/subscriber pair per direction, no user header, and for
//!   the event-driven mode an event service per direction whose listener sits in a WaitSet;
//! - **sarex**: the same through [`sarex_stage_runtime`]: `Output::loan`/`send` (header
//!   stamping, notify, counters) and `Input::receive` (sequence check, `Validate`), driven by
//!   `Runtime::run` on both sides — the loop a stage runs;
//! - **uds**: a Unix stream socket carrying length-prefixed bincode frames of
//!   `{ sequence, data: Vec<u8> }`; the peer decodes and re-encodes each echo.
//!
//! Payloads are loaned in place and only their first and last 8 bytes (the sequence number,
//! twice) are written and checked on each side: [`Blob`] leaves the rest of its memory
//! uninitialised, as a stage that overwrites a frame would. A UDS frame is encoded and decoded
//! whole, which is inherent to that route.
//!
//! Every iceoryx2 service of a run lives under one per-run prefix, removed at the end (also on
//! error); each child is killed on every exit path.

mod ipc;
#[cfg(feature = "zenoh")]
mod link;
mod local;
mod modes;
mod uds;

use std::io::BufRead;
use std::mem::MaybeUninit;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use iceoryx2::prelude::{PlacementDefault, ZeroCopySend};
use sarex_ipc_types::{PayloadError, SampleHeader, TraceHop, Validate};

use crate::cli::{BenchArgs, BenchPeerArgs, HopMode, HopTransport};

/// Payload sizes measured, bytes.
pub const SIZES: [usize; 5] = [64, 4 << 10, 64 << 10, 1 << 20, 4 << 20];

/// The sequence number that tells a peer to stop.
const STOP: u64 = u64::MAX;

/// How long a peer may take to answer (to start, or to echo) before the run fails.
const PEER_TIMEOUT: Duration = Duration::from_secs(10);

/// A fixed-size payload of `N + 16` bytes: the sequence number at both ends and `N` bytes in
/// between that nobody initialises (so loaning it in place costs the same at every size).
#[derive(ZeroCopySend, PlacementDefault)]
#[repr(C)]
#[type_name("sarex/bench/Blob/v1")]
pub struct Blob<const N: usize> {
    /// The sequence number (first 8 bytes).
    pub sequence: u64,
    /// The body, left as it is in the loaned memory.
    pub data: [MaybeUninit<u8>; N],
    /// The sequence number again (last 8 bytes), so both ends of the payload are touched.
    pub last: u64,
}

impl<const N: usize> Blob<N> {
    /// Writes `sequence` into the first and last 8 bytes.
    pub fn fill(&mut self, sequence: u64) {
        self.sequence = sequence;
        self.last = sequence;
    }
}

impl<const N: usize> std::fmt::Debug for Blob<N> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Blob<{}>#{}", N + 16, self.sequence)
    }
}

impl<const N: usize> Validate for Blob<N> {
    fn validate(&self) -> Result<(), PayloadError> {
        if self.last != self.sequence {
            return Err(PayloadError::Invalid {
                field: "last",
                what: "differs from `sequence` (a torn sample)",
            });
        }
        Ok(())
    }
}

/// Calls the generic function `$f::<N>($args)` for the [`Blob`] of `$size` bytes.
macro_rules! with_blob {
    ($size:expr, $f:ident ( $($arg:expr),* $(,)? )) => {
        match $size {
            64 => $f::<{ 64 - 16 }>($($arg),*),
            4096 => $f::<{ 4096 - 16 }>($($arg),*),
            65536 => $f::<{ 65536 - 16 }>($($arg),*),
            1048576 => $f::<{ 1048576 - 16 }>($($arg),*),
            4194304 => $f::<{ 4194304 - 16 }>($($arg),*),
            other => anyhow::bail!("no payload type of {other} bytes (sizes: {:?})", $crate::commands::bench::hop::SIZES),
        }
    };
}

/// Round trips, timed after a warm-up, into an HDR histogram of nanoseconds.
pub struct Recorder {
    histogram: Histogram<u64>,
    warmup: u64,
    seen: u64,
}

impl Recorder {
    fn new(warmup: u64) -> Recorder {
        Recorder {
            histogram: Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds"),
            warmup,
            seen: 0,
        }
    }

    /// Records one round trip (ignored during the warm-up).
    pub fn record(&mut self, round_trip: Duration) {
        self.seen += 1;
        if self.seen > self.warmup {
            self.histogram
                .saturating_record(round_trip.as_nanos().max(1) as u64);
        }
    }

    /// Adds another measurement's timed round trips.
    fn merge(&mut self, other: &Recorder) {
        // (same bounds and precision: adding cannot fail)
        let _ = self.histogram.add(&other.histogram);
    }

    /// One-way latency (half the round trip) at quantile `q`, microseconds.
    fn one_way_us(&self, q: f64) -> f64 {
        self.histogram.value_at_quantile(q) as f64 / 2e3
    }

    /// The modes of the round trips ([`modes::modes`]).
    fn modes(&self) -> modes::Modes {
        modes::modes(&self.histogram)
    }
}

/// One-way microseconds per round-trip nanosecond, for [`modes::Modes::describe`].
const ROUND_TRIP_NS_PER_ONE_WAY_US: f64 = 2e3;

/// How many round trips one measurement makes: warm-up, then timed.
#[derive(Debug, Clone, Copy)]
pub struct Rounds {
    /// Untimed round trips first.
    pub warmup: u64,
    /// Timed round trips.
    pub timed: u64,
}

impl Rounds {
    fn total(self) -> u64 {
        self.warmup + self.timed
    }

    fn recorder(self) -> Recorder {
        Recorder::new(self.warmup)
    }

    /// Round trips for `transport` at `size` in `mode`: iceoryx2 costs the same at every
    /// size, ~1 µs busy-polling and ~70 µs event-driven, so a busy row affords 10⁶ round
    /// trips (the p99 of each of its 20 blocks then rests on 500 of them); a UDS round trip
    /// grows with the size (bounded so a full run stays near a minute).
    fn choose(transport: HopTransport, mode: HopMode, size: usize, quick: bool) -> Rounds {
        if quick {
            return Rounds { warmup: 5, timed: 20 };
        }
        let timed = match (transport, mode) {
            (HopTransport::Bare | HopTransport::Sarex, HopMode::Busy) => 1_000_000,
            (HopTransport::Bare | HopTransport::Sarex, HopMode::Event) => 50_000,
            (HopTransport::Uds, _) => (200_000_000 / size as u64).clamp(40, 50_000),
            // (paced, not a ping-pong: `link::pacing` decides)
            (HopTransport::Zenoh, _) => 0,
        };
        Rounds {
            warmup: (timed / 10).max(10),
            timed,
        }
    }
}

/// A peer process, killed (if still running) and reaped when dropped.
pub struct Peer {
    child: Child,
    lines: std::sync::mpsc::Receiver<String>,
}

impl Peer {
    /// Starts `sarex bench-peer` for one measurement; `path` is its socket or run directory.
    fn spawn(
        transport: HopTransport,
        mode: HopMode,
        size: usize,
        prefix: &str,
        path: &std::path::Path,
    ) -> anyhow::Result<Peer> {
        Self::spawn_with(transport, mode, size, prefix, path, &[])
    }

    /// [`Peer::spawn`] with more arguments.
    fn spawn_with(
        transport: HopTransport,
        mode: HopMode,
        size: usize,
        prefix: &str,
        path: &std::path::Path,
        more: &[String],
    ) -> anyhow::Result<Peer> {
        let transport = match transport {
            HopTransport::Bare => "bare",
            HopTransport::Sarex => "sarex",
            HopTransport::Uds => "uds",
            HopTransport::Zenoh => "zenoh",
        };
        let mut child = Command::new(std::env::current_exe()?)
            .arg("bench-peer")
            .args(["--transport", transport, "--mode", mode_name(mode)])
            .args(["--size", &size.to_string(), "--prefix", prefix])
            .arg("--path")
            .arg(path)
            .args(more)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()?;
        let stdout = child.stdout.take().expect("piped stdout");
        let (send, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if send.send(line).is_err() {
                    break;
                }
            }
        });
        Ok(Peer { child, lines })
    }

    /// Waits for the peer's `ready` line (its ports exist).
    fn ready(&mut self) -> anyhow::Result<()> {
        self.ready_within(PEER_TIMEOUT)
    }

    /// [`Peer::ready`], waiting up to `timeout`.
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
    fn ready_within(&mut self, timeout: Duration) -> anyhow::Result<()> {
        match self.lines.recv_timeout(timeout) {
            Ok(line) if line == "ready" => Ok(()),
            Ok(line) => anyhow::bail!("bench peer said `{line}` instead of `ready`"),
            Err(_) => {
                let status = self.child.try_wait()?;
                anyhow::bail!("bench peer did not get ready (exit status: {status:?})")
            }
        }
    }

    /// The peer's next line of output, if it says one within `timeout`.
    #[cfg_attr(not(feature = "zenoh"), allow(dead_code))]
    fn line_within(&mut self, timeout: Duration) -> Option<String> {
        self.lines.recv_timeout(timeout).ok()
    }

    /// Whether the peer has exited.
    fn exited(&mut self) -> bool {
        self.child.try_wait().ok().flatten().is_some()
    }

    /// Waits for the peer to exit by itself after the stop sample; an error if it fails.
    fn finish(mut self) -> anyhow::Result<()> {
        let deadline = Instant::now() + PEER_TIMEOUT;
        loop {
            if let Some(status) = self.child.try_wait()? {
                anyhow::ensure!(status.success(), "bench peer failed: {status}");
                return Ok(());
            }
            anyhow::ensure!(Instant::now() < deadline, "bench peer did not stop");
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

/// Removes the run's iceoryx2 entries and its directory when dropped (also on error).
struct RunResources {
    prefix: String,
    dir: PathBuf,
}

impl Drop for RunResources {
    fn drop(&mut self) {
        sarex_stage_runtime::remove_prefixed_entries(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Where one measurement happens.
pub struct Setup<'a> {
    /// The run's iceoryx2 prefix.
    pub prefix: &'a str,
    /// The run's directory (sockets, pid and summary files).
    pub dir: &'a std::path::Path,
    /// Busy-polling or event-driven.
    pub mode: HopMode,
    /// Round trips.
    pub rounds: Rounds,
}

/// A name unique to one measurement of a run: `"{what}-{bytes}-{mode}"` (node, service,
/// stage and socket names; both sides derive it from the same arguments).
pub fn measurement_name(what: &str, size: usize, mode: HopMode) -> String {
    format!("{what}-{size}-{}", mode_name(mode))
}

fn mode_name(mode: HopMode) -> &'static str {
    match mode {
        HopMode::Busy => "busy",
        HopMode::Event => "event",
    }
}

/// p50 and p99 of one-way latency, microseconds.
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct Latency {
    p50_us: f64,
    p99_us: f64,
}

impl Latency {
    fn of(recorder: &Recorder) -> Latency {
        Latency {
            p50_us: recorder.one_way_us(0.5),
            p99_us: recorder.one_way_us(0.99),
        }
    }

    /// This latency over `base`, at p50 and at p99.
    fn over(self, base: Latency) -> (f64, f64) {
        (self.p50_us / base.p50_us, self.p99_us / base.p99_us)
    }
}

/// A ratio of two latencies at p50 and at p99.
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct Ratio {
    p50: f64,
    p99: f64,
}

#[derive(Debug, serde::Serialize)]
struct Row {
    /// Which run of the suite (from 1).
    run: usize,
    size: usize,
    mode: &'static str,
    bare: Latency,
    sarex: Latency,
    /// Median over the interleaved block pairs of sarex/bare.
    sarex_over_bare_paired: Ratio,
    uds: Latency,
    /// Event-driven rows: how the round trips fall into the VM's two wake-up modes.
    bare_wakeups: Option<modes::Modes>,
    sarex_wakeups: Option<modes::Modes>,
}

/// What issue 15 asks of a sarex hop against bare iceoryx2, as paired ratios in every run.
const TARGET_P50: f64 = 1.2;
const TARGET_P99: f64 = 1.5;

/// One row of one run, with its pooled round trips (for the modes over all runs).
struct Measured {
    row: Row,
    bare: Recorder,
    sarex: Recorder,
}

/// In how many alternating blocks the bare and the sarex hop of a row are measured, so that
/// both see the same states of this VM (whose busy-polling latency flips between two levels
/// over seconds) and their ratio compares like with like. Busy-polling rows, whose round
/// trips are short, alternate more often.
pub const fn blocks(mode: HopMode) -> u64 {
    match mode {
        HopMode::Busy => 20,
        HopMode::Event => 8,
    }
}

/// The bare and the sarex hop of one row: both pooled over all blocks, and the ratio
/// sarex/bare within each adjacent pair of blocks (measured one after the other).
struct Interleaved {
    bare: Recorder,
    sarex: Recorder,
    /// Per block pair: (sarex/bare at p50, sarex/bare at p99).
    pair_ratios: Vec<(f64, f64)>,
}

impl Interleaved {
    /// The median over block pairs of the sarex/bare ratio at p50 and at p99: a pair whose
    /// two blocks landed in different states of the VM is an outlier here, where it would
    /// bias the pooled ratio.
    fn paired_ratio(&self) -> Ratio {
        let (p50, p99): (Vec<f64>, Vec<f64>) = self.pair_ratios.iter().copied().unzip();
        Ratio {
            p50: super::median(p50),
            p99: super::median(p99),
        }
    }
}

/// The bare and the sarex hop at `size`, measured in [`blocks`] alternating blocks.
fn interleaved<'a>(
    size: usize,
    mode: HopMode,
    setup: &dyn Fn(HopTransport) -> Setup<'a>,
) -> anyhow::Result<Interleaved> {
    let blocks = blocks(mode);
    let block = |transport| -> anyhow::Result<Recorder> {
        let mut block = setup(transport);
        block.rounds = Rounds {
            warmup: (block.rounds.warmup / blocks).max(5),
            timed: (block.rounds.timed / blocks).max(5),
        };
        measure(transport, size, &block)
    };
    let mut bare = block(HopTransport::Bare)?;
    let mut sarex = block(HopTransport::Sarex)?;
    let mut pair_ratios = vec![Latency::of(&sarex).over(Latency::of(&bare))];
    for _ in 1..blocks {
        let (b, x) = (block(HopTransport::Bare)?, block(HopTransport::Sarex)?);
        pair_ratios.push(Latency::of(&x).over(Latency::of(&b)));
        bare.merge(&b);
        sarex.merge(&x);
    }
    Ok(Interleaved {
        bare,
        sarex,
        pair_ratios,
    })
}

fn measure(transport: HopTransport, size: usize, setup: &Setup) -> anyhow::Result<Recorder> {
    match transport {
        HopTransport::Bare => with_blob!(size, bare_initiator(size, setup)),
        HopTransport::Sarex => with_blob!(size, sarex_initiator(size, setup)),
        HopTransport::Uds => uds::initiator(size, setup),
        HopTransport::Zenoh => anyhow::bail!("the Zenoh hop is measured by `sarex bench hop --zenoh`"),
    }
}

fn bare_initiator<const N: usize>(size: usize, setup: &Setup) -> anyhow::Result<Recorder> {
    ipc::bare_initiator::<N>(size, setup)
}

fn sarex_initiator<const N: usize>(size: usize, setup: &Setup) -> anyhow::Result<Recorder> {
    ipc::sarex_initiator::<N>(size, setup)
}

/// `sarex bench-peer`: the echoing side of one measurement.
pub fn peer(args: &BenchPeerArgs) -> anyhow::Result<()> {
    match args.transport {
        HopTransport::Bare => with_blob!(args.size, bare_peer(args)),
        HopTransport::Sarex => with_blob!(args.size, sarex_peer(args)),
        HopTransport::Uds => uds::peer(args),
        #[cfg(feature = "zenoh")]
        HopTransport::Zenoh => link::peer(args),
        #[cfg(not(feature = "zenoh"))]
        HopTransport::Zenoh => anyhow::bail!("this sarex was built without the `zenoh` feature"),
    }
}

fn bare_peer<const N: usize>(args: &BenchPeerArgs) -> anyhow::Result<()> {
    ipc::bare_peer::<N>(args)
}

fn sarex_peer<const N: usize>(args: &BenchPeerArgs) -> anyhow::Result<()> {
    ipc::sarex_peer::<N>(args)
}

/// An iceoryx2 error as the benchmark reports it: `iceoryx2: {what}: {error}`.
fn ice<E: std::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> anyhow::Error {
    move |e| anyhow::anyhow!("iceoryx2: {what}: {e:?}")
}

/// Tells the parent the peer's ports exist.
fn say_ready() {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "ready");
    let _ = out.flush();
}

/// Runs the suite (every size and mode, or those `args` selects) and prints its tables.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let (quick, json) = (args.quick, args.json);
    if let Some(size) = args.sizes.iter().find(|s| !SIZES.contains(s)) {
        anyhow::bail!("--sizes: no payload of {size} bytes is measured (sizes: {SIZES:?})");
    }
    let sizes: Vec<usize> = SIZES
        .into_iter()
        .filter(|s| args.sizes.is_empty() || args.sizes.contains(s))
        .collect();
    let modes: Vec<HopMode> = [HopMode::Busy, HopMode::Event]
        .into_iter()
        .filter(|m| args.modes.is_empty() || args.modes.contains(m))
        .collect();
    if args.zenoh {
        #[cfg(feature = "zenoh")]
        return link::run(args, &sizes);
        #[cfg(not(feature = "zenoh"))]
        anyhow::bail!("--zenoh: this sarex was built without the `zenoh` feature");
    }
    let prefix = sarex_pipeline::launch::unique_prefix();
    let dir = std::env::temp_dir().join(format!("sarex-bench-hop-{prefix}"));
    std::fs::create_dir_all(&dir)?;
    let resources = RunResources {
        prefix: prefix.clone(),
        dir: dir.clone(),
    };
    let stamping = stamping(if quick { 10_000 } else { 5_000_000 })?;
    println!("\n## Stamping: what `Output::send` adds to a send, per hop\n");
    println!("| what | ns per hop |");
    println!("|---|---|");
    println!(
        "| header copy + `push_hop` + one monotonic clock read (the stamping) | {:.1} |",
        stamping.stamp_ns
    );
    println!("| of which the clock read alone | {:.1} |", stamping.clock_ns);
    println!(
        "| a stage's whole bookkeeping: the stamping + the receive clock read (a stage that starts at once reads no start time) | {:.1} |",
        stamping.hop_ns
    );

    let local = local::measure(if quick { 1_000 } else { 500_000 }, &prefix, &dir)?;
    println!(
        "\n## One hop inside one process: a send and its receive, ns (median of 5 × alternating runs; 64 B)\n"
    );
    println!(
        "| bare iceoryx2, default service settings | bare, sarex's service settings | sarex hop | sarex − bare | sarex − bare with sarex's settings |"
    );
    println!("|---|---|---|---|---|");
    println!(
        "| {:.0} | {:.0} | {:.0} | {:.0} | {:.0} |",
        local.bare_ns,
        local.bare_sarex_settings_ns,
        local.sarex_ns,
        local.sarex_ns - local.bare_ns,
        local.sarex_ns - local.bare_sarex_settings_ns
    );

    let runs = if quick { 1 } else { args.runs.max(1) };
    let mut all: Vec<Vec<Measured>> = Vec::new();
    for run in 1..=runs {
        all.push(suite_run(run, runs, &sizes, &modes, quick, &prefix, &dir)?);
    }
    print_verdict(&all);
    drop(resources);
    let left = sarex_stage_runtime::prefixed_entries(&prefix);
    if !left.is_empty() {
        println!(
            "\nwarning: {} entries with prefix {prefix} could not be removed",
            left.len()
        );
    }
    if json {
        let rows: Vec<&Row> = all.iter().flatten().map(|m| &m.row).collect();
        let doc = serde_json::json!({ "stamping_ns": stamping, "local_hop_ns": local, "hop": rows, "prefix": prefix });
        println!("{doc}");
    }
    Ok(())
}

/// One run of the two-process suite: a row per size and mode, printed as it is measured.
fn suite_run(
    run: usize,
    runs: usize,
    sizes: &[usize],
    modes: &[HopMode],
    quick: bool,
    prefix: &str,
    dir: &std::path::Path,
) -> anyhow::Result<Vec<Measured>> {
    println!(
        "\n## One hop between two processes, run {run} of {runs}: one-way latency = round trip / 2, p50 / p99 (µs){}\n",
        if quick {
            " — QUICK: too few round trips to mean anything"
        } else {
            ""
        }
    );
    println!(
        "| size | mode | bare iceoryx2 p50 / p99 | sarex hop p50 / p99 | sarex/bare p50 / p99 | sarex/bare paired p50 / p99 | UDS+bincode p50 / p99 | UDS/sarex p50 / p99 | round trips (ipc / uds) | wake-up modes, bare / sarex (share at µs) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut measured = Vec::new();
    for &size in sizes {
        for &mode in modes {
            let setup = |transport| Setup {
                prefix,
                dir,
                mode,
                rounds: Rounds::choose(transport, mode, size, quick),
            };
            let hop = interleaved(size, mode, &setup)?;
            let paired = hop.paired_ratio();
            let (bare, sarex) = (Latency::of(&hop.bare), Latency::of(&hop.sarex));
            let uds = Latency::of(&measure(HopTransport::Uds, size, &setup(HopTransport::Uds))?);
            let us = |l: Latency| format!("{:.2} / {:.2}", l.p50_us, l.p99_us);
            let ratio =
                |a: Latency, b: Latency| format!("{:.2}× / {:.2}×", a.p50_us / b.p50_us, a.p99_us / b.p99_us);
            let event = mode == HopMode::Event;
            let wakeups = |r: &Recorder| event.then(|| r.modes());
            let (bare_wakeups, sarex_wakeups) = (wakeups(&hop.bare), wakeups(&hop.sarex));
            println!(
                "| {} | {} | {} | {} | {} | {:.2}× / {:.2}× | {} | {} | {} / {} | {} |",
                size_name(size),
                mode_name(mode),
                us(bare),
                us(sarex),
                ratio(sarex, bare),
                paired.p50,
                paired.p99,
                us(uds),
                ratio(uds, sarex),
                setup(HopTransport::Sarex).rounds.timed,
                setup(HopTransport::Uds).rounds.timed,
                describe_wakeups(bare_wakeups, sarex_wakeups),
            );
            measured.push(Measured {
                row: Row {
                    run,
                    size,
                    mode: mode_name(mode),
                    bare,
                    sarex,
                    sarex_over_bare_paired: paired,
                    uds,
                    bare_wakeups,
                    sarex_wakeups,
                },
                bare: hop.bare,
                sarex: hop.sarex,
            });
        }
    }
    println!(
        "\nbare and sarex alternate in blocks ({} busy-polling, {} event-driven); \"paired\" is the \
         median over adjacent block pairs of the ratio within the pair",
        blocks(HopMode::Busy),
        blocks(HopMode::Event)
    );
    Ok(measured)
}

/// `"70 % at 6.5, 30 % at 41.2 / one, at 30.1"`, or `—` for a busy-polling row.
fn describe_wakeups(bare: Option<modes::Modes>, sarex: Option<modes::Modes>) -> String {
    match (bare, sarex) {
        (Some(b), Some(x)) => format!(
            "{} / {}",
            b.describe(ROUND_TRIP_NS_PER_ONE_WAY_US),
            x.describe(ROUND_TRIP_NS_PER_ONE_WAY_US)
        ),
        _ => "—".to_owned(),
    }
}

/// The verdict table: per size and mode, each run's paired ratios, whether the targets held
/// in every run, and the wake-up modes of all runs' round trips together.
fn print_verdict(all: &[Vec<Measured>]) {
    let runs = all.len();
    println!(
        "\n## Verdict over {runs} run{}: sarex/bare paired ratio, p50 ≤ {TARGET_P50}× and p99 ≤ {TARGET_P99}× in every run\n",
        if runs == 1 { "" } else { "s" }
    );
    println!(
        "| size | mode | paired p50, each run | paired p99, each run | verdict | wake-up modes over all runs, bare / sarex (share at µs) |"
    );
    println!("|---|---|---|---|---|---|");
    let Some(first) = all.first() else { return };
    for (i, m) in first.iter().enumerate() {
        let same: Vec<&Measured> = all.iter().filter_map(|run| run.get(i)).collect();
        let each = |q: fn(&Ratio) -> f64| {
            same.iter()
                .map(|m| format!("{:.2}×", q(&m.row.sarex_over_bare_paired)))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let held = same.iter().all(|m| {
            let r = m.row.sarex_over_bare_paired;
            r.p50 <= TARGET_P50 && r.p99 <= TARGET_P99
        });
        let pooled = |pick: fn(&Measured) -> &Recorder| {
            let mut pooled = Recorder::new(0);
            for m in &same {
                pooled.merge(pick(m));
            }
            pooled.modes()
        };
        let wakeups = if m.row.mode == mode_name(HopMode::Event) {
            describe_wakeups(Some(pooled(|m| &m.bare)), Some(pooled(|m| &m.sarex)))
        } else {
            "—".to_owned()
        };
        println!(
            "| {} | {} | {} | {} | {} | {wakeups} |",
            size_name(m.row.size),
            m.row.mode,
            each(|r| r.p50),
            each(|r| r.p99),
            if held { "holds" } else { "**misses**" },
        );
    }
}

fn size_name(size: usize) -> String {
    match size {
        s if s >= 1 << 20 => format!("{} MiB", s >> 20),
        s if s >= 1 << 10 => format!("{} KiB", s >> 10),
        s => format!("{s} B"),
    }
}

/// Stamping costs, nanoseconds per hop.
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct Stamping {
    /// Header copy + `push_hop` + one clock read: what `Output::send` adds to a send.
    stamp_ns: f64,
    /// One `monotonic_ns` call.
    clock_ns: f64,
    /// The stamping plus the receive's clock read: a stage's reads per hop when it starts on a
    /// sample at once (its start is the receive time).
    hop_ns: f64,
}

/// Times the stamping code of `Output::send` in isolation: copy the input's header into the
/// output header, set the sequence, read the clock, push a [`TraceHop`] — `n` times, the
/// median of 5 runs.
fn stamping(n: u64) -> anyhow::Result<Stamping> {
    use sarex_stage_runtime::monotonic_ns;
    use std::hint::black_box;
    let mut input = SampleHeader {
        frame: 7,
        origin_ns: monotonic_ns(),
        ..SampleHeader::default()
    };
    for stage in 0..3 {
        input.push_hop(TraceHop {
            stage,
            ..TraceHop::default()
        });
    }
    let mut out = Box::new(SampleHeader::default());
    let time = |f: &mut dyn FnMut(u64)| {
        let mut runs = Vec::new();
        for _ in 0..5 {
            let started = Instant::now();
            for i in 0..n {
                f(i);
            }
            runs.push(started.elapsed().as_secs_f64() * 1e9 / n as f64);
        }
        super::median(runs)
    };
    // What `Output::send` does to the header: the input's trace, the sequence, this hop.
    let mut stamp = |sequence: u64, receive_ns: u64, start_ns: u64| {
        let header: &mut SampleHeader = black_box(&mut out);
        header.copy_trace_from(black_box(&input));
        header.sequence = sequence;
        let publish_ns = monotonic_ns();
        header.push_hop(TraceHop {
            stage: 3,
            _reserved: 0,
            receive_ns,
            start_ns,
            publish_ns,
        });
        black_box(header);
    };
    let origin_ns = input.origin_ns;
    let stamp_ns = time(&mut |i| stamp(i, origin_ns, origin_ns));
    let clock_ns = time(&mut |_| {
        black_box(monotonic_ns());
    });
    let hop_ns = time(&mut |i| {
        let receive_ns = monotonic_ns();
        stamp(i, receive_ns, receive_ns);
    });
    Ok(Stamping {
        stamp_ns,
        clock_ns,
        hop_ns,
    })
}
