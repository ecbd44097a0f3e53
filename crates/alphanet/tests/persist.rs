//! Save/load: bit-exact round trips, atomic writes, and one typed error per way a file can
//! be wrong (truncated, not JSON, foreign JSON, wrong version, malformed, wrong length).

use std::fs;
use std::path::PathBuf;

use alphanet::{Adam, AdamConfig, AlphaNetError, Mlp, MlpConfig};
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
    let n = Mlp::from_params(3, &[40], 2, vec![0.0; 3 * 40 + 40 + 40 * 2 + 2])
        .unwrap()
        .num_params();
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
fn non_finite_params_are_not_saved() {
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

    for (text, detail) in [
        (
            r#"{"name": "a package.json", "version": "1.0.0"}"#,
            "no \"format\" field",
        ),
        ("[1, 2, 3]", "top level is an array"),
        (
            r#"{"format": "something.else", "format_version": 1}"#,
            "\"something.else\"",
        ),
        (
            r#"{"format": "alphanet.mlp"}"#,
            "no \"format_version\" field",
        ),
    ] {
        fs::write(&path, text).unwrap();
        let err = Mlp::load_json(&path).unwrap_err();
        assert!(
            matches!(&err, AlphaNetError::Foreign { expected: "alphanet.mlp", detail: msg, .. } if msg.contains(detail)),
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
        matches!(&err, AlphaNetError::Foreign { detail, .. } if detail.contains("alphanet.adam")),
        "{err}"
    );
    small_net().save_json(&path).unwrap();
    let err = Adam::load_json(&path).unwrap_err();
    assert!(
        matches!(
            &err,
            AlphaNetError::Foreign {
                expected: "alphanet.adam",
                ..
            }
        ),
        "{err}"
    );
}

fn edited(path: &std::path::Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_slice(&fs::read(path).unwrap()).unwrap();
    edit(&mut v);
    fs::write(path, serde_json::to_vec(&v).unwrap()).unwrap();
}

#[test]
fn wrong_version_is_reported_with_the_version_found() {
    let d = dir("version");
    let path = d.join("model.json");
    small_net().save_json(&path).unwrap();
    edited(&path, |v| v["format_version"] = 2.into());
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(
        matches!(&err, AlphaNetError::FormatVersion { found, expected: 1, .. } if found == "2"),
        "{err}"
    );
    assert!(err.to_string().contains("format_version 2"), "{err}");
    edited(&path, |v| v["format_version"] = "one".into());
    assert!(matches!(
        Mlp::load_json(&path),
        Err(AlphaNetError::FormatVersion { .. })
    ));
}

#[test]
fn wrong_params_length_names_the_lengths() {
    let d = dir("length");
    let path = d.join("model.json");
    let net = small_net();
    net.save_json(&path).unwrap();
    edited(&path, |v| {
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
    assert!(
        err.to_string().contains(&format!(
            "params has length {}, expected {expected}",
            expected - 1
        )),
        "{err}"
    );

    small_net().save_json(&path).unwrap();
    edited(&path, |v| v["hidden"] = serde_json::json!([5, 0]));
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(
        err.to_string().contains("hidden[1] must be at least 1"),
        "{err}"
    );
}

#[test]
fn malformed_fields_are_named() {
    let d = dir("malformed");
    let path = d.join("model.json");
    small_net().save_json(&path).unwrap();
    edited(&path, |v| v["hidden"] = "five".into());
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(matches!(err, AlphaNetError::Malformed { .. }), "{err}");
    small_net().save_json(&path).unwrap();
    edited(&path, |v| {
        v.as_object_mut().unwrap().remove("params");
    });
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(err.to_string().contains("missing field `params`"), "{err}");
    small_net().save_json(&path).unwrap();
    edited(&path, |v| v["extra"] = 1.into());
    let err = Mlp::load_json(&path).unwrap_err();
    assert!(err.to_string().contains("unknown field `extra`"), "{err}");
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
        let g = [0.1 * k as f64, -0.7, 1e-9, 3.3];
        adam.step(&mut theta, &g).unwrap();
    }
    adam.save_json(&path).unwrap();
    let back = Adam::load_json(&path).unwrap();
    assert_eq!(back.steps(), 5);
    assert_eq!(bits(back.first_moment()), bits(adam.first_moment()));
    assert_eq!(bits(back.second_moment()), bits(adam.second_moment()));
    assert_eq!(back, adam);
}

/// How a trainer embeds both in one checkpoint.
#[derive(serde::Serialize, serde::Deserialize)]
struct Checkpoint {
    model: Mlp,
    adam: Adam,
}

#[test]
fn serde_types_embed_in_a_checkpoint() {
    let net = small_net();
    let ckpt = Checkpoint {
        adam: Adam::new(net.num_params(), AdamConfig::default()).unwrap(),
        model: net,
    };
    let json = serde_json::to_string(&ckpt).unwrap();
    let back: Checkpoint = serde_json::from_str(&json).unwrap();
    assert_eq!(back.model, ckpt.model);
    assert_eq!(back.adam, ckpt.adam);

    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();
    v["model"]["format_version"] = 7.into();
    let err = serde_json::from_value::<Checkpoint>(v).err().unwrap();
    assert!(err.to_string().contains("version 7"), "{err}");
}
