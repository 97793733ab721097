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

/// Prints "FILE: ok, N stages" (and, for a pipeline placed on hosts, each host's stages and
/// the topics that cross hosts), or every problem (exit code 1).
pub fn check(args: &CheckArgs) -> anyhow::Result<()> {
    let pipeline = load_or_report(&args.file)?;
    let n = pipeline.stages.len();
    println!(
        "{}: ok, {n} stage{}",
        args.file.display(),
        if n == 1 { "" } else { "s" }
    );
    for host in &pipeline.hosts {
        let stages: Vec<&str> = pipeline
            .stages
            .iter()
            .filter(|s| s.host.as_deref() == Some(host.name.as_str()))
            .map(|s| s.name.as_str())
            .collect();
        println!(
            "  host {}: {} (listen {:?}, connect {:?})",
            host.name,
            stages.join(", "),
            host.listen,
            host.connect
        );
    }
    for crossing in pipeline.crossings() {
        println!(
            "  crosses hosts: {} ({} → {})",
            crossing.topic,
            crossing.from_host,
            crossing.to_hosts.join(", ")
        );
    }
    Ok(())
}
