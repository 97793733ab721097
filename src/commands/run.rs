//! `sarex run`: check a pipeline file, then run it under the supervisor.

use std::time::Duration;

use anyhow::Context;
use sarex_pipeline::{LaunchOptions, StatusMode};

use crate::cli::RunArgs;
use crate::commands::check::load_or_report;
use crate::commands::profile::{Hooks, ProfileHook};
use crate::commands::record::{RecordHook, check_report};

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
    let exe = std::env::current_exe().context("cannot find the sarex executable")?;
    let mut options = LaunchOptions::new(exe);
    options.max_steps = args.control.max_steps;
    options.wall_time = wall_time;
    options.seed = args.seed;
    options.run_dir = args.control.run_dir.clone();
    options.status = if args.control.headless {
        StatusMode::Headless
    } else {
        StatusMode::Live
    };
    options.handle_signals = true;
    options.overrides = overrides;
    options.progress = progress;
    for set in &args.control.set {
        let o = sarex_pipeline::ParamOverride::parse(set).map_err(anyhow::Error::msg)?;
        o.check(pipeline).map_err(anyhow::Error::msg)?;
        options.overrides.push(o);
    }
    let mut record = args
        .record
        .as_ref()
        .map(|path| RecordHook::new(&args.recording, path));
    let mut profile = match args.profiling.enabled() {
        true => Some(ProfileHook::new(&args.profiling)?.with_overrides(options.overrides.clone())),
        false => None,
    };
    let mut hooks = Hooks(Vec::new());
    if let Some(hook) = record.as_mut() {
        hooks.0.push(hook);
    }
    if let Some(hook) = profile.as_mut() {
        hooks.0.push(hook);
    }
    let report = sarex_pipeline::launch_with(pipeline, &options, &mut hooks)?;
    drop(hooks);
    print!("{report}");
    let recording = record.and_then(|hook| hook.report).transpose();
    if let Ok(Some(recording)) = &recording {
        print!("{recording}");
    }
    let profiled = profile.map(|hook| hook.finish(&report)).transpose();
    if let Some(recording) = recording? {
        check_report(&recording)?;
    }
    profiled?;
    anyhow::ensure!(report.outcome.is_success(), "run ended: {}", report.outcome);
    Ok(())
}
