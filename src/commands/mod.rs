//! One module per subcommand; each turns arguments into calls on `sarex-core` (or, for
//! recordings, `sarex-record`).

mod bench;
mod check;
mod demo;
mod eval;
mod export;
mod generate;
mod info;
mod learn;
mod play;
mod plot;
mod profile;
mod query;
mod record;
mod reward;
mod run;
mod solve;
mod stage;

use crate::cli::{Command, Eval, Gen, Learn};

/// Runs one subcommand.
pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Gen(Gen::Scenes(args)) => generate::scenes(&args),
        Command::Gen(Gen::Demos(args)) => reward::gen_demos(&args),
        Command::Learn(Learn::Semantics(args)) => learn::semantics(&args),
        Command::Learn(Learn::Reward(args)) => reward::learn(&args),
        Command::Learn(Learn::Explore(args)) => learn::explore(&args),
        Command::Query(args) => query::query(&args),
        Command::Valuemap(args) => query::valuemap(&args),
        Command::Solve(args) => solve::solve(&args),
        Command::Eval(Eval::Irl(args)) => eval::irl(&args),
        Command::Eval(Eval::Explore(args)) => eval::explore(&args),
        Command::Eval(Eval::Episode(args)) => eval::episode(&args),
        Command::Eval(Eval::Semantics(args)) => eval::semantics(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Demo(args) => demo::run(&args),
        Command::Check(args) => check::check(&args),
        Command::Run(args) => run::run(&args),
        Command::Record(args) => record::record(&args),
        Command::Play(args) => play::play(&args),
        Command::Info(args) => info::info(&args),
        Command::Profile(args) => profile::profile(&args),
        Command::Export(args) => export::export(&args),
        Command::Stage(args) => stage::run(&args),
        Command::BenchPeer(args) => bench::hop::peer(&args),
    }
}

/// A thread pool of `threads` workers (None: rayon's default, all cores).
pub fn thread_pool(threads: Option<usize>) -> anyhow::Result<rayon::ThreadPool> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        anyhow::ensure!(n > 0, "--threads must be at least 1");
        builder = builder.num_threads(n);
    }
    Ok(builder.build()?)
}
