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
    let mut options = recorder_options(manifest, select_topics(manifest, &args.topics)?, path, from_start);
    if args.no_compression {
        options.compression = Compression::None;
    }
    options.foxglove = args.foxglove;
    Ok(options)
}

/// The recorder's options for `topics` of the run `manifest` into `path`: zstd, no Foxglove
/// channels, the run's provenance (pipeline file, seed, run id).
pub fn recorder_options(
    manifest: &RunManifest,
    topics: Vec<Topic>,
    path: &Path,
    from_start: bool,
) -> RecordOptions {
    RecordOptions {
        prefix: manifest.prefix.clone(),
        topics,
        path: path.to_owned(),
        compression: Compression::Zstd,
        provenance: Provenance {
            pipeline_name: manifest.pipeline.clone(),
            pipeline_path: Some(manifest.pipeline_path.clone()),
            pipeline_text: std::fs::read_to_string(&manifest.pipeline_path).ok(),
            seed: Some(manifest.seed),
            extra: [("run".to_owned(), manifest.id.clone())].into(),
        },
        foxglove: false,
        from_start,
    }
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

/// A recording made from the start of a run (`--record`) holds every sample each stage sent:
/// the topic's count in the file against the `sent` count in the stage's summary. This also
/// catches what sequence gaps cannot, a topic's last samples. Stages that restarted (their
/// summary counts only the last process) or wrote no summary are not checked.
pub fn check_complete(recording: &RecordReport, run: &sarex_pipeline::RunReport) -> anyhow::Result<()> {
    let short: Vec<String> = recording
        .topics
        .iter()
        .filter_map(|t| {
            let (stage, output) = t.topic.split_once('.')?;
            let stage = run.stages.iter().find(|s| s.name == stage && s.restarts == 0)?;
            let sent = stage.summary.as_ref()?.get("sent")?.get(output)?.as_u64()?;
            (t.messages < sent).then(|| format!("{} {} of {sent}", t.topic, t.messages))
        })
        .collect();
    anyhow::ensure!(
        short.is_empty(),
        "the recording {} is incomplete: it holds fewer samples than the stages sent ({})",
        recording.path.display(),
        short.join(", ")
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

#[cfg(test)]
mod tests {
    use sarex_pipeline::{Outcome, RunReport, StageReport, StageState};
    use sarex_record::recorder::TopicReport;

    use super::*;

    fn stage(name: &str, restarts: u32, sent: serde_json::Value) -> StageReport {
        let mut summary = serde_json::Map::new();
        summary.insert("sent".into(), sent);
        StageReport {
            name: name.into(),
            state: StageState::Stopped,
            restarts,
            last_exit: None,
            pids: Vec::new(),
            error: None,
            summary: Some(summary),
            summary_error: None,
            last_stats: None,
        }
    }

    fn recorded(topics: &[(&str, u64)]) -> RecordReport {
        RecordReport {
            path: "run.mcap".into(),
            topics: topics
                .iter()
                .map(|&(topic, messages)| TopicReport {
                    topic: topic.into(),
                    messages,
                    bytes: 0,
                    lost: 0,
                    encode_errors: 0,
                    foxglove_errors: 0,
                })
                .collect(),
            duration_s: 1.0,
            file_bytes: 0,
            max_backlog: 0,
        }
    }

    fn run(stages: Vec<StageReport>) -> RunReport {
        RunReport {
            pipeline: "p".into(),
            outcome: Outcome::EpisodeEnd,
            wall_time: Duration::from_secs(1),
            prefix: "sx".into(),
            run_dir: "run".into(),
            run_dir_kept: false,
            stages,
            leftovers: Vec::new(),
        }
    }

    #[test]
    fn a_recording_short_of_what_a_stage_sent_is_incomplete_unless_the_stage_restarted() {
        let sent = serde_json::json!({"action": 19, "values": 18});
        let whole = recorded(&[("policy.action", 19), ("policy.values", 18)]);
        let short = recorded(&[("policy.action", 19), ("policy.values", 17)]);
        assert!(check_complete(&whole, &run(vec![stage("policy", 0, sent.clone())])).is_ok());
        let err = check_complete(&short, &run(vec![stage("policy", 0, sent.clone())]))
            .unwrap_err()
            .to_string();
        assert!(err.contains("policy.values 17 of 18"), "{err}");
        assert!(!err.contains("policy.action"), "{err}");
        // a restarted stage's summary counts only its last process
        assert!(check_complete(&short, &run(vec![stage("policy", 1, sent)])).is_ok());
    }
}
