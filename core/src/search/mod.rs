//! # Search with negative evidence (method.md §6)
//!
//! Section 4.5 asks the robot to move "such that it maximizes the probability of finding these
//! objects". This module makes that literal: the value map of a target (eq. 3.5) is the prior
//! of where it is, every look that does not find it is evidence, and the robot declares a
//! target absent once the probability that it is in the house at all has fallen below a
//! threshold. It also holds what the object-search literature measures an episode by.
//!
//! | module | method.md | what it holds |
//! |---|---|---|
//! | [`belief`] | §6 prior, observation, absence | the per-target posterior and the looks it rests on |
//! | [`detector`] | §6 p_d(s) | the detector's probability of reporting a seen object, per class and range |
//! | [`visibility`] | §6 "the free cells the camera saw" | the cells a depth frame saw, and the viewpoints of an object |
//! | [`metrics`] | §6 evaluation | success intervals (Wilson), SPL (Anderson et al. 2018), the shortest tour, frontier cells (Yamauchi 1997) |

pub mod belief;
pub mod detector;
pub mod metrics;
pub mod visibility;
