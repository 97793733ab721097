//! Tests of sarex-pipeline: one binary, a module per topic.
//!
//! `check` runs the validator on files in temporary directories and asserts each problem's
//! kind and line:column. The supervisor's tests, which need a stand-in stage process, live
//! beside it in `testing/fake-stage/`.

mod check;
