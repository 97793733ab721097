//! # sarex-eval: object search, measured
//!
//! Runs seeded episodes of a pipeline's closed loop in one process, through the same stage
//! libraries the stage processes run ([`episode`]), and measures them the way the
//! object-search literature does ([`explore`]): success rate with Wilson intervals and SPL
//! (Anderson et al. 2018) with bootstrap intervals, per policy, over the same seeds
//! (method.md §6).

pub mod demos;
pub mod episode;
pub mod explore;
pub mod plot;
pub mod semantics;
