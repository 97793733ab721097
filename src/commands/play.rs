//! `sarex play`: a recording into a pipeline, in place of its source stage.

use std::io::BufRead;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use anyhow::Context;
use sarex_pipeline::{ParamOverride, Pipeline, Progress};

use crate::cli::{PlayArgs, RecordingArgs, RunArgs, RunControl};
use crate::commands::check::load_or_report;

/// Messages of `topics` (of those on `channel_topics`) in the recording, and its problems.
fn count_messages(bytes: &[u8], topics: &[String]) -> anyhow::Result<(u64, Vec<String>, Vec<String>)> {
    let mut count = 0;
    let mut seen = std::collections::BTreeSet::new();
    let outcome = sarex_record::read::read_messages(bytes, |m| {
        seen.insert(m.channel.topic.clone());
        if topics.contains(&m.channel.topic) {
            count += 1;
        }
        ControlFlow::Continue(())
    });
    let mut problems: Vec<String> = outcome.damage.iter().map(|d| format!("damaged at {d}")).collect();
    problems.extend(outcome.bad_records.iter().map(|d| d.to_string()));
    Ok((count, seen.into_iter().collect(), problems))
}

fn set(stage: &str, key: &str, value: toml::Value) -> ParamOverride {
    ParamOverride {
        stage: stage.to_owned(),
        key: key.to_owned(),
        value,
    }
}

/// The replay's parameters on the pipeline's source stage.
fn overrides(
    source: &str,
    file: &Path,
    args: &PlayArgs,
    topics: &[String],
    labels: Option<&Path>,
) -> Vec<ParamOverride> {
    let rate = if args.as_fast_as_possible { 0.0 } else { args.rate };
    let labels = labels.map(|l| set(source, "labels", l.display().to_string().into()));
    labels
        .into_iter()
        .chain([
            set(source, "source", "replay".into()),
            set(source, "recording", file.display().to_string().into()),
            set(source, "replay_rate", rate.into()),
            set(source, "replay_loop", args.looped.into()),
            set(
                source,
                "replay_topics",
                toml::Value::Array(topics.iter().map(|t| t.clone().into()).collect()),
            ),
            set(source, "start_offset_s", args.start_offset.into()),
            set(source, "start_paused", args.start_paused.into()),
        ])
        .collect()
}

/// A ROS 2 bag's frames to come, for the progress bar: its depth images (the source
/// parameter's topic, or its default), each published as three samples, and its maps.
fn bag_messages(bytes: &[u8], pipeline: &Pipeline, source: &str) -> u64 {
    let param = |key: &str, default: &str| {
        pipeline
            .stage(source)
            .and_then(|s| s.params.get(key))
            .and_then(|v| v.as_str().map(str::to_owned))
            .unwrap_or_else(|| default.to_owned())
    };
    let depth = param("ros2_depth_topic", "/camera/depth/image_rect_raw");
    let map = param("ros2_map_topic", "/map");
    let (mut images, mut maps) = (0, 0);
    sarex_record::read::read_messages(bytes, |m| {
        if m.channel.topic == depth {
            images += 1;
        } else if m.channel.topic == map {
            maps += 1;
        }
        ControlFlow::Continue(())
    });
    images * 3 + maps
}

/// The source's topics to replay: its outputs, narrowed by `--topics`.
fn replayed_topics(pipeline: &Pipeline, source: &str, wanted: &[String]) -> anyhow::Result<Vec<String>> {
    let stage = pipeline.stage(source).context("no source stage")?;
    let own: Vec<String> = stage
        .outputs
        .iter()
        .filter(|o| o.name != sarex_pipeline::kinds::STATS_OUTPUT)
        .map(|o| format!("{source}.{}", o.name))
        .collect();
    if wanted.is_empty() {
        return Ok(own);
    }
    for w in wanted {
        anyhow::ensure!(
            own.contains(w),
            "--topics: `{w}` is not an output of the source stage `{source}` (it publishes {})",
            own.join(", ")
        );
    }
    Ok(wanted.to_vec())
}

/// Toggles the pause file on every line read from stdin (Enter), until stdin closes.
fn pause_control(pause: PathBuf) {
    let _ = std::thread::Builder::new()
        .name("play-pause".into())
        .spawn(move || {
            eprintln!("[sarex] paused: press Enter to start, Enter again to pause and resume");
            for line in std::io::stdin().lock().lines() {
                if line.is_err() {
                    return;
                }
                if pause.exists() {
                    let _ = std::fs::remove_file(&pause);
                    eprintln!("[sarex] playing");
                } else {
                    let _ = std::fs::write(&pause, b"");
                    eprintln!("[sarex] paused");
                }
            }
        });
}

/// The slowest `--rate`: a recorded second then takes about 11.6 days.
const MIN_RATE: f64 = 1e-6;
/// The fastest `--rate` that still paces (faster is `--as-fast-as-possible`).
const MAX_RATE: f64 = 1e6;

/// Plays the recording.
pub fn play(args: &PlayArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.rate.is_finite() && (MIN_RATE..=MAX_RATE).contains(&args.rate),
        "--rate {:e} is not between {MIN_RATE:e} and {MAX_RATE:e} (1 is real time; use --as-fast-as-possible for no pacing)",
        args.rate
    );
    anyhow::ensure!(
        args.start_offset.is_finite() && args.start_offset >= 0.0,
        "--start-offset must be a non-negative number of seconds"
    );
    if let Some(plot) = &args.plot {
        crate::commands::profile::check_plot_path(plot)?;
    }
    let file =
        std::fs::canonicalize(&args.file).with_context(|| format!("cannot read {}", args.file.display()))?;
    let pipeline = load_or_report(&args.pipeline)?;
    let source = pipeline.source().map(|s| s.name.clone()).with_context(|| {
        format!(
            "{}: no sensor-bridge stage to replay into",
            args.pipeline.display()
        )
    })?;
    let topics = replayed_topics(&pipeline, &source, &args.topics)?;
    let bytes = std::fs::read(&file).with_context(|| format!("cannot read {}", file.display()))?;
    let bag = sarex_record::bag::FileChannels::of(&bytes).is_ros2();
    let labels = match &args.labels {
        Some(l) => {
            Some(std::fs::canonicalize(l).with_context(|| format!("--labels: cannot read {}", l.display()))?)
        }
        None => None,
    };
    anyhow::ensure!(
        bag || labels.is_none(),
        "--labels is for a ROS 2 bag; {} is a SAREx recording",
        file.display()
    );
    let total = if bag {
        bag_messages(&bytes, &pipeline, &source)
    } else {
        let (total, present, problems) = count_messages(&bytes, &topics)?;
        for p in &problems {
            eprintln!("warning: {}: {p}; playing what is readable", file.display());
        }
        anyhow::ensure!(
            total > 0,
            "{} has no messages on {}; its topics: {}",
            file.display(),
            topics.join(", "),
            present.join(", ")
        );
        total
    };
    drop(bytes);
    // Start paused needs a run directory known in advance, for the pause file.
    let own_run_dir = (args.start_paused && args.control.run_dir.is_none())
        .then(|| std::env::temp_dir().join(format!("sarex-play-{}", std::process::id())));
    let run_dir = args.control.run_dir.clone().or_else(|| own_run_dir.clone());
    if let Some(dir) = &run_dir
        && args.start_paused
    {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        pause_control(sarex_sensor_bridge::replay::pause_file(dir, &source));
    }
    let run = RunArgs {
        file: args.pipeline.clone(),
        seed: None,
        control: RunControl {
            // Looping runs until Ctrl-C unless a limit is given.
            wall_time: args.control.wall_time.or(args.looped.then_some(1e9)),
            run_dir,
            ..args.control.clone()
        },
        record: args.record.clone(),
        recording: RecordingArgs {
            topics: args.record_topics.clone(),
            compression: sarex_record::write::Compression::ZSTD,
            no_compression: false,
        },
        record_foxglove: false,
        live: args.live.clone(),
        profiling: args.profiling.clone(),
        plot: args.plot.clone(),
        host: None,
        wait_for_hosts: None,
        replaying: file.file_name().map(|n| n.to_string_lossy().into_owned()),
    };
    let progress = (!args.looped).then(|| Progress {
        stage: pipeline.stage(&source).map_or(0, |s| s.index),
        total,
        label: file.file_name().map_or_else(
            || file.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        ),
    });
    let result = super::run::run_loaded(
        &pipeline,
        &run,
        overrides(&source, &file, args, &topics, labels.as_deref()),
        progress,
    );
    if let Some(dir) = own_run_dir {
        let _ = std::fs::remove_dir_all(dir);
    }
    result
}
