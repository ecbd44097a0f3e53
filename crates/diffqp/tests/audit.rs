//! Regression tests of the external audit of the dense path: each finding reproduced
//! exactly (the data the audit used or the smallest equivalent), with the values the old
//! code returned in a comment and the correct values asserted.

mod common;

use common::{Qp, backward, solve};
use diffqp::{DenseQp, DenseSolution, DenseSolver, QpError, Settings, Status};

/// Relative difference.
fn rel(x: f64, y: f64) -> f64 {
    (x - y).abs() / x.abs().max(y.abs())
}

#[test]
fn regression_multiplier_below_the_absolute_row_scale_counts_as_active() {
    // min 1/2 z^2 s.t. 1e5 z <= -1e5: z = -1, lambda = 1e-5 (z + 1e5 lambda = 0). The old
    // row scale `1 + |h| + |G z| + max lambda` made lambda = 1e-5 look like zero:
    // active [], dq = -1, dh = 0. On the true active set z = h / G, so for l = z:
    // dq = 0, dh = 1 / G = 1e-5, dG = -h / G^2 = 1e-5, dP = 0.
    let qp = Qp::new(&[1.0], &[0.0], &[1e5], &[-1e5]);
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.z(), &[-1.0]);
    assert!(rel(sol.lambda()[0], 1e-5) < 1e-15, "{:?}", sol.lambda());
    assert_eq!(sol.active(), &[0]);
    assert_eq!(sol.status(), Status::Optimal);
    let grads = backward(&qp, &sol, &[1.0]).unwrap();
    assert_eq!(grads.dq(), &[0.0]);
    assert_eq!(grads.dp(), &[0.0]);
    assert!(rel(grads.dh()[0], 1e-5) < 1e-15, "{:?}", grads.dh());
    assert!(rel(grads.dg()[0], 1e-5) < 1e-15, "{:?}", grads.dg());
    // The sign of dh by a finite difference: z(h) = h / 1e5.
    let z = |h: f64| solve(&qp.map(|x| x.h[0] = h)).unwrap().z()[0];
    let fd = (z(-1e5 + 1.0) - z(-1e5 - 1.0)) / 2.0;
    assert!(rel(fd, 1e-5) < 1e-9, "{fd}");
    // The same absolute offset with a tiny solution (which the equilibration of the rows
    // does not touch): z <= -1e-12, z = -1e-12, lambda = 1e-12, active with dh = 1.
    let qp = Qp::new(&[1.0], &[0.0], &[1.0], &[-1e-12]);
    let sol = solve(&qp).unwrap();
    assert_eq!((sol.z(), sol.lambda()), (&[-1e-12][..], &[1e-12][..]));
    assert_eq!(
        (sol.active(), sol.status()),
        (&[0usize][..], Status::Optimal)
    );
    assert_eq!(backward(&qp, &sol, &[1.0]).unwrap().dh(), &[1.0]);
}

#[test]
fn regression_rows_near_1e200_never_return_a_violating_z() {
    // z_0 <= 0 written as 1e200 z_0 <= 0; the old code returned the unconstrained z = (1, 0)
    // (violation 1e200) with exit status 0. Correct: z = 0, lambda = 1e-200.
    let qp = Qp::new(&[1.0, 0.0, 0.0, 1.0], &[-1.0, 0.0], &[1e200, 0.0], &[0.0]);
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.z(), &[0.0, 0.0]);
    assert!(rel(sol.lambda()[0], 1e-200) < 1e-15, "{:?}", sol.lambda());
    assert_eq!(sol.active(), &[0]);
    // z_0 + z_1 <= 1 written with 1e200: z = (0.5, 0.5), lambda = 0.5e-200.
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[-1.0, -1.0],
        &[1e200, 1e200],
        &[1e200],
    );
    let sol = solve(&qp).unwrap();
    for z in sol.z() {
        assert!(rel(*z, 0.5) < 1e-15, "{:?}", sol.z());
    }
    assert!(rel(sol.lambda()[0], 0.5e-200) < 1e-15);
    assert_eq!(sol.active(), &[0]);
    // l = z_0 = h / (2 G) on this piece: dl/dh = 0.5e-200.
    let grads = backward(&qp, &sol, &[1.0, 0.0]).unwrap();
    assert!(rel(grads.dh()[0], 0.5e-200) < 1e-15, "{:?}", grads.dh());
}

#[test]
fn regression_rows_near_1e_minus_200_are_feasible() {
    // 1e-200 z_0 <= 0: the old code underflowed the row's squared norm and reported
    // "infeasible". Correct: z = 0, lambda = 1e200.
    let qp = Qp::new(&[1.0, 0.0, 0.0, 1.0], &[-1.0, 0.0], &[1e-200, 0.0], &[0.0]);
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.z(), &[0.0, 0.0]);
    assert!(rel(sol.lambda()[0], 1e200) < 1e-15, "{:?}", sol.lambda());
    assert_eq!(sol.active(), &[0]);
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[-1.0, -1.0],
        &[1e-200, 1e-200],
        &[1e-200],
    );
    let sol = solve(&qp).unwrap();
    for z in sol.z() {
        assert!(rel(*z, 0.5) < 1e-15, "{:?}", sol.z());
    }
    assert!(rel(sol.lambda()[0], 0.5e200) < 1e-15);
}

#[test]
fn regression_entries_of_1e308_give_the_answer_or_a_clean_error() {
    // 1e308 z <= 1e308, min 1/2 z^2 - 2 z: the old code returned z = 2 (the row violated
    // by infinity). Correct: z = 1, lambda = 1e-308 (subnormal but representable).
    let qp = Qp::new(&[1.0], &[-2.0], &[1e308], &[1e308]);
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.z(), &[1.0]);
    assert!(rel(sol.lambda()[0], 1e-308) < 1e-12, "{:?}", sol.lambda());
    // q = 1e308: z = -1e308 (inactive row); the old backward overflowed in
    // dP = 1/2 (d_z z^T + z d_z^T) = 1e308 and the command exited with status 1.
    let qp = Qp::new(&[1.0], &[1e308], &[1.0], &[0.0]);
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.z(), &[-1e308]);
    let grads = backward(&qp, &sol, &[1.0]).unwrap();
    assert_eq!((grads.dq(), grads.dp()), (&[-1.0][..], &[1e308][..]));
    // z = -q / P = -1e616 does not exist in f64: a clean error naming the quantity.
    let qp = Qp::new(&[1e-308], &[1e308], &[], &[]);
    assert_eq!(
        solve(&qp).unwrap_err(),
        QpError::Range {
            name: "sigma q",
            index: 0,
            value: f64::INFINITY
        }
    );
    // A right-hand side 1e616 times its row: out of range, not a wrong answer.
    let qp = Qp::new(&[1.0], &[-1.0], &[1e-308], &[1e308]);
    assert!(matches!(
        solve(&qp),
        Err(QpError::Range {
            name: "h / max |G_i|",
            index: 0,
            ..
        })
    ));
}

#[test]
fn regression_rows_whose_magnitude_overflows_are_tested_on_scaled_terms() {
    // A row's magnitude |h| + |G| (|z| + |zhat|) overflowed to inf near 1e308, and both
    // tests pass against an infinite scale. min 1/2 z^2 - 1e308 z s.t. z <= 1: the
    // violated row was never picked, z = 1e308 came back with exit 0. Correct: z = 1,
    // lambda = 1e308 - 1, active; for l = z = h / G: dq = 0, dh = 1, dG = -h / G^2 = -1.
    let qp = Qp::new(&[1.0], &[-1e308], &[1.0], &[1.0]);
    let sol = solve(&qp).unwrap();
    assert_eq!(
        (sol.z(), sol.lambda(), sol.active()),
        (&[1.0][..], &[1e308][..], &[0usize][..])
    );
    let grads = backward(&qp, &sol, &[1.0]).unwrap();
    assert_eq!(
        (grads.dq(), grads.dh(), grads.dg()),
        (&[0.0][..], &[1.0][..], &[-1.0][..])
    );
    // min 1/2 z^2 s.t. z <= -1e308: z = -1e308 and lambda = 1e308 were right, but the row
    // counted as inactive (dq = -1, dh = 0). Correct: dq = 0, dh = 1, dG = -h / G^2 = 1e308.
    let qp = Qp::new(&[1.0], &[0.0], &[1.0], &[-1e308]);
    let sol = solve(&qp).unwrap();
    assert_eq!(
        (sol.z(), sol.lambda(), sol.active()),
        (&[-1e308][..], &[1e308][..], &[0usize][..])
    );
    let grads = backward(&qp, &sol, &[1.0]).unwrap();
    assert_eq!(
        (grads.dq(), grads.dh(), grads.dg()),
        (&[0.0][..], &[1.0][..], &[1e308][..])
    );
}

#[test]
fn regression_a_violation_that_overflows_is_a_range_error_not_infeasibility() {
    // min 1/2 |z|^2 - 1e308 (z_0 + z_1) s.t. z_0 + z_1 <= 1 is feasible (z = (1/2, 1/2),
    // lambda = 1e308 - 1/2), but the violation of the unconstrained minimiser, 2e308,
    // overflows: no step length exists in f64. It was called infeasible.
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[-1e308, -1e308],
        &[1.0, 1.0],
        &[1.0],
    );
    match solve(&qp) {
        Err(QpError::Range { name, index, value }) => {
            assert_eq!(
                (name, index, value),
                ("G z - h of the violated row", 0, f64::INFINITY)
            );
        }
        other => panic!("{other:?}"),
    }
    // A tenth of it is solved.
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[-1e307, -1e307],
        &[1.0, 1.0],
        &[1.0],
    );
    let sol = solve(&qp).unwrap();
    assert!(
        sol.z().iter().all(|z| (z - 0.5).abs() < 1e-15),
        "{:?}",
        sol.z()
    );
}

#[test]
fn regression_ill_conditioned_p_is_not_called_indefinite() {
    // P = diag(1, 1e13) was "not positive definite" (pivot test relative to max P_ii).
    // min 1/2 (z_0^2 + 1e13 z_1^2) - z_0 - z_1 s.t. z_0 + z_1 <= 0.5:
    // z = (1 - lambda) (1, 1e-13) with (1 - lambda)(1 + 1e-13) = 0.5.
    let qp = Qp::new(&[1.0, 0.0, 0.0, 1e13], &[-1.0, -1.0], &[1.0, 1.0], &[0.5]);
    let sol = solve(&qp).unwrap();
    let s = 0.5 / (1.0 + 1e-13);
    assert!(rel(sol.z()[0], s) < 1e-15 && rel(sol.z()[1], s * 1e-13) < 1e-15);
    assert!(rel(sol.lambda()[0], 1.0 - s) < 1e-15);
    assert_eq!(sol.active(), &[0]);
    // Indefinite, singular and ill-conditioned P are told apart.
    let mut solver = DenseSolver::new(Settings::default()).unwrap();
    let mut out = DenseSolution::new();
    for (p, want) in [
        (
            [1.0, 2.0, 2.0, 1.0],
            QpError::NotPositiveDefinite {
                row: 1,
                pivot: -3.0,
            },
        ),
        (
            [1.0, 1.0, 1.0, 1.0],
            QpError::NotPositiveDefinite { row: 1, pivot: 0.0 },
        ),
    ] {
        let qp = DenseQp::new(&p, &[0.0, 0.0], &[], &[]).unwrap();
        assert_eq!(solver.solve(&qp, None, &mut out), Err(want));
    }
    let p = [1.0, 1.0, 1.0, 1.0 + 1e-13];
    let qp = DenseQp::new(&p, &[0.0, 0.0], &[], &[]).unwrap();
    let err = solver.solve(&qp, None, &mut out).unwrap_err();
    assert!(
        matches!(err, QpError::IllConditioned { row: 1, ratio } if rel(ratio, 1e-13) < 1e-2),
        "{err:?}"
    );
}
