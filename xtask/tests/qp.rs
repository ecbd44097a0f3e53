//! End-to-end tests of `cargo xtask qp`: the built binary on temporary JSON files. Known
//! outcomes are asserted exactly: the exit status (0, or exactly 2 for bad input), an
//! empty stdout on failure, and the printed values (bit for bit where the answer is
//! computed exactly, else to a few ulps of the exact value stated in the comment).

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

/// `got` equals `want` to 4 ulps of the largest entry of `want` (exactly if `want` is all
/// zero).
fn assert_close(got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    let scale = want.iter().fold(0.0_f64, |s, v| s.max(v.abs()));
    for (g, w) in got.iter().zip(want) {
        assert!(
            (g - w).abs() <= 4.0 * f64::EPSILON * scale,
            "{got:?} vs {want:?}"
        );
    }
}

/// Run on `json`, expect exit status 0 and an empty stderr, return the parsed stdout.
fn solved(name: &str, json: &str) -> serde_json::Value {
    let out = run_on(name, json);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{name}: stderr {stderr}");
    assert!(out.stderr.is_empty(), "{name}: stderr {stderr}");
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

#[test]
fn solves_and_differentiates_a_small_qp() {
    // min 1/2 |z|^2 - z_0 - z_1 s.t. z_0 + z_1 <= 1 and z_0 <= 5 (inactive), l = z_0:
    // z = (0.5, 0.5), lambda = (0.5, 0), z_0 = (h_0 + q_1 - q_0) / 2 on this piece, so
    // dq = (-0.5, 0.5), dh = (0.5, 0), dG = d_lam z^T + lambda d_z^T = [[-0.5, 0], [0, 0]],
    // dP = 1/2 (d_z z^T + z d_z^T) = [[-0.25, 0], [0, 0.25]].
    let v = solved(
        "good",
        r#"{"P": [[1, 0], [0, 1]], "q": [-1, -1], "G": [[1, 1], [1, 0]], "h": [1, 5], "g": [1, 0]}"#,
    );
    let keys: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
    assert_eq!(keys.len(), 7, "{keys:?}");
    assert_close(&floats(&v, "z"), &[0.5, 0.5]);
    assert_close(&floats(&v, "lambda"), &[0.5, 0.0]);
    assert_eq!(v["active"], serde_json::json!([0]));
    assert_close(&floats(&v, "dq"), &[-0.5, 0.5]);
    assert_close(&floats(&v, "dh"), &[0.5, 0.0]);
    let dg = matrix(&v, "dG");
    assert_close(&dg.concat(), &[-0.5, 0.0, 0.0, 0.0]);
    let dp = matrix(&v, "dP");
    assert_close(&dp.concat(), &[-0.25, 0.0, 0.0, 0.25]);
}

#[test]
fn equality_rows_add_nu_and_their_gradients() {
    // min 1/2 |z|^2 s.t. z_0 + z_1 = 2: z = (1, 1), nu = -1; l = z_0 = b / 2 -> db = 0.5.
    let v = solved(
        "equality",
        r#"{"P": [[1, 0], [0, 1]], "q": [0, 0], "G": [], "h": [], "g": [1, 0], "A": [[1, 1]], "b": [2]}"#,
    );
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

/// The dense path's audit findings, end to end (see `crates/diffqp/tests/audit.rs`).
#[test]
fn regression_multiplier_below_the_absolute_row_scale_counts_as_active() {
    // 1e5 z <= -1e5: z = -1, lambda = 1e-5 active; for l = z: dq = 0, dh = dG = 1e-5.
    // The old row scale reported active [], dq = -1, dh = 0.
    let v = solved(
        "tiny-multiplier",
        r#"{"P":[[1]],"q":[0],"G":[[1e5]],"h":[-1e5],"g":[1]}"#,
    );
    assert_eq!(floats(&v, "z"), [-1.0]);
    assert_eq!(floats(&v, "lambda"), [1e-5]);
    assert_eq!(v["active"], serde_json::json!([0]));
    assert_eq!(floats(&v, "dq"), [0.0]);
    assert_eq!(floats(&v, "dh"), [1e-5]);
    assert_eq!(matrix(&v, "dG"), [[1e-5]]);
    assert_eq!(matrix(&v, "dP"), [[0.0]]);
}

#[test]
fn regression_rows_near_1e200_never_exit_0_with_a_violating_z() {
    // 1e200 z_0 <= 0 with the unconstrained minimiser (1, 0): z = 0, lambda = 1e-200.
    let v = solved(
        "huge-row",
        r#"{"P":[[1,0],[0,1]],"q":[-1,0],"G":[[1e200,0]],"h":[0],"g":[1,0]}"#,
    );
    assert_eq!(floats(&v, "z"), [0.0, 0.0]);
    assert_eq!(floats(&v, "lambda"), [1e-200]);
    assert_eq!(v["active"], serde_json::json!([0]));
    assert_eq!(floats(&v, "dh"), [1e-200]);
}

#[test]
fn regression_rows_near_1e_minus_200_are_feasible() {
    // z_0 + z_1 <= 1 written with 1e-200: z = (0.5, 0.5), lambda = 0.5e200, dh = 0.5e200.
    let v = solved(
        "tiny-row",
        r#"{"P":[[1,0],[0,1]],"q":[-1,-1],"G":[[1e-200,1e-200]],"h":[1e-200],"g":[1,0]}"#,
    );
    assert_close(&floats(&v, "z"), &[0.5, 0.5]);
    assert_close(&floats(&v, "lambda"), &[0.5e200]);
    assert_close(&floats(&v, "dh"), &[0.5e200]);
    assert_eq!(v["active"], serde_json::json!([0]));
}

#[test]
fn regression_entries_of_1e308_give_the_answer_or_exit_2() {
    // 1e308 z <= 1e308, min 1/2 z^2 - 2 z: z = 1, lambda = 1e-308 (was z = 2, exit 0).
    let v = solved(
        "1e308-row",
        r#"{"P":[[1]],"q":[-2],"G":[[1e308]],"h":[1e308],"g":[1]}"#,
    );
    assert_eq!(
        (floats(&v, "z"), floats(&v, "lambda")),
        (vec![1.0], vec![1e-308])
    );
    // q = 1e308: z = -1e308 and dP = 1e308 (was an overflow, exit 1).
    let v = solved(
        "1e308-q",
        r#"{"P":[[1]],"q":[1e308],"G":[[1]],"h":[0],"g":[1]}"#,
    );
    assert_eq!(floats(&v, "z"), [-1e308]);
    assert_eq!(
        (floats(&v, "dq"), matrix(&v, "dP")),
        (vec![-1.0], vec![vec![1e308]])
    );
    // z = -q / P = -1e616 does not exist in f64.
    assert_rejected(
        "1e308-range",
        r#"{"P":[[1e-308]],"q":[1e308],"G":[],"h":[],"g":[1]}"#,
        "sigma q[0] is out of the range of f64 after scaling: inf",
    );
}

#[test]
fn regression_ill_conditioned_p_is_not_called_indefinite() {
    // P = diag(1, 1e13), z_0 + z_1 <= 0.5: z = s (1, 1e-13) with s = 0.5 / (1 + 1e-13).
    let v = solved(
        "diag-1e13",
        r#"{"P":[[1,0],[0,1e13]],"q":[-1,-1],"G":[[1,1]],"h":[0.5],"g":[1,0]}"#,
    );
    let s = 0.5 / (1.0 + 1e-13);
    let z = floats(&v, "z");
    assert_close(&z[..1], &[s]);
    assert_close(&z[1..], &[s * 1e-13]);
    assert_close(&floats(&v, "lambda"), &[1.0 - s]);
    assert_rejected(
        "singular",
        r#"{"P":[[1,1],[1,1]],"q":[0,0],"G":[],"h":[],"g":[1,0]}"#,
        "P is not positive definite: Cholesky pivot 0 at row 1",
    );
    assert_rejected(
        "ill-conditioned",
        r#"{"P":[[1,1],[1,1.0000000000001]],"q":[0,0],"G":[],"h":[],"g":[1,0]}"#,
        "P is too ill-conditioned",
    );
}
