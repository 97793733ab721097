//! # sarex-profile
//!
//! The latency profiler's computation: it reads the [`SampleHeader`] every pipeline sample
//! carries and turns the traces into per-stage, per-hop and end-to-end latency statistics,
//! drop and deadline counts, a terminal table ([`Report`]'s `Display`), JSON (its
//! `Serialize`) and a plot of the distributions ([`Profiler::plot`]).
//!
//! It does no IPC and reads no file: the caller feeds it headers, from a live pipeline or a
//! recording, with [`Profiler::observe`].
//!
//! ## What is measured
//!
//! A sample's header carries `frame` (the sensor frame it derives from), `origin_ns` (the
//! monotonic time that frame was taken), `sequence` (per topic) and a trace of hops, one per
//! stage the data passed, in order: [`TraceHop`] `{ stage, receive_ns, start_ns, publish_ns }`.
//! The source stage's hop has `receive_ns = start_ns = origin_ns`. From these:
//!
//! | row | value, per occurrence |
//! |---|---|
//! | stage *s*, **queueing** | `start_ns − receive_ns` of *s*'s hop |
//! | stage *s*, **processing** | `publish_ns − start_ns` of *s*'s hop |
//! | hop *u → d*, **transport** | `d.receive_ns − u.publish_ns` for consecutive hops *u*, *d* of a trace |
//! | **end to end**, per topic | `publish_ns` of the last hop `− origin_ns`, one per sample |
//!
//! End-to-end rows are those of [`ProfilerConfig::end_to_end_topics`] (e.g.
//! `"policy.action"`), or, if none is configured, of the topics whose samples carried the
//! longest trace seen.
//!
//! ### Each hop once
//!
//! One hop (one publish of one stage) is seen many times: as the last hop of the stage's own
//! output sample, and again inside the trace of every sample derived from it downstream. The
//! profiler counts each distinct hop once, keyed by `(stage, frame, publish_ns)`: a stage
//! publishes one sample at a time, so two publishes of the same stage never share a
//! `publish_ns`, and the frame guards against two stages' clocks or a recording's
//! edits ever making them collide. A hop's transport row entry is counted with the hop (a
//! hop's trace prefix is fixed at publish time, so its predecessor is the same wherever it is
//! seen). The stage and hop rows are therefore the same whether the profiler is fed every
//! topic or only the end-to-end one, for the hops on the end-to-end samples' path; feeding
//! more topics adds only the hops the end-to-end samples do not derive from (e.g. a sensor's
//! pose publish when the action's trace goes through its depth frame), which are real
//! publishes too.
//!
//! The set of seen hops is bounded: hops published more than
//! [`ProfilerConfig::dedup_window_ns`] before the newest publish seen are forgotten, and a hop
//! older than that when it arrives is counted as *stale* ([`Report::stale_hops`]) and not
//! recorded, so that no hop is ever counted twice. The window is in monotonic time rather than
//! in frames so that a source restarting its frame count does not make every later hop look
//! old. It must exceed the pipeline's end-to-end latency plus however far out of order the
//! caller feeds samples: live feeding and a recording read in log-time order are well within
//! the default of 2 s; feeding a recording topic by topic needs `None` (no bound).
//!
//! ### Drops, lateness, malformed headers
//!
//! * **Dropped**: gaps in a topic's sequence numbers (`sequence` jumping from *n* to *n + k*
//!   counts *k − 1*; a sequence going back, as after a publisher restart, starts counting
//!   afresh), plus what the caller adds with [`Profiler::add_dropped`] (e.g. from stage stats).
//! * **Late**: end-to-end samples whose latency exceeds [`ProfilerConfig::deadline_ns`] (e.g.
//!   the sensor's frame period); none without a deadline.
//! * **Malformed**: a header whose `hops` is 0 or more than [`MAX_TRACE_HOPS`], or whose times
//!   are out of order (a hop received before the previous hop published or before the origin,
//!   started before received, or published before started). Such a sample is counted in its
//!   topic's `malformed` and otherwise skipped (its sequence number still counts for gaps);
//!   nothing panics.
//!
//! ### Statistics
//!
//! Every row keeps an HDR histogram (1 ns to 100 s, 3 significant digits) plus the exact
//! count, sum, minimum and maximum. [`Stats`] gives count, p50, p90, p99, p99.9 (nearest rank:
//! the value of rank ⌈q·n⌉ in sorted order, to within the histogram's precision, i.e. a
//! relative error below 10⁻³, and never above the exact maximum), the exact maximum and the
//! exact mean, in nanoseconds. Values above 100 s are counted at 100 s in the percentiles.
//!
//! ## Use
//!
//! ```
//! use sarex_ipc_types::{SampleHeader, TraceHop};
//! use sarex_profile::{Profiler, ProfilerConfig};
//!
//! let mut profiler = Profiler::new(ProfilerConfig {
//!     stage_names: vec!["sensor".into(), "policy".into()],
//!     end_to_end_topics: vec!["policy.action".into()],
//!     deadline_ns: Some(33_333_333),
//!     ..ProfilerConfig::default()
//! });
//! let mut header = SampleHeader { frame: 0, origin_ns: 1_000, ..SampleHeader::default() };
//! header.push_hop(TraceHop { stage: 0, receive_ns: 1_000, start_ns: 1_000, publish_ns: 2_000, ..TraceHop::default() });
//! header.push_hop(TraceHop { stage: 1, receive_ns: 2_500, start_ns: 3_000, publish_ns: 9_000, ..TraceHop::default() });
//! profiler.observe("policy.action", &header);
//!
//! let report = profiler.report();
//! assert_eq!(report.stages[1].name, "policy");
//! assert_eq!(report.stages[1].queueing.max_ns, 500);
//! assert_eq!(report.stages[1].processing.max_ns, 6_000);
//! assert_eq!(report.hops[0].transport.max_ns, 500);
//! assert_eq!(report.end_to_end[0].latency.max_ns, 8_000);
//! println!("{report}");
//! ```

pub mod canvas;
mod plot;
mod profiler;
mod report;
pub mod soak;

pub use plot::{PLOT_HEIGHT_PER_PANEL, PLOT_WIDTH, PlotError};
pub use profiler::{DEFAULT_DEDUP_WINDOW_NS, HISTOGRAM_MAX_NS, Profiler, ProfilerConfig, SIGNIFICANT_DIGITS};
pub use report::{EndToEndRow, HopRow, Report, StageRow, Stats, TopicRow};

#[cfg(doc)]
use sarex_ipc_types::{MAX_TRACE_HOPS, SampleHeader, TraceHop};
