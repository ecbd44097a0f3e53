//! Infeasible problems: every solver reports a typed [`QpError::Infeasible`], never a
//! panic or a NaN, and the ECBF slack mode (the fallback of DESIGN 2.5) solves the same
//! rows with the expected slacks.

mod common;

use common::{Qp, solve};
use diffqp::{EcbfQp, Infeasibility, Mode, QpError, Settings, Status, solve_clarabel};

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
    assert_eq!(
        qp.solve(&u_perf, &a, &b, Mode::Hard, None),
        Err(QpError::Infeasible(Infeasibility::Inequality(0)))
    );
    let sol = qp.solve(&u_perf, &a, &b, Mode::Slack(1e3), None).unwrap();
    assert_eq!(sol.status(), Status::Optimal);
    assert_eq!(sol.u(), &u_perf);
    assert!((sol.delta()[0] - 1.0).abs() < 1e-12);
    assert!((sol.lambda()[0] - 2e3).abs() < 1e-9);
}

#[test]
fn ecbf_hard_two_obstacles_pulling_apart() {
    // u_0 >= 1 and u_0 <= -1; slack mode (zeta = 1) splits the violation symmetrically:
    // u_0 = 0, delta = (1, 1), lambda = 2 zeta delta = (2, 2).
    let qp = EcbfQp::new(2, 2).unwrap();
    let (u_perf, a, b) = ([0.0, 0.5], [1.0, 0.0, -1.0, 0.0], [-1.0, -1.0]);
    let err = qp.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap_err();
    assert!(matches!(
        err,
        QpError::Infeasible(Infeasibility::Inequality(_))
    ));
    assert!(err.to_string().contains("infeasible"));
    let sol = qp.solve(&u_perf, &a, &b, Mode::Slack(1.0), None).unwrap();
    assert!(sol.u()[0].abs() < 1e-14 && (sol.u()[1] - 0.5).abs() < 1e-14);
    assert!((sol.delta()[0] - 1.0).abs() < 1e-14 && (sol.delta()[1] - 1.0).abs() < 1e-14);
    assert!((sol.lambda()[0] - 2.0).abs() < 1e-14 && (sol.lambda()[1] - 2.0).abs() < 1e-14);
    // The warm start from the infeasible hard attempt's rows does not matter.
    let warm = diffqp::ActiveSet::from_indices(&[0]).unwrap();
    let warm_sol = qp
        .solve(&u_perf, &a, &b, Mode::Slack(1.0), Some(warm))
        .unwrap();
    assert_eq!(warm_sol, sol);
}
