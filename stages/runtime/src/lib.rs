//! # sarex-stage-runtime: the stage harness
//!
//! Every pipeline stage is its own process built on this crate:
//!
//! - [`process`]: a stage process's whole `main` (`PROGRAM --config FILE`) and the file the
//!   launcher hands it;
//! - [`kind`]: a stage kind's contract (typed ports, parameters), declared in the stage's crate;
//! - [`StageConfig`]: who the stage is (name, index in the pipeline file), its parameters, where
//!   its inputs come from, the run's iceoryx2 prefix and run directory;
//! - [`Runtime`]: the iceoryx2 node under the run's prefix, the stage's counters, its `stats`
//!   topic, and the event loop ([`Runtime::run`]): a WaitSet over one listener per input
//!   (each topic is paired with an event service its publisher notifies after every send) and
//!   an interval tick, or busy polling for the lowest latency;
//! - [`Input`] and [`Output`]: typed ports. An input validates every sample
//!   ([`sarex_ipc_types::Validate`]), counts and drops malformed ones, and counts sequence gaps
//!   as dropped; an output loans its payload in place, stamps the common header (sequence,
//!   frame, origin time, this stage's receive/start/publish times) and notifies.
//!
//! Service names: output `o` of stage `s` is the publish-subscribe service `"s.o"`, paired
//! with the event service `"s.o.event"`; the stage's counters go to `"s.stats"`.
//!
//! SIGTERM and SIGINT end the loop after the current step; the stage then writes
//! `<run-dir>/<stage>.summary.json` (the stage's own keys, plus `counters`, `latency_ms` and
//! `sent`: samples sent per output) and exits 0. It also writes it every 500 ms, and a
//! restarted stage's summary counts every process of the stage in the run (`instances`;
//! the latency figures are the last process's).

mod cleanup;
mod config;
pub mod kind;
mod ports;
pub mod process;
mod runtime;
mod stats;

pub use cleanup::{SHM_DIR, iceoryx_root, prefixed_entries, remove_prefixed_entries, restrict_shm, walk};
pub use config::{ConfigError, InputSource, StageConfig};
pub use ports::{
    Input, Loaned, Output, Received, Relay, RelayService, Stamp, TopicServices, max_buffer, pubsub_service,
    relay_node, subscribe, topic_services,
};
pub use runtime::{Flow, Runtime, RuntimeError, monotonic_ns, resume_path, run_node, summary_path};
pub use stats::Counters;
