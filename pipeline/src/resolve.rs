//! The launcher's side of the stage contract: what each stage process of a run is handed.
//!
//! The launcher validates the file once ([`crate::load`]), applies the command line's
//! overrides ([`Pipeline::with_overrides`]), and writes each stage's [`StageLaunch`] to
//! `<run-dir>/config/<stage>.json` before it starts any stage; a stage (and every restart
//! of it) starts as `PROGRAM --config FILE` and reads nothing else
//! ([`sarex_stage_runtime::process`]).

use std::path::{Path, PathBuf};

use sarex_stage_runtime::process::StageLaunch;
use sarex_stage_runtime::{InputSource, StageConfig};

use crate::model::{Pipeline, Stage};

/// Subscriber queue depth of an input that gives none.
pub const DEFAULT_QUEUE: usize = 4;

/// What a run gives every stage besides its section of the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunPlace {
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The run directory.
    pub run_dir: PathBuf,
    /// The run's seed.
    pub seed: u64,
    /// The run's step budget.
    pub max_steps: u64,
}

/// Stage `stage` of `pipeline` as its process receives it in the run `run`.
pub fn stage_launch(pipeline: &Pipeline, stage: &Stage, run: &RunPlace) -> StageLaunch {
    let inputs = stage.inputs.iter().map(|input| {
        let spec = InputSource {
            service: input.service_name(),
            queue: input.queue.map_or(DEFAULT_QUEUE, |q| q as usize),
        };
        (input.name.clone(), spec)
    });
    StageLaunch {
        kind: stage.kind.clone(),
        config: StageConfig {
            name: stage.name.clone(),
            index: stage.index as u32,
            params: stage.params.clone(),
            inputs: inputs.collect(),
            prefix: run.prefix.clone(),
            run_dir: run.run_dir.clone(),
            seed: run.seed,
            max_steps: run.max_steps,
            busy_poll: stage.busy_poll,
            debug_delay_ms: stage.debug_delay_ms,
            base_dir: pipeline.dir().to_path_buf(),
        },
        launcher_pid: Some(std::process::id()),
    }
}

/// Writes every stage's configuration file for the run `run` of `pipeline`; the paths, in
/// stage order.
pub fn write_stage_configs(pipeline: &Pipeline, run: &RunPlace) -> std::io::Result<Vec<PathBuf>> {
    let paths = pipeline.stages.iter().map(|stage| {
        let launch = stage_launch(pipeline, stage, run);
        launch.write().map_err(|e| {
            std::io::Error::new(e.kind(), format!("stage `{}`'s configuration: {e}", stage.name))
        })
    });
    paths.collect()
}

/// Reads back the configurations a run in `run_dir` handed its stages (`sarex profile` of a
/// running pipeline reads what the stages were given, overrides included); a stage whose
/// file is missing or unreadable is left out.
pub fn read_stage_configs(run_dir: &Path, stages: &[String]) -> Vec<StageLaunch> {
    let path = |name: &String| sarex_stage_runtime::process::config_path(run_dir, name);
    stages
        .iter()
        .filter_map(|name| StageLaunch::read(&path(name)).ok())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_stage_gets_its_resolved_section_and_the_run_s_place() {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/default.toml");
        let sets = [crate::ParamOverride::parse("policy.gamma=0.5").unwrap()];
        let pipeline = crate::load(&file).unwrap().with_overrides(&sets).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let run = RunPlace {
            prefix: "sxr_".into(),
            run_dir: dir.path().to_path_buf(),
            seed: 42,
            max_steps: 17,
        };
        let paths = write_stage_configs(&pipeline, &run).unwrap();
        assert_eq!(paths.len(), pipeline.stages.len());
        let names: Vec<String> = pipeline.stages.iter().map(|s| s.name.clone()).collect();
        let read = read_stage_configs(dir.path(), &names);
        assert_eq!(read.len(), 5);
        let policy = &read[4];
        assert_eq!(
            (
                policy.kind.as_str(),
                policy.config.name.as_str(),
                policy.config.index
            ),
            ("policy", "policy", 4)
        );
        assert_eq!(policy.config.params["gamma"], toml::Value::Float(0.5));
        assert_eq!((policy.config.seed, policy.config.max_steps), (42, 17));
        assert_eq!(policy.config.inputs["basis"].service, "valuemap.basis");
        assert_eq!(policy.config.inputs["basis"].queue, DEFAULT_QUEUE);
        assert_eq!(policy.config.base_dir, pipeline.dir());
        // The path parameters are absolute: the stage needs no other file to find them.
        assert!(Path::new(policy.config.params["weights"].as_str().unwrap()).is_absolute());
    }
}
