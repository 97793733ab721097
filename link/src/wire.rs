//! What a sample looks like on the link: a 16-byte link header — the link's own sequence
//! number for the topic (from 0, per publishing run: a gap is a sample lost on the link) and
//! how many samples the publishing host's bridge had missed before the link so far — then the
//! recorded encoding of the sample ([`sarex_record::codec::encode`]: its header and the used
//! part of its payload).

/// Bytes of the link header.
pub const LINK_HEADER: usize = 16;

/// The link header of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkHeader {
    /// The link's sequence number of the sample on its topic.
    pub sequence: u64,
    /// Samples the publishing host's bridge missed on this topic so far.
    pub lost_before: u64,
}

impl LinkHeader {
    /// Writes the header at the start of `out` (which must hold [`LINK_HEADER`] bytes there).
    pub fn write(&self, out: &mut [u8]) {
        out[..8].copy_from_slice(&self.sequence.to_le_bytes());
        out[8..LINK_HEADER].copy_from_slice(&self.lost_before.to_le_bytes());
    }

    /// The header and the encoded sample after it; `None` for fewer than [`LINK_HEADER`] bytes.
    pub fn split(bytes: &[u8]) -> Option<(LinkHeader, &[u8])> {
        let (head, rest) = bytes.split_at_checked(LINK_HEADER)?;
        let word = |at: usize| u64::from_le_bytes(head[at..at + 8].try_into().unwrap_or([0; 8]));
        Some((
            LinkHeader {
                sequence: word(0),
                lost_before: word(8),
            },
            rest,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_header_reads_back_as_written_and_short_input_is_refused() {
        let header = LinkHeader {
            sequence: 0x0102_0304_0506_0708,
            lost_before: 7,
        };
        let mut bytes = vec![0u8; LINK_HEADER];
        header.write(&mut bytes);
        bytes.extend_from_slice(b"sample");
        assert_eq!(bytes[0], 0x08, "little-endian");
        assert_eq!(LinkHeader::split(&bytes), Some((header, &b"sample"[..])));
        assert_eq!(LinkHeader::split(&bytes[..LINK_HEADER - 1]), None);
        assert_eq!(LinkHeader::split(&bytes[..LINK_HEADER]), Some((header, &[][..])));
    }
}
