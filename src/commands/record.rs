//! `sarex record`: attach the recorder to a running pipeline until Ctrl-C or the run's end.

use anyhow::Context;
use sarex_attach::record::{check_report, chosen_options};
use sarex_attach::{Stopped, until_stopped};
use sarex_record::recorder::Recorder;

use crate::cli::RecordArgs;

/// `sarex record`: until Ctrl-C, or until the run ends.
pub fn record(args: &RecordArgs) -> anyhow::Result<()> {
    let manifest = sarex_pipeline::find_running(args.pipeline_run.as_deref()).map_err(anyhow::Error::msg)?;
    let options = chosen_options(
        &manifest,
        &args.recording.choice(args.foxglove),
        &args.output,
        false,
    )?;
    let topics = options.topics.len();
    let recorder = Recorder::start(options).context("recorder")?;
    eprintln!(
        "recording {topics} topics of `{}` (run {}) into {}; Ctrl-C to stop",
        manifest.pipeline,
        manifest.id,
        args.output.display()
    );
    if until_stopped(&manifest, || {}) == Stopped::RunEnded {
        eprintln!("the run has ended");
    }
    let report = recorder.stop().context("recorder")?;
    print!("{report}");
    Ok(check_report(&report)?)
}
