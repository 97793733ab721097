//! The policy stage's own binary (what a pipeline file's `binary = ...` runs) reports a bad
//! launch clearly. Having an integration test also makes `cargo test --workspace` build the
//! binary, which the root package's swap test runs.

use std::process::Command;

#[test]
fn a_missing_pipeline_file_is_a_clear_error_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_sarex-policy"))
        .args(["--stage", "policy", "--prefix", "sxbin_"])
        .arg("--pipeline")
        .arg(&missing)
        .arg("--run-dir")
        .arg(dir.path())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("nope.toml") && err.contains("policy"), "{err}");
}
