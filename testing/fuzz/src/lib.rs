//! # sarex-fuzz
//!
//! Test-only. The property and fuzz targets over everything sarex reads from outside the
//! process — pipeline files and `--set` overrides, MCAP recordings and the payload codec,
//! samples written by a foreign stage binary, the offline JSON files — live in this crate's
//! test binary (`tests/fuzz.rs`, one module per target). This library is what they share:
//! the number of cases ([`config`]) and the mutations of bytes and of lines of text.
//!
//! ```text
//! cargo test -p sarex-fuzz                               # the CI run: a few seconds per target
//! SAREX_FUZZ_CASES=20000 cargo test -p sarex-fuzz        # a long campaign, every target
//! SAREX_FUZZ_CASES=20000 cargo test -p sarex-fuzz mcap   # one target
//! ```
//!
//! Failures are not persisted (no `proptest-regressions` files are written): an input a
//! target ever found becomes a plain `#[test]` with the literal input, next to the code it
//! guards, so the regression runs in every test build whether or not the fuzz targets do.

use proptest::prelude::*;
use proptest::test_runner::Config;

/// The environment variable that sets every target's number of cases (a long campaign).
pub const CASES_VAR: &str = "SAREX_FUZZ_CASES";

/// The number of cases a target runs: [`CASES_VAR`] when it is set, else `default` (the
/// target's CI budget, a few seconds in a debug test build).
///
/// # Panics
/// If [`CASES_VAR`] is set to something that is not a positive integer (a campaign asked
/// for must not silently run the default).
pub fn cases(default: u32) -> u32 {
    match std::env::var(CASES_VAR) {
        Ok(text) => match text.trim().parse::<u32>() {
            Ok(n) if n > 0 => n,
            _ => panic!("{CASES_VAR}={text}: expected a positive number of cases"),
        },
        Err(_) => default,
    }
}

/// The proptest configuration of a target whose CI budget is `default` cases
/// ([`cases`]): failures are not persisted to files (see the crate docs), and shrinking is
/// bounded so a failure in a long campaign is reported in seconds.
pub fn config(default: u32) -> Config {
    Config {
        cases: cases(default),
        failure_persistence: None,
        max_shrink_iters: 512,
        ..Config::default()
    }
}

/// A position in an input of any length, as a fraction of it: `At(0)` is the start,
/// `At(u64::MAX)` the last element ([`At::of`]). An edit made of these applies to any input,
/// and shrinks towards the start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct At(pub u64);

impl At {
    /// The position in `0..len` (0 when `len` is 0).
    pub fn of(self, len: usize) -> usize {
        ((len as u128 * u128::from(self.0)) >> 64) as usize
    }
}

impl Arbitrary for At {
    type Parameters = ();
    type Strategy = proptest::strategy::Map<proptest::num::u64::Any, fn(u64) -> At>;

    fn arbitrary_with((): ()) -> Self::Strategy {
        any::<u64>().prop_map(At)
    }
}

/// One edit of a byte string (positions as [`At`]).
#[derive(Debug, Clone)]
pub enum ByteEdit {
    /// Flips one bit.
    FlipBit {
        /// Where.
        at: At,
        /// Which bit (0..8).
        bit: u8,
    },
    /// Sets one byte.
    SetByte {
        /// Where.
        at: At,
        /// The new value.
        value: u8,
    },
    /// Cuts the input at a position.
    Truncate {
        /// Where.
        at: At,
    },
    /// Overwrites bytes from a position (as far as the input goes).
    Overwrite {
        /// Where.
        at: At,
        /// The bytes written.
        bytes: Vec<u8>,
    },
    /// Copies a range of the input to another position (inserted there).
    Duplicate {
        /// Start of the range.
        from: At,
        /// Its length (cut at the end of the input).
        len: usize,
        /// Where the copy goes.
        to: At,
    },
    /// Removes a range.
    Delete {
        /// Start of the range.
        at: At,
        /// Its length (cut at the end of the input).
        len: usize,
    },
    /// Inserts bytes at a position.
    Insert {
        /// Where.
        at: At,
        /// The bytes inserted.
        bytes: Vec<u8>,
    },
}

/// Bytes that are often special to a parser: zero, 0xff, sign and length bytes, quotes,
/// brackets, newlines and a byte that is never UTF-8.
const SPECIAL_BYTES: &[u8] = b"\x00\xff\x7f\x80\xfe\x01\"'[]{}=.\n\r\t\\#,-+e ";

fn interesting_byte() -> impl Strategy<Value = u8> {
    prop_oneof![any::<u8>(), proptest::sample::select(SPECIAL_BYTES)]
}

/// A random [`ByteEdit`]; ranges up to `max_len` bytes.
pub fn byte_edit(max_len: usize) -> impl Strategy<Value = ByteEdit> {
    let bytes = || proptest::collection::vec(interesting_byte(), 1..=max_len.max(1));
    prop_oneof![
        4 => (any::<At>(), 0u8..8).prop_map(|(at, bit)| ByteEdit::FlipBit { at, bit }),
        2 => (any::<At>(), interesting_byte()).prop_map(|(at, value)| ByteEdit::SetByte { at, value }),
        1 => any::<At>().prop_map(|at| ByteEdit::Truncate { at }),
        1 => (any::<At>(), bytes()).prop_map(|(at, bytes)| ByteEdit::Overwrite { at, bytes }),
        1 => (any::<At>(), 1..=max_len.max(1), any::<At>())
            .prop_map(|(from, len, to)| ByteEdit::Duplicate { from, len, to }),
        1 => (any::<At>(), 1..=max_len.max(1)).prop_map(|(at, len)| ByteEdit::Delete { at, len }),
        1 => (any::<At>(), bytes()).prop_map(|(at, bytes)| ByteEdit::Insert { at, bytes }),
    ]
}

fn position(at: &At, len: usize) -> usize {
    at.of(len)
}

/// Applies `edits` to `bytes`, in order.
pub fn apply_bytes(bytes: &mut Vec<u8>, edits: &[ByteEdit]) {
    for edit in edits {
        let len = bytes.len();
        match edit {
            ByteEdit::FlipBit { at, bit } if len > 0 => bytes[position(at, len)] ^= 1 << (bit % 8),
            ByteEdit::SetByte { at, value } if len > 0 => bytes[position(at, len)] = *value,
            ByteEdit::FlipBit { .. } | ByteEdit::SetByte { .. } => {}
            ByteEdit::Truncate { at } => bytes.truncate(position(at, len)),
            ByteEdit::Overwrite { at, bytes: new } => {
                let start = position(at, len);
                let end = (start + new.len()).min(len);
                bytes[start..end].copy_from_slice(&new[..end - start]);
            }
            ByteEdit::Duplicate { from, len: n, to } => {
                let start = position(from, len);
                let copy = bytes[start..(start + n).min(len)].to_vec();
                let to = position(to, len + 1).min(len);
                bytes.splice(to..to, copy);
            }
            ByteEdit::Delete { at, len: n } => {
                let start = position(at, len);
                bytes.drain(start..(start + n).min(len));
            }
            ByteEdit::Insert { at, bytes: new } => {
                let at = position(at, len + 1).min(len);
                bytes.splice(at..at, new.iter().copied());
            }
        }
    }
}

/// Numbers and words that are at or past some limit, as TOML or JSON value text: the
/// smallest subnormal, the largest finite floats, signed zero, values past `f64` and `i64`,
/// NaN and infinities (TOML writes them `nan`, `inf`; JSON has no such words), strings that
/// look like numbers, empty and long strings, empty arrays and tables.
pub const EXTREME_VALUES: &[&str] = &[
    "5e-324",
    "-5e-324",
    "2.2250738585072014e-308",
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "1e309",
    "-0",
    "-0.0",
    "0",
    "0.0",
    "1",
    "-1",
    "2",
    "3",
    "4",
    "16",
    "64",
    "65536",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "-9223372036854775808",
    "9223372036854775808",
    "18446744073709551616",
    "1e19",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "\"NaN\"",
    "\"nan\"",
    "\"inf\"",
    "\"1e308\"",
    "\"\"",
    "\"x\"",
    "true",
    "false",
    "null",
    "[]",
    "[0]",
    "[1e308, 5e-324]",
    "[-1]",
    "{}",
    "0.5",
    "0.999999999999",
    "1.0000000000001",
    "65.535",
    "65.536",
    "0.01",
    "0.0099999",
    "180",
    "179.99999",
    "1000",
    "1000.0001",
];

/// A value text for a TOML or JSON value: mostly [`EXTREME_VALUES`], else a random integer,
/// a random float, a long or arbitrary string.
pub fn value_text() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => proptest::sample::select(EXTREME_VALUES).prop_map(str::to_owned),
        2 => any::<i64>().prop_map(|i| i.to_string()),
        2 => any::<f64>().prop_map(|f| format!("{f:?}")),
        1 => (1usize..20_000).prop_map(|n| format!("\"{}\"", "a".repeat(n))),
        1 => "\\PC{0,12}".prop_map(|s| format!("{s:?}")),
    ]
}

/// One edit of a text by lines (a line is what [`str::split_inclusive`] on `'\n'` gives; positions as [`At`]).
#[derive(Debug, Clone)]
pub enum LineEdit {
    /// Removes a line.
    Delete(At),
    /// Copies a line before another one.
    Duplicate {
        /// The line copied.
        from: At,
        /// The line it goes before.
        to: At,
    },
    /// Replaces what follows the first `=` (TOML) or `:` (JSON) of a line with a value; a
    /// line with neither is left alone.
    ReplaceValue {
        /// The line.
        line: At,
        /// The new value's text.
        value: String,
    },
    /// Inserts a line.
    Insert {
        /// The line it goes before.
        at: At,
        /// The line (a newline is added).
        text: String,
    },
}

/// A random [`LineEdit`]; inserted lines are `key = value` with keys from `keys` (or any),
/// or a line from `lines`.
pub fn line_edit(
    keys: &'static [&'static str],
    lines: &'static [&'static str],
) -> impl Strategy<Value = LineEdit> {
    let key = prop_oneof![
        4 => proptest::sample::select(keys).prop_map(str::to_owned),
        1 => "[a-z_]{1,12}",
    ];
    let inserted = prop_oneof![
        (key, value_text()).prop_map(|(k, v)| format!("{k} = {v}")),
        proptest::sample::select(lines).prop_map(str::to_owned),
    ];
    prop_oneof![
        2 => any::<At>().prop_map(LineEdit::Delete),
        2 => (any::<At>(), any::<At>()).prop_map(|(from, to)| LineEdit::Duplicate { from, to }),
        6 => (any::<At>(), value_text()).prop_map(|(line, value)| LineEdit::ReplaceValue { line, value }),
        2 => (any::<At>(), inserted).prop_map(|(at, text)| LineEdit::Insert { at, text }),
    ]
}

/// Applies `edits` to `text`, in order.
pub fn apply_lines(text: &str, edits: &[LineEdit]) -> String {
    let mut lines: Vec<String> = text.split_inclusive('\n').map(str::to_owned).collect();
    for edit in edits {
        let n = lines.len();
        match edit {
            LineEdit::Delete(at) if n > 0 => {
                lines.remove(at.of(n));
            }
            LineEdit::Duplicate { from, to } if n > 0 => {
                let line = lines[from.of(n)].clone();
                lines.insert(to.of(n), line);
            }
            LineEdit::ReplaceValue { line, value } if n > 0 => {
                let line = &mut lines[line.of(n)];
                if let Some(at) = line.find(['=', ':']) {
                    let comma = line.trim_end().ends_with(',');
                    let end = if comma { ",\n" } else { "\n" };
                    *line = format!("{} {value}{end}", &line[..=at]);
                }
            }
            LineEdit::Insert { at, text } => lines.insert(position(at, n + 1).min(n), format!("{text}\n")),
            LineEdit::Delete(_) | LineEdit::Duplicate { .. } | LineEdit::ReplaceValue { .. } => {}
        }
    }
    lines.concat()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn index(fraction: f64) -> At {
        At((fraction * u64::MAX as f64) as u64)
    }

    #[test]
    fn byte_edits_change_what_they_say() {
        let mut bytes = b"abcdef".to_vec();
        apply_bytes(
            &mut bytes,
            &[ByteEdit::FlipBit {
                at: index(0.0),
                bit: 0,
            }],
        );
        assert_eq!(bytes, b"`bcdef");
        apply_bytes(&mut bytes, &[ByteEdit::Truncate { at: index(0.5) }]);
        assert_eq!(bytes, b"`bc");
        apply_bytes(
            &mut bytes,
            &[ByteEdit::Duplicate {
                from: index(0.0),
                len: 2,
                to: index(0.99),
            }],
        );
        assert_eq!(bytes, b"`bc`b");
        apply_bytes(
            &mut bytes,
            &[ByteEdit::Delete {
                at: index(0.0),
                len: 9,
            }],
        );
        assert!(bytes.is_empty());
        // (edits of an empty input do nothing, or insert)
        apply_bytes(
            &mut bytes,
            &[
                ByteEdit::FlipBit {
                    at: index(0.3),
                    bit: 3,
                },
                ByteEdit::Insert {
                    at: index(0.3),
                    bytes: b"z".to_vec(),
                },
            ],
        );
        assert_eq!(bytes, b"z");
    }

    #[test]
    fn line_edits_replace_values_and_keep_the_rest() {
        let text = "a = 1\nb = 2\n";
        let edited = apply_lines(
            text,
            &[LineEdit::ReplaceValue {
                line: index(0.9),
                value: "5e-324".into(),
            }],
        );
        assert_eq!(edited, "a = 1\nb = 5e-324\n");
        let edited = apply_lines(text, &[LineEdit::Delete(index(0.0))]);
        assert_eq!(edited, "b = 2\n");
    }

    #[test]
    fn the_case_count_is_the_default_unless_set() {
        // (the variable is not set in the test environment of CI; a campaign sets it)
        match std::env::var(CASES_VAR) {
            Ok(n) => assert_eq!(cases(7).to_string(), n.trim()),
            Err(_) => assert_eq!(cases(7), 7),
        }
        assert!(config(7).failure_persistence.is_none());
    }
}
