//! `sarex profile` (attached to a running pipeline, or over a recording) and the profiler
//! behind `sarex run --profile`: sample headers into a [`Profiler`], the table (or JSON) and
//! plot out.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{IsTerminal, Write};
use std::ops::ControlFlow;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use sarex_attach::profile::{ACTION_TYPE, choose_deadline, manifest_config};
use sarex_attach::{LiveProfile, ProfileHook, Stopped, until_stopped, with_stage_drops};
use sarex_pipeline::{RunReport, StageOutline};
use sarex_profile::{Profiler, ProfilerConfig, Report};
use sarex_record::codec::{MESSAGE_ENCODING, decode_header};
use sarex_record::read::{Channel, DamageKind, read_attachments_and_metadata, read_messages};

use crate::cli::{ProfileArgs, RunProfileArgs};

/// Stage statistics: not a data topic (no trace), skipped in recordings.
const STATS_TYPE: &str = sarex_ipc_types::type_names::STAGE_STATS;
/// How often the live table is redrawn.
const REDRAW: Duration = Duration::from_secs(1);

/// `sarex profile`: a recording's report, or a running pipeline's until Ctrl-C or its end.
pub fn profile(args: &ProfileArgs) -> anyhow::Result<()> {
    let deadline_ns = deadline_arg(args.deadline_ms)?;
    if let Some(plot) = &args.plot {
        check_plot_path(plot)?;
    }
    match &args.file {
        Some(file) => from_file(args, file, deadline_ns),
        None => live(args, deadline_ns),
    }
}

/// `--deadline-ms` in ns: a positive, finite number of ms.
fn deadline_arg(ms: Option<f64>) -> anyhow::Result<Option<u64>> {
    ms.map(|ms| {
        anyhow::ensure!(
            ms.is_finite() && ms > 0.0 && ms * 1e6 < u64::MAX as f64,
            "--deadline-ms must be a positive number of milliseconds"
        );
        Ok((ms * 1e6).round() as u64)
    })
    .transpose()
}

/// Fails early (before a run) on a plot file whose extension the plotter cannot write.
pub(crate) fn check_plot_path(path: &Path) -> anyhow::Result<()> {
    sarex_profile::canvas::check_path(path)?;
    Ok(())
}

/// The table on stdout, or the JSON with `json`; the plot to `plot`.
fn emit(profiler: &Profiler, json: bool, plot: Option<&Path>) -> anyhow::Result<()> {
    let report = profiler.report();
    let text = match json {
        true => format!("{}\n", serde_json::to_string_pretty(&report.to_json())?),
        false => report.to_string(),
    };
    std::io::stdout()
        .lock()
        .write_all(text.as_bytes())
        .context("stdout")?;
    if let Some(path) = plot {
        profiler.plot(path).context("plot")?;
        eprintln!("plot written to {}", path.display());
    }
    Ok(())
}

/// `sarex profile` attached to a running pipeline.
fn live(args: &ProfileArgs, deadline_ns: Option<u64>) -> anyhow::Result<()> {
    let manifest = sarex_pipeline::find_running(args.pipeline_run.as_deref()).map_err(anyhow::Error::msg)?;
    // Installs iceoryx2's SIGINT/SIGTERM handler, which records Ctrl-C for the loop below.
    let _ = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
    let live = LiveProfile::start(&manifest, manifest_config(&manifest, deadline_ns), true)?;
    eprintln!(
        "profiling {} topics of `{}` (run {}); Ctrl-C to stop",
        manifest.topics.len(),
        manifest.pipeline,
        manifest.id
    );
    let redraw = std::io::stderr().is_terminal();
    let mut drawn = Instant::now();
    let stopped = until_stopped(&manifest, || {
        if redraw && drawn.elapsed() >= REDRAW {
            // Home, clear to the end of the screen, the table so far.
            eprint!(
                "\x1b[H\x1b[J`{}` (run {}), Ctrl-C to stop\n{}",
                manifest.pipeline,
                manifest.id,
                live.report()
            );
            drawn = Instant::now();
        }
    });
    if stopped == Stopped::RunEnded {
        eprintln!("the run has ended");
    }
    let (profiler, stage_drops) = live.stop()?;
    emit(
        &with_stage_drops(profiler, &stage_drops),
        args.json,
        args.plot.as_deref(),
    )
}

/// The stage names of a recording, by index: from its `pipeline.toml` attachment, else the
/// pipeline file its `sarex.run` record names (if it is still there); empty if neither.
fn recording_stages(bytes: &[u8]) -> Vec<StageOutline> {
    let extras = read_attachments_and_metadata(bytes);
    let attached = extras
        .attachments
        .iter()
        .find(|a| a.name == "pipeline.toml")
        .and_then(|a| std::str::from_utf8(a.data).ok())
        .map(str::to_owned);
    let named = || {
        let run = extras.metadata.iter().find(|m| m.name == "sarex.run")?;
        std::fs::read_to_string(run.entries.get("pipeline_path")?).ok()
    };
    attached
        .or_else(named)
        .and_then(|text| sarex_pipeline::outline(&text).ok())
        .unwrap_or_default()
}

/// The hops that crossed into the recording host over the link, as its `sarex.run` record
/// lists them (a recording of `sarex run --host`); none for another recording, or one whose
/// entry cannot be read.
fn recorded_linked_hops(bytes: &[u8]) -> Vec<(u32, u32, String)> {
    let extras = read_attachments_and_metadata(bytes);
    let hops = extras
        .metadata
        .iter()
        .find(|m| m.name == "sarex.run")
        .and_then(|run| run.entries.get(sarex_pipeline::launch::RECORDED_LINKED_HOPS))
        .and_then(|text| sarex_pipeline::launch::parse_linked_hops(text))
        .unwrap_or_default();
    sarex_pipeline::launch::named_linked_hops(hops)
}

/// Whether messages of `channel` are sarex samples with a trace (bincode, a `sarex/...`
/// schema, not stage statistics).
fn profiled(channel: &Channel) -> bool {
    channel.message_encoding == MESSAGE_ENCODING
        && channel
            .schema
            .as_ref()
            .is_some_and(|s| s.name.starts_with("sarex/") && s.name != STATS_TYPE)
}

/// What the first pass over a recording learns: the action topics, and each topic's stage
/// index (the stage of its samples' last hop).
#[derive(Default)]
struct Survey {
    action_topics: BTreeSet<String>,
    stage_of_topic: BTreeMap<u32, String>,
}

fn survey(bytes: &[u8]) -> Survey {
    let mut survey = Survey::default();
    read_messages(bytes, |m| {
        if profiled(m.channel) {
            if m.channel.schema.as_ref().is_some_and(|s| s.name == ACTION_TYPE) {
                survey.action_topics.insert(m.channel.topic.clone());
            }
            if let Ok(header) = decode_header(m.data)
                && let Some(last) = header.trace().last()
                && let Some((stage, _)) = m.channel.topic.split_once('.')
            {
                survey
                    .stage_of_topic
                    .entry(last.stage)
                    .or_insert_with(|| stage.to_owned());
            }
        }
        ControlFlow::Continue(())
    });
    survey
}

/// `sarex profile FILE.mcap`: two passes over the file (the first finds the action topics,
/// so the second can feed a profiler configured with them).
fn from_file(args: &ProfileArgs, path: &Path, deadline_ns: Option<u64>) -> anyhow::Result<()> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let stages = recording_stages(&bytes);
    let survey = survey(&bytes);
    let mut stage_names: Vec<String> = stages.iter().map(|s| s.name.clone()).collect();
    if stage_names.is_empty() {
        // No pipeline file: a topic `stage.output` names the stage of its samples' last hop.
        let count = survey
            .stage_of_topic
            .keys()
            .next_back()
            .map_or(0, |&i| i as usize + 1);
        stage_names = (0..count as u32)
            .map(|i| {
                survey
                    .stage_of_topic
                    .get(&i)
                    .cloned()
                    .unwrap_or_else(|| format!("stage {i}"))
            })
            .collect();
    }
    let mut profiler = Profiler::new(ProfilerConfig {
        stage_names,
        linked_hops: recorded_linked_hops(&bytes),
        end_to_end_topics: survey.action_topics.into_iter().collect(),
        deadline_ns: choose_deadline(
            deadline_ns,
            stages
                .iter()
                .filter_map(|s| Some((s.kind.as_deref()?, &s.params))),
        ),
        // A file is read in log-time order, but nothing needs bounding here: remember every
        // hop, so that no amount of reordering in the file makes one stale.
        dedup_window_ns: None,
    });
    let mut skipped: BTreeSet<String> = BTreeSet::new();
    let mut undecodable: BTreeMap<String, u64> = BTreeMap::new();
    let outcome = read_messages(&bytes, |m| {
        if !profiled(m.channel) {
            skipped.insert(m.channel.topic.clone());
        } else {
            match decode_header(m.data) {
                Ok(header) => profiler.observe(&m.channel.topic, &header),
                Err(_) => *undecodable.entry(m.channel.topic.clone()).or_default() += 1,
            }
        }
        ControlFlow::Continue(())
    });
    if let Some(damage) = &outcome.damage
        && damage.kind == DamageKind::NotMcap
    {
        bail!("{}: {}", path.display(), damage.message);
    }
    emit(&profiler, args.json, args.plot.as_deref())?;
    if !skipped.is_empty() {
        let list: Vec<&str> = skipped.iter().map(String::as_str).collect();
        eprintln!(
            "not profiled (not sarex samples with a trace): {}",
            list.join(", ")
        );
    }
    for (topic, n) in &undecodable {
        eprintln!("warning: {n} messages on `{topic}` have no readable sample header (not profiled)");
    }
    for note in &outcome.skipped {
        eprintln!("note: {note}");
    }
    if let Some(damage) = &outcome.damage {
        bail!(
            "{}: damaged at byte {}: {}; the profile covers what was readable before it",
            path.display(),
            damage.offset,
            damage.message
        );
    }
    if let Some(first) = outcome.bad_records.first() {
        let n = outcome.bad_records.len();
        bail!(
            "{}: {n} unreadable record{} (the profile covers the rest), the first at byte {}: {}",
            path.display(),
            if n == 1 { "" } else { "s" },
            first.offset,
            first.message
        );
    }
    Ok(())
}

/// The profiler of `sarex run --profile`: [`ProfileHook`] and what to do with its report.
pub struct RunProfile<'a> {
    args: &'a RunProfileArgs,
    /// The hook to hand the launcher.
    pub hook: ProfileHook,
}

impl<'a> RunProfile<'a> {
    /// Profiling as `args` say; fails on a plot file it cannot write.
    pub fn new(args: &'a RunProfileArgs) -> anyhow::Result<Self> {
        if let Some(plot) = &args.profile_plot {
            check_plot_path(plot)?;
        }
        Ok(RunProfile {
            args,
            hook: ProfileHook::default(),
        })
    }

    /// After the run: prints the table and writes `--profile-json` and `--profile-plot`;
    /// returns the report.
    pub fn finish(self, run: &RunReport) -> anyhow::Result<Report> {
        let profiler = self.hook.into_profiler(run)?;
        let report = profiler.report();
        print!("{report}");
        if let Some(path) = &self.args.profile_json {
            crate::files::write_json(path, &report.to_json())?;
        }
        if let Some(path) = &self.args.profile_plot {
            profiler.plot(path).context("plot")?;
        }
        Ok(report)
    }
}
