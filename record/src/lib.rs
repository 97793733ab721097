//! # sarex-record
//!
//! Pipeline traffic as MCAP files: how each payload is encoded in a recording (`codec`),
//! reading any MCAP file robustly (`read`), and what `sarex info` prints about one (`inspect`).

pub mod codec;
pub mod inspect;
pub mod read;
