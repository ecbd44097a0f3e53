//! Checksummed, versioned JSON: the envelope every file of this crate is written in, and
//! which a trainer's checkpoint reuses.
//!
//! ```text
//! {"format":"alphanet.net","format_version":2,"checksum":"fnv1a64:66379a0750268946",
//!  "payload":{"hidden":[],"input_offset":[6.0,0.0],"input_scale":[0.5,1.0],
//!  "layout":{"context_dim":0,"env_dim":1,"state_dim":1},"order":1,"params":[2.0,-1.0,0.5]}}
//! ```
//!
//! - `format` names the kind of file, `format_version` its layout (both checked first, so
//!   a foreign file or an unknown version gets its own error).
//! - `payload` is the value itself, written as compact JSON with the keys of every object
//!   in sorted order.
//! - `checksum` is `fnv1a64:` and 16 lowercase hex digits: the 64-bit FNV-1a hash
//!   (offset basis `0xcbf29ce484222325`, prime `0x100000001b3`, one byte at a time:
//!   `h = (h ^ byte) * prime mod 2^64`) of the payload's text with the whitespace outside
//!   strings removed. Re-indenting or pretty-printing the file therefore keeps it valid,
//!   while any other edit of the payload (a changed digit, even one that rounds to the same
//!   `f64`, a changed key, a reordered object) is a checksum mismatch.
//!
//! FNV-1a is not cryptographic: it detects accidents (bit rot, a torn copy, an edit by
//! hand), not tampering. Floats round-trip bit-exactly: serde_json prints the shortest
//! text that parses back to the same `f64`, and this crate enables its exact parser.
//!
//! Reading distinguishes, with the path in every message: a truncated document
//! ([`AlphaNetError::Truncated`]), non-JSON ([`AlphaNetError::Json`]), JSON of another
//! kind ([`AlphaNetError::Foreign`]), an unknown version
//! ([`AlphaNetError::FormatVersion`]), a checksum mismatch
//! ([`AlphaNetError::ChecksumMismatch`], with both checksums) and a missing, extra or
//! mistyped field ([`AlphaNetError::Malformed`]).

use std::fmt::Write as _;
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::value::RawValue;
use serde_json::{Map, Value};

use crate::error::{AlphaNetError, Result};

/// Prefix of the `checksum` field: the algorithm.
const CHECKSUM_PREFIX: &str = "fnv1a64:";
const FNV_OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

#[inline]
fn fnv_step(h: u64, byte: u8) -> u64 {
    (h ^ u64::from(byte)).wrapping_mul(FNV_PRIME)
}

/// 64-bit FNV-1a of `bytes`.
///
/// # Example
/// ```
/// assert_eq!(alphanet::envelope::fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
/// assert_eq!(alphanet::envelope::fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
/// ```
#[must_use]
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(FNV_OFFSET_BASIS, |h, &b| fnv_step(h, b))
}

/// The checksum of a payload's JSON text, as written in the `checksum` field: FNV-1a-64
/// of the text with the whitespace outside strings removed.
///
/// # Example
/// ```
/// use alphanet::envelope::payload_checksum;
/// assert_eq!(payload_checksum("[1, 2]"), payload_checksum("[1,2]"));
/// assert_ne!(payload_checksum("[1,2]"), payload_checksum("[1,3]"));
/// assert_eq!(payload_checksum(r#"{"a":"x y"}"#), "fnv1a64:eb2fb743accb011b");
/// ```
#[must_use]
pub fn payload_checksum(payload_json: &str) -> String {
    let mut h = FNV_OFFSET_BASIS;
    let mut in_string = false;
    let mut escaped = false;
    for &b in payload_json.as_bytes() {
        if in_string {
            if escaped {
                escaped = false;
            } else if b == b'\\' {
                escaped = true;
            } else if b == b'"' {
                in_string = false;
            }
        } else if matches!(b, b' ' | b'\t' | b'\n' | b'\r') {
            continue;
        } else if b == b'"' {
            in_string = true;
        }
        h = fnv_step(h, b);
    }
    format!("{CHECKSUM_PREFIX}{h:016x}")
}

/// Serialises `payload` into the envelope `{"format", "format_version", "checksum",
/// "payload"}` (module docs). Non-finite floats cannot be represented in JSON: this
/// crate's networks refuse to serialise them (an error), other types should do the same.
///
/// # Errors
/// [`AlphaNetError::Serialize`] if `payload` cannot be serialised.
///
/// # Example
/// ```
/// use alphanet::envelope::{from_checked_json, to_checked_json};
/// let text = to_checked_json("demo.points", 3, &vec![0.5, -1.25])?;
/// assert_eq!(
///     text,
///     r#"{"format":"demo.points","format_version":3,"checksum":"fnv1a64:f0da3744dd3ae7f5","payload":[0.5,-1.25]}"#
/// );
/// let (version, back): (u32, Vec<f64>) =
///     from_checked_json(&text, "demo.points", &[3], "points.json".as_ref())?;
/// assert_eq!((version, back), (3, vec![0.5, -1.25]));
/// # Ok::<(), alphanet::AlphaNetError>(())
/// ```
pub fn to_checked_json<T: Serialize + ?Sized>(
    format: &str,
    version: u32,
    payload: &T,
) -> Result<String> {
    let value = serde_json::to_value(payload).map_err(|source| AlphaNetError::Serialize {
        format: format.to_owned(),
        source,
    })?;
    let mut body = String::new();
    write_canonical(&value, &mut body);
    let mut out = String::with_capacity(body.len() + format.len() + 96);
    out.push_str("{\"format\":");
    write_canonical(&Value::String(format.to_owned()), &mut out);
    // Writing to a String cannot fail.
    let _ = write!(
        out,
        ",\"format_version\":{version},\"checksum\":\"{}\",\"payload\":",
        payload_checksum(&body)
    );
    out.push_str(&body);
    out.push('}');
    Ok(out)
}

/// Reads an envelope written by [`to_checked_json`]: checks that `text` is one complete
/// JSON object tagged `format`, with a `format_version` in `versions` and a payload that
/// matches its checksum, then deserialises the payload. `path` only names the source in
/// errors. Returns the file's version and the payload.
///
/// # Errors
/// [`AlphaNetError::Truncated`], [`AlphaNetError::Json`], [`AlphaNetError::Foreign`],
/// [`AlphaNetError::FormatVersion`], [`AlphaNetError::ChecksumMismatch`] and
/// [`AlphaNetError::Malformed`] (a missing, extra or mistyped field, in the envelope or in
/// the payload; validation errors raised by `T`'s deserialiser land here too).
pub fn from_checked_json<T: DeserializeOwned>(
    text: &str,
    format: &str,
    versions: &[u32],
    path: &Path,
) -> Result<(u32, T)> {
    let map = parse_object(text, format, path)?;
    expect_format(&map, format, path)?;
    let version = version_in(&map, format, versions, path)?;
    Ok((version, open_envelope(text, format, path)?))
}

/// The `format_version` of a file tagged `format`, checked against `versions`, without
/// looking at the rest (no checksum check): lets a reader pick the right parser for an
/// older, unchecksummed version before calling [`from_checked_json`] for current ones.
///
/// # Errors
/// [`AlphaNetError::Truncated`], [`AlphaNetError::Json`], [`AlphaNetError::Foreign`],
/// [`AlphaNetError::FormatVersion`].
///
/// # Example
/// ```
/// use alphanet::envelope::read_format_version;
/// let old = r#"{"format":"demo.points","format_version":1,"points":[]}"#;
/// assert_eq!(read_format_version(old, "demo.points", &[1, 2], "p.json".as_ref())?, 1);
/// # Ok::<(), alphanet::AlphaNetError>(())
/// ```
pub fn read_format_version(text: &str, format: &str, versions: &[u32], path: &Path) -> Result<u32> {
    let map = parse_object(text, format, path)?;
    expect_format(&map, format, path)?;
    version_in(&map, format, versions, path)
}

/// Compact JSON of `v` with the keys of every object sorted (whatever the `Map`
/// implementation's order), so a writer's text does not depend on serde_json's features.
fn write_canonical(v: &Value, out: &mut String) {
    match v {
        Value::Array(items) => {
            out.push('[');
            for (k, item) in items.iter().enumerate() {
                if k > 0 {
                    out.push(',');
                }
                write_canonical(item, out);
            }
            out.push(']');
        }
        Value::Object(map) => {
            let mut entries: Vec<_> = map.iter().collect();
            entries.sort_unstable_by(|a, b| a.0.cmp(b.0));
            out.push('{');
            for (k, (key, item)) in entries.into_iter().enumerate() {
                if k > 0 {
                    out.push(',');
                }
                write_canonical(&Value::String(key.clone()), out);
                out.push(':');
                write_canonical(item, out);
            }
            out.push('}');
        }
        // A leaf's Display is its compact JSON text (strings quoted and escaped).
        leaf => {
            let _ = write!(out, "{leaf}");
        }
    }
}

/// `text` as one JSON object. A complete document that does not parse (for example a
/// digit edited into a float out of range) but is an envelope whose payload does not match
/// its checksum is reported as that mismatch, the more precise diagnosis.
pub(crate) fn parse_object(text: &str, expected: &str, path: &Path) -> Result<Map<String, Value>> {
    let value: Value = serde_json::from_str(text).map_err(|source| {
        if source.is_eof() {
            return AlphaNetError::Truncated {
                path: path.to_path_buf(),
                line: source.line(),
                column: source.column(),
            };
        }
        serde_json::from_str::<Envelope<'_>>(text)
            .ok()
            .and_then(|env| verify(&env, path).err())
            .unwrap_or_else(|| AlphaNetError::Json {
                path: path.to_path_buf(),
                source,
            })
    })?;
    match value {
        Value::Object(map) => Ok(map),
        other => Err(foreign(
            path,
            expected,
            format!("the top level is {}, not an object", kind(&other)),
        )),
    }
}

/// The `format` tag of `map`.
pub(crate) fn format_of<'m>(
    map: &'m Map<String, Value>,
    expected: &str,
    path: &Path,
) -> Result<&'m str> {
    match map.get("format") {
        None => Err(foreign(path, expected, "it has no \"format\" field".into())),
        Some(Value::String(s)) => Ok(s),
        Some(other) => Err(foreign(
            path,
            expected,
            format!("its \"format\" is {other}"),
        )),
    }
}

/// `Err(Foreign)` unless `map` is tagged `expected`.
pub(crate) fn expect_format(map: &Map<String, Value>, expected: &str, path: &Path) -> Result<()> {
    let found = format_of(map, expected, path)?;
    if found == expected {
        Ok(())
    } else {
        Err(foreign(
            path,
            expected,
            format!("its \"format\" is {}", Value::String(found.to_owned())),
        ))
    }
}

/// The `format_version` of `map`, if it is one of `versions`.
pub(crate) fn version_in(
    map: &Map<String, Value>,
    expected: &str,
    versions: &[u32],
    path: &Path,
) -> Result<u32> {
    let v = map
        .get("format_version")
        .ok_or_else(|| foreign(path, expected, "it has no \"format_version\" field".into()))?;
    v.as_u64()
        .and_then(|n| u32::try_from(n).ok())
        .filter(|n| versions.contains(n))
        .ok_or_else(|| AlphaNetError::FormatVersion {
            path: path.to_path_buf(),
            found: v.to_string(),
            expected: versions.to_vec(),
        })
}

/// The envelope's fields; the payload is kept as raw text for the checksum.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Envelope<'a> {
    #[serde(rename = "format")]
    _format: &'a RawValue,
    #[serde(rename = "format_version")]
    _format_version: &'a RawValue,
    checksum: String,
    #[serde(borrow)]
    payload: &'a RawValue,
}

/// Verifies the checksum of the envelope in `text` (already known to be a JSON object of
/// the right kind and version) and deserialises its payload.
pub(crate) fn open_envelope<T: DeserializeOwned>(
    text: &str,
    expected: &str,
    path: &Path,
) -> Result<T> {
    let malformed = |detail: String| AlphaNetError::Malformed {
        path: path.to_path_buf(),
        expected: expected.to_owned(),
        detail,
    };
    let env: Envelope<'_> = serde_json::from_str(text).map_err(|e| malformed(e.to_string()))?;
    let well_formed = env
        .checksum
        .strip_prefix(CHECKSUM_PREFIX)
        .is_some_and(|hex| hex.len() == 16 && hex.bytes().all(|b| b.is_ascii_hexdigit()));
    if !well_formed {
        return Err(malformed(format!(
            "checksum {:?} is not of the form \"{CHECKSUM_PREFIX}\" and 16 hex digits",
            env.checksum
        )));
    }
    verify(&env, path)?;
    serde_json::from_str(env.payload.get()).map_err(|e| malformed(format!("payload: {e}")))
}

/// `Err(ChecksumMismatch)` unless the payload hashes to the recorded checksum (hex digits
/// compared without regard to case).
fn verify(env: &Envelope<'_>, path: &Path) -> Result<()> {
    let found = payload_checksum(env.payload.get());
    if found.eq_ignore_ascii_case(&env.checksum) {
        Ok(())
    } else {
        Err(AlphaNetError::ChecksumMismatch {
            path: path.to_path_buf(),
            expected: env.checksum.clone(),
            found,
        })
    }
}

pub(crate) fn foreign(path: &Path, expected: &str, detail: String) -> AlphaNetError {
    AlphaNetError::Foreign {
        path: path.to_path_buf(),
        expected: expected.to_owned(),
        detail,
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}
