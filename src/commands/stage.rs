//! `sarex stage KIND ...`: the entry point of every built-in stage process. The launcher
//! starts one of these per stage of a pipeline file; each is its own OS process.

use crate::cli::StageCommand;

/// Reads the stage's section of the pipeline file and runs the stage of `args.kind`.
pub fn run(args: &StageCommand) -> anyhow::Result<()> {
    let config =
        sarex_pipeline::stage::config(&args.args, Some(&args.kind)).map_err(|e| anyhow::anyhow!(e))?;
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
    result.map_err(|e| anyhow::anyhow!("stage `{}`: {e}", args.args.stage))
}
