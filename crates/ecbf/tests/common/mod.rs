//! Shared strategies and finite-difference helpers for the ecbf tests.
#![allow(dead_code)]

use proptest::prelude::*;

/// Central finite-difference step.
pub const FD_STEP: f64 = 2e-6;

/// An environment vector `e = [cx, cy, l1, l2, theta]` in the DESIGN 3 ranges.
pub fn env() -> impl Strategy<Value = [f64; 5]> {
    (
        -0.5f64..0.5,
        -0.5f64..0.5,
        3.0f64..12.0,
        3.0f64..12.0,
        -std::f64::consts::PI..std::f64::consts::PI,
    )
        .prop_map(|(cx, cy, l1, l2, th)| [cx, cy, l1, l2, th])
}

/// `(r, e, x)` with `r in 1..=4` and a state of length `2 r`.
pub fn order_env_state() -> impl Strategy<Value = (usize, [f64; 5], Vec<f64>)> {
    (1usize..=4).prop_flat_map(|r| (Just(r), env(), prop::collection::vec(-1.5f64..1.5, 2 * r)))
}

/// Fourth-order central difference (5-point stencil, truncation `O(h^4)`) of a scalar
/// function of a vector, coordinate `k`. The 2-point stencil's `O(h^2)` error is too large
/// for the steep validity bounds near `v_{i-1} -> 0`.
pub fn fd<F: Fn(&[f64]) -> f64>(f: F, x: &[f64], k: usize) -> f64 {
    let at = |t: f64| {
        let mut xt = x.to_vec();
        xt[k] += t * FD_STEP;
        f(&xt)
    };
    (-at(2.0) + 8.0 * at(1.0) - 8.0 * at(-1.0) + at(-2.0)) / (12.0 * FD_STEP)
}

/// `|a - b| <= tol (1 + |b|)`.
pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}
