//! The fuzz targets, one module per thing sarex reads from outside (see the crate docs for
//! how to run a long campaign). Each is a proptest whose case count comes from
//! [`sarex_fuzz::config`]; each property is an assertion that a wrong reader fails.
//!
//! - `pipeline`: pipeline files (`load`, `parse`, the checks behind `sarex check`) and
//!   `--set` overrides: no panic; every refusal located in the text; whatever is accepted
//!   is accepted by the stage it configures too.
//! - `mcap`: the robust MCAP reader on damaged recordings: no panic, no silent loss.
//! - `codec`: the payload codec: no panic on any bytes, and decode(encode(x)) = x.
//! - `payloads`: samples as a foreign stage binary may write them: `validate` does not
//!   panic, and a sample it passes does not make the consuming stage's algorithm panic.
//! - `json`: the offline JSON files (semantic model, detection model, policy weights, a
//!   stage's configuration, the restart memories): no panic; what is accepted is within the
//!   limits the reader states.

mod codec;
mod json;
mod mcap;
mod payloads;
mod pipeline;
