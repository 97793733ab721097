//! The `segmentation-adapter` stage as its own binary: what a pipeline file's `binary = ...` runs.

fn main() -> std::process::ExitCode {
    sarex_pipeline::stage::main("segmentation-adapter", sarex_seg_adapter::run)
}
