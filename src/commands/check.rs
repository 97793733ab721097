//! `sarex check`: validate a pipeline file.

use std::io::IsTerminal;

use sarex_pipeline::{Diagnostics, Pipeline};

use crate::cli::CheckArgs;

/// Loads the pipeline file; on problems prints every one of them (located, with a source
/// excerpt) to stderr and returns an error naming how many there were.
pub fn load_or_report(file: &std::path::Path) -> anyhow::Result<Pipeline> {
    sarex_pipeline::load(file).map_err(|diagnostics| report(&diagnostics))
}

fn report(diagnostics: &Diagnostics) -> anyhow::Error {
    eprint!("{}", diagnostics.render(std::io::stderr().is_terminal()));
    let n = diagnostics.len();
    anyhow::anyhow!(
        "{}: {n} problem{}",
        diagnostics.file(),
        if n == 1 { "" } else { "s" }
    )
}

/// Prints "FILE: ok, N stages", or every problem (exit code 1).
pub fn check(args: &CheckArgs) -> anyhow::Result<()> {
    let pipeline = load_or_report(&args.file)?;
    let n = pipeline.stages.len();
    println!(
        "{}: ok, {n} stage{}",
        args.file.display(),
        if n == 1 { "" } else { "s" }
    );
    Ok(())
}
