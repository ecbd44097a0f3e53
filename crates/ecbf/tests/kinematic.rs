//! The closed form on position kinematics (what `lie` and `lie_vjp_x` take for barriers on
//! the position of the unicycle, the point mass with drag and, for non-quadric barriers, the
//! double integrator) against the generic Taylor-mode path to `1e-12` relative, on random
//! states (any heading, `v = 0`, `v < 0`, the drag's speeds), every planar shape, margins and
//! cotangents on both VJP branches; the state VJP against central finite differences.
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{arr, close, fd_arr, planar_shape};
use dynamics::{DoubleIntegrator2D, Drag, PointMassDrag, System, Unicycle};
use ecbf::{Barrier, Ellipse, Lie, Shape, lie, lie_generic, lie_vjp_x, lie_vjp_x_generic};
use proptest::prelude::*;

fn cotangent(eta: &[f64], lf: f64, lg: &[f64]) -> Lie<2> {
    let mut bar = Lie::<2>::zeros(2).unwrap();
    bar.eta_mut().copy_from_slice(eta);
    bar.lf_r = lf;
    bar.lg = arr(lg);
    bar
}

fn pairing(l: &Lie<2>, bar: &Lie<2>) -> f64 {
    l.eta[0] * bar.eta[0]
        + l.eta[1] * bar.eta[1]
        + l.lf_r * bar.lf_r
        + l.lg[0] * bar.lg[0]
        + l.lg[1] * bar.lg[1]
}

/// The cotangents every comparison runs: all entries, `lf_bar = 0` and a tiny `lf_bar`
/// (the generic path's two-pass branch), `lg_bar = 0`, `eta_bar` alone.
fn variants(raw: &[f64; 5]) -> Vec<Lie<2>> {
    let (eta, lf, lg) = (&raw[..2], raw[2], &raw[3..]);
    vec![
        cotangent(eta, lf, lg),
        cotangent(eta, 0.0, lg),
        cotangent(eta, 1e-9 * lf, lg),
        cotangent(eta, lf, &[0.0; 2]),
        cotangent(eta, 0.0, &[0.0; 2]),
    ]
}

fn agree(a: f64, b: f64, scale: f64) -> bool {
    (a - b).abs() <= 1e-12 * scale.max(1.0)
}

/// `lie` / `lie_vjp_x` against `lie_generic` / `lie_vjp_x_generic`.
fn closed_vs_generic<Sys: System<4, 2>>(
    sys: &Sys,
    bar: &Shape,
    x: &[f64; 4],
    margin: f64,
    raw: &[f64; 5],
) -> Result<(), TestCaseError> {
    let a = lie(sys, bar, x, 2, margin).unwrap();
    let b = lie_generic(sys, bar, x, 2, margin).unwrap();
    let scale = [a.eta[0], a.eta[1], a.lf_r, a.lg[0], a.lg[1], margin]
        .iter()
        .fold(0.0_f64, |m, v| m.max(v.abs()));
    let pairs = [
        ("h", a.eta[0], b.eta[0]),
        ("h'", a.eta[1], b.eta[1]),
        ("L_f^2 h", a.lf_r, b.lf_r),
        ("L_g L_f h [0]", a.lg[0], b.lg[0]),
        ("L_g L_f h [1]", a.lg[1], b.lg[1]),
    ];
    for (name, va, vb) in pairs {
        prop_assert!(agree(va, vb, scale), "{bar:?} x {x:?}: {name} {va} vs {vb}");
    }
    prop_assert_eq!(a.order(), 2);
    for cot in variants(raw) {
        let va = lie_vjp_x(sys, bar, x, &cot).unwrap();
        let vb = lie_vjp_x_generic(sys, bar, x, &cot).unwrap();
        let vs = va.iter().chain(&vb).fold(0.0_f64, |m, v| m.max(v.abs()));
        for i in 0..4 {
            prop_assert!(
                agree(va[i], vb[i], vs),
                "{bar:?} x {x:?} cot {cot:?}: x_bar[{i}] {} vs {}",
                va[i],
                vb[i]
            );
        }
    }
    Ok(())
}

/// `lie_vjp_x` against central differences of `<cot, lie(x)>`.
fn vjp_fd<Sys: System<4, 2>>(
    sys: &Sys,
    bar: &Shape,
    x: &[f64; 4],
    raw: &[f64; 5],
) -> Result<(), TestCaseError> {
    for cot in variants(raw) {
        let xb = lie_vjp_x(sys, bar, x, &cot).unwrap();
        for i in 0..4 {
            let g = fd_arr(
                |xx| pairing(&lie(sys, bar, xx, 2, 0.0).unwrap(), &cot),
                x,
                i,
            );
            prop_assert!(
                close(xb[i], g, 1e-7),
                "{bar:?} x {x:?} cot {cot:?}: x_bar[{i}] {} vs fd {g}",
                xb[i]
            );
        }
    }
    Ok(())
}

fn state() -> impl Strategy<Value = [f64; 4]> {
    (
        -2.0f64..2.0,
        -2.0f64..2.0,
        prop_oneof![-3.2f64..3.2, -40.0f64..40.0],
        prop_oneof![Just(0.0), -2.0f64..0.0, 0.0f64..2.0],
    )
        .prop_map(|(a, b, c, d)| [a, b, c, d])
}

fn raw_cotangent() -> impl Strategy<Value = [f64; 5]> {
    prop::array::uniform5(-1.0f64..1.0)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn unicycle_closed_form_equals_generic_path(
        s in planar_shape(),
        x in state(),
        margin in prop_oneof![Just(0.0), 0.0f64..0.1],
        raw in raw_cotangent(),
    ) {
        let car = Unicycle::new(0.05, 2).unwrap();
        closed_vs_generic(&car, &s, &x, margin, &raw)?;
    }

    #[test]
    fn drag_and_double_integrator_closed_form_equal_generic_path(
        s in planar_shape(),
        x in prop::array::uniform4(-2.0f64..2.0),
        raw in raw_cotangent(),
    ) {
        let drag = PointMassDrag::<4, 2>::new(Drag::default(), 0.05, 2).unwrap();
        closed_vs_generic(&drag, &s, &x, 0.01, &raw)?;
        // Quadrics on the chain take the chain's closed form; polygons this one.
        closed_vs_generic(&DoubleIntegrator2D::new(0.05).unwrap(), &s, &x, 0.01, &raw)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn closed_form_vjp_matches_finite_differences(
        s in planar_shape(),
        x in state(),
        raw in raw_cotangent(),
    ) {
        vjp_fd(&Unicycle::new(0.05, 2).unwrap(), &s, &x, &raw)?;
        let drag = PointMassDrag::<4, 2>::new(Drag::default(), 0.05, 2).unwrap();
        vjp_fd(&drag, &s, &x, &raw)?;
    }
}

#[test]
fn unicycle_ellipse_by_hand() {
    // Ellipse Q = diag(4, 1) at the origin (l1 = 4, l2 = 1, no rotation), unicycle at
    // p = (1, 1) heading +x (e = (1, 0), e_perp = (0, 1)) at v = 2:
    // h = 4 + 1 - 1 = 4, grad h = 2 Q p = (8, 2), H = 2 Q, p' = (2, 0):
    // h' = 16, L_f^2 h = p'^T H p' = 8 * 4 = 32, L_g L_f h = [grad h . e, v grad h . e_perp]
    // = [8, 4].
    let car = Unicycle::new(0.05, 1).unwrap();
    let obs = Shape::Ellipse(Ellipse::new([0.0, 0.0, 4.0, 1.0, 0.0]).unwrap());
    let l = lie(&car, &obs, &[1.0, 1.0, 0.0, 2.0], 2, 0.5).unwrap();
    assert_eq!(l.eta(), &[3.5, 16.0]);
    assert_eq!((l.lf_r, l.lg), (32.0, [8.0, 4.0]));
    assert_eq!(Barrier::<4>::position_dim(&obs), Some(2));
    // d<cot, lie>/dx for cot = (eta_bar = [1, 0], lf_bar = 0, lg_bar = 0) is grad h.
    let xb = lie_vjp_x(
        &car,
        &obs,
        &[1.0, 1.0, 0.0, 2.0],
        &cotangent(&[1.0, 0.0], 0.0, &[0.0; 2]),
    )
    .unwrap();
    assert_eq!(xb, [8.0, 2.0, 0.0, 0.0]);
}
