//! The `segmentation-adapter` stage as its own binary: what a pipeline file's `binary = ...` runs.

fn main() -> std::process::ExitCode {
    sarex_stage_runtime::process::main(&sarex_seg_adapter::kind::KIND, sarex_seg_adapter::run)
}
