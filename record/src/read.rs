//! Reading MCAP files robustly.
