//! The `sensor-bridge` stage as its own binary: what a pipeline file's `binary = ...` runs.

fn main() -> std::process::ExitCode {
    sarex_stage_runtime::process::main(&sarex_sensor_bridge::kind::KIND, sarex_sensor_bridge::bridge::run)
}
