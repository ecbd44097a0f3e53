//! Lie derivatives: the closed form (chain + quadric) against the generic Taylor-mode path
//! for every order `r = 1..4`, dimension `d = 1..3` and quadric shape; the generic path
//! against finite differences of `h` along the actual flow (unicycle, point mass with drag,
//! chains); the state and parameter VJPs against central finite differences (both branches
//! of the generic VJP); hand-checked values; the errors and the degenerate state.
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use std::fmt::Debug;

use common::{GeneralQuadric, Rebuild, arr, close, fd_arr, planar_shape};
use dynamics::system::rk4;
use dynamics::{
    DoubleIntegrator2D, DoubleIntegrator3D, Drag, IntegratorChain, PointMassDrag, System, Unicycle,
};
use ecbf::{
    Ball, Barrier, Circle, ConvexPolygon, Ellipse, Ellipsoid, Error, HalfPlane, HalfSpace, Lie,
    MAX_GENERIC_ORDER, MAX_ORDER, Quadric, Shape, Sphere, lie, lie_generic, lie_vjp_theta,
    lie_vjp_x, lie_vjp_x_generic,
};
use proptest::prelude::*;

/// A cotangent of order `r` from raw values (`eta`, `lf_r`, `lg`).
fn cotangent<const M: usize>(r: usize, eta: &[f64], lf: f64, lg: &[f64]) -> Lie<M> {
    let mut bar = Lie::<M>::zeros(r).unwrap();
    bar.eta_mut().copy_from_slice(&eta[..r]);
    bar.lf_r = lf;
    bar.lg = arr(lg);
    bar
}

/// `<bar, l>`.
fn pairing<const M: usize>(l: &Lie<M>, bar: &Lie<M>) -> f64 {
    let r = bar.order();
    (0..r).map(|k| l.eta[k] * bar.eta[k]).sum::<f64>()
        + l.lf_r * bar.lf_r
        + l.lg.iter().zip(&bar.lg).map(|(a, b)| a * b).sum::<f64>()
}

/// The cotangent variants every VJP test runs: all entries, `lf_bar = 0` (the two-pass
/// branch), `lg_bar = 0`, and `eta_bar` alone.
fn variants<const M: usize>(r: usize, raw: &[f64]) -> Vec<Lie<M>> {
    let eta = &raw[..r];
    let lf = raw[MAX_ORDER];
    let lg = &raw[MAX_ORDER + 1..MAX_ORDER + 1 + M];
    vec![
        cotangent(r, eta, lf, lg),
        cotangent(r, eta, 0.0, lg),
        cotangent(r, eta, lf, &[0.0; 3]),
        cotangent(r, eta, 0.0, &[0.0; 3]),
    ]
}

fn agree(a: f64, b: f64, scale: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + scale)
}

/// Closed form (what `lie` and `lie_vjp_x` take on a chain with a quadric) against the
/// generic path, to `1e-12` relative.
fn closed_vs_generic<const N: usize, const D: usize, B: Barrier<N> + Debug>(
    bar: &B,
    x: &[f64; N],
    margin: f64,
    raw_cot: &[f64],
) -> Result<(), TestCaseError> {
    let sys = IntegratorChain::<N, D>::new(0.05).unwrap();
    let r = N / D;
    let a = lie(&sys, bar, x, r, margin).unwrap();
    let b = lie_generic(&sys, bar, x, r, margin).unwrap();
    let scale = a
        .eta()
        .iter()
        .chain(&[a.lf_r])
        .chain(&a.lg)
        .fold(0.0_f64, |m, v| m.max(v.abs()));
    for k in 0..r {
        prop_assert!(
            agree(a.eta[k], b.eta[k], scale, 1e-12),
            "{bar:?} r {r}: eta[{k}] {} vs {}",
            a.eta[k],
            b.eta[k]
        );
    }
    prop_assert!(
        agree(a.lf_r, b.lf_r, scale, 1e-12),
        "{bar:?} r {r}: lf {} vs {}",
        a.lf_r,
        b.lf_r
    );
    for j in 0..D {
        prop_assert!(
            agree(a.lg[j], b.lg[j], scale, 1e-12),
            "{bar:?} r {r}: lg[{j}] {} vs {}",
            a.lg[j],
            b.lg[j]
        );
    }
    prop_assert_eq!(a.order(), r);
    for cot in variants::<D>(r, raw_cot) {
        let va = lie_vjp_x(&sys, bar, x, &cot).unwrap();
        let vb = lie_vjp_x_generic(&sys, bar, x, &cot).unwrap();
        let vs = va.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        for i in 0..N {
            prop_assert!(
                agree(va[i], vb[i], vs, 1e-12),
                "{bar:?} r {r} cot {cot:?}: x_bar[{i}] {} vs {}",
                va[i],
                vb[i]
            );
        }
    }
    Ok(())
}

/// Every quadric shape of dimension `D` built from raw numbers in `[-1, 1]`, checked by
/// [`closed_vs_generic`].
fn all_quadrics<const N: usize, const D: usize>(
    raw: &[f64],
    e: [f64; 5],
    x: &[f64],
    margin: f64,
    cot: &[f64],
) -> Result<(), TestCaseError> {
    let x: [f64; N] = arr(x);
    let mut ball = raw[..D].to_vec();
    ball.push(0.3 + 0.5 * raw[3].abs());
    closed_vs_generic::<N, D, _>(&Ball::<D>::new(&ball).unwrap(), &x, margin, cot)?;
    let mut half: Vec<f64> = raw[4..4 + D].to_vec();
    half[0] += if half[0] >= 0.0 { 0.5 } else { -0.5 };
    half.push(raw[7]);
    closed_vs_generic::<N, D, _>(&HalfSpace::<D>::new(&half).unwrap(), &x, margin, cot)?;
    let n = GeneralQuadric::<D>::count();
    let gq: Vec<f64> = raw[8..8 + n].iter().map(|v| 1.5 * v).collect();
    closed_vs_generic::<N, D, _>(&GeneralQuadric::<D>::new(&gq), &x, margin, cot)?;
    if D == 2 {
        closed_vs_generic::<N, D, _>(&Ellipse::new(e).unwrap(), &x, margin, cot)?;
    }
    if D == 3 {
        let el = [
            raw[0],
            raw[1],
            raw[2],
            3.0 + 9.0 * raw[3].abs(),
            3.0 + 9.0 * raw[4].abs(),
            3.0 + 9.0 * raw[5].abs(),
        ];
        closed_vs_generic::<N, D, _>(&Ellipsoid::new(&el).unwrap(), &x, margin, cot)?;
    }
    Ok(())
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

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn closed_form_equals_generic_path(
        r in 1usize..=4,
        d in 1usize..=3,
        raw in prop::collection::vec(-1.0f64..1.0, 24),
        e in env(),
        x in prop::collection::vec(-1.5f64..1.5, 12),
        margin in prop_oneof![Just(0.0), 0.0f64..0.1],
        cot in prop::collection::vec(-1.0f64..1.0, MAX_ORDER + 4),
    ) {
        match (r, d) {
            (1, 1) => all_quadrics::<1, 1>(&raw, e, &x, margin, &cot)?,
            (2, 1) => all_quadrics::<2, 1>(&raw, e, &x, margin, &cot)?,
            (3, 1) => all_quadrics::<3, 1>(&raw, e, &x, margin, &cot)?,
            (4, 1) => all_quadrics::<4, 1>(&raw, e, &x, margin, &cot)?,
            (1, 2) => all_quadrics::<2, 2>(&raw, e, &x, margin, &cot)?,
            (2, 2) => all_quadrics::<4, 2>(&raw, e, &x, margin, &cot)?,
            (3, 2) => all_quadrics::<6, 2>(&raw, e, &x, margin, &cot)?,
            (4, 2) => all_quadrics::<8, 2>(&raw, e, &x, margin, &cot)?,
            (1, 3) => all_quadrics::<3, 3>(&raw, e, &x, margin, &cot)?,
            (2, 3) => all_quadrics::<6, 3>(&raw, e, &x, margin, &cot)?,
            (3, 3) => all_quadrics::<9, 3>(&raw, e, &x, margin, &cot)?,
            (4, 3) => all_quadrics::<12, 3>(&raw, e, &x, margin, &cot)?,
            _ => unreachable!("r and d are drawn from 1..=4 and 1..=3"),
        }
    }
}

/// A barrier whose `quadric()` deliberately disagrees with `h` (shifted by one): proves
/// which path each function takes.
#[derive(Debug)]
struct ShiftedQuadric(Circle);

impl<const N: usize> Barrier<N> for ShiftedQuadric {
    fn params(&self) -> &[f64] {
        Barrier::<N>::params(&self.0)
    }
    fn h_param<S: dynamics::Scalar>(&self, x: &[S; N], theta: &[S]) -> S {
        self.0.h_param(x, theta)
    }
    fn position_dim(&self) -> Option<usize> {
        Some(2)
    }
    fn quadric(&self) -> Option<Quadric> {
        let mut q = Barrier::<N>::quadric(&self.0).unwrap();
        q.k += 1.0;
        Some(q)
    }
}

#[test]
fn lie_takes_the_closed_forms_exactly_with_quadrics() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let car = Unicycle::new(0.02, 1).unwrap();
    let b = ShiftedQuadric(Circle::new(&[0.0, 0.0, 1.0]).unwrap());
    let x = [2.0, 0.0, -1.0, 0.5];
    let h = Barrier::<4>::h(&b, &x);
    assert_eq!(h, 3.0);
    assert_eq!(
        lie(&di, &b, &x, 2, 0.0).unwrap().eta[0],
        4.0,
        "closed form reads quadric()"
    );
    assert_eq!(
        lie_generic(&di, &b, &x, 2, 0.0).unwrap().eta[0],
        3.0,
        "generic reads h"
    );
    // The unicycle's position-kinematics closed form reads quadric() too.
    assert_eq!(
        lie(&car, &b, &x, 2, 0.0).unwrap().eta[0],
        4.0,
        "position kinematics: closed form"
    );
    assert_eq!(
        lie_generic(&car, &b, &x, 2, 0.0).unwrap().eta[0],
        3.0,
        "generic reads h"
    );
}

#[test]
fn hand_checked_quadruple_integrator() {
    // Unit circle at the origin, r = 4, w0 = (1, 0), w1 = (0, 1), w2 = (1, 1), w3 = (2, 0):
    // h = 0; h' = 2 w0.w1 = 0; h'' = 2 w0.w2 + 2 w1.w1 = 4; h''' = 2 w0.w3 + 6 w1.w2 = 10;
    // L_f^4 h = 8 w1.w3 + 6 w2.w2 = 12; L_g L_f^3 h = 2 w0 = (2, 0).
    let qi = IntegratorChain::<8, 2>::new(0.02).unwrap();
    let c = Circle::new(&[0.0, 0.0, 1.0]).unwrap();
    let x = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 0.0];
    let l = lie(&qi, &c, &x, 4, 0.0).unwrap();
    assert_eq!(l.eta(), &[0.0, 0.0, 4.0, 10.0]);
    assert_eq!((l.lf_r, l.lg), (12.0, [2.0, 0.0]));
    // The generic path gives the same integers.
    let g = lie_generic(&qi, &c, &x, 4, 0.0).unwrap();
    assert_eq!(g.eta(), &[0.0, 0.0, 4.0, 10.0]);
    assert_eq!((g.lf_r, g.lg), (12.0, [2.0, 0.0]));
    // The margin lowers eta[0] only.
    let m = lie(&qi, &c, &x, 4, 0.25).unwrap();
    assert_eq!(m.eta(), &[-0.25, 0.0, 4.0, 10.0]);
    assert_eq!((m.lf_r, m.lg), (12.0, [2.0, 0.0]));
    assert_eq!(lie_generic(&qi, &c, &x, 4, 0.25).unwrap().eta(), m.eta());
    // h^(r) = L_f^r h + L_g L_f^(r-1) h . u.
    assert_eq!(l.h_r(&[0.5, 3.0]), 13.0);
}

#[test]
fn hand_checked_half_space_and_general_quadric() {
    // Half-plane y >= -1 (n = (0, 1), offset -1) on the triple integrator: h = y + 1,
    // eta = [y + 1, y', y''], L_f^3 h = 0, L_g L_f^2 h = n.
    let ti = IntegratorChain::<6, 2>::new(0.1).unwrap();
    let w = HalfPlane::new(&[0.0, 1.0, -1.0]).unwrap();
    let x = [5.0, 2.0, 1.0, -3.0, 7.0, 0.5];
    let l = lie(&ti, &w, &x, 3, 0.0).unwrap();
    assert_eq!(l.eta(), &[3.0, -3.0, 0.5]);
    assert_eq!((l.lf_r, l.lg), (0.0, [0.0, 1.0]));
    // A 1D quadric h = 2 (y - 1)^2 + 3 (y - 1) + 0.5 on the double integrator:
    // h' = 4 w0 y' + 3 y', L_f^2 h = 4 y'^2, L_g L_f h = 4 w0 + 3.
    let q = GeneralQuadric::<1>::new(&[1.0, 2f64.sqrt(), 3.0, 0.5]);
    let di1 = IntegratorChain::<2, 1>::new(0.1).unwrap();
    let l = lie(&di1, &q, &[3.0, -2.0], 2, 0.0).unwrap();
    let q11 = 2f64.sqrt() * 2f64.sqrt();
    assert_eq!(
        l.eta(),
        &[q11 * 4.0 + 6.0 + 0.5, 2.0 * q11 * 2.0 * -2.0 - 6.0]
    );
    assert_eq!(l.lf_r, 2.0 * q11 * 4.0);
    assert_eq!(l.lg, [2.0 * q11 * 2.0 + 3.0]);
}

#[test]
fn hand_checked_unicycle_and_drag() {
    // Unicycle [px, py, theta, v] = [2, 1, 0, 3], unit circle at the origin:
    // h = 4, h' = 2 p . (v cos, v sin) = 12, L_f^2 h = 2 v^2 = 18,
    // L_g L_f h = [2 p . (cos, sin), 2 v p . (-sin, cos)] = [4, 6].
    let car = Unicycle::new(0.05, 2).unwrap();
    let c = Circle::new(&[0.0, 0.0, 1.0]).unwrap();
    let l = lie(&car, &c, &[2.0, 1.0, 0.0, 3.0], 2, 0.0).unwrap();
    assert_eq!(l.eta(), &[4.0, 12.0]);
    assert_eq!((l.lf_r, l.lg), (18.0, [4.0, 6.0]));
    // Point mass with drag against the wall x >= 0 moving at v = (vx, 0):
    // h = px, h' = vx, h'' = u_x - (c_lin + c_quad |v|_s) vx.
    let drag = Drag::default();
    let sys = PointMassDrag::<4, 2>::new(drag, 0.05, 1).unwrap();
    let w = HalfPlane::new(&[1.0, 0.0, 0.0]).unwrap();
    let vx = -1.5;
    let l = lie(&sys, &w, &[0.7, -0.2, vx, 0.0], 2, 0.0).unwrap();
    let speed = (vx * vx + drag.sigma * drag.sigma).sqrt() - drag.sigma;
    let lf = -(drag.c_lin + drag.c_quad * speed) * vx;
    assert_eq!(l.eta(), &[0.7, vx]);
    assert!((l.lf_r - lf).abs() < 1e-15, "{} vs {lf}", l.lf_r);
    assert_eq!(l.lg, [1.0, 0.0]);
}

/// `h(x(s))` along the flow of the held input `u`, `s` of either sign (RK4 with many
/// substeps: its error is far below the finite-difference truncation).
fn h_along<Sys: System<N, M>, B: Barrier<N>, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    u: &[f64; M],
    s: f64,
) -> f64 {
    bar.h(&rk4(sys, x, u, s, 16))
}

/// `(d/ds, d^2/ds^2)` of `h(x(s))` at `s = 0` (5-point stencils, step `ds`).
fn flow_derivatives<Sys: System<N, M>, B: Barrier<N>, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    u: &[f64; M],
    ds: f64,
) -> (f64, f64) {
    let f = |k: f64| h_along(sys, bar, x, u, k * ds);
    let (m2, m1, z, p1, p2) = (f(-2.0), f(-1.0), f(0.0), f(1.0), f(2.0));
    let d1 = (-p2 + 8.0 * p1 - 8.0 * m1 + m2) / (12.0 * ds);
    let d2 = (-p2 + 16.0 * p1 - 30.0 * z + 16.0 * m1 - m2) / (12.0 * ds * ds);
    (d1, d2)
}

/// The generic Lie derivatives of a relative-degree-2 pair against the flow: `eta_0 = h`,
/// `eta_1 = dh/ds` for every `u` (the input does not enter `h'`), and
/// `h'' = L_f^2 h + L_g L_f h . u` for `u = 0, +-e_j`.
fn check_flow<Sys: System<N, M>, B: Barrier<N> + Debug, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
) -> Result<(), TestCaseError> {
    let l = lie(sys, bar, x, 2, 0.0).unwrap();
    // Series arithmetic divides as a * (1 / b): equal to h up to rounding.
    let h = bar.h(x);
    prop_assert!(
        (l.eta[0] - h).abs() <= 1e-14 * (1.0 + h.abs()),
        "{} vs {h}",
        l.eta[0]
    );
    let ds = 2e-3;
    let (d1, d2_0) = flow_derivatives(sys, bar, x, &[0.0; M], ds);
    let scale = 1.0 + l.eta[1].abs() + l.lf_r.abs() + l.lg.iter().map(|v| v.abs()).sum::<f64>();
    prop_assert!(
        (d1 - l.eta[1]).abs() < 1e-7 * scale,
        "{bar:?}: h' {} vs flow {d1}",
        l.eta[1]
    );
    prop_assert!(
        (d2_0 - l.lf_r).abs() < 1e-5 * scale,
        "{bar:?}: L_f^2 h {} vs flow {d2_0}",
        l.lf_r
    );
    for j in 0..M {
        let mut u = [0.0; M];
        u[j] = 1.0;
        let (d1p, d2p) = flow_derivatives(sys, bar, x, &u, ds);
        u[j] = -1.0;
        let (_, d2m) = flow_derivatives(sys, bar, x, &u, ds);
        prop_assert!(
            (d1p - l.eta[1]).abs() < 1e-7 * scale,
            "{bar:?}: h' depends on u_{j}"
        );
        let lg = 0.5 * (d2p - d2m);
        prop_assert!(
            (lg - l.lg[j]).abs() < 1e-5 * scale,
            "{bar:?}: L_g L_f h[{j}] {} vs flow {lg}",
            l.lg[j]
        );
        let mut e_j = [0.0; M];
        e_j[j] = 1.0;
        let h_r = l.h_r(&e_j);
        prop_assert!(
            (d2p - h_r).abs() < 1e-5 * scale,
            "{bar:?}: h'' {h_r} vs flow {d2p}"
        );
    }
    Ok(())
}

/// `lie_vjp_x` and `lie_vjp_theta` against central finite differences of `<bar, lie>`.
fn check_vjp_fd<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    r: usize,
    cot: &Lie<M>,
    tol: f64,
) -> Result<(), TestCaseError>
where
    Sys: System<N, M>,
    B: Rebuild<N> + Debug,
{
    let xb = lie_vjp_x(sys, bar, x, cot).unwrap();
    let mut tb = vec![0.25; bar.params().len()];
    lie_vjp_theta(sys, bar, x, cot, &mut tb).unwrap();
    for i in 0..N {
        let g = fd_arr(|xx| pairing(&lie(sys, bar, xx, r, 0.0).unwrap(), cot), x, i);
        prop_assert!(
            close(xb[i], g, tol),
            "{bar:?} cot {cot:?}: x_bar[{i}] {} vs fd {g}",
            xb[i]
        );
    }
    let theta = bar.params().to_vec();
    for i in 0..theta.len() {
        let g = common::fd(
            |th| pairing(&lie(sys, &bar.rebuild(th), x, r, 0.0).unwrap(), cot),
            &theta,
            i,
        );
        prop_assert!(
            close(tb[i] - 0.25, g, tol),
            "{bar:?} cot {cot:?}: theta_bar[{i}] {} vs fd {g}",
            tb[i] - 0.25
        );
    }
    Ok(())
}

fn unicycle_state() -> impl Strategy<Value = [f64; 4]> {
    (-2.0f64..2.0, -2.0f64..2.0, -3.2f64..3.2, -2.0f64..2.0).prop_map(|(a, b, c, d)| [a, b, c, d])
}

/// A cotangent with an `lf_bar` that is random or zero (the two-pass branch of the generic
/// VJP); a tiny non-zero `lf_bar` is [`tiny_lf_bar_cotangent`] (ignored tests: a bug).
fn cot2() -> impl Strategy<Value = Lie<2>> {
    (
        prop::array::uniform2(-1.0f64..1.0),
        -1.0f64..1.0,
        prop::array::uniform2(-1.0f64..1.0),
        any::<bool>(),
    )
        .prop_map(|(eta, lf, lg, zero)| cotangent(2, &eta, if zero { 0.0 } else { lf }, &lg))
}

/// A cotangent with `0 < |lf_bar| < 1e-6 max |lg_bar|`.
fn tiny_lf_bar_cotangent() -> impl Strategy<Value = Lie<2>> {
    (
        prop::array::uniform2(-1.0f64..1.0),
        0.1f64..1.0,
        prop::array::uniform2(0.5f64..1.0),
        1e-12f64..1e-7,
    )
        .prop_map(|(eta, sign, lg, tiny)| cotangent(2, &eta, tiny * sign.signum(), &lg))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn unicycle_lie_matches_the_flow(s in planar_shape(), x in unicycle_state()) {
        check_flow(&Unicycle::new(0.05, 2).unwrap(), &s, &x)?;
    }

    #[test]
    fn drag_lie_matches_the_flow(s in planar_shape(), x in unicycle_state()) {
        check_flow(&PointMassDrag::<4, 2>::new(Drag::default(), 0.05, 2).unwrap(), &s, &x)?;
    }

    #[test]
    fn unicycle_lie_vjp_matches_finite_differences(
        s in planar_shape(),
        x in unicycle_state(),
        cot in cot2(),
    ) {
        check_vjp_fd(&Unicycle::new(0.05, 2).unwrap(), &s, &x, 2, &cot, 1e-7)?;
    }

    #[test]
    fn drag_lie_vjp_matches_finite_differences(
        s in planar_shape(),
        x in unicycle_state(),
        cot in cot2(),
    ) {
        let drag = Drag { c_lin: 0.3, c_quad: 0.8, sigma: 0.2 };
        let sys = PointMassDrag::<4, 2>::new(drag, 0.05, 2).unwrap();
        check_vjp_fd(&sys, &s, &x, 2, &cot, 1e-7)?;
    }

    /// On the double integrator the state VJP takes the closed form for quadrics and the
    /// generic path for polygons; the parameter VJP is always generic.
    #[test]
    fn double_integrator_lie_vjp_matches_finite_differences(
        s in planar_shape(),
        x in unicycle_state(),
        cot in cot2(),
    ) {
        check_vjp_fd(&DoubleIntegrator2D::new(0.05).unwrap(), &s, &x, 2, &cot, 1e-7)?;
    }

    /// Every planar shape on chains of order 1..4 (the closed form for quadrics, the generic
    /// path for polygons) against the exact flow of the chain: `eta_k` are the time
    /// derivatives of `h` along `u = 0`, and `h^(r)` along `u`.
    #[test]
    fn planar_shapes_on_chains_match_the_flow(
        s in planar_shape(),
        r in 1usize..=4,
        x in prop::collection::vec(-1.0f64..1.0, 8),
        u in prop::array::uniform2(-1.0f64..1.0),
    ) {
        match r {
            1 => chain_flow::<2>(&s, &x, &u)?,
            2 => chain_flow::<4>(&s, &x, &u)?,
            3 => chain_flow::<6>(&s, &x, &u)?,
            _ => chain_flow::<8>(&s, &x, &u)?,
        }
    }
}

/// On a planar chain, `eta_k(x(s0))` against the central difference (5-point) of
/// `eta_{k-1}(x(s))` at `s0` (exact intra-step states), and `h^(r)` under `u` likewise.
fn chain_flow<const N: usize>(s: &Shape, x: &[f64], u: &[f64; 2]) -> Result<(), TestCaseError> {
    let chain = IntegratorChain::<N, 2>::new(1.0).unwrap();
    let r = N / 2;
    let x: [f64; N] = arr(x);
    let (s0, ds) = (0.3, 1e-3);
    let zero = [0.0; 2];
    let at = |u: &[f64; 2], t: f64| lie(&chain, s, &chain.state_at(&x, u, t), r, 0.0).unwrap();
    let d = |u: &[f64; 2], k: usize| {
        let f = |t: f64| at(u, s0 + t * ds).eta[k];
        (-f(2.0) + 8.0 * f(1.0) - 8.0 * f(-1.0) + f(-2.0)) / (12.0 * ds)
    };
    let l0 = at(&zero, s0);
    for k in 1..r {
        let fd = d(&zero, k - 1);
        prop_assert!(
            close(l0.eta[k], fd, 1e-6),
            "{s:?} k {k}: {} vs {fd}",
            l0.eta[k]
        );
    }
    let lu = at(u, s0);
    let fd = d(u, r - 1);
    prop_assert!(
        close(lu.h_r(u), fd, 1e-6),
        "{s:?}: h^(r) {} vs {fd}",
        lu.h_r(u)
    );
    Ok(())
}

/// The closed form of the orders the generic path does not reach (`r = 5..8`), against the
/// exact flow of the chain and its VJP against finite differences.
fn high_order<const N: usize>(
    e: [f64; 5],
    x: &[f64],
    u: &[f64; 2],
    raw: &[f64],
) -> Result<(), TestCaseError> {
    let chain = IntegratorChain::<N, 2>::new(1.0).unwrap();
    let r = N / 2;
    let obs = Ellipse::new(e).unwrap();
    let x: [f64; N] = arr(x);
    let (s0, ds) = (0.2, 1e-5);
    let at = |u: &[f64; 2], t: f64| lie(&chain, &obs, &chain.state_at(&x, u, t), r, 0.0).unwrap();
    let l0 = at(&[0.0; 2], s0);
    for k in 1..r {
        let fd =
            (at(&[0.0; 2], s0 + ds).eta[k - 1] - at(&[0.0; 2], s0 - ds).eta[k - 1]) / (2.0 * ds);
        prop_assert!(
            close(l0.eta[k], fd, 1e-6),
            "r {r} k {k}: {} vs {fd}",
            l0.eta[k]
        );
    }
    let lu = at(u, s0);
    let fd = (at(u, s0 + ds).eta[r - 1] - at(u, s0 - ds).eta[r - 1]) / (2.0 * ds);
    prop_assert!(
        close(lu.h_r(u), fd, 1e-6),
        "r {r}: h^(r) {} vs {fd}",
        lu.h_r(u)
    );
    let cot = cotangent::<2>(r, raw, raw[MAX_ORDER], &raw[MAX_ORDER + 1..]);
    let xb = lie_vjp_x(&chain, &obs, &x, &cot).unwrap();
    for i in 0..N {
        let g = fd_arr(
            |xx| pairing(&lie(&chain, &obs, xx, r, 0.0).unwrap(), &cot),
            &x,
            i,
        );
        prop_assert!(close(xb[i], g, 1e-7), "r {r}: x_bar[{i}] {} vs {g}", xb[i]);
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn closed_form_orders_five_to_eight(
        r in 5usize..=MAX_ORDER,
        e in env(),
        x in prop::collection::vec(-1.0f64..1.0, 16),
        u in prop::array::uniform2(-1.0f64..1.0),
        raw in prop::collection::vec(-1.0f64..1.0, MAX_ORDER + 3),
    ) {
        match r {
            5 => high_order::<10>(e, &x, &u, &raw)?,
            6 => high_order::<12>(e, &x, &u, &raw)?,
            7 => high_order::<14>(e, &x, &u, &raw)?,
            _ => high_order::<16>(e, &x, &u, &raw)?,
        }
    }
}

/// The generic VJP is linear in the cotangent: splitting off `lf_bar` must not change the
/// result. With `|lf_bar| < 1e-6 |lg_bar|` the two-pass branch is taken.
#[test]
fn generic_vjp_keeps_a_tiny_lf_bar() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let obs = Ellipse::new([0.1, -0.2, 6.0, 4.0, 0.4]).unwrap();
    let x = [-0.8, 0.3, 0.7, -0.2];
    let cot = cotangent::<2>(2, &[0.3, -0.2], 1e-7, &[0.5, -0.4]);
    let closed = lie_vjp_x(&di, &obs, &x, &cot).unwrap();
    let generic = lie_vjp_x_generic(&di, &obs, &x, &cot).unwrap();
    for i in 0..4 {
        assert!(
            (closed[i] - generic[i]).abs() < 1e-12,
            "x_bar[{i}]: closed {} generic {}",
            closed[i],
            generic[i]
        );
    }
    // The same on the unicycle (position-kinematics closed form): linearity in the cotangent.
    let car = Unicycle::new(0.02, 1).unwrap();
    let xu = [-0.8, 0.3, 0.5, 0.7];
    let whole = lie_vjp_x(&car, &obs, &xu, &cot).unwrap();
    let no_lf = lie_vjp_x(
        &car,
        &obs,
        &xu,
        &cotangent::<2>(2, &[0.3, -0.2], 0.0, &[0.5, -0.4]),
    )
    .unwrap();
    let lf_only = lie_vjp_x(
        &car,
        &obs,
        &xu,
        &cotangent::<2>(2, &[0.0, 0.0], 1e-7, &[0.0, 0.0]),
    )
    .unwrap();
    for i in 0..4 {
        let split = no_lf[i] + lf_only[i];
        assert!(
            (whole[i] - split).abs() < 1e-12,
            "x_bar[{i}]: {} vs {split}",
            whole[i]
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The generic VJPs with a tiny `lf_bar` (two-pass branch) against the exact split
    /// `vjp(eta, 0, lg) + vjp(0, lf, 0)` and against central differences, for the unicycle,
    /// the point mass with drag and the double integrator with every planar shape.
    #[test]
    fn tiny_lf_bar_vjp(s in planar_shape(), x in unicycle_state(), cot in tiny_lf_bar_cotangent()) {
        let no_lf = cotangent::<2>(2, cot.eta(), 0.0, &cot.lg);
        let lf_only = cotangent::<2>(2, &[0.0, 0.0], cot.lf_r, &[0.0, 0.0]);
        let car = Unicycle::new(0.05, 2).unwrap();
        let drag = PointMassDrag::<4, 2>::new(Drag::default(), 0.05, 2).unwrap();
        let di = DoubleIntegrator2D::new(0.05).unwrap();
        let split = |w: [f64; 4], a: [f64; 4], b: [f64; 4]| -> Result<(), TestCaseError> {
            for i in 0..4 {
                let parts = a[i] + b[i];
                let err = (w[i] - parts).abs();
                prop_assert!(err <= 1e-13 * (1.0 + w[i].abs()), "x_bar[{i}]: {} vs {parts}", w[i]);
            }
            Ok(())
        };
        let v = |c: &Lie<2>| lie_vjp_x(&car, &s, &x, c).unwrap();
        split(v(&cot), v(&no_lf), v(&lf_only))?;
        let v = |c: &Lie<2>| lie_vjp_x(&drag, &s, &x, c).unwrap();
        split(v(&cot), v(&no_lf), v(&lf_only))?;
        let v = |c: &Lie<2>| lie_vjp_x_generic(&di, &s, &x, c).unwrap();
        split(v(&cot), v(&no_lf), v(&lf_only))?;
        check_vjp_fd(&car, &s, &x, 2, &cot, 1e-7)?;
        check_vjp_fd(&drag, &s, &x, 2, &cot, 1e-7)?;
    }
}

/// Exact linearity of the generic VJP in the cotangent on both branches that are exact:
/// `lf_bar` well away from zero (one pass) and `lf_bar = 0` (two passes).
#[test]
fn generic_vjp_is_linear_in_the_cotangent() {
    let car = Unicycle::new(0.02, 1).unwrap();
    let obs = Ellipse::new([0.1, -0.2, 6.0, 4.0, 0.4]).unwrap();
    let x = [-0.8, 0.3, 0.5, 0.7];
    let vjp = |eta: [f64; 2], lf: f64, lg: [f64; 2]| {
        lie_vjp_x(&car, &obs, &x, &cotangent::<2>(2, &eta, lf, &lg)).unwrap()
    };
    let whole = vjp([0.3, -0.2], 0.7, [0.5, -0.4]);
    let parts = [
        vjp([0.3, -0.2], 0.0, [0.0, 0.0]),
        vjp([0.0, 0.0], 0.7, [0.0, 0.0]),
        vjp([0.0, 0.0], 0.0, [0.5, -0.4]),
    ];
    for i in 0..4 {
        let split: f64 = parts.iter().map(|p| p[i]).sum();
        assert!(
            (whole[i] - split).abs() < 1e-13 * (1.0 + split.abs()),
            "x_bar[{i}]: {} vs {split}",
            whole[i]
        );
    }
    let mut tw = [0.0; 5];
    lie_vjp_theta(
        &car,
        &obs,
        &x,
        &cotangent::<2>(2, &[0.3, -0.2], 0.7, &[0.5, -0.4]),
        &mut tw,
    )
    .unwrap();
    let mut ts = [0.0; 5];
    for (eta, lf, lg) in [
        ([0.3, -0.2], 0.0, [0.0, 0.0]),
        ([0.0, 0.0], 0.7, [0.0, 0.0]),
        ([0.0, 0.0], 0.0, [0.5, -0.4]),
    ] {
        lie_vjp_theta(&car, &obs, &x, &cotangent::<2>(2, &eta, lf, &lg), &mut ts).unwrap();
    }
    for i in 0..5 {
        assert!(
            (tw[i] - ts[i]).abs() < 1e-13 * (1.0 + ts[i].abs()),
            "theta_bar[{i}]: {} vs {}",
            tw[i],
            ts[i]
        );
    }
}

#[test]
fn relative_degree_errors_and_what_a_too_low_order_gives() {
    let car = Unicycle::new(0.05, 1).unwrap();
    let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0]).unwrap();
    let x = [1.0, 0.5, 0.3, 1.2];
    // The input (a, omega) enters h'': claiming r = 3 or 4 is an error naming order 2.
    for r in [3, 4] {
        assert_eq!(
            lie(&car, &obs, &x, r, 0.0),
            Err(Error::RelativeDegree {
                barrier: "ellipse",
                r,
                order: 2
            })
        );
    }
    assert_eq!(
        lie(&car, &obs, &x, 3, 0.0).unwrap_err().to_string(),
        "ellipse: the input appears in the derivative of order 2 of h, below the relative \
         degree r = 3"
    );
    // Claiming r = 1 (below the true relative degree) is not detected: the "row" gets
    // L_g h = 0 exactly, eta = [h] and L_f h = h'.
    let l1 = lie(&car, &obs, &x, 1, 0.0).unwrap();
    let l2 = lie(&car, &obs, &x, 2, 0.0).unwrap();
    assert_eq!(l1.lg, [0.0, 0.0]);
    assert_eq!(l1.eta(), &[l2.eta[0]]);
    assert_eq!(l1.lf_r, l2.eta[1]);
    // On a chain the order of a position barrier is checked whatever the path: a polygon
    // (generic path) on the double integrator with r = 3.
    let di = DoubleIntegrator2D::new(0.05).unwrap();
    let sq = ConvexPolygon::new(&[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0], 20.0).unwrap();
    let xd = [2.0, 0.5, -1.0, 0.2];
    assert_eq!(
        lie(&di, &sq, &xd, 3, 0.0),
        Err(Error::OrderMismatch {
            barrier: 3,
            chain: 2
        })
    );
}

#[test]
fn order_mismatch_for_non_quadric_barriers_on_chains() {
    let di = DoubleIntegrator2D::new(0.05).unwrap();
    let sq = ConvexPolygon::new(&[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0], 20.0).unwrap();
    assert_eq!(
        lie(&di, &sq, &[2.0, 0.5, -1.0, 0.2], 1, 0.0),
        Err(Error::OrderMismatch {
            barrier: 1,
            chain: 2
        })
    );
}

#[test]
fn order_and_dimension_errors() {
    let di = DoubleIntegrator2D::new(0.05).unwrap();
    let di3 = DoubleIntegrator3D::new(0.05).unwrap();
    let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0]).unwrap();
    let x = [1.0, 0.5, 0.3, 1.2];
    for r in [1, 3] {
        assert_eq!(
            lie(&di, &obs, &x, r, 0.0),
            Err(Error::OrderMismatch {
                barrier: r,
                chain: 2
            })
        );
    }
    assert_eq!(
        lie(&di, &obs, &x, 3, 0.0).unwrap_err().to_string(),
        "relative degree 3 requested on a chain of order 2"
    );
    // A planar ellipse on the 3D double integrator, an ellipsoid on the planar one.
    assert_eq!(
        lie(&di3, &obs, &[0.0; 6], 2, 0.0),
        Err(Error::DimMismatch {
            barrier: 2,
            system: 3
        })
    );
    let ell = Ellipsoid::new(&[0.0, 0.0, 0.0, 1.0, 1.0, 1.0]).unwrap();
    assert_eq!(
        lie(&di, &ell, &x, 2, 0.0),
        Err(Error::DimMismatch {
            barrier: 3,
            system: 2
        })
    );
    assert_eq!(
        lie_generic(&di, &ell, &x, 2, 0.0),
        Err(Error::DimMismatch {
            barrier: 3,
            system: 2
        })
    );
    let mut bar = Lie::<2>::zeros(2).unwrap();
    bar.lg = [1.0, 0.0];
    assert_eq!(
        lie_vjp_x(&di, &ell, &x, &bar),
        Err(Error::DimMismatch {
            barrier: 3,
            system: 2
        })
    );
    assert_eq!(
        lie_vjp_theta(&di, &ell, &x, &bar, &mut [0.0; 6]),
        Err(Error::DimMismatch {
            barrier: 3,
            system: 2
        })
    );
    // A cotangent of order 3 on the order-2 chain.
    assert_eq!(
        lie_vjp_x(&di, &obs, &x, &Lie::zeros(3).unwrap()),
        Err(Error::OrderMismatch {
            barrier: 3,
            chain: 2
        })
    );
    // Orders: 0 and above MAX_ORDER everywhere; above MAX_GENERIC_ORDER off the closed form.
    for r in [0, MAX_ORDER + 1] {
        assert_eq!(
            lie(&di, &obs, &x, r, 0.0),
            Err(Error::InvalidOrder { r, max: MAX_ORDER })
        );
        assert_eq!(
            Lie::<2>::zeros(r),
            Err(Error::InvalidOrder { r, max: MAX_ORDER })
        );
    }
    let car = Unicycle::new(0.05, 1).unwrap();
    assert_eq!(
        lie(&car, &obs, &x, MAX_GENERIC_ORDER + 1, 0.0),
        Err(Error::InvalidOrder {
            r: MAX_GENERIC_ORDER + 1,
            max: MAX_GENERIC_ORDER
        })
    );
    let c8 = IntegratorChain::<16, 2>::new(0.05).unwrap();
    assert!(lie(&c8, &obs, &[0.1; 16], 8, 0.0).is_ok());
    assert_eq!(
        lie_generic(&c8, &obs, &[0.1; 16], 8, 0.0),
        Err(Error::InvalidOrder {
            r: 8,
            max: MAX_GENERIC_ORDER
        })
    );
    // The parameter VJP is always generic: an order-5 chain is refused.
    let c5 = IntegratorChain::<10, 2>::new(0.05).unwrap();
    let bar5 = Lie::<2>::zeros(5).unwrap();
    assert!(lie_vjp_x(&c5, &obs, &[0.1; 10], &bar5).is_ok());
    assert_eq!(
        lie_vjp_theta(&c5, &obs, &[0.1; 10], &bar5, &mut [0.0; 5]),
        Err(Error::InvalidOrder {
            r: 5,
            max: MAX_GENERIC_ORDER
        })
    );
    assert_eq!(
        lie_vjp_theta(&di, &obs, &x, &bar, &mut [0.0; 4]),
        Err(Error::LengthMismatch {
            name: "theta_bar",
            expected: 5,
            got: 4
        })
    );
}

#[test]
fn non_finite_inputs() {
    let di = DoubleIntegrator2D::new(0.05).unwrap();
    let car = Unicycle::new(0.05, 1).unwrap();
    let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0]).unwrap();
    let sq = ConvexPolygon::new(&[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0], 20.0).unwrap();
    for (i, bad) in [(1, f64::NAN), (3, f64::INFINITY), (0, f64::NEG_INFINITY)] {
        let mut x = [1.0, 0.5, 0.3, 1.2];
        x[i] = bad;
        let is_x = |r: ecbf::Result<Lie<2>>| {
            matches!(r, Err(Error::NonFinite { name: "x", index, value })
                if index == i && (value == bad || (value.is_nan() && bad.is_nan())))
        };
        assert!(
            is_x(lie(&di, &obs, &x, 2, 0.0)),
            "closed form, x[{i}] = {bad}"
        );
        assert!(
            is_x(lie_generic(&di, &obs, &x, 2, 0.0)),
            "generic, x[{i}] = {bad}"
        );
        assert!(
            is_x(lie(&car, &obs, &x, 2, 0.0)),
            "unicycle, x[{i}] = {bad}"
        );
        assert!(is_x(lie(&di, &sq, &x, 2, 0.0)), "polygon, x[{i}] = {bad}");
    }
    // Finite states whose derivatives overflow.
    assert!(matches!(
        lie(&di, &obs, &[1e200, 0.0, 0.0, 0.0], 2, 0.0),
        Err(Error::NonFinite {
            name: "Lie derivatives",
            ..
        })
    ));
    assert!(matches!(
        lie(&car, &obs, &[1e200, 0.0, 0.0, 0.0], 2, 0.0),
        Err(Error::NonFinite {
            name: "Lie derivatives",
            ..
        })
    ));
    // Non-finite cotangents.
    let x = [1.0, 0.5, 0.3, 1.2];
    let mut bar = Lie::<2>::zeros(2).unwrap();
    bar.lf_r = f64::NAN;
    assert!(matches!(
        lie_vjp_x(&di, &obs, &x, &bar),
        Err(Error::NonFinite {
            name: "lie_bar.lf_r",
            ..
        })
    ));
    let mut bar = Lie::<2>::zeros(2).unwrap();
    bar.eta[1] = f64::INFINITY;
    assert_eq!(
        lie_vjp_x(&car, &obs, &x, &bar),
        Err(Error::NonFinite {
            name: "lie_bar.eta",
            index: 1,
            value: f64::INFINITY
        })
    );
    let mut bar = Lie::<2>::zeros(2).unwrap();
    bar.lg[0] = f64::NEG_INFINITY;
    assert_eq!(
        lie_vjp_theta(&car, &obs, &x, &bar, &mut [0.0; 5]),
        Err(Error::NonFinite {
            name: "lie_bar.lg",
            index: 0,
            value: f64::NEG_INFINITY
        })
    );
}

#[test]
fn vjps_reject_a_non_finite_state() {
    let di = DoubleIntegrator2D::new(0.05).unwrap();
    let car = Unicycle::new(0.05, 1).unwrap();
    let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0]).unwrap();
    let x = [1.0, f64::NAN, 0.3, 1.2];
    let mut bar = Lie::<2>::zeros(2).unwrap();
    bar.eta[0] = 1.0;
    bar.lg = [0.5, 0.5];
    let is_x = |r: &ecbf::Result<[f64; 4]>| {
        matches!(
            r,
            Err(Error::NonFinite {
                name: "x",
                index: 1,
                ..
            })
        )
    };
    let closed = lie_vjp_x(&di, &obs, &x, &bar);
    assert!(is_x(&closed), "closed form: {closed:?}");
    let generic = lie_vjp_x(&car, &obs, &x, &bar);
    assert!(is_x(&generic), "generic: {generic:?}");
    let mut tb = [0.0; 5];
    let theta = lie_vjp_theta(&car, &obs, &x, &bar, &mut tb);
    assert!(
        matches!(
            theta,
            Err(Error::NonFinite {
                name: "x",
                index: 1,
                ..
            })
        ),
        "theta: {theta:?} {tb:?}"
    );
}

#[test]
fn unicycle_at_rest_tangent_to_the_level_set() {
    // At (0, 2) outside the unit circle (h = 3), at rest, heading theta = 0 (along +x,
    // tangent to the level set): L_g L_f h = [grad h . (cos, sin), v (...)] =
    // [(0, 4) . (1, 0), 0] = [0, 0] exactly.
    let car = Unicycle::new(0.05, 1).unwrap();
    let c = Circle::new(&[0.0, 0.0, 1.0]).unwrap();
    let x = [0.0, 2.0, 0.0, 0.0];
    let l = lie(&car, &c, &x, 2, 0.0).unwrap();
    assert_eq!(l.lg, [0.0, 0.0]);
    assert_eq!(l.eta(), &[3.0, 0.0]);
    assert_eq!(l.lf_r, 0.0);
    for cot in [
        cotangent::<2>(2, &[1.0, -0.5], 0.3, &[0.2, -0.1]),
        cotangent::<2>(2, &[1.0, -0.5], 0.0, &[0.2, -0.1]),
        cotangent::<2>(2, &[0.0, 0.0], 0.0, &[0.0, 0.0]),
    ] {
        let xb = lie_vjp_x(&car, &c, &x, &cot).unwrap();
        assert!(xb.iter().all(|v| v.is_finite()), "{xb:?}");
        let mut tb = [0.0; 3];
        lie_vjp_theta(&car, &c, &x, &cot, &mut tb).unwrap();
        assert!(tb.iter().all(|v| v.is_finite()), "{tb:?}");
    }
    // And the row built from it: a = 0, b finite.
    let opts = ecbf::RowOptions::default();
    let row = ecbf::constraint_row(&car, &c, &x, &[1.0, 2.0], &opts).unwrap();
    assert_eq!(row.a, [0.0, 0.0]);
    assert_eq!(row.b, 2.0 * 3.0);
}

#[test]
fn sphere_and_half_space_in_3d() {
    // Spatial double integrator, sphere radius 2 at (0, 0, 1), y = (0, 0, 4), y' = (1, 0, -2):
    // h = 9/4 - 1, h' = 2 w.y'/4 = -3, L_f^2 h = 2 |y'|^2 / 4 = 2.5, L_g L_f h = 2 w / 4.
    let di3 = DoubleIntegrator3D::new(0.05).unwrap();
    let s = Sphere::new(&[0.0, 0.0, 1.0, 2.0]).unwrap();
    let x = [0.0, 0.0, 4.0, 1.0, 0.0, -2.0];
    let l = lie(&di3, &s, &x, 2, 0.0).unwrap();
    assert_eq!(l.eta(), &[1.25, -3.0]);
    assert_eq!((l.lf_r, l.lg), (2.5, [0.0, 0.0, 1.5]));
    let w = HalfSpace::<3>::new(&[0.0, 0.0, 2.0, 1.0]).unwrap();
    let l = lie(&di3, &w, &x, 2, 0.0).unwrap();
    assert_eq!(l.eta(), &[3.0, -2.0]);
    assert_eq!((l.lf_r, l.lg), (0.0, [0.0, 0.0, 1.0]));
    let _ = Shape::Sphere(s);
}
