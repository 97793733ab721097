//! The `policy` stage as its own binary: what a pipeline file's `binary = ...` runs.

fn main() -> std::process::ExitCode {
    sarex_stage_runtime::process::main(&sarex_policy_stage::kind::KIND, sarex_policy_stage::run)
}
