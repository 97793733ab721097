//! # sarex-ipc-types
//!
//! Payloads exchanged between pipeline stages over iceoryx2. Each is `#[repr(C)]`,
//! [`ZeroCopySend`] and carries an explicit, versioned type name so that two crates that
//! use it agree on the service type. The stage payloads arrive with the pipeline issue; this
//! crate holds the common sample header they all carry.

#![allow(unsafe_code)] // `derive(ZeroCopySend)` emits an `unsafe impl` the compiler checks for us.

use iceoryx2::prelude::ZeroCopySend;

/// Maximum number of stages whose timestamps one sample header can carry.
pub const MAX_TRACE_HOPS: usize = 8;

/// Times one stage recorded for a sample, monotonic clock, nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("sarex/TraceHop/v1")]
pub struct TraceHop {
    /// Index of the stage in the pipeline file (`u32::MAX` marks an unused slot).
    pub stage: u32,
    /// Padding kept explicit so the layout is the same on every target.
    pub _reserved: u32,
    /// When the stage took the input sample off its queue.
    pub receive_ns: u64,
    /// When the stage started processing it.
    pub start_ns: u64,
    /// When the stage published the derived sample.
    pub publish_ns: u64,
}

/// The user header every SAREx sample carries.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("sarex/SampleHeader/v1")]
pub struct SampleHeader {
    /// Sequence number of this sample on its topic, starting at 0.
    pub sequence: u64,
    /// Monotonic time (ns) at which the sensor frame this sample derives from was taken.
    pub origin_ns: u64,
    /// Number of used entries in `trace`.
    pub hops: u32,
    /// Padding kept explicit so the layout is the same on every target.
    pub _reserved: u32,
    /// Per-stage receive, start and publish times, in the order the stages ran.
    pub trace: [TraceHop; MAX_TRACE_HOPS],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_layout_is_stable() {
        assert_eq!(core::mem::size_of::<TraceHop>(), 32);
        assert_eq!(core::mem::size_of::<SampleHeader>(), 24 + 32 * MAX_TRACE_HOPS);
    }
}
