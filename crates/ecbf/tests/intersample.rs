//! The minimum of `h` over one zero-order-hold step: `polynomial_min` on hand-checked and
//! random polynomials against dense sampling; `step_min`'s exact path (chains with quadric
//! barriers, orders 1..4, dimensions 1..3) against dense sampling of the exact intra-step
//! state; its sampled Hermite path (the unicycle, polygons on chains) against dense
//! fine-step sampling.
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{GeneralQuadric, arr, planar_shape};
use dynamics::system::rk4;
use dynamics::{DoubleIntegrator2D, Drag, IntegratorChain, PointMassDrag, System, Unicycle};
use ecbf::{
    AUDIT_SUBSTEPS, Ball, Barrier, Circle, ConvexPolygon, Ellipse, Error, HalfSpace,
    MAX_POLY_DEGREE, Shape, polynomial_min, step_min,
};
use proptest::prelude::*;

fn horner(c: &[f64], s: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &ck| acc * s + ck)
}

#[test]
fn straight_line_through_a_circle() {
    // r = 1: y(s) = (-1, 0.2) + s (1, 0), circle of radius 0.5 at the origin (h = 4|y|^2 - 1).
    // Closest approach at s = 1, h = 4 * 0.04 - 1 = -0.84; both ends are outside.
    let chain = IntegratorChain::<2, 2>::new(2.0).unwrap();
    let c = Circle::new(&[0.0, 0.0, 0.5]).unwrap();
    let m = step_min(&chain, &c, &[-1.0, 0.2], &[1.0, 0.0]).unwrap();
    assert!(m.exact);
    assert!((m.s_min - 1.0).abs() < 1e-12, "{m:?}");
    assert!((m.h_min + 0.84).abs() < 1e-14, "{m:?}");
    assert!(c.h(&[-1.0, 0.2]) > 3.0 && c.h(&[1.0, 0.2]) > 3.0);
}

#[test]
fn double_integrator_parabola() {
    // r = 2: y(s) = (0, 1) + s (0, -2) + s^2/2 (0, 2) = (0, (1 - s)^2): closest at s = 1.
    let di = DoubleIntegrator2D::new(1.5).unwrap();
    let c = Circle::new(&[0.0, 0.0, 1.0]).unwrap();
    let m = step_min(&di, &c, &[0.0, 1.0, 0.0, -2.0], &[0.0, 2.0]).unwrap();
    assert!(m.exact);
    assert!((m.s_min - 1.0).abs() < 1e-7, "{m:?}");
    assert!((m.h_min + 1.0).abs() < 1e-14, "{m:?}");
    // The same with a half-plane y >= 0.5: h = (1 - s)^2 - 0.5, minimum -0.5 at s = 1.
    let w = HalfSpace::<2>::new(&[0.0, 1.0, 0.5]).unwrap();
    let m = step_min(&di, &w, &[0.0, 1.0, 0.0, -2.0], &[0.0, 2.0]).unwrap();
    assert!(
        m.exact && (m.h_min + 0.5).abs() < 1e-14 && (m.s_min - 1.0).abs() < 1e-7,
        "{m:?}"
    );
    // Moving away: the minimum is at the start.
    let m = step_min(&di, &c, &[0.0, 2.0, 0.0, 1.0], &[0.0, 0.0]).unwrap();
    assert_eq!((m.h_min, m.s_min), (3.0, 0.0));
}

#[test]
fn two_minima_picks_the_global_one() {
    // p(s) = ((s - 0.2)(s - 0.7))^2 + 0.01 s: the global minimum is the one near 0.2.
    let a = [0.14, -0.9, 1.0];
    let mut c = [0.0; 5];
    for i in 0..3 {
        for j in 0..3 {
            c[i + j] += a[i] * a[j];
        }
    }
    c[1] += 0.01;
    let m = polynomial_min(&c, 1.0).unwrap();
    assert!((m.s_min - 0.2).abs() < 0.05, "{m:?}");
    let dense = (0..=100_000)
        .map(|i| horner(&c, i as f64 * 1e-5))
        .fold(f64::INFINITY, f64::min);
    assert!(
        m.h_min <= dense + 1e-15 && dense - m.h_min < 1e-9,
        "{m:?} vs {dense}"
    );
    // Mirrored (p(1 - s)): the global minimum moves to the other well.
    let mut mirrored = [0.0; 5];
    for k in 0..5 {
        // sum_k c_k (1 - s)^k
        let mut binom = 1.0;
        for j in 0..=k {
            mirrored[j] += c[k] * binom * if j % 2 == 0 { 1.0 } else { -1.0 };
            binom = binom * (k - j) as f64 / (j + 1) as f64;
        }
    }
    let m2 = polynomial_min(&mirrored, 1.0).unwrap();
    assert!(
        (m2.s_min - 0.8).abs() < 0.05 && (m2.h_min - m.h_min).abs() < 1e-12,
        "{m2:?}"
    );
}

#[test]
fn endpoint_minima_and_constants() {
    assert_eq!(polynomial_min(&[2.0], 1.0).unwrap().h_min, 2.0);
    let m = polynomial_min(&[1.0, -1.0], 0.5).unwrap();
    assert_eq!((m.h_min, m.s_min, m.exact), (0.5, 0.5, true));
    let m = polynomial_min(&[1.0, 1.0, 1.0], 0.5).unwrap();
    assert_eq!((m.h_min, m.s_min), (1.0, 0.0));
    // s^3: a critical point of even multiplicity at 0 and none inside: min at 0 on [0, 1].
    let m = polynomial_min(&[0.0, 0.0, 0.0, 1.0], 1.0).unwrap();
    assert_eq!((m.h_min, m.s_min), (0.0, 0.0));
    // (s - 0.5)^3: an inflection (h' = 3 (s - 0.5)^2 >= 0): min at the left end.
    let m = polynomial_min(&[-0.125, 0.75, -1.5, 1.0], 1.0).unwrap();
    assert_eq!(m.s_min, 0.0);
    // (s - 0.5)^4: a quadruple root at an interior minimum.
    let m = polynomial_min(&[0.0625, -0.5, 1.5, -2.0, 1.0], 1.0).unwrap();
    assert!(
        m.h_min.abs() < 1e-15 && (m.s_min - 0.5).abs() < 1e-3,
        "{m:?}"
    );
    // Trailing zero coefficients are a lower degree.
    let m = polynomial_min(&[0.19, -0.6, 1.0, 0.0, 0.0], 1.0).unwrap();
    assert!(
        (m.s_min - 0.3).abs() < 1e-12 && (m.h_min - 0.1).abs() < 1e-15,
        "{m:?}"
    );
    // Ties: the earliest point (p = 1 - s(1 - s) ... minimum 0.75 at 0.5, p(0) = p(1) = 1).
    let m = polynomial_min(&[1.0, -1.0, 1.0], 1.0).unwrap();
    assert!((m.s_min - 0.5).abs() < 1e-12 && (m.h_min - 0.75).abs() < 1e-15);
    let m = polynomial_min(&[1.0, 0.0, 0.0], 1.0).unwrap();
    assert_eq!(m.s_min, 0.0);
}

#[test]
fn polynomial_min_errors() {
    for s_max in [0.0, -1.0, f64::INFINITY, f64::NAN] {
        assert!(
            matches!(
                polynomial_min(&[1.0], s_max),
                Err(Error::InvalidInterval { .. })
            ),
            "{s_max}"
        );
    }
    assert_eq!(
        polynomial_min(&[1.0], -1.0),
        Err(Error::InvalidInterval { s_max: -1.0 })
    );
    assert_eq!(
        polynomial_min(&[], 1.0),
        Err(Error::TooShort {
            name: "coeffs",
            min: 1,
            got: 0
        })
    );
    assert_eq!(
        polynomial_min(&[1.0; MAX_POLY_DEGREE + 2], 1.0),
        Err(Error::LengthMismatch {
            name: "coeffs",
            expected: MAX_POLY_DEGREE + 1,
            got: MAX_POLY_DEGREE + 2
        })
    );
    assert!(polynomial_min(&[1.0; MAX_POLY_DEGREE + 1], 1.0).is_ok());
    assert!(matches!(
        polynomial_min(&[1.0, f64::NAN], 1.0),
        Err(Error::NonFinite {
            name: "coeffs",
            index: 1,
            ..
        })
    ));
}

#[test]
fn step_min_errors() {
    let di = DoubleIntegrator2D::new(0.1).unwrap();
    let c = Circle::new(&[0.0, 0.0, 0.5]).unwrap();
    assert!(matches!(
        step_min(&di, &c, &[0.0, f64::NAN, 0.0, 0.0], &[0.0, 0.0]),
        Err(Error::NonFinite {
            name: "x",
            index: 1,
            ..
        })
    ));
    assert_eq!(
        step_min(&di, &c, &[1.0, 0.0, 0.0, 0.0], &[0.0, f64::INFINITY]),
        Err(Error::NonFinite {
            name: "u",
            index: 1,
            value: f64::INFINITY
        })
    );
    let s3 = ecbf::Sphere::new(&[0.0, 0.0, 0.0, 1.0]).unwrap();
    assert_eq!(
        step_min(&di, &s3, &[1.0, 0.0, 0.0, 0.0], &[0.0, 0.0]),
        Err(Error::DimMismatch {
            barrier: 3,
            system: 2
        })
    );
    // States that overflow along a sampled step are an error, not a NaN.
    let car = Unicycle::new(0.1, 1).unwrap();
    assert!(matches!(
        step_min(&car, &c, &[1e300, 0.0, 0.0, 1e300], &[0.0, 0.0]),
        Err(Error::NonFinite {
            name: "h along the step",
            ..
        })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Random polynomials up to the largest degree: no dense sample lies below the minimum,
    /// and the minimum is attained where reported.
    #[test]
    fn random_polynomials_against_dense_sampling(
        c in prop::collection::vec(-3.0f64..3.0, 1..=MAX_POLY_DEGREE + 1),
        s_max in 0.1f64..2.0,
    ) {
        let m = polynomial_min(&c, s_max).unwrap();
        prop_assert!((0.0..=s_max).contains(&m.s_min));
        let scale: f64 = c.iter().enumerate().map(|(k, ck)| ck.abs() * s_max.powi(k as i32)).sum();
        prop_assert!((horner(&c, m.s_min) - m.h_min).abs() <= 1e-14 * scale);
        let n = 20_000;
        let mut dense = f64::INFINITY;
        for i in 0..=n {
            let s = s_max * i as f64 / n as f64;
            let v = horner(&c, s);
            prop_assert!(v >= m.h_min - 1e-13 * (1.0 + scale), "s {s}: {v} < {}", m.h_min);
            dense = dense.min(v);
        }
        prop_assert!(dense - m.h_min <= 1e-3 * (1.0 + scale));
    }

    /// Polynomials with many close interior minima (products of shifted squares): every
    /// well is found, the global one returned.
    #[test]
    fn many_wells(
        roots in prop::collection::vec(0.0f64..1.0, 1..=4),
        tilt in -0.05f64..0.05,
    ) {
        // p(s) = prod (s - r_i)^2 + tilt s, degree 2 k.
        let mut c = vec![1.0];
        for r in &roots {
            for _ in 0..2 {
                let mut next = vec![0.0; c.len() + 1];
                for (k, ck) in c.iter().enumerate() {
                    next[k + 1] += ck;
                    next[k] -= r * ck;
                }
                c = next;
            }
        }
        c[1] += tilt;
        let m = polynomial_min(&c, 1.0).unwrap();
        let n = 100_000;
        let dense = (0..=n).map(|i| horner(&c, i as f64 / n as f64)).fold(f64::INFINITY, f64::min);
        prop_assert!(m.h_min <= dense + 1e-14, "{m:?} vs dense {dense}");
        prop_assert!(dense - m.h_min < 1e-8, "{m:?} vs dense {dense}");
    }
}

/// The exact step minimum against a dense sampling of the exact intra-step state.
fn exact_vs_dense<const N: usize, const D: usize, B: Barrier<N> + std::fmt::Debug>(
    bar: &B,
    x: &[f64; N],
    u: &[f64; D],
    dt: f64,
) -> Result<(), TestCaseError> {
    let chain = IntegratorChain::<N, D>::new(dt).unwrap();
    let m = step_min(&chain, bar, x, u).unwrap();
    prop_assert!(m.exact);
    prop_assert!((0.0..=dt).contains(&m.s_min));
    let h_at = |s: f64| bar.h(&chain.state_at(x, u, s));
    let attained = h_at(m.s_min);
    prop_assert!(
        (attained - m.h_min).abs() < 1e-10 * (1.0 + attained.abs()),
        "{bar:?}: {attained} vs {m:?}"
    );
    let n = 4000;
    let mut dense = f64::INFINITY;
    for i in 0..=n {
        dense = dense.min(h_at(dt * i as f64 / n as f64));
    }
    prop_assert!(
        dense >= m.h_min - 1e-10 * (1.0 + dense.abs()),
        "{bar:?}: dense {dense} < exact {m:?}"
    );
    prop_assert!(
        dense - m.h_min <= 1e-3 * (1.0 + dense.abs()),
        "{bar:?}: dense {dense} vs exact {m:?}"
    );
    Ok(())
}

fn exact_all<const N: usize, const D: usize>(
    raw: &[f64],
    e: [f64; 5],
    x: &[f64],
    u: &[f64],
    dt: f64,
) -> Result<(), TestCaseError> {
    let x: [f64; N] = arr(x);
    let u: [f64; D] = arr(u);
    let mut ball = raw[..D].to_vec();
    ball.push(0.3 + 0.5 * raw[3].abs());
    exact_vs_dense(&Ball::<D>::new(&ball).unwrap(), &x, &u, dt)?;
    let mut half: Vec<f64> = raw[4..4 + D].to_vec();
    half[0] += 0.5;
    half.push(raw[7]);
    exact_vs_dense(&HalfSpace::<D>::new(&half).unwrap(), &x, &u, dt)?;
    let gq: Vec<f64> = raw[8..8 + GeneralQuadric::<D>::count()].to_vec();
    exact_vs_dense(&GeneralQuadric::<D>::new(&gq), &x, &u, dt)?;
    if D == 2 {
        exact_vs_dense(&Ellipse::new(e).unwrap(), &x, &u, dt)?;
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Random steps of every quadric on chains of orders 1..4 in 1, 2 and 3 dimensions
    /// (long steps, so that interior minima are common).
    #[test]
    fn step_minimum_against_dense_sampling(
        r in 1usize..=4,
        d in 1usize..=3,
        raw in prop::collection::vec(-1.0f64..1.0, 24),
        e in (-0.5f64..0.5, -0.5f64..0.5, 3.0f64..12.0, 3.0f64..12.0, -3.2f64..3.2),
        x in prop::collection::vec(-1.5f64..1.5, 12),
        u in prop::collection::vec(-3.0f64..3.0, 3),
        dt in 0.02f64..1.5,
    ) {
        let e = [e.0, e.1, e.2, e.3, e.4];
        match (r, d) {
            (1, 1) => exact_all::<1, 1>(&raw, e, &x, &u, dt)?,
            (2, 1) => exact_all::<2, 1>(&raw, e, &x, &u, dt)?,
            (3, 1) => exact_all::<3, 1>(&raw, e, &x, &u, dt)?,
            (4, 1) => exact_all::<4, 1>(&raw, e, &x, &u, dt)?,
            (1, 2) => exact_all::<2, 2>(&raw, e, &x, &u, dt)?,
            (2, 2) => exact_all::<4, 2>(&raw, e, &x, &u, dt)?,
            (3, 2) => exact_all::<6, 2>(&raw, e, &x, &u, dt)?,
            (4, 2) => exact_all::<8, 2>(&raw, e, &x, &u, dt)?,
            (1, 3) => exact_all::<3, 3>(&raw, e, &x, &u, dt)?,
            (2, 3) => exact_all::<6, 3>(&raw, e, &x, &u, dt)?,
            (3, 3) => exact_all::<9, 3>(&raw, e, &x, &u, dt)?,
            _ => exact_all::<12, 3>(&raw, e, &x, &u, dt)?,
        }
    }
}

/// Reference minimum of `h` over one step of `sys` from `x` under `u`: RK4 with `fine`
/// substeps over `dt` (far finer than the audit's), sampled at every substep, refined by
/// golden-section search around the smallest sample.
fn dense_rk4_min<Sys: System<N, M>, B: Barrier<N>, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    u: &[f64; M],
    fine: usize,
) -> (f64, f64) {
    let dt = sys.dt();
    let hs = dt / fine as f64;
    let mut xs = *x;
    let mut states = vec![xs];
    for _ in 0..fine {
        xs = rk4(sys, &xs, u, hs, 1);
        states.push(xs);
    }
    let (at, best) =
        states
            .iter()
            .enumerate()
            .map(|(i, s)| (i, bar.h(s)))
            .fold(
                (0, f64::INFINITY),
                |acc, v| if v.1 < acc.1 { v } else { acc },
            );
    let from = at.saturating_sub(1);
    let to = (at + 1).min(fine);
    let h_at = |t: f64| bar.h(&rk4(sys, &states[from], u, t, 4));
    let (mut lo, mut hi) = (0.0, (to - from) as f64 * hs);
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    let mut m = (best, at as f64 * hs);
    for _ in 0..80 {
        let (a, b) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
        let (ha, hb) = (h_at(a), h_at(b));
        if ha < hb {
            hi = b;
        } else {
            lo = a;
        }
        for (t, v) in [(a, ha), (b, hb)] {
            if v < m.0 {
                m = (v, from as f64 * hs + t);
            }
        }
    }
    m
}

/// Tolerance of the sampled audit against the dense reference (relative to `1 + |h|`):
/// the Hermite interpolant's error is `O(delta^4 max |h^(4)|)` with
/// `delta = dt / AUDIT_SUBSTEPS`. For the speeds, curvatures and steps below (`|v| <= 2`,
/// `|u| <= 3`, `l <= 12`, polygons with `kappa <= 12`, `dt <= 0.2`) the largest error
/// measured over 3000 random cases was `2.5e-8` (unicycle) and `5.0e-8` (drag); a polygon
/// passed near a vertex (where the log-sum-exp bends sharply) reached `2.1e-6` relative;
/// the tolerance leaves a factor of 5 on that.
const HERMITE_TOL: f64 = 1e-5;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// The unicycle: the sampled Hermite minimum against dense RK4 sampling with 2000
    /// substeps per step.
    #[test]
    fn unicycle_sampled_minimum_against_dense_rk4(
        s in planar_shape(),
        x in (-2.0f64..2.0, -2.0f64..2.0, -3.2f64..3.2, -2.0f64..2.0),
        u in (-3.0f64..3.0, -3.0f64..3.0),
        dt in 0.02f64..0.2,
        substeps in 1usize..=4,
    ) {
        let car = Unicycle::new(dt, substeps).unwrap();
        let x = [x.0, x.1, x.2, x.3];
        let u = [u.0, u.1];
        let m = step_min(&car, &s, &x, &u).unwrap();
        prop_assert!(!m.exact);
        prop_assert!((0.0..=dt).contains(&m.s_min));
        let (reference, s_ref) = dense_rk4_min(&car, &s, &x, &u, 2000);
        prop_assert!((m.h_min - reference).abs() <= HERMITE_TOL * (1.0 + reference.abs()),
            "{s:?}: sampled {m:?} vs dense {reference} at {s_ref}");
    }

    /// The point mass with drag likewise.
    #[test]
    fn drag_sampled_minimum_against_dense_rk4(
        s in planar_shape(),
        x in (-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0),
        u in (-3.0f64..3.0, -3.0f64..3.0),
        dt in 0.02f64..0.2,
    ) {
        let sys = PointMassDrag::<4, 2>::new(Drag::default(), dt, 2).unwrap();
        let x = [x.0, x.1, x.2, x.3];
        let u = [u.0, u.1];
        let m = step_min(&sys, &s, &x, &u).unwrap();
        prop_assert!(!m.exact);
        let (reference, _) = dense_rk4_min(&sys, &s, &x, &u, 2000);
        prop_assert!((m.h_min - reference).abs() <= HERMITE_TOL * (1.0 + reference.abs()),
            "{s:?}: sampled {m:?} vs dense {reference}");
    }

    /// A polygon on the double integrator has no quadric: the sampled path, against dense
    /// sampling of the exact chain state.
    #[test]
    fn polygon_on_a_chain_is_sampled(
        s in planar_shape(),
        x in (-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0),
        u in (-3.0f64..3.0, -3.0f64..3.0),
        dt in 0.02f64..0.2,
    ) {
        prop_assume!(matches!(s, Shape::Polygon(_)));
        let di = DoubleIntegrator2D::new(dt).unwrap();
        let x = [x.0, x.1, x.2, x.3];
        let u = [u.0, u.1];
        let m = step_min(&di, &s, &x, &u).unwrap();
        prop_assert!(!m.exact);
        let n = 20_000;
        let dense = (0..=n)
            .map(|i| s.h(&di.state_at(&x, &u, dt * i as f64 / n as f64)))
            .fold(f64::INFINITY, f64::min);
        let err = (m.h_min - dense).abs();
        prop_assert!(err <= HERMITE_TOL * (1.0 + dense.abs()), "{m:?} vs {dense}");
    }
}

#[test]
fn sampled_path_on_a_hand_checked_arc() {
    // The unicycle at speed 1 turning with omega = 1 from (0, -1) heading +x: the circle of
    // radius 1 about the origin, so h = |p|^2 / 4 - 1 for a circle of radius 2 is -0.75
    // throughout (up to the RK4 error).
    let car = Unicycle::new(0.5, 8).unwrap();
    let c = Circle::new(&[0.0, 0.0, 2.0]).unwrap();
    let m = step_min(&car, &c, &[0.0, -1.0, 0.0, 1.0], &[0.0, 1.0]).unwrap();
    assert!(!m.exact && (m.h_min + 0.75).abs() < 1e-8, "{m:?}");
    // Straight at 1 m/s past a polygon edge: the line y = -1 outside the unit square
    // (edge y = 0): s_bottom = 1 dominates, h = 1 - ln(1 + small) / kappa ...: constant.
    let sq = ConvexPolygon::new(&[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0], 50.0).unwrap();
    let m = step_min(&car, &sq, &[0.3, -1.0, 0.0, 1.0], &[0.0, 0.0]).unwrap();
    let h0: f64 = sq.h(&[0.3, -1.0, 0.0, 1.0]);
    let h1: f64 = sq.h(&[0.8, -1.0, 0.0, 1.0]);
    assert!(
        m.h_min <= h0.min(h1) + 1e-15 && m.h_min > h0.min(h1) - 1e-6,
        "{m:?} {h0} {h1}"
    );
    assert_eq!(AUDIT_SUBSTEPS, 16);
}
