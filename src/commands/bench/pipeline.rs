//! `sarex bench pipeline`: end-to-end latency of `pipelines/realtime.toml` at its own 30 Hz,
//! and the highest sensor rate the pipeline sustains, found by a search over `rate_hz`.
//!
//! Every run is profiled in process by the same [`ProfileHook`] as `sarex run --profile`
//! (end-to-end latency = the policy's action publish − the sensor frame's origin, from the
//! sample headers) and read from the stages' summaries (their own HDR histograms and counters,
//! and the sensor's `frames`, `frame_span_s` and `max_frame_lag_ms`).
//!
//! ## When a rate is sustained
//!
//! [`judge`] says a trial at R Hz sustained R when all of these hold (the verdict lists
//! every one that failed):
//! * **no drops**: no stage lost a sample on an input (a gap in its sequence numbers: a queue
//!   overflowed) and the profiler's taps saw no gap either;
//! * **the rate was reached**: frames / the time from the first frame to the last is at least
//!   95 % of R. The realtime clock never skips a frame: frame k is due k/R after frame 0, and a
//!   late one goes at the sensor's next wake-up, the schedule unchanged, so a sensor that
//!   cannot render R frames a second falls behind (the rate drops) rather than skipping;
//! * **few frames missed**: at most 1 % of the frames (rounded down) were *missed*, a frame
//!   being missed when its action came later than the period 1/R after the frame (late: the
//!   next frame was already due) or never came at all (*unanswered*). Frames go unanswered
//!   without any drop being counted: the adapter, the value map and the policy take only the
//!   newest sample of an input (`Input::latest`), silently skipping older queued ones, so a
//!   stage that falls behind skips frames rather than dropping samples. Skipped frames are
//!   therefore counted against the rate, as missed frames. One frame is allowed to be
//!   unanswered at the end of a run (the one in flight when the sensor's step budget ran out);
//!   the 1 % lets a single scheduling stall of the shared 2-vCPU machine through at every rate
//!   instead of deciding the result;
//! * **no stage restarted**.
//!
//! ## The search
//!
//! [`RateSearch`]: the file's own rate first (the 30 Hz run, reused), then doubling until a
//! rate fails (halving instead if the first fails), then a few bisections between the highest
//! sustained and the lowest failed rate, each midpoint rounded to a whole Hz. Each trial runs
//! a fixed step budget (300 steps: at least 300 frames, 2.5 s at 120 Hz).

use std::fmt;
use std::path::Path;

use sarex_pipeline::{LaunchOptions, ParamOverride, Pipeline, RunReport, StatusMode};
use sarex_profile::{Report, Stats};

use sarex_attach::ProfileHook;

/// Steps (actions applied) per search trial.
pub const TRIAL_STEPS: u64 = 300;
/// Steps of each run in `--quick` mode (checks the machinery; the figures mean nothing).
pub const QUICK_STEPS: u64 = 20;
/// Bisections between the last sustained and the first failed rate.
pub const BISECTIONS: u32 = 3;
/// The search never asks for more than this (Hz).
pub const MAX_RATE_HZ: f64 = 1920.0;
/// Nor for less than this (Hz).
pub const MIN_RATE_HZ: f64 = 1.0;

/// What [`judge`] allows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Criterion {
    /// Lowest achieved rate, as a fraction of the rate asked for.
    pub min_rate_fraction: f64,
    /// Most frames missed (late or unanswered), as a fraction of the frames (rounded down).
    pub max_missed_fraction: f64,
    /// Frames allowed to be unanswered at the end of a run (in flight when it stopped).
    pub in_flight: u64,
}

impl Default for Criterion {
    fn default() -> Self {
        Criterion {
            min_rate_fraction: 0.95,
            max_missed_fraction: 0.01,
            in_flight: 1,
        }
    }
}

/// What one run measured: the inputs of [`judge`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrialFigures {
    /// The sensor's `rate_hz`.
    pub rate_hz: f64,
    /// Frames the sensor published.
    pub frames: u64,
    /// Seconds from the first frame to the last.
    pub span_s: f64,
    /// The most a frame was published after it was due (ms).
    pub max_lag_ms: f64,
    /// End-to-end latency (frame origin → action publish) of every action, from the profiler.
    pub end_to_end: Stats,
    /// Actions later than the period.
    pub late: u64,
    /// Samples the stages lost on their inputs (their counters' `dropped`).
    pub stage_dropped: u64,
    /// Sequence gaps the profiler's own taps saw.
    pub tap_dropped: u64,
    /// Stage restarts.
    pub restarts: u32,
}

impl TrialFigures {
    /// Frames per second from the first frame to the last (0 with fewer than two frames).
    pub fn achieved_hz(&self) -> f64 {
        if self.frames < 2 || self.span_s <= 0.0 {
            return 0.0;
        }
        (self.frames - 1) as f64 / self.span_s
    }

    /// Frames for which no action came.
    pub fn unanswered(&self) -> u64 {
        self.frames.saturating_sub(self.end_to_end.count)
    }
}

/// Why a rate was not sustained.
#[derive(Debug, Clone, PartialEq)]
pub enum Failure {
    /// Samples were lost (stage inputs, profiler taps).
    Dropped {
        /// By the stages.
        stages: u64,
        /// By the profiler's taps.
        taps: u64,
    },
    /// The sensor did not reach the rate.
    RateNotReached {
        /// Frames per second achieved.
        achieved_hz: f64,
        /// Asked for.
        asked_hz: f64,
    },
    /// Too many frames were late or unanswered.
    Missed {
        /// Actions later than the period.
        late: u64,
        /// Frames without an action, beyond the one allowed in flight.
        unanswered: u64,
        /// The most allowed.
        allowed: u64,
        /// Frames in the run.
        frames: u64,
    },
    /// A stage restarted.
    Restarted(u32),
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Failure::Dropped { stages, taps } => {
                write!(f, "dropped {stages} samples in stages, {taps} at the profiler")
            }
            Failure::RateNotReached {
                achieved_hz,
                asked_hz,
            } => write!(
                f,
                "rate not reached: {achieved_hz:.1} Hz of {asked_hz} ({:.0} %)",
                100.0 * achieved_hz / asked_hz
            ),
            Failure::Missed {
                late,
                unanswered,
                allowed,
                frames,
            } => write!(
                f,
                "{} of {frames} frames missed ({late} late, {unanswered} unanswered; {allowed} allowed)",
                late + unanswered
            ),
            Failure::Restarted(n) => write!(f, "{n} stage restarts"),
        }
    }
}

/// The criterion's verdict on a trial: every way it failed; empty when the rate was
/// sustained (see the module docs).
pub fn judge(t: &TrialFigures, c: &Criterion) -> Vec<Failure> {
    let mut failures = Vec::new();
    if t.stage_dropped > 0 || t.tap_dropped > 0 {
        failures.push(Failure::Dropped {
            stages: t.stage_dropped,
            taps: t.tap_dropped,
        });
    }
    let achieved_hz = t.achieved_hz();
    if achieved_hz < c.min_rate_fraction * t.rate_hz {
        failures.push(Failure::RateNotReached {
            achieved_hz,
            asked_hz: t.rate_hz,
        });
    }
    let unanswered = t.unanswered().saturating_sub(c.in_flight);
    let allowed = (c.max_missed_fraction * t.frames as f64).floor() as u64;
    if t.late + unanswered > allowed {
        failures.push(Failure::Missed {
            late: t.late,
            unanswered,
            allowed,
            frames: t.frames,
        });
    }
    if t.restarts > 0 {
        failures.push(Failure::Restarted(t.restarts));
    }
    failures
}

/// The search over rates: ask [`RateSearch::next`] for a rate, run it, tell
/// [`RateSearch::record`] whether it was sustained, until `next` says `None`.
#[derive(Debug, Clone, PartialEq)]
pub struct RateSearch {
    start_hz: f64,
    /// Highest sustained rate so far.
    good_hz: Option<f64>,
    /// Lowest failed rate so far.
    bad_hz: Option<f64>,
    bisections_left: u32,
}

impl RateSearch {
    /// A search from `start_hz` with `bisections` bisection steps once bracketed.
    pub fn new(start_hz: f64, bisections: u32) -> RateSearch {
        RateSearch {
            start_hz,
            good_hz: None,
            bad_hz: None,
            bisections_left: bisections,
        }
    }

    /// The next rate to try, or `None` when the search is over: the start; then doubling
    /// while every rate was sustained (up to [`MAX_RATE_HZ`]), halving while none was (down to
    /// [`MIN_RATE_HZ`]); then bisections (midpoints rounded to a whole Hz) while they are left
    /// and a whole Hz lies strictly between the two.
    pub fn next(&self) -> Option<f64> {
        match (self.good_hz, self.bad_hz) {
            (None, None) => Some(self.start_hz),
            (Some(good), None) => Some(good * 2.0).filter(|&r| r <= MAX_RATE_HZ),
            (None, Some(bad)) => Some(bad / 2.0).filter(|&r| r >= MIN_RATE_HZ),
            (Some(good), Some(bad)) => {
                let mid = ((good + bad) / 2.0).round();
                (self.bisections_left > 0 && mid > good && mid < bad).then_some(mid)
            }
        }
    }

    /// Records a trial's result.
    pub fn record(&mut self, rate_hz: f64, sustained: bool) {
        if self.good_hz.is_some() && self.bad_hz.is_some() {
            self.bisections_left = self.bisections_left.saturating_sub(1);
        }
        if sustained {
            self.good_hz = Some(self.good_hz.map_or(rate_hz, |g| g.max(rate_hz)));
        } else {
            self.bad_hz = Some(self.bad_hz.map_or(rate_hz, |b| b.min(rate_hz)));
        }
    }

    /// The highest rate sustained.
    pub fn sustained_hz(&self) -> Option<f64> {
        self.good_hz
    }

    /// The lowest rate that failed.
    pub fn failed_hz(&self) -> Option<f64> {
        self.bad_hz
    }
}

/// One run: its figures, verdict and profile.
pub(crate) struct Trial {
    pub(crate) figures: TrialFigures,
    pub(crate) failures: Vec<Failure>,
    pub(crate) profile: Report,
    pub(crate) run: RunReport,
}

/// Runs `pipeline` once with the sensor at `rate_hz` (`None`: the file's rate) for
/// `max_steps` (`None`: the file's), profiled.
pub(crate) fn trial(
    pipeline: &Pipeline,
    file_rate_hz: f64,
    rate_hz: Option<f64>,
    max_steps: Option<u64>,
    run_dir: &Path,
) -> anyhow::Result<Trial> {
    trial_with(pipeline, file_rate_hz, rate_hz, max_steps, run_dir, Vec::new())
}

/// [`trial`] with more `overrides` (the map's size).
fn trial_with(
    pipeline: &Pipeline,
    file_rate_hz: f64,
    rate_hz: Option<f64>,
    max_steps: Option<u64>,
    run_dir: &Path,
    overrides: Vec<ParamOverride>,
) -> anyhow::Result<Trial> {
    let mut options = bench_options(run_dir, max_steps)?;
    options.overrides = overrides;
    if let Some(rate) = rate_hz {
        options.overrides.push(ParamOverride {
            stage: "sensor".into(),
            key: "rate_hz".into(),
            value: toml::Value::Float(rate),
        });
    }
    let mut hook = ProfileHook::default();
    let run = sarex_pipeline::launch_with(pipeline, &options, &mut hook)?;
    evaluate(run, hook, rate_hz.unwrap_or(file_rate_hz))
}

/// The options of a profiled, quiet bench run in `run_dir`.
pub(crate) fn bench_options(run_dir: &Path, max_steps: Option<u64>) -> anyhow::Result<LaunchOptions> {
    let mut options = LaunchOptions::new(std::env::current_exe()?);
    options.status = StatusMode::Quiet;
    options.run_dir = Some(run_dir.to_owned());
    options.max_steps = max_steps;
    Ok(options)
}

/// A finished run, profiled by `hook`, as a [`Trial`] at `rate_hz`: its figures from the
/// profile and the stages' summaries (a stage on another host, from its last stats) and the
/// verdict.
pub(crate) fn evaluate(run: RunReport, hook: ProfileHook, rate_hz: f64) -> anyhow::Result<Trial> {
    anyhow::ensure!(run.outcome.is_success(), "the run ended: {}", run.outcome);
    anyhow::ensure!(
        run.leftovers.is_empty(),
        "the run left shared memory behind: {:?}",
        run.leftovers
    );
    let profile = hook.into_profiler(&run)?.report();
    let summary = |stage: &str| -> anyhow::Result<&serde_json::Map<String, serde_json::Value>> {
        run.stages
            .iter()
            .find(|s| s.name == stage)
            .and_then(|s| s.summary.as_ref())
            .ok_or_else(|| anyhow::anyhow!("no summary from stage `{stage}`"))
    };
    let sensor = summary("sensor")?;
    let mut stage_dropped = 0;
    for stage in &run.stages {
        stage_dropped += stage
            .summary
            .as_ref()
            .and_then(|s| s["counters"]["dropped"].as_u64())
            .or(stage.last_stats.map(|s| s.dropped))
            .unwrap_or(0);
    }
    let end_to_end = profile
        .end_to_end
        .iter()
        .find(|r| r.topic == "policy.action")
        .ok_or_else(|| anyhow::anyhow!("the profiler saw no action"))?;
    // (the stages' drops are in the report too, under "<stage> (inputs)")
    let tap_dropped = profile
        .topics
        .iter()
        .filter(|t| !t.topic.ends_with(" (inputs)"))
        .map(|t| t.dropped)
        .sum();
    let figures = TrialFigures {
        rate_hz,
        frames: sensor.get("frames").and_then(|v| v.as_u64()).unwrap_or(0),
        span_s: sensor.get("frame_span_s").and_then(|v| v.as_f64()).unwrap_or(0.0),
        max_lag_ms: sensor
            .get("max_frame_lag_ms")
            .and_then(|v| v.as_f64())
            .unwrap_or(0.0),
        end_to_end: end_to_end.latency,
        late: end_to_end.late,
        stage_dropped,
        tap_dropped,
        restarts: run.stages.iter().map(|s| s.restarts).sum(),
    };
    let failures = judge(&figures, &Criterion::default());
    Ok(Trial {
        figures,
        failures,
        profile,
        run,
    })
}

/// What a table's heading adds in `--quick` mode.
pub(crate) fn quick_note(quick: bool) -> &'static str {
    match quick {
        true => " (--quick: the figures mean nothing)",
        false => "",
    }
}

pub(crate) fn ms(ns: u64) -> String {
    format!("{:.3}", ns as f64 / 1e6)
}

pub(crate) fn verdict(failures: &[Failure]) -> String {
    if failures.is_empty() {
        return "sustained".into();
    }
    let why: Vec<String> = failures.iter().map(Failure::to_string).collect();
    format!("failed: {}", why.join("; "))
}

fn row(label: &str, t: &Trial) -> String {
    let f = &t.figures;
    let e = &f.end_to_end;
    format!(
        "| {label} | {} | {} | {:.1} | {:.1} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
        f.rate_hz,
        f.frames,
        f.achieved_hz(),
        f.max_lag_ms,
        e.count,
        ms(e.p50_ns),
        ms(e.p90_ns),
        ms(e.p99_ns),
        ms(e.max_ns),
        f.late,
        f.unanswered(),
        f.stage_dropped + f.tap_dropped,
        verdict(&t.failures)
    )
}

pub(crate) fn trial_json(t: &Trial) -> serde_json::Value {
    let f = &t.figures;
    serde_json::json!({
        "rate_hz": f.rate_hz,
        "frames": f.frames,
        "achieved_hz": f.achieved_hz(),
        "max_frame_lag_ms": f.max_lag_ms,
        "end_to_end": f.end_to_end,
        "late": f.late,
        "unanswered": f.unanswered(),
        "stage_dropped": f.stage_dropped,
        "tap_dropped": f.tap_dropped,
        "restarts": f.restarts,
        "sustained": t.failures.is_empty(),
        "failures": t.failures.iter().map(Failure::to_string).collect::<Vec<_>>(),
        "prefix": t.run.prefix,
    })
}

/// The per-stage table of a run, from the stages' summaries.
fn print_stages(run: &RunReport) {
    println!(
        "| stage | processing p50 | processing p99 | frame → publish p50 | frame → publish p99 | max | received | published | dropped |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let null = serde_json::Value::Null;
    for stage in &run.stages {
        let c = stage
            .summary
            .as_ref()
            .and_then(|s| s.get("counters"))
            .unwrap_or(&null);
        let ms = |v: &serde_json::Value| v.as_f64().map_or("—".to_owned(), |x| format!("{x:.3} ms"));
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            stage.name,
            ms(&c["process_ms"]["p50"]),
            ms(&c["process_ms"]["p99"]),
            ms(&c["latency_ms"]["p50"]),
            ms(&c["latency_ms"]["p99"]),
            ms(&c["latency_ms"]["max"]),
            c["received"],
            c["published"],
            c["dropped"]
        );
    }
}

/// `sarex bench pipeline [--quick] [--json] [--map 128,256,512]`: the 30 Hz run of
/// `pipelines/realtime.toml` (900 frames; `--quick`: [`QUICK_STEPS`], and only two search
/// trials), then the rate search ([`TRIAL_STEPS`] per trial), then both side by side; with
/// `--map`, instead, the 30 Hz run once per map side ([`map_sweep`]); with `--zenoh` or
/// `--foxglove`, instead, the 30 Hz run split over two hosts or watched live, each against the
/// plain run. `sets` (`--set`) are over the file's parameters in every run. `--json` adds one
/// JSON line.
pub fn run(
    quick: bool,
    json: bool,
    maps: &[u32],
    sets: &[ParamOverride],
    zenoh: bool,
    foxglove: bool,
) -> anyhow::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let file = root.join("pipelines/realtime.toml");
    let pipeline = load(&file, sets)?;
    for s in sets {
        println!("with --set {s}");
    }
    let sensor = pipeline
        .stage("sensor")
        .ok_or_else(|| anyhow::anyhow!("{}: no stage `sensor`", file.display()))?;
    let file_rate_hz = sensor
        .params
        .get("rate_hz")
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        .ok_or_else(|| anyhow::anyhow!("{}: the sensor has no rate_hz", file.display()))?;
    let dir = std::env::temp_dir().join(format!("sarex-bench-pipeline-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let result = match maps {
        _ if zenoh => split(&pipeline, sets, file_rate_hz, quick, json, &dir),
        _ if foxglove => watched(&pipeline, file_rate_hz, quick, json, &dir),
        [] => measure(&pipeline, file_rate_hz, quick, json, &dir),
        _ => map_sweep(&pipeline, file_rate_hz, maps, quick, json, &dir),
    };
    let _ = std::fs::remove_dir_all(&dir);
    result
}

/// A bench's pipeline file with `sets` over its parameters; a bad file or override is the
/// error, its diagnostics as text.
pub(crate) fn load(file: &Path, sets: &[ParamOverride]) -> anyhow::Result<Pipeline> {
    sarex_pipeline::load(file)
        .and_then(|p| p.with_overrides(sets))
        .map_err(|d| anyhow::anyhow!("{}", d.render(false)))
}

/// `--zenoh`: the 30 Hz run on one host against the same split over two.
fn split(
    pipeline: &Pipeline,
    sets: &[ParamOverride],
    rate_hz: f64,
    quick: bool,
    json: bool,
    dir: &Path,
) -> anyhow::Result<()> {
    #[cfg(feature = "zenoh")]
    return super::two_hosts::compare(pipeline, sets, rate_hz, quick, json, dir);
    #[cfg(not(feature = "zenoh"))]
    {
        let _ = (pipeline, sets, rate_hz, quick, json, dir);
        anyhow::bail!("--zenoh: this sarex was built without the `zenoh` feature")
    }
}

/// `--foxglove`: the 30 Hz run with a live Foxglove viewer against the run without one.
fn watched(pipeline: &Pipeline, rate_hz: f64, quick: bool, json: bool, dir: &Path) -> anyhow::Result<()> {
    #[cfg(feature = "foxglove")]
    return super::foxglove::compare(pipeline, rate_hz, quick, json, dir);
    #[cfg(not(feature = "foxglove"))]
    {
        let _ = (pipeline, rate_hz, quick, json, dir);
        anyhow::bail!("--foxglove: this sarex was built without the `foxglove` feature")
    }
}

/// The sides `--map` may ask for: what the sensor's `world_width` accepts.
pub(crate) const MAP_SIDES: std::ops::RangeInclusive<u32> =
    sarex_stage_runtime::kind::MIN_WORLD_SIDE as u32..=sarex_ipc_types::MAX_MAP_SIDE as u32;

/// The 30 Hz run of the file once per map side (a square world of that many cells at the
/// file's cell side), the whole run counted, start-up frames included: one row per side of
/// end-to-end p50/p99/max, late and dropped, the value map's and the policy's processing
/// p50/max, the decisions cut at a budget and the episode's outcome, so the growth with the
/// map is read down a column.
fn map_sweep(
    pipeline: &Pipeline,
    file_rate_hz: f64,
    maps: &[u32],
    quick: bool,
    json: bool,
    dir: &Path,
) -> anyhow::Result<()> {
    if let Some(bad) = maps.iter().find(|m| !MAP_SIDES.contains(m)) {
        anyhow::bail!(
            "--map {bad}: a side must be {} to {} cells",
            MAP_SIDES.start(),
            MAP_SIDES.end()
        );
    }
    println!(
        "\n## Pipeline latency by map size: sensor frame to action, {file_rate_hz} Hz, 320x240, the whole run{}\n",
        quick_note(quick)
    );
    println!(
        "| map | frames | e2e p50 ms | p99 | max | late | dropped | valuemap processing p50 / max ms | policy processing p50 / max ms | decisions cut at the budget | the episode | verdict |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for &side in maps {
        let set = |key: &str| ParamOverride {
            stage: "sensor".into(),
            key: key.into(),
            value: toml::Value::Integer(i64::from(side)),
        };
        let t = trial_with(
            pipeline,
            file_rate_hz,
            None,
            quick.then_some(QUICK_STEPS),
            &dir.join(format!("map-{side}")),
            vec![set("world_width"), set("world_height")],
        )?;
        let summary = |stage: &str| {
            (t.run.stages.iter())
                .find(|s| s.name == stage)
                .and_then(|s| s.summary.as_ref())
        };
        let processing = |stage: &str| -> (f64, f64) {
            let c = summary(stage)
                .map(|s| s["counters"]["process_ms"].clone())
                .unwrap_or_default();
            (
                c["p50"].as_f64().unwrap_or(f64::NAN),
                c["max"].as_f64().unwrap_or(f64::NAN),
            )
        };
        let (f, e) = (&t.figures, &t.figures.end_to_end);
        let (vm, po) = (processing("valuemap"), processing("policy"));
        let count = |key: &str| {
            summary("policy")
                .and_then(|s| s.get(key))
                .and_then(|v| v.as_u64())
                .unwrap_or(0)
        };
        let (cut, decisions) = (count("decisions_cut"), count("decisions"));
        // (the search's outcome beside the latencies: a setting that is faster may search
        // otherwise)
        let episode = t.run.episode_brief();
        println!(
            "| {side}² | {} | {} | {} | {} | {} | {} | {:.2} / {:.2} | {:.2} / {:.2} | {cut} of {decisions} | {} | {} |",
            f.frames,
            ms(e.p50_ns),
            ms(e.p99_ns),
            ms(e.max_ns),
            f.late,
            f.stage_dropped + f.tap_dropped,
            vm.0,
            vm.1,
            po.0,
            po.1,
            episode.as_deref().unwrap_or("-"),
            verdict(&t.failures)
        );
        rows.push(serde_json::json!({
            "map": side,
            "trial": trial_json(&t),
            "valuemap_processing_ms": { "p50": vm.0, "max": vm.1 },
            "policy_processing_ms": { "p50": po.0, "max": po.1 },
            "decisions": decisions,
            "decisions_cut": cut,
            "episode": episode,
            "prefix": t.run.prefix,
        }));
    }
    if json {
        println!("{}", serde_json::json!({ "pipeline_by_map": rows }));
    }
    Ok(())
}

fn measure(
    pipeline: &Pipeline,
    file_rate_hz: f64,
    quick: bool,
    json: bool,
    dir: &Path,
) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let base_steps = quick.then_some(QUICK_STEPS);
    let trial_steps = if quick { QUICK_STEPS } else { TRIAL_STEPS };
    println!(
        "\n## Pipeline latency: sensor frame to action, {file_rate_hz} Hz, 320x240, 128x128 map{}\n",
        quick_note(quick)
    );
    let base = trial(pipeline, file_rate_hz, None, base_steps, &dir.join("run-base"))?;
    let sensor = base.run.stages.iter().find(|s| s.name == "sensor");
    let steps = sensor
        .and_then(|s| s.summary.as_ref())
        .and_then(|s| s.get("steps").cloned());
    println!(
        "frames: {}, steps: {}, outcome: {}",
        base.figures.frames,
        steps.unwrap_or_default(),
        base.run.outcome
    );
    if let Some(episode) = base.run.episode_brief() {
        println!("episode: {episode}");
    }
    println!();
    print_stages(&base.run);
    println!("\nprofile (`sarex run pipelines/realtime.toml --profile`):\n");
    print!("{}", base.profile);

    println!(
        "\n## Highest sensor rate without drops ({trial_steps} steps per trial, {file_rate_hz} Hz: the run above)\n"
    );
    let mut search = RateSearch::new(file_rate_hz, if quick { 0 } else { BISECTIONS });
    search.record(file_rate_hz, base.failures.is_empty());
    let mut trials = vec![base];
    while let Some(rate) = search.next() {
        if quick && trials.len() >= 3 {
            break;
        }
        let t = trial(
            pipeline,
            file_rate_hz,
            Some(rate),
            Some(trial_steps),
            &dir.join(format!("run-{}", trials.len())),
        )?;
        search.record(rate, t.failures.is_empty());
        eprintln!("{rate} Hz: {}", verdict(&t.failures));
        trials.push(t);
    }
    let heading = "| run | rate_hz | frames | achieved Hz | max frame lag ms | actions | e2e p50 ms | p90 | p99 | max | late | unanswered | dropped | verdict |";
    println!("{heading}");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let find = |rate: Option<f64>| rate.and_then(|r| trials.iter().find(|t| t.figures.rate_hz == r));
    let sustained = find(search.sustained_hz());
    let failed = find(search.failed_hz());
    for (i, t) in trials.iter().enumerate() {
        let label = if i == 0 { "the file as is" } else { "trial" };
        println!("{}", row(label, t));
    }
    println!();
    let base = &trials[0];
    match sustained {
        Some(t) => {
            println!("{}", row("**max sustained**", t));
            let ratio = t.figures.end_to_end.p99_ns as f64 / base.figures.end_to_end.p99_ns.max(1) as f64;
            println!(
                "\nmax sustained rate: {} Hz; its end-to-end p99 is {ratio:.2}× the {file_rate_hz} Hz run's ({} ms against {} ms)",
                t.figures.rate_hz,
                ms(t.figures.end_to_end.p99_ns),
                ms(base.figures.end_to_end.p99_ns)
            );
        }
        None => println!("no rate was sustained"),
    }
    match failed {
        Some(t) => println!(
            "first failing rate: {} Hz, {}",
            t.figures.rate_hz,
            verdict(&t.failures)
        ),
        None => {
            // (the highest rate tried: `--quick` stops the search after three runs)
            let highest = trials
                .iter()
                .map(|t| t.figures.rate_hz)
                .fold(file_rate_hz, f64::max);
            println!("no rate failed up to {highest} Hz, the highest tried");
        }
    }
    println!(
        "({} runs in {:.0} s)",
        trials.len(),
        started.elapsed().as_secs_f64()
    );
    if json {
        let doc = serde_json::json!({
            "pipeline": {
                "file_rate_hz": file_rate_hz,
                "base": trial_json(&trials[0]),
                "trials": trials.iter().map(trial_json).collect::<Vec<_>>(),
                "max_sustained_hz": search.sustained_hz(),
                "first_failing_hz": search.failed_hz(),
                "prefixes": trials.iter().map(|t| t.run.prefix.clone()).collect::<Vec<_>>(),
            }
        });
        println!("{doc}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figures(rate_hz: f64) -> TrialFigures {
        TrialFigures {
            rate_hz,
            frames: 301,
            span_s: 300.0 / rate_hz,
            max_lag_ms: 1.0,
            end_to_end: Stats {
                count: 301,
                ..Stats::default()
            },
            late: 0,
            stage_dropped: 0,
            tap_dropped: 0,
            restarts: 0,
        }
    }

    #[test]
    fn a_clean_run_at_its_rate_is_sustained() {
        assert_eq!(judge(&figures(120.0), &Criterion::default()), vec![]);
    }

    #[test]
    fn any_drop_fails_and_says_where() {
        let mut t = figures(60.0);
        t.tap_dropped = 1;
        assert_eq!(
            judge(&t, &Criterion::default()),
            vec![Failure::Dropped { stages: 0, taps: 1 }]
        );
        t.tap_dropped = 0;
        t.stage_dropped = 2;
        assert_eq!(
            judge(&t, &Criterion::default()),
            vec![Failure::Dropped { stages: 2, taps: 0 }]
        );
    }

    #[test]
    fn a_sensor_falling_behind_fails_on_the_rate() {
        let mut t = figures(240.0);
        t.span_s = 300.0 / 200.0; // 200 frames a second
        let failures = judge(&t, &Criterion::default());
        assert_eq!(failures.len(), 1);
        assert!(
            matches!(failures[0], Failure::RateNotReached { achieved_hz, asked_hz }
                if (achieved_hz - 200.0).abs() < 1e-9 && asked_hz == 240.0),
            "{failures:?}"
        );
        t.span_s = 300.0 / 230.0; // within 5 %
        assert_eq!(judge(&t, &Criterion::default()), vec![]);
    }

    #[test]
    fn late_and_unanswered_frames_share_one_percent() {
        // 301 frames allow 3 missed; one unanswered frame is in flight and free.
        let mut t = figures(100.0);
        t.late = 2;
        t.end_to_end.count = 301 - 2; // one unanswered beyond the one in flight
        assert_eq!(judge(&t, &Criterion::default()), vec![]);
        t.late = 3;
        assert_eq!(
            judge(&t, &Criterion::default()),
            vec![Failure::Missed {
                late: 3,
                unanswered: 1,
                allowed: 3,
                frames: 301
            }]
        );
    }

    #[test]
    fn frames_skipped_as_stale_count_as_missed() {
        let mut t = figures(200.0);
        t.end_to_end.count = 250; // 51 frames never acted on, no drop counted anywhere
        let failures = judge(&t, &Criterion::default());
        assert!(
            matches!(
                failures[..],
                [Failure::Missed {
                    unanswered: 50,
                    late: 0,
                    ..
                }]
            ),
            "{failures:?}"
        );
    }

    #[test]
    fn a_restart_fails() {
        let mut t = figures(30.0);
        t.restarts = 1;
        assert_eq!(judge(&t, &Criterion::default()), vec![Failure::Restarted(1)]);
    }

    /// Runs the search against a pipeline that sustains every rate up to `limit`.
    fn search(start: f64, bisections: u32, limit: f64) -> (Vec<f64>, RateSearch) {
        let mut s = RateSearch::new(start, bisections);
        let mut tried = Vec::new();
        while let Some(rate) = s.next() {
            assert!(tried.len() < 50, "the search does not end: {tried:?}");
            tried.push(rate);
            s.record(rate, rate <= limit);
        }
        (tried, s)
    }

    #[test]
    fn the_search_doubles_then_bisects() {
        let (tried, s) = search(30.0, 3, 200.0);
        assert_eq!(tried, vec![30.0, 60.0, 120.0, 240.0, 180.0, 210.0, 195.0]);
        assert_eq!(s.sustained_hz(), Some(195.0));
        assert_eq!(s.failed_hz(), Some(210.0));
    }

    #[test]
    fn the_search_halves_when_the_start_fails() {
        let (tried, s) = search(30.0, 2, 10.0);
        assert_eq!(tried, vec![30.0, 15.0, 7.5, 11.0, 9.0]);
        assert_eq!(s.sustained_hz(), Some(9.0));
        assert_eq!(s.failed_hz(), Some(11.0));
    }

    #[test]
    fn the_search_stops_at_whole_hertz_and_at_its_bounds() {
        // Bracketed between 60 and 61: no whole Hz in between, however many bisections.
        let mut s = RateSearch::new(60.0, 5);
        s.record(60.0, true);
        s.record(61.0, false);
        assert_eq!(s.next(), None);
        let (tried, s) = search(30.0, 3, f64::INFINITY);
        assert_eq!(tried.last(), Some(&MAX_RATE_HZ));
        assert_eq!((s.sustained_hz(), s.failed_hz()), (Some(MAX_RATE_HZ), None));
        let (tried, s) = search(30.0, 3, 0.0);
        assert_eq!(tried.last(), Some(&1.875));
        assert_eq!((s.sustained_hz(), s.failed_hz()), (None, Some(1.875)));
    }

    #[test]
    fn without_bisections_the_search_ends_when_bracketed() {
        let (tried, _) = search(30.0, 0, 100.0);
        assert_eq!(tried, vec![30.0, 60.0, 120.0]);
    }
}
