//! # sarex-attach: tools attached to a running pipeline
//!
//! What watches a pipeline's traffic without being one of its stages. Each tool opens its own
//! iceoryx2 node under the run's prefix, found through the run's manifest
//! ([`sarex_pipeline::RunManifest`]), and subscribes to the topics it needs, so no stage
//! changes. Each is a [`sarex_pipeline::RunHooks`] for the launcher (`sarex run --record
//! --profile`: started before the first stage, stopped after the last), and the recorder and
//! profiler also attach to a run already going (`sarex record`, `sarex profile`,
//! [`until_stopped`]).
//!
//! - [`ServiceHold`]: every data topic's services, created before the first stage starts and
//!   held to the end, so stages only open services;
//! - [`record`]: the recorder's options for a run, [`RecordHook`], and the checks that a
//!   recording is complete;
//! - [`profile`]: [`LiveProfile`] (taps feeding a profiler on their own thread, plus the
//!   stages' own drop counts), [`ProfileHook`], and the profiler's configuration for a run;
//! - [`soak`]: [`SoakHook`], a long run's memory, descriptors, shared memory, losses and
//!   latency sampled at intervals;
//! - [`foxglove`] (the `foxglove` feature): [`LiveFoxglove`], a live Foxglove WebSocket view of
//!   the run's derived channels and the stages' stats, and [`FoxgloveHook`];
//! - [`Hooks`]: several hooks in order.

#[cfg(feature = "foxglove")]
pub mod foxglove;
pub mod profile;
pub mod record;
mod services;
pub mod soak;

use std::time::Duration;

use sarex_pipeline::{RunHooks, RunManifest};

#[cfg(feature = "foxglove")]
pub use foxglove::{FoxgloveHook, FoxgloveOptions, FoxgloveReport, LiveFoxglove};
pub use profile::{LiveProfile, ProfileHook, StageDrops, with_stage_drops};
pub use record::{RecordHook, RecordingChoice};
pub use services::ServiceHold;
pub use soak::SoakHook;

/// Why an attached tool could not do its work.
#[derive(Debug, thiserror::Error)]
pub enum AttachError {
    /// A topic pattern names no topic of the run.
    #[error("--topics: `{pattern}` is not a topic of pipeline `{pipeline}`; its topics are: {}", topics.join(", "))]
    UnknownTopic {
        /// The pattern (`stage.output` or `stage.*`).
        pattern: String,
        /// The run's pipeline.
        pipeline: String,
        /// The run's topics.
        topics: Vec<String>,
    },
    /// The recorder failed to start or to finish its file.
    #[error("recorder: {0}")]
    Recorder(#[from] sarex_record::recorder::RecordError),
    /// A finished recording lacks samples the stages sent.
    #[error("the recording {path} is incomplete: {what}")]
    Incomplete {
        /// The file.
        path: String,
        /// What is missing.
        what: String,
    },
    /// The profiler failed (its taps, or its thread).
    #[error("profiler: {0}")]
    Profiler(String),
    /// The live Foxglove view failed (its address, its taps, or its threads).
    #[error("foxglove: {0}")]
    Foxglove(String),
}

/// Calls `tick` every 100 ms until SIGINT/SIGTERM (iceoryx2's handler records them) or the end
/// of the run `manifest`, and says which one ended the wait: what a tool attached to a running
/// pipeline waits for.
pub fn until_stopped(manifest: &RunManifest, mut tick: impl FnMut()) -> Stopped {
    loop {
        std::thread::sleep(Duration::from_millis(100));
        if iceoryx2_bb_posix::signal::SignalHandler::termination_requested() {
            return Stopped::Interrupted;
        }
        if !sarex_pipeline::running_pipelines()
            .iter()
            .any(|r| r.id == manifest.id)
        {
            return Stopped::RunEnded;
        }
        tick();
    }
}

/// What ended [`until_stopped`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stopped {
    /// SIGINT or SIGTERM (Ctrl-C).
    Interrupted,
    /// The run is no longer registered.
    RunEnded,
}

/// Hooks run in order (before the stages) and in reverse (after them): `sarex run --record
/// --profile` runs both. If one refuses to start, those already started are stopped again.
pub struct Hooks<'h>(pub Vec<&'h mut dyn RunHooks>);

impl RunHooks for Hooks<'_> {
    fn before_stages(&mut self, run: &RunManifest) -> Result<(), String> {
        for i in 0..self.0.len() {
            if let Err(e) = self.0[i].before_stages(run) {
                for started in self.0[..i].iter_mut().rev() {
                    started.after_stages();
                }
                return Err(e);
            }
        }
        Ok(())
    }

    fn after_stages(&mut self) {
        for hook in self.0.iter_mut().rev() {
            hook.after_stages();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hook that logs its calls, and refuses to start if told to.
    struct Logged<'a> {
        name: &'static str,
        refuse: bool,
        log: &'a std::cell::RefCell<Vec<String>>,
    }

    impl<'a> Logged<'a> {
        fn new(name: &'static str, refuse: bool, log: &'a std::cell::RefCell<Vec<String>>) -> Self {
            Logged { name, refuse, log }
        }
    }

    impl RunHooks for Logged<'_> {
        fn before_stages(&mut self, _: &RunManifest) -> Result<(), String> {
            self.log.borrow_mut().push(format!("start {}", self.name));
            match self.refuse {
                true => Err(format!("{} refused", self.name)),
                false => Ok(()),
            }
        }
        fn after_stages(&mut self) {
            self.log.borrow_mut().push(format!("stop {}", self.name));
        }
    }

    fn manifest() -> RunManifest {
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../pipelines/default.toml");
        let pipeline = sarex_pipeline::load(file).unwrap();
        RunManifest::new(&pipeline, "sxa_", &std::env::temp_dir(), 0)
    }

    #[test]
    fn hooks_start_in_order_stop_in_reverse_and_unwind_a_refusal() {
        let log = std::cell::RefCell::new(Vec::new());
        let (mut a, mut b) = (Logged::new("a", false, &log), Logged::new("b", false, &log));
        let mut hooks = Hooks(vec![&mut a, &mut b]);
        hooks.before_stages(&manifest()).unwrap();
        hooks.after_stages();
        assert_eq!(*log.borrow(), ["start a", "start b", "stop b", "stop a"]);

        log.borrow_mut().clear();
        let (mut a, mut b, mut c) = (
            Logged::new("a", false, &log),
            Logged::new("b", true, &log),
            Logged::new("c", false, &log),
        );
        let mut hooks = Hooks(vec![&mut a, &mut b, &mut c]);
        assert_eq!(hooks.before_stages(&manifest()), Err("b refused".into()));
        assert_eq!(*log.borrow(), ["start a", "start b", "stop a"]);
    }
}
