//! The checksummed envelope: FNV-1a-64 test vectors, bit-exact round trips of arbitrary
//! payloads, whitespace edits are harmless, every single-digit edit of the payload is a
//! checksum mismatch, every truncation is reported as such, and the tag errors.

use std::path::Path;

use alphanet::envelope::{fnv1a64, payload_checksum};
use alphanet::{AlphaNetError, from_checked_json, read_format_version, to_checked_json};
use proptest::prelude::*;
use serde::{Deserialize, Serialize};

#[test]
fn fnv1a64_matches_the_reference_vectors() {
    // From the FNV reference (Fowler, Noll, Vo; draft-eastlake-fnv test suite).
    assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
    assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
    assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    assert_eq!(payload_checksum("foobar"), "fnv1a64:85944171f73967e8");
}

#[test]
fn whitespace_inside_strings_counts_outside_does_not() {
    assert_eq!(
        payload_checksum("{ \"a\" :\t[1 ,\r\n2] }"),
        payload_checksum(r#"{"a":[1,2]}"#)
    );
    assert_ne!(
        payload_checksum(r#"{"a":"x y"}"#),
        payload_checksum(r#"{"a":"xy"}"#)
    );
    // An escaped quote does not end the string: the space after it still counts.
    assert_ne!(
        payload_checksum(r#"["a\" b"]"#),
        payload_checksum(r#"["a\"b"]"#)
    );
    assert_eq!(
        payload_checksum(r#"["a\\" , "b"]"#),
        payload_checksum(r#"["a\\","b"]"#)
    );
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Payload {
    values: Vec<f64>,
    name: String,
    count: u64,
    nested: Vec<Vec<i64>>,
}

fn finite() -> impl Strategy<Value = f64> {
    any::<u64>()
        .prop_map(f64::from_bits)
        .prop_filter("finite", |x| x.is_finite())
}

fn payload() -> impl Strategy<Value = Payload> {
    (
        prop::collection::vec(prop_oneof![finite(), -1e3f64..1e3], 0..12),
        "[ a-z0-9\"\\\\\t\n/é\u{1F600}\u{7f}]{0,12}",
        any::<u64>(),
        prop::collection::vec(prop::collection::vec(any::<i64>(), 0..3), 0..3),
    )
        .prop_map(|(values, name, count, nested)| Payload {
            values,
            name,
            count,
            nested,
        })
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

const FORMAT: &str = "test.payload";

fn load(text: &str) -> alphanet::Result<(u32, Payload)> {
    from_checked_json(text, FORMAT, &[4, 5], Path::new("p.json"))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn round_trip_is_bit_exact(p in payload(), version in 4u32..=5) {
        let text = to_checked_json(FORMAT, version, &p).unwrap();
        let (v, back) = load(&text).unwrap();
        prop_assert_eq!(v, version);
        prop_assert_eq!(bits(&back.values), bits(&p.values));
        prop_assert_eq!(back, p);
    }

    /// Pretty-printing (which also re-sorts the envelope's keys) leaves the file valid.
    #[test]
    fn reformatting_is_harmless(p in payload()) {
        let text = to_checked_json(FORMAT, 4, &p).unwrap();
        let value: serde_json::Value = serde_json::from_str(&text).unwrap();
        let pretty = serde_json::to_string_pretty(&value).unwrap();
        prop_assert_eq!(load(&pretty).unwrap().1, p);
    }

    /// Replacing any one digit of the payload by another non-zero digit (so the text stays
    /// valid JSON) is a checksum mismatch naming the recorded and the found checksums.
    #[test]
    fn every_changed_digit_is_a_checksum_mismatch(p in payload(), pick in any::<prop::sample::Index>(), bump in 1u8..=8) {
        let text = to_checked_json(FORMAT, 4, &p).unwrap();
        let start = text.find("\"payload\":").unwrap() + "\"payload\":".len();
        let digits: Vec<usize> = text[start..]
            .bytes()
            .enumerate()
            .filter(|(_, b)| b.is_ascii_digit())
            .map(|(i, _)| start + i)
            .collect();
        prop_assume!(!digits.is_empty());
        let at = digits[pick.index(digits.len())];
        let old = text.as_bytes()[at] - b'0';
        // A non-zero digit different from the old one: (old + bump) over 1..=9.
        let new = (old + bump - 1) % 9 + 1;
        prop_assume!(new != old);
        let mut edited = text.clone().into_bytes();
        edited[at] = b'0' + new;
        let edited = String::from_utf8(edited).unwrap();
        let recorded = serde_json::from_str::<serde_json::Value>(&text).unwrap()["checksum"]
            .as_str()
            .unwrap()
            .to_owned();
        let found = payload_checksum(&edited[start..edited.len() - 1]);
        match load(&edited) {
            Err(AlphaNetError::ChecksumMismatch { expected, found: f, .. }) => {
                prop_assert_eq!(expected, recorded);
                prop_assert_eq!(f, found);
            }
            other => prop_assert!(false, "edit at {} of {}: {:?}", at, text, other),
        }
    }

    /// Every proper prefix of a file is reported as truncated.
    #[test]
    fn every_truncation_is_reported(p in payload(), cut in any::<prop::sample::Index>()) {
        let text = to_checked_json(FORMAT, 4, &p).unwrap();
        let mut at = cut.index(text.len());
        while !text.is_char_boundary(at) {
            at -= 1;
        }
        let is_truncated = matches!(load(&text[..at]), Err(AlphaNetError::Truncated { .. }));
        prop_assert!(is_truncated, "cut at {} of {}", at, text);
    }
}

#[test]
fn tag_errors_come_first_and_name_what_was_found() {
    let p = Payload {
        values: vec![1.5],
        name: "n".into(),
        count: 3,
        nested: vec![],
    };
    let text = to_checked_json(FORMAT, 6, &p).unwrap();
    let err = load(&text).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::FormatVersion { found, expected, .. } if found == "6" && *expected == [4, 5]),
        "{err}"
    );
    let err =
        from_checked_json::<Payload>(&text, "other.kind", &[6], Path::new("p.json")).unwrap_err();
    assert_eq!(
        err.to_string(),
        "p.json is not an other.kind file: its \"format\" is \"test.payload\""
    );
    assert_eq!(
        read_format_version(&text, FORMAT, &[6], Path::new("p.json")).unwrap(),
        6
    );
    // The payload is deserialised strictly.
    let wrong =
        to_checked_json(FORMAT, 4, &serde_json::json!({"values": [], "name": "n"})).unwrap();
    let err = load(&wrong).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::Malformed { detail, .. } if detail.contains("missing field `count`")),
        "{err}"
    );
    // Upper-case hex digits in the checksum are the same checksum.
    let start = text.find("fnv1a64:").unwrap() + 8;
    let upper = format!(
        "{}{}{}",
        &text[..start],
        text[start..start + 16].to_uppercase(),
        &text[start + 16..]
    );
    assert_ne!(upper, text);
    assert_eq!(
        from_checked_json::<Payload>(&upper, FORMAT, &[6], Path::new("p.json")).unwrap(),
        (6, p)
    );
}

/// A digit edit that pushes a float out of range breaks the JSON parse itself; the file
/// is still reported as a checksum mismatch, not as "not JSON".
#[test]
fn an_out_of_range_edit_is_still_a_checksum_mismatch() {
    let text = to_checked_json(
        FORMAT,
        4,
        &Payload {
            values: vec![1e+308],
            name: String::new(),
            count: 0,
            nested: vec![],
        },
    )
    .unwrap();
    assert!(text.contains("[1e+308]"), "{text}");
    let edited = text.replace("[1e+308]", "[9e+308]");
    assert!(serde_json::from_str::<serde_json::Value>(&edited).is_err());
    assert!(
        matches!(load(&edited), Err(AlphaNetError::ChecksumMismatch { .. })),
        "{:?}",
        load(&edited)
    );
    // Without an envelope it is what it is: not valid JSON.
    assert!(matches!(
        load(r#"{"format":"test.payload","format_version":4,"values":[9e+308]}"#),
        Err(AlphaNetError::Json { .. })
    ));
}
