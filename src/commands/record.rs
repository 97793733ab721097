//! `sarex record` (attach to a running pipeline) and the recorder behind `sarex run --record`.

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use sarex_pipeline::{RunHooks, RunManifest};
use sarex_record::recorder::{RecordOptions, RecordReport, Recorder};
use sarex_record::write::{Compression, Provenance, Topic};

use crate::cli::{RecordArgs, RecordingArgs};

/// Every data topic of a running pipeline, as the recorder and the profiler tap them.
pub fn manifest_topics(manifest: &RunManifest) -> Vec<Topic> {
    manifest
        .topics
        .iter()
        .map(|t| Topic {
            name: t.topic.clone(),
            type_name: t.type_name.clone(),
        })
        .collect()
}

/// The manifest's topics chosen by `--topics` (`stage.output` or `stage.*`; none: all).
pub fn select_topics(manifest: &RunManifest, wanted: &[String]) -> anyhow::Result<Vec<Topic>> {
    let all = manifest_topics(manifest);
    if wanted.is_empty() {
        return Ok(all);
    }
    let mut chosen: Vec<Topic> = Vec::new();
    for pattern in wanted.iter().map(|w| w.trim()).filter(|w| !w.is_empty()) {
        let matches: Vec<&Topic> = match pattern.strip_suffix(".*") {
            Some(stage) => all
                .iter()
                .filter(|t| t.name.split_once('.').is_some_and(|(s, _)| s == stage))
                .collect(),
            None => all.iter().filter(|t| t.name == pattern).collect(),
        };
        anyhow::ensure!(
            !matches.is_empty(),
            "--topics: `{pattern}` is not a topic of pipeline `{}`; its topics are: {}",
            manifest.pipeline,
            all.iter().map(|t| t.name.as_str()).collect::<Vec<_>>().join(", ")
        );
        for t in matches {
            if !chosen.contains(t) {
                chosen.push(t.clone());
            }
        }
    }
    Ok(chosen)
}

fn options(
    manifest: &RunManifest,
    args: &RecordingArgs,
    path: &Path,
    from_start: bool,
) -> anyhow::Result<RecordOptions> {
    Ok(RecordOptions {
        prefix: manifest.prefix.clone(),
        topics: select_topics(manifest, &args.topics)?,
        path: path.to_owned(),
        compression: if args.no_compression {
            Compression::None
        } else {
            Compression::Zstd
        },
        provenance: Provenance {
            pipeline_name: manifest.pipeline.clone(),
            pipeline_path: Some(manifest.pipeline_path.clone()),
            pipeline_text: std::fs::read_to_string(&manifest.pipeline_path).ok(),
            seed: Some(manifest.seed),
            extra: [("run".to_owned(), manifest.id.clone())].into(),
        },
        foxglove: args.foxglove,
        from_start,
    })
}

/// A finished recording is complete only when no sample was lost.
pub fn check_report(report: &RecordReport) -> anyhow::Result<()> {
    let lost: Vec<String> = report
        .topics
        .iter()
        .filter(|t| t.lost > 0)
        .map(|t| format!("{} {}", t.topic, t.lost))
        .collect();
    anyhow::ensure!(
        lost.is_empty(),
        "the recording {} is incomplete: {} samples were lost ({})",
        report.path.display(),
        report.lost(),
        lost.join(", ")
    );
    Ok(())
}

/// The recorder as launcher hooks: subscribes before the first stage starts, stops after the
/// last has exited.
pub struct RecordHook<'a> {
    args: &'a RecordingArgs,
    path: &'a Path,
    recorder: Option<Recorder>,
    /// The report, once the run is over.
    pub report: Option<anyhow::Result<RecordReport>>,
}

impl<'a> RecordHook<'a> {
    /// A hook recording into `path`.
    pub fn new(args: &'a RecordingArgs, path: &'a Path) -> Self {
        RecordHook {
            args,
            path,
            recorder: None,
            report: None,
        }
    }
}

impl RunHooks for RecordHook<'_> {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        let options = options(run, self.args, self.path, true).map_err(|e| format!("{e:#}"))?;
        let recorder = Recorder::start(options).map_err(|e| format!("recorder: {e}"))?;
        self.recorder = Some(recorder);
        Ok(())
    }

    fn after_stages(&mut self) {
        if let Some(recorder) = self.recorder.take() {
            self.report = Some(recorder.stop().context("recorder"));
        }
    }
}

/// Calls `tick` every 100 ms until Ctrl-C or the end of the run `manifest` (what a tool
/// attached to a running pipeline waits for).
pub fn until_stopped(manifest: &RunManifest, mut tick: impl FnMut()) {
    loop {
        std::thread::sleep(Duration::from_millis(100));
        if iceoryx2_bb_posix::signal::SignalHandler::termination_requested() {
            return;
        }
        if !sarex_pipeline::running_pipelines()
            .iter()
            .any(|r| r.id == manifest.id)
        {
            eprintln!("the run has ended");
            return;
        }
        tick();
    }
}

/// `sarex record`: until Ctrl-C, or until the run ends.
pub fn record(args: &RecordArgs) -> anyhow::Result<()> {
    let manifest = sarex_pipeline::find_running(args.pipeline_run.as_deref()).map_err(anyhow::Error::msg)?;
    let options = options(&manifest, &args.recording, &args.output, false)?;
    let topics = options.topics.len();
    let recorder = Recorder::start(options).context("recorder")?;
    eprintln!(
        "recording {topics} topics of `{}` (run {}) into {}; Ctrl-C to stop",
        manifest.pipeline,
        manifest.id,
        args.output.display()
    );
    until_stopped(&manifest, || {});
    let report = recorder.stop().context("recorder")?;
    print!("{report}");
    check_report(&report)
}
