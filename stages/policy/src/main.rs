//! The `policy` stage as its own binary: what a pipeline file's `binary = ...` runs.

fn main() -> std::process::ExitCode {
    sarex_pipeline::stage::main("policy", sarex_policy_stage::run)
}
