//! The constraint row `a . u + b >= 0`: hand-checked values with the sampled-data row off
//! and on (each branch, the margin band), its identity with `v_r`, and
//! `constraint_row_vjp` against central finite differences in the state, the poles and the
//! barrier parameters on both branches (ECBF and sampled-data active), for chains of order
//! 1..4 and for the unicycle.
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use std::fmt::Debug;

use common::{Rebuild, arr, close, fd, planar_shape};
use dynamics::{DoubleIntegrator2D, IntegratorChain, System, Unicycle};
use ecbf::sampled::{KAPPA, SampledRow};
use ecbf::{
    Barrier, Circle, ConstraintRow, Ellipse, MARGIN_FLOOR, RowOptions, Shape, constraint_row,
    constraint_row_vjp, k_alpha, lie, row_with_gains, v,
};
use proptest::prelude::*;

const OFF: RowOptions = RowOptions {
    margin: 0.0,
    sampled_data: false,
};
const ON: RowOptions = RowOptions {
    margin: 0.0,
    sampled_data: true,
};

/// The margin of `ON` rows of a circle on a chain: the floor, `MARGIN_FLOOR` times the
/// circle's rounding scale 2.
const FLOOR2: f64 = 2.0 * MARGIN_FLOOR;

/// The sampled-data row is built on `h` less half the floor (so that `h` stays above it
/// between samples): at the hand-checked state `h = 3`, the row sees `H3`.
const H3: f64 = 3.0 - FLOOR2 / 2.0;

fn circle() -> Circle {
    // Radius 0.5 at the origin: Q = 4 I.
    Circle::new(&[0.0, 0.0, 0.5]).unwrap()
}

#[test]
fn ecbf_row_hand_values() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    // y = (1, 0), y' = (-1, 0): h = 3, h' = -8, L_f^2 h = 8, a = 2 Q w0 = (8, 0);
    // p = (1, 2): k = (2, 3), b = 8 + 2 * 3 + 3 * (-8) = -10.
    let x = [1.0, 0.0, -1.0, 0.0];
    let row = constraint_row(&di, &circle(), &x, &[1.0, 2.0], &OFF).unwrap();
    assert_eq!(
        row,
        ConstraintRow {
            a: [8.0, 0.0],
            b: -10.0
        }
    );
    // With the sampled-data row on and dt = 0.02 the ECBF row is the smaller one:
    // b_s = psi(dt) = 2 (h (1 - KAPPA) + g1 dt) / dt^2 with g1 = a . y' = -8.
    let k = k_alpha(&[1.0, 2.0]).unwrap();
    // (Its margin is the floor: b less k0 FLOOR2.)
    let (row_on, tape) = row_with_gains(&di, &circle(), &x, &k[..2], &ON).unwrap();
    assert_eq!(row_on.a, row.a);
    assert!(close(row_on.b, row.b - 2.0 * FLOOR2, 1e-15), "{row_on:?}");
    assert!(!tape.sampled_active);
    let s = tape.sampled.unwrap();
    let expected = 2.0 * (H3 * (1.0 - KAPPA) - 8.0 * 0.02) / (0.02 * 0.02);
    assert!((s.b - expected).abs() < 1e-9, "{s:?} vs {expected}");
    assert_eq!((s.s_min, s.dt), (0.02, 0.02));
    // The margin lowers h only: eta0 = 3 - 0.5, b = 8 + 2 * 2.5 + 3 * (-8) = -11.
    let m = RowOptions {
        margin: 0.5,
        sampled_data: false,
    };
    assert_eq!(
        constraint_row(&di, &circle(), &x, &[1.0, 2.0], &m)
            .unwrap()
            .b,
        -11.0
    );
    // r = 3 poles (1, 2, 3): k = (6, 11, 6); on the triple integrator with y'' = (0, 2):
    // h'' = 2 w0.Q y'' + 2 y'.Q y' = 0 + 8, L_f^3 h = 6 y'.Q y'' = 0,
    // b = 0 + 6 * 3 + 11 * (-8) + 6 * 8 = -22, a = (8, 0).
    let ti = IntegratorChain::<6, 2>::new(0.02).unwrap();
    let row = constraint_row(
        &ti,
        &circle(),
        &[1.0, 0.0, -1.0, 0.0, 0.0, 2.0],
        &[1.0, 2.0, 3.0],
        &OFF,
    )
    .unwrap();
    assert_eq!(
        row,
        ConstraintRow {
            a: [8.0, 0.0],
            b: -22.0
        }
    );
}

/// The sampled-data offset of the double integrator with `h`, `g1 = grad h . y'`: with
/// `g = g1 - KAPPA h / dt` (the per-step floor), `-g^2 / (2 h)` when the stopping time
/// `-2 h / g` is inside the step, else `psi(dt) = 2 (h + g dt) / dt^2`.
fn b_s_order_two(h: f64, g1: f64, dt: f64) -> (f64, f64) {
    let g = g1 - KAPPA * h / dt;
    if g < 0.0 && -2.0 * h / g < dt {
        (-g * g / (2.0 * h), -2.0 * h / g)
    } else {
        (2.0 * (h + g * dt) / (dt * dt), dt)
    }
}

#[test]
fn sampled_data_row_hand_values() {
    let x = [1.0, 0.0, -1.0, 0.0];
    // h = 3, g1 = -8. dt = 0.1, large poles (50, 50): b_ecbf = 8 + 2500 * 3 + 100 * (-8)
    // = 6708, but the stopping time 6 / 8.3 exceeds dt, so b_s = psi(dt) = 434.
    let di = DoubleIntegrator2D::new(0.1).unwrap();
    assert_eq!(
        constraint_row(&di, &circle(), &x, &[50.0, 50.0], &OFF)
            .unwrap()
            .b,
        6708.0
    );
    let row = constraint_row(&di, &circle(), &x, &[50.0, 50.0], &ON).unwrap();
    assert_eq!(row.a, [8.0, 0.0]);
    let (b_s, s_min) = b_s_order_two(3.0, -8.0, 0.1);
    assert!((b_s - 434.0).abs() < 1e-10 && s_min == 0.1);
    let (b_s, _) = b_s_order_two(H3, -8.0, 0.1);
    assert!((row.b - b_s).abs() < 1e-10, "{row:?}");
    assert!(434.0 - row.b > 1e-8, "the reserve is in the row: {row:?}");
    let k = k_alpha(&[50.0, 50.0]).unwrap();
    let (_, tape) = row_with_gains(&di, &circle(), &x, &k[..2], &ON).unwrap();
    assert!(tape.sampled_active);
    assert_eq!(tape.sampled.unwrap().s_min, 0.1);
    // dt = 1: the interior minimiser s* = 6 / 8.03 gives b_s = -8.03^2 / 6 < b_ecbf = -10
    // (poles (1, 2)).
    let di = DoubleIntegrator2D::new(1.0).unwrap();
    let (b_s, s_min) = b_s_order_two(3.0, -8.0, 1.0);
    assert!((b_s + 8.03 * 8.03 / 6.0).abs() < 1e-12 && (s_min - 6.0 / 8.03).abs() < 1e-15);
    let (b_s, s_min) = b_s_order_two(H3, -8.0, 1.0);
    let row = constraint_row(&di, &circle(), &x, &[1.0, 2.0], &ON).unwrap();
    assert!((row.b - b_s).abs() < 1e-13, "{row:?} vs {b_s}");
    let k = k_alpha(&[1.0, 2.0]).unwrap();
    let (_, tape) = row_with_gains(&di, &circle(), &x, &k[..2], &ON).unwrap();
    assert!(tape.sampled_active);
    let s = tape.sampled.unwrap();
    assert!((s.s_min - s_min).abs() < 1e-14 && s.dt == 1.0, "{s:?}");
    // The sampled row is built on the true h (less the reserve), whatever the margin: with
    // margin 0.5 the
    // ECBF row (on h - 0.5: b = 8 + 2 * 2.5 + 3 * (-8) = -11) is the smaller one, and inside
    // the margin band (margin 3.5 > h) too (b = 8 + 2 * (-0.5) - 24 = -17).
    for (margin, b_ecbf) in [(0.5, -11.0), (3.5, -17.0)] {
        let m = RowOptions {
            margin,
            sampled_data: true,
        };
        let (row, tape) = row_with_gains(&di, &circle(), &x, &k[..2], &m).unwrap();
        assert_eq!(row.b, b_ecbf);
        assert!(!tape.sampled_active);
        assert_eq!(tape.sampled, Some(s), "margin {margin}");
    }
    // r = 1: b_ecbf = k0 h = 2 * 3, b_s = (1 - KAPPA) h / dt = 2.97 for dt = 1, 29.7 for
    // dt = 0.1.
    let c1 = IntegratorChain::<2, 2>::new(1.0).unwrap();
    let row = constraint_row(&c1, &circle(), &[1.0, 0.0], &[2.0], &ON).unwrap();
    assert_eq!(row.a, [8.0, 0.0]);
    assert!((row.b - H3 * (1.0 - KAPPA)).abs() < 1e-15, "{row:?}");
    let c1 = IntegratorChain::<2, 2>::new(0.1).unwrap();
    let row = constraint_row(&c1, &circle(), &[1.0, 0.0], &[2.0], &ON).unwrap();
    assert_eq!(row.a, [8.0, 0.0]);
    assert!(close(row.b, 6.0 - 2.0 * FLOOR2, 1e-15), "{row:?}");
    let (_, tape) = row_with_gains(&c1, &circle(), &[1.0, 0.0], &[2.0], &ON).unwrap();
    let expected = SampledRow {
        b: H3 * (1.0 - KAPPA) / 0.1,
        s_min: 0.1,
        dt: 0.1,
    };
    let got = tape.sampled.unwrap();
    assert!(
        (got.b - expected.b).abs() < 1e-13 && got.s_min == 0.1 && got.dt == 0.1,
        "{got:?}"
    );
    // Inside the obstacle the sampled row is not formed.
    let (_, tape) = row_with_gains(&c1, &circle(), &[0.1, 0.0], &[2.0], &ON).unwrap();
    assert_eq!(tape.sampled, None);
}

#[test]
fn sampled_data_row_does_not_apply_off_chains() {
    let car = Unicycle::new(1.0, 4).unwrap();
    let x = [1.0, 0.0, std::f64::consts::PI, 1.0];
    let on = constraint_row(&car, &circle(), &x, &[50.0, 50.0], &ON).unwrap();
    let off = constraint_row(&car, &circle(), &x, &[50.0, 50.0], &OFF).unwrap();
    assert_eq!(on, off);
    let k = k_alpha(&[50.0, 50.0]).unwrap();
    let (_, tape) = row_with_gains(&car, &circle(), &x, &k[..2], &ON).unwrap();
    assert_eq!((tape.sampled, tape.sampled_active), (None, false));
}

/// `(row, b_ecbf, b_s, sampled_active)` at `x`.
fn branches<Sys: System<N, M>, B: Barrier<N>, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    p: &[f64],
    opts: &RowOptions,
) -> (ConstraintRow<M>, f64, Option<f64>, bool) {
    let k = k_alpha(p).unwrap();
    let (row, tape) = row_with_gains(sys, bar, x, &k[..p.len()], opts).unwrap();
    let b_ecbf = tape.lie.lf_r + (0..p.len()).map(|i| k[i] * tape.lie.eta[i]).sum::<f64>();
    (row, b_ecbf, tape.sampled.map(|s| s.b), tape.sampled_active)
}

/// The VJP of the row against central differences of `a_bar . a + b_bar b` in `x`, `p` and
/// `theta`; checks that the VJP adds into its buffers. Returns which branch was active.
fn check_row_vjp<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    p: &[f64],
    opts: &RowOptions,
    row_bar: &ConstraintRow<M>,
) -> Result<bool, TestCaseError>
where
    Sys: System<N, M>,
    B: Rebuild<N> + Debug,
{
    let r = p.len();
    let (row, b_ecbf, b_s, sampled_active) = branches(sys, bar, x, p, opts);
    if let Some(bs) = b_s {
        // Away from the kink of min(b_ecbf, b_s): a relative gap at x, and the same branch
        // at every point of the difference stencil.
        prop_assume!((b_ecbf - bs).abs() > 1e-4 * (1.0 + b_ecbf.abs().max(bs.abs())));
        for k in 0..N {
            for t in [-2.0, -1.0, 1.0, 2.0] {
                let mut xt = *x;
                xt[k] += t * common::FD_STEP;
                prop_assume!(branches(sys, bar, &xt, p, opts).3 == sampled_active);
            }
        }
    }
    let obj = |row: ConstraintRow<M>| {
        row.a
            .iter()
            .zip(&row_bar.a)
            .map(|(a, b)| a * b)
            .sum::<f64>()
            + row.b * row_bar.b
    };
    let mut x_bar = [0.1; N];
    let mut p_bar = vec![0.2; r];
    let mut theta_bar = vec![0.3; bar.params().len()];
    constraint_row_vjp(
        sys,
        bar,
        x,
        p,
        opts,
        row_bar,
        &mut x_bar,
        &mut p_bar,
        Some(&mut theta_bar),
    )
    .unwrap();
    let scale = 1.0 + row.b.abs();
    for k in 0..N {
        let g = fd(
            |xx| obj(constraint_row(sys, bar, &arr(xx), p, opts).unwrap()),
            x,
            k,
        );
        prop_assert!(
            close(x_bar[k] - 0.1, g, 1e-6 * scale),
            "{bar:?} sampled {sampled_active}: x[{k}] {} vs {g}",
            x_bar[k] - 0.1
        );
    }
    for k in 0..r {
        let g = fd(
            |pp| obj(constraint_row(sys, bar, x, pp, opts).unwrap()),
            p,
            k,
        );
        prop_assert!(
            close(p_bar[k] - 0.2, g, 1e-6 * scale),
            "{bar:?} sampled {sampled_active}: p[{k}] {} vs {g}",
            p_bar[k] - 0.2
        );
        if sampled_active {
            // b_s does not depend on the poles, and a never does.
            prop_assert_eq!(p_bar[k], 0.2);
        }
    }
    let theta = bar.params().to_vec();
    for k in 0..theta.len() {
        let g = fd(
            |th| obj(constraint_row(sys, &bar.rebuild(th), x, p, opts).unwrap()),
            &theta,
            k,
        );
        prop_assert!(
            close(theta_bar[k] - 0.3, g, 1e-6 * scale),
            "{bar:?} sampled {sampled_active}: theta[{k}] {} vs {g}",
            theta_bar[k] - 0.3
        );
    }
    Ok(sampled_active)
}

/// A chain state of order `r` (`2 r` entries) at least `0.05` outside the barrier, moving
/// towards it.
fn chain_state<B: Barrier<8>>(bar: &B, y: [f64; 2], rest: &[f64], speed: f64) -> Option<[f64; 8]> {
    let mut x = [0.0; 8];
    x[..2].copy_from_slice(&y);
    x[2..].copy_from_slice(&rest[..6]);
    if bar.h(&x) < 0.05 {
        return None;
    }
    // Head towards the barrier: minus the gradient of h in the position.
    let (g0, g1) = {
        let d = 1e-6;
        let mut xp = x;
        xp[0] += d;
        let mut yp = x;
        yp[1] += d;
        ((bar.h(&xp) - bar.h(&x)) / d, (bar.h(&yp) - bar.h(&x)) / d)
    };
    let n = (g0 * g0 + g1 * g1).sqrt().max(1e-9);
    x[2] += -speed * g0 / n;
    x[3] += -speed * g1 / n;
    Some(x)
}

fn chain_vjp<const N: usize>(
    s: &Shape,
    x8: &[f64; 8],
    p: &[f64],
    dt: f64,
    opts: &RowOptions,
    row_bar: &ConstraintRow<2>,
) -> Result<bool, TestCaseError> {
    let chain = IntegratorChain::<N, 2>::new(dt).unwrap();
    let x: [f64; N] = arr(x8);
    check_row_vjp(&chain, s, &x, &p[..N / 2], opts, row_bar)
}

fn dispatch(
    r: usize,
    s: &Shape,
    x8: &[f64; 8],
    p: &[f64],
    dt: f64,
    opts: &RowOptions,
    rb: &ConstraintRow<2>,
) -> Result<bool, TestCaseError> {
    match r {
        1 => chain_vjp::<2>(s, x8, p, dt, opts, rb),
        2 => chain_vjp::<4>(s, x8, p, dt, opts, rb),
        3 => chain_vjp::<6>(s, x8, p, dt, opts, rb),
        _ => chain_vjp::<8>(s, x8, p, dt, opts, rb),
    }
}

fn row_bar() -> impl Strategy<Value = ConstraintRow<2>> {
    (prop::array::uniform2(-1.0f64..1.0), -1.0f64..1.0).prop_map(|(a, b)| ConstraintRow { a, b })
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 192,
        max_global_rejects: 20_000,
        ..ProptestConfig::default()
    })]

    /// ECBF branch: small poles, short steps (the sampled-data row, where formed, is
    /// larger).
    #[test]
    fn row_vjp_ecbf_branch_on_chains(
        s in planar_shape(),
        r in 1usize..=4,
        y in prop::array::uniform2(-1.5f64..1.5),
        rest in prop::collection::vec(-0.5f64..0.5, 6),
        speed in 0.0f64..2.0,
        p in prop::collection::vec(0.1f64..4.0, 4),
        dt in 0.005f64..0.05,
        margin in prop_oneof![Just(0.0), 0.001f64..0.02],
        sampled_data in any::<bool>(),
        rb in row_bar(),
    ) {
        let x8 = chain_state(&s, y, &rest, speed);
        prop_assume!(x8.is_some());
        let opts = RowOptions { margin, sampled_data };
        let sampled = dispatch(r, &s, &x8.unwrap(), &p, dt, &opts, &rb)?;
        prop_assume!(!sampled);
    }

    /// Sampled-data branch: large poles, long steps, approaching.
    #[test]
    fn row_vjp_sampled_branch_on_chains(
        s in planar_shape(),
        r in 1usize..=4,
        y in prop::array::uniform2(-1.5f64..1.5),
        rest in prop::collection::vec(-0.5f64..0.5, 6),
        speed in 0.5f64..3.0,
        p in prop::collection::vec(20.0f64..300.0, 4),
        dt in 0.05f64..1.0,
        margin in prop_oneof![Just(0.0), 0.001f64..0.02],
        rb in row_bar(),
    ) {
        let x8 = chain_state(&s, y, &rest, speed);
        prop_assume!(x8.is_some());
        let opts = RowOptions { margin, sampled_data: true };
        let sampled = dispatch(r, &s, &x8.unwrap(), &p, dt, &opts, &rb)?;
        prop_assume!(sampled);
    }

    /// The unicycle (no sampled-data row: the ECBF branch always).
    #[test]
    fn row_vjp_unicycle(
        s in planar_shape(),
        x in (-2.0f64..2.0, -2.0f64..2.0, -3.2f64..3.2, -2.0f64..2.0),
        p in prop::collection::vec(0.1f64..20.0, 2),
        margin in prop_oneof![Just(0.0), 0.001f64..0.02],
        rb in row_bar(),
    ) {
        let car = Unicycle::new(0.05, 2).unwrap();
        let x = [x.0, x.1, x.2, x.3];
        let opts = RowOptions { margin, sampled_data: true };
        let sampled = check_row_vjp(&car, &s, &x, &p, &opts, &rb)?;
        prop_assert!(!sampled);
    }

    /// `a . u + b = v_r(x, u)` with the sampled-data row off: the row is the ECBF condition.
    #[test]
    fn row_is_v_r(
        e in (-0.5f64..0.5, -0.5f64..0.5, 3.0f64..12.0, 3.0f64..12.0, -3.2f64..3.2),
        x in prop::collection::vec(-1.5f64..1.5, 8),
        p in prop::collection::vec(0.1f64..6.0, 4),
        u in prop::array::uniform2(-2.0f64..2.0),
    ) {
        let obs = Ellipse::new([e.0, e.1, e.2, e.3, e.4]).unwrap();
        let qi = IntegratorChain::<8, 2>::new(0.02).unwrap();
        let x: [f64; 8] = arr(&x);
        let row = constraint_row(&qi, &obs, &x, &p, &OFF).unwrap();
        let l = lie(&qi, &obs, &x, 4, 0.0).unwrap();
        prop_assert_eq!(row.a, l.lg);
        let mut derivs = l.eta().to_vec();
        derivs.push(l.h_r(&u));
        let vr = v(4, &derivs, &p).unwrap();
        let lhs = row.a[0] * u[0] + row.a[1] * u[1] + row.b;
        prop_assert!(close(lhs, vr, 1e-10), "{lhs} vs {vr}");
    }
}

#[test]
fn vjp_hand_values_on_the_sampled_branch() {
    // dt = 1, poles (1, 2), y = (1, 0), y' = (-1, 0): b = b_s = -g^2 / (2 h) with
    // g = g1 - c h, c = KAPPA / dt, h = 4 |y|^2 - 1 = 3, g1 = 8 y . y' = -8:
    // db/dh = c g / h + g^2 / (2 h^2), db/dg1 = -g / h; dh/dy = 8 y, dg1/dy = 8 y',
    // dg1/dy' = 8 y.
    let di = DoubleIntegrator2D::new(1.0).unwrap();
    let x = [1.0, 0.0, -1.0, 0.0];
    let (h, g1, c) = (H3, -8.0, KAPPA);
    let g = g1 - c * h;
    let (db_dh, db_dg1) = (c * g / h + g * g / (2.0 * h * h), -g / h);
    let expected = [db_dh * 8.0 + db_dg1 * -8.0, 0.0, db_dg1 * 8.0, 0.0];
    let mut x_bar = [0.0; 4];
    let mut p_bar = [0.0; 2];
    let rb = ConstraintRow {
        a: [0.0, 0.0],
        b: 1.0,
    };
    constraint_row_vjp(
        &di,
        &circle(),
        &x,
        &[1.0, 2.0],
        &ON,
        &rb,
        &mut x_bar,
        &mut p_bar,
        None,
    )
    .unwrap();
    for i in 0..4 {
        assert!(
            (x_bar[i] - expected[i]).abs() < 1e-12,
            "{x_bar:?} vs {expected:?}"
        );
    }
    assert_eq!(p_bar, [0.0, 0.0]);
    // The radius gradient: h = |y|^2 / rho^2 - 1, g1 = 2 y . y' / rho^2 at rho = 0.5:
    // dh/drho = -2 |y|^2 / rho^3 = -16, dg1/drho = -4 y . y' / rho^3 = 32.
    let mut theta_bar = [0.0; 3];
    let mut x_bar = [0.0; 4];
    constraint_row_vjp(
        &di,
        &circle(),
        &x,
        &[1.0, 2.0],
        &ON,
        &rb,
        &mut x_bar,
        &mut p_bar,
        Some(&mut theta_bar),
    )
    .unwrap();
    let d_rho = db_dh * -16.0 + db_dg1 * 32.0;
    assert!(
        (theta_bar[2] - d_rho).abs() < 1e-11,
        "{theta_bar:?} vs {d_rho}"
    );
    // The ECBF branch of the same state (dt = 0.02): b = L_f^2 h + k0 h + k1 h',
    // k0 = p1 p2, k1 = p1 + p2: db/dp1 = p2 h + h' = 2 * 3 - 8, db/dp2 = p1 h + h' = 3 - 8.
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let mut p_bar = [0.0; 2];
    let mut x_bar = [0.0; 4];
    constraint_row_vjp(
        &di,
        &circle(),
        &x,
        &[1.0, 2.0],
        &ON,
        &rb,
        &mut x_bar,
        &mut p_bar,
        None,
    )
    .unwrap();
    // (h less the floor margin.)
    assert!(
        close(p_bar[0], -2.0 - 2.0 * FLOOR2, 1e-15) && close(p_bar[1], -5.0 - FLOOR2, 1e-15),
        "{p_bar:?}"
    );
}
