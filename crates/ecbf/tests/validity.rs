//! The `v_i` family and the sequential validity bounds: hand-checked values, the margin
//! property, the kink convention, and the bound VJP against central finite differences
//! (directly in `eta0` and `p`, and composed with the Lie VJPs in `x_0` and the ellipse's
//! parameters).
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{arr, close, fd_step};
use dynamics::IntegratorChain;
use ecbf::{
    Ellipse, Lie, MAX_ORDER, lie, lie_vjp_theta, lie_vjp_x, sequential_poles, v, v_dot,
    validity_bound, validity_bound_vjp,
};
use proptest::prelude::*;

/// Fourth-order central difference with a small step: the validity bounds are steep near
/// `v_(i-1) -> 0`, where a larger step would cross into `v_(i-1) <= 0`.
fn fd<F: FnMut(&[f64]) -> f64>(f: F, x: &[f64], k: usize) -> f64 {
    fd_step(f, x, k, 2e-6)
}

const EPS: f64 = 0.1;

/// Largest bound admitted in the random cases. Beyond it `v_i(x_0)` is an increasingly
/// ill-conditioned cancellation (each level amplifies relative errors by about
/// `p_i / (p_i - b_i + eps)`), which is a property of the math, not of the code.
const MAX_BOUND: f64 = 100.0;

/// `(eta0, offsets)`: `h > 0`, random higher derivatives, pole offsets above the bounds.
fn eta0_and_offsets() -> impl Strategy<Value = (Vec<f64>, Vec<f64>)> {
    (1usize..=4).prop_flat_map(|r| {
        (
            (0.2f64..3.0, prop::collection::vec(-2.0f64..2.0, r - 1)).prop_map(|(h, rest)| {
                let mut eta = vec![h];
                eta.extend(rest);
                eta
            }),
            prop::collection::vec(0.05f64..3.0, r),
        )
    })
}

/// Poles `p_i = b_i + offset_i`, or `None` when a bound exceeds [`MAX_BOUND`].
fn poles_above_bounds(eta0: &[f64], offsets: &[f64]) -> Option<Vec<f64>> {
    let (p, b) = sequential_poles(eta0, EPS, |i, b| b + offsets[i - 1]).unwrap();
    let r = eta0.len();
    (b[..r].iter().all(|&bi| bi <= MAX_BOUND)).then(|| p[..r].to_vec())
}

#[test]
fn hand_checked_bounds() {
    // r = 3, eta0 = [h, h', h''] = [1, -2, 1].
    let eta0 = [1.0, -2.0, 1.0];
    let b1 = validity_bound(1, &eta0, &[], EPS).unwrap();
    assert!((b1 - 2.1).abs() < 1e-15);
    // p1 = 3: v_1 = h' + 3 h = 1, v_1' = h'' + 3 h' = -5, b_2 = 5 + eps.
    let b2 = validity_bound(2, &eta0, &[3.0], EPS).unwrap();
    assert!((b2 - 5.1).abs() < 1e-14);
    assert_eq!(validity_bound(3, &eta0, &[3.0, 6.0], EPS).unwrap(), EPS);
    assert_eq!(v(1, &eta0, &[3.0]).unwrap(), 1.0);
    assert_eq!(v_dot(1, &eta0, &[3.0]).unwrap(), -5.0);
    // Moving away: -h'/h < 0, the bound is eps.
    assert_eq!(validity_bound(1, &[1.0, 2.0], &[], EPS).unwrap(), EPS);
}

#[test]
fn kink_convention_zero_branch_has_zero_gradient() {
    // ratio = -h'/h = 0 exactly: the zero branch, no gradient.
    let (mut eb, mut pb) = ([0.0; 2], [0.0; 1]);
    validity_bound_vjp(1, &[1.0, 0.0], &[], EPS, 1.0, &mut eb, &mut pb).unwrap();
    assert_eq!(eb, [0.0, 0.0]);
    // ratio > 0: gradient of -h'/h: d/dh = h'/h^2 = -2, d/dh' = -1/h = -1.
    validity_bound_vjp(1, &[1.0, -2.0], &[], EPS, 1.0, &mut eb, &mut pb).unwrap();
    assert_eq!(eb, [-2.0, -1.0]);
    // The last bound b_r = eps has no gradient.
    let mut eb = [0.0; 2];
    validity_bound_vjp(2, &[1.0, -2.0], &[3.0], EPS, 1.0, &mut eb, &mut pb).unwrap();
    assert_eq!((eb, pb), ([0.0, 0.0], [0.0]));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// With `p_i = b_i`, `v_i(x_0) >= eps v_{i-1}(x_0) > 0` (the margin `eps`), so
    /// every later bound is well defined.
    #[test]
    fn margin_keeps_v_positive((eta0, _) in eta0_and_offsets()) {
        let r = eta0.len();
        let (p, b) = sequential_poles(&eta0, EPS, |_, b| b).unwrap();
        prop_assume!(b[..r].iter().all(|&bi| bi <= MAX_BOUND));
        for i in 1..r {
            let vi = v(i, &eta0, &p).unwrap();
            let vprev = v(i - 1, &eta0, &p).unwrap();
            prop_assert!(vi >= EPS * vprev * (1.0 - 1e-6), "v_{i} = {vi}, v_{} = {vprev}", i - 1);
            prop_assert!(vi > 0.0);
        }
    }

    /// `v_i = v_{i-1}' + p_i v_{i-1}`.
    #[test]
    fn v_recursion((eta0, offsets) in eta0_and_offsets(), extra in -3.0f64..3.0) {
        let r = eta0.len();
        let p = poles_above_bounds(&eta0, &offsets);
        prop_assume!(p.is_some());
        let p = p.unwrap();
        let mut derivs = eta0.clone();
        derivs.push(extra);
        for i in 1..=r {
            let lhs = v(i, &derivs, &p).unwrap();
            let rhs =
                v_dot(i - 1, &derivs, &p).unwrap() + p[i - 1] * v(i - 1, &derivs, &p).unwrap();
            prop_assert!(close(lhs, rhs, 1e-9), "{lhs} vs {rhs}");
        }
    }

    /// The bound VJP against central finite differences in `eta0` and the earlier poles.
    #[test]
    fn bound_vjp_matches_finite_differences(
        (eta0, offsets) in eta0_and_offsets(),
        b_bar in -2.0f64..2.0,
    ) {
        let r = eta0.len();
        let p = poles_above_bounds(&eta0, &offsets);
        prop_assume!(p.is_some());
        let p = p.unwrap();
        for i in 1..=r {
            // Stay away from the kink of max(., 0) so that the difference quotient is one-sided.
            let c = ecbf::v(i - 1, &eta0, &p).unwrap();
            if i < r {
                let ratio = -ecbf::v_dot(i - 1, &eta0, &p).unwrap() / c;
                prop_assume!(ratio.abs() > 1e-4);
            }
            let mut eta_bar = vec![0.3; r];
            let mut p_bar = vec![-0.4; r];
            validity_bound_vjp(i, &eta0, &p, EPS, b_bar, &mut eta_bar, &mut p_bar).unwrap();
            for k in 0..r {
                let g = b_bar * fd(|e| validity_bound(i, e, &p, EPS).unwrap(), &eta0, k);
                let got = eta_bar[k] - 0.3;
                prop_assert!(close(got, g, 1e-6), "i {i} eta[{k}]: {got} vs {g}");
            }
            for k in 0..r {
                let g = b_bar * fd(|q| validity_bound(i, &eta0, q, EPS).unwrap(), &p, k);
                let got = p_bar[k] + 0.4;
                prop_assert!(close(got, g, 1e-6), "i {i} p[{k}]: {got} vs {g}");
                if k + 1 >= i {
                    prop_assert_eq!(p_bar[k], -0.4);
                }
            }
        }
    }

    /// `db_i/dx_0` through the Lie VJP against finite differences of `b_i(eta(x_0))`, and
    /// the gradient in the ellipse's parameters likewise (chains of order 1..4).
    #[test]
    fn bound_gradient_in_x0_and_e(
        r in 1usize..=4,
        e in env(),
        angle in 0.0f64..std::f64::consts::TAU,
        h0 in 0.1f64..2.0,
        rest in prop::collection::vec(-1.0f64..1.0, 6),
        offsets in prop::collection::vec(0.05f64..3.0, 4),
    ) {
        match r {
            1 => bound_gradient::<2>(e, angle, h0, &rest, &offsets)?,
            2 => bound_gradient::<4>(e, angle, h0, &rest, &offsets)?,
            3 => bound_gradient::<6>(e, angle, h0, &rest, &offsets)?,
            _ => bound_gradient::<8>(e, angle, h0, &rest, &offsets)?,
        }
    }
}

fn env() -> impl Strategy<Value = [f64; 5]> {
    (
        -0.5f64..0.5,
        -0.5f64..0.5,
        3.0f64..12.0,
        3.0f64..12.0,
        -3.2f64..3.2,
    )
        .prop_map(|(cx, cy, l1, l2, th)| [cx, cy, l1, l2, th])
}

fn bound_gradient<const N: usize>(
    e: [f64; 5],
    angle: f64,
    h0: f64,
    rest: &[f64],
    offsets: &[f64],
) -> Result<(), TestCaseError> {
    let r = N / 2;
    let chain = IntegratorChain::<N, 2>::new(0.02).unwrap();
    let obs = Ellipse::new(e).unwrap();
    let mut x0 = [0.0; N];
    let d = [angle.cos(), angle.sin()];
    let q = obs.q();
    let dqd = d[0] * (q[0][0] * d[0] + q[0][1] * d[1]) + d[1] * (q[1][0] * d[0] + q[1][1] * d[1]);
    let rad = ((1.0 + h0) / dqd).sqrt();
    x0[0] = e[0] + rad * d[0];
    x0[1] = e[1] + rad * d[1];
    x0[2..].copy_from_slice(&rest[..N - 2]);
    let eta_of = |obs: &Ellipse, x: &[f64]| lie(&chain, obs, &arr::<N>(x), r, 0.0).unwrap().eta;
    let eta0 = eta_of(&obs, &x0);
    let p = poles_above_bounds(&eta0[..r], offsets);
    prop_assume!(p.is_some());
    let p = p.unwrap();
    for i in 1..=r {
        let c = ecbf::v(i - 1, &eta0[..r], &p).unwrap();
        if i < r {
            let ratio = -ecbf::v_dot(i - 1, &eta0[..r], &p).unwrap() / c;
            prop_assume!(ratio.abs() > 1e-4);
        }
        let mut eta_bar = vec![0.0; r];
        let mut p_bar = vec![0.0; r];
        validity_bound_vjp(i, &eta0[..r], &p, EPS, 1.0, &mut eta_bar, &mut p_bar).unwrap();
        let mut bar = Lie::<2>::zeros(r).unwrap();
        bar.eta_mut().copy_from_slice(&eta_bar);
        let x_bar = lie_vjp_x(&chain, &obs, &x0, &bar).unwrap();
        let mut e_bar = [0.0; 5];
        lie_vjp_theta(&chain, &obs, &x0, &bar, &mut e_bar).unwrap();
        let bound_of =
            |obs: &Ellipse, x: &[f64]| validity_bound(i, &eta_of(obs, x)[..r], &p, EPS).unwrap();
        for k in 0..N {
            let g = fd(|xx| bound_of(&obs, xx), &x0, k);
            prop_assert!(
                close(x_bar[k], g, 1e-6),
                "i {i} x[{k}]: {} vs {g}",
                x_bar[k]
            );
        }
        for k in 0..5 {
            let g = fd(|ee| bound_of(&Ellipse::from_slice(ee).unwrap(), &x0), &e, k);
            prop_assert!(
                close(e_bar[k], g, 1e-6),
                "i {i} e[{k}]: {} vs {g}",
                e_bar[k]
            );
        }
    }
    Ok(())
}

/// Coefficients of `prod_{j <= i} (s + p_j)`, lowest power first: the expanded form of
/// `v_i = sum_k c_k h^(k)` (an independent reference for the nested recursion).
fn expanded(p: &[f64]) -> Vec<f64> {
    let mut c = vec![1.0];
    for &pj in p {
        let mut next = vec![0.0; c.len() + 1];
        for (k, ck) in c.iter().enumerate() {
            next[k] += pj * ck;
            next[k + 1] += ck;
        }
        c = next;
    }
    c
}

/// The recursion at the largest admitted order, where its levels fill the whole table:
/// every `v_i`, `i = 0..=MAX_ORDER`, equals its expanded polynomial exactly (integer poles
/// and dyadic derivatives keep every operation exact).
#[test]
fn v_at_max_order_matches_the_expanded_polynomial() {
    let derivs: Vec<f64> = (0..=MAX_ORDER).map(|k| (-0.5f64).powi(k as i32)).collect();
    let p: Vec<f64> = (1..=MAX_ORDER).map(|j| j as f64).collect();
    for i in 0..=MAX_ORDER {
        let c = expanded(&p[..i]);
        let want: f64 = c.iter().zip(&derivs).map(|(ck, hk)| ck * hk).sum();
        assert_eq!(v(i, &derivs, &p).unwrap(), want, "v_{i}");
    }
    // v_(r-1)' with the derivatives one further.
    let c = expanded(&p[..MAX_ORDER - 1]);
    let want: f64 = c.iter().zip(&derivs[1..]).map(|(ck, hk)| ck * hk).sum();
    assert_eq!(v_dot(MAX_ORDER - 1, &derivs, &p).unwrap(), want);
}

/// Every bound of an order-`MAX_ORDER` start and its VJP against central finite
/// differences: the backward recursion through all `MAX_ORDER - 1` levels.
#[test]
fn bounds_and_their_vjp_at_max_order() {
    let r = MAX_ORDER;
    // Approaching (h' < 0) at a moderate curvature: with offsets 2 above the bounds, every
    // bound but the last binds and stays below 2.2 (larger higher derivatives or smaller
    // offsets make the bounds grow factorially with the level).
    let mut eta0 = vec![0.0; r];
    eta0[..3].copy_from_slice(&[1.0, -0.5, 0.1]);
    let (p, b) = sequential_poles(&eta0, EPS, |_, b| b + 2.0).unwrap();
    let p = p[..r].to_vec();
    for i in 1..r {
        assert!(b[i - 1] > EPS, "b_{i} = {} should bind", b[i - 1]);
    }
    assert_eq!(b[r - 1], EPS);
    for i in 1..=r {
        let mut eta_bar = vec![0.0; r];
        let mut p_bar = vec![0.0; r];
        validity_bound_vjp(i, &eta0, &p, EPS, 1.0, &mut eta_bar, &mut p_bar).unwrap();
        for k in 0..r {
            let g = fd(|e| validity_bound(i, e, &p, EPS).unwrap(), &eta0, k);
            assert!(
                close(eta_bar[k], g, 1e-6),
                "i {i} eta[{k}]: {} vs {g}",
                eta_bar[k]
            );
            let g = fd(|q| validity_bound(i, &eta0, q, EPS).unwrap(), &p, k);
            assert!(
                close(p_bar[k], g, 1e-6),
                "i {i} p[{k}]: {} vs {g}",
                p_bar[k]
            );
        }
    }
}
