//! Infeasible problems: every solver reports a typed [`QpError::Infeasible`], never a
//! panic or a NaN; the ECBF hard mode names exactly the rows (and whether the input limits)
//! of its infeasibility certificate, and the slack mode (the fallback when the hard QP is
//! infeasible) solves the same rows with the expected slacks.

mod common;

use common::{Qp, solve};
use diffqp::{
    ActiveSet, EcbfQp, Infeasibility, InputLimits, Mode, QpError, Settings, Status, solve_clarabel,
};

fn clarabel(qp: &Qp) -> Result<diffqp::DenseSolution, QpError> {
    solve_clarabel(&qp.view(), &Settings::default())
}

#[test]
fn opposite_half_spaces() {
    // z_0 <= -1 and z_0 >= 1.
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[0.0, 0.0],
        &[1.0, 0.0, -1.0, 0.0],
        &[-1.0, -1.0],
    );
    assert!(matches!(
        solve(&qp),
        Err(QpError::Infeasible(Infeasibility::Inequality(_)))
    ));
    assert_eq!(
        clarabel(&qp),
        Err(QpError::Infeasible(Infeasibility::Certificate))
    );
}

#[test]
fn zero_row_with_negative_right_hand_side() {
    // 0 z <= -1 names row 1 (row 0 is satisfied).
    let qp = Qp::new(&[1.0], &[1.0], &[1.0, 0.0], &[5.0, -1.0]);
    assert_eq!(
        solve(&qp),
        Err(QpError::Infeasible(Infeasibility::Inequality(1)))
    );
    assert!(matches!(clarabel(&qp), Err(QpError::Infeasible(_))));
}

#[test]
fn a_triangle_that_is_empty() {
    // z_0 >= 0, z_1 >= 0, z_0 + z_1 <= -1.
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[1.0, -1.0],
        &[-1.0, 0.0, 0.0, -1.0, 1.0, 1.0],
        &[0.0, 0.0, -1.0],
    );
    let err = solve(&qp).unwrap_err();
    assert!(matches!(
        err,
        QpError::Infeasible(Infeasibility::Inequality(_))
    ));
    assert!(err.to_string().contains("infeasible"));
    assert!(matches!(clarabel(&qp), Err(QpError::Infeasible(_))));
}

#[test]
fn contradictory_equalities() {
    // z_0 + z_1 = 1 and 2 z_0 + 2 z_1 = 3.
    let qp = Qp::new(&[1.0, 0.0, 0.0, 1.0], &[0.0, 0.0], &[], &[])
        .with_eq(&[1.0, 1.0, 2.0, 2.0], &[1.0, 3.0]);
    assert_eq!(
        solve(&qp),
        Err(QpError::Infeasible(Infeasibility::Equality(1)))
    );
    assert!(clarabel(&qp).is_err());
}

#[test]
fn equality_outside_an_inequality() {
    // z_0 = 2 and z_0 <= 1.
    let qp = Qp::new(&[1.0, 0.0, 0.0, 1.0], &[0.0, 0.0], &[1.0, 0.0], &[1.0])
        .with_eq(&[1.0, 0.0], &[2.0]);
    assert_eq!(
        solve(&qp),
        Err(QpError::Infeasible(Infeasibility::Inequality(0)))
    );
    assert!(matches!(clarabel(&qp), Err(QpError::Infeasible(_))));
}

#[test]
fn ecbf_hard_single_row_with_zero_gradient() {
    // a = 0, b = -1: 0 . u - 1 >= 0 is impossible; the slack fallback needs delta = 1.
    let qp = EcbfQp::new(2, 1).unwrap();
    let (u_perf, a, b) = ([0.3, -0.2], [0.0, 0.0], [-1.0]);
    let err = qp.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap_err();
    assert_eq!(err, ecbf_rows(&[0], false));
    assert_eq!(
        err.to_string(),
        "the QP is infeasible: ECBF row 0 cannot be satisfied"
    );
    let sol = qp.solve(&u_perf, &a, &b, Mode::Slack(1e3), None).unwrap();
    assert_eq!(sol.status(), Status::Optimal);
    assert_eq!(sol.u(), &u_perf);
    assert!((sol.delta().next().unwrap() - 1.0).abs() < 1e-12);
    assert!((sol.lambda()[0] - 2e3).abs() < 1e-9);
}

#[test]
fn ecbf_hard_two_obstacles_pulling_apart() {
    // u_0 >= 1 and u_0 <= -1; slack mode (zeta = 1) splits the violation symmetrically:
    // u_0 = 0, delta = (1, 1), lambda = 2 zeta delta = (2, 2).
    let qp = EcbfQp::new(2, 2).unwrap();
    let (u_perf, a, b) = ([0.0, 0.5], [1.0, 0.0, -1.0, 0.0], [-1.0, -1.0]);
    let err = qp.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap_err();
    assert_eq!(err, ecbf_rows(&[0, 1], false));
    assert_eq!(
        err.to_string(),
        "the QP is infeasible: ECBF rows [0, 1] cannot be satisfied together"
    );
    let sol = qp.solve(&u_perf, &a, &b, Mode::Slack(1.0), None).unwrap();
    assert!(sol.u()[0].abs() < 1e-14 && (sol.u()[1] - 0.5).abs() < 1e-14);
    assert!(sol.delta().all(|v| (v - 1.0).abs() < 1e-14) && sol.delta().len() == 2);
    assert!((sol.lambda()[0] - 2.0).abs() < 1e-14 && (sol.lambda()[1] - 2.0).abs() < 1e-14);
    // The warm start from the infeasible hard attempt's rows does not matter.
    let warm = diffqp::ActiveSet::from_indices(&[0]).unwrap();
    let warm_sol = qp
        .solve(&u_perf, &a, &b, Mode::Slack(1.0), Some(warm))
        .unwrap();
    assert_eq!(warm_sol, sol);
}

fn ecbf_rows(rows: &[usize], limits: bool) -> QpError {
    QpError::Infeasible(Infeasibility::EcbfRows {
        rows: ActiveSet::from_indices(rows).unwrap(),
        limits,
    })
}

#[test]
fn ecbf_hard_certificate_names_only_the_conflicting_rows() {
    // Row 0: u_0 >= 1, row 1: u_1 >= -5 (violated most by u_perf, so it enters the working
    // set first, but it takes no part in the conflict), row 2: u_0 <= -1.
    let qp = EcbfQp::new(2, 3).unwrap();
    let (u_perf, a, b) = (
        [0.0, -10.0],
        [1.0, 0.0, 0.0, 1.0, -1.0, 0.0],
        [-1.0, 5.0, -1.0],
    );
    let err = qp.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap_err();
    assert_eq!(err, ecbf_rows(&[0, 2], false));
    assert_eq!(
        err.to_string(),
        "the QP is infeasible: ECBF rows [0, 2] cannot be satisfied together"
    );
    // The same conflict among 32 rows (the other 30 harmless copies of row 1).
    let qp = EcbfQp::new(2, 32).unwrap();
    let mut a = vec![0.0; 64];
    let mut b = vec![5.0; 32];
    for j in 0..32 {
        a[2 * j + 1] = 1.0;
    }
    (a[2 * 7], a[2 * 7 + 1], b[7]) = (1.0, 0.0, -1.0);
    (a[2 * 31], a[2 * 31 + 1], b[31]) = (-1.0, 0.0, -1.0);
    let err = qp.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap_err();
    assert_eq!(err, ecbf_rows(&[7, 31], false));
}

/// Limits `|u_i| <= 1` on two inputs.
fn unit_box() -> InputLimits {
    InputLimits::new(&[-1.0, -1.0], &[1.0, 1.0]).unwrap()
}

#[test]
fn ecbf_one_row_beyond_the_limits() {
    // u_0 + u_1 >= 2.5 while u_0 + u_1 <= 2 in the box: the one-row fast path.
    let qp = EcbfQp::new(2, 1).unwrap().with_limits(unit_box()).unwrap();
    let (a, b) = ([1.0, 1.0], [-2.5]);
    let err = qp.solve(&[0.0, 0.0], &a, &b, Mode::Hard, None).unwrap_err();
    assert_eq!(err, ecbf_rows(&[0], true));
    assert_eq!(
        err.to_string(),
        "the QP is infeasible: ECBF row 0 cannot be satisfied within the input limits"
    );
    // Exactly reachable at the corner: feasible, u = (1, 1).
    let sol = qp
        .solve(&[0.0, 0.0], &a, &[-2.0], Mode::Hard, None)
        .unwrap();
    assert_eq!(sol.u(), &[1.0, 1.0]);
    // A zero row does not involve the limits.
    let err = qp
        .solve(&[0.0, 0.0], &[0.0, 0.0], &[-1.0], Mode::Hard, None)
        .unwrap_err();
    assert_eq!(err, ecbf_rows(&[0], false));
    // Slack mode is always feasible. With zeta = 64 the unlimited solution would be
    // u_i = lambda / 2 = 1.24: u stops at the corner (1, 1) and the slack takes the rest,
    // delta = 0.5, lambda = 2 zeta delta = 64, mu_upper_i = lambda - 2 u_i = 62.
    let sol = qp
        .solve(&[0.0, 0.0], &a, &b, Mode::Slack(64.0), None)
        .unwrap();
    assert_eq!(sol.u(), &[1.0, 1.0]);
    assert_eq!(sol.delta().collect::<Vec<_>>(), [0.5]);
    assert_eq!(sol.lambda(), &[64.0]);
    assert_eq!(sol.mu_upper(), &[62.0, 62.0]);
    assert_eq!(sol.mu_lower(), &[0.0, 0.0]);
    assert!(sol.active().contains(0));
    let bounds = sol.active_bounds();
    assert!(bounds.upper(0) && bounds.upper(1) && !bounds.lower(0) && bounds.len() == 2);
}

#[test]
fn ecbf_rows_with_limits_name_the_limits_only_when_involved() {
    let qp = EcbfQp::new(2, 2).unwrap().with_limits(unit_box()).unwrap();
    // Row 0: u_0 + u_1 >= 2.5 (impossible in the box), row 1: u_1 >= -0.5 (harmless).
    let err = qp
        .solve(
            &[0.0, 0.0],
            &[1.0, 1.0, 0.0, 1.0],
            &[-2.5, 0.5],
            Mode::Hard,
            None,
        )
        .unwrap_err();
    assert_eq!(err, ecbf_rows(&[0], true));
    // Row 0: u_0 >= 0.5, row 1: u_0 <= 0: a conflict without the limits, although u_perf
    // violates the limit u_1 <= 1 (which enters the working set first).
    let err = qp
        .solve(
            &[0.2, 5.0],
            &[1.0, 0.0, -1.0, 0.0],
            &[-0.5, 0.0],
            Mode::Hard,
            None,
        )
        .unwrap_err();
    assert_eq!(err, ecbf_rows(&[0, 1], false));
    assert_eq!(
        err.to_string(),
        "the QP is infeasible: ECBF rows [0, 1] cannot be satisfied together"
    );
    // Row 0: u_0 >= 0.5, row 1: u_0 + u_1 <= -1.2: together they need u_1 <= -1.7.
    let err = qp
        .solve(
            &[0.0, 0.0],
            &[1.0, 0.0, -1.0, -1.0],
            &[-0.5, -1.2],
            Mode::Hard,
            None,
        )
        .unwrap_err();
    assert_eq!(err, ecbf_rows(&[0, 1], true));
    assert_eq!(
        err.to_string(),
        "the QP is infeasible: ECBF rows [0, 1] cannot be satisfied together within the input limits"
    );
}
