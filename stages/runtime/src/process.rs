//! The stage side of the launch contract: what a stage process is given and its whole `main`.
//!
//! The launcher validates the pipeline file once, applies and checks the command line's
//! overrides, and writes each stage's resolved [`StageConfig`] to
//! `<run-dir>/config/<stage>.json` ([`config_path`]) as a [`StageLaunch`]. A stage process is
//! then started as `PROGRAM --config FILE` (`sarex stage KIND --config FILE` for a built-in
//! stage, or a stage crate's own binary, which is what a pipeline file's `binary = ...` runs);
//! it reads nothing else. A kept run directory (`sarex run --run-dir D`) keeps these files,
//! so one stage of a run can be started again by hand, under a debugger for instance.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use serde::{Deserialize, Serialize};

use crate::config::StageConfig;
use crate::kind::KindSpec;
use crate::runtime::RuntimeError;

/// The directory of the run directory that holds the stages' configuration files.
pub const CONFIG_DIR: &str = "config";

/// A stage's entry point: runs the stage until its episode ends or it is asked to stop.
pub type StageMain = fn(StageConfig) -> Result<(), RuntimeError>;

/// What the launcher hands a stage process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageLaunch {
    /// The stage kind the launcher meant to start (`policy`, ...): a process of another kind
    /// refuses the file.
    pub kind: String,
    /// The stage's resolved configuration.
    pub config: StageConfig,
    /// The launcher's process id: a stage it started stops (SIGTERM) when it dies, rather
    /// than outlive it ([`watch_launcher`]). `None`: no launcher to watch.
    #[serde(default)]
    pub launcher_pid: Option<u32>,
}

/// Where the launcher puts stage `stage`'s configuration in run directory `run_dir`.
pub fn config_path(run_dir: &Path, stage: &str) -> PathBuf {
    run_dir.join(CONFIG_DIR).join(format!("{stage}.json"))
}

impl StageLaunch {
    /// Writes the file at [`config_path`] of the stage's run directory, atomically (a stage
    /// restarted while it is rewritten reads the old file or the new one, never half of one),
    /// and returns its path.
    pub fn write(&self) -> std::io::Result<PathBuf> {
        let path = config_path(&self.config.run_dir, &self.config.name);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let text = serde_json::to_vec_pretty(self).map_err(std::io::Error::other)?;
        let partial = path.with_extension("json.partial");
        std::fs::File::create(&partial)?.write_all(&text)?;
        std::fs::rename(&partial, &path)?;
        Ok(path)
    }

    /// Reads a file written by [`StageLaunch::write`].
    pub fn read(path: &Path) -> Result<StageLaunch, String> {
        let text = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_slice(&text).map_err(|e| format!("{}: {e}", path.display()))
    }
}

/// The command line of a stage process: `--config FILE`, nothing else.
fn config_argument(mut args: impl Iterator<Item = std::ffi::OsString>) -> Result<PathBuf, String> {
    const USAGE: &str = "usage: --config FILE (the stage's configuration, written by `sarex run`)";
    let path = match (args.next(), args.next()) {
        (Some(flag), Some(path)) if flag == "--config" => PathBuf::from(path),
        (Some(flag), None) if flag == "--help" || flag == "-h" => return Err(USAGE.to_owned()),
        _ => return Err(USAGE.to_owned()),
    };
    match args.next() {
        None => Ok(path),
        Some(extra) => Err(format!(
            "unexpected argument `{}`; {USAGE}",
            extra.to_string_lossy()
        )),
    }
}

/// Reads the configuration at `path` and runs it as a stage of `kind` with `stage`, once its
/// parameters pass the kind's limits (the ones `sarex check` applies: a hand-edited file gets
/// them too). The pipeline's parallelism is its processes, so the stage's own rayon pool is
/// limited to one thread (its workers would spin on the cores the other stages need).
pub fn run(kind: &KindSpec, path: &Path, stage: StageMain) -> Result<(), String> {
    let launch = StageLaunch::read(path)?;
    if launch.kind != kind.name {
        return Err(format!(
            "{}: stage `{}` is of kind `{}`, not `{}`",
            path.display(),
            launch.config.name,
            launch.kind,
            kind.name
        ));
    }
    kind.check_values(&launch.config.name, &launch.config.params)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    if let Some(pid) = launch.launcher_pid {
        watch_launcher(pid)?;
    }
    let _ = rayon::ThreadPoolBuilder::new().num_threads(1).build_global();
    let name = launch.config.name.clone();
    stage(launch.config).map_err(|e| format!("stage `{name}`: {e}"))
}

/// Asks the kernel for SIGTERM when this process's parent dies, when that parent is the
/// launcher `pid` (a stage then stops cleanly, summary written, instead of running on after
/// a `kill -9` of `sarex run`). A stage started by hand from a kept configuration, whose
/// parent is not the launcher, is not watched. A stage that finds itself orphaned (its parent
/// is init) with its launcher gone refuses to start: the launcher died while starting it.
pub fn watch_launcher(pid: u32) -> Result<(), String> {
    use rustix::process::{Pid, Signal, getppid, set_parent_process_death_signal, test_kill_process};
    let launcher = Pid::from_raw(pid as i32);
    if getppid() == launcher {
        set_parent_process_death_signal(Some(Signal::TERM))
            .map_err(|e| format!("watching the launcher: {e}"))?;
    }
    let parent = getppid();
    let start = Start {
        parent_is_launcher: parent == launcher,
        launcher_alive: launcher.map(test_kill_process).is_some_and(|r| r.is_ok()),
        orphaned: parent.is_none_or(|p| p.as_raw_nonzero().get() == 1),
    };
    match start.allowed() {
        true => Ok(()),
        false => Err(format!("the launcher (pid {pid}) is gone")),
    }
}

/// How a stage process finds itself at start-up, for [`watch_launcher`].
#[derive(Debug, Clone, Copy)]
struct Start {
    /// Its parent is the launcher named in its configuration (after the watch was asked for).
    parent_is_launcher: bool,
    /// That launcher is alive.
    launcher_alive: bool,
    /// Its parent is init: whoever started it has died.
    orphaned: bool,
}

impl Start {
    /// Whether the stage may run: started by its launcher (watched), or by hand, during the
    /// run or after it; not when orphaned by a launcher that died while starting it.
    fn allowed(self) -> bool {
        self.parent_is_launcher || self.launcher_alive || !self.orphaned
    }
}

/// The whole `main` of a stage binary: `PROGRAM --config FILE`, then [`run`]. Exits 0 on a
/// clean stop (episode end, SIGTERM), 1 with the error on stderr otherwise.
pub fn main(kind: &KindSpec, stage: StageMain) -> ExitCode {
    let result = config_argument(std::env::args_os().skip(1)).and_then(|path| run(kind, &path, stage));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {} stage: {e}", kind.name);
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(list: &[&str]) -> impl Iterator<Item = std::ffi::OsString> {
        list.iter()
            .map(std::ffi::OsString::from)
            .collect::<Vec<_>>()
            .into_iter()
    }

    #[test]
    fn only_a_config_file_is_accepted() {
        assert_eq!(
            config_argument(args(&["--config", "a.json"])),
            Ok(PathBuf::from("a.json"))
        );
        for bad in [
            &[][..],
            &["--config"],
            &["a.json"],
            &["--pipeline", "p.toml"],
            &["--config", "a", "b"],
        ] {
            let error = config_argument(args(bad)).unwrap_err();
            assert!(error.contains("--config FILE"), "{bad:?}: {error}");
        }
    }

    #[test]
    fn a_written_config_reads_back_the_same_with_its_params() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = StageConfig::new("policy", 4, "sx_", dir.path().to_path_buf()).with_input(
            "values",
            "valuemap.values",
            2,
        );
        config.params = toml::toml! {
            gamma = 0.95
            steps = 7
            name = "x"
            weights = [1.0, 2.5]
            nested = { on = true }
        };
        config.seed = u64::MAX;
        let launch = StageLaunch {
            kind: "policy".into(),
            config,
            launcher_pid: Some(7),
        };
        let path = launch.write().unwrap();
        assert_eq!(path, dir.path().join("config/policy.json"));
        assert_eq!(StageLaunch::read(&path).unwrap(), launch);
    }

    const POLICY: KindSpec = KindSpec {
        name: "policy",
        summary: "",
        inputs: &[],
        outputs: &[],
        params: &[crate::kind::param(
            "gamma",
            crate::kind::float(crate::kind::PROBABILITY),
        )],
        required_unless: &[],
        together: None,
    };

    fn never(_: StageConfig) -> Result<(), RuntimeError> {
        panic!("the stage must not start")
    }

    #[test]
    fn a_value_past_the_kind_s_limits_is_refused_before_the_stage_starts() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = StageConfig::new("policy", 4, "sx_", dir.path().to_path_buf());
        config.params.insert("gamma".into(), toml::Value::Float(1.5));
        let path = StageLaunch {
            kind: "policy".into(),
            config,
            launcher_pid: None,
        }
        .write()
        .unwrap();
        let error = run(&POLICY, &path, never).unwrap_err();
        assert!(
            error.contains("[stages.policy.params] `gamma`: expected a number in [0, 1]"),
            "{error}"
        );
    }

    #[test]
    fn a_file_of_another_kind_or_a_broken_file_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let launch = StageLaunch {
            kind: "semantic".into(),
            config: StageConfig::new("fusion", 2, "sx_", dir.path().to_path_buf()),
            launcher_pid: None,
        };
        let path = launch.write().unwrap();
        let error = run(&POLICY, &path, never).unwrap_err();
        assert!(
            error.contains("`fusion` is of kind `semantic`, not `policy`"),
            "{error}"
        );
        std::fs::write(&path, "{\"kind\": \"policy\"").unwrap();
        let error = run(&POLICY, &path, never).unwrap_err();
        assert!(
            error.contains("fusion.json") && error.contains("line 1"),
            "{error}"
        );
        let error = run(&POLICY, &dir.path().join("none.json"), never).unwrap_err();
        assert!(error.contains("none.json"), "{error}");
    }

    #[test]
    fn a_stage_orphaned_by_its_launcher_refuses_to_start_and_one_started_by_hand_runs() {
        let start = |parent_is_launcher, launcher_alive, orphaned| {
            Start {
                parent_is_launcher,
                launcher_alive,
                orphaned,
            }
            .allowed()
        };
        assert!(start(true, true, false), "started by its launcher");
        assert!(start(false, true, false), "by hand during the run");
        assert!(start(false, false, false), "by hand after the run");
        assert!(
            !start(false, false, true),
            "orphaned: the launcher died while starting it"
        );
        // This test process: started by cargo, not by the launcher pid it names (a reaped
        // child's), and not orphaned: a by-hand start, allowed.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let gone = child.id();
        child.wait().unwrap();
        assert_eq!(watch_launcher(gone), Ok(()));
        assert_eq!(watch_launcher(std::process::id()), Ok(()));
    }
}
