//! # sarex-record
//!
//! Pipeline traffic as MCAP files:
//!
//! - [`codec`]: how each payload is encoded in a recording (bincode of its used part) and
//!   decoded again, by type name;
//! - [`write`](mod@write): the file layout (schemas, channels and their metadata, the pipeline file as an
//!   attachment) and [`write::RecordingWriter`];
//! - [`tap`]: subscribers to a running pipeline's topics, typed at run time;
//! - [`recorder`]: [`recorder::Recorder`], taps plus writer on their own threads, counting
//!   every lost sample;
//! - [`foxglove`]: the JSON channels Foxglove shows (grids, images, poses, scenes, plain JSON) derived
//!   from sarex messages, written by `sarex export` and `--foxglove` recordings;
//! - [`read`]: reading any MCAP file robustly, keeping what is readable of a damaged one;
//! - [`export`]: `sarex export`: a recording with its Foxglove channels added, or as JSON lines;
//! - [`inspect`]: what `sarex info` reports about a file.

pub mod bag;
pub mod codec;
pub mod export;
pub mod export_ros2;
pub mod foxglove;
pub mod inspect;
pub mod player;
pub mod read;
pub mod recorder;
pub mod tap;
pub mod write;
