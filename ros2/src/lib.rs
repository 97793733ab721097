//! # sarex-ros2: a robot's ROS 2 data in, SAREx's traffic out as ROS 2
//!
//! Since ROS 2 Iron rosbag2 records MCAP by default: channels of schema encoding `ros2msg`
//! (the `.msg` text) and message encoding `cdr`. This crate holds what SAREx needs of that:
//!
//! - [`msgs`]: the few message types (images, camera info, poses and transforms, occupancy
//!   grids, twists) as serde structs, with the definitions rosbag2 embeds;
//! - [`decode`] and [`encode`]: CDR with its 4-byte encapsulation header, by the `cdr` crate;
//! - [`convert`]: messages into the sensor bridge's payloads and back;
//! - [`frames`]: a bag's messages paired into SAREx frames by header stamp, every message that
//!   cannot be used counted and named ([`frames::Fault`]), and [`frames::Tf`], the latest
//!   transform of each frame pair composed along a chain.

pub mod convert;
pub mod frames;
pub mod msgs;

use serde::Serialize;
use serde::de::DeserializeOwned;

/// MCAP's profile name for ROS 2 bags.
pub const PROFILE: &str = "ros2";
/// The schema encoding of a ROS 2 bag's channels.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// The message encoding of a ROS 2 bag's channels.
pub const MESSAGE_ENCODING: &str = "cdr";

/// A message that does not decode as its type.
#[derive(Debug, thiserror::Error)]
#[error("CDR: {0}")]
pub struct CdrError(String);

/// A CDR message (encapsulation header first: either byte order) as `T`.
pub fn decode<T: DeserializeOwned>(data: &[u8]) -> Result<T, CdrError> {
    cdr::deserialize(data).map_err(|e| CdrError(e.to_string()))
}

/// `msg` as a little-endian CDR message (with its encapsulation header), as ROS 2 writes it.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, CdrError> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite).map_err(|e| CdrError(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{Header, Image, Time};

    /// The bytes ROS 2 puts on the wire for a small image, written out by hand from the CDR
    /// rules (XCDR1, little-endian: the encapsulation header 00 01 00 00; each primitive
    /// aligned to its size from the start of the body; a string as its length with the
    /// terminating NUL, its bytes and the NUL; a sequence as its length and its elements).
    #[test]
    fn an_image_encodes_as_ros_2_lays_it_out_and_decodes_back() {
        let image = Image {
            header: Header {
                stamp: Time { sec: 7, nanosec: 9 },
                frame_id: "cam".into(),
            },
            height: 1,
            width: 2,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: 2,
            data: vec![0xAA, 0xBB],
        };
        let mut want: Vec<u8> = vec![0x00, 0x01, 0x00, 0x00];
        want.extend(7i32.to_le_bytes()); // stamp.sec (body offset 0)
        want.extend(9u32.to_le_bytes()); // stamp.nanosec (4)
        want.extend(4u32.to_le_bytes()); // frame_id: length with the NUL (8)
        want.extend(b"cam\0"); // (12..16)
        want.extend(1u32.to_le_bytes()); // height (16)
        want.extend(2u32.to_le_bytes()); // width (20)
        want.extend(6u32.to_le_bytes()); // encoding (24)
        want.extend(b"mono8\0"); // (28..34)
        want.push(0); // is_bigendian (34)
        want.push(0); // padding to 4 (35)
        want.extend(2u32.to_le_bytes()); // step (36)
        want.extend(2u32.to_le_bytes()); // data: length (40)
        want.extend([0xAA, 0xBB]); // (44..46)
        let bytes = encode(&image).unwrap();
        assert_eq!(bytes, want);
        let back: Image = decode(&bytes).unwrap();
        assert_eq!(back, image);
    }

    /// A big-endian message (encapsulation 00 00) decodes too; a truncated one is an error,
    /// not a panic or a huge allocation.
    #[test]
    fn big_endian_and_truncated_messages() {
        let time = Time { sec: 1, nanosec: 2 };
        let mut be = vec![0x00, 0x00, 0x00, 0x00];
        be.extend(1i32.to_be_bytes());
        be.extend(2u32.to_be_bytes());
        assert_eq!(decode::<Time>(&be).unwrap(), time);
        let image = encode(&Image {
            data: vec![1; 100],
            ..Image::default()
        })
        .unwrap();
        for cut in [0, 3, 10, image.len() - 1] {
            assert!(decode::<Image>(&image[..cut]).is_err(), "cut at {cut}");
        }
        // a sequence that claims 4 G elements in a few bytes
        let mut lying = image[..image.len() - 104].to_vec();
        lying.extend(u32::MAX.to_le_bytes());
        assert!(decode::<Image>(&lying).is_err());
    }
}
