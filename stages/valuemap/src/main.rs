//! The `valuemap` stage as its own binary: what a pipeline file's `binary = ...` runs.

fn main() -> std::process::ExitCode {
    sarex_stage_runtime::process::main(&sarex_valuemap_stage::kind::KIND, sarex_valuemap_stage::run)
}
