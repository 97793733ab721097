//! Helpers shared by the test modules.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::sync::{PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};
use std::time::{Duration, Instant};

/// The machine's cores, as the tests share them. A busy-polling benchmark keeps both cores
/// of a two-core machine spinning; beside it, a recorder's tap thread can be starved for tens
/// of milliseconds and lose samples, which fails the recording (as it must). So tests that
/// spin hold this exclusively ([`spinning`]) and tests that record hold it shared
/// ([`recording`]): they never overlap, and recordings still run side by side.
static CORES: RwLock<()> = RwLock::new(());

/// Held by a test whose processes busy-poll both cores.
pub fn spinning() -> RwLockWriteGuard<'static, ()> {
    CORES.write().unwrap_or_else(PoisonError::into_inner)
}

/// Held by a test that records a pipeline (a lost sample fails it).
pub fn recording() -> RwLockReadGuard<'static, ()> {
    CORES.read().unwrap_or_else(PoisonError::into_inner)
}

/// A temporary directory removed when dropped.
pub struct Scratch {
    dir: tempfile::TempDir,
}

impl Scratch {
    pub fn new() -> Scratch {
        Scratch {
            dir: tempfile::tempdir().expect("temporary directory"),
        }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let path = self.path(name);
        std::fs::write(&path, text).expect("write test input");
        path
    }
}

/// Runs `sarex` with `args`.
pub fn sarex<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    Command::new(env!("CARGO_BIN_EXE_sarex"))
        .args(args)
        .output()
        .expect("run sarex")
}

/// Runs `sarex` and insists it succeeded; returns standard output.
pub fn sarex_ok<I, S>(args: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let out = sarex(args);
    assert!(
        out.status.success(),
        "sarex failed: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 output")
}

/// Runs `sarex`, insists it failed, and returns standard error.
pub fn sarex_err<I, S>(args: I) -> String
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    let out = sarex(args);
    assert!(!out.status.success(), "sarex unexpectedly succeeded");
    String::from_utf8(out.stderr).expect("utf-8 output")
}

pub fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("read output")).expect("valid JSON")
}

pub fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

/// Waits for `child` with a bound; past it, stops it ([`wait_or_stop`]) and fails.
pub fn wait_bounded(child: Child, timeout: Duration) -> Output {
    wait_bounded_named(child, timeout, "sarex")
}

/// [`wait_bounded`], naming the command `what` in the failure.
pub fn wait_bounded_named(child: Child, timeout: Duration, what: &str) -> Output {
    let (out, overstayed) = wait_or_stop(child, timeout);
    if overstayed {
        panic!(
            "{what} did not finish within {timeout:?}\nstdout: {}\nstderr: {}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    out
}

/// How long a command stopped past its bound has to end (a run: to stop its stages and remove
/// its shared memory) before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(10);

/// Waits for `child` at most `timeout`; its output, and whether it ran past the bound. A
/// command past its bound is stopped as a user would stop it (SIGINT: a run stops its stages
/// and removes its shared memory), killed if it has not ended [`STOP_GRACE`] later, and then
/// what a killed run leaves (its prefix's files, `sx<pid>_`) is removed once its stages have
/// followed it (within 2 s: the launcher's fault table): a failing test leaves nothing behind
/// either.
pub fn wait_or_stop(mut child: Child, timeout: Duration) -> (Output, bool) {
    let start = Instant::now();
    while start.elapsed() <= timeout {
        if child.try_wait().unwrap().is_some() {
            return (child.wait_with_output().unwrap(), false);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // (not yet reaped, so it is there to signal even if it has just ended)
    let pid = child.id();
    signal(pid, rustix::process::Signal::INT);
    let stopping = Instant::now();
    while child.try_wait().unwrap().is_none() && stopping.elapsed() < STOP_GRACE {
        std::thread::sleep(Duration::from_millis(20));
    }
    let killed = child.try_wait().unwrap().is_none();
    let _ = child.kill();
    let out = child.wait_with_output().unwrap();
    if killed {
        std::thread::sleep(Duration::from_secs(2));
        sarex_stage_runtime::remove_prefixed_entries(&format!("sx{pid}_"));
    }
    (out, true)
}

/// Waits (at most 300 s) for the `sarex run` `child` with run directory `run_dir`, asserts it
/// succeeded (both streams in the failure) and left nothing behind ([`assert_clean`]); its
/// stdout and stderr.
pub fn run_to_success(child: Child, run_dir: &Path, what: &str) -> (String, String) {
    let pid = child.id();
    let out = wait_bounded(child, Duration::from_secs(300));
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(out.status.success(), "{what}: {stdout}\n{stderr}");
    assert_clean(run_dir, pid);
    (stdout, stderr)
}

pub const STAGES: [&str; 5] = ["sensor", "adapter", "semantic", "valuemap", "policy"];

/// No stage process of the run is alive, and no shared-memory file of the launcher's prefix
/// (`sx<launcher pid>_`) is left.
pub fn assert_clean(run_dir: &Path, launcher_pid: u32) {
    for stage in STAGES {
        if let Ok(pid) = std::fs::read_to_string(run_dir.join(format!("{stage}.pid"))) {
            let alive = pid.trim().parse().is_ok_and(running);
            assert!(!alive, "stage {stage} (pid {pid}) is still running");
        }
    }
    let prefix = format!("sx{launcher_pid}_");
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        if let Ok(entries) = std::fs::read_dir(dir) {
            for entry in entries.flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                assert!(!name.starts_with(&prefix), "left behind: {dir}/{name}");
            }
        }
    }
}

/// Sends `signal` to process `pid` (the test's own child: it exists).
pub fn signal(pid: u32, signal: rustix::process::Signal) {
    rustix::process::kill_process(rustix::process::Pid::from_raw(pid as i32).unwrap(), signal).unwrap();
}

/// Whether process `pid` is running: a zombie (exited, not yet reaped, as a stage re-parented
/// after its launcher died may stay in a container whose init does not reap) is not.
pub fn running(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|stat| {
            stat.rsplit_once(')')
                .map(|(_, rest)| rest.trim_start().chars().next())
        })
        .is_some_and(|state| state != Some('Z'))
}

/// A stage's `<run-dir>/<stage>.summary.json`.
pub fn summary(run_dir: &Path, stage: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(run_dir.join(format!("{stage}.summary.json")))
        .unwrap_or_else(|e| panic!("{stage}.summary.json: {e}"));
    serde_json::from_str(&text).unwrap()
}
