//! Property tests over 1000 random dense QPs (n in 1..=10, m in 0..=12, up to 2 equality
//! rows) built from their KKT conditions: a chosen `z*`, per-row classes (active,
//! inactive, weakly active, nearly degenerate, parallel duplicates) and multipliers, so
//! the exact solution is known and the problem is feasible by construction.
//!
//! Checked: KKT residuals (scale-aware, `< 1e-9`), `z` against the construction and
//! against clarabel (`1e-7`), multipliers against clarabel at strictly complementary
//! points, warm starts, the adjoint against an independent faer solve of the full KKT
//! system, and the gradients against central finite differences (relative `1e-5`) at
//! strictly complementary points where the active set is locally constant.

mod common;

use std::cell::Cell;

use common::{
    Qp, backward, complementarity_margin, dot, kkt_violation, max_abs, norm, proptest_config,
    solve, solve_warm,
};
use diffqp::{DenseGrads, DenseSolution, DenseSolver, Settings, Status, solve_clarabel};
use faer::prelude::*;
use proptest::collection::vec;
use proptest::prelude::*;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Row {
    Active,
    Inactive,
    Weak,
    NearLambda,
    NearSlack,
    Parallel,
}

fn row_kind() -> impl Strategy<Value = Row> {
    prop_oneof![
        45 => Just(Row::Active),
        45 => Just(Row::Inactive),
        2 => Just(Row::Weak),
        2 => Just(Row::NearLambda),
        2 => Just(Row::NearSlack),
        2 => Just(Row::Parallel),
    ]
}

#[derive(Debug, Clone)]
struct Case {
    qp: Qp,
    z_star: Vec<f64>,
    z_bar: Vec<f64>,
    /// Finite-difference direction over (P, q, G, h, A, b), flattened.
    dir: Vec<f64>,
    /// A random warm start.
    warm: Vec<usize>,
}

type Raw = (
    (usize, usize, usize),
    (Vec<f64>, f64, Vec<f64>, Vec<f64>),
    (Vec<Row>, Vec<f64>),
    (Vec<f64>, Vec<f64>),
    (Vec<f64>, Vec<f64>, Vec<bool>),
);

fn case() -> impl Strategy<Value = Case> {
    (1..=10usize, 0..=12usize, 0..=2usize)
        .prop_flat_map(|(n, m, ne)| {
            let ne = ne.min(n - 1);
            (
                Just((n, m, ne)),
                (
                    vec(-1.0..1.0f64, n * n),
                    0.05..1.0f64,
                    vec(-1.0..1.0f64, n),
                    vec(-1.0..1.0f64, m * n),
                ),
                (vec(row_kind(), m), vec(0.1..2.0f64, m)),
                (vec(-1.0..1.0f64, ne * n), vec(-1.0..1.0f64, ne)),
                (
                    vec(-1.0..1.0f64, n),
                    vec(-1.0..1.0f64, n * n + n + m * n + m + ne * n + ne),
                    vec(any::<bool>(), m),
                ),
            )
        })
        .prop_map(build)
}

fn build(raw: Raw) -> Case {
    let ((n, m, ne), (bm, mu, z_star, mut g), (kinds, mag), (a, nu), (z_bar, dir, warm_mask)) = raw;
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            p[i * n + j] = (0..n).map(|k| bm[i * n + k] * bm[j * n + k]).sum::<f64>();
        }
        p[i * n + i] += mu;
    }
    let mut h = vec![0.0; m];
    let mut lambda = vec![0.0; m];
    // At most n - ne strictly active rows, so that most problems are strictly
    // complementary (extra active rows would be dependent, hence weakly active).
    let mut room = n - ne;
    for j in 0..m {
        let kind = match kinds[j] {
            Row::Active if room == 0 => Row::Inactive,
            Row::Active => {
                room -= 1;
                Row::Active
            }
            k => k,
        };
        let (lam, slack) = match kind {
            Row::Active => (mag[j], 0.0),
            Row::Inactive => (0.0, mag[j]),
            Row::Weak => (0.0, 0.0),
            Row::NearLambda => (1e-9 * mag[j], 0.0),
            Row::NearSlack => (0.0, 1e-9 * mag[j]),
            Row::Parallel if j > 0 => {
                for i in 0..n {
                    g[j * n + i] = 2.0 * g[(j - 1) * n + i];
                }
                (0.0, 2.0 * (h[j - 1] - dot(&g[(j - 1) * n..j * n], &z_star)))
            }
            Row::Parallel => (0.0, mag[j]),
        };
        h[j] = dot(&g[j * n..(j + 1) * n], &z_star) + slack;
        lambda[j] = lam;
    }
    let b: Vec<f64> = (0..ne)
        .map(|k| dot(&a[k * n..(k + 1) * n], &z_star))
        .collect();
    let mut q = vec![0.0; n];
    for i in 0..n {
        q[i] = -dot(&p[i * n..(i + 1) * n], &z_star)
            - (0..m).map(|j| g[j * n + i] * lambda[j]).sum::<f64>()
            - (0..ne).map(|k| a[k * n + i] * nu[k]).sum::<f64>();
    }
    let warm = (0..m).filter(|&j| warm_mask[j]).collect();
    Case {
        qp: Qp::new(&p, &q, &g, &h).with_eq(&a, &b),
        z_star,
        z_bar,
        dir,
        warm,
    }
}

/// Split a flat direction into (P sym, q, G, h, A, b).
fn split_dir(qp: &Qp, dir: &[f64]) -> [Vec<f64>; 6] {
    let (n, m, ne) = (qp.n, qp.m(), qp.b.len());
    let mut at = 0;
    let mut take = |len: usize| {
        let v = dir[at..at + len].to_vec();
        at += len;
        v
    };
    let mut dp = take(n * n);
    for i in 0..n {
        for j in 0..i {
            let s = 0.5 * (dp[i * n + j] + dp[j * n + i]);
            dp[i * n + j] = s;
            dp[j * n + i] = s;
        }
    }
    [dp, take(n), take(m * n), take(m), take(ne * n), take(ne)]
}

fn perturbed(qp: &Qp, block: usize, v: &[f64], t: f64) -> Qp {
    qp.map(|x| {
        let target = match block {
            0 => &mut x.p,
            1 => &mut x.q,
            2 => &mut x.g,
            3 => &mut x.h,
            4 => &mut x.a,
            _ => &mut x.b,
        };
        for (d, vi) in target.iter_mut().zip(v) {
            *d += t * vi;
        }
    })
}

/// Solve the full KKT adjoint system `[P C^T; C 0] x = [-z_bar; 0]` (C = [A; G_S]) with
/// faer's LU, independently of the crate's range-space method.
fn faer_adjoint(qp: &Qp, active: &[usize], z_bar: &[f64]) -> Vec<f64> {
    let (n, ne) = (qp.n, qp.b.len());
    let k = ne + active.len();
    let row = |r: usize, j: usize| {
        if r < ne {
            qp.a[r * n + j]
        } else {
            qp.g[active[r - ne] * n + j]
        }
    };
    let kkt = Mat::<f64>::from_fn(n + k, n + k, |i, j| match (i < n, j < n) {
        (true, true) => qp.p[i * n + j],
        (true, false) => row(j - n, i),
        (false, true) => row(i - n, j),
        (false, false) => 0.0,
    });
    let rhs = Mat::<f64>::from_fn(n + k, 1, |i, _| if i < n { -z_bar[i] } else { 0.0 });
    let x = kkt.full_piv_lu().solve(&rhs);
    (0..n + k).map(|i| x[(i, 0)]).collect()
}

/// 2-norm condition number of the KKT matrix `[P C^T; C 0]` on the active set.
fn kkt_condition(qp: &Qp, active: &[usize]) -> f64 {
    let (n, ne) = (qp.n, qp.b.len());
    let k = ne + active.len();
    let row = |r: usize, j: usize| {
        if r < ne {
            qp.a[r * n + j]
        } else {
            qp.g[active[r - ne] * n + j]
        }
    };
    let kkt = Mat::<f64>::from_fn(n + k, n + k, |i, j| match (i < n, j < n) {
        (true, true) => qp.p[i * n + j],
        (true, false) => row(j - n, i),
        (false, true) => row(i - n, j),
        (false, false) => 0.0,
    });
    let s = kkt.singular_values().expect("SVD converges");
    s[0] / s[s.len() - 1]
}

#[test]
fn random_qps() {
    let fd_runs = Cell::new(0usize);
    let lambda_checks = Cell::new(0usize);
    let cases = Cell::new(0usize);
    proptest!(proptest_config(1000, "proptest-regressions/random_qp.txt"), |(c in case())| {
        cases.set(cases.get() + 1);
        let qp = &c.qp;
        let sol = solve(qp).unwrap();
        let kkt = kkt_violation(qp, sol.z(), sol.lambda(), sol.nu());
        prop_assert!(kkt < 1e-9, "KKT violation {kkt}");
        let zscale = 1.0 + max_abs(&c.z_star);
        for (z, zs) in sol.z().iter().zip(&c.z_star) {
            prop_assert!((z - zs).abs() < 1e-7 * zscale, "z {:?} vs z* {:?}", sol.z(), c.z_star);
        }

        // Independent interior-point oracle.
        // Independent interior-point oracle. Its accuracy is about its tolerance (1e-10)
        // times the condition number of the active KKT matrix, and only the square root
        // of that at points that are not strictly complementary (interior-point methods
        // converge slowly there), so: objective values always to 1e-7, z and the
        // multipliers at strictly complementary points to max(1e-7, 1e-10 kappa).
        let cl = solve_clarabel(&qp.view(), &Settings::default());
        prop_assert!(cl.is_ok(), "clarabel failed: {:?}", cl);
        let cl = cl.unwrap();
        let (obj, obj_cl) = (qp.view().objective(sol.z()), qp.view().objective(cl.z()));
        prop_assert!((obj - obj_cl).abs() < 1e-7 * (1.0 + obj.abs()), "objective {obj} vs clarabel {obj_cl}");
        let margin = complementarity_margin(qp, &sol);
        let strict = sol.status() == Status::Optimal && margin > 1e-4;
        let kappa = kkt_condition(qp, sol.active());
        if strict {
            lambda_checks.set(lambda_checks.get() + 1);
            let tol = 1e-7_f64.max(1e-10 * kappa);
            for (z, zc) in sol.z().iter().zip(cl.z()) {
                prop_assert!((z - zc).abs() < tol * zscale, "clarabel z {:?} vs {:?}", cl.z(), sol.z());
            }
            // Multipliers compared by their force |G_i| lambda_i in the stationarity
            // condition (a row scaled by c has its multiplier scaled by 1/c).
            let n = qp.n;
            let rows = qp.g.chunks(n).chain(qp.a.chunks(n)).map(norm);
            let mults: Vec<_> = sol.lambda().iter().chain(sol.nu()).zip(cl.lambda().iter().chain(cl.nu())).zip(rows).collect();
            let force = mults.iter().fold(0.0_f64, |s, ((l, _), r)| s.max(l.abs() * r));
            let fscale = 1.0 + max_abs(&qp.q) + force;
            for ((l, lc), r) in mults {
                prop_assert!((l - lc).abs() * r < tol * fscale, "clarabel lambda {:?} vs {:?}", cl.lambda(), sol.lambda());
            }
            prop_assert_eq!(cl.active(), sol.active());
        }

        // Warm starts: from the solution's own active set (no iteration needed when
        // strictly complementary) and from a random subset.
        let again = solve_warm(qp, Some(sol.active())).unwrap();
        for (z, zw) in sol.z().iter().zip(again.z()) {
            prop_assert!((z - zw).abs() < 1e-9 * zscale);
        }
        if strict {
            prop_assert_eq!(again.iterations(), 0);
        }
        let rand_warm = solve_warm(qp, Some(&c.warm)).unwrap();
        for (z, zw) in sol.z().iter().zip(rand_warm.z()) {
            prop_assert!((z - zw).abs() < 1e-9 * zscale);
        }
        prop_assert!(kkt_violation(qp, rand_warm.z(), rand_warm.lambda(), rand_warm.nu()) < 1e-9);

        // Backward: always finite; against faer's KKT solve and finite differences at
        // strictly complementary points.
        let grads = backward(qp, &sol, &c.z_bar).unwrap();
        let all = [grads.dp(), grads.dq(), grads.dg(), grads.dh(), grads.da(), grads.db()];
        prop_assert!(all.iter().all(|g| g.iter().all(|v| v.is_finite())));
        // The same solver's backward reuses the forward's factorisation when it can; it
        // must agree with the from-scratch adjoint above.
        let mut solver = DenseSolver::new(Settings::default()).unwrap();
        let mut own = DenseSolution::new();
        solver.solve(&qp.view(), None, &mut own).unwrap();
        let mut reused = DenseGrads::new();
        solver.backward(&qp.view(), &own, &c.z_bar, &mut reused).unwrap();
        let reused_all = [reused.dp(), reused.dq(), reused.dg(), reused.dh(), reused.da(), reused.db()];
        let gscale = 1.0 + all.iter().map(|g| max_abs(g)).fold(0.0, f64::max);
        for (x, y) in all.iter().zip(&reused_all) {
            for (a, b) in x.iter().zip(y.iter()) {
                prop_assert!((a - b).abs() < 1e-8 * gscale, "reused factorisation {y:?} vs scratch {x:?}");
            }
        }
        // Finite differences of a solution whose rounding error is about 1e-16 kappa are
        // meaningless for very ill-conditioned active sets (nearly dependent rows).
        if !strict || kappa > 1e6 {
            return Ok(());
        }
        let x = faer_adjoint(qp, sol.active(), &c.z_bar);
        let (n, ne) = (qp.n, qp.b.len());
        let xscale = 1.0 + max_abs(&x);
        for i in 0..n {
            prop_assert!((grads.dq()[i] - x[i]).abs() < 1e-8 * xscale, "d_z {:?} vs faer {:?}", grads.dq(), x);
        }
        for k in 0..ne {
            prop_assert!((grads.db()[k] + x[n + k]).abs() < 1e-8 * xscale);
        }
        for (t, &i) in sol.active().iter().enumerate() {
            prop_assert!((grads.dh()[i] + x[n + ne + t]).abs() < 1e-8 * xscale);
        }

        let eps = 1e-6;
        let dirs = split_dir(qp, &c.dir);
        let mut runs = 0;
        for (block, v) in dirs.iter().enumerate() {
            if v.is_empty() {
                continue;
            }
            let (plus, minus) = (perturbed(qp, block, v, eps), perturbed(qp, block, v, -eps));
            let (Ok(sp), Ok(sm)) = (solve(&plus), solve(&minus)) else { continue };
            if sp.active() != sol.active() || sm.active() != sol.active() {
                continue;
            }
            let fd = (dot(&c.z_bar, sp.z()) - dot(&c.z_bar, sm.z())) / (2.0 * eps);
            let an = dot(all[block], v);
            // Relative to the gradient block's norm, plus the rounding floor of the
            // difference quotient (about 1e-16 kappa |l| / eps).
            let l0 = dot(&c.z_bar, sol.z()).abs();
            let floor = (1e-8 + 1e-16 * kappa / eps) * (1.0 + l0);
            let tol = 1e-5 * (norm(all[block]) * norm(v)).max(fd.abs()) + floor;
            prop_assert!((an - fd).abs() <= tol, "block {block}: analytic {an}, finite difference {fd}");
            runs += 1;
        }
        if runs > 0 {
            fd_runs.set(fd_runs.get() + 1);
        }
    });
    let (cases, fd, lam) = (cases.get(), fd_runs.get(), lambda_checks.get());
    // The generator is tuned so that most cases are strictly complementary; if that ever
    // changes the FD part of this test would silently stop testing.
    assert!(
        fd * 2 > cases,
        "finite differences ran on only {fd} of {cases} cases"
    );
    assert!(
        lam * 2 > cases,
        "multipliers compared on only {lam} of {cases} cases"
    );
}
