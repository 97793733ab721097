//! # sarex-sensor-bridge
//!
//! The sensor end of the SAREx loop (method.md §5): depth images, per-pixel segmentation
//! results (class and confidence) and the robot's pose. For now it holds the simulator that
//! produces them, [`sim`]: a ray-cast RGB-D camera with a noisy labeller over a generated
//! household world, and the grid robot that carries it (no IPC); and [`bridge`], the stage
//! process, which renders straight into loaned shared-memory samples.

#![forbid(unsafe_code)]

pub mod bridge;
pub mod kind;
pub mod replay;
pub mod sim;
