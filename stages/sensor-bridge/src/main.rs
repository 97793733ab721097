//! The `sensor-bridge` stage as its own binary: what a pipeline file's `binary = ...` runs.

fn main() -> std::process::ExitCode {
    sarex_pipeline::stage::main("sensor-bridge", sarex_sensor_bridge::bridge::run)
}
