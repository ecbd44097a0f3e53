//! Save/load: bit-exact round trips, atomic writes, the checksum (a changed digit is
//! caught, re-indenting is harmless), version-1 files, stale temporary files, and one
//! typed error per way a file can be wrong (truncated, not JSON, foreign JSON, wrong
//! version, checksum mismatch, malformed, invalid content).

use std::fs;
use std::path::{Path, PathBuf};

use alphanet::envelope::payload_checksum;
use alphanet::{
    Adam, AdamConfig, AlphaNet, AlphaNetError, InputLayout, Mlp, MlpConfig, cleanup_stale_temps,
    from_checked_json, to_checked_json, write_atomic,
};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

/// A fresh, empty directory for one test.
fn dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("alphanet-persist")
        .join(name);
    let _ = fs::remove_dir_all(&d);
    fs::create_dir_all(&d).unwrap();
    d
}

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn small_net() -> Mlp {
    Mlp::new(
        9,
        2,
        &MlpConfig {
            hidden: vec![5, 3],
            init_scale: 0.04,
        },
        9,
    )
    .unwrap()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&fs::read(path).unwrap()).unwrap()
}

/// An edit of a file's (or a payload's) JSON.
type Edit = fn(&mut serde_json::Value);

/// Edits the file's JSON (envelope and payload alike) without touching the checksum.
fn edited(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let mut v = json(path);
    edit(&mut v);
    fs::write(path, serde_json::to_vec(&v).unwrap()).unwrap();
}

/// Edits the payload and writes a fresh, valid checksum: the content checks behind the
/// checksum are what is tested.
fn resealed(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let v = json(path);
    let mut payload = v["payload"].clone();
    edit(&mut payload);
    let format = v["format"].as_str().unwrap();
    let version = u32::try_from(v["format_version"].as_u64().unwrap()).unwrap();
    fs::write(path, to_checked_json(format, version, &payload).unwrap()).unwrap();
}

#[test]
fn round_trip_is_bit_exact_for_the_default_net() {
    let d = dir("default");
    let net = Mlp::new(9, 2, &MlpConfig::default(), 2024).unwrap();
    let path = d.join("model.json");
    net.save_json(&path).unwrap();
    let back = Mlp::load_json(&path).unwrap();
    assert_eq!(back.layer_sizes(), net.layer_sizes());
    assert_eq!(bits(back.params()), bits(net.params()));
}

#[test]
fn round_trip_is_bit_exact_for_arbitrary_finite_doubles() {
    // Random bit patterns cover subnormals, huge and tiny magnitudes and both signs: the
    // cases where a best-effort float parser is off by an ulp.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(77);
    let n = Mlp::param_count(3, &[40], 2).unwrap();
    let mut params = Vec::with_capacity(n);
    while params.len() < n {
        let x = f64::from_bits(rng.random::<u64>());
        if x.is_finite() {
            params.push(x);
        }
    }
    params[0] = f64::MIN_POSITIVE / 3.0;
    params[1] = -0.0;
    params[2] = f64::MAX;
    params[3] = 0.1 + 0.2;
    let net = Mlp::from_params(3, &[40], 2, params).unwrap();
    let d = dir("arbitrary");
    let path = d.join("model.json");
    net.save_json(&path).unwrap();
    let back = Mlp::load_json(&path).unwrap();
    assert_eq!(bits(back.params()), bits(net.params()));
}

#[test]
fn files_are_checksummed_envelopes() {
    let d = dir("envelope");
    let path = d.join("model.json");
    let net = Mlp::from_params(2, &[], 1, vec![3.0, -1.0, 0.5]).unwrap();
    net.save_json(&path).unwrap();
    let payload = r#"{"hidden":[],"input_dim":2,"output_dim":1,"params":[3.0,-1.0,0.5]}"#;
    assert_eq!(
        fs::read_to_string(&path).unwrap(),
        format!(
            r#"{{"format":"alphanet.mlp","format_version":2,"checksum":"{}","payload":{payload}}}"#,
            payload_checksum(payload)
        )
    );
    // FNV-1a-64 of the payload text, computed independently (Python).
    assert_eq!(payload_checksum(payload), "fnv1a64:700010e0cdb516c7");

    let adam_path = d.join("adam.json");
    Adam::new(1, AdamConfig::default())
        .unwrap()
        .save_json(&adam_path)
        .unwrap();
    let adam_payload =
        r#"{"beta1":0.9,"beta2":0.999,"eps":1e-8,"lr":0.001,"m":[0.0],"t":0,"v":[0.0]}"#;
    assert_eq!(
        fs::read_to_string(&adam_path).unwrap(),
        format!(
            r#"{{"format":"alphanet.adam","format_version":2,"checksum":"{}","payload":{adam_payload}}}"#,
            payload_checksum(adam_payload)
        )
    );
}

#[test]
fn a_changed_digit_is_a_checksum_mismatch_with_both_checksums() {
    let d = dir("checksum");
    let path = d.join("model.json");
    let net = Mlp::from_params(2, &[], 1, vec![3.0, -1.0, 0.5]).unwrap();
    net.save_json(&path).unwrap();
    let text = fs::read_to_string(&path).unwrap();
    let good =
        payload_checksum(r#"{"hidden":[],"input_dim":2,"output_dim":1,"params":[3.0,-1.0,0.5]}"#);
    let flipped = text.replace("0.5]", "0.6]");
    fs::write(&path, &flipped).unwrap();
    let err = Mlp::load_json(&path).unwrap_err();
    let bad =
        payload_checksum(r#"{"hidden":[],"input_dim":2,"output_dim":1,"params":[3.0,-1.0,0.6]}"#);
    assert!(
        matches!(&err, AlphaNetError::ChecksumMismatch { expected, found, .. }
            if *expected == good && *found == bad),
        "{err}"
    );
    assert_eq!(
        err.to_string(),
        format!(
            "{}: checksum mismatch: the file records {good}, its payload hashes to {bad} (the \
             file was modified or corrupted after it was written)",
            path.display()
        )
    );

    // A digit change that parses to the same f64 is still an edit, and still caught.
    fs::write(&path, text.replace("0.5]", "0.50]")).unwrap();
    assert!(matches!(
        Mlp::load_json(&path),
        Err(AlphaNetError::ChecksumMismatch { .. })
    ));
    // The same for the other kinds of file.
    let adam = d.join("adam.json");
    Adam::new(2, AdamConfig::default())
        .unwrap()
        .save_json(&adam)
        .unwrap();
    let t = fs::read_to_string(&adam).unwrap().replace("0.999", "0.998");
    fs::write(&adam, t).unwrap();
    assert!(matches!(
        Adam::load_json(&adam),
        Err(AlphaNetError::ChecksumMismatch { .. })
    ));
    let net_path = d.join("net.json");
    AlphaNet::new(
        InputLayout::single_ellipse(4),
        2,
        &MlpConfig {
            hidden: vec![3],
            init_scale: 0.04,
        },
        0,
    )
    .unwrap()
    .save_json(&net_path)
    .unwrap();
    let t = fs::read_to_string(&net_path)
        .unwrap()
        .replace("\"state_dim\":4", "\"state_dim\":3");
    fs::write(&net_path, t).unwrap();
    assert!(matches!(
        AlphaNet::load_json(&net_path),
        Err(AlphaNetError::ChecksumMismatch { .. })
    ));
}

#[test]
fn reindented_files_still_load() {
    let d = dir("reindent");
    let path = d.join("net.json");
    let net = AlphaNet::new(
        InputLayout {
            env_dim: 3,
            state_dim: 2,
            context_dim: 4,
        },
        2,
        &MlpConfig {
            hidden: vec![7],
            init_scale: 0.5,
        },
        5,
    )
    .unwrap()
    .with_normalization(vec![0.25; 9], vec![-4.0; 9])
    .unwrap();
    net.save_json(&path).unwrap();
    let pretty = serde_json::to_string_pretty(&json(&path)).unwrap();
    assert!(pretty.lines().count() > 50);
    fs::write(&path, pretty.replace("  ", "\t \r\n ")).unwrap();
    assert_eq!(AlphaNet::load_json(&path).unwrap(), net);
}

#[test]
fn save_replaces_atomically_and_leaves_no_temp_file() {
    let d = dir("atomic");
    let path = d.join("model.json");
    fs::write(&path, "old content").unwrap();
    let net = small_net();
    net.save_json(&path).unwrap();
    assert_eq!(Mlp::load_json(&path).unwrap(), net);
    let names: Vec<_> = fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("model.json")]);

    let missing_dir = d.join("no-such-dir").join("model.json");
    let err = net.save_json(&missing_dir).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::Io { path, .. } if path.starts_with(&d)),
        "{err}"
    );
    assert!(!missing_dir.exists());
}

#[test]
fn non_finite_params_are_not_saved_nor_serialised() {
    let d = dir("nonfinite");
    let path = d.join("model.json");
    let mut net = small_net();
    net.params_mut()[4] = f64::NAN;
    let err = net.save_json(&path).unwrap_err();
    assert!(matches!(
        err,
        AlphaNetError::NonFinite {
            what: "params",
            index: 4,
            ..
        }
    ));
    assert!(!path.exists());
    // Embedded in a checkpoint, the network refuses to serialise rather than become null.
    let err = serde_json::to_string(&net).unwrap_err();
    assert_eq!(err.to_string(), "params[4] is not finite: NaN");
    let err = to_checked_json("trainer.checkpoint", 2, &net).unwrap_err();
    assert!(matches!(err, AlphaNetError::Serialize { .. }), "{err}");

    let mut alpha = AlphaNet::from_legacy_mlp(small_net()).unwrap();
    alpha.params_mut()[0] = f64::INFINITY;
    assert!(matches!(
        alpha.save_json(&path),
        Err(AlphaNetError::NonFinite {
            what: "params",
            index: 0,
            ..
        })
    ));
    assert_eq!(
        serde_json::to_string(&alpha).unwrap_err().to_string(),
        "params[0] is not finite: inf"
    );
    assert!(!path.exists());
}

#[test]
fn truncated_files_are_reported_as_truncated() {
    let d = dir("truncated");
    let path = d.join("model.json");
    small_net().save_json(&path).unwrap();
    let full = fs::read(&path).unwrap();
    for cut in [0, 1, full.len() / 3, full.len() / 2, full.len() - 1] {
        fs::write(&path, &full[..cut]).unwrap();
        let err = Mlp::load_json(&path).unwrap_err();
        assert!(
            matches!(&err, AlphaNetError::Truncated { path: p, .. } if *p == path),
            "cut {cut}: {err}"
        );
        assert!(err.to_string().contains("truncated"), "{err}");
        assert!(matches!(
            AlphaNet::load_json(&path),
            Err(AlphaNetError::Truncated { .. })
        ));
        assert!(matches!(
            Adam::load_json(&path),
            Err(AlphaNetError::Truncated { .. })
        ));
    }
}

#[test]
fn non_json_and_foreign_json_are_distinguished() {
    let d = dir("foreign");
    let path = d.join("model.json");

    fs::write(&path, "this is not json").unwrap();
    assert!(matches!(
        Mlp::load_json(&path),
        Err(AlphaNetError::Json { .. })
    ));
    fs::write(&path, b"{\"format\": \"\xff\xfe\"}").unwrap();
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::Foreign { detail, .. } if detail == "it is not UTF-8 text (invalid byte at offset 12)"),
        "{err}"
    );

    for (text, detail) in [
        (
            r#"{"name": "a package.json", "version": "1.0.0"}"#,
            "it has no \"format\" field",
        ),
        ("[1, 2, 3]", "the top level is an array, not an object"),
        (
            r#"{"format": "something.else", "format_version": 1}"#,
            "its \"format\" is \"something.else\"",
        ),
        (r#"{"format": 3}"#, "its \"format\" is 3"),
        (
            r#"{"format": "alphanet.mlp"}"#,
            "it has no \"format_version\" field",
        ),
    ] {
        fs::write(&path, text).unwrap();
        let err = Mlp::load_json(&path).unwrap_err();
        assert!(
            matches!(&err, AlphaNetError::Foreign { expected, detail: msg, .. } if expected == "alphanet.mlp" && msg == detail),
            "{text}: {err}"
        );
    }

    // An optimiser state is not a network, and vice versa.
    Adam::new(3, AdamConfig::default())
        .unwrap()
        .save_json(&path)
        .unwrap();
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::Foreign { detail, .. } if detail == "its \"format\" is \"alphanet.adam\""),
        "{err}"
    );
    let err = AlphaNet::load_json(&path).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::Foreign { expected, .. } if expected == "alphanet.net"),
        "{err}"
    );
    small_net().save_json(&path).unwrap();
    let err = Adam::load_json(&path).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::Foreign { expected, .. } if expected == "alphanet.adam"),
        "{err}"
    );
}

#[test]
fn unknown_versions_are_reported_with_the_version_found() {
    let d = dir("version");
    let path = d.join("model.json");
    small_net().save_json(&path).unwrap();
    edited(&path, |v| v["format_version"] = 3.into());
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::FormatVersion { found, expected, .. } if found == "3" && *expected == [1, 2]),
        "{err}"
    );
    assert_eq!(
        err.to_string(),
        format!(
            "{} has format_version 3, this build reads format_version [1, 2]",
            path.display()
        )
    );
    for bad in [
        serde_json::json!("one"),
        serde_json::json!(-1),
        serde_json::json!(2.0),
        serde_json::json!(u64::MAX),
    ] {
        edited(&path, |v| v["format_version"] = bad.clone());
        let shown = bad.to_string();
        assert!(
            matches!(Mlp::load_json(&path), Err(AlphaNetError::FormatVersion { found, .. }) if *found == shown)
        );
    }

    let net = d.join("net.json");
    AlphaNet::from_legacy_mlp(small_net())
        .unwrap()
        .save_json(&net)
        .unwrap();
    edited(&net, |v| v["format_version"] = 1.into());
    assert!(matches!(
        AlphaNet::load_json(&net),
        Err(AlphaNetError::FormatVersion { expected, .. }) if expected == [2]
    ));
}

#[test]
fn envelope_fields_are_checked() {
    let d = dir("fields");
    let path = d.join("model.json");
    let cases: [(&str, Edit); 7] = [
        ("missing field `checksum`", |v| {
            v.as_object_mut().unwrap().remove("checksum");
        }),
        ("missing field `payload`", |v| {
            v.as_object_mut().unwrap().remove("payload");
        }),
        ("unknown field `comment`", |v| v["comment"] = "hi".into()),
        ("is not of the form \"fnv1a64:\" and 16 hex digits", |v| {
            v["checksum"] = "crc32:1234".into();
        }),
        // The right prefix with hex digits of the wrong length, and 16 characters that
        // are not all hex digits: malformed, not a checksum mismatch.
        (
            "checksum \"fnv1a64:0123456789abcdef0\" is not of the form",
            |v| {
                v["checksum"] = "fnv1a64:0123456789abcdef0".into();
            },
        ),
        ("checksum \"fnv1a64:0123\" is not of the form", |v| {
            v["checksum"] = "fnv1a64:0123".into();
        }),
        (
            "checksum \"fnv1a64:0123456789abcdeg\" is not of the form",
            |v| {
                v["checksum"] = "fnv1a64:0123456789abcdeg".into();
            },
        ),
    ];
    for (detail, edit) in cases {
        small_net().save_json(&path).unwrap();
        edited(&path, edit);
        let err = Mlp::load_json(&path).unwrap_err();
        assert!(
            matches!(&err, AlphaNetError::Malformed { detail: msg, .. } if msg.contains(detail)),
            "{detail}: {err}"
        );
    }
}

#[test]
fn invalid_content_names_the_field_and_the_values() {
    let d = dir("content");
    let path = d.join("model.json");
    let net = small_net();
    net.save_json(&path).unwrap();
    resealed(&path, |v| {
        v["params"].as_array_mut().unwrap().pop();
    });
    let err = Mlp::load_json(&path).unwrap_err();
    let AlphaNetError::InvalidContent { source, .. } = &err else {
        panic!("{err}")
    };
    let expected = net.num_params();
    assert!(
        matches!(**source, AlphaNetError::LengthMismatch { what: "params", expected: e, found } if e == expected && found == expected - 1),
        "{err}"
    );
    assert_eq!(
        err.to_string(),
        format!(
            "{}: params has length {}, expected {expected}",
            path.display(),
            expected - 1
        )
    );

    small_net().save_json(&path).unwrap();
    resealed(&path, |v| v["hidden"] = serde_json::json!([5, 0]));
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(
        err.to_string()
            .ends_with("hidden[1] must be at least 1, got 0"),
        "{err}"
    );

    let net_path = d.join("net.json");
    let alpha = AlphaNet::from_legacy_mlp(small_net()).unwrap();
    for (edit, msg) in [
        (
            (|v: &mut serde_json::Value| v["input_scale"][2] = 0.0.into()) as Edit,
            "input_scale[2] must be finite and non-zero, got 0",
        ),
        (
            |v| {
                v["input_offset"].as_array_mut().unwrap().push(0.0.into());
            },
            "input_offset has length 10, expected 9",
        ),
        (
            |v| v["layout"]["context_dim"] = 1.into(),
            // 9 -> 5 -> 3 -> 2 has 76 parameters, 10 -> 5 -> 3 -> 2 has 81.
            "params has length 76, expected 81",
        ),
        (|v| v["order"] = 9.into(), "order = 9 exceeds the limit 8"),
    ] {
        alpha.save_json(&net_path).unwrap();
        resealed(&net_path, edit);
        let err = AlphaNet::load_json(&net_path).unwrap_err();
        assert!(matches!(err, AlphaNetError::InvalidContent { .. }), "{err}");
        assert!(err.to_string().ends_with(msg), "{msg}: {err}");
    }
}

#[test]
fn malformed_payload_fields_are_named() {
    let d = dir("malformed");
    let path = d.join("model.json");
    for (edit, detail) in [
        (
            (|v: &mut serde_json::Value| v["hidden"] = "five".into()) as Edit,
            "invalid type: string \"five\"",
        ),
        (
            |v| {
                v.as_object_mut().unwrap().remove("params");
            },
            "missing field `params`",
        ),
        (|v| v["extra"] = 1.into(), "unknown field `extra`"),
        (
            |v| v["params"][0] = serde_json::Value::Null,
            "invalid type: null",
        ),
    ] {
        small_net().save_json(&path).unwrap();
        resealed(&path, edit);
        let err = Mlp::load_json(&path).unwrap_err();
        assert!(
            matches!(&err, AlphaNetError::Malformed { detail: msg, .. } if msg.contains(detail)),
            "{detail}: {err}"
        );
    }
}

#[test]
fn missing_file_is_an_io_error_with_the_path() {
    let d = dir("missing");
    let path = d.join("nope.json");
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::Io { op: "read", path: p, .. } if *p == path),
        "{err}"
    );
    assert!(err.to_string().contains("nope.json"));
}

#[test]
fn adam_round_trip_is_bit_exact() {
    let d = dir("adam");
    let path = d.join("adam.json");
    let mut adam = Adam::new(
        4,
        AdamConfig {
            lr: 0.003,
            ..AdamConfig::default()
        },
    )
    .unwrap();
    let mut theta = [0.1, 0.2, 0.3, 0.4];
    for k in 0..5 {
        let g = [0.1 * f64::from(k), -0.7, 1e-9, 3.3];
        adam.step(&mut theta, &g).unwrap();
    }
    adam.save_json(&path).unwrap();
    let back = Adam::load_json(&path).unwrap();
    assert_eq!(back.steps(), 5);
    assert_eq!(bits(back.first_moment()), bits(adam.first_moment()));
    assert_eq!(bits(back.second_moment()), bits(adam.second_moment()));
    assert_eq!(back, adam);
}

/// The committed version-1 files (written by the previous version of this crate) load,
/// and the optimiser continues exactly as the uninterrupted run did then.
#[test]
fn version_1_files_still_load() {
    let mlp = Mlp::load_json(fixture("v1_alphanet_double_integrator.json")).unwrap();
    assert_eq!(mlp.layer_sizes(), &[9, 3, 2]);
    assert_eq!(mlp.params()[0], 0.36597852618009047);

    let mut adam = Adam::load_json(fixture("v1_adam.json")).unwrap();
    assert_eq!((adam.steps(), adam.config().lr), (2, 0.01));
    let mut theta = [0.4803481813521253, -0.23599781479280807, 1.9865439415790296];
    adam.step(&mut theta, &[0.3, 0.3, 0.3]).unwrap();
    assert_eq!(
        theta,
        [
            0.47076816955448425,
            -0.23815323436927802,
            1.9831808356055702
        ]
    );

    // A version-1 file is not checksummed, but still validated.
    let d = dir("v1");
    let path = d.join("model.json");
    fs::copy(fixture("v1_alphanet_double_integrator.json"), &path).unwrap();
    edited(&path, |v| {
        v["params"].as_array_mut().unwrap().pop();
    });
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(
        err.to_string()
            .ends_with("params has length 37, expected 38"),
        "{err}"
    );
    edited(&path, |v| v["surprise"] = true.into());
    assert!(matches!(
        Mlp::load_json(&path),
        Err(AlphaNetError::Malformed { .. })
    ));
}

/// How a trainer embeds the net and the optimiser in one checksummed checkpoint.
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Checkpoint {
    iteration: usize,
    net: AlphaNet,
    adam: Adam,
}

#[test]
fn serde_types_embed_in_a_checksummed_checkpoint() {
    let net = AlphaNet::from_legacy_mlp(small_net())
        .unwrap()
        .with_normalization(vec![0.5; 9], vec![2.0; 9])
        .unwrap();
    let ckpt = Checkpoint {
        iteration: 17,
        adam: Adam::new(net.num_params(), AdamConfig::default()).unwrap(),
        net,
    };
    let text = to_checked_json("trainer.checkpoint", 2, &ckpt).unwrap();
    let (version, back): (u32, Checkpoint) =
        from_checked_json(&text, "trainer.checkpoint", &[2], Path::new("ckpt.json")).unwrap();
    assert_eq!(version, 2);
    assert_eq!(back.iteration, 17);
    assert_eq!(back.net, ckpt.net);
    assert_eq!(back.adam, ckpt.adam);

    // Inside the payload, a record's validation error surfaces as a malformed file.
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["payload"]["adam"]["m"] = serde_json::json!([0.0]);
    let resealed = to_checked_json("trainer.checkpoint", 2, &v["payload"]).unwrap();
    let err =
        from_checked_json::<Checkpoint>(&resealed, "trainer.checkpoint", &[2], Path::new("c"))
            .err()
            .unwrap();
    assert!(
        matches!(&err, AlphaNetError::Malformed { detail, .. } if detail.contains("v has length 76, expected 1")),
        "{err}"
    );
}

/// A version-1 checkpoint embedded tagged records: they deserialise, other tags do not.
#[test]
fn legacy_tagged_records_deserialise() {
    let v1: serde_json::Value = serde_json::from_str(
        &fs::read_to_string(fixture("v1_alphanet_double_integrator.json")).unwrap(),
    )
    .unwrap();
    let mlp: Mlp = serde_json::from_value(v1.clone()).unwrap();
    assert_eq!(
        mlp,
        Mlp::load_json(fixture("v1_alphanet_double_integrator.json")).unwrap()
    );
    let adam_v1: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(fixture("v1_adam.json")).unwrap()).unwrap();
    let adam: Adam = serde_json::from_value(adam_v1.clone()).unwrap();
    assert_eq!(adam.steps(), 2);

    for (edit, msg) in [
        (
            (|v: &mut serde_json::Value| v["format_version"] = 7.into()) as Edit,
            "embedded record has format \"alphanet.mlp\" version 7",
        ),
        (
            |v| v["format"] = "alphanet.adam".into(),
            "embedded record has format \"alphanet.adam\" version 1",
        ),
        (
            |v| {
                v.as_object_mut().unwrap().remove("format");
            },
            "embedded record has format \"\" version 1",
        ),
    ] {
        let mut bad = v1.clone();
        edit(&mut bad);
        let err = serde_json::from_value::<Mlp>(bad).unwrap_err();
        assert!(err.to_string().starts_with(msg), "{err}");
    }
    let mut bad = adam_v1;
    bad["format"] = "alphanet.mlp".into();
    assert!(serde_json::from_value::<Adam>(bad).is_err());
}

#[test]
fn cleanup_removes_only_stale_temps_of_this_crate() {
    let d = dir("cleanup");
    let own = std::process::id();
    let stale = [
        ".model.json.alphanet-tmp.4000000000.0".to_owned(),
        ".checkpoint.json.alphanet-tmp.12.345".to_owned(),
        ".a.b.alphanet-tmp.7.8".to_owned(),
    ];
    let kept = [
        format!(".model.json.alphanet-tmp.{own}.3"),
        "model.json".to_owned(),
        ".model.json.tmp.12.3".to_owned(),
        ".alphanet-tmp.12.3".to_owned(),
        "model.json.alphanet-tmp.12.3".to_owned(),
        ".model.json.alphanet-tmp.12a.3".to_owned(),
        ".model.json.alphanet-tmp.12.".to_owned(),
        ".model.json.alphanet-tmp.99999999999.3".to_owned(),
        ".model.json.alphanet-tmp.12.3.bak".to_owned(),
    ];
    for name in stale.iter().chain(&kept) {
        fs::write(d.join(name), "x").unwrap();
    }
    fs::create_dir(d.join(".sub.alphanet-tmp.12.3")).unwrap();
    let removed = cleanup_stale_temps(&d).unwrap();
    let mut want: Vec<PathBuf> = stale.iter().map(|n| d.join(n)).collect();
    want.sort();
    assert_eq!(removed, want);
    let mut left: Vec<String> = fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    left.sort();
    let mut want_left: Vec<String> = kept.to_vec();
    want_left.push(".sub.alphanet-tmp.12.3".to_owned());
    want_left.sort();
    assert_eq!(left, want_left);
    assert!(cleanup_stale_temps(&d).unwrap().is_empty());

    let err = cleanup_stale_temps(&d.join("absent")).unwrap_err();
    assert!(matches!(err, AlphaNetError::Io { op: "list", .. }), "{err}");
}

/// The environment variable that turns [`child_writer`] into a writer to be killed.
const CHILD_DIR: &str = "ALPHANET_TEST_KILLED_WRITER_DIR";

/// Not a test on its own: when [`killed_writer_leaves_a_temp_that_cleanup_removes`]
/// spawns this binary with `CHILD_DIR` set, it rewrites a large file until killed.
#[test]
fn child_writer() {
    let Some(dir) = std::env::var_os(CHILD_DIR) else {
        return;
    };
    let bytes = vec![b' '; 8 << 20];
    loop {
        write_atomic(&Path::new(&dir).join("model.json"), &bytes).unwrap();
    }
}

/// A writer killed mid-write (SIGKILL: no destructor, no cleanup) leaves its temporary
/// file; the destination is intact; `cleanup_stale_temps` removes the leftover.
#[test]
fn killed_writer_leaves_a_temp_that_cleanup_removes() {
    let d = dir("killed");
    fs::write(d.join("model.json"), "old").unwrap();
    let temps = |d: &Path| -> Vec<PathBuf> {
        fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.to_string_lossy().contains(".alphanet-tmp."))
            .collect()
    };
    let mut left = Vec::new();
    for _attempt in 0..20 {
        let mut child = std::process::Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "child_writer", "--test-threads=1"])
            .env(CHILD_DIR, &d)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let start = std::time::Instant::now();
        while temps(&d).is_empty() && start.elapsed().as_secs() < 20 {
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        child.kill().unwrap();
        child.wait().unwrap();
        left = temps(&d);
        if !left.is_empty() {
            break;
        }
    }
    assert_eq!(left.len(), 1, "no temporary file survived the kill");
    let dest = fs::read(d.join("model.json")).unwrap();
    assert!(dest == b"old" || dest.len() == 8 << 20);
    assert_eq!(cleanup_stale_temps(&d).unwrap(), left);
    assert!(temps(&d).is_empty());
    assert!(d.join("model.json").exists());
}
