//! `sarex run`: check a pipeline file, then run it under the supervisor.

use std::time::Duration;

use anyhow::Context;
use sarex_pipeline::{LaunchOptions, StatusMode};

use crate::cli::RunArgs;
use crate::commands::check::load_or_report;
use crate::commands::plot::PlotHook;
use crate::commands::profile::{RunProfile, check_plot_path};
use sarex_attach::record::{check_complete, check_report};
use sarex_attach::{Hooks, RecordHook, ServiceHold};

/// Runs the pipeline; prints the summary. Exit code 0 only when the episode ended normally.
pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let pipeline = load_or_report(&args.file)?;
    run_loaded(&pipeline, args, Vec::new(), None)
}

/// [`run`] of a loaded pipeline, with parameter overrides and a progress bar from the caller
/// (`sarex play`) on top of the arguments' own.
pub fn run_loaded(
    pipeline: &sarex_pipeline::Pipeline,
    args: &RunArgs,
    overrides: Vec<sarex_pipeline::ParamOverride>,
    progress: Option<sarex_pipeline::Progress>,
) -> anyhow::Result<()> {
    let wall_time = args
        .control
        .wall_time
        .map(|s| Duration::try_from_secs_f64(s).ok().filter(|d| !d.is_zero()))
        .map(|d| d.context("--wall-time must be a positive number of seconds"))
        .transpose()?;
    anyhow::ensure!(
        args.control.max_steps != Some(0),
        "--max-steps must be at least 1"
    );
    if let Some(plot) = &args.plot {
        check_plot_path(plot)?;
    }
    let exe = std::env::current_exe().context("cannot find the sarex executable")?;
    let mut options = LaunchOptions::new(exe);
    options.max_steps = args.control.max_steps;
    if let Some(seconds) = args.control.stall_after {
        options.stall_after = match seconds {
            0.0 => None,
            s => Some(
                Duration::try_from_secs_f64(s)
                    .ok()
                    .filter(|d| *d >= sarex_pipeline::launch::MIN_STALL_AFTER)
                    .with_context(|| {
                        format!(
                            "--stall-after must be 0 (never) or at least {} s (two stats periods, to tell a stopped stage from a waiting one), not {s}",
                            sarex_pipeline::launch::MIN_STALL_AFTER.as_secs_f64()
                        )
                    })?,
            ),
        };
    }
    options.wall_time = wall_time;
    options.seed = args.seed;
    options.run_dir = args.control.run_dir.clone();
    options.status = if args.control.headless {
        StatusMode::Headless
    } else {
        StatusMode::Live
    };
    options.handle_signals = true;
    options.host = args.host.clone();
    if let Some(seconds) = args.wait_for_hosts {
        options.wait_for_hosts = Duration::try_from_secs_f64(seconds)
            .ok()
            .context("--wait-for-hosts must be a number of seconds ≥ 0")?;
    }
    options.overrides = overrides;
    options.progress = progress;
    for set in &args.control.set {
        // (checked by the launcher, with the file's checks)
        options
            .overrides
            .push(sarex_pipeline::ParamOverride::parse(set).map_err(anyhow::Error::msg)?);
    }
    let choice = args.recording.choice(args.record_foxglove);
    let mut record = args.record.as_ref().map(|path| RecordHook::new(&choice, path));
    let mut profile = match args.profiling.enabled() {
        true => Some(RunProfile::new(&args.profiling)?),
        false => None,
    };
    let mut plot = args.plot.as_deref().map(|out| {
        let shared = args
            .record
            .as_deref()
            .map(|file| (file, args.recording.topics.as_slice()));
        let source = args.replaying.as_ref().map(|file| format!("replay of {file}"));
        PlotHook::new(out, shared, source)
    });
    let mut live = live_view(&args.live)?;
    let mut services = ServiceHold::default();
    // (first: the services exist before the recorder and the profiler subscribe; the plot
    // before the recorder, so that it draws after the recorder has finished its file)
    let mut hooks = Hooks(vec![&mut services]);
    if let Some(hook) = plot.as_mut() {
        hooks.0.push(hook);
    }
    if let Some(hook) = record.as_mut() {
        hooks.0.push(hook);
    }
    if let Some(profile) = profile.as_mut() {
        hooks.0.push(&mut profile.hook);
    }
    // (last: it taps the topics once their services are held, and stops first)
    if let Some(hook) = live.as_mut() {
        hooks.0.push(hook);
    }
    let mut link = host_link(pipeline, args.host.as_deref())?;
    let report = sarex_pipeline::launch::launch_linked(
        pipeline,
        &options,
        &mut hooks,
        link.as_mut()
            .map(|l| l as &mut dyn sarex_pipeline::launch::HostLink),
    )?;
    drop(hooks);
    if args.control.json {
        println!("{}", serde_json::to_string_pretty(&report.to_json())?);
    } else {
        print!("{report}");
    }
    let recording = record.and_then(|hook| hook.report).transpose();
    if let Ok(Some(recording)) = &recording {
        print!("{recording}");
    }
    let viewed = live_report(live);
    let profiled = profile.map(|profile| profile.finish(&report)).transpose();
    let plotted = plot.and_then(|hook| hook.result).transpose();
    if let (Ok(Some(())), Some(out)) = (&plotted, &args.plot) {
        println!("episode plot: {}", out.display());
    }
    if let Some(recording) = recording? {
        check_report(&recording)?;
        check_complete(&recording, &report)?;
    }
    profiled?;
    plotted?;
    viewed?;
    anyhow::ensure!(report.outcome.is_success(), "run ended: {}", report.outcome);
    Ok(())
}

/// The live Foxglove view's hook, when `--foxglove` asks for one.
#[cfg(feature = "foxglove")]
fn live_view(args: &crate::cli::LiveViewArgs) -> anyhow::Result<Option<sarex_attach::FoxgloveHook>> {
    let Some(address) = &args.foxglove else {
        return Ok(None);
    };
    let options =
        sarex_attach::FoxgloveOptions::parse(address).map_err(|e| anyhow::anyhow!("--foxglove: {e}"))?;
    Ok(Some(sarex_attach::FoxgloveHook::new(options)))
}

/// Prints what the live view sent; its failure, if it failed.
#[cfg(feature = "foxglove")]
fn live_report(hook: Option<sarex_attach::FoxgloveHook>) -> anyhow::Result<()> {
    match hook.and_then(|hook| hook.report) {
        Some(Ok(report)) => {
            print!("{report}");
            Ok(())
        }
        Some(Err(e)) => Err(e.into()),
        None => Ok(()),
    }
}

/// Without the `foxglove` feature there is no live view: `--foxglove` says so.
#[cfg(not(feature = "foxglove"))]
fn live_view(args: &crate::cli::LiveViewArgs) -> anyhow::Result<Option<NoView>> {
    anyhow::ensure!(
        args.foxglove.is_none(),
        "--foxglove: this sarex is built without the live Foxglove view (the cargo feature `foxglove`)"
    );
    Ok(None)
}

#[cfg(not(feature = "foxglove"))]
fn live_report(_: Option<NoView>) -> anyhow::Result<()> {
    Ok(())
}

/// The hook that a build without the `foxglove` feature never makes.
#[cfg(not(feature = "foxglove"))]
enum NoView {}

#[cfg(not(feature = "foxglove"))]
impl sarex_pipeline::RunHooks for NoView {
    fn before_stages(&mut self, _: &sarex_pipeline::RunManifest) -> Result<(), String> {
        match *self {}
    }
    fn after_stages(&mut self) {
        match *self {}
    }
}

/// The link to the other hosts when the run is one host's part of a pipeline (`--host`).
#[cfg(feature = "zenoh")]
fn host_link(
    pipeline: &sarex_pipeline::Pipeline,
    host: Option<&str>,
) -> anyhow::Result<Option<sarex_link::ZenohLink>> {
    match host {
        // (an unknown host is the launcher's to say, with the file's hosts)
        Some(host) if pipeline.host(host).is_some() => Ok(Some(
            sarex_link::ZenohLink::new(pipeline, host).map_err(anyhow::Error::msg)?,
        )),
        _ => Ok(None),
    }
}

/// Without the `zenoh` feature there is no link: a placed pipeline's run says so.
#[cfg(not(feature = "zenoh"))]
fn host_link(_: &sarex_pipeline::Pipeline, _: Option<&str>) -> anyhow::Result<Option<NoLink>> {
    Ok(None)
}

/// The type of the link that a build without the `zenoh` feature never makes.
#[cfg(not(feature = "zenoh"))]
enum NoLink {}

#[cfg(not(feature = "zenoh"))]
impl sarex_pipeline::launch::HostLink for NoLink {
    fn open(
        &mut self,
        _: &sarex_pipeline::RunManifest,
        _: &sarex_pipeline::Pipeline,
        _: Duration,
        _: &dyn Fn() -> bool,
    ) -> Result<(), String> {
        match *self {}
    }
    fn poll(&mut self) -> Vec<sarex_pipeline::launch::LinkEvent> {
        match *self {}
    }
    fn status_lines(&self) -> Vec<String> {
        match *self {}
    }
    fn end_run(&mut self, _: &str, _: bool) {
        match *self {}
    }
    fn close(&mut self) -> sarex_pipeline::launch::LinkReport {
        match *self {}
    }
}
