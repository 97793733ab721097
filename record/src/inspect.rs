//! What `sarex info` reports about an MCAP file.
