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
    assert_close(&sol.delta().collect::<Vec<_>>(), &[0.25], 1e-15);
    assert_close(sol.lambda(), &[0.5], 1e-15);
    assert!(sol.active().contains(0));
    assert!((sol.objective(&[1.0, 0.0]) - 0.125).abs() < 1e-15);
    // u_0 = u_perf_0 - lambda/2 with lambda = u_perf_0 - b: du_0/du_perf_0 = 1/2,
    // du_0/du_perf_1 = 0, du_0/db = 1/2.
    let (mut up_bar, mut a_bar, mut b_bar) = ([0.0; 2], [0.0; 2], [0.0; 1]);
    qp.backward(
        &sol,
        &[-1.0, 0.0],
        &[1.0, 0.0],
        &[0.0],
        &mut up_bar,
        &mut a_bar,
        &mut b_bar,
    )
    .unwrap();
    assert_close(&up_bar, &[0.5, 0.0], 1e-15);
    assert_close(&b_bar, &[0.5], 1e-15);
}

#[test]
fn ecbf_two_hard_rows_meet_at_a_corner() {
    // u_perf = (1, 1), u_0 <= 0 and u_1 <= 0: u = 0, u = u_perf + A^T lambda / 2 -> lambda = 2.
    let qp = EcbfQp::new(2, 2).unwrap();
    let sol = qp
        .solve(
            &[1.0, 1.0],
            &[-1.0, 0.0, 0.0, -1.0],
            &[0.0, 0.0],
            Mode::Hard,
            None,
        )
        .unwrap();
    assert_eq!(sol.status(), Status::Optimal);
    assert_close(sol.u(), &[0.0, 0.0], 1e-15);
    assert_close(sol.lambda(), &[2.0, 2.0], 1e-15);
    assert_close(&sol.delta().collect::<Vec<_>>(), &[0.0, 0.0], 0.0);
    assert_eq!(sol.active().iter().collect::<Vec<_>>(), vec![0, 1]);
    // Slack mode, zeta = 1: each row separately minimises (u - 1)^2 + delta^2 s.t.
    // -u + delta >= 0, so u = delta = 1/2 and lambda = 2 zeta delta = 1.
    let slack = qp
        .solve(
            &[1.0, 1.0],
            &[-1.0, 0.0, 0.0, -1.0],
            &[0.0, 0.0],
            Mode::Slack(1.0),
            None,
        )
        .unwrap();
    assert_close(slack.u(), &[0.5, 0.5], 1e-15);
    assert_close(&slack.delta().collect::<Vec<_>>(), &[0.5, 0.5], 1e-15);
    assert_close(slack.lambda(), &[1.0, 1.0], 1e-15);
}

#[test]
fn ecbf_without_rows_returns_u_perf() {
    let qp = EcbfQp::new(3, 4).unwrap();
    let sol = qp
        .solve(&[1.0, -2.0, 3.0], &[], &[], Mode::Hard, None)
        .unwrap();
    assert_eq!(sol.u(), &[1.0, -2.0, 3.0]);
    assert!(sol.active().is_empty() && sol.lambda().is_empty());
    let mut up_bar = [0.0; 3];
    qp.backward(
        &sol,
        &[],
        &[1.0, 2.0, 3.0],
        &[],
        &mut up_bar,
        &mut [],
        &mut [],
    )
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
    solver
        .backward(&second.view(), &sol_second, &z_bar, &mut grads)
        .unwrap();
    let scratch = backward(&second, &sol_second, &z_bar).unwrap();
    assert_eq!(grads, scratch);
    // And the reused factorisation on the problem it belongs to agrees with the scratch
    // adjoint.
    solver
        .backward(&first.view(), &sol_first, &z_bar, &mut grads)
        .unwrap();
    let scratch = backward(&first, &sol_first, &z_bar).unwrap();
    for (a, b) in grads.dg().iter().zip(scratch.dg()) {
        assert!((a - b).abs() < 1e-14);
    }
}

/// Regression: on this problem (from the random property test) clarabel with its default
/// equilibration stalls at the iteration limit; the adapter retries without it.
#[test]
fn clarabel_equilibration_stall_is_retried() {
    let qp = Qp::new(
        &[
            2.636373518476082,
            -2.012875103850525,
            -0.26691285463121195,
            -0.20882272376694377,
            -0.06066239885080682,
            0.0,
            0.7271089348226998,
            0.0,
            0.0,
            -2.012875103850525,
            2.9904452882206116,
            -0.20639902943268323,
            -0.1524900436769832,
            -0.16925069560384132,
            0.0,
            -0.5854843694216789,
            0.0,
            -0.9187773210255936,
            -0.26691285463121195,
            -0.20639902943268323,
            2.711498771018396,
            0.024423263184879862,
            -1.0636841672292277,
            0.0,
            0.0,
            0.0,
            0.33336050933950967,
            -0.20882272376694377,
            -0.1524900436769832,
            0.024423263184879862,
            2.2459222196841258,
            -1.0259706341412227,
            0.2794754555191167,
            0.38719928295576367,
            0.0,
            0.0,
            -0.06066239885080682,
            -0.16925069560384132,
            -1.0636841672292277,
            -1.0259706341412227,
            2.344001797239398,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.2794754555191167,
            0.0,
            0.5053593042077852,
            0.0,
            0.0,
            0.0,
            0.7271089348226998,
            -0.5854843694216789,
            0.0,
            0.38719928295576367,
            0.0,
            0.0,
            0.7880722494597359,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.05,
            0.0,
            0.0,
            -0.9187773210255936,
            0.33336050933950967,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.9972977034383735,
        ],
        &[
            0.33976835967921726,
            -1.690314274884345,
            4.6247941561648975,
            -0.7957367327773552,
            -1.2070062691367436,
            0.34941595607883313,
            0.8265753594443443,
            -1.2552995266016422,
            -1.6661592005866641,
        ],
        &[
            0.0,
            0.7568664116249219,
            0.44883448721656527,
            0.0,
            -0.3108948625658086,
            0.9800964601310703,
            0.0,
            0.0,
            -0.05604236998655804,
            0.0,
            0.44402550109919814,
            -0.8843586175228763,
            0.0,
            0.5452179615051986,
            0.3158757325762179,
            0.0,
            -0.929919493712738,
            0.0,
            -0.34073764180443816,
            0.0,
            -0.984500120448045,
            0.5323523192228178,
            0.6740575136477757,
            0.0,
            -0.6439997916687729,
            0.9652422499965594,
            -0.6147961584736787,
            0.0,
            0.0,
            -0.9350657786976154,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.6917591717563184,
            0.16010094444921127,
            0.0,
            -0.75075445395893,
            -0.5742213384773186,
            -0.85762227910896,
            0.0,
            0.6338990661233024,
            0.0,
            0.5066622545842917,
            -0.7289154475782689,
            -0.24017917490605908,
            0.519046000309877,
            -0.6232117254476914,
            0.9456348135895165,
            0.7860231592541191,
            0.7249627295648448,
            0.38488288800355897,
            0.12381310457403893,
            -0.3579728598766756,
            0.4736975464214584,
            -0.35379302541574104,
            0.029380048155164283,
            -0.7658167487681324,
            0.07950587460968248,
            0.04199764531226444,
            -0.697348336927406,
            -0.046631781370405405,
            -0.7135186257906044,
            0.16367906825850348,
            0.3917053996773483,
            0.28857907886503403,
            0.5973970075221712,
            0.0,
            0.3870997612884311,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            -0.4126274866046562,
            -0.7752338057932725,
            0.5949218945057821,
            0.0,
            0.0,
            0.7931892881272858,
            0.6676783760994103,
            0.0,
            0.0,
            0.9426818992119956,
            0.7561283409090653,
            0.0,
            0.294654081930939,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
            -0.8926116026753615,
            0.0,
        ],
        &[
            -0.4243145499885604,
            0.7688141460163731,
            0.48154853464563574,
            0.9128962435309181,
            0.24677102513394364,
            1.0750791908893933,
            0.3367730676419885,
            0.8559835960062038,
            1.4777041507074617,
            -0.4010415540559011,
            1.228709742159922,
        ],
    )
    .with_eq(
        &[
            0.8774858531035862,
            0.25591800141297144,
            -0.1307240805034138,
            0.3321938945828964,
            -0.2855546130025634,
            -0.051497336659018164,
            -0.915516628279882,
            0.5238400640494193,
            -0.10322514871063798,
        ],
        &[0.05079512171040641],
    );
    let exact = solve(&qp).unwrap();
    let cl = solve_clarabel(&qp.view(), &Settings::default()).unwrap();
    assert_close(cl.z(), exact.z(), 1e-7);
    assert!(kkt_violation(&qp, exact.z(), exact.lambda(), exact.nu()) < 1e-12);
}
