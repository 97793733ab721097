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
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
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
    /// The data topics (not `stats`) present in this run's shared memory, in file order:
    /// every stage's outputs, or on one host of a pipeline placed on several, the outputs of
    /// its own stages and the topics its stages take from other hosts.
    pub topics: Vec<ManifestTopic>,
    /// The host this run is (`sarex run --host NAME`); None when the file places no stage.
    #[serde(default)]
    pub host: Option<String>,
    /// The topics of `topics` that arrive from another host over the link.
    #[serde(default)]
    pub bridged: Vec<String>,
    /// The hops (publishing stage, taking stage, by index) that cross from another host to
    /// this one: the profiler's rows `sensor → adapter (zenoh)`.
    #[serde(default)]
    pub linked_hops: Vec<(u32, u32)>,
}

/// The name a profile gives a hop that crossed hosts (`sensor → adapter (zenoh)`).
pub const LINK_NAME: &str = "zenoh";

/// Hops that crossed hosts (publishing, taking stage), each named [`LINK_NAME`]: what the
/// profiler's configuration takes, from a run's manifest or a recording's entry alike.
pub fn named_linked_hops(hops: impl IntoIterator<Item = (u32, u32)>) -> Vec<(u32, u32, String)> {
    hops.into_iter()
        .map(|(from, to)| (from, to, LINK_NAME.to_owned()))
        .collect()
}

/// The `sarex.run` entry of a recording that names the host it was recorded on.
pub const RECORDED_HOST: &str = "host";
/// The `sarex.run` entry of a recording that lists the hops crossing into its host
/// ([`RunManifest::placement_entries`]).
pub const RECORDED_LINKED_HOPS: &str = "linked_hops";

/// The hops of a [`RECORDED_LINKED_HOPS`] entry (`"0>1 0>3"`); `None` if any is not
/// `FROM>TO` with stage indices.
pub fn parse_linked_hops(text: &str) -> Option<Vec<(u32, u32)>> {
    text.split_whitespace()
        .map(|hop| {
            let (from, to) = hop.split_once('>')?;
            Some((from.parse().ok()?, to.parse().ok()?))
        })
        .collect()
}

impl RunManifest {
    /// The manifest of a run of `pipeline` under `prefix`.
    pub fn new(pipeline: &Pipeline, prefix: &str, run_dir: &Path, seed: u64) -> RunManifest {
        Self::for_host(pipeline, prefix, run_dir, seed, None)
    }

    /// The manifest of host `host`'s run of `pipeline` (every host's when `None`).
    pub fn for_host(
        pipeline: &Pipeline,
        prefix: &str,
        run_dir: &Path,
        seed: u64,
        host: Option<&str>,
    ) -> RunManifest {
        let bridged: Vec<String> = match host {
            Some(host) => pipeline
                .crossings()
                .into_iter()
                .filter(|c| c.to_hosts.iter().any(|h| h == host))
                .map(|c| c.topic)
                .collect(),
            None => Vec::new(),
        };
        let linked_hops = pipeline
            .stages
            .iter()
            .filter(|s| host.is_some() && pipeline.runs_on(s, host))
            .flat_map(|s| {
                let bridged = &bridged;
                s.inputs
                    .iter()
                    .filter(move |i| bridged.contains(&i.service_name()))
                    .map(move |i| (i.stage_index as u32, s.index as u32))
            })
            .collect();
        RunManifest {
            linked_hops,
            host: host.map(str::to_owned),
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
                    let local = pipeline.runs_on(s, host);
                    let bridged = &bridged;
                    data.filter_map(move |o| {
                        let topic = format!("{}.{}", s.name, o.name);
                        (local || bridged.contains(&topic)).then(|| ManifestTopic {
                            topic,
                            type_name: o.type_name.clone(),
                        })
                    })
                })
                .collect(),
            bridged,
        }
    }

    /// What a recording of this run says of its place, as entries of its `sarex.run`
    /// record: the host ([`RECORDED_HOST`]) and the hops that cross into it
    /// ([`RECORDED_LINKED_HOPS`], `"0>1 0>3"`: publishing and taking stage by index), so
    /// that `sarex profile FILE` gives a bridged hop its own row as the live profile does.
    /// Nothing for a run that is not placed.
    pub fn placement_entries(&self) -> Vec<(String, String)> {
        let Some(host) = &self.host else {
            return Vec::new();
        };
        let hops: Vec<String> = self
            .linked_hops
            .iter()
            .map(|(from, to)| format!("{from}>{to}"))
            .collect();
        vec![
            (RECORDED_HOST.to_owned(), host.clone()),
            (RECORDED_LINKED_HOPS.to_owned(), hops.join(" ")),
        ]
    }

    /// Writes `<run-dir>/run.json` and the registry entry.
    pub(crate) fn publish(&self) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(self.run_dir.join("run.json"), &text)?;
        private_dir(&runs_dir())?;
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

/// Creates `dir` private to this user (0700) if it is missing, and checks that it is a
/// directory (not a link) this user owns: the registry tells tools which shared memory to
/// open, so another user's directory is refused. One of this user's that others may use (an
/// older sarex made it 0755) is made private again; the entries are read only from files this
/// user owns.
pub fn private_dir(dir: &Path) -> std::io::Result<()> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt};
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(e),
    }
    let meta = std::fs::symlink_metadata(dir)?;
    let me = rustix::process::geteuid().as_raw();
    let refuse = |why: String| {
        Err(std::io::Error::new(
            std::io::ErrorKind::PermissionDenied,
            format!(
                "{}: {why}; refusing to use it for the run registry",
                dir.display()
            ),
        ))
    };
    if !meta.is_dir() {
        return refuse("not a directory".into());
    }
    if meta.uid() != me {
        return refuse(format!(
            "owned by uid {}, not by this user (uid {me})",
            meta.uid()
        ));
    }
    if meta.mode() & 0o077 != 0 {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))?;
    }
    Ok(())
}

fn owned_by_me(meta: &std::fs::Metadata) -> bool {
    use std::os::unix::fs::MetadataExt;
    meta.uid() == rustix::process::geteuid().as_raw()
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
    // (a registry others could have written is not read: its manifests name shared memory)
    if private_dir(&runs_dir()).is_err() {
        return Vec::new();
    }
    let Ok(entries) = std::fs::read_dir(runs_dir()) else {
        return Vec::new();
    };
    let mut runs: Vec<RunManifest> = entries
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .filter(|e| e.metadata().is_ok_and(|m| owned_by_me(&m)))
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
            .map(|r| {
                let host = r
                    .host
                    .as_ref()
                    .map(|h| format!(" on host `{h}`"))
                    .unwrap_or_default();
                format!("  {}  {}{host} ({})", r.id, r.pipeline, r.pipeline_path.display())
            })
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

#[cfg(test)]
mod tests {
    use std::os::unix::fs::PermissionsExt;

    use super::*;

    #[test]
    fn a_recordings_linked_hops_read_back_as_written_and_malformed_ones_are_refused() {
        let mut manifest = RunManifest {
            host: Some("workstation".to_owned()),
            linked_hops: vec![(0, 1), (0, 3), (12, 4)],
            ..RunManifest::default()
        };
        let entries = manifest.placement_entries();
        assert_eq!(entries[0], (RECORDED_HOST.to_owned(), "workstation".to_owned()));
        assert_eq!(entries[1].0, RECORDED_LINKED_HOPS);
        assert_eq!(
            parse_linked_hops(&entries[1].1),
            Some(manifest.linked_hops.clone())
        );
        assert_eq!(parse_linked_hops(""), Some(Vec::new()));
        for bad in ["0>", ">1", "0-1", "0>1 x>2", "0>1>2", "-1>2"] {
            assert_eq!(parse_linked_hops(bad), None, "{bad}");
        }
        manifest.host = None;
        assert!(manifest.placement_entries().is_empty());
    }

    #[test]
    fn the_registry_directory_is_private_and_another_user_s_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let registry = dir.path().join("sarex-runs");
        private_dir(&registry).unwrap();
        let mode = std::fs::metadata(&registry).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o700);
        private_dir(&registry).unwrap();
        // One of ours that others may use is made private again.
        std::fs::set_permissions(&registry, std::fs::Permissions::from_mode(0o777)).unwrap();
        private_dir(&registry).unwrap();
        let mode = std::fs::metadata(&registry).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o700);
        let file = dir.path().join("a-file");
        std::fs::write(&file, "").unwrap();
        assert!(
            private_dir(&file)
                .unwrap_err()
                .to_string()
                .contains("not a directory")
        );
        // Another user's directory (only root can make one to test with).
        if rustix::process::geteuid().is_root() {
            let theirs = dir.path().join("theirs");
            private_dir(&theirs).unwrap();
            std::os::unix::fs::chown(&theirs, Some(65534), None).unwrap();
            let error = private_dir(&theirs).unwrap_err();
            assert!(error.to_string().contains("owned by uid 65534"), "{error}");
        }
    }
}
