//! The `semantic` stage as its own binary: what a pipeline file's `binary = ...` runs.

fn main() -> std::process::ExitCode {
    sarex_stage_runtime::process::main(&sarex_semantic_stage::kind::KIND, sarex_semantic_stage::run)
}
