//! The ECBF constraint row: its identity with `v_r`, its VJP against central finite
//! differences (state, poles, environment), and forward invariance of the safe set under a
//! fine-step simulation that enforces the row.
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{close, env, fd, order_env_state};
use dynamics::IntegratorChain;
use ecbf::{
    Barrier, ConstraintRow, Ellipse, constraint_row, constraint_row_vjp, sequential_poles, v,
};
use proptest::prelude::*;

fn poles(r: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(0.1f64..6.0, r)
}

/// The row evaluated at a single point (for finite differences).
fn row_of(e: &[f64], r: usize, x: &[f64], p: &[f64]) -> ConstraintRow {
    constraint_row(&Ellipse::from_slice(e, r).unwrap(), x, p).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// `a u + b = v_r(x, u)`: the row is the ECBF condition.
    #[test]
    fn row_is_v_r(
        (r, e, x) in order_env_state(),
        p in poles(4),
        u in prop::collection::vec(-2.0f64..2.0, 2),
    ) {
        let obs = Ellipse::new(e, r).unwrap();
        let p = &p[..r];
        let row = constraint_row(&obs, &x, p).unwrap();
        let lie = obs.lie(&x).unwrap();
        prop_assert_eq!(row.a, lie.lg);
        let mut derivs = lie.eta()[..r].to_vec();
        derivs.push(lie.h_r([u[0], u[1]]));
        let vr = v(r, &derivs, p).unwrap();
        let lhs = row.a[0] * u[0] + row.a[1] * u[1] + row.b;
        prop_assert!(close(lhs, vr, 1e-10), "{lhs} vs {vr}");
    }

    /// The row VJP against central finite differences of `a_bar . a + b_bar b` in `x`, `p`
    /// and `e`.
    #[test]
    fn row_vjp_matches_finite_differences(
        (r, e, x) in order_env_state(),
        p in poles(4),
        bar in prop::collection::vec(-1.0f64..1.0, 3),
    ) {
        let obs = Ellipse::new(e, r).unwrap();
        let p = &p[..r];
        let row_bar = ConstraintRow { a: [bar[0], bar[1]], b: bar[2] };
        let obj = |row: ConstraintRow| row.a[0] * bar[0] + row.a[1] * bar[1] + row.b * bar[2];
        let mut x_bar = vec![0.1; 2 * r];
        let mut p_bar = vec![0.2; r];
        let mut e_bar = [0.3; 5];
        constraint_row_vjp(&obs, &x, p, &row_bar, &mut x_bar, &mut p_bar, &mut e_bar).unwrap();
        for k in 0..2 * r {
            let g = fd(|xx| obj(row_of(&e, r, xx, p)), &x, k);
            prop_assert!(close(x_bar[k] - 0.1, g, 1e-6), "x[{k}]: {} vs {g}", x_bar[k] - 0.1);
        }
        for k in 0..r {
            let g = fd(|pp| obj(row_of(&e, r, &x, pp)), p, k);
            prop_assert!(close(p_bar[k] - 0.2, g, 1e-6), "p[{k}]: {} vs {g}", p_bar[k] - 0.2);
        }
        for k in 0..5 {
            let g = fd(|ee| obj(row_of(ee, r, &x, p)), &e, k);
            prop_assert!(close(e_bar[k] - 0.3, g, 1e-6), "e[{k}]: {} vs {g}", e_bar[k] - 0.3);
        }
    }
}

/// The row functions accept any barrier behind the trait, including a trait object.
#[test]
fn row_through_a_trait_object() {
    let obs = Ellipse::new([0.2, -0.1, 5.0, 7.0, 0.3], 3).unwrap();
    let dyn_obs: &dyn Barrier = &obs;
    let x = [1.0, 0.5, -0.3, 0.2, 0.1, 0.0];
    let p = [1.0, 2.0, 3.0];
    assert_eq!(
        constraint_row(dyn_obs, &x, &p).unwrap(),
        constraint_row(&obs, &x, &p).unwrap()
    );
    assert_eq!(dyn_obs.num_params(), 5);
    assert_eq!(dyn_obs.state_dim(), 6);
}

/// Simulation step of the forward-invariance tests.
const SIM_DT: f64 = 1e-3;
/// Horizon of the random forward-invariance cases.
const SECONDS: f64 = 4.0;
/// Allowed dip below zero of the continuous-time `h`: the sampled-data error of the input
/// held over `SIM_DT` (the ECBF condition is enforced at the samples only). Measured when
/// the test was written: no case dipped at all (smallest continuous-time `h` over the 256
/// random cases about +2e-7), so this leaves room for other seeds, not for wrong math.
const INVARIANCE_TOL: f64 = 1e-6;

/// Simulates `T` seconds of the chain under `u = u_nom + max(0, -(a u_nom + b)) a / |a|^2`
/// (the closed-form projection onto the single ECBF constraint), with `u_nom` an LQR that
/// drives the robot to the obstacle centre. Returns the minimum of `h` over continuous
/// time (exact intersample minimum of every step) and the number of steps on which the
/// filter changed the nominal input.
/// With `p = None` the filter is off (the nominal closed loop).
fn simulate(obs: &Ellipse, x0: &[f64], p: Option<&[f64]>, seconds: f64) -> (f64, usize) {
    let r = obs.order();
    let chain = IntegratorChain::new(r, 2, SIM_DT).unwrap();
    let lqr = chain.lqr_identity().unwrap();
    let mut goal = vec![0.0; 2 * r];
    goal[..2].copy_from_slice(&obs.center());
    let mut x = x0.to_vec();
    let mut x_next = vec![0.0; 2 * r];
    let mut h_min = f64::INFINITY;
    let mut active = 0;
    for _ in 0..(seconds / SIM_DT) as usize {
        let mut u = [0.0; 2];
        lqr.feedback(&x, &goal, &mut u).unwrap();
        if let Some(p) = p {
            let row = constraint_row(obs, &x, p).unwrap();
            let slack = row.a[0] * u[0] + row.a[1] * u[1] + row.b;
            if slack < 0.0 {
                let a2 = row.a[0] * row.a[0] + row.a[1] * row.a[1];
                u[0] -= slack / a2 * row.a[0];
                u[1] -= slack / a2 * row.a[1];
                active += 1;
            }
        }
        h_min = h_min.min(obs.intersample_min(&chain, &x, &u).unwrap().h_min);
        chain.step(&x, &u, &mut x_next).unwrap();
        std::mem::swap(&mut x, &mut x_next);
    }
    (h_min, active)
}

/// A start at `h(x_0) = h0` in the direction `angle` from the centre.
fn start(obs: &Ellipse, angle: f64, h0: f64, rest: &[f64]) -> Vec<f64> {
    let r = obs.order();
    let c = obs.center();
    let q = obs.q();
    let d = [angle.cos(), angle.sin()];
    let dqd = d[0] * (q[0][0] * d[0] + q[0][1] * d[1]) + d[1] * (q[1][0] * d[0] + q[1][1] * d[1]);
    let rad = ((1.0 + h0) / dqd).sqrt();
    let mut x0 = vec![c[0] + rad * d[0], c[1] + rad * d[1]];
    x0.extend_from_slice(&rest[..2 * r - 2]);
    x0
}

#[test]
fn forward_invariance_hand_picked_quadruple_integrator() {
    // Start at rest (every bound is eps), slow poles: the LQR pulls the robot into the
    // obstacle and the filter has to hold it on the boundary.
    let obs = Ellipse::new([0.0, 0.0, 6.0, 4.0, 0.4], 4).unwrap();
    let x0 = start(&obs, std::f64::consts::PI, 1.0, &[0.0; 6]);
    let eta0 = obs.eta(&x0).unwrap();
    let (p, b) = sequential_poles(&eta0[..4], 0.1, |_, b| b + 1.9).unwrap();
    assert_eq!(&b[..4], &[0.1; 4]);
    let (h_min, active) = simulate(&obs, &x0, Some(&p[..4]), 8.0);
    assert!(
        active > 100,
        "the filter must engage: {active} active steps"
    );
    assert!(h_min >= -INVARIANCE_TOL, "h_min {h_min}");
    // The robot is pressed against the obstacle: it does get close.
    assert!(h_min < 0.05, "h_min {h_min}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// For random valid `(e, x_0, p)` (`p_i = b_i + offset`), the continuous-time `h` never
    /// drops below `-INVARIANCE_TOL` while an LQR pulls the robot into the obstacle.
    #[test]
    fn forward_invariance(
        r in 1usize..=4,
        e in env(),
        angle in 0.0f64..std::f64::consts::TAU,
        h0 in 0.05f64..1.5,
        rest in prop::collection::vec(-0.5f64..0.5, 6),
        offsets in prop::collection::vec(0.0f64..3.0, 4),
    ) {
        let obs = Ellipse::new(e, r).unwrap();
        let x0 = start(&obs, angle, h0, &rest);
        let eta0 = obs.eta(&x0).unwrap();
        let (p, b) = sequential_poles(&eta0[..r], 0.1, |i, b| b + offsets[i - 1]).unwrap();
        // Keep dt p_i small: the guarantee is for continuous time.
        prop_assume!(b[..r].iter().all(|&bi| bi < 40.0));
        // Only cases where the unfiltered closed loop does enter the obstacle test anything.
        prop_assume!(simulate(&obs, &x0, None, SECONDS).0 < 0.0);
        let (h_min, active) = simulate(&obs, &x0, Some(&p[..r]), SECONDS);
        prop_assert!(active > 0);
        prop_assert!(h_min >= -INVARIANCE_TOL, "h_min {h_min}");
    }
}
