//! The policy stage's own binary (what a pipeline file's `binary = ...` runs) takes the
//! launcher's configuration file and reports a bad launch clearly. Having an integration test
//! also makes `cargo test --workspace` build the binary, which the root package's swap test
//! runs.

use std::process::Command;

use sarex_stage_runtime::StageConfig;
use sarex_stage_runtime::process::StageLaunch;

fn policy(args: &[&std::ffi::OsStr]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sarex-policy"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_missing_config_file_is_a_clear_error_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.json");
    let (code, err) = policy(&["--config".as_ref(), missing.as_os_str()]);
    assert_eq!(code, Some(1));
    assert!(err.contains("nope.json") && err.contains("policy"), "{err}");
    // The launcher's old arguments are refused with the usage, not half-read.
    let (code, err) = policy(&[
        "--pipeline".as_ref(),
        "p.toml".as_ref(),
        "--stage".as_ref(),
        "policy".as_ref(),
    ]);
    assert_eq!(code, Some(1));
    assert!(err.contains("--config FILE"), "{err}");
}

#[test]
fn a_config_of_another_kind_or_bad_params_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let config = StageConfig::new("fusion", 2, "sxbin_", dir.path().to_path_buf());
    let launch = StageLaunch {
        kind: "semantic".into(),
        config,
        launcher_pid: None,
    };
    let path = launch.write().unwrap();
    let (code, err) = policy(&["--config".as_ref(), path.as_os_str()]);
    assert_eq!(code, Some(1));
    assert!(
        err.contains("`fusion` is of kind `semantic`, not `policy`"),
        "{err}"
    );

    let mut config = StageConfig::new("policy", 4, "sxbin_", dir.path().to_path_buf());
    config
        .params
        .insert("gamma".into(), toml::Value::String("high".into()));
    let path = StageLaunch {
        kind: "policy".into(),
        config,
        launcher_pid: None,
    }
    .write()
    .unwrap();
    let (code, err) = policy(&["--config".as_ref(), path.as_os_str()]);
    assert_eq!(code, Some(1));
    assert!(
        err.contains("[stages.policy.params]") && err.contains("\"high\""),
        "{err}"
    );
}
