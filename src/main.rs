//! The `sarex` command line.
fn main() {}
