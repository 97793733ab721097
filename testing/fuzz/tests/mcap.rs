//! The robust MCAP reader on damaged copies of `recordings/default.mcap` (bit flips, bytes
//! set, cuts, ranges overwritten, duplicated, deleted or inserted):
//!
//! - [`read_messages`] and [`read_attachments_and_metadata`] never panic;
//! - the outcome counts exactly the messages it delivered, and every damage it reports is at
//!   a byte offset inside the file;
//! - no silent loss: fewer messages than the intact file's are always reported as damage or
//!   bad records (what `sarex export` fails on without `--keep-going`);
//! - every delivered sarex message decodes or gives a codec error, never a panic.

use std::ops::ControlFlow;
use std::path::Path;
use std::sync::LazyLock;

use proptest::prelude::*;
use sarex_fuzz::{apply_bytes, byte_edit};
use sarex_record::codec;
use sarex_record::read::{ReadOutcome, read_attachments_and_metadata, read_messages};

/// The bundled recording and its number of messages.
static RECORDING: LazyLock<(Vec<u8>, u64)> = LazyLock::new(|| {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../recordings/default.mcap");
    let bytes = std::fs::read(path).unwrap();
    let outcome = read_messages(&bytes, |_| ControlFlow::Continue(()));
    assert!(outcome.is_intact() && outcome.messages > 0, "{outcome:?}");
    let messages = outcome.messages;
    (bytes, messages)
});

fn check_offsets(outcome: &ReadOutcome, len: usize) -> Result<(), TestCaseError> {
    for damage in outcome.damage.iter().chain(&outcome.bad_records) {
        prop_assert!(damage.offset <= len as u64, "{damage} in a file of {len} bytes");
        prop_assert!(!damage.message.is_empty());
    }
    Ok(())
}

/// Reads `bytes` as sarex does and checks the properties above against the intact file's
/// `intact` messages.
pub fn check_recording(bytes: &[u8], intact: u64) -> Result<(), TestCaseError> {
    let mut delivered = 0u64;
    let outcome = read_messages(bytes, |m| {
        delivered += 1;
        if let Some(schema) = &m.channel.schema
            && codec::TYPE_NAMES.contains(&schema.name.as_str())
        {
            let _ = codec::decode(&schema.name, m.data);
        }
        ControlFlow::Continue(())
    });
    prop_assert_eq!(outcome.messages, delivered, "the count is of what was delivered");
    check_offsets(&outcome, bytes.len())?;
    prop_assert!(
        delivered >= intact || !outcome.is_intact(),
        "silent loss: {delivered} of {intact} messages read, no damage reported: {outcome:?}"
    );
    let extras = read_attachments_and_metadata(bytes);
    check_offsets(&extras.outcome, bytes.len())?;
    for a in &extras.attachments {
        prop_assert!(a.offset < bytes.len() as u64);
    }
    Ok(())
}

proptest! {
    #![proptest_config(sarex_fuzz::config(60))]

    #[test]
    fn a_damaged_recording_is_read_to_the_damage_and_never_loses_in_silence(
        edits in proptest::collection::vec(byte_edit(64), 1..4),
    ) {
        let (intact, messages) = &*RECORDING;
        let mut bytes = intact.clone();
        apply_bytes(&mut bytes, &edits);
        check_recording(&bytes, *messages)?;
    }

    /// Small edits near the start of the file, where the header, schemas, channels and the
    /// first chunk's header are (a random position in 3 MB is almost always compressed data).
    #[test]
    fn damage_to_the_records_before_the_first_chunk_s_data_is_never_silent(
        at in 0usize..4096,
        edit in prop_oneof![
            (0u8..8).prop_map(|bit| (1u8 << bit, false)),
            any::<u8>().prop_map(|b| (b, true)),
        ],
    ) {
        let (intact, messages) = &*RECORDING;
        let mut bytes = intact.clone();
        let (value, set) = edit;
        if set { bytes[at] = value } else { bytes[at] ^= value }
        check_recording(&bytes, *messages)?;
    }
}
