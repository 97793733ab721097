//! Integration tests of the `sarex` command line: one binary, one module per topic. Each test
//! runs the real binary on files in its own temporary directory.

mod bench_hop;
mod bench_pipeline;
mod common;
mod episode_plot;
mod explore;
mod export_cli;
mod foxglove_live;
mod hosts;
mod info_cli;
mod input_errors;
mod pipeline_run;
mod profile_cli;
mod record_cli;
mod replay;
mod reward_cli;
mod ros2;
mod semantics_cli;
mod solve_cli;
mod stage_process;
