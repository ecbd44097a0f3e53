//! Degenerate problems: weakly active rows (multiplier and residual both zero), parallel
//! rows, and more active rows than variables. The status says so, the values are right,
//! the gradients are finite and follow the documented one-sided conventions.

mod common;

use common::{Qp, backward, dot, loss, one_sided, solve};
use diffqp::{DenseSolution, EcbfQp, Mode, Settings, Status, solve_clarabel};

const T: f64 = 1e-6;
const TOL: f64 = 1e-6;

/// One-sided derivatives of `z_bar . z*` when `perturb(qp, t)` moves one datum by `t`.
fn sides(qp: &Qp, z_bar: &[f64], perturb: impl Fn(&mut Qp, f64)) -> (f64, f64) {
    one_sided(
        |t| loss(&qp.map(|x| perturb(x, t)), z_bar).expect("perturbed QP stays feasible"),
        T,
    )
}

/// Assert that `reported` equals the derivative from the right or from the left.
fn assert_one_sided(reported: f64, (right, left): (f64, f64), what: &str) {
    assert!(
        (reported - right).abs() < TOL || (reported - left).abs() < TOL,
        "{what}: reported {reported}, one-sided derivatives {right} (right), {left} (left)"
    );
}

/// Check every entry of `dq`, `dh` and `dG` against the one-sided differences.
fn assert_all_coordinates_one_sided(qp: &Qp, sol: &DenseSolution, z_bar: &[f64]) {
    let grads = backward(qp, sol, z_bar).unwrap();
    for i in 0..qp.n {
        let s = sides(qp, z_bar, |x, t| x.q[i] += t);
        assert_one_sided(grads.dq()[i], s, &format!("dq[{i}]"));
    }
    for i in 0..qp.m() {
        let s = sides(qp, z_bar, |x, t| x.h[i] += t);
        assert_one_sided(grads.dh()[i], s, &format!("dh[{i}]"));
    }
    for i in 0..qp.m() * qp.n {
        let s = sides(qp, z_bar, |x, t| x.g[i] += t);
        assert_one_sided(grads.dg()[i], s, &format!("dG[{i}]"));
    }
}

#[test]
fn weakly_active_row_is_treated_as_inactive() {
    // Unconstrained minimiser (1, 0) lies exactly on z_0 <= 1.
    let qp = Qp::new(&[1.0, 0.0, 0.0, 1.0], &[-1.0, 0.0], &[1.0, 0.0], &[1.0]);
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.status(), Status::Degenerate);
    assert_eq!(sol.z(), &[1.0, 0.0]);
    assert_eq!(sol.lambda(), &[0.0]);
    assert!(sol.active().is_empty());
    let z_bar = [1.0, 0.0];
    let grads = backward(&qp, &sol, &z_bar).unwrap();
    // The convention: the derivative on the side where the row loosens.
    let (right, left) = sides(&qp, &z_bar, |x, t| x.h[0] += t);
    assert_eq!(grads.dh(), &[0.0]);
    assert!(right.abs() < TOL, "loosening h leaves z_0 = 1");
    assert!((left - 1.0).abs() < TOL, "tightening h moves z_0 = h");
    // G_00 = 1 + t loosens the row for t < 0: the reported 0 is the left derivative.
    let (right, left) = sides(&qp, &z_bar, |x, t| x.g[0] += t);
    assert_eq!(grads.dg()[0], 0.0);
    assert!(left.abs() < TOL && (right + 1.0).abs() < TOL);
    // q_0 - t moves the unconstrained minimiser inside: dl/dq_0 = -1 from that side.
    let (right, _) = sides(&qp, &z_bar, |x, t| x.q[0] += t);
    assert!((grads.dq()[0] - right).abs() < TOL && (right + 1.0).abs() < TOL);
}

#[test]
fn three_rows_through_one_vertex() {
    // min 1/2 |z - (1, 1)|^2 s.t. z_0 <= 0, z_1 <= 0, z_0 + z_1 <= 0: z* = 0. The dual
    // method reaches it through the diagonal row alone: lambda = (0, 0, 1), rows 0 and 1
    // weakly active.
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[-1.0, -1.0],
        &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0],
        &[0.0, 0.0, 0.0],
    );
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.status(), Status::Degenerate);
    assert_eq!(sol.z(), &[0.0, 0.0]);
    assert!(sol.lambda()[..2] == [0.0, 0.0] && (sol.lambda()[2] - 1.0).abs() < 1e-15);
    assert_eq!(sol.active(), &[2]);
    let z_bar = [1.0, 0.0];
    let grads = backward(&qp, &sol, &z_bar).unwrap();
    // On the piece "only the diagonal row active": z = (h_2 - q_0 + q_1, h_2 + q_0 - q_1)/2
    // shifted, so dl/dh_2 = 1/2, dl/dq = (-1/2, 1/2).
    assert!((grads.dh()[2] - 0.5).abs() < 1e-15 && grads.dh()[0] == 0.0);
    assert!((grads.dq()[0] + 0.5).abs() < 1e-15 && (grads.dq()[1] - 0.5).abs() < 1e-15);
    // That piece is valid exactly for perturbations that loosen rows 0 and 1: along
    // h + t (1, 1, -1), t > 0, z = (-t/2, -t/2).
    let v = [1.0, 1.0, -1.0];
    let (right, _) = sides(&qp, &z_bar, |x, t| {
        for (h, vi) in x.h.iter_mut().zip(&v) {
            *h += t * vi;
        }
    });
    assert!((dot(grads.dh(), &v) - right).abs() < TOL);
    for i in 0..3 {
        let s = sides(&qp, &z_bar, |x, t| x.h[i] += t);
        assert_one_sided(grads.dh()[i], s, &format!("dh[{i}]"));
    }
}

#[test]
fn split_multipliers_from_clarabel_give_one_sided_gradients() {
    // Same vertex; the interior-point method splits the multipliers (here about
    // (0.56, 0.56, 0.44) on the face lambda_0 + lambda_2 = lambda_1 + lambda_2 = 1), so all
    // three rows are active and dependent. The backward keeps rows 0 and 1 (largest lambda
    // first), drops row 2 and moves its multiplier onto them.
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[-1.0, -1.0],
        &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0],
        &[0.0, 0.0, 0.0],
    );
    let sol = solve_clarabel(&qp.view(), &Settings::default()).unwrap();
    assert_eq!(sol.active(), &[0, 1, 2]);
    assert!(sol.z().iter().all(|z| z.abs() < 1e-8));
    let l = sol.lambda();
    assert!((l[0] - l[1]).abs() < 1e-8 && l[0] > l[2] && l[2] > 0.1);
    assert!((l[0] + l[2] - 1.0).abs() < 1e-8);
    // Exact vertex data for the finite differences (clarabel's z is only 1e-9 accurate).
    let exact = DenseSolution::from_primal_dual(
        &qp.view(),
        &[0.0, 0.0],
        sol.lambda(),
        &[],
        &Settings::default(),
    )
    .unwrap();
    for z_bar in [[1.0, 0.0], [0.3, -0.7]] {
        let grads = backward(&qp, &exact, &z_bar).unwrap();
        // d_z = 0 at a vertex fixed by two independent rows; dh = (z_bar, 0).
        assert!(grads.dq().iter().all(|v| v.abs() < 1e-12));
        assert!(
            (grads.dh()[0] - z_bar[0]).abs() < 1e-12 && (grads.dh()[1] - z_bar[1]).abs() < 1e-12
        );
        assert_eq!(grads.dh()[2], 0.0);
        assert_all_coordinates_one_sided(&qp, &exact, &z_bar);
    }
}

#[test]
fn parallel_duplicate_rows() {
    // z_0 <= 1 and 2 z_0 <= 2 are the same half-space; z* = (1, 0), lambda_0 + 2 lambda_1 = 1.
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[-2.0, 0.0],
        &[1.0, 0.0, 2.0, 0.0],
        &[1.0, 2.0],
    );
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.status(), Status::Degenerate);
    assert_eq!(sol.z(), &[1.0, 0.0]);
    assert_eq!(sol.lambda(), &[1.0, 0.0]);
    assert_eq!(sol.active(), &[0]);
    let z_bar = [1.0, 0.0];
    // Moving both rows together, h + t (1, 2), moves z_0 by t: every split agrees on it.
    let consistent = [1.0, 2.0];
    let mut splits = vec![sol.clone()];
    for lambda in [[0.5, 0.25], [0.2, 0.4], [0.0, 0.5]] {
        splits.push(
            DenseSolution::from_primal_dual(
                &qp.view(),
                &[1.0, 0.0],
                &lambda,
                &[],
                &Settings::default(),
            )
            .unwrap(),
        );
    }
    splits.push(solve_clarabel(&qp.view(), &Settings::default()).unwrap());
    for s in &splits {
        let grads = backward(&qp, s, &z_bar).unwrap();
        assert!(grads.dh().iter().chain(grads.dg()).all(|v| v.is_finite()));
        assert!(
            (dot(grads.dh(), &consistent) - 1.0).abs() < 1e-7,
            "{:?}",
            grads.dh()
        );
    }
    for s in &splits[..4] {
        assert_all_coordinates_one_sided(&qp, s, &z_bar);
    }
}

#[test]
fn more_active_rows_than_variables() {
    // n = 1: z <= 0, 2 z <= 0, 3 z <= 0 all hold at z* = 0 with lambda_0 + 2 lambda_1 +
    // 3 lambda_2 = 1.
    let qp = Qp::new(&[1.0], &[-1.0], &[1.0, 2.0, 3.0], &[0.0, 0.0, 0.0]);
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.status(), Status::Degenerate);
    assert_eq!(sol.z(), &[0.0]);
    assert_eq!(sol.active().len(), 1);
    let split = DenseSolution::from_primal_dual(
        &qp.view(),
        &[0.0],
        &[1.0 / 3.0, 1.0 / 6.0, 1.0 / 9.0],
        &[],
        &Settings::default(),
    )
    .unwrap();
    assert_eq!(split.active(), &[0, 1, 2]);
    for s in [&sol, &split] {
        let grads = backward(&qp, s, &[1.0]).unwrap();
        assert!(
            grads
                .dh()
                .iter()
                .chain(grads.dg())
                .chain(grads.dq())
                .all(|v| v.is_finite())
        );
        // h + t (1, 2, 3) gives z = t.
        assert!((dot(grads.dh(), &[1.0, 2.0, 3.0]) - 1.0).abs() < 1e-12);
        assert_all_coordinates_one_sided(&qp, s, &[1.0]);
    }
    let cl = solve_clarabel(&qp.view(), &Settings::default()).unwrap();
    let grads = backward(&qp, &cl, &[1.0]).unwrap();
    assert!(grads.dh().iter().chain(grads.dg()).all(|v| v.is_finite()));
}

#[test]
fn ecbf_weakly_active_row() {
    // u_perf = (0.5, 0) sits exactly on -u_0 + 0.5 >= 0: lambda = 0, degenerate, and the
    // reported b_bar = 0 is the derivative from the side where the row loosens (b up).
    let qp = EcbfQp::new(2, 1).unwrap();
    let (u_perf, a) = ([0.5, 0.0], [-1.0, 0.0]);
    for mode in [Mode::Hard, Mode::Slack(10.0)] {
        let sol = qp.solve(&u_perf, &a, &[0.5], mode, None).unwrap();
        assert_eq!(sol.status(), Status::Degenerate);
        assert!(sol.active().is_empty());
        assert_eq!(sol.u(), &u_perf);
        let (mut up_bar, mut a_bar, mut b_bar) = ([0.0; 2], [0.0; 2], [0.0; 1]);
        qp.backward(
            &sol,
            &a,
            &[1.0, 0.0],
            &[0.0],
            &mut up_bar,
            &mut a_bar,
            &mut b_bar,
        )
        .unwrap();
        assert_eq!((b_bar, a_bar, up_bar), ([0.0], [0.0, 0.0], [1.0, 0.0]));
        let u0 = |b: f64| qp.solve(&u_perf, &a, &[b], mode, None).unwrap().u()[0];
        let (right, left) = one_sided(|t| u0(0.5 + t), T);
        assert!(right.abs() < TOL);
        assert!(left > 0.05, "tightening moves u_0: {left}");
    }
}

#[test]
fn ecbf_hard_parallel_rows() {
    // u_0 >= 1 written twice (a = (1, 0), b = -1 and a = (2, 0), b = -2).
    let qp = EcbfQp::new(2, 2).unwrap();
    let (u_perf, a, b) = ([0.0, 0.3], [1.0, 0.0, 2.0, 0.0], [-1.0, -2.0]);
    let sol = qp.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap();
    assert_eq!(sol.status(), Status::Degenerate);
    assert!((sol.u()[0] - 1.0).abs() < 1e-15 && (sol.u()[1] - 0.3).abs() < 1e-15);
    assert_eq!(sol.active().len(), 1);
    let (mut up_bar, mut a_bar, mut b_bar) = ([0.0; 2], [0.0; 4], [0.0; 2]);
    qp.backward(
        &sol,
        &a,
        &[1.0, 0.0],
        &[],
        &mut up_bar,
        &mut a_bar,
        &mut b_bar,
    )
    .unwrap();
    // b + t (1, 2) gives u_0 = 1 - t.
    assert!((b_bar[0] + 2.0 * b_bar[1] + 1.0).abs() < 1e-14);
    assert!(up_bar.iter().chain(&a_bar).all(|v| v.is_finite()));
    assert_eq!(up_bar, [0.0, 0.0]);
}

/// The documented processing order of the rank-deficient backward: active inequalities by
/// decreasing force `lambda_i max_j |G_ij|`, ties by the lower index first.
#[test]
fn rank_deficient_tie_keeps_the_lower_index() {
    // z_0 <= 1 twice, z* = (1, 0), multipliers split (0.5, 0.5): equal forces. Row 0 is
    // kept, row 1 dropped with its multiplier moved onto row 0 (effective (1, 0)). For
    // l = z_0 + z_1 / 2: d_z = (0, -1/2), d_lam = (-1, 0), so dh = (1, 0),
    // dG_0 = d_lam_0 z^T + 1 * d_z^T = (-1, -1/2), dG_1 = 0.
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[-2.0, 0.0],
        &[1.0, 0.0, 1.0, 0.0],
        &[1.0, 1.0],
    );
    let split = DenseSolution::from_primal_dual(
        &qp.view(),
        &[1.0, 0.0],
        &[0.5, 0.5],
        &[],
        &Settings::default(),
    )
    .unwrap();
    assert_eq!(split.active(), &[0, 1]);
    let grads = backward(&qp, &split, &[1.0, 0.5]).unwrap();
    assert_eq!(grads.dh(), &[1.0, 0.0]);
    assert_eq!(grads.dg(), &[-1.0, -0.5, 0.0, 0.0]);
    assert_eq!(grads.dq(), &[0.0, -0.5]);
}

#[test]
fn rank_deficient_order_is_by_force_not_by_multiplier() {
    // z_0 <= 1 and 2 z_0 <= 2 with lambda = (0.4, 0.3): forces 0.4 and 0.6, so row 1 is
    // kept (a plain "largest lambda first" would keep row 0). Row 0 = row 1 / 2 moves
    // 0.4 / 2 onto row 1 (effective 0.5, the same force as before). For l = z_0 + z_1 / 2:
    // d_lam_1 = -1/2, dh = (0, 1/2), dG_1 = -1/2 z^T + 0.5 d_z^T = (-1/2, -1/4).
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[-2.0, 0.0],
        &[1.0, 0.0, 2.0, 0.0],
        &[1.0, 2.0],
    );
    let split = DenseSolution::from_primal_dual(
        &qp.view(),
        &[1.0, 0.0],
        &[0.4, 0.3],
        &[],
        &Settings::default(),
    )
    .unwrap();
    assert_eq!(split.active(), &[0, 1]);
    let grads = backward(&qp, &split, &[1.0, 0.5]).unwrap();
    assert_eq!(grads.dh(), &[0.0, 0.5]);
    assert_eq!(grads.dg(), &[0.0, 0.0, -0.5, -0.25]);
    assert_eq!(grads.dq(), &[0.0, -0.5]);
}

#[test]
fn dependent_row_of_two_others_gets_the_reduced_qps_gradient() {
    // n = 3: rows c0 = (1, 0, 0.5), c1 = (0, 1, 0.5) and c2 = 2 c0 + 1.5 c1 all hold at
    // z* = 0 (h = 0), with q = -G^T (0.2, 0.3, 0.02) and a non-diagonal P. The active rows
    // leave one free direction (d_z != 0). c2 has the least force and is dropped; its
    // multiplier moves onto c0 and c1 with x = (2, 1.5), through a 2 x 2 triangular solve
    // with a non-unit diagonal. The gradient is that of the QP without c2, whose
    // multipliers are (0.2 + 2 * 0.02, 0.3 + 1.5 * 0.02) = (0.24, 0.33).
    //
    // That is a convention, not a one-sided derivative of this QP in every datum: moving
    // c0 alone keeps z* = 0 (c1 and c2 then carry -q = 0.15 c1 + 0.12 c2), so the
    // derivatives in c0 are 0, while the reduced QP's are not.
    let p = [2.0, 0.5, 0.0, 0.5, 1.0, 0.2, 0.0, 0.2, 1.5];
    let g = [1.0, 0.0, 0.5, 0.0, 1.0, 0.5, 2.0, 1.5, 1.75];
    let q = [-0.24, -0.33, -0.285];
    let qp = Qp::new(&p, &q, &g, &[0.0; 3]);
    let split = DenseSolution::from_primal_dual(
        &qp.view(),
        &[0.0; 3],
        &[0.2, 0.3, 0.02],
        &[],
        &Settings::default(),
    )
    .unwrap();
    assert_eq!(split.active(), &[0, 1, 2]);
    let reduced = Qp::new(&p, &q, &g[..6], &[0.0; 2]);
    let rsol = solve(&reduced).unwrap();
    assert_eq!(rsol.active(), &[0, 1]);
    assert!((rsol.lambda()[0] - 0.24).abs() < 1e-12 && (rsol.lambda()[1] - 0.33).abs() < 1e-12);
    let z_bar = [1.0, -0.5, 0.7];
    let grads = backward(&qp, &split, &z_bar).unwrap();
    let want = backward(&reduced, &rsol, &z_bar).unwrap();
    assert!(
        want.dg()[..3].iter().any(|v| v.abs() > 1e-2),
        "{:?}",
        want.dg()
    );
    let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
    assert!(
        close(grads.dq(), want.dq()),
        "{:?} vs {:?}",
        grads.dq(),
        want.dq()
    );
    assert!(
        close(&grads.dh()[..2], want.dh()),
        "{:?} vs {:?}",
        grads.dh(),
        want.dh()
    );
    assert!(
        close(&grads.dg()[..6], want.dg()),
        "{:?} vs {:?}",
        grads.dg(),
        want.dg()
    );
    assert_eq!(grads.dh()[2], 0.0);
    assert_eq!(&grads.dg()[6..], &[0.0; 3]);
}
