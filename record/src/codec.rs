//! How each payload is written into a recording, and read back.
//!
//! A recorded message is the sample's [`SampleHeader`] followed by its payload, both in
//! bincode (standard configuration with fixed-width little-endian integers). A payload is
//! encoded as its *used* part: a 320 × 240 depth frame takes 150 KiB, not the 600 KiB of
//! its fixed capacity. The layout of each payload's encoding is its `*Wire` struct below,
//! field by field, in order; the same text goes into the MCAP schema (see [`Recordable::LAYOUT`]),
//! so a reader in another language can decode a recording without this crate.
//!
//! Decoding checks every length against the payload's capacity before writing to it, so a
//! corrupt message gives a [`CodecError`], never an out-of-bounds write (the payload may then
//! be partly written: a loaned sample that is dropped); the caller then runs the payload's own
//! [`Validate`] as it would for a live sample. The payloads with bulk arrays are encoded and
//! decoded an array at a time, in one copy each, rather than element by element through serde;
//! the bytes are the same (tests compare the two ways).

use std::borrow::Cow;
use std::fmt::Debug;

use iceoryx2::prelude::{PlacementDefault, ZeroCopySend};
use sarex_ipc_types::{
    ActionCommand, BasisMaps, CLASS_NAME_BYTES, CameraIntrinsics, DepthFrame, Detection, Detections,
    MAX_BASIS, MAX_EXPLORE, MAX_MAP_CELLS, MAX_PIXELS, MAX_TARGETS, OccupancyMap, RobotPose, SampleHeader,
    SegmentationFrame, SemanticState, StageStats, TargetEstimate, TargetEstimates, TruthFurniture,
    TruthObject, Validate, ValueGrid, WorldTruth, type_names,
};
use sarex_stage_runtime::{Loaned, Output, Relay, RelayService, RuntimeError};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The message encoding of every channel sarex records (not an MCAP-registered encoding:
/// viewers cannot decode it; `sarex export --foxglove` adds channels they can).
pub const MESSAGE_ENCODING: &str = "bincode";
/// The schema encoding of those channels: the schema data is the layout text of the payload.
pub const SCHEMA_ENCODING: &str = "sarex-wire";

fn config() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding()
}

/// The most bytes one decoded message may claim: more than the largest payload's used part
/// (a full [`BasisMaps`], 8.5 MiB) and its header. A corrupt length beyond it is a
/// [`CodecError::Decode`], not an allocation of that many bytes (which aborts the process).
pub const MAX_MESSAGE_BYTES: usize = 1 << 24;

/// [`config`] with the [`MAX_MESSAGE_BYTES`] limit, for decoding.
fn decode_config() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding()
        .with_limit::<MAX_MESSAGE_BYTES>()
}

/// Why a message could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// bincode could not encode the value.
    #[error("encoding: {0}")]
    Encode(#[from] bincode::error::EncodeError),
    /// The bytes are not a valid encoding (truncated, or not this type).
    #[error("decoding: {0}")]
    Decode(#[from] bincode::error::DecodeError),
    /// A decoded length exceeds the payload's capacity, or disagrees with its size fields.
    #[error("`{field}` has {len} entries, at most {capacity} fit")]
    Length {
        /// The field.
        field: &'static str,
        /// Entries in the message.
        len: usize,
        /// Entries the payload holds (or must hold).
        capacity: usize,
    },
    /// Bytes are left over after the payload.
    #[error("{0} bytes left over after the payload")]
    Trailing(usize),
    /// The channel's schema names a type this build of sarex does not know.
    #[error("unknown payload type `{0}`")]
    UnknownType(String),
}

/// A payload type that can be recorded and replayed.
pub trait Recordable: Debug + ZeroCopySend + PlacementDefault + Validate + 'static {
    /// The payload's versioned type name (its `#[type_name]`): the MCAP schema name.
    const TYPE_NAME: &'static str;
    /// The encoding's layout, field by field (the MCAP schema data).
    const LAYOUT: &'static str;
    /// The wire form: borrowed when encoding, owned when decoding.
    type Wire<'a>: Serialize + DeserializeOwned
    where
        Self: 'a;

    /// The used part of `self`, borrowed.
    fn wire(&self) -> Self::Wire<'_>;
    /// Writes a decoded wire form into `self` (a loaned sample: every used field is written).
    fn fill(&mut self, wire: Self::Wire<'_>) -> Result<(), CodecError>;
    /// The owned wire form as a [`Decoded`].
    fn decoded(wire: Self::Wire<'static>) -> Decoded;
    /// Decodes the encoding of a payload (what [`encode_payload`](Recordable::encode_payload)
    /// writes, the whole of `bytes`) into `self`, checked as [`fill`](Recordable::fill)
    /// checks it. The payloads with bulk arrays read each array straight into place, one copy,
    /// with no wire form in between; on an error `self` may be partly written (a loaned sample
    /// that is then dropped, as every caller does).
    fn decode_payload(&mut self, bytes: &[u8]) -> Result<(), CodecError> {
        self.fill(decode_wire::<Self::Wire<'static>>(bytes)?)
    }
    /// Appends the encoding of [`wire`](Recordable::wire) to `out`. The payloads with bulk
    /// arrays write each array in one copy instead of element by element through serde: the
    /// same bytes (a test compares them with bincode's), at memory speed.
    fn encode_payload(&self, out: &mut Vec<u8>) -> Result<(), CodecError> {
        bincode::serde::encode_into_std_write(self.wire(), out, config())?;
        Ok(())
    }
    /// A sample of `output` to [`fill`](Recordable::fill): zeroed, except for the
    /// megabyte payloads, whose bulk arrays are left as they are
    /// ([`Output::loan_recycled`]): `fill` writes every entry the size fields declare.
    fn loan_to_fill(output: &Output<Self>) -> Result<Loaned<Self>, RuntimeError>
    where
        Self: Sized,
    {
        output.loan()
    }
    /// [`loan_to_fill`](Recordable::loan_to_fill) from a [`Relay`].
    fn relay_loan(relay: &Relay<Self>) -> Result<Loaned<Self, RelayService>, RuntimeError>
    where
        Self: Sized,
    {
        relay.loan()
    }
}

/// [`Recordable::loan_to_fill`] for a [`sarex_ipc_types::Recyclable`] payload.
macro_rules! recycled_loan_to_fill {
    () => {
        fn loan_to_fill(output: &Output<Self>) -> Result<Loaned<Self>, RuntimeError> {
            output.loan_recycled()
        }
        fn relay_loan(relay: &Relay<Self>) -> Result<Loaned<Self, RelayService>, RuntimeError> {
            relay.loan_recycled()
        }
    };
}

/// Appends the encoding of `header` and `payload` to `out`.
pub fn encode<P: Recordable>(
    header: &SampleHeader,
    payload: &P,
    out: &mut Vec<u8>,
) -> Result<(), CodecError> {
    encode_header(header, out);
    payload.encode_payload(out)
}

/// Appends the encoding of `header` (bincode's, field by field: a test compares them).
fn encode_header(header: &SampleHeader, out: &mut Vec<u8>) {
    out.reserve(size_of::<SampleHeader>());
    header.sequence.put(out);
    header.frame.put(out);
    header.origin_ns.put(out);
    header.hops.put(out);
    header._reserved.put(out);
    for hop in &header.trace {
        hop.stage.put(out);
        hop._reserved.put(out);
        hop.receive_ns.put(out);
        hop.start_ns.put(out);
        hop.publish_ns.put(out);
    }
}

/// Writing the encoding directly, for [`Recordable::encode_payload`]: bincode's standard
/// configuration with fixed-width little-endian integers writes a number as its
/// little-endian bytes and a slice as its length (u64) followed by its elements, so a slice
/// of numbers is, on a little-endian machine, its own memory.
mod bulk {
    use super::CodecError;

    /// A number as bincode writes it.
    pub trait Number: bytemuck::Pod {
        /// Appends the little-endian bytes.
        fn put(self, out: &mut Vec<u8>);
        /// The number whose little-endian bytes `self`'s memory holds.
        fn swap_from_le(self) -> Self;
    }

    macro_rules! number {
        ($($t:ty),*) => {$(
            impl Number for $t {
                fn put(self, out: &mut Vec<u8>) {
                    out.extend_from_slice(&self.to_le_bytes());
                }
                fn swap_from_le(self) -> Self {
                    <$t>::from_le_bytes(self.to_ne_bytes())
                }
            }
        )*};
    }
    number!(u8, u16, u32, f32, u64);

    /// Reads an encoding front to back.
    pub struct Reader<'a> {
        bytes: &'a [u8],
    }

    impl<'a> Reader<'a> {
        pub fn new(bytes: &'a [u8]) -> Reader<'a> {
            Reader { bytes }
        }

        /// The next `n` bytes.
        fn take(&mut self, n: usize) -> Result<&'a [u8], CodecError> {
            if n > self.bytes.len() {
                return Err(CodecError::Decode(bincode::error::DecodeError::UnexpectedEnd {
                    additional: n - self.bytes.len(),
                }));
            }
            let (taken, rest) = self.bytes.split_at(n);
            self.bytes = rest;
            Ok(taken)
        }

        /// The next number.
        pub fn number<T: Number>(&mut self) -> Result<T, CodecError> {
            let mut value = T::zeroed();
            bytemuck::bytes_of_mut(&mut value).copy_from_slice(self.take(size_of::<T>())?);
            Ok(T::swap_from_le(value))
        }

        /// A value through bincode (a small struct of fixed size).
        pub fn value<T: serde::de::DeserializeOwned>(&mut self) -> Result<T, CodecError> {
            let (value, used): (T, usize) =
                bincode::serde::decode_from_slice(self.bytes, super::decode_config())?;
            self.bytes = &self.bytes[used..];
            Ok(value)
        }

        /// A slice's length, then its elements into the front of `into`; returns the length.
        /// A length beyond `into` is a [`CodecError::Length`] of `field`, one beyond the bytes
        /// left a decoding error, both before anything is written.
        pub fn slice_into<T: Number>(
            &mut self,
            field: &'static str,
            into: &mut [T],
        ) -> Result<usize, CodecError> {
            let len = usize::try_from(self.number::<u64>()?).unwrap_or(usize::MAX);
            if len > into.len() {
                return Err(CodecError::Length {
                    field,
                    len,
                    capacity: into.len(),
                });
            }
            self.elements_into(&mut into[..len])?;
            Ok(len)
        }

        /// [`Reader::slice_into`] of a slice that must have `len` entries (else a
        /// [`CodecError::Length`] of `field`).
        pub fn slice_of_len_into<T: Number>(
            &mut self,
            field: &'static str,
            len: usize,
            into: &mut [T],
        ) -> Result<(), CodecError> {
            let got = self.slice_into(field, into)?;
            super::expect_len(field, got, len)
        }

        /// Elements (no length) into all of `into`.
        pub fn elements_into<T: Number>(&mut self, into: &mut [T]) -> Result<(), CodecError> {
            let bytes = self.take(size_of_val(into))?;
            bytemuck::cast_slice_mut::<T, u8>(into).copy_from_slice(bytes);
            if !cfg!(target_endian = "little") {
                for x in into.iter_mut() {
                    *x = T::swap_from_le(*x);
                }
            }
            Ok(())
        }

        /// The end: no bytes may be left.
        pub fn finish(self) -> Result<(), CodecError> {
            match self.bytes.len() {
                0 => Ok(()),
                extra => Err(CodecError::Trailing(extra)),
            }
        }
    }

    /// Appends a slice: its length, then its elements.
    pub fn slice<T: Number>(out: &mut Vec<u8>, items: &[T]) {
        (items.len() as u64).put(out);
        elements(out, items);
    }

    /// Appends the elements of a slice (no length).
    pub fn elements<T: Number>(out: &mut Vec<u8>, items: &[T]) {
        if cfg!(target_endian = "little") {
            out.extend_from_slice(bytemuck::cast_slice(items));
        } else {
            out.reserve(size_of_val(items));
            for &x in items {
                x.put(out);
            }
        }
    }
}

use bulk::Number;

fn split_header(bytes: &[u8]) -> Result<(SampleHeader, &[u8]), CodecError> {
    let (header, used): (SampleHeader, usize) = bincode::serde::decode_from_slice(bytes, decode_config())?;
    Ok((header, &bytes[used..]))
}

fn decode_wire<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CodecError> {
    let (wire, used): (T, usize) = bincode::serde::decode_from_slice(bytes, decode_config())?;
    match bytes.len() - used {
        0 => Ok(wire),
        extra => Err(CodecError::Trailing(extra)),
    }
}

/// Decodes a message of type `P` into `payload` (e.g. a loaned sample) and returns its header.
pub fn decode_into<P: Recordable>(bytes: &[u8], payload: &mut P) -> Result<SampleHeader, CodecError> {
    let (header, rest) = split_header(bytes)?;
    payload.decode_payload(rest)?;
    Ok(header)
}

/// Decodes only the header of a message (what the profiler needs).
pub fn decode_header(bytes: &[u8]) -> Result<SampleHeader, CodecError> {
    split_header(bytes).map(|(header, _)| header)
}

/// Decodes a message of the type named `type_name` into its owned wire form.
pub fn decode(type_name: &str, bytes: &[u8]) -> Result<(SampleHeader, Decoded), CodecError> {
    struct Visit<'b>(&'b [u8]);
    impl PayloadVisitor for Visit<'_> {
        type Output = Result<(SampleHeader, Decoded), CodecError>;
        fn visit<P: Recordable>(self) -> Self::Output {
            let (header, rest) = split_header(self.0)?;
            Ok((header, P::decoded(decode_wire::<P::Wire<'static>>(rest)?)))
        }
    }
    visit_type(type_name, Visit(bytes)).unwrap_or_else(|| Err(CodecError::UnknownType(type_name.to_owned())))
}

/// Something done with a payload type chosen at run time by its name.
pub trait PayloadVisitor {
    /// What the visit gives.
    type Output;
    /// Called with the payload type.
    fn visit<P: Recordable>(self) -> Self::Output;
}

/// Every recordable payload type name.
pub const TYPE_NAMES: &[&str] = &[
    <DepthFrame as Recordable>::TYPE_NAME,
    <SegmentationFrame as Recordable>::TYPE_NAME,
    <RobotPose as Recordable>::TYPE_NAME,
    <OccupancyMap as Recordable>::TYPE_NAME,
    <WorldTruth as Recordable>::TYPE_NAME,
    <Detections as Recordable>::TYPE_NAME,
    <SemanticState as Recordable>::TYPE_NAME,
    <BasisMaps as Recordable>::TYPE_NAME,
    <TargetEstimates as Recordable>::TYPE_NAME,
    <ActionCommand as Recordable>::TYPE_NAME,
    <ValueGrid as Recordable>::TYPE_NAME,
    <StageStats as Recordable>::TYPE_NAME,
];

/// Calls `visitor` with the payload type named `type_name`; `None` if no such type.
pub fn visit_type<V: PayloadVisitor>(type_name: &str, visitor: V) -> Option<V::Output> {
    Some(match type_name {
        n if n == DepthFrame::TYPE_NAME => visitor.visit::<DepthFrame>(),
        n if n == SegmentationFrame::TYPE_NAME => visitor.visit::<SegmentationFrame>(),
        n if n == RobotPose::TYPE_NAME => visitor.visit::<RobotPose>(),
        n if n == OccupancyMap::TYPE_NAME => visitor.visit::<OccupancyMap>(),
        n if n == WorldTruth::TYPE_NAME => visitor.visit::<WorldTruth>(),
        n if n == Detections::TYPE_NAME => visitor.visit::<Detections>(),
        n if n == SemanticState::TYPE_NAME => visitor.visit::<SemanticState>(),
        n if n == BasisMaps::TYPE_NAME => visitor.visit::<BasisMaps>(),
        n if n == TargetEstimates::TYPE_NAME => visitor.visit::<TargetEstimates>(),
        n if n == ActionCommand::TYPE_NAME => visitor.visit::<ActionCommand>(),
        n if n == ValueGrid::TYPE_NAME => visitor.visit::<ValueGrid>(),
        n if n == StageStats::TYPE_NAME => visitor.visit::<StageStats>(),
        _ => return None,
    })
}

/// A decoded payload of any type, in its wire form (only the used entries).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Decoded {
    /// `sarex/DepthFrame/v1`
    Depth(DepthWire<'static>),
    /// `sarex/SegmentationFrame/v1`
    Segmentation(SegmentationWire<'static>),
    /// `sarex/RobotPose/v1`
    Pose(RobotPose),
    /// `sarex/OccupancyMap/v1`
    Map(MapWire<'static>),
    /// `sarex/WorldTruth/v1`
    Truth(TruthWire<'static>),
    /// `sarex/Detections/v1`
    Detections(DetectionsWire<'static>),
    /// `sarex/SemanticState/v1`
    State(StateWire<'static>),
    /// `sarex/BasisMaps/v2`
    Basis(BasisWire<'static>),
    /// `sarex/TargetEstimates/v1`
    Targets(TargetsWire<'static>),
    /// `sarex/ActionCommand/v1`
    Action(ActionCommand),
    /// `sarex/ValueGrid/v1`
    Values(ValueGridWire<'static>),
    /// `sarex/StageStats/v2`
    Stats(StageStats),
}

impl Decoded {
    /// The payload as JSON (field names as in the wire structs).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or(serde_json::Value::Null)
    }
}

/// The used prefix of `data` for encoding: a size field beyond capacity (a malformed sample
/// being recorded as it was) is clamped, so the recording stays decodable.
fn prefix<T>(data: &[T], len: usize) -> &[T] {
    &data[..len.min(data.len())]
}

fn copy_into<T: Copy>(field: &'static str, dst: &mut [T], src: &[T]) -> Result<(), CodecError> {
    let capacity = dst.len();
    let dst = dst.get_mut(..src.len()).ok_or(CodecError::Length {
        field,
        len: src.len(),
        capacity,
    })?;
    dst.copy_from_slice(src);
    Ok(())
}

fn expect_len(field: &'static str, len: usize, expected: usize) -> Result<(), CodecError> {
    if len == expected {
        Ok(())
    } else {
        Err(CodecError::Length {
            field,
            len,
            capacity: expected,
        })
    }
}

/// Byte arrays as bincode byte strings (one length, then the bytes), always decoded owned.
mod bytes {
    use std::borrow::Cow;

    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(value: &[u8], s: S) -> Result<S::Ok, S::Error> {
        serde_bytes::serialize(value, s)
    }

    pub fn deserialize<'de, 'a, D: Deserializer<'de>>(d: D) -> Result<Cow<'a, [u8]>, D::Error> {
        serde_bytes::ByteBuf::deserialize(d).map(|b| Cow::Owned(b.into_vec()))
    }
}

fn pixels(width: u32, height: u32) -> usize {
    width as usize * height as usize
}

/// [`DepthFrame`] on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthWire<'a> {
    /// Image size and intrinsics.
    pub intrinsics: CameraIntrinsics,
    /// Camera pose.
    pub pose: RobotPose,
    /// `width · height` depths (mm).
    pub depth_mm: Cow<'a, [u16]>,
}

impl Recordable for DepthFrame {
    recycled_loan_to_fill!();

    fn decoded(wire: Self::Wire<'static>) -> Decoded {
        Decoded::Depth(wire)
    }

    const TYPE_NAME: &'static str = type_names::DEPTH_FRAME;
    const LAYOUT: &'static str = "intrinsics: CameraIntrinsics { width u32, height u32, fx f32, fy f32, cx f32, cy f32 }\n\
         pose: RobotPose { x_m f64, y_m f64, yaw_rad f64, camera_height_m f64, cell u32, step u32 }\n\
         depth_mm: u64 length, then u16 × length (row-major, width · height)\n";
    type Wire<'a> = DepthWire<'a>;

    fn wire(&self) -> DepthWire<'_> {
        let n = pixels(self.intrinsics.width, self.intrinsics.height);
        DepthWire {
            intrinsics: self.intrinsics,
            pose: self.pose,
            depth_mm: Cow::Borrowed(prefix(&self.depth_mm, n)),
        }
    }

    fn encode_payload(&self, out: &mut Vec<u8>) -> Result<(), CodecError> {
        let w = self.wire();
        bincode::serde::encode_into_std_write(w.intrinsics, out, config())?;
        bincode::serde::encode_into_std_write(w.pose, out, config())?;
        bulk::slice(out, &w.depth_mm);
        Ok(())
    }

    fn decode_payload(&mut self, bytes: &[u8]) -> Result<(), CodecError> {
        let mut r = bulk::Reader::new(bytes);
        let intrinsics: CameraIntrinsics = r.value()?;
        let pose: RobotPose = r.value()?;
        let n = pixels(intrinsics.width, intrinsics.height).min(MAX_PIXELS);
        r.slice_of_len_into("depth_mm", n, &mut self.depth_mm)?;
        r.finish()?;
        self.intrinsics = intrinsics;
        self.pose = pose;
        Ok(())
    }

    fn fill(&mut self, wire: DepthWire<'_>) -> Result<(), CodecError> {
        let n = pixels(wire.intrinsics.width, wire.intrinsics.height);
        expect_len("depth_mm", wire.depth_mm.len(), n.min(MAX_PIXELS))?;
        copy_into("depth_mm", &mut self.depth_mm, &wire.depth_mm)?;
        self.intrinsics = wire.intrinsics;
        self.pose = wire.pose;
        Ok(())
    }
}

/// [`SegmentationFrame`] on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentationWire<'a> {
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Classes of the labeller.
    pub num_classes: u32,
    /// `width · height` class ids.
    pub class_id: Cow<'a, [u16]>,
    /// `width · height` confidences (0–255).
    #[serde(with = "bytes")]
    pub confidence: Cow<'a, [u8]>,
}

impl Recordable for SegmentationFrame {
    recycled_loan_to_fill!();

    fn decoded(wire: Self::Wire<'static>) -> Decoded {
        Decoded::Segmentation(wire)
    }

    const TYPE_NAME: &'static str = type_names::SEGMENTATION_FRAME;
    const LAYOUT: &'static str = "width u32, height u32, num_classes u32\n\
         class_id: u64 length, then u16 × length (row-major; 65535 = background)\n\
         confidence: u64 length, then u8 × length (0–255 for 0–1)\n";
    type Wire<'a> = SegmentationWire<'a>;

    fn wire(&self) -> SegmentationWire<'_> {
        let n = pixels(self.width, self.height);
        SegmentationWire {
            width: self.width,
            height: self.height,
            num_classes: self.num_classes,
            class_id: Cow::Borrowed(prefix(&self.class_id, n)),
            confidence: Cow::Borrowed(prefix(&self.confidence, n)),
        }
    }

    fn encode_payload(&self, out: &mut Vec<u8>) -> Result<(), CodecError> {
        let w = self.wire();
        for x in [w.width, w.height, w.num_classes] {
            x.put(out);
        }
        bulk::slice(out, &w.class_id);
        bulk::slice(out, &w.confidence);
        Ok(())
    }

    fn decode_payload(&mut self, bytes: &[u8]) -> Result<(), CodecError> {
        let mut r = bulk::Reader::new(bytes);
        let (width, height, num_classes) = (r.number()?, r.number()?, r.number()?);
        let n = pixels(width, height).min(MAX_PIXELS);
        r.slice_of_len_into("class_id", n, &mut self.class_id)?;
        r.slice_of_len_into("confidence", n, &mut self.confidence)?;
        r.finish()?;
        (self.width, self.height, self.num_classes) = (width, height, num_classes);
        Ok(())
    }

    fn fill(&mut self, wire: SegmentationWire<'_>) -> Result<(), CodecError> {
        let n = pixels(wire.width, wire.height).min(MAX_PIXELS);
        expect_len("class_id", wire.class_id.len(), n)?;
        expect_len("confidence", wire.confidence.len(), n)?;
        copy_into("class_id", &mut self.class_id, &wire.class_id)?;
        copy_into("confidence", &mut self.confidence, &wire.confidence)?;
        self.width = wire.width;
        self.height = wire.height;
        self.num_classes = wire.num_classes;
        Ok(())
    }
}

/// Implements [`Recordable`] for a small `Copy` payload that is its own wire form.
macro_rules! recordable_as_is {
    ($ty:ty, $name:expr, $variant:ident, $layout:literal) => {
        impl Recordable for $ty {
            const TYPE_NAME: &'static str = $name;
            const LAYOUT: &'static str = $layout;
            type Wire<'a> = $ty;

            fn wire(&self) -> $ty {
                *self
            }

            fn fill(&mut self, wire: $ty) -> Result<(), CodecError> {
                *self = wire;
                Ok(())
            }

            fn decoded(wire: $ty) -> Decoded {
                Decoded::$variant(wire)
            }
        }
    };
}

recordable_as_is!(
    RobotPose,
    type_names::ROBOT_POSE,
    Pose,
    "x_m f64, y_m f64, yaw_rad f64, camera_height_m f64, cell u32, step u32\n"
);
recordable_as_is!(
    ActionCommand,
    type_names::ACTION_COMMAND,
    Action,
    "action u8 (0 forward, 1 backward, 2 left, 3 right), status u8 (0 moving, 1 done, 2 idle), \
     num_targets u8, _reserved u8, expected_value f32, targets [u16; 4], sweeps u32\n"
);
recordable_as_is!(
    StageStats,
    type_names::STAGE_STATS,
    Stats,
    "stage u32, state u32, received u64, published u64, dropped u64, malformed u64, \
     process_p50_ns u64, process_p99_ns u64, latency_p50_ns u64, latency_p99_ns u64, rate_hz f64\n"
);

/// [`OccupancyMap`] on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapWire<'a> {
    /// Width (cells).
    pub width: u32,
    /// Height (cells).
    pub height: u32,
    /// Cell side (m).
    pub resolution_m: f32,
    /// Corner x (m).
    pub origin_x_m: f32,
    /// Corner y (m).
    pub origin_y_m: f32,
    /// `width · height` cells (0 free, 1 occupied, 255 unknown).
    #[serde(with = "bytes")]
    pub cells: Cow<'a, [u8]>,
}

impl Recordable for OccupancyMap {
    recycled_loan_to_fill!();

    fn decoded(wire: Self::Wire<'static>) -> Decoded {
        Decoded::Map(wire)
    }

    const TYPE_NAME: &'static str = type_names::OCCUPANCY_MAP;
    const LAYOUT: &'static str = "width u32, height u32, resolution_m f32, origin_x_m f32, origin_y_m f32\n\
         cells: u64 length, then u8 × length (row-major; 0 free, 1 occupied, 255 unknown)\n";
    type Wire<'a> = MapWire<'a>;

    fn wire(&self) -> MapWire<'_> {
        MapWire {
            width: self.width,
            height: self.height,
            resolution_m: self.resolution_m,
            origin_x_m: self.origin_x_m,
            origin_y_m: self.origin_y_m,
            cells: Cow::Borrowed(prefix(&self.cells, pixels(self.width, self.height))),
        }
    }

    fn fill(&mut self, wire: MapWire<'_>) -> Result<(), CodecError> {
        expect_len(
            "cells",
            wire.cells.len(),
            pixels(wire.width, wire.height).min(MAX_MAP_CELLS),
        )?;
        copy_into("cells", &mut self.cells, &wire.cells)?;
        self.width = wire.width;
        self.height = wire.height;
        self.resolution_m = wire.resolution_m;
        self.origin_x_m = wire.origin_x_m;
        self.origin_y_m = wire.origin_y_m;
        Ok(())
    }
}

/// [`WorldTruth`] on the wire: the used objects and furniture, and the class names as
/// strings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthWire<'a> {
    /// Objects of the world, including any the payload had no room for.
    pub total_objects: u32,
    /// The objects it holds.
    pub objects: Cow<'a, [TruthObject]>,
    /// Pieces of furniture of the world, including any the payload had no room for.
    pub total_furniture: u32,
    /// The furniture it holds.
    pub furniture: Cow<'a, [TruthFurniture]>,
    /// The name of each class id.
    pub class_names: Vec<String>,
}

impl TruthWire<'_> {
    /// The name of class `id`, if the message names it.
    pub fn class_name(&self, id: u16) -> Option<&str> {
        self.class_names.get(usize::from(id)).map(String::as_str)
    }
}

impl Recordable for WorldTruth {
    fn decoded(wire: Self::Wire<'static>) -> Decoded {
        Decoded::Truth(wire)
    }

    const TYPE_NAME: &'static str = type_names::WORLD_TRUTH;
    const LAYOUT: &'static str = "total_objects u32\n\
         objects: u64 length, then TruthObject × length, each \
         { class_id u16, _reserved u16, position_m [f32; 3] } (m, map frame)\n\
         total_furniture u32\n\
         furniture: u64 length, then TruthFurniture × length, each \
         { class_id u16, _reserved u16, height_m f32, min_m [f32; 2], max_m [f32; 2] }\n\
         class_names: u64 length, then per class a u64 length and that many UTF-8 bytes (at most 32)\n";
    type Wire<'a> = TruthWire<'a>;

    fn wire(&self) -> TruthWire<'_> {
        let classes = (self.num_classes as usize).min(self.class_names.len());
        TruthWire {
            total_objects: self.total_objects,
            objects: Cow::Borrowed(self.objects()),
            total_furniture: self.total_furniture,
            furniture: Cow::Borrowed(self.furniture()),
            class_names: self.class_names[..classes]
                .iter()
                .map(|b| {
                    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
                    String::from_utf8_lossy(&b[..end]).into_owned()
                })
                .collect(),
        }
    }

    fn fill(&mut self, w: TruthWire<'_>) -> Result<(), CodecError> {
        copy_into("objects", &mut self.objects, &w.objects)?;
        copy_into("furniture", &mut self.furniture, &w.furniture)?;
        if w.class_names.len() > self.class_names.len() {
            return Err(CodecError::Length {
                field: "class_names",
                len: w.class_names.len(),
                capacity: self.class_names.len(),
            });
        }
        if let Some(long) = w.class_names.iter().find(|n| n.len() > CLASS_NAME_BYTES) {
            return Err(CodecError::Length {
                field: "class_names",
                len: long.len(),
                capacity: CLASS_NAME_BYTES,
            });
        }
        for (slot, name) in self.class_names.iter_mut().zip(&w.class_names) {
            *slot = sarex_ipc_types::class_name_bytes(name);
        }
        self.total_objects = w.total_objects;
        self.num_objects = w.objects.len() as u32;
        self.total_furniture = w.total_furniture;
        self.num_furniture = w.furniture.len() as u32;
        self.num_classes = w.class_names.len() as u32;
        Ok(())
    }
}

/// [`Detections`] on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionsWire<'a> {
    /// The used detections.
    pub items: Cow<'a, [Detection]>,
}

impl Recordable for Detections {
    fn decoded(wire: Self::Wire<'static>) -> Decoded {
        Decoded::Detections(wire)
    }

    const TYPE_NAME: &'static str = type_names::DETECTIONS;
    const LAYOUT: &'static str = "items: u64 length, then Detection × length, each \
         { class_id u16, _reserved u16, confidence f32, position_m [f32; 3], pixels u32 }\n";
    type Wire<'a> = DetectionsWire<'a>;

    fn wire(&self) -> DetectionsWire<'_> {
        DetectionsWire {
            items: Cow::Borrowed(prefix(&self.items, self.count as usize)),
        }
    }

    fn fill(&mut self, wire: DetectionsWire<'_>) -> Result<(), CodecError> {
        copy_into("items", &mut self.items, &wire.items)?;
        self.count = wire.items.len() as u32;
        Ok(())
    }
}

/// [`SemanticState`] on the wire: per-class arrays have `num_classes` entries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateWire<'a> {
    /// Concept probabilities y.
    pub concept_p: Cow<'a, [f32]>,
    /// Fused confidence x per class.
    pub confidence: Cow<'a, [f32]>,
    /// Position (m) of each class's best detection.
    pub position_m: Cow<'a, [[f32; 3]]>,
    /// Neediness z per class.
    pub neediness: Cow<'a, [f32]>,
    /// Search order (class ids).
    pub search_order: Cow<'a, [u16]>,
    /// The episode's targets.
    pub targets: Cow<'a, [u16]>,
    /// Frame at which each target was found (`u64::MAX`: not yet).
    pub found_frame: Cow<'a, [u64]>,
}

impl Recordable for SemanticState {
    fn decoded(wire: Self::Wire<'static>) -> Decoded {
        Decoded::State(wire)
    }

    const TYPE_NAME: &'static str = type_names::SEMANTIC_STATE;
    const LAYOUT: &'static str = "each field a u64 length then its entries:\n\
         concept_p f32 × num_concepts, confidence f32 × num_classes, position_m [f32; 3] × num_classes,\n\
         neediness f32 × num_classes, search_order u16 × order_len, targets u16 × targets_len,\n\
         found_frame u64 × targets_len (u64::MAX: not found)\n";
    type Wire<'a> = StateWire<'a>;

    fn wire(&self) -> StateWire<'_> {
        let m = usize::from(self.num_classes);
        let t = usize::from(self.targets_len);
        StateWire {
            concept_p: Cow::Borrowed(prefix(&self.concept_p, usize::from(self.num_concepts))),
            confidence: Cow::Borrowed(prefix(&self.confidence, m)),
            position_m: Cow::Borrowed(prefix(&self.position_m, m)),
            neediness: Cow::Borrowed(prefix(&self.neediness, m)),
            search_order: Cow::Borrowed(prefix(&self.search_order, usize::from(self.order_len))),
            targets: Cow::Borrowed(prefix(&self.targets, t)),
            found_frame: Cow::Borrowed(prefix(&self.found_frame, t)),
        }
    }

    fn fill(&mut self, w: StateWire<'_>) -> Result<(), CodecError> {
        let m = w.confidence.len();
        expect_len("position_m", w.position_m.len(), m)?;
        expect_len("neediness", w.neediness.len(), m)?;
        expect_len("found_frame", w.found_frame.len(), w.targets.len())?;
        copy_into("concept_p", &mut self.concept_p, &w.concept_p)?;
        copy_into("confidence", &mut self.confidence, &w.confidence)?;
        copy_into("position_m", &mut self.position_m, &w.position_m)?;
        copy_into("neediness", &mut self.neediness, &w.neediness)?;
        copy_into("search_order", &mut self.search_order, &w.search_order)?;
        copy_into("targets", &mut self.targets, &w.targets)?;
        copy_into("found_frame", &mut self.found_frame, &w.found_frame)?;
        // (the lengths fit the capacities now, all far below u16::MAX)
        self.num_classes = m as u16;
        self.num_concepts = w.concept_p.len() as u16;
        self.order_len = w.search_order.len() as u16;
        self.targets_len = w.targets.len() as u16;
        Ok(())
    }
}

/// [`BasisMaps`] on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BasisWire<'a> {
    /// Width (cells).
    pub width: u32,
    /// Height (cells).
    pub height: u32,
    /// Value maps K.
    pub num_values: u16,
    /// Clearances H.
    pub num_costmaps: u16,
    /// 1 when the episode is over.
    pub episode_done: u32,
    /// Class id of each value map's target (K entries).
    pub targets: Cow<'a, [u16]>,
    /// Exploration functions E (0 or 1).
    pub num_explore: u16,
    /// Class ids declared absent so far.
    pub absent: Cow<'a, [u16]>,
    /// P(in house | not detected so far) of each value map's target (K entries).
    pub in_house: Cow<'a, [f32]>,
    /// `width · height` blocked flags.
    #[serde(with = "bytes")]
    pub blocked: Cow<'a, [u8]>,
    /// `width · height` looked-at flags.
    #[serde(with = "bytes")]
    pub looked: Cow<'a, [u8]>,
    /// `(K + E + H) · width · height` feature values, one basis function after the other.
    pub features: Cow<'a, [f32]>,
}

impl Recordable for BasisMaps {
    recycled_loan_to_fill!();

    fn decoded(wire: Self::Wire<'static>) -> Decoded {
        Decoded::Basis(wire)
    }

    const TYPE_NAME: &'static str = type_names::BASIS_MAPS;
    const LAYOUT: &'static str = "width u32, height u32, num_values u16, num_costmaps u16, episode_done u32\n\
         targets: u64 length, then u16 × num_values\n\
         num_explore u16\n\
         absent: u64 length, then u16 × length\n\
         in_house: u64 length, then f32 × num_values\n\
         blocked: u64 length, then u8 × (width · height)\n\
         looked: u64 length, then u8 × (width · height)\n\
         features: u64 length, then f32 × ((num_values + num_explore + num_costmaps) · width · height), \
         one basis function after the other\n";
    type Wire<'a> = BasisWire<'a>;

    fn wire(&self) -> BasisWire<'_> {
        let cells = pixels(self.width, self.height).min(MAX_MAP_CELLS);
        let rows = self.len().min(MAX_BASIS);
        let features = self.features.as_flattened();
        // Rows are stored at a stride of MAX_MAP_CELLS: contiguous only when the map is full.
        let features = if rows == 0 {
            Cow::Borrowed(&features[..0])
        } else if cells == MAX_MAP_CELLS || rows == 1 {
            Cow::Borrowed(prefix(features, (rows - 1) * MAX_MAP_CELLS + cells))
        } else {
            Cow::Owned(
                self.features[..rows]
                    .iter()
                    .flat_map(|row| &row[..cells])
                    .copied()
                    .collect(),
            )
        };
        BasisWire {
            width: self.width,
            height: self.height,
            num_values: self.num_values,
            num_costmaps: self.num_costmaps,
            episode_done: self.episode_done,
            targets: Cow::Borrowed(prefix(&self.targets, usize::from(self.num_values))),
            num_explore: self.num_explore,
            absent: Cow::Borrowed(prefix(&self.absent, usize::from(self.num_absent))),
            in_house: Cow::Borrowed(prefix(&self.in_house, usize::from(self.num_values))),
            blocked: Cow::Borrowed(prefix(&self.blocked, cells)),
            looked: Cow::Borrowed(prefix(&self.looked, cells)),
            features,
        }
    }

    /// (Written from the payload, not from [`wire`](Recordable::wire), which copies the
    /// features of a map smaller than the capacity into one array first.)
    fn encode_payload(&self, out: &mut Vec<u8>) -> Result<(), CodecError> {
        let cells = pixels(self.width, self.height).min(MAX_MAP_CELLS);
        let rows = self.len().min(MAX_BASIS);
        let values = usize::from(self.num_values);
        self.width.put(out);
        self.height.put(out);
        self.num_values.put(out);
        self.num_costmaps.put(out);
        self.episode_done.put(out);
        bulk::slice(out, prefix(&self.targets, values));
        self.num_explore.put(out);
        bulk::slice(out, prefix(&self.absent, usize::from(self.num_absent)));
        bulk::slice(out, prefix(&self.in_house, values));
        bulk::slice(out, prefix(&self.blocked, cells));
        bulk::slice(out, prefix(&self.looked, cells));
        ((rows * cells) as u64).put(out);
        out.reserve(rows * cells * size_of::<f32>());
        for row in &self.features[..rows] {
            bulk::elements(out, &row[..cells]);
        }
        Ok(())
    }

    fn decode_payload(&mut self, bytes: &[u8]) -> Result<(), CodecError> {
        let mut r = bulk::Reader::new(bytes);
        let (width, height): (u32, u32) = (r.number()?, r.number()?);
        let (num_values, num_costmaps): (u16, u16) = (r.number()?, r.number()?);
        let episode_done: u32 = r.number()?;
        let targets = r.slice_into("targets", &mut self.targets)?;
        let num_explore: u16 = r.number()?;
        let cells = pixels(width, height);
        let rows = usize::from(num_values) + usize::from(num_explore) + usize::from(num_costmaps);
        if cells > MAX_MAP_CELLS
            || rows > MAX_BASIS
            || usize::from(num_values) > MAX_TARGETS
            || usize::from(num_explore) > MAX_EXPLORE
        {
            return Err(CodecError::Length {
                field: "features",
                len: rows * cells,
                capacity: MAX_BASIS * MAX_MAP_CELLS,
            });
        }
        expect_len("targets", targets, usize::from(num_values))?;
        let absent = r.slice_into("absent", &mut self.absent)?;
        r.slice_of_len_into("in_house", usize::from(num_values), &mut self.in_house)?;
        r.slice_of_len_into("blocked", cells, &mut self.blocked)?;
        r.slice_of_len_into("looked", cells, &mut self.looked)?;
        let features = usize::try_from(r.number::<u64>()?).unwrap_or(usize::MAX);
        expect_len("features", features, rows * cells)?;
        // rows one after the other at the used width; each goes to its own row of the payload
        for row in &mut self.features[..rows] {
            r.elements_into(&mut row[..cells])?;
        }
        r.finish()?;
        self.width = width;
        self.height = height;
        self.num_values = num_values;
        self.num_costmaps = num_costmaps;
        self.num_explore = num_explore;
        self.num_absent = absent as u16;
        self.episode_done = episode_done;
        Ok(())
    }

    fn fill(&mut self, w: BasisWire<'_>) -> Result<(), CodecError> {
        let cells = pixels(w.width, w.height);
        let rows = usize::from(w.num_values) + usize::from(w.num_explore) + usize::from(w.num_costmaps);
        if cells > MAX_MAP_CELLS
            || rows > MAX_BASIS
            || usize::from(w.num_values) > MAX_TARGETS
            || usize::from(w.num_explore) > MAX_EXPLORE
        {
            return Err(CodecError::Length {
                field: "features",
                len: rows * cells,
                capacity: MAX_BASIS * MAX_MAP_CELLS,
            });
        }
        expect_len("targets", w.targets.len(), usize::from(w.num_values))?;
        expect_len("in_house", w.in_house.len(), usize::from(w.num_values))?;
        expect_len("blocked", w.blocked.len(), cells)?;
        expect_len("looked", w.looked.len(), cells)?;
        expect_len("features", w.features.len(), rows * cells)?;
        copy_into("targets", &mut self.targets, &w.targets)?;
        copy_into("absent", &mut self.absent, &w.absent)?;
        copy_into("in_house", &mut self.in_house, &w.in_house)?;
        copy_into("blocked", &mut self.blocked, &w.blocked)?;
        copy_into("looked", &mut self.looked, &w.looked)?;
        if cells > 0 {
            for (row, values) in self.features.iter_mut().zip(w.features.chunks_exact(cells)) {
                row[..cells].copy_from_slice(values);
            }
        }
        self.width = w.width;
        self.height = w.height;
        self.num_values = w.num_values;
        self.num_costmaps = w.num_costmaps;
        self.num_explore = w.num_explore;
        self.num_absent = w.absent.len() as u16;
        self.episode_done = w.episode_done;
        Ok(())
    }
}

/// [`TargetEstimates`] on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetsWire<'a> {
    /// The used estimates.
    pub items: Cow<'a, [TargetEstimate]>,
}

impl Recordable for TargetEstimates {
    fn decoded(wire: Self::Wire<'static>) -> Decoded {
        Decoded::Targets(wire)
    }

    const TYPE_NAME: &'static str = type_names::TARGET_ESTIMATES;
    const LAYOUT: &'static str = "items: u64 length, then TargetEstimate × length, each \
         { class_id u16, _reserved u16, value f32, position_m [f32; 3] }\n";
    type Wire<'a> = TargetsWire<'a>;

    fn wire(&self) -> TargetsWire<'_> {
        TargetsWire {
            items: Cow::Borrowed(prefix(&self.items, self.count as usize)),
        }
    }

    fn fill(&mut self, wire: TargetsWire<'_>) -> Result<(), CodecError> {
        copy_into("items", &mut self.items, &wire.items)?;
        self.count = wire.items.len() as u32;
        Ok(())
    }
}

/// [`ValueGrid`] on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValueGridWire<'a> {
    /// Width (cells).
    pub width: u32,
    /// Height (cells).
    pub height: u32,
    /// `width · height` values V(s).
    pub values: Cow<'a, [f32]>,
    /// `width · height` greedy action indices (255: none).
    #[serde(with = "bytes")]
    pub policy: Cow<'a, [u8]>,
}

impl Recordable for ValueGrid {
    recycled_loan_to_fill!();

    fn decoded(wire: Self::Wire<'static>) -> Decoded {
        Decoded::Values(wire)
    }

    const TYPE_NAME: &'static str = type_names::VALUE_GRID;
    const LAYOUT: &'static str = "width u32, height u32\n\
         values: u64 length, then f32 × (width · height) (row-major)\n\
         policy: u64 length, then u8 × (width · height) (0 forward, 1 backward, 2 left, 3 right, 255 none)\n";
    type Wire<'a> = ValueGridWire<'a>;

    fn wire(&self) -> ValueGridWire<'_> {
        let n = pixels(self.width, self.height);
        ValueGridWire {
            width: self.width,
            height: self.height,
            values: Cow::Borrowed(prefix(&self.values, n)),
            policy: Cow::Borrowed(prefix(&self.policy, n)),
        }
    }

    fn encode_payload(&self, out: &mut Vec<u8>) -> Result<(), CodecError> {
        let w = self.wire();
        w.width.put(out);
        w.height.put(out);
        bulk::slice(out, &w.values);
        bulk::slice(out, &w.policy);
        Ok(())
    }

    fn decode_payload(&mut self, bytes: &[u8]) -> Result<(), CodecError> {
        let mut r = bulk::Reader::new(bytes);
        let (width, height) = (r.number()?, r.number()?);
        let n = pixels(width, height).min(MAX_MAP_CELLS);
        r.slice_of_len_into("values", n, &mut self.values)?;
        r.slice_of_len_into("policy", n, &mut self.policy)?;
        r.finish()?;
        (self.width, self.height) = (width, height);
        Ok(())
    }

    fn fill(&mut self, wire: ValueGridWire<'_>) -> Result<(), CodecError> {
        let n = pixels(wire.width, wire.height).min(MAX_MAP_CELLS);
        expect_len("values", wire.values.len(), n)?;
        expect_len("policy", wire.policy.len(), n)?;
        copy_into("values", &mut self.values, &wire.values)?;
        copy_into("policy", &mut self.policy, &wire.policy)?;
        self.width = wire.width;
        self.height = wire.height;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use sarex_ipc_types::{MAX_CONCEPTS, MAX_MAP_SIDE, TraceHop, boxed_default};

    use super::*;

    fn header() -> SampleHeader {
        let mut h = SampleHeader {
            sequence: 41,
            frame: 7,
            origin_ns: 1_000,
            ..SampleHeader::default()
        };
        h.push_hop(TraceHop {
            stage: 2,
            _reserved: 0,
            receive_ns: 1_100,
            start_ns: 1_150,
            publish_ns: 1_900,
        });
        h
    }

    /// Encodes `a`, decodes into a fresh payload `b`, and checks the two agree through `same`.
    fn round_trip<P: Recordable>(a: &P, same: impl Fn(&P, &P) -> bool) -> Vec<u8> {
        let mut bytes = Vec::new();
        encode(&header(), a, &mut bytes).unwrap();
        let mut b = boxed_default::<P>();
        let h = decode_into(&bytes, &mut *b).unwrap();
        assert_eq!(h, header());
        assert!(same(a, &b), "{} did not round-trip", P::TYPE_NAME);
        assert_eq!(decode_header(&bytes).unwrap(), header());
        let (h, decoded) = decode(P::TYPE_NAME, &bytes).unwrap();
        assert_eq!(h, header());
        assert!(decoded.to_json().is_object());
        bytes
    }

    #[test]
    fn depth_round_trips_and_encodes_only_the_used_pixels() {
        let mut a = boxed_default::<DepthFrame>();
        a.intrinsics.width = 32;
        a.intrinsics.height = 24;
        a.intrinsics.fx = 40.0;
        a.pose.x_m = 1.5;
        for (i, d) in a.depth_mm.iter_mut().take(32 * 24).enumerate() {
            *d = (i * 7 % 5000) as u16;
        }
        a.depth_mm[32 * 24] = 9; // beyond the used part: not recorded
        let bytes = round_trip(&*a, |a, b| {
            a.intrinsics == b.intrinsics && a.pose == b.pose && a.depth_mm[..768] == b.depth_mm[..768]
        });
        // header (32 + 8 · 32) + intrinsics 24 + pose 40 + length 8 + 768 · 2
        assert_eq!(bytes.len(), 288 + 24 + 40 + 8 + 768 * 2);
    }

    #[test]
    fn segmentation_map_and_basis_round_trip() {
        let mut s = boxed_default::<SegmentationFrame>();
        s.width = 10;
        s.height = 3;
        s.num_classes = 5;
        for i in 0..30 {
            s.class_id[i] = (i % 5) as u16;
            s.confidence[i] = (i * 8) as u8;
        }
        round_trip(&*s, |a, b| {
            a.width == b.width
                && a.num_classes == b.num_classes
                && a.class_id[..30] == b.class_id[..30]
                && a.confidence[..30] == b.confidence[..30]
        });

        let mut m = boxed_default::<OccupancyMap>();
        m.width = 4;
        m.height = 5;
        m.resolution_m = 0.25;
        m.cells[..20].copy_from_slice(&[0, 1, 255, 0, 1].repeat(4));
        round_trip(&*m, |a, b| {
            a.resolution_m == b.resolution_m && a.cells[..20] == b.cells[..20]
        });

        let mut basis = boxed_default::<BasisMaps>();
        basis.width = 6;
        basis.height = 2;
        basis.num_values = 2;
        basis.num_explore = 1;
        basis.num_costmaps = 1;
        basis.targets[..2].copy_from_slice(&[4, 9]);
        basis.in_house[..2].copy_from_slice(&[0.5, 0.25]);
        basis.num_absent = 1;
        basis.absent[0] = 11;
        basis.blocked[3] = 1;
        basis.looked[5] = 1;
        for (r, row) in basis.features.iter_mut().take(4).enumerate() {
            for (c, v) in row.iter_mut().take(12).enumerate() {
                *v = r as f32 + c as f32 / 16.0;
            }
        }
        let bytes = round_trip(&*basis, |a, b| {
            a.targets[..2] == b.targets[..2]
                && a.in_house[..2] == b.in_house[..2]
                && a.absent_ids() == b.absent_ids()
                && a.num_explore == b.num_explore
                && a.blocked[..12] == b.blocked[..12]
                && a.looked[..12] == b.looked[..12]
                && (0..4).all(|r| a.features[r][..12] == b.features[r][..12])
        });
        let (_, Decoded::Basis(wire)) = decode(BasisMaps::TYPE_NAME, &bytes).unwrap() else {
            panic!("not a basis")
        };
        // rows packed one after the other at the used width
        assert_eq!(wire.features[12], 1.0);
        assert_eq!(wire.features[13], 1.0 + 1.0 / 16.0);
    }

    /// `encode_payload` of `p` against bincode's encoding of `p.wire()` through serde.
    fn bulk_is_bincode<P: Recordable>(p: &P) -> usize {
        let mut fast = Vec::new();
        p.encode_payload(&mut fast).unwrap();
        let serde = bincode::serde::encode_to_vec(p.wire(), config()).unwrap();
        assert_eq!(fast.len(), serde.len(), "{}", P::TYPE_NAME);
        assert!(fast == serde, "{}: the bytes differ", P::TYPE_NAME);
        fast.len()
    }

    /// Numbers that use every byte of their width (a bulk copy that swapped or dropped bytes
    /// would show).
    fn noise(i: usize) -> u64 {
        (i as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15).rotate_left(17)
    }

    #[test]
    fn the_header_is_encoded_as_bincode_encodes_it() {
        let mut h = header();
        h._reserved = 0x0102_0304;
        for (i, hop) in h.trace.iter_mut().enumerate() {
            hop.stage = noise(i) as u32;
            hop._reserved = noise(i + 1) as u32;
            hop.receive_ns = noise(i + 2);
            hop.start_ns = noise(i + 3);
            hop.publish_ns = noise(i + 4);
        }
        let mut fast = Vec::new();
        encode_header(&h, &mut fast);
        assert!(fast == bincode::serde::encode_to_vec(h, config()).unwrap());
        assert_eq!(decode_header(&fast).unwrap(), h);
    }

    #[test]
    fn the_bulk_encodings_are_the_bytes_bincode_writes() {
        let mut d = boxed_default::<DepthFrame>();
        d.intrinsics.width = 37;
        d.intrinsics.height = 11;
        d.intrinsics.fx = 101.5;
        d.pose.yaw_rad = -0.75;
        d.pose.step = 9;
        for (i, v) in d.depth_mm.iter_mut().enumerate() {
            *v = noise(i) as u16;
        }
        assert_eq!(
            bulk_is_bincode(&*d) - bulk_is_bincode(&*boxed_default::<DepthFrame>()),
            37 * 11 * 2
        );

        let mut s = boxed_default::<SegmentationFrame>();
        (s.width, s.height, s.num_classes) = (13, 7, 40);
        for i in 0..s.class_id.len() {
            s.class_id[i] = noise(i) as u16;
            s.confidence[i] = noise(i + 7) as u8;
        }
        bulk_is_bincode(&*s);

        let mut g = boxed_default::<ValueGrid>();
        (g.width, g.height) = (29, 17);
        for i in 0..g.values.len() {
            g.values[i] = f32::from_bits(noise(i) as u32 & 0x3fff_ffff);
            g.policy[i] = noise(i) as u8;
        }
        bulk_is_bincode(&*g);

        // the basis: a map narrower than the capacity (rows at a stride), a full one (one
        // contiguous array), one row, and none
        let mut basis = boxed_default::<BasisMaps>();
        basis.num_values = 2;
        basis.num_explore = 1;
        basis.num_costmaps = 2;
        basis.targets[..2].copy_from_slice(&[4, 9]);
        basis.in_house[..2].copy_from_slice(&[0.5, 0.25]);
        basis.num_absent = 3;
        basis.absent[..3].copy_from_slice(&[11, 2, 7]);
        basis.episode_done = 1;
        for (r, row) in basis.features.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = f32::from_bits(noise(r * MAX_MAP_CELLS + c) as u32 & 0x3fff_ffff);
            }
        }
        for i in 0..basis.blocked.len() {
            basis.blocked[i] = noise(i) as u8 & 1;
            basis.looked[i] = noise(i + 3) as u8 & 1;
        }
        for (width, height, rows) in [
            (23, 19, 5u16),
            (MAX_MAP_SIDE as u32, MAX_MAP_SIDE as u32, 5),
            (23, 19, 1),
            (23, 19, 0),
        ] {
            (basis.width, basis.height) = (width, height);
            basis.num_costmaps = rows.saturating_sub(3);
            (basis.num_values, basis.num_explore) = match rows {
                0 => (0, 0),
                1 => (1, 0),
                _ => (2, 1),
            };
            assert_eq!(basis.len(), usize::from(rows));
            bulk_is_bincode(&*basis);
        }
    }

    /// The payload `bytes` decode to by `decode_payload` and by serde's wire form and `fill`,
    /// each as its encoding (or refused): the two ways must agree on every input.
    fn both_decodings<P: Recordable>(bytes: &[u8]) -> (Result<Vec<u8>, String>, Result<Vec<u8>, String>) {
        let encoded = |p: &P| {
            let mut out = Vec::new();
            p.encode_payload(&mut out).unwrap();
            out
        };
        // (which check fails first may differ: serde reads the whole wire form before `fill`
        // compares lengths, the bulk decoding stops at the first length that is wrong)
        let kind = |_: CodecError| "refused".to_owned();
        let mut bulk = boxed_default::<P>();
        let bulk = bulk.decode_payload(bytes).map(|()| encoded(&bulk)).map_err(kind);
        let mut serde = boxed_default::<P>();
        let serde = decode_wire::<P::Wire<'static>>(bytes)
            .and_then(|w| serde.fill(w))
            .map(|()| encoded(&serde))
            .map_err(kind);
        (bulk, serde)
    }

    /// `bytes` cut short and with bytes changed, at many places: the two decodings agree on
    /// each; the message itself decodes to itself.
    fn bulk_decodes_as_serde_does<P: Recordable>(p: &P) {
        let mut bytes = Vec::new();
        p.encode_payload(&mut bytes).unwrap();
        let (bulk, serde) = both_decodings::<P>(&bytes);
        assert_eq!(bulk.as_ref(), Ok(&bytes), "{}", P::TYPE_NAME);
        assert_eq!(bulk, serde);
        let mut cuts: Vec<usize> = (0..bytes.len().min(120)).collect();
        cuts.extend([bytes.len() / 2, bytes.len() - 1]);
        for cut in cuts {
            let (bulk, serde) = both_decodings::<P>(&bytes[..cut]);
            assert!(bulk.is_err(), "{}: cut at {cut} decoded", P::TYPE_NAME);
            assert_eq!(bulk, serde, "{}: cut at {cut}", P::TYPE_NAME);
        }
        let mut long = bytes.clone();
        long.push(7);
        assert!(matches!(
            boxed_default::<P>().decode_payload(&long),
            Err(CodecError::Trailing(1))
        ));
        assert!(both_decodings::<P>(&long).1.is_err());
        // every byte of the size fields and lengths at the front, set to a few values
        for at in 0..bytes.len().min(96) {
            for value in [0u8, 1, 2, 9, 0x7f, 0xff] {
                let mut changed = bytes.clone();
                changed[at] = value;
                let (bulk, serde) = both_decodings::<P>(&changed);
                assert_eq!(bulk, serde, "{}: byte {at} set to {value}", P::TYPE_NAME);
            }
        }
    }

    #[test]
    fn the_bulk_decodings_agree_with_serde_on_good_and_damaged_messages() {
        let mut d = boxed_default::<DepthFrame>();
        (d.intrinsics.width, d.intrinsics.height) = (9, 5);
        for (i, v) in d.depth_mm.iter_mut().take(45).enumerate() {
            *v = noise(i) as u16;
        }
        bulk_decodes_as_serde_does(&*d);

        let mut s = boxed_default::<SegmentationFrame>();
        (s.width, s.height, s.num_classes) = (7, 3, 12);
        for i in 0..21 {
            s.class_id[i] = noise(i) as u16;
            s.confidence[i] = noise(i + 1) as u8;
        }
        bulk_decodes_as_serde_does(&*s);

        let mut g = boxed_default::<ValueGrid>();
        (g.width, g.height) = (6, 4);
        for i in 0..24 {
            g.values[i] = f32::from_bits(noise(i) as u32 & 0x3fff_ffff);
            g.policy[i] = noise(i) as u8 & 3;
        }
        bulk_decodes_as_serde_does(&*g);

        let mut basis = boxed_default::<BasisMaps>();
        (basis.width, basis.height) = (5, 3);
        (basis.num_values, basis.num_explore, basis.num_costmaps) = (2, 1, 1);
        basis.targets[..2].copy_from_slice(&[4, 9]);
        basis.in_house[..2].copy_from_slice(&[0.5, 0.25]);
        basis.num_absent = 1;
        basis.absent[0] = 3;
        for (r, row) in basis.features.iter_mut().take(4).enumerate() {
            for (c, v) in row.iter_mut().take(15).enumerate() {
                *v = f32::from_bits(noise(r * 15 + c) as u32 & 0x3fff_ffff);
            }
        }
        basis.blocked[..15].copy_from_slice(&[0, 1, 0].repeat(5));
        basis.looked[..15].copy_from_slice(&[1, 1, 0].repeat(5));
        bulk_decodes_as_serde_does(&*basis);
        // a `looked` array one entry short, its length saying so (the rest consistent)
        let mut bytes = Vec::new();
        basis.encode_payload(&mut bytes).unwrap();
        let looked_at = bytes.len() - (8 + 4 * 4 * 15) - 15 - 8;
        assert_eq!(bytes[looked_at..looked_at + 8], 15u64.to_le_bytes());
        bytes[looked_at..looked_at + 8].copy_from_slice(&14u64.to_le_bytes());
        bytes.remove(looked_at + 8);
        let (bulk, serde) = both_decodings::<BasisMaps>(&bytes);
        assert!(bulk.is_err() && serde.is_err(), "{bulk:?} {serde:?}");
    }

    #[test]
    fn state_detections_and_small_types_round_trip() {
        let mut st = boxed_default::<SemanticState>();
        st.num_classes = 3;
        st.num_concepts = 2;
        st.order_len = 2;
        st.targets_len = 1;
        st.concept_p[..2].copy_from_slice(&[0.25, 0.75]);
        st.confidence[..3].copy_from_slice(&[0.0, 0.9, 0.1]);
        st.position_m[1] = [1.0, 2.0, 0.5];
        st.neediness[..3].copy_from_slice(&[0.5, -0.1, 0.2]);
        st.search_order[..2].copy_from_slice(&[0, 2]);
        st.targets[0] = 0;
        st.found_frame[0] = u64::MAX;
        round_trip(&*st, |a, b| {
            a.num_classes == b.num_classes
                && a.concept_p[..2] == b.concept_p[..2]
                && a.position_m[..3] == b.position_m[..3]
                && a.neediness[..3] == b.neediness[..3]
                && a.search_order[..2] == b.search_order[..2]
                && a.found_frame[0] == b.found_frame[0]
                && b.targets_len == 1
        });

        let mut d = boxed_default::<Detections>();
        d.count = 2;
        d.items[1].class_id = 3;
        d.items[1].position_m = [0.5, 0.25, 1.0];
        round_trip(&*d, |a, b| a.count == b.count && a.items[..2] == b.items[..2]);

        let action = ActionCommand {
            action: 3,
            status: 0,
            num_targets: 1,
            expected_value: 0.5,
            sweeps: 12,
            ..ActionCommand::default()
        };
        round_trip(&action, |a, b| a == b);
        let pose = RobotPose {
            x_m: 1.0,
            yaw_rad: -0.5,
            cell: 9,
            ..RobotPose::default()
        };
        round_trip(&pose, |a, b| a == b);
    }

    #[test]
    fn world_truth_round_trips_with_its_names_and_refuses_a_name_too_long() {
        let mut t = boxed_default::<WorldTruth>();
        t.set_class_names(&["table", "cup", "cutting_board"]).unwrap();
        t.set_objects(&[
            TruthObject {
                class_id: 1,
                position_m: [1.5, 2.25, 0.8],
                ..TruthObject::default()
            },
            TruthObject {
                class_id: 2,
                position_m: [0.5, 0.25, 0.9],
                ..TruthObject::default()
            },
        ]);
        t.set_furniture(&[TruthFurniture {
            class_id: 0,
            height_m: 0.75,
            min_m: [1.0, 2.0],
            max_m: [2.0, 2.5],
            ..TruthFurniture::default()
        }]);
        t.total_objects = 300; // (as if 298 had not fitted)
        let bytes = round_trip(&*t, |a, b| {
            a.objects() == b.objects()
                && a.furniture() == b.furniture()
                && a.total_objects == b.total_objects
                && b.class_name(2) == Some("cutting_board")
                && b.num_classes == 3
        });
        let (_, Decoded::Truth(wire)) = decode(WorldTruth::TYPE_NAME, &bytes).unwrap() else {
            panic!("not a truth")
        };
        assert_eq!(wire.class_name(1), Some("cup"));
        assert_eq!(wire.total_objects, 300);
        // header 288 + total 4 + (8 + 2 · 16) + total 4 + (8 + 24) + 8 + (8 + 5) + (8 + 3) + (8 + 13)
        assert_eq!(bytes.len(), 288 + 4 + 40 + 4 + 32 + 8 + 13 + 11 + 21);

        let long = TruthWire {
            class_names: vec!["x".repeat(CLASS_NAME_BYTES + 1)],
            ..wire
        };
        let mut bytes = Vec::new();
        bincode::serde::encode_into_std_write(header(), &mut bytes, config()).unwrap();
        bincode::serde::encode_into_std_write(&long, &mut bytes, config()).unwrap();
        assert!(matches!(
            decode_into(&bytes, &mut *t),
            Err(CodecError::Length {
                field: "class_names",
                ..
            })
        ));
    }

    #[test]
    fn value_grid_round_trips_and_encodes_only_the_used_cells() {
        let mut g = boxed_default::<ValueGrid>();
        g.width = 5;
        g.height = 3;
        for i in 0..15 {
            g.values[i] = i as f32 * 0.5 - 2.0;
            g.policy[i] = if i == 7 { 255 } else { (i % 4) as u8 };
        }
        g.values[15] = 9.0; // beyond the used part: not recorded
        let bytes = round_trip(&*g, |a, b| {
            a.width == b.width
                && a.height == b.height
                && a.values[..15] == b.values[..15]
                && a.policy[..15] == b.policy[..15]
        });
        // header 288 + width, height 8 + (length 8 + 15 · 4) + (length 8 + 15)
        assert_eq!(bytes.len(), 288 + 8 + 8 + 60 + 8 + 15);
        let (_, Decoded::Values(wire)) = decode(ValueGrid::TYPE_NAME, &bytes).unwrap() else {
            panic!("not a value grid")
        };
        assert_eq!(wire.values.len(), 15);
        assert_eq!(wire.policy[7], 255);
        // a grid claiming more cells than it carries is refused
        let mut wrong = bytes.clone();
        wrong[288] = 6;
        assert!(matches!(
            decode_into(&wrong, &mut *g),
            Err(CodecError::Length { .. })
        ));
    }

    #[test]
    fn corrupt_messages_give_errors_not_panics() {
        let mut d = boxed_default::<DepthFrame>();
        d.intrinsics.width = 8;
        d.intrinsics.height = 8;
        let mut bytes = Vec::new();
        encode(&header(), &*d, &mut bytes).unwrap();
        let mut into = boxed_default::<DepthFrame>();
        // every truncation fails cleanly
        for cut in [0, 10, 287, 288, 300, bytes.len() - 1] {
            assert!(decode_into(&bytes[..cut], &mut *into).is_err(), "cut at {cut}");
        }
        // trailing bytes
        let mut long = bytes.clone();
        long.push(0);
        assert!(matches!(
            decode_into(&long, &mut *into),
            Err(CodecError::Trailing(1))
        ));
        // a size field that disagrees with the data: width 9 claims 72 pixels, 64 are there
        let mut wrong = bytes.clone();
        wrong[288] = 9;
        assert!(matches!(
            decode_into(&wrong, &mut *into),
            Err(CodecError::Length { .. })
        ));
        // a length beyond capacity
        let mut st = boxed_default::<SemanticState>();
        let mut bytes = Vec::new();
        encode(&header(), &*st, &mut bytes).unwrap();
        bytes[288..296].copy_from_slice(&(MAX_CONCEPTS as u64 + 1).to_le_bytes());
        bytes.extend(std::iter::repeat_n(0u8, 4 * (MAX_CONCEPTS + 1)));
        assert!(decode_into(&bytes, &mut *st).is_err());
        assert!(matches!(
            decode("sarex/Nope/v1", &bytes),
            Err(CodecError::UnknownType(_))
        ));
    }

    /// Found by the codec fuzz target: a byte string's length field claiming 2^55 bytes made
    /// the decoder allocate them (the process aborted, "memory allocation of
    /// 36028797018963976 bytes failed"). Decoding is limited to [`MAX_MESSAGE_BYTES`]; a
    /// full-size basis, the largest payload, still decodes.
    #[test]
    fn a_corrupt_length_is_an_error_not_an_allocation() {
        // An occupancy map message: the header (288 bytes), 2 × 2 cells of 0.1 m at the
        // origin, and a cell byte string whose length says 2^55.
        let mut bytes = vec![0u8; 288];
        for field in [
            2u32.to_le_bytes(),
            2u32.to_le_bytes(),
            0.1f32.to_le_bytes(),
            [0; 4],
            [0; 4],
        ] {
            bytes.extend(field);
        }
        bytes.extend((1u64 << 55).to_le_bytes());
        bytes.extend([0u8; 4]);
        assert!(matches!(
            decode(type_names::OCCUPANCY_MAP, &bytes),
            Err(CodecError::Decode(_))
        ));
        let mut map = boxed_default::<OccupancyMap>();
        assert!(decode_into(&bytes, &mut *map).is_err());

        let mut basis = boxed_default::<BasisMaps>();
        basis.width = MAX_MAP_SIDE as u32;
        basis.height = MAX_MAP_SIDE as u32;
        basis.num_values = MAX_TARGETS as u16;
        basis.num_explore = MAX_EXPLORE as u16;
        basis.num_costmaps = (MAX_BASIS - MAX_TARGETS - MAX_EXPLORE) as u16;
        let mut encoded = Vec::new();
        encode(&header(), &*basis, &mut encoded).unwrap();
        assert!(encoded.len() > 8 << 20 && encoded.len() < MAX_MESSAGE_BYTES);
        let mut back = boxed_default::<BasisMaps>();
        decode_into(&encoded, &mut *back).unwrap();
        assert_eq!((back.width, back.num_costmaps), (basis.width, basis.num_costmaps));
    }

    #[test]
    fn type_names_match_the_payload_declarations() {
        for name in TYPE_NAMES {
            assert!(
                type_names::ALL.contains(name),
                "{name} is not a declared payload type"
            );
            assert!(visit_type(name, NameOf).is_some_and(|n| n == *name));
        }
        struct NameOf;
        impl PayloadVisitor for NameOf {
            type Output = &'static str;
            fn visit<P: Recordable>(self) -> &'static str {
                P::TYPE_NAME
            }
        }
    }
}
