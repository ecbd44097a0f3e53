//! The Rust reference of the Python tests: batches of ECBF-QPs solved and differentiated by
//! a plain serial loop over `diffqp::EcbfQp::solve` and `EcbfQp::backward`, written as JSON
//! on stdout. `tests/test_rust_reference.py` checks that `diffcbf.ecbf_qp` and
//! `diffcbf.ecbf_qp_vjp` reproduce every number bit for bit.
//!
//! Instance `i` is `min |u - u_perf|^2 + zeta |delta|^2  s.t.  A u + b + delta >= 0`
//! (slack) or the same without `delta` (hard); an infeasible hard instance is solved as
//! the slack QP with `zeta = fallback_zeta` and flagged. The backward is that of the
//! scalar `sum(u_bar * u)` (no adjoint on `delta`).
//!
//! ```text
//! cargo run --release --manifest-path python/Cargo.toml --example rust_reference \
//!     > python/tests/fixtures/rust_reference.json
//! ```

use diffqp::{EcbfQp, Mode, QpError};
use serde_json::{Value, json};

/// Weight of the slack QP that replaces an infeasible hard QP (`diffcbf.FALLBACK_ZETA`).
const FALLBACK_ZETA: f64 = 1e3;

/// Deterministic pseudo-random numbers in `[-1, 1)` (splitmix64), so the inputs need no RNG
/// dependency and are the same on every machine.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    fn fill(&mut self, len: usize, scale: f64) -> Vec<f64> {
        (0..len).map(|_| scale * self.next()).collect()
    }
}

/// One batch: `n` instances, `d` inputs, `m` rows, slack weight `zeta` (`None`: hard).
fn case(name: &str, seed: u64, n: usize, d: usize, m: usize, zeta: Option<f64>) -> Value {
    let mut rng = SplitMix(seed);
    let u_perf = rng.fill(n * d, 2.0);
    let mut a = rng.fill(n * m * d, 3.0);
    let b = rng.fill(n * m, 1.5);
    let u_bar = rng.fill(n * d, 1.0);
    // Make every fourth multi-row instance infeasible as a hard QP: row 1 is row 0 negated
    // with the same offset b_1 = b_0 < 0, so a.u >= -b_0 > 0 and a.u <= b_0 < 0 conflict.
    let mut b = b;
    if m >= 2 {
        for i in (0..n).step_by(4) {
            for k in 0..d {
                a[i * m * d + d + k] = -a[i * m * d + k];
            }
            b[i * m] = -b[i * m].abs() - 0.1;
            b[i * m + 1] = b[i * m];
        }
    }
    let qp = EcbfQp::new(d, m).expect("d and m are within the solver's limits");
    let delta_bar = vec![0.0; m];
    let mut out_u = Vec::new();
    let mut out_lam = Vec::new();
    let mut out_delta = Vec::new();
    let mut out_active = Vec::new();
    let mut out_infeasible = Vec::new();
    let mut out_du = Vec::new();
    let mut out_da = Vec::new();
    let mut out_db = Vec::new();
    for i in 0..n {
        let up = &u_perf[i * d..(i + 1) * d];
        let ai = &a[i * m * d..(i + 1) * m * d];
        let bi = &b[i * m..(i + 1) * m];
        let (sol, infeasible) = match zeta {
            Some(z) => (qp.solve(up, ai, bi, Mode::Slack(z), None), false),
            None => match qp.solve(up, ai, bi, Mode::Hard, None) {
                Err(QpError::Infeasible(_)) => {
                    (qp.solve(up, ai, bi, Mode::Slack(FALLBACK_ZETA), None), true)
                }
                other => (other, false),
            },
        };
        let sol = sol.expect("the generated instances are solvable");
        let (mut du, mut da, mut db) = (vec![0.0; d], vec![0.0; m * d], vec![0.0; m]);
        qp.backward(
            &sol,
            ai,
            &u_bar[i * d..(i + 1) * d],
            &delta_bar,
            &mut du,
            &mut da,
            &mut db,
        )
        .expect("the backward of a solved instance succeeds");
        out_u.extend_from_slice(sol.u());
        out_lam.extend_from_slice(sol.lambda());
        out_delta.extend(sol.delta());
        out_active.extend((0..m).map(|j| sol.active().contains(j)));
        out_infeasible.push(infeasible);
        out_du.extend(du);
        out_da.extend(da);
        out_db.extend(db);
    }
    json!({
        "name": name,
        "shape": {"B": n, "d": d, "m": m},
        "zeta": zeta,
        "fallback_zeta": FALLBACK_ZETA,
        "inputs": {"u_perf": u_perf, "A": a, "b": b, "u_bar": u_bar},
        "outputs": {
            "u": out_u, "lam": out_lam, "delta": out_delta, "active": out_active,
            "infeasible": out_infeasible, "du_perf": out_du, "dA": out_da, "db": out_db,
        },
    })
}

fn main() {
    let cases = vec![
        case("slack_m1_d2", 1, 64, 2, 1, Some(1e3)),
        case("slack_m1_d3_small_zeta", 2, 64, 3, 1, Some(0.5)),
        case("slack_m3_d2", 3, 64, 2, 3, Some(1e3)),
        case("hard_m1_d2", 4, 64, 2, 1, None),
        case("hard_m2_d2_infeasible_every_fourth", 5, 64, 2, 2, None),
        case("hard_m4_d3", 6, 64, 3, 4, None),
    ];
    println!(
        "{}",
        serde_json::to_string(&json!({ "cases": cases })).expect("JSON of numbers and bools")
    );
}
