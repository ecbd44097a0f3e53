//! Feasible problems with hand-computed solutions: status, values, multipliers, gradients,
//! warm starts and agreement with clarabel.

mod common;

use common::{Qp, backward, kkt_violation, solve, solve_warm};
use diffqp::{
    DenseGrads, DenseSolution, DenseSolver, EcbfQp, Mode, Settings, Status, solve_clarabel,
};

fn assert_close(got: &[f64], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() <= tol, "{got:?} vs {want:?}");
    }
}

/// Projection of (2, -3) onto the box [-1, 1]^2: rows z0 <= 1, z1 <= 1, -z0 <= 1, -z1 <= 1.
fn box_projection() -> Qp {
    Qp::new(
        &[1.0, 0.0, 0.0, 1.0],
        &[-2.0, 3.0],
        &[1.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0, -1.0],
        &[1.0, 1.0, 1.0, 1.0],
    )
}

#[test]
fn box_projection_is_clipped_with_the_right_multipliers() {
    let qp = box_projection();
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.status(), Status::Optimal);
    assert_close(sol.z(), &[1.0, -1.0], 1e-14);
    // z - (2, -3) + G^T lambda = 0  ->  lambda_0 = 1, lambda_3 = 2.
    assert_close(sol.lambda(), &[1.0, 0.0, 0.0, 2.0], 1e-14);
    assert_eq!(sol.active(), &[0, 3]);
    assert!(kkt_violation(&qp, sol.z(), sol.lambda(), sol.nu()) < 1e-15);
}

#[test]
fn box_projection_gradients_match_hand_derivation() {
    // l = z_0 = (h_0 - G_01 z_1) / G_00 on this piece: dl/dh_0 = 1, dl/dG_00 = -z_0 = -1,
    // dl/dG_01 = -z_1 = 1; z_0 does not depend on q or P (both coordinates are clipped).
    let qp = box_projection();
    let sol = solve(&qp).unwrap();
    let grads = backward(&qp, &sol, &[1.0, 0.0]).unwrap();
    assert_close(grads.dh(), &[1.0, 0.0, 0.0, 0.0], 1e-14);
    assert_close(grads.dq(), &[0.0, 0.0], 1e-14);
    assert_close(grads.dp(), &[0.0; 4], 1e-14);
    assert_close(
        grads.dg(),
        &[-1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        1e-14,
    );
}

#[test]
fn inactive_constraints_leave_the_unconstrained_minimiser() {
    let qp = Qp::new(&[2.0, 0.0, 0.0, 4.0], &[-2.0, 4.0], &[1.0, 1.0], &[10.0]);
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.status(), Status::Optimal);
    assert_close(sol.z(), &[1.0, -1.0], 1e-14);
    assert_close(sol.lambda(), &[0.0], 0.0);
    assert!(sol.active().is_empty());
    // Unconstrained: z = -P^{-1} q, dl/dq = -P^{-1} z_bar, dl/dh = 0.
    let grads = backward(&qp, &sol, &[1.0, 1.0]).unwrap();
    assert_close(grads.dq(), &[-0.5, -0.25], 1e-14);
    assert_close(grads.dh(), &[0.0], 0.0);
    // dP = 1/2 (d_z z^T + z d_z^T) with d_z = (-0.5, -0.25), z = (1, -1).
    assert_close(grads.dp(), &[-0.5, 0.125, 0.125, 0.25], 1e-14);
}

#[test]
fn coupled_hessian_with_one_active_row() {
    // P = [[2, 1], [1, 2]], q = (-1, -1), z_0 >= 0.5 written as -z_0 <= -0.5:
    // z = (0.5, 0.25), lambda = 0.25.
    let qp = Qp::new(&[2.0, 1.0, 1.0, 2.0], &[-1.0, -1.0], &[-1.0, 0.0], &[-0.5]);
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.status(), Status::Optimal);
    assert_close(sol.z(), &[0.5, 0.25], 1e-14);
    assert_close(sol.lambda(), &[0.25], 1e-14);
    assert_eq!(sol.active(), &[0]);
    // l = z_1 = (1 - z_0) / 2 = (1 + h_0) / 2 on this piece: dl/dh_0 = 1/2.
    let grads = backward(&qp, &sol, &[0.0, 1.0]).unwrap();
    assert_close(grads.dh(), &[0.5], 1e-14);
}

#[test]
fn equality_and_inequality_rows_together() {
    // min 1/2 |z|^2 s.t. z_0 + z_1 + z_2 = 3, z_0 <= 0.5:
    // z = (0.5, 1.25, 1.25), nu = -1.25, lambda = 0.75.
    let qp = Qp::new(
        &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        &[0.0, 0.0, 0.0],
        &[1.0, 0.0, 0.0],
        &[0.5],
    )
    .with_eq(&[1.0, 1.0, 1.0], &[3.0]);
    let sol = solve(&qp).unwrap();
    assert_eq!(sol.status(), Status::Optimal);
    assert_close(sol.z(), &[0.5, 1.25, 1.25], 1e-14);
    assert_close(sol.nu(), &[-1.25], 1e-14);
    assert_close(sol.lambda(), &[0.75], 1e-14);
    // l = z_1 = (b - h) / 2: dl/db = 1/2, dl/dh = -1/2.
    let grads = backward(&qp, &sol, &[0.0, 1.0, 0.0]).unwrap();
    assert_close(grads.db(), &[0.5], 1e-14);
    assert_close(grads.dh(), &[-0.5], 1e-14);
    let cl = solve_clarabel(&qp.view(), &Settings::default()).unwrap();
    assert_close(cl.z(), sol.z(), 1e-7);
    assert_close(cl.nu(), sol.nu(), 1e-7);
    assert_close(cl.lambda(), sol.lambda(), 1e-7);
}

#[test]
fn redundant_consistent_equalities_are_accepted() {
    // z_0 + z_1 = 1 twice (the second scaled): the duplicate gets nu = 0.
    let qp = Qp::new(&[1.0, 0.0, 0.0, 1.0], &[0.0, 0.0], &[], &[])
        .with_eq(&[1.0, 1.0, 2.0, 2.0], &[1.0, 2.0]);
    let sol = solve(&qp).unwrap();
    assert_close(sol.z(), &[0.5, 0.5], 1e-14);
    assert_close(sol.nu(), &[-0.5, 0.0], 1e-14);
    let grads = backward(&qp, &sol, &[1.0, 0.0]).unwrap();
    assert!(grads.db().iter().all(|v| v.is_finite()));
    // Moving both right-hand sides consistently (b_0 + t, b_1 + 2 t) moves z_0 by t / 2.
    assert!((grads.db()[0] + 2.0 * grads.db()[1] - 0.5).abs() < 1e-14);
}

#[test]
fn warm_start_reaches_the_same_solution() {
    let qp = box_projection();
    let cold = solve(&qp).unwrap();
    for warm in [&[0usize, 3][..], &[1, 2], &[0, 1, 2, 3], &[3, 3, 0]] {
        let sol = solve_warm(&qp, Some(warm)).unwrap();
        assert_close(sol.z(), cold.z(), 1e-14);
        assert_close(sol.lambda(), cold.lambda(), 1e-14);
        assert_eq!(sol.active(), cold.active());
    }
    // The exact active set needs no add/drop step at all.
    assert_eq!(solve_warm(&qp, Some(&[0, 3])).unwrap().iterations(), 0);
    assert!(cold.iterations() >= 2);
}

#[test]
fn clarabel_agrees_on_the_fixtures() {
    for qp in [
        box_projection(),
        Qp::new(&[2.0, 1.0, 1.0, 2.0], &[-1.0, -1.0], &[-1.0, 0.0], &[-0.5]),
    ] {
        let exact = solve(&qp).unwrap();
        let cl = solve_clarabel(&qp.view(), &Settings::default()).unwrap();
        assert_eq!(cl.status(), Status::Optimal);
        assert_close(cl.z(), exact.z(), 1e-7);
        assert_close(cl.lambda(), exact.lambda(), 1e-7);
        assert_eq!(cl.active(), exact.active());
    }
}

#[test]
fn ecbf_single_row_slack_closed_form() {
    // u_perf = (1, 0), constraint -u_0 + 0.5 + delta >= 0, zeta = 1:
    // r = -0.5, M = 1/2 + 1/2, lambda = 0.5, u = (0.75, 0), delta = 0.25.
    let qp = EcbfQp::new(2, 1).unwrap();
    let sol = qp
        .solve(&[1.0, 0.0], &[-1.0, 0.0], &[0.5], Mode::Slack(1.0), None)
        .unwrap();
    assert_eq!(sol.status(), Status::Optimal);
    assert_close(sol.u(), &[0.75, 0.0], 1e-15);
    assert_close(sol.delta(), &[0.25], 1e-15);
    assert_close(sol.lambda(), &[0.5], 1e-15);
    assert!(sol.active().contains(0));
    assert!((sol.objective(&[1.0, 0.0]) - 0.125).abs() < 1e-15);
    // u_0 = u_perf_0 - lambda/2 with lambda = u_perf_0 - b: du_0/du_perf_0 = 1/2,
    // du_0/du_perf_1 = 0, du_0/db = 1/2.
    let (mut up_bar, mut a_bar, mut b_bar) = ([0.0; 2], [0.0; 2], [0.0; 1]);
    qp.backward(&sol, &[-1.0, 0.0], &[1.0, 0.0], &[0.0], &mut up_bar, &mut a_bar, &mut b_bar)
        .unwrap();
    assert_close(&up_bar, &[0.5, 0.0], 1e-15);
    assert_close(&b_bar, &[0.5], 1e-15);
}

#[test]
fn ecbf_two_hard_rows_meet_at_a_corner() {
    // u_perf = (1, 1), u_0 <= 0 and u_1 <= 0: u = 0, u = u_perf + A^T lambda / 2 -> lambda = 2.
    let qp = EcbfQp::new(2, 2).unwrap();
    let sol = qp
        .solve(&[1.0, 1.0], &[-1.0, 0.0, 0.0, -1.0], &[0.0, 0.0], Mode::Hard, None)
        .unwrap();
    assert_eq!(sol.status(), Status::Optimal);
    assert_close(sol.u(), &[0.0, 0.0], 1e-15);
    assert_close(sol.lambda(), &[2.0, 2.0], 1e-15);
    assert_close(sol.delta(), &[0.0, 0.0], 0.0);
    assert_eq!(sol.active().iter().collect::<Vec<_>>(), vec![0, 1]);
    // Slack mode, zeta = 1: each row separately minimises (u - 1)^2 + delta^2 s.t.
    // -u + delta >= 0, so u = delta = 1/2 and lambda = 2 zeta delta = 1.
    let slack = qp
        .solve(&[1.0, 1.0], &[-1.0, 0.0, 0.0, -1.0], &[0.0, 0.0], Mode::Slack(1.0), None)
        .unwrap();
    assert_close(slack.u(), &[0.5, 0.5], 1e-15);
    assert_close(slack.delta(), &[0.5, 0.5], 1e-15);
    assert_close(slack.lambda(), &[1.0, 1.0], 1e-15);
}

#[test]
fn ecbf_without_rows_returns_u_perf() {
    let qp = EcbfQp::new(3, 4).unwrap();
    let sol = qp.solve(&[1.0, -2.0, 3.0], &[], &[], Mode::Hard, None).unwrap();
    assert_eq!(sol.u(), &[1.0, -2.0, 3.0]);
    assert!(sol.active().is_empty() && sol.lambda().is_empty());
    let mut up_bar = [0.0; 3];
    qp.backward(&sol, &[], &[1.0, 2.0, 3.0], &[], &mut up_bar, &mut [], &mut [])
        .unwrap();
    assert_eq!(up_bar, [1.0, 2.0, 3.0]);
}

#[test]
fn backward_never_reuses_a_stale_factorisation() {
    // Solve one problem, then differentiate another of the same shape with the same
    // solver: the result must be the other problem's gradient, not the cached one's.
    let first = box_projection();
    let second = Qp::new(
        &[2.0, 1.0, 1.0, 2.0],
        &[-2.0, 3.0],
        &first.g,
        &[1.0, 1.0, 1.0, 1.0],
    );
    let mut solver = DenseSolver::new(Settings::default()).unwrap();
    let mut sol_first = DenseSolution::new();
    solver.solve(&first.view(), None, &mut sol_first).unwrap();
    let sol_second = solve(&second).unwrap();
    assert_eq!(sol_second.active(), sol_first.active());
    let z_bar = [0.3, -0.8];
    let mut grads = DenseGrads::new();
    solver.backward(&second.view(), &sol_second, &z_bar, &mut grads).unwrap();
    let scratch = backward(&second, &sol_second, &z_bar).unwrap();
    assert_eq!(grads, scratch);
    // And the reused factorisation on the problem it belongs to agrees with the scratch
    // adjoint.
    solver.backward(&first.view(), &sol_first, &z_bar, &mut grads).unwrap();
    let scratch = backward(&first, &sol_first, &z_bar).unwrap();
    for (a, b) in grads.dg().iter().zip(scratch.dg()) {
        assert!((a - b).abs() < 1e-14);
    }
}
