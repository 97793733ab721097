//! The picture of an episode from a recording: `sarex export FILE.mcap --plot`, and the hook
//! behind `sarex run --plot` and `sarex play --plot`, which records what the picture needs and
//! draws it once the stages have stopped.

use std::path::{Path, PathBuf};

use anyhow::Context;
use sarex_pipeline::{RunHooks, RunManifest};
use sarex_record::recorder::Recorder;
use sarex_record::write::Topic;

use sarex_attach::record::{manifest_topics, recorder_options, select_topics};

/// The recording a run's plot is drawn from when the run records nothing else: in the run
/// directory (removed with it, unless `--run-dir` keeps it).
pub const PLOT_RECORDING: &str = "episode.mcap";

/// Draws the episode of the recording `bytes` to `out` (`source` names the recording in the
/// title) and says on stderr what the picture could not show.
pub fn draw_recording(bytes: &[u8], source: Option<&str>, out: &Path) -> anyhow::Result<()> {
    let (view, _) = sarex_eval::recorded::from_recording(bytes, source)?;
    sarex_eval::plot::episode_view(&view, out)?;
    for note in &view.notes {
        eprintln!("note: the episode plot leaves out: {note}");
    }
    Ok(())
}

/// The run's topics the picture reads (by payload type: the source's pose, map and truth, the
/// semantic state, the basis).
fn plot_topics(run: &RunManifest) -> Vec<Topic> {
    manifest_topics(run)
        .into_iter()
        .filter(|t| sarex_eval::recorded::TYPES.contains(&t.type_name.as_str()))
        .collect()
}

/// `--plot` as launcher hooks. When the run's `--record` takes [`plot_topics`], it reads that
/// file; otherwise it records them itself into [`PLOT_RECORDING`] in the run directory, from
/// before the first stage starts. Once the stages have stopped (and, in the hook list, after
/// the `--record` hook, whose file must be complete), it draws.
pub struct PlotHook<'a> {
    out: &'a Path,
    /// `--record`'s file and `--topics`, when the run records anyway.
    shared: Option<(&'a Path, &'a [String])>,
    /// What the title says the episode is from (a replay's recording).
    source: Option<String>,
    recorder: Option<Recorder>,
    recording: Option<PathBuf>,
    /// Whether the picture was drawn, once the run is over.
    pub result: Option<anyhow::Result<()>>,
}

impl<'a> PlotHook<'a> {
    /// A hook drawing to `out`; `shared` is the run's own `--record` file and topics, `source`
    /// what the title says the episode is from.
    pub fn new(out: &'a Path, shared: Option<(&'a Path, &'a [String])>, source: Option<String>) -> Self {
        PlotHook {
            out,
            shared,
            source,
            recorder: None,
            recording: None,
            result: None,
        }
    }
}

impl RunHooks for PlotHook<'_> {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        let needed = plot_topics(run);
        if let Some((file, patterns)) = self.shared {
            let recorded = select_topics(run, patterns).map_err(|e| e.to_string())?;
            if needed.iter().all(|t| recorded.contains(t)) {
                self.recording = Some(file.to_owned());
                return Ok(());
            }
            // (`--record --topics` leaves some out: the plot records them on its own)
        }
        let path = run.run_dir.join(PLOT_RECORDING);
        let options = recorder_options(run, needed, &path, true);
        let recorder = Recorder::start(options).map_err(|e| format!("recorder for --plot: {e}"))?;
        self.recorder = Some(recorder);
        self.recording = Some(path);
        Ok(())
    }

    fn after_stages(&mut self) {
        let Some(recording) = self.recording.take() else {
            return;
        };
        let result = (|| -> anyhow::Result<()> {
            if let Some(recorder) = self.recorder.take() {
                let report = recorder.stop().context("recorder for --plot")?;
                if report.lost() > 0 {
                    eprintln!(
                        "warning: the recording for --plot lost {} samples; the picture may miss them",
                        report.lost()
                    );
                }
            }
            let bytes =
                std::fs::read(&recording).with_context(|| format!("cannot read {}", recording.display()))?;
            draw_recording(&bytes, self.source.as_deref(), self.out)
                .with_context(|| format!("drawing the episode to {}", self.out.display()))
        })();
        self.result = Some(result);
    }
}
