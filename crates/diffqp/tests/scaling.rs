//! Scale invariance: every row of a QP (inequalities and equalities, each independently)
//! and its objective are multiplied by factors in `1e-150..1e150`. The scaled QP has the
//! same minimiser; its multipliers are `sigma lambda_i / c_i` and the gradients of
//! `l = z_bar . z*` transform as `dq / sigma`, `dP / sigma`, `dG_i / c_i`, `dh_i / c_i`.
//! Checked on 500 random QPs built from their KKT conditions (strictly complementary by
//! construction): the relative KKT conditions of both problems, the same active set, and
//! the predicted transformation of the solution and of the gradients. The same for the
//! ECBF-QP in hard mode, whose rows are scaled by factors in `1e-300..1e300` (with and
//! without input limits; below about `1e-154` the normalisation factor's square
//! overflows).

// Index loops mirror the formulas they check.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{Qp, backward, dot, max_abs, proptest_config, row_magnitude, solve, zhat};
use diffqp::{EcbfGrads, EcbfQp, InputLimits, Mode};
use proptest::collection::vec;
use proptest::prelude::*;

/// Largest relative KKT violation of `(z, lambda, nu)`, every term relative to the
/// magnitudes it is made of (no absolute constant): stationarity per variable relative
/// to `|q_j| + sum_k |P_jk z_k| + sum_i |G_ij| lambda_i + sum_k |A_kj nu_k|`, primal
/// feasibility relative to the row's magnitude `|h_i| + sum_j |G_ij| (|z_j| + |zhat_j|)`
/// (`zhat = -P^{-1} q`), dual feasibility exactly, and
/// complementarity as `min(force_i / F, |r_i| / rho_i)` with the force
/// `lambda_i max_j |G_ij|` and `F` the largest stationarity magnitude.
fn relative_kkt(qp: &Qp, z: &[f64], lambda: &[f64], nu: &[f64]) -> f64 {
    let (n, m, k) = (qp.n, qp.m(), qp.b.len());
    let zh = zhat(qp);
    let mut worst = 0.0_f64;
    let mut big_f = 0.0_f64;
    for j in 0..n {
        let mut s = qp.q[j];
        let mut mag = qp.q[j].abs();
        for c in 0..n {
            s += qp.p[j * n + c] * z[c];
            mag += (qp.p[j * n + c] * z[c]).abs();
        }
        for i in 0..m {
            s += qp.g[i * n + j] * lambda[i];
            mag += (qp.g[i * n + j] * lambda[i]).abs();
        }
        for r in 0..k {
            s += qp.a[r * n + j] * nu[r];
            mag += (qp.a[r * n + j] * nu[r]).abs();
        }
        big_f = big_f.max(mag);
        worst = worst.max(if mag > 0.0 { s.abs() / mag } else { s.abs() });
    }
    for i in 0..m {
        let row = &qp.g[i * n..(i + 1) * n];
        let resid = dot(row, z) - qp.h[i];
        let rho = row_magnitude(qp, i, z, &zh);
        assert!(lambda[i] >= 0.0, "negative multiplier {lambda:?}");
        if resid > 0.0 {
            worst = worst.max(resid / rho);
        }
        let force = lambda[i] * max_abs(row);
        if force > 0.0 {
            worst = worst.max((force / big_f).min(resid.abs() / rho));
        }
    }
    for r in 0..k {
        let row = &qp.a[r * n..(r + 1) * n];
        let resid = dot(row, z) - qp.b[r];
        let rho = qp.b[r].abs()
            + row
                .iter()
                .zip(z.iter().zip(&zh))
                .map(|(a, (z, h))| a.abs() * (z.abs() + h.abs()))
                .sum::<f64>();
        if resid != 0.0 {
            worst = worst.max(resid.abs() / rho);
        }
    }
    worst
}

#[derive(Debug, Clone)]
struct Case {
    qp: Qp,
    z_bar: Vec<f64>,
    /// Exponents of the row factors (inequalities, then equalities) and of the objective.
    row_exp: Vec<f64>,
    obj_exp: f64,
}

type Raw = (
    (usize, usize, usize),
    (Vec<f64>, f64, Vec<f64>, Vec<f64>, Vec<f64>),
    (Vec<bool>, Vec<f64>, Vec<f64>),
    Vec<f64>,
    (Vec<f64>, f64),
);

fn case() -> impl Strategy<Value = Case> {
    (1..=6usize, 0..=8usize, 0..=1usize)
        .prop_flat_map(|(n, m, ne)| {
            let ne = ne.min(n - 1);
            (
                Just((n, m, ne)),
                (
                    vec(-1.0..1.0f64, n * n),
                    0.1..1.0f64,
                    vec(-1.0..1.0f64, n),
                    vec(-1.0..1.0f64, m * n),
                    vec(-1.0..1.0f64, ne * n),
                ),
                (
                    vec(any::<bool>(), m),
                    vec(0.2..2.0f64, m),
                    vec(-1.0..1.0f64, ne),
                ),
                vec(-1.0..1.0f64, n),
                (vec(-150.0..150.0f64, m + ne), -150.0..150.0f64),
            )
        })
        .prop_map(build)
}

fn build(raw: Raw) -> Case {
    let ((n, m, ne), (bm, mu, z_star, g, a), (active, mag, nu), z_bar, (row_exp, obj_exp)) = raw;
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            p[i * n + j] = (0..n).map(|k| bm[i * n + k] * bm[j * n + k]).sum::<f64>();
        }
        p[i * n + i] += mu;
    }
    // At most n - ne strictly active rows (independent with probability 1).
    let mut room = n - ne;
    let mut h = vec![0.0; m];
    let mut lambda = vec![0.0; m];
    for j in 0..m {
        let gz = dot(&g[j * n..(j + 1) * n], &z_star);
        if active[j] && room > 0 {
            room -= 1;
            lambda[j] = mag[j];
            h[j] = gz;
        } else {
            h[j] = gz + mag[j];
        }
    }
    let b: Vec<f64> = (0..ne)
        .map(|k| dot(&a[k * n..(k + 1) * n], &z_star))
        .collect();
    let q: Vec<f64> = (0..n)
        .map(|i| {
            -dot(&p[i * n..(i + 1) * n], &z_star)
                - (0..m).map(|j| g[j * n + i] * lambda[j]).sum::<f64>()
                - (0..ne).map(|k| a[k * n + i] * nu[k]).sum::<f64>()
        })
        .collect();
    Case {
        qp: Qp::new(&p, &q, &g, &h).with_eq(&a, &b),
        z_bar,
        row_exp,
        obj_exp,
    }
}

/// Assert `|x - y| <= tol * scale` entrywise, `scale` the larger of the largest entry and
/// `floor` (the natural size of the quantity, below which entries are rounding noise).
fn assert_close(
    what: &str,
    x: &[f64],
    y: &[f64],
    tol: f64,
    floor: f64,
) -> Result<(), TestCaseError> {
    let scale = max_abs(x).max(max_abs(y)).max(floor);
    for (a, b) in x.iter().zip(y) {
        prop_assert!(
            (a - b).abs() <= tol * scale,
            "{what}: {x:?} vs {y:?} (scale {scale})"
        );
    }
    Ok(())
}

#[test]
fn rows_and_objective_scaled_by_1e150() {
    proptest!(proptest_config(500, "proptest-regressions/scaling.txt"), |(c in case())| {
        let qp = &c.qp;
        let (n, m) = (qp.n, qp.m());
        let sigma = 10f64.powf(c.obj_exp);
        let factors: Vec<f64> = c.row_exp.iter().map(|e| 10f64.powf(*e)).collect();
        let scaled = qp.map(|x| {
            for v in x.p.iter_mut().chain(x.q.iter_mut()) {
                *v *= sigma;
            }
            for (i, f) in factors.iter().enumerate() {
                let (rows, rhs, r) = if i < m { (&mut x.g, &mut x.h, i) } else { (&mut x.a, &mut x.b, i - m) };
                for v in &mut rows[r * n..(r + 1) * n] {
                    *v *= f;
                }
                rhs[r] *= f;
            }
        });
        let sol = solve(qp).unwrap();
        let sol_s = solve(&scaled).unwrap();
        let kkt = relative_kkt(qp, sol.z(), sol.lambda(), sol.nu());
        prop_assert!(kkt < 1e-9, "unscaled KKT {kkt}");
        let kkt_s = relative_kkt(&scaled, sol_s.z(), sol_s.lambda(), sol_s.nu());
        prop_assert!(kkt_s < 1e-9, "scaled KKT {kkt_s}");
        prop_assert_eq!(sol_s.active(), sol.active());
        prop_assert_eq!(sol_s.status(), sol.status());
        let z_floor = max_abs(&zhat(qp));
        assert_close("z", sol_s.z(), sol.z(), 1e-9, z_floor)?;
        // Multipliers back in the unscaled problem's units: c lambda_s / sigma.
        let back = |v: &[f64], off: usize| -> Vec<f64> {
            v.iter().enumerate().map(|(i, x)| x * factors[off + i] / sigma).collect()
        };
        assert_close("lambda", &back(sol_s.lambda(), 0), sol.lambda(), 1e-9, 0.0)?;
        assert_close("nu", &back(sol_s.nu(), m), sol.nu(), 1e-9, 0.0)?;

        let g = backward(qp, &sol, &c.z_bar).unwrap();
        let g_s = backward(&scaled, &sol_s, &c.z_bar).unwrap();
        let g_floor = [g.dq(), g.dp(), g.dh(), g.dg(), g.db(), g.da()]
            .iter()
            .map(|v| max_abs(v))
            .fold(0.0, f64::max);
        let times = |v: &[f64], f: f64| -> Vec<f64> { v.iter().map(|x| x * f).collect() };
        assert_close("dq", &times(g_s.dq(), sigma), g.dq(), 1e-8, g_floor)?;
        assert_close("dP", &times(g_s.dp(), sigma), g.dp(), 1e-8, g_floor)?;
        let rows_back = |v: &[f64], width: usize, off: usize| -> Vec<f64> {
            v.iter().enumerate().map(|(k, x)| x * factors[off + k / width]).collect()
        };
        assert_close("dh", &rows_back(g_s.dh(), 1, 0), g.dh(), 1e-8, g_floor)?;
        assert_close("dG", &rows_back(g_s.dg(), n, 0), g.dg(), 1e-8, g_floor)?;
        assert_close("db", &rows_back(g_s.db(), 1, m), g.db(), 1e-8, g_floor)?;
        assert_close("dA", &rows_back(g_s.da(), n, m), g.da(), 1e-8, g_floor)?;
    });
}

/// `(d, u_perf, a, b, row exponents, limits?, u_bar)` for the hard ECBF-QP.
type EcbfCase = (
    usize,
    Vec<f64>,
    Vec<f64>,
    Vec<f64>,
    Vec<f64>,
    bool,
    Vec<f64>,
);

fn ecbf_case() -> impl Strategy<Value = EcbfCase> {
    (1..=4usize, 1..=6usize).prop_flat_map(|(d, m)| {
        (
            Just(d),
            vec(-2.0..2.0f64, d),
            vec(-3.0..3.0f64, m * d),
            vec(-2.0..2.0f64, m),
            vec(-300.0..300.0f64, m),
            any::<bool>(),
            vec(-1.0..1.0f64, d),
        )
    })
}

#[test]
fn ecbf_hard_rows_scaled_by_1e300() {
    proptest!(proptest_config(500, "proptest-regressions/scaling_ecbf.txt"),
        |((d, u_perf, a, offset, exps, limited, u_bar) in ecbf_case())| {
        let m = offset.len();
        let b: Vec<f64> = (0..m).map(|j| offset[j] - dot(&a[j * d..(j + 1) * d], &u_perf)).collect();
        let factors: Vec<f64> = exps.iter().map(|e| 10f64.powf(*e)).collect();
        let mut a_s = a.clone();
        let mut b_s = b.clone();
        for j in 0..m {
            for v in &mut a_s[j * d..(j + 1) * d] {
                *v *= factors[j];
            }
            b_s[j] *= factors[j];
        }
        let mut qp = EcbfQp::new(d, m).unwrap();
        if limited {
            qp = qp.with_limits(InputLimits::new(&vec![-1.0; d], &vec![1.5; d]).unwrap()).unwrap();
        }
        let (Ok(sol), Ok(sol_s)) = (
            qp.solve(&u_perf, &a, &b, Mode::Hard, None),
            qp.solve(&u_perf, &a_s, &b_s, Mode::Hard, None),
        ) else {
            // Infeasible: then both are.
            prop_assert!(qp.solve(&u_perf, &a, &b, Mode::Hard, None).is_err());
            prop_assert!(qp.solve(&u_perf, &a_s, &b_s, Mode::Hard, None).is_err());
            return Ok(());
        };
        prop_assert_eq!(sol_s.active(), sol.active());
        prop_assert_eq!(sol_s.active_bounds(), sol.active_bounds());
        prop_assert_eq!(sol_s.status(), sol.status());
        assert_close("u", sol_s.u(), sol.u(), 1e-9, max_abs(&u_perf))?;
        let back: Vec<f64> = sol_s.lambda().iter().zip(&factors).map(|(l, f)| l * f).collect();
        assert_close("lambda", &back, sol.lambda(), 1e-9, 0.0)?;
        assert_close("mu_upper", sol_s.mu_upper(), sol.mu_upper(), 1e-9, 0.0)?;
        assert_close("mu_lower", sol_s.mu_lower(), sol.mu_lower(), 1e-9, 0.0)?;
        let run = |sol: &diffqp::EcbfSolution, a: &[f64]| {
            let (mut up, mut ab, mut bb, mut lo, mut hi) =
                (vec![0.0; d], vec![0.0; m * d], vec![0.0; m], vec![0.0; d], vec![0.0; d]);
            let grads = EcbfGrads { u_perf: &mut up, a: &mut ab, b: &mut bb, u_min: &mut lo, u_max: &mut hi };
            qp.backward_full(sol, a, &u_bar, &[], grads).unwrap();
            (up, ab, bb, lo, hi)
        };
        let (up, ab, bb, lo, hi) = run(&sol, &a);
        let (up_s, ab_s, bb_s, lo_s, hi_s) = run(&sol_s, &a_s);
        let g_floor = [&up, &ab, &bb, &lo, &hi].iter().map(|v| max_abs(v)).fold(0.0, f64::max);
        assert_close("u_perf_bar", &up_s, &up, 1e-8, g_floor)?;
        assert_close("u_min_bar", &lo_s, &lo, 1e-8, g_floor)?;
        assert_close("u_max_bar", &hi_s, &hi, 1e-8, g_floor)?;
        let bb_back: Vec<f64> = bb_s.iter().zip(&factors).map(|(x, f)| x * f).collect();
        assert_close("b_bar", &bb_back, &bb, 1e-8, g_floor)?;
        let ab_back: Vec<f64> = ab_s.iter().enumerate().map(|(k, x)| x * factors[k / d]).collect();
        assert_close("a_bar", &ab_back, &ab, 1e-8, g_floor)?;
    });
}

/// The fuzzed reproducer of a feasible one-row hard QP with a row near `1e-154`, with and
/// without box limits: `u_perf = (-1, 2)` against `u_0 >= 0.5` (the row `(1, 0) u - 0.5`
/// times the scale). Its normalisation factor is above `2^512`, and the hard mode's slack
/// weight `c^2 / (2 zeta)` was `inf * 0 = NaN`, reported as infeasible (with limits: as a
/// violated row). Also the gradients of `l = u_bar . u` (`u_0 = -b / a_0` on the active
/// row): `dl/db = -u_bar_0 / a_0` and `dl/du_perf = (0, u_bar_1)`.
#[test]
fn a_one_row_hard_qp_near_1e_minus_154_is_solved_and_differentiated() {
    for scale in [1e-150, 1e-154, 1e-160, 1e-300] {
        for limited in [false, true] {
            let mut qp = EcbfQp::new(2, 1).unwrap();
            if limited {
                let lim = InputLimits::new(&[-2.0, -2.0], &[2.0, 3.0]).unwrap();
                qp = qp.with_limits(lim).unwrap();
            }
            let (u_perf, a, b) = ([-1.0, 2.0], [scale, 0.0], [-0.5 * scale]);
            let sol = qp
                .solve(&u_perf, &a, &b, Mode::Hard, None)
                .unwrap_or_else(|e| panic!("scale {scale:e}, limits {limited}: {e}"));
            let u = sol.u();
            assert!(
                (u[0] - 0.5).abs() <= 4.0 * f64::EPSILON,
                "scale {scale:e}: u = {u:?}"
            );
            assert_eq!(u[1], 2.0, "scale {scale:e}");
            assert_eq!(
                sol.active().iter().collect::<Vec<_>>(),
                [0],
                "scale {scale:e}"
            );
            // lambda = 2 (u_0 - u_perf_0) / a_0 = 3 / scale.
            let lam = sol.lambda()[0] * scale;
            assert!(
                (lam - 3.0).abs() <= 1e-14,
                "scale {scale:e}: lambda * scale = {lam}"
            );
            let (mut up, mut ab, mut bb, mut lo, mut hi) =
                ([0.0; 2], [0.0; 2], [0.0; 1], [0.0; 2], [0.0; 2]);
            let grads = EcbfGrads {
                u_perf: &mut up,
                a: &mut ab,
                b: &mut bb,
                u_min: &mut lo,
                u_max: &mut hi,
            };
            qp.backward_full(&sol, &a, &[1.0, 1.0], &[], grads).unwrap();
            assert_eq!(up, [0.0, 1.0], "scale {scale:e}");
            let db = bb[0] * scale;
            assert!(
                (db + 1.0).abs() <= 1e-14,
                "scale {scale:e}: db * scale = {db}"
            );
        }
    }
}
