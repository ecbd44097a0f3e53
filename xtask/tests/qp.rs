//! End-to-end tests of `cargo xtask qp`: the built binary on temporary JSON files.

use std::path::PathBuf;
use std::process::{Command, Output};

fn run_on(name: &str, json: &str) -> Output {
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("xtask-qp-{name}.json"));
    std::fs::write(&path, json).expect("temporary directory is writable");
    run_path(&path)
}

fn run_path(path: &std::path::Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
        .arg("qp")
        .arg("--input")
        .arg(path)
        .output()
        .expect("the xtask binary runs")
}

fn field<'a>(v: &'a serde_json::Value, key: &str) -> Vec<&'a serde_json::Value> {
    v[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} is an array"))
        .iter()
        .collect()
}

fn floats(v: &serde_json::Value, key: &str) -> Vec<f64> {
    field(v, key)
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

fn matrix(v: &serde_json::Value, key: &str) -> Vec<Vec<f64>> {
    field(v, key)
        .iter()
        .map(|r| {
            r.as_array()
                .expect("a row")
                .iter()
                .map(|x| x.as_f64().expect("a number"))
                .collect()
        })
        .collect()
}

fn assert_close(got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-12, "{got:?} vs {want:?}");
    }
}

#[test]
fn solves_and_differentiates_a_small_qp() {
    // min 1/2 |z|^2 - z_0 - z_1 s.t. z_0 + z_1 <= 1 and z_0 <= 5 (inactive), l = z_0:
    // z = (0.5, 0.5), lambda = (0.5, 0), z_0 = (h_0 + q_1 - q_0) / 2 on this piece, so
    // dq = (-0.5, 0.5), dh = (0.5, 0), dG = d_lam z^T + lambda d_z^T = [[-0.5, 0], [0, 0]],
    // dP = 1/2 (d_z z^T + z d_z^T) = [[-0.25, 0], [0, 0.25]].
    let out = run_on(
        "good",
        r#"{"P": [[1, 0], [0, 1]], "q": [-1, -1], "G": [[1, 1], [1, 0]], "h": [1, 5], "g": [1, 0]}"#,
    );
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.stderr.is_empty());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
    let keys: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
    assert_eq!(keys.len(), 7, "{keys:?}");
    assert_close(&floats(&v, "z"), &[0.5, 0.5]);
    assert_close(&floats(&v, "lambda"), &[0.5, 0.0]);
    assert_eq!(v["active"], serde_json::json!([0]));
    assert_close(&floats(&v, "dq"), &[-0.5, 0.5]);
    assert_close(&floats(&v, "dh"), &[0.5, 0.0]);
    let dg = matrix(&v, "dG");
    assert_close(&dg[0], &[-0.5, 0.0]);
    assert_close(&dg[1], &[0.0, 0.0]);
    let dp = matrix(&v, "dP");
    assert_close(&dp[0], &[-0.25, 0.0]);
    assert_close(&dp[1], &[0.0, 0.25]);
}

#[test]
fn equality_rows_add_nu_and_their_gradients() {
    // min 1/2 |z|^2 s.t. z_0 + z_1 = 2: z = (1, 1), nu = -1; l = z_0 = b / 2 -> db = 0.5.
    let out = run_on(
        "equality",
        r#"{"P": [[1, 0], [0, 1]], "q": [0, 0], "G": [], "h": [], "g": [1, 0], "A": [[1, 1]], "b": [2]}"#,
    );
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_close(&floats(&v, "z"), &[1.0, 1.0]);
    assert_close(&floats(&v, "nu"), &[-1.0]);
    assert_close(&floats(&v, "db"), &[0.5]);
    assert!(floats(&v, "lambda").is_empty() && matrix(&v, "dG").is_empty());
}

/// Exit status 2, nothing on stdout, a message on stderr containing `needle`.
fn assert_rejected(name: &str, json: &str, needle: &str) {
    let out = run_on(name, json);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name}: stderr {stderr}");
    assert!(
        out.stdout.is_empty(),
        "{name}: stdout {}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(
        stderr.contains(needle),
        "{name}: stderr {stderr:?} lacks {needle:?}"
    );
}

#[test]
fn rejects_bad_input_with_status_2() {
    let ok_tail = r#""G": [[1, 0]], "h": [1], "g": [1, 0]}"#;
    assert_rejected(
        "truncated",
        r#"{"P": [[1, 0], [0, 1]], "q": [0,"#,
        "malformed JSON",
    );
    assert_rejected("not-json", "P = [[1]]", "malformed JSON");
    assert_rejected(
        "null",
        &format!(r#"{{"P": [[1, 0], [0, 1]], "q": [null, 0], {ok_tail}"#),
        "malformed JSON",
    );
    assert_rejected(
        "string",
        &format!(r#"{{"P": [[1, 0], [0, 1]], "q": ["NaN", 0], {ok_tail}"#),
        "malformed JSON",
    );
    assert_rejected(
        "overflow",
        &format!(r#"{{"P": [[1, 0], [0, 1e400]], "q": [0, 0], {ok_tail}"#),
        "malformed JSON",
    );
    assert_rejected(
        "unknown-key",
        &format!(r#"{{"P": [[1, 0], [0, 1]], "Q": [0, 0], "q": [0, 0], {ok_tail}"#),
        "malformed JSON",
    );
    assert_rejected(
        "missing-g",
        r#"{"P": [[1, 0], [0, 1]], "q": [0, 0], "G": [[1, 0]], "h": [1]}"#,
        "malformed JSON",
    );
    assert_rejected(
        "p-size",
        &format!(r#"{{"P": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "q": [0, 0], {ok_tail}"#),
        "P has 3 rows, expected 2",
    );
    assert_rejected(
        "g-row",
        r#"{"P": [[1, 0], [0, 1]], "q": [0, 0], "G": [[1, 0, 1]], "h": [1], "g": [1, 0]}"#,
        "G row 0 has 3 entries, expected 2",
    );
    assert_rejected(
        "h-size",
        r#"{"P": [[1, 0], [0, 1]], "q": [0, 0], "G": [[1, 0]], "h": [1, 2], "g": [1, 0]}"#,
        "G has 1 rows, expected 2",
    );
    assert_rejected(
        "gradient-size",
        r#"{"P": [[1, 0], [0, 1]], "q": [0, 0], "G": [[1, 0]], "h": [1], "g": [1]}"#,
        "g has length 1, expected 2",
    );
    assert_rejected(
        "not-pd",
        &format!(r#"{{"P": [[1, 2], [2, 1]], "q": [0, 0], {ok_tail}"#),
        "not positive definite",
    );
    assert_rejected(
        "not-symmetric",
        &format!(r#"{{"P": [[1, 0.5], [0, 1]], "q": [0, 0], {ok_tail}"#),
        "not symmetric",
    );
    assert_rejected(
        "infeasible",
        r#"{"P": [[1, 0], [0, 1]], "q": [0, 0], "G": [[1, 0], [-1, 0]], "h": [-1, -1], "g": [1, 0]}"#,
        "infeasible",
    );
}

#[test]
fn missing_file_is_status_2() {
    let out = run_path(&PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("does-not-exist.json"));
    assert_eq!(out.status.code(), Some(2));
    assert!(out.stdout.is_empty());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read"));
}
