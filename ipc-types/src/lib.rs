//! # sarex-ipc-types
//!
//! Every payload the pipeline stages exchange over iceoryx2, written once and used from both
//! ends. Each is `#[repr(C)]`, [`ZeroCopySend`] and carries an explicit, versioned type name,
//! so two crates that use it agree on the service type; each has fixed capacities (the
//! constants below) and is built in place inside the loaned sample ([`PlacementDefault`]),
//! never on the stack.
//!
//! Every sample carries the same user header, [`SampleHeader`]: a sequence number, the frame
//! it derives from and that frame's origin time, and a per-stage trace of receive, start and
//! publish times (what the profiler reads).
//!
//! Units are in field names: `_m` metres, `_mm` millimetres, `_rad` radians, `_ns`
//! nanoseconds of the monotonic clock.

#![allow(unsafe_code)] // the derives emit `unsafe impl`s; `loan_default`, `loan_recycled` and `boxed_default` hold the unsafe blocks, `Recyclable` is an unsafe trait.

mod payloads;
pub mod type_names;
mod validate;

pub use payloads::*;
pub use type_names::TypeName;
pub use validate::{CapacityError, PayloadError, Validate, class_name_bytes, validate_capacity};

use iceoryx2::prelude::{PlacementDefault, ZeroCopySend};
use serde::{Deserialize, Serialize};

/// Widest depth or segmentation image (pixels).
pub const MAX_IMAGE_WIDTH: usize = 640;
/// Tallest depth or segmentation image (pixels).
pub const MAX_IMAGE_HEIGHT: usize = 480;
/// Pixels of the largest image.
pub const MAX_PIXELS: usize = MAX_IMAGE_WIDTH * MAX_IMAGE_HEIGHT;
/// Longest side of the occupancy map (cells).
pub const MAX_MAP_SIDE: usize = 512;
/// Cells of the largest occupancy map (and of every basis function).
pub const MAX_MAP_CELLS: usize = MAX_MAP_SIDE * MAX_MAP_SIDE;
/// Object detections in one sample.
pub const MAX_DETECTIONS: usize = 64;
/// Object classes a semantic model may have.
pub const MAX_CLASSES: usize = 64;
/// Concepts a semantic model may have.
pub const MAX_CONCEPTS: usize = 16;
/// Search targets K (value-map basis functions) at once.
pub const MAX_TARGETS: usize = 4;
/// The finest cell side (m) of a map: a finer one would make a map of a room millions of
/// cells, and what a stage allocates per cell beyond what any machine has.
pub const MIN_CELL_SIDE_M: f64 = 0.01;
/// The coarsest cell side (m) of a map.
pub const MAX_CELL_SIDE_M: f64 = 1.0;
/// Inputs per stage whose last sample a [`StageStats`] reports.
pub const MAX_STATS_INPUTS: usize = 6;
/// A [`StageStats`] entry of an input that has taken no sample yet.
pub const NOT_TAKEN: u64 = u64::MAX;
/// Costmaps H in the basis.
pub const MAX_COSTMAPS: usize = 3;
/// Exploration basis functions (unobserved free cells, method.md §6).
pub const MAX_EXPLORE: usize = 1;
/// Basis functions K + E + H.
pub const MAX_BASIS: usize = MAX_TARGETS + MAX_EXPLORE + MAX_COSTMAPS;
/// Stages whose times one header can carry.
pub const MAX_TRACE_HOPS: usize = 8;
/// Class id meaning "no class" (a background pixel).
pub const NO_CLASS: u16 = u16::MAX;
/// Objects a [`WorldTruth`] holds; a world with more has the rest left out (its
/// `total_objects` still counts them).
pub const MAX_TRUTH_OBJECTS: usize = 256;
/// Pieces of furniture a [`WorldTruth`] holds; a world with more has the rest left out (its
/// `total_furniture` still counts them).
pub const MAX_TRUTH_FURNITURE: usize = 16;
/// Bytes of one class name in a [`WorldTruth`] (UTF-8, NUL-padded; a longer name is cut at
/// the last character boundary that fits).
pub const CLASS_NAME_BYTES: usize = 32;

/// Times one stage recorded for a sample, monotonic clock, nanoseconds.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, PlacementDefault, Serialize, Deserialize,
)]
#[repr(C)]
#[type_name("sarex/TraceHop/v1")]
pub struct TraceHop {
    /// Index of the stage in its pipeline file.
    pub stage: u32,
    /// Explicit padding, so the layout is the same on every target.
    pub _reserved: u32,
    /// When the stage took the input sample off its queue.
    pub receive_ns: u64,
    /// When the stage started processing it.
    pub start_ns: u64,
    /// When the stage published the derived sample.
    pub publish_ns: u64,
}

/// The user header every SAREx sample carries.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, PlacementDefault, Serialize, Deserialize,
)]
#[repr(C)]
#[type_name("sarex/SampleHeader/v1")]
pub struct SampleHeader {
    /// Sequence number of this sample on its topic, from 0: a gap means a lost sample.
    pub sequence: u64,
    /// Index of the sensor frame this sample derives from.
    pub frame: u64,
    /// Monotonic time (ns) at which that sensor frame was taken.
    pub origin_ns: u64,
    /// Number of used entries in `trace`.
    pub hops: u32,
    /// Explicit padding.
    pub _reserved: u32,
    /// Per-stage receive, start and publish times, in the order the stages ran.
    pub trace: [TraceHop; MAX_TRACE_HOPS],
}

impl SampleHeader {
    /// The used part of the trace.
    pub fn trace(&self) -> &[TraceHop] {
        &self.trace[..(self.hops as usize).min(MAX_TRACE_HOPS)]
    }

    /// Copies `from`'s frame, origin time and the used part of its trace into `self`; the
    /// rest of `self` stays as it is (its sequence, and trace entries past `hops`, which no
    /// reader looks at). A stage carries a header from an input sample to an output sample in
    /// shared memory: copying the used hops only touches one or two cache lines of the 288
    /// bytes instead of all five.
    #[inline]
    pub fn copy_trace_from(&mut self, from: &SampleHeader) {
        let used = (from.hops as usize).min(MAX_TRACE_HOPS);
        self.frame = from.frame;
        self.origin_ns = from.origin_ns;
        self.hops = used as u32;
        self.trace[..used].copy_from_slice(&from.trace[..used]);
    }

    /// Appends a hop; a full trace keeps its first [`MAX_TRACE_HOPS`] hops and drops the rest.
    #[inline]
    pub fn push_hop(&mut self, hop: TraceHop) {
        let used = self.hops as usize;
        if used < MAX_TRACE_HOPS {
            self.trace[used] = hop;
            self.hops += 1;
        }
    }
}

/// Loans a sample of `publisher` and initialises its payload in place with
/// [`PlacementDefault`] (all zeros / defaults), without building the payload on the stack —
/// the payloads here are up to several MiB. The user header `H` is [`SampleHeader`] on every
/// pipeline topic; any other header works too (the transport benchmark's bare services use
/// `()`).
pub fn loan_default<S, P, H>(
    publisher: &iceoryx2::port::publisher::Publisher<S, P, H>,
) -> Result<iceoryx2::sample_mut::SampleMut<S, P, H>, iceoryx2::port::LoanError>
where
    S: iceoryx2::service::Service,
    P: core::fmt::Debug + ZeroCopySend + PlacementDefault,
    H: core::fmt::Debug + Default + ZeroCopySend,
{
    let mut sample = publisher.loan_uninit()?;
    // SAFETY: `payload_mut` points to this sample's own, properly aligned and sized, not yet
    // initialised payload memory, which is exactly what `placement_default` requires; after
    // it returns every field has been written, so `assume_init` is sound.
    unsafe {
        P::placement_default(sample.payload_mut().as_mut_ptr());
        Ok(sample.assume_init())
    }
}

/// A payload whose bulk arrays need not be zeroed when it is loaned ([`loan_recycled`]): a
/// stage writes the used part of each array anyway, and readers — stages, [`Validate`], the
/// recorder — look only at the entries its size fields declare.
///
/// # Safety
/// Every field must be an integer, a float, or an array or `#[repr(C)]` struct of those, so
/// that every bit pattern of the payload's memory is a valid value of it.
pub unsafe trait Recyclable: PlacementDefault {
    /// Sets every field except the bulk arrays to its default. What a stage then leaves
    /// unwritten is as [`PlacementDefault`] leaves it, except the unused tails of the bulk
    /// arrays, which nobody reads.
    fn reset_small_fields(&mut self);
}

/// Loans a sample of `publisher` without zeroing its payload: the bulk arrays keep what an
/// earlier sample in the same shared-memory chunk left (or zeros), the small fields are reset
/// ([`Recyclable::reset_small_fields`]). For the multi-megabyte payloads (the basis maps are
/// 7.6 MB) this saves writing the whole payload on every frame when a stage uses only part of
/// it.
pub fn loan_recycled<S, P, H>(
    publisher: &iceoryx2::port::publisher::Publisher<S, P, H>,
) -> Result<iceoryx2::sample_mut::SampleMut<S, P, H>, iceoryx2::port::LoanError>
where
    S: iceoryx2::service::Service,
    P: core::fmt::Debug + ZeroCopySend + Recyclable,
    H: core::fmt::Debug + Default + ZeroCopySend,
{
    let sample = publisher.loan_uninit()?;
    // SAFETY: the payload memory is initialised bytes: it lies in a shared-memory segment
    // that the kernel zero-filled when it was created, and every write to it since was of a
    // whole payload of this service's type. `P: Recyclable` guarantees that any bit pattern is
    // a valid `P`. So the memory holds a valid `P` and `assume_init` is sound.
    let mut sample = unsafe { sample.assume_init() };
    sample.payload_mut().reset_small_fields();
    Ok(sample)
}

/// A payload on the heap, initialised in place with [`PlacementDefault`] (for tools and tests
/// that need a payload outside shared memory: the large ones do not fit on a stack).
pub fn boxed_default<P: PlacementDefault>() -> Box<P> {
    let mut boxed = Box::<P>::new_uninit();
    // SAFETY: the box owns properly aligned, sized, uninitialised memory for one `P`, which
    // is what `placement_default` requires; it initialises every field, so the box holds a
    // valid `P` afterwards.
    unsafe {
        P::placement_default(boxed.as_mut_ptr());
        boxed.assume_init()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_layout_is_stable() {
        assert_eq!(core::mem::size_of::<TraceHop>(), 32);
        assert_eq!(core::mem::size_of::<SampleHeader>(), 32 + 32 * MAX_TRACE_HOPS);
    }

    #[test]
    fn a_full_trace_keeps_its_first_hops() {
        let mut header = SampleHeader::default();
        for stage in 0..(MAX_TRACE_HOPS as u32 + 3) {
            header.push_hop(TraceHop {
                stage,
                ..TraceHop::default()
            });
        }
        assert_eq!(header.trace().len(), MAX_TRACE_HOPS);
        assert_eq!(
            header.trace()[MAX_TRACE_HOPS - 1].stage,
            MAX_TRACE_HOPS as u32 - 1
        );
    }

    #[test]
    fn copying_the_used_trace_into_a_fresh_header_equals_a_whole_copy() {
        for hops in [0, 1, 3, MAX_TRACE_HOPS] {
            let mut from = SampleHeader {
                sequence: 41,
                frame: 9,
                origin_ns: 1234,
                ..SampleHeader::default()
            };
            for stage in 0..hops as u32 {
                from.push_hop(TraceHop {
                    stage,
                    _reserved: 0,
                    receive_ns: 10 * u64::from(stage) + 1,
                    start_ns: 10 * u64::from(stage) + 2,
                    publish_ns: 10 * u64::from(stage) + 3,
                });
            }
            let mut to = SampleHeader {
                sequence: 7,
                ..SampleHeader::default()
            };
            to.copy_trace_from(&from);
            // the fresh header's own sequence is kept; everything else is `from`'s
            assert_eq!(to, SampleHeader { sequence: 7, ..from }, "{hops} hops");
        }
    }
}
