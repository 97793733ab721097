//! # sarex-eval: object search, measured
//!
//! Runs seeded episodes of a pipeline's closed loop in one process, through the same stage
//! libraries the stage processes run ([`episode`]), and measures them the way the
//! object-search literature does ([`explore`]): success rate with Wilson intervals and SPL
//! (Anderson et al. 2018) with bootstrap intervals, per policy, over the same seeds
//! (method.md §6). One episode can be looked at as a picture ([`plot::episode_view`] of a
//! [`view::EpisodeView`]), built from an episode run here or from a recording of one
//! ([`recorded`]).

pub mod demos;
pub mod episode;
pub mod explore;
pub mod plot;
pub mod recorded;
pub mod semantics;
pub mod view;
