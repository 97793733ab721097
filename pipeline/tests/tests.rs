//! Tests of sarex-pipeline: one binary, a module per topic.
//!
//! `check` runs the validator on files in temporary directories and asserts each problem's
//! kind and line:column; `supervise` runs pipelines of `sarex-fake-stage` processes (see
//! `src/bin/fake_stage.rs`) under the launcher.

mod check;
mod supervise;
