//! The recorder attached to a run: its options for the run's topics, [`RecordHook`] for the
//! launcher, and the checks that a recording holds everything.

use std::path::Path;

use sarex_pipeline::{RunHooks, RunManifest, RunReport};
use sarex_record::recorder::{RecordOptions, RecordReport, Recorder};
use sarex_record::write::{Compression, Provenance, Topic};

use crate::AttachError;

/// Every data topic of a running pipeline, as the recorder and the profiler tap them.
pub fn manifest_topics(manifest: &RunManifest) -> Vec<Topic> {
    let topic = |t: &sarex_pipeline::launch::ManifestTopic| Topic {
        name: t.topic.clone(),
        type_name: t.type_name.clone(),
    };
    manifest.topics.iter().map(topic).collect()
}

/// The manifest's topics chosen by `wanted` (`stage.output` or `stage.*`; none: all), each
/// once, in the order asked for.
pub fn select_topics(manifest: &RunManifest, wanted: &[String]) -> Result<Vec<Topic>, AttachError> {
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
        if matches.is_empty() {
            return Err(AttachError::UnknownTopic {
                pattern: pattern.to_owned(),
                pipeline: manifest.pipeline.clone(),
                topics: all.iter().map(|t| t.name.clone()).collect(),
            });
        }
        for t in matches {
            if !chosen.contains(t) {
                chosen.push(t.clone());
            }
        }
    }
    Ok(chosen)
}

/// What to record of a run and how (`--topics`, `--compression`, `--foxglove`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordingChoice {
    /// Topic patterns (`stage.output`, `stage.*`); empty: every data topic.
    pub topics: Vec<String>,
    /// How chunks are compressed.
    pub compression: Compression,
    /// Add Foxglove-viewable JSON channels derived from the sarex messages.
    pub foxglove: bool,
}

/// The recorder's options for `topics` of the run `manifest` into `path`: zstd, no Foxglove
/// channels, the run's provenance (pipeline file, seed, run id). `from_start`: the run has not
/// started yet, so a topic's first sample must be its sequence 0.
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
        compression: Compression::ZSTD,
        provenance: Provenance {
            pipeline_name: manifest.pipeline.clone(),
            pipeline_path: Some(manifest.pipeline_path.clone()),
            pipeline_text: std::fs::read_to_string(&manifest.pipeline_path).ok(),
            seed: Some(manifest.seed),
            extra: std::iter::once(("run".to_owned(), manifest.id.clone()))
                .chain(manifest.placement_entries())
                .collect(),
        },
        foxglove: false,
        from_start,
    }
}

/// [`recorder_options`] for what `choice` asks of the run.
pub fn chosen_options(
    manifest: &RunManifest,
    choice: &RecordingChoice,
    path: &Path,
    from_start: bool,
) -> Result<RecordOptions, AttachError> {
    let mut options = recorder_options(
        manifest,
        select_topics(manifest, &choice.topics)?,
        path,
        from_start,
    );
    options.compression = choice.compression;
    options.foxglove = choice.foxglove;
    Ok(options)
}

/// A finished recording is complete only when no sample was lost.
pub fn check_report(report: &RecordReport) -> Result<(), AttachError> {
    let lost: Vec<String> = report
        .topics
        .iter()
        .filter(|t| t.lost > 0)
        .map(|t| format!("{} {}", t.topic, t.lost))
        .collect();
    match lost.is_empty() {
        true => Ok(()),
        false => Err(AttachError::Incomplete {
            path: report.path.display().to_string(),
            what: format!("{} samples were lost ({})", report.lost(), lost.join(", ")),
        }),
    }
}

/// A recording made from the start of a run (`--record`) holds every sample each stage sent:
/// the topic's count in the file against the `sent` count in the stage's summary. This also
/// catches what sequence gaps cannot, a topic's last samples. Stages that restarted (their
/// summary counts only the last process) or wrote no summary are not checked.
pub fn check_complete(recording: &RecordReport, run: &RunReport) -> Result<(), AttachError> {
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
    match short.is_empty() {
        true => Ok(()),
        false => Err(AttachError::Incomplete {
            path: recording.path.display().to_string(),
            what: format!(
                "it holds fewer samples than the stages sent ({})",
                short.join(", ")
            ),
        }),
    }
}

/// The recorder as launcher hooks: subscribes before the first stage starts, stops after the
/// last has exited.
pub struct RecordHook<'a> {
    choice: &'a RecordingChoice,
    path: &'a Path,
    recorder: Option<Recorder>,
    /// The report, once the run is over.
    pub report: Option<Result<RecordReport, AttachError>>,
}

impl<'a> RecordHook<'a> {
    /// A hook recording what `choice` asks into `path`.
    pub fn new(choice: &'a RecordingChoice, path: &'a Path) -> Self {
        RecordHook {
            choice,
            path,
            recorder: None,
            report: None,
        }
    }
}

impl RunHooks for RecordHook<'_> {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        let options = chosen_options(run, self.choice, self.path, true).map_err(|e| e.to_string())?;
        let recorder = Recorder::start(options).map_err(|e| format!("recorder: {e}"))?;
        self.recorder = Some(recorder);
        Ok(())
    }

    fn after_stages(&mut self) {
        if let Some(recorder) = self.recorder.take() {
            self.report = Some(recorder.stop().map_err(AttachError::from));
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use sarex_pipeline::{Outcome, StageReport, StageState};
    use sarex_record::recorder::TopicReport;

    use super::*;

    fn manifest() -> RunManifest {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/default.toml");
        let pipeline = sarex_pipeline::load(file).unwrap();
        RunManifest::new(&pipeline, "sxa_", &std::env::temp_dir(), 1)
    }

    fn names(topics: &[Topic]) -> Vec<&str> {
        topics.iter().map(|t| t.name.as_str()).collect()
    }

    #[test]
    fn topics_are_chosen_by_name_or_stage_once_each_in_the_order_asked() {
        let manifest = manifest();
        assert_eq!(
            select_topics(&manifest, &[]).unwrap().len(),
            manifest.topics.len()
        );
        let wanted = ["policy.action", "sensor.*", "sensor.pose"].map(String::from);
        let chosen = select_topics(&manifest, &wanted).unwrap();
        assert_eq!(
            names(&chosen),
            [
                "policy.action",
                "sensor.depth",
                "sensor.segmentation",
                "sensor.pose",
                "sensor.map",
                "sensor.truth"
            ]
        );
        let error = select_topics(&manifest, &["policy.nope".into()]).unwrap_err();
        let shown = error.to_string();
        assert!(
            shown.contains("`policy.nope` is not a topic") && shown.contains("policy.action"),
            "{shown}"
        );
    }

    fn stage(name: &str, restarts: u32, sent: serde_json::Value) -> StageReport {
        let mut summary = serde_json::Map::new();
        summary.insert("sent".into(), sent);
        StageReport {
            name: name.into(),
            state: StageState::Stopped,
            restarts,
            recoveries: Vec::new(),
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
            stalls: Vec::new(),
            host: None,
            link: None,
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
