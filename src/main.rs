//! The `sarex` command line: argument parsing and error reporting only; the work is in
//! `sarex-core` (and, for the pipeline, the stage crates).

mod cli;
mod commands;
mod files;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    #[cfg(feature = "zenoh")]
    prefer_one_zenoh_runtime();
    let cli = cli::Cli::parse();
    match commands::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}

/// Zenoh's runtimes as the link wants them ([`sarex_link::RUNTIME`]) unless the user chose
/// theirs in `ZENOH_RUNTIME`. Processes this one starts inherit the choice (a `bench` peer
/// needs it; stages never open Zenoh).
#[cfg(feature = "zenoh")]
#[allow(unsafe_code)]
fn prefer_one_zenoh_runtime() {
    if std::env::var_os(sarex_link::RUNTIME_ENV).is_none() {
        // SAFETY: the first thing `main` does, before this process starts a thread, so nothing
        // reads or writes the environment meanwhile.
        unsafe { std::env::set_var(sarex_link::RUNTIME_ENV, sarex_link::RUNTIME) };
    }
}
