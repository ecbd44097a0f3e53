//! The exact intersample minimum: hand-checked cases, random polynomials and random ZOH
//! steps against dense sampling.
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use common::order_env_state;
use dynamics::IntegratorChain;
use ecbf::{Barrier, Ellipse, polynomial_min};
use proptest::prelude::*;

fn horner(c: &[f64], s: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &ck| acc * s + ck)
}

#[test]
fn straight_line_through_a_circle() {
    // r = 1: y(s) = (-1, 0.2) + s (1, 0), circle of radius 0.5 at the origin (l = 4).
    // Closest approach at s = 1, h = 4 * 0.04 - 1 = -0.84.
    let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0], 1).unwrap();
    let chain = IntegratorChain::new(1, 2, 2.0).unwrap();
    let m = obs
        .intersample_min(&chain, &[-1.0, 0.2], &[1.0, 0.0])
        .unwrap();
    assert!((m.s_min - 1.0).abs() < 1e-12, "{m:?}");
    assert!((m.h_min + 0.84).abs() < 1e-14, "{m:?}");
    // Both samples are outside: h(0) = 3.16, h(2) = 3.16.
    assert!(obs.h_at([-1.0, 0.2]) > 3.0 && obs.h_at([1.0, 0.2]) > 3.0);
}

#[test]
fn double_integrator_parabola() {
    // r = 2: y(s) = (0, 1) + s (0, -2) + s^2/2 (0, 2) = (0, (1 - s)^2); closest at s = 1.
    let obs = Ellipse::new([0.0, 0.0, 1.0, 1.0, 0.7], 2).unwrap();
    let chain = IntegratorChain::new(2, 2, 1.5).unwrap();
    let m = obs
        .intersample_min(&chain, &[0.0, 1.0, 0.0, -2.0], &[0.0, 2.0])
        .unwrap();
    assert!((m.s_min - 1.0).abs() < 1e-7, "{m:?}");
    assert!((m.h_min + 1.0).abs() < 1e-14, "{m:?}");
}

#[test]
fn two_minima_picks_the_global_one() {
    // (s - 0.2)^2 (s - 0.7)^2 + 0.1 (s - 0.7)^2 ... written out: minima near 0.2 and 0.7.
    // p(s) = ((s - 0.2)(s - 0.7))^2 + 0.01 s
    let a = [0.14, -0.9, 1.0]; // (s - 0.2)(s - 0.7)
    let mut c = [0.0; 5];
    for i in 0..3 {
        for j in 0..3 {
            c[i + j] += a[i] * a[j];
        }
    }
    c[1] += 0.01;
    let m = polynomial_min(&c, 1.0).unwrap();
    // The global minimum is the one near 0.2 (smaller linear term).
    assert!((m.s_min - 0.2).abs() < 0.05, "{m:?}");
    let dense = (0..=100_000)
        .map(|i| horner(&c, i as f64 * 1e-5))
        .fold(f64::INFINITY, f64::min);
    assert!(
        m.h_min <= dense + 1e-15 && dense - m.h_min < 1e-9,
        "{m:?} vs {dense}"
    );
}

#[test]
fn endpoint_minima_and_constants() {
    assert_eq!(polynomial_min(&[2.0], 1.0).unwrap().h_min, 2.0);
    let m = polynomial_min(&[1.0, -1.0], 0.5).unwrap();
    assert_eq!((m.h_min, m.s_min), (0.5, 0.5));
    let m = polynomial_min(&[1.0, 1.0, 1.0], 0.5).unwrap();
    assert_eq!((m.h_min, m.s_min), (1.0, 0.0));
    // s^3 has a critical point of even multiplicity at 0 and none inside: min at 0 on [0, 1].
    let m = polynomial_min(&[0.0, 0.0, 0.0, 1.0], 1.0).unwrap();
    assert_eq!((m.h_min, m.s_min), (0.0, 0.0));
    // (s - 0.5)^3: inflection with h' = 3(s - 0.5)^2 >= 0, min at the left end.
    let m = polynomial_min(&[-0.125, 0.75, -1.5, 1.0], 1.0).unwrap();
    assert_eq!(m.s_min, 0.0);
    // (s - 0.5)^4: a quadruple root of h at an interior minimum.
    let m = polynomial_min(&[0.0625, -0.5, 1.5, -2.0, 1.0], 1.0).unwrap();
    assert!(
        m.h_min.abs() < 1e-15 && (m.s_min - 0.5).abs() < 1e-3,
        "{m:?}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Random polynomials up to degree 16: no dense sample lies below the minimum, and the
    /// minimum is attained where reported.
    #[test]
    fn random_polynomials_against_dense_sampling(
        c in prop::collection::vec(-3.0f64..3.0, 1..=17),
        s_max in 0.1f64..2.0,
    ) {
        let m = polynomial_min(&c, s_max).unwrap();
        prop_assert!((0.0..=s_max).contains(&m.s_min));
        let scale: f64 = c.iter().enumerate().map(|(k, ck)| ck.abs() * s_max.powi(k as i32)).sum();
        prop_assert!((horner(&c, m.s_min) - m.h_min).abs() <= 1e-14 * scale);
        let n = 20_000;
        for i in 0..=n {
            let s = s_max * i as f64 / n as f64;
            prop_assert!(horner(&c, s) >= m.h_min - 1e-13 * (1.0 + scale), "s {s}: {} < {}", horner(&c, s), m.h_min);
        }
    }

    /// Random ZOH steps of random barriers: the exact minimum against dense sampling of the
    /// exact intra-step state (long steps, so that interior minima are common).
    #[test]
    fn step_minimum_against_dense_sampling(
        (r, e, x) in order_env_state(),
        u in prop::collection::vec(-3.0f64..3.0, 2),
        dt in 0.02f64..1.5,
    ) {
        let obs = Ellipse::new(e, r).unwrap();
        let chain = IntegratorChain::new(r, 2, dt).unwrap();
        let m = obs.intersample_min(&chain, &x, &u).unwrap();
        prop_assert!((0.0..=dt).contains(&m.s_min));
        let mut xs = vec![0.0; 2 * r];
        let h_at = |s: f64, xs: &mut Vec<f64>| {
            chain.state_at(&x, &u, s, xs).unwrap();
            obs.h_at([xs[0], xs[1]])
        };
        let attained = h_at(m.s_min, &mut xs);
        prop_assert!((attained - m.h_min).abs() < 1e-10 * (1.0 + attained.abs()), "{attained} vs {m:?}");
        let n = 4000;
        let mut dense = f64::INFINITY;
        for i in 0..=n {
            dense = dense.min(h_at(dt * i as f64 / n as f64, &mut xs));
        }
        prop_assert!(dense >= m.h_min - 1e-10 * (1.0 + dense.abs()), "dense {dense} < exact {m:?}");
        // The dense grid comes within its resolution of the exact minimum.
        prop_assert!(dense - m.h_min <= 1e-3 * (1.0 + dense.abs()), "dense {dense} vs exact {m:?}");
    }
}
