//! Helpers shared by the test modules.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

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
