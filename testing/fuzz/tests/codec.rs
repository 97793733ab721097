//! The payload codec (`sarex_record::codec`): a recorded message is the sample header and
//! the used part of its payload, in bincode.
//!
//! - decoding any bytes as any payload type gives a value or a codec error, never a panic;
//! - a message that decodes encodes back to the same bytes, and its decoded form is the
//!   same after the round trip: decode(encode(x)) = x for every x the codec can hold;
//!   inputs are real messages of every type in `recordings/default.mcap` with bytes flipped
//!   or set (most still decode, with other values: NaN, huge sizes, other ids), and random
//!   bytes.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::LazyLock;

use proptest::prelude::*;
use sarex_fuzz::{ByteEdit, apply_bytes, byte_edit};
use sarex_ipc_types::boxed_default;
use sarex_record::codec::{self, PayloadVisitor, Recordable};

/// One message of each payload type the bundled recording holds (the first, and a later
/// one), by type name.
static MESSAGES: LazyLock<Vec<(String, Vec<u8>)>> = LazyLock::new(|| {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../recordings/default.mcap");
    let bytes = std::fs::read(path).unwrap();
    let mut by_type: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    sarex_record::read::read_messages(&bytes, |m| {
        if let Some(schema) = &m.channel.schema {
            let kept = by_type.entry(schema.name.clone()).or_default();
            if kept.len() < 2 || m.sequence == 40 {
                kept.push(m.data.to_vec());
            }
        }
        ControlFlow::Continue(())
    });
    let messages: Vec<(String, Vec<u8>)> = by_type
        .into_iter()
        .flat_map(|(name, all)| all.into_iter().map(move |m| (name.clone(), m)))
        .collect();
    assert!(messages.len() >= 10, "{} messages", messages.len());
    messages
});

/// Decodes `bytes` as `P` into a payload; if that succeeds, checks the round trip.
struct RoundTrip<'b>(&'b [u8]);

impl PayloadVisitor for RoundTrip<'_> {
    type Output = Result<bool, TestCaseError>;

    fn visit<P: Recordable>(self) -> Self::Output {
        let mut payload = boxed_default::<P>();
        let Ok(header) = codec::decode_into(self.0, &mut *payload) else {
            // (the owned wire form is not checked against the payload's size fields and
            // capacities, `decode_into` is: a message may decode as a wire form and still be
            // refused as a payload, but never the other way round)
            return Ok(false);
        };
        // x = the payload decoded; decode(encode(x)) = x, compared by their encodings (a
        // NaN is not equal to itself, its bits are) and, when they hold no NaN, by value.
        let mut encoded = Vec::new();
        codec::encode(&header, &*payload, &mut encoded).unwrap();
        let mut again = boxed_default::<P>();
        let header_again = codec::decode_into(&encoded, &mut *again).unwrap();
        prop_assert_eq!(header, header_again);
        let mut reencoded = Vec::new();
        codec::encode(&header_again, &*again, &mut reencoded).unwrap();
        prop_assert!(reencoded == encoded, "{}: decode(encode(x)) != x", P::TYPE_NAME);
        let (_, d1) = codec::decode(P::TYPE_NAME, &encoded).unwrap();
        let (_, d2) = codec::decode(P::TYPE_NAME, &reencoded).unwrap();
        let json = serde_json::to_string(&d1.to_json()).unwrap();
        if !json.contains("null") {
            prop_assert_eq!(d1, d2);
        }
        // Except for a class name with a NUL inside (the payload keeps names NUL-padded, so
        // it ends there), the message itself is what encoding the payload gives back.
        if P::TYPE_NAME != sarex_ipc_types::type_names::WORLD_TRUTH {
            prop_assert!(encoded == self.0, "{}: encode(decode(b)) != b", P::TYPE_NAME);
        }
        // `validate` of what was decoded answers, whatever the values.
        let _ = sarex_ipc_types::Validate::validate(&*payload);
        Ok(true)
    }
}

/// Only value-changing edits (no length change) keep most messages decodable.
fn value_edit() -> impl Strategy<Value = ByteEdit> {
    byte_edit(8).prop_filter("keeps the length", |e| {
        matches!(
            e,
            ByteEdit::FlipBit { .. } | ByteEdit::SetByte { .. } | ByteEdit::Overwrite { .. }
        )
    })
}

proptest! {
    #![proptest_config(sarex_fuzz::config(400))]

    #[test]
    fn a_recorded_message_with_changed_values_round_trips_or_is_refused(
        which in any::<proptest::sample::Index>(),
        edits in proptest::collection::vec(value_edit(), 0..4),
    ) {
        let (name, message) = &MESSAGES[which.index(MESSAGES.len())];
        let mut bytes = message.clone();
        apply_bytes(&mut bytes, &edits);
        codec::visit_type(name, RoundTrip(&bytes)).expect("a sarex type")?;
    }

    #[test]
    fn any_bytes_decode_as_any_type_or_give_an_error(
        which in any::<proptest::sample::Index>(),
        edits in proptest::collection::vec(byte_edit(64), 0..6),
        random in proptest::collection::vec(any::<u8>(), 0..600),
        fresh in any::<bool>(),
    ) {
        let names = codec::TYPE_NAMES;
        let name = names[which.index(names.len())];
        let mut bytes = match fresh {
            true => random,
            false => MESSAGES[which.index(MESSAGES.len())].1.clone(),
        };
        apply_bytes(&mut bytes, &edits);
        let _ = codec::decode(name, &bytes);
        let _ = codec::decode_header(&bytes);
        codec::visit_type(name, RoundTrip(&bytes)).expect("a sarex type")?;
    }
}

/// The round trip can fail: a message whose last byte is dropped does not decode, and one
/// with a byte appended is refused too (trailing bytes), for every recorded type.
#[test]
fn cut_or_extended_messages_are_refused() {
    for (name, message) in MESSAGES.iter() {
        let cut = &message[..message.len() - 1];
        assert!(codec::decode(name, cut).is_err(), "{name}");
        let mut longer = message.clone();
        longer.push(0);
        assert!(codec::decode(name, &longer).is_err(), "{name}");
        assert!(
            codec::visit_type(name, RoundTrip(message)).unwrap().unwrap(),
            "{name}"
        );
    }
}
