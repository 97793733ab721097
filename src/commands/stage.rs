//! `sarex stage KIND ...`: the entry point of every built-in stage process. The launcher
//! starts one of these per stage of a pipeline file; each is its own OS process.

use sarex_stage_runtime::{InputSpec, StageConfig};

use crate::cli::StageArgs;

/// Default subscriber queue depth of an input that gives none.
pub const DEFAULT_QUEUE: usize = 4;

/// Reads the stage's section of the pipeline file and runs the stage of `args.kind`.
pub fn run(args: &StageArgs) -> anyhow::Result<()> {
    let pipeline =
        sarex_pipeline::load(&args.pipeline).map_err(|d| anyhow::anyhow!("{}", d.render(false)))?;
    let stage = pipeline
        .stage(&args.stage)
        .ok_or_else(|| anyhow::anyhow!("{}: no stage `{}`", args.pipeline.display(), args.stage))?;
    anyhow::ensure!(
        stage.kind == args.kind,
        "stage `{}` is of kind `{}`, not `{}`",
        args.stage,
        stage.kind,
        args.kind
    );
    let config = StageConfig {
        name: stage.name.clone(),
        index: args.index.unwrap_or(stage.index as u32),
        params: stage.params.clone(),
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
    };
    // The pipeline's parallelism is its processes: a stage's own rayon workers would spin on
    // the cores the other stages need.
    let _ = rayon::ThreadPoolBuilder::new().num_threads(1).build_global();
    let result = match args.kind.as_str() {
        "sensor-bridge" => sarex_sensor_bridge::bridge::run(config),
        "segmentation-adapter" => sarex_seg_adapter::run(config),
        "semantic" => sarex_semantic_stage::run(config),
        "valuemap" => sarex_valuemap_stage::run(config),
        "policy" => sarex_policy_stage::run(config),
        other => anyhow::bail!("`{other}` is not a built-in stage kind"),
    };
    result.map_err(|e| anyhow::anyhow!("stage `{}`: {e}", args.stage))
}
