//! The stage side of the launch contract: the arguments the launcher gives every stage
//! process, turned into the stage's [`StageConfig`] from its section of the pipeline file.
//!
//! Built-in stages run as `sarex stage KIND ARGS`; each stage crate also builds a thin binary
//! (`sarex-policy`, ...) over [`main`], which is what a pipeline file's `binary = ...` runs —
//! the way to swap in a modified stage for an experiment.

use std::path::PathBuf;
use std::process::ExitCode;

use sarex_stage_runtime::{InputSpec, RuntimeError, StageConfig};

/// Default subscriber queue depth of an input that gives none.
pub const DEFAULT_QUEUE: usize = 4;

/// The arguments of a stage process.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct StageArgs {
    /// The pipeline file.
    #[arg(long)]
    pub pipeline: PathBuf,
    /// The stage's name in it.
    #[arg(long)]
    pub stage: String,
    /// The stage's index in it (default: its position in the file).
    #[arg(long)]
    pub index: Option<u32>,
    /// The run's iceoryx2 prefix.
    #[arg(long)]
    pub prefix: String,
    /// The run directory (summary and pid files).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Seed (default: the file's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Step budget (default: the file's).
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Spin on the inputs instead of waiting on events (lowest latency, a busy core).
    #[arg(long)]
    pub busy_poll: bool,
    /// A parameter over the file's: `key=value`, the value in TOML (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// Reads the stage's section of the pipeline file. `kind`, when given, must be the stage's
/// kind in the file.
pub fn config(args: &StageArgs, kind: Option<&str>) -> Result<StageConfig, String> {
    let pipeline = crate::load(&args.pipeline).map_err(|d| d.render(false))?;
    let stage = pipeline
        .stage(&args.stage)
        .ok_or_else(|| format!("{}: no stage `{}`", args.pipeline.display(), args.stage))?;
    if let Some(kind) = kind
        && stage.kind != kind
    {
        return Err(format!(
            "stage `{}` is of kind `{}`, not `{kind}`",
            args.stage, stage.kind
        ));
    }
    let mut params = stage.params.clone();
    for set in &args.set {
        let (key, value) = set
            .split_once('=')
            .ok_or_else(|| format!("--set `{set}`: expected key=value"))?;
        params.insert(
            key.trim().to_owned(),
            crate::launch::parse_toml_value(value.trim()),
        );
    }
    Ok(StageConfig {
        name: stage.name.clone(),
        index: args.index.unwrap_or(stage.index as u32),
        params,
        inputs: stage
            .inputs
            .iter()
            .map(|i| {
                let queue = i.queue.map_or(DEFAULT_QUEUE, |q| q as usize);
                (
                    i.name.clone(),
                    InputSpec {
                        service: i.service_name(),
                        queue,
                    },
                )
            })
            .collect(),
        prefix: args.prefix.clone(),
        run_dir: args.run_dir.clone(),
        seed: args.seed.unwrap_or(pipeline.seed),
        max_steps: args.max_steps.unwrap_or(pipeline.max_steps),
        busy_poll: args.busy_poll,
        base_dir: pipeline.dir().to_path_buf(),
    })
}

#[derive(clap::Parser)]
struct Standalone {
    #[command(flatten)]
    args: StageArgs,
}

/// The whole `main` of a stage binary: parse the launcher's arguments, read the stage's
/// section, run it; exit 0 on a clean stop (episode end, SIGTERM), 1 with the error otherwise.
pub fn main(kind: &str, run: fn(StageConfig) -> Result<(), RuntimeError>) -> ExitCode {
    let parsed = <Standalone as clap::Parser>::parse();
    match config(&parsed.args, None).and_then(|c| run(c).map_err(|e| e.to_string())) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {kind} stage `{}`: {e}", parsed.args.stage);
            ExitCode::FAILURE
        }
    }
}
