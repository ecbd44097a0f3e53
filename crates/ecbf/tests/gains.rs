//! `K_alpha` from poles: characteristic roots, hand-checked values, Jacobian and VJP against
//! central finite differences.
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{close, fd_step};
use ecbf::{MAX_ORDER, k_alpha, k_alpha_jacobian, k_alpha_vjp};
use proptest::prelude::*;

/// Fourth-order central difference with a small step: the validity bounds are steep near
/// `v_(i-1) -> 0`, where a larger step would cross into `v_(i-1) <= 0`.
fn fd<F: FnMut(&[f64]) -> f64>(f: F, x: &[f64], k: usize) -> f64 {
    fd_step(f, x, k, 2e-6)
}

fn poles(max_r: usize) -> impl Strategy<Value = Vec<f64>> {
    (1usize..=max_r).prop_flat_map(|r| prop::collection::vec(0.05f64..8.0, r))
}

#[test]
fn hand_checked() {
    // (s+1)(s+2)(s+3) = s^3 + 6 s^2 + 11 s + 6
    let k = k_alpha(&[1.0, 2.0, 3.0]).unwrap();
    assert_eq!(&k[..3], &[6.0, 11.0, 6.0]);
    assert!(k[3..].iter().all(|&v| v == 0.0));
    assert_eq!(k_alpha(&[2.5]).unwrap()[0], 2.5);
    let mut jac = [0.0; 4];
    k_alpha_jacobian(&[1.0, 2.0], &mut jac).unwrap();
    // k_0 = p1 p2, k_1 = p1 + p2
    assert_eq!(jac, [2.0, 1.0, 1.0, 1.0]);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// `s^r + k_{r-1} s^{r-1} + ... + k_0` vanishes at every `s = -p_i`.
    #[test]
    fn characteristic_roots_are_minus_p(p in poles(MAX_ORDER)) {
        let r = p.len();
        let k = k_alpha(&p).unwrap();
        for &pi in &p {
            let s = -pi;
            let mut val = s.powi(r as i32);
            let mut scale = val.abs();
            for (m, km) in k.iter().enumerate().take(r) {
                val += km * s.powi(m as i32);
                scale += (km * s.powi(m as i32)).abs();
            }
            prop_assert!(val.abs() <= 1e-12 * scale, "p {p:?}: residual {val} scale {scale}");
        }
    }

    #[test]
    fn jacobian_matches_finite_differences(p in poles(4)) {
        let r = p.len();
        let mut jac = vec![0.0; r * r];
        k_alpha_jacobian(&p, &mut jac).unwrap();
        for m in 0..r {
            for i in 0..r {
                let g = fd(|q| k_alpha(q).unwrap()[m], &p, i);
                let j = jac[m * r + i];
                prop_assert!(close(j, g, 1e-7), "dk_{m}/dp_{i}: {j} vs {g}");
            }
        }
    }

    #[test]
    fn vjp_matches_finite_differences(
        p in poles(4),
        k_bar in prop::collection::vec(-2.0f64..2.0, 4),
    ) {
        let r = p.len();
        let k_bar = &k_bar[..r];
        let mut p_bar = vec![0.5; r];
        k_alpha_vjp(&p, k_bar, &mut p_bar).unwrap();
        let obj = |q: &[f64]| {
            let k = k_alpha(q).unwrap();
            (0..r).map(|m| k[m] * k_bar[m]).sum::<f64>()
        };
        for i in 0..r {
            let g = fd(obj, &p, i);
            prop_assert!(close(p_bar[i] - 0.5, g, 1e-7), "p_bar[{i}] {} vs {g}", p_bar[i] - 0.5);
        }
    }
}
