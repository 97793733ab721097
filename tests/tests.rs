//! Integration tests of the `sarex` command line: one binary, one module per topic.
