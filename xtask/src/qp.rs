//! `cargo xtask qp --input FILE.json`: solve one dense QP exactly, differentiate it and
//! print the solution and the gradients, e.g. to inspect a QP taken from a log.
//!
//! Input `{"P": [[..]], "q": [..], "G": [[..]], "h": [..], "g": [..]}` for
//! `min 1/2 z^T P z + q^T z s.t. G z <= h`; optional `"A"`, `"b"` add equality rows
//! `A z = b`. Output on stdout
//! `{"z", "lambda", "active", "dP", "dq", "dG", "dh"}`, the gradients of `g^T z*` (plus
//! `"nu"`, `"dA"`, `"db"` when `A` is given), computed by `diffqp`'s Goldfarb-Idnani forward
//! and KKT-adjoint backward. Bad input (malformed JSON, null or string entries, numbers out
//! of range, mismatched sizes, `P` not symmetric positive definite or too ill-conditioned,
//! an infeasible QP, data whose magnitudes are beyond what f64 resolves) prints a message
//! on stderr, nothing on stdout, and exits with status 2: every `QpError` is a property of
//! the data. The solver never returns a `z` that violates a row (its final feasibility
//! check turns that into an error), so exit status 0 means the printed solution is right.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use diffqp::{DenseGrads, DenseQp, DenseSolution, DenseSolver, QpError, Settings};
use serde::{Deserialize, Serialize};

/// Arguments of `cargo xtask qp`.
#[derive(clap::Args)]
pub struct QpArgs {
    /// JSON file with the keys P, q, G, h, g (and optionally A, b).
    #[arg(long)]
    input: PathBuf,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Input {
    #[serde(rename = "P")]
    p: Vec<Vec<f64>>,
    q: Vec<f64>,
    #[serde(rename = "G", default)]
    g_mat: Vec<Vec<f64>>,
    #[serde(default)]
    h: Vec<f64>,
    g: Vec<f64>,
    #[serde(rename = "A", default)]
    a_mat: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    b: Option<Vec<f64>>,
}

#[derive(Serialize)]
struct Output {
    z: Vec<f64>,
    lambda: Vec<f64>,
    active: Vec<usize>,
    #[serde(rename = "dP")]
    dp: Vec<Vec<f64>>,
    dq: Vec<f64>,
    #[serde(rename = "dG")]
    dg: Vec<Vec<f64>>,
    dh: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    nu: Option<Vec<f64>>,
    #[serde(rename = "dA", skip_serializing_if = "Option::is_none")]
    da: Option<Vec<Vec<f64>>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    db: Option<Vec<f64>>,
}

/// A failure: message for stderr and the exit status.
struct Failure {
    code: u8,
    message: String,
}

impl Failure {
    fn input(message: String) -> Self {
        Self { code: 2, message }
    }
}

impl From<QpError> for Failure {
    fn from(e: QpError) -> Self {
        Self::input(e.to_string())
    }
}

/// Run the command: JSON on stdout, or a message on stderr and exit status 2.
pub fn run(args: &QpArgs) -> ExitCode {
    match solve_file(&args.input) {
        Ok(json) => {
            println!("{json}");
            ExitCode::SUCCESS
        }
        Err(f) => {
            eprintln!("error: {}", f.message);
            ExitCode::from(f.code)
        }
    }
}

/// Flatten a row-major nested matrix after checking it has `rows x cols` entries.
fn flatten(
    name: &str,
    m: &[Vec<f64>],
    rows: usize,
    cols: usize,
    why: &str,
) -> Result<Vec<f64>, Failure> {
    if m.len() != rows {
        return Err(Failure::input(format!(
            "{name} has {} rows, expected {rows} ({why})",
            m.len()
        )));
    }
    if let Some((i, r)) = m.iter().enumerate().find(|(_, r)| r.len() != cols) {
        return Err(Failure::input(format!(
            "{name} row {i} has {} entries, expected {cols} (the length of q)",
            r.len()
        )));
    }
    Ok(m.concat())
}

fn nest(flat: &[f64], cols: usize) -> Vec<Vec<f64>> {
    flat.chunks(cols.max(1)).map(<[f64]>::to_vec).collect()
}

fn solve_file(path: &Path) -> Result<String, Failure> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Failure::input(format!("cannot read {}: {e}", path.display())))?;
    let input: Input = serde_json::from_str(&text).map_err(|e| {
        Failure::input(format!(
            "malformed JSON in {} (entries must be finite numbers): {e}",
            path.display()
        ))
    })?;
    let n = input.q.len();
    let m = input.h.len();
    let p = flatten("P", &input.p, n, n, "the length of q")?;
    let g = flatten("G", &input.g_mat, m, n, "the length of h")?;
    if input.g.len() != n {
        return Err(Failure::input(format!(
            "g has length {}, expected {n} (the length of q)",
            input.g.len()
        )));
    }
    let (a, b) = match (&input.a_mat, &input.b) {
        (Some(a), Some(b)) => (flatten("A", a, b.len(), n, "the length of b")?, b.clone()),
        (None, None) => (Vec::new(), Vec::new()),
        _ => {
            return Err(Failure::input("A and b must be given together".to_string()));
        }
    };
    let qp = DenseQp::new(&p, &input.q, &g, &input.h)?.with_equalities(&a, &b)?;
    let mut solver = DenseSolver::new(Settings::default())?;
    let mut sol = DenseSolution::new();
    solver.solve(&qp, None, &mut sol)?;
    let mut grads = DenseGrads::new();
    solver.backward(&qp, &sol, &input.g, &mut grads)?;
    let with_eq = input.a_mat.is_some();
    let out = Output {
        z: sol.z().to_vec(),
        lambda: sol.lambda().to_vec(),
        active: sol.active().to_vec(),
        dp: nest(grads.dp(), n),
        dq: grads.dq().to_vec(),
        dg: nest(grads.dg(), n),
        dh: grads.dh().to_vec(),
        nu: with_eq.then(|| sol.nu().to_vec()),
        da: with_eq.then(|| nest(grads.da(), n)),
        db: with_eq.then(|| grads.db().to_vec()),
    };
    serde_json::to_string(&out).map_err(|e| Failure {
        code: 1,
        message: format!("cannot serialise the result: {e}"),
    })
}
