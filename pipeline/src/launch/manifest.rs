//! The run manifest: what a tool needs to attach to a running pipeline (`sarex record`,
//! `sarex profile`): the run's iceoryx2 prefix and its topics with their payload types.
//!
//! The launcher writes it to `<run-dir>/run.json` and registers it as
//! `<tmp>/sarex-runs/<id>.json` for the length of the run; the id is the run's prefix.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::model::Pipeline;

/// One topic of a run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ManifestTopic {
    /// `stage.output`: the publish-subscribe service.
    pub topic: String,
    /// The payload type name.
    pub type_name: String,
}

/// A running pipeline, as tools see it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunManifest {
    /// The run's id (its iceoryx2 prefix).
    pub id: String,
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// The launcher's process id.
    pub pid: u32,
    /// The pipeline's name.
    pub pipeline: String,
    /// The pipeline file.
    pub pipeline_path: PathBuf,
    /// The run directory.
    pub run_dir: PathBuf,
    /// The run's seed.
    pub seed: u64,
    /// Stage names, by index (the `stage` of trace hops).
    pub stages: Vec<String>,
    /// Every stage's data outputs (not `stats`), in file order.
    pub topics: Vec<ManifestTopic>,
}

impl RunManifest {
    /// The manifest of a run of `pipeline` under `prefix`.
    pub fn new(pipeline: &Pipeline, prefix: &str, run_dir: &Path, seed: u64) -> RunManifest {
        RunManifest {
            id: prefix.to_owned(),
            prefix: prefix.to_owned(),
            pid: std::process::id(),
            pipeline: pipeline.name.clone(),
            pipeline_path: pipeline.path.clone(),
            run_dir: run_dir.to_owned(),
            seed,
            stages: pipeline.stages.iter().map(|s| s.name.clone()).collect(),
            topics: pipeline
                .stages
                .iter()
                .flat_map(|s| {
                    // (the stats topic is the launcher's, with its own QoS: not a data topic)
                    let data = s.outputs.iter().filter(|o| o.name != crate::kinds::STATS_OUTPUT);
                    data.map(move |o| ManifestTopic {
                        topic: format!("{}.{}", s.name, o.name),
                        type_name: o.type_name.clone(),
                    })
                })
                .collect(),
        }
    }

    /// Writes `<run-dir>/run.json` and the registry entry.
    pub(crate) fn publish(&self) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(self.run_dir.join("run.json"), &text)?;
        std::fs::create_dir_all(runs_dir())?;
        let entry = registry_entry(&self.id);
        let tmp = entry.with_extension("json.tmp");
        std::fs::write(&tmp, text)?;
        std::fs::rename(tmp, entry)
    }

    /// Removes the registry entry.
    pub(crate) fn withdraw(&self) {
        let _ = std::fs::remove_file(registry_entry(&self.id));
    }
}

/// Where running pipelines are registered.
pub fn runs_dir() -> PathBuf {
    std::env::temp_dir().join("sarex-runs")
}

fn registry_entry(id: &str) -> PathBuf {
    runs_dir().join(format!("{id}.json"))
}

fn alive(pid: u32) -> bool {
    rustix::process::Pid::from_raw(pid as i32)
        .is_some_and(|pid| rustix::process::test_kill_process(pid).is_ok())
}

/// The pipelines running on this machine (entries of dead launchers are removed).
pub fn running_pipelines() -> Vec<RunManifest> {
    let Ok(entries) = std::fs::read_dir(runs_dir()) else {
        return Vec::new();
    };
    let mut runs: Vec<RunManifest> = entries
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .filter_map(|e| {
            let manifest: RunManifest = serde_json::from_slice(&std::fs::read(e.path()).ok()?).ok()?;
            if alive(manifest.pid) {
                Some(manifest)
            } else {
                let _ = std::fs::remove_file(e.path());
                None
            }
        })
        .collect();
    runs.sort_by(|a, b| a.id.cmp(&b.id));
    runs
}

/// The running pipeline `id`, or the only one running when `id` is `None`.
pub fn find_running(id: Option<&str>) -> Result<RunManifest, String> {
    let runs = running_pipelines();
    let list = || {
        runs.iter()
            .map(|r| format!("  {}  {} ({})", r.id, r.pipeline, r.pipeline_path.display()))
            .collect::<Vec<_>>()
            .join("\n")
    };
    match id {
        Some(id) => runs.iter().find(|r| r.id == id).cloned().ok_or_else(|| {
            if runs.is_empty() {
                format!("no pipeline run `{id}`: no pipeline is running")
            } else {
                format!("no pipeline run `{id}`; running:\n{}", list())
            }
        }),
        None => match runs.len() {
            0 => Err("no pipeline is running (start one with `sarex run`)".to_owned()),
            1 => Ok(runs[0].clone()),
            _ => Err(format!(
                "{} pipelines are running; choose one with --pipeline-run ID:\n{}",
                runs.len(),
                list()
            )),
        },
    }
}
