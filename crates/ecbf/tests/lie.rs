//! The ellipse barrier: hand-checked values, Lie derivatives against finite differences
//! along the flow (the definition), and the Lie VJP against central finite differences
//! with respect to the state and the environment.
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{close, fd, order_env_state};
use dynamics::IntegratorChain;
use ecbf::{Barrier, Ellipse, Lie};
use proptest::prelude::*;

#[test]
fn rotation_convention_and_q() {
    // theta = pi/2: R = [[0, -1], [1, 0]], Q = R^T diag(l1, l2) R = diag(l2, l1).
    let obs = Ellipse::new([0.0, 0.0, 4.0, 1.0, std::f64::consts::FRAC_PI_2], 1).unwrap();
    let q = obs.q();
    assert!((q[0][0] - 1.0).abs() < 1e-15 && (q[1][1] - 4.0).abs() < 1e-15);
    assert!(q[0][1].abs() < 1e-15);
    // theta = pi/4, l1 = 4, l2 = 1: Q12 = (l2 - l1) s c = -1.5.
    let obs = Ellipse::new([1.0, -1.0, 4.0, 1.0, std::f64::consts::FRAC_PI_4], 1).unwrap();
    let q = obs.q();
    assert!((q[0][1] + 1.5).abs() < 1e-15 && (q[0][0] - 2.5).abs() < 1e-15);
    // On the boundary along the first axis r_1 = (c, -s), semi-axis 1/sqrt(l1) = 0.5.
    let s2 = 0.5 / 2f64.sqrt();
    assert!(obs.h_at([1.0 + s2, -1.0 - s2]).abs() < 1e-15);
    assert_eq!(obs.center(), [1.0, -1.0]);
}

#[test]
fn hand_checked_quadruple_integrator() {
    // Circle l = 1 at the origin, r = 4, w0 = (1, 0), w1 = (0, 1), w2 = (1, 1), w3 = (2, 0).
    let obs = Ellipse::new([0.0, 0.0, 1.0, 1.0, 0.3], 4).unwrap();
    let x = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 0.0];
    let lie = obs.lie(&x).unwrap();
    // h = 1 - 1; h' = 2 w0.w1 = 0; h'' = 2 w0.w2 + 2 w1.w1 = 4;
    // h''' = 2 w0.w3 + 6 w1.w2 = 4 + 6 = 10; L_f^4 h = 8 w1.w3 + 6 w2.w2 = 0 + 12.
    assert_eq!(lie.eta(), &[0.0, 0.0, 4.0, 10.0]);
    assert!((lie.lf_r - 12.0).abs() < 1e-14);
    assert_eq!(lie.lg, [2.0, 0.0]);
    let obs_m = obs.with_margin(0.01).unwrap();
    assert!((obs_m.lie(&x).unwrap().eta[0] + 0.01).abs() < 1e-15);
    assert_eq!(obs_m.lie(&x).unwrap().eta[1..4], lie.eta[1..4]);
}

fn x_at(chain: &IntegratorChain, x: &[f64], u: &[f64], s: f64) -> Vec<f64> {
    let mut out = vec![0.0; x.len()];
    chain.state_at(x, u, s, &mut out).unwrap();
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// `h^(k) = d/dt h^(k-1)` along the uncontrolled flow (`L_f^k h = L_f L_f^{k-1} h`), and
    /// `d/dt h^(r-1) = L_f^r h + L_g L_f^{r-1} h u` along the controlled flow.
    #[test]
    fn lie_derivatives_are_time_derivatives_along_the_flow(
        (r, e, x) in order_env_state(),
        u in prop::collection::vec(-2.0f64..2.0, 2),
    ) {
        let obs = Ellipse::new(e, r).unwrap();
        let chain = IntegratorChain::new(r, 2, 1.0).unwrap();
        let (s0, ds) = (0.3, 1e-5);
        let zero = [0.0, 0.0];
        let lie0 = obs.lie(&x_at(&chain, &x, &zero, s0)).unwrap();
        for k in 1..r {
            let f = |s: f64| obs.lie(&x_at(&chain, &x, &zero, s)).unwrap().eta[k - 1];
            let fd = (f(s0 + ds) - f(s0 - ds)) / (2.0 * ds);
            prop_assert!(close(lie0.eta[k], fd, 1e-6), "k {k}: {} vs {fd}", lie0.eta[k]);
        }
        let lie_u = obs.lie(&x_at(&chain, &x, &u, s0)).unwrap();
        let f = |s: f64| obs.lie(&x_at(&chain, &x, &u, s)).unwrap().eta[r - 1];
        let fd = (f(s0 + ds) - f(s0 - ds)) / (2.0 * ds);
        let h_r = lie_u.h_r([u[0], u[1]]);
        prop_assert!(close(h_r, fd, 1e-6), "h^(r): {h_r} vs {fd}");
    }

    /// `h^(k)` against the k-th central difference of `h` itself along the uncontrolled
    /// flow (step 1e-3; truncation error O(1e-6 |h^(k+2)|), hence the looser tolerance).
    #[test]
    fn eta_matches_higher_differences_of_h((r, e, x) in order_env_state()) {
        let obs = Ellipse::new(e, r).unwrap();
        let chain = IntegratorChain::new(r, 2, 1.0).unwrap();
        let (s0, ds) = (0.5, 1e-3);
        let zero = [0.0, 0.0];
        let h = |s: f64| obs.lie(&x_at(&chain, &x, &zero, s)).unwrap().eta[0];
        let eta = obs.lie(&x_at(&chain, &x, &zero, s0)).unwrap();
        for k in 1..r {
            let mut diff = 0.0;
            let mut binom = 1.0;
            for i in 0..=k {
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                diff += sign * binom * h(s0 + (k as f64 / 2.0 - i as f64) * ds);
                binom = binom * (k - i) as f64 / (i + 1) as f64;
            }
            let fdk = diff / ds.powi(k as i32);
            prop_assert!(close(eta.eta[k], fdk, 1e-3), "k {k}: {} vs {fdk}", eta.eta[k]);
        }
    }

    /// The Lie VJP against central finite differences of `<lie_bar, lie(x, e)>` in `x` and
    /// in `e`.
    #[test]
    fn lie_vjp_matches_finite_differences(
        (r, e, x) in order_env_state(),
        bar in prop::collection::vec(-1.0f64..1.0, 4 + 3),
    ) {
        let obs = Ellipse::new(e, r).unwrap();
        let mut lie_bar = Lie::zeros(r).unwrap();
        lie_bar.eta_mut().copy_from_slice(&bar[..r]);
        lie_bar.lf_r = bar[4];
        lie_bar.lg = [bar[5], bar[6]];
        let obj = |obs: &Ellipse, x: &[f64]| {
            let l = obs.lie(x).unwrap();
            (0..r).map(|k| l.eta[k] * lie_bar.eta[k]).sum::<f64>()
                + l.lf_r * lie_bar.lf_r
                + l.lg[0] * lie_bar.lg[0]
                + l.lg[1] * lie_bar.lg[1]
        };
        let mut x_bar = vec![0.1; 2 * r];
        let mut e_bar = [-0.2; 5];
        obs.lie_vjp(&x, &lie_bar, &mut x_bar, &mut e_bar).unwrap();
        for k in 0..2 * r {
            let g = fd(|xx| obj(&obs, xx), &x, k);
            prop_assert!(close(x_bar[k] - 0.1, g, 1e-6), "x[{k}]: {} vs {g}", x_bar[k] - 0.1);
        }
        for k in 0..5 {
            let g = fd(|ee| obj(&Ellipse::from_slice(ee, r).unwrap(), &x), &e, k);
            prop_assert!(close(e_bar[k] + 0.2, g, 1e-6), "e[{k}]: {} vs {g}", e_bar[k] + 0.2);
        }
    }

    /// The eta VJP (the default trait method) against finite differences.
    #[test]
    fn eta_vjp_matches_finite_differences(
        (r, e, x) in order_env_state(),
        eta_bar in prop::collection::vec(-1.0f64..1.0, 4),
    ) {
        let obs = Ellipse::new(e, r).unwrap();
        let eta_bar = &eta_bar[..r];
        let obj = |obs: &Ellipse, x: &[f64]| {
            let eta = obs.eta(x).unwrap();
            (0..r).map(|k| eta[k] * eta_bar[k]).sum::<f64>()
        };
        let mut x_bar = vec![0.0; 2 * r];
        let mut e_bar = [0.0; 5];
        obs.eta_vjp(&x, eta_bar, &mut x_bar, &mut e_bar).unwrap();
        for k in 0..2 * r {
            let g = fd(|xx| obj(&obs, xx), &x, k);
            prop_assert!(close(x_bar[k], g, 1e-6), "x[{k}]: {} vs {g}", x_bar[k]);
        }
        for k in 0..5 {
            let g = fd(|ee| obj(&Ellipse::from_slice(ee, r).unwrap(), &x), &e, k);
            prop_assert!(close(e_bar[k], g, 1e-6), "e[{k}]: {} vs {g}", e_bar[k]);
        }
    }
}
