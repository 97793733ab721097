//! `sarex stage KIND --config FILE`: the entry point of every built-in stage process. The
//! launcher starts one of these per stage of a pipeline file, each its own OS process, with
//! the configuration it wrote for the stage (see `sarex_stage_runtime::process`).

use sarex_stage_runtime::kind::KindSpec;
use sarex_stage_runtime::process::StageMain;

use crate::cli::StageCommand;

/// Runs the built-in stage of `args.kind` with the configuration in `args.config`.
pub fn run(args: &StageCommand) -> anyhow::Result<()> {
    let (kind, stage): (&KindSpec, StageMain) = match args.kind.as_str() {
        "sensor-bridge" => (&sarex_sensor_bridge::kind::KIND, sarex_sensor_bridge::bridge::run),
        "segmentation-adapter" => (&sarex_seg_adapter::kind::KIND, sarex_seg_adapter::run),
        "semantic" => (&sarex_semantic_stage::kind::KIND, sarex_semantic_stage::run),
        "valuemap" => (&sarex_valuemap_stage::kind::KIND, sarex_valuemap_stage::run),
        "policy" => (&sarex_policy_stage::kind::KIND, sarex_policy_stage::run),
        other => anyhow::bail!("`{other}` is not a built-in stage kind"),
    };
    sarex_stage_runtime::process::run(kind, &args.config, stage).map_err(anyhow::Error::msg)
}
