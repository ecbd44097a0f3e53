//! The fixed-order fast paths `Ellipse::lie_fixed` and `Ellipse::lie_vjp_x_fixed`:
//! bit-identical to the generic `Barrier::lie` / `Barrier::lie_vjp` for every order
//! `1..=MAX_ORDER`, the VJP against central finite differences, and their errors.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{close, env, fd};
use ecbf::{Barrier, Ellipse, Error, Lie, MAX_ORDER};
use proptest::prelude::*;

/// Calls `$body` with the const `R` equal to the runtime order `$r`.
macro_rules! with_order {
    ($r:expr, $R:ident => $body:expr) => {
        match $r {
            1 => {
                const $R: usize = 1;
                $body
            }
            2 => {
                const $R: usize = 2;
                $body
            }
            3 => {
                const $R: usize = 3;
                $body
            }
            4 => {
                const $R: usize = 4;
                $body
            }
            5 => {
                const $R: usize = 5;
                $body
            }
            6 => {
                const $R: usize = 6;
                $body
            }
            7 => {
                const $R: usize = 7;
                $body
            }
            8 => {
                const $R: usize = 8;
                $body
            }
            r => panic!("order {r} outside the test range"),
        }
    };
}

fn lie_fixed(obs: &Ellipse, x: &[f64]) -> ecbf::Result<Lie> {
    with_order!(obs.order(), R => obs.lie_fixed::<R>(x))
}

fn lie_vjp_x_fixed(obs: &Ellipse, x: &[f64], bar: &Lie, x_bar: &mut [f64]) -> ecbf::Result<()> {
    with_order!(obs.order(), R => obs.lie_vjp_x_fixed::<R>(x, bar, x_bar))
}

/// `(r, e, x, margin)` for every supported order.
fn case() -> impl Strategy<Value = (usize, [f64; 5], Vec<f64>, f64)> {
    (1usize..=MAX_ORDER).prop_flat_map(|r| {
        (
            Just(r),
            env(),
            prop::collection::vec(-1.5f64..1.5, 2 * r),
            prop_oneof![Just(0.0), 0.0f64..0.01],
        )
    })
}

fn cotangent(r: usize, v: &[f64]) -> Lie {
    let mut bar = Lie::zeros(r).unwrap();
    bar.eta_mut().copy_from_slice(&v[..r]);
    bar.lf_r = v[MAX_ORDER];
    bar.lg = [v[MAX_ORDER + 1], v[MAX_ORDER + 2]];
    bar
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Same operations in the same order: the fast path equals the generic one bit for bit.
    #[test]
    fn lie_fixed_is_bit_identical((r, e, x, margin) in case()) {
        let obs = Ellipse::new(e, r).unwrap().with_margin(margin).unwrap();
        prop_assert_eq!(lie_fixed(&obs, &x).unwrap(), obs.lie(&x).unwrap());
    }

    /// The state VJP adds exactly what `lie_vjp` adds to `x_bar`.
    #[test]
    fn lie_vjp_x_fixed_is_bit_identical(
        (r, e, x, margin) in case(),
        v in prop::collection::vec(-1.0f64..1.0, MAX_ORDER + 3),
        x_bar0 in prop::collection::vec(-1.0f64..1.0, 2 * MAX_ORDER),
    ) {
        let obs = Ellipse::new(e, r).unwrap().with_margin(margin).unwrap();
        let bar = cotangent(r, &v);
        let mut fast = x_bar0[..2 * r].to_vec();
        let mut full = fast.clone();
        let mut e_bar = [0.0; 5];
        lie_vjp_x_fixed(&obs, &x, &bar, &mut fast).unwrap();
        obs.lie_vjp(&x, &bar, &mut full, &mut e_bar).unwrap();
        prop_assert_eq!(fast, full);
    }

    /// The state VJP against central finite differences of `<lie_bar, lie(x)>`.
    #[test]
    fn lie_vjp_x_fixed_matches_finite_differences(
        (r, e, x, margin) in case(),
        v in prop::collection::vec(-1.0f64..1.0, MAX_ORDER + 3),
    ) {
        let obs = Ellipse::new(e, r).unwrap().with_margin(margin).unwrap();
        let bar = cotangent(r, &v);
        let obj = |xx: &[f64]| {
            let l = lie_fixed(&obs, xx).unwrap();
            (0..r).map(|k| l.eta[k] * bar.eta[k]).sum::<f64>()
                + l.lf_r * bar.lf_r
                + l.lg[0] * bar.lg[0]
                + l.lg[1] * bar.lg[1]
        };
        let mut x_bar = vec![0.0; 2 * r];
        lie_vjp_x_fixed(&obs, &x, &bar, &mut x_bar).unwrap();
        for k in 0..2 * r {
            let g = fd(obj, &x, k);
            prop_assert!(close(x_bar[k], g, 1e-6), "r {r}, x[{k}]: {} vs {g}", x_bar[k]);
        }
    }
}

#[test]
fn hand_checked_double_integrator() {
    // Circle of radius 1/2 at the origin; y = (1, 0), y' = (-1, 0): h = 3, h' = -8,
    // L_f^2 h = 2 y'^T Q y' = 8, L_g L_f h = 2 Q y = (8, 0) (as in `Ellipse::new`'s example).
    let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0], 2).unwrap();
    let lie = obs.lie_fixed::<2>(&[1.0, 0.0, -1.0, 0.0]).unwrap();
    assert_eq!(lie.eta(), &[3.0, -8.0]);
    assert_eq!((lie.lf_r, lie.lg), (8.0, [8.0, 0.0]));
    // d(h')/dx = (2 Q y', 2 Q (y - c)) = (-8, 0, 8, 0).
    let mut bar = Lie::zeros(2).unwrap();
    bar.eta[1] = 1.0;
    let mut x_bar = [0.0; 4];
    obs.lie_vjp_x_fixed::<2>(&[1.0, 0.0, -1.0, 0.0], &bar, &mut x_bar)
        .unwrap();
    assert_eq!(x_bar, [-8.0, 0.0, 8.0, 0.0]);
}

#[test]
fn errors_name_the_problem() {
    let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0], 2).unwrap();
    let x = [1.0, 0.0, -1.0, 0.0];
    assert_eq!(
        obs.lie_fixed::<3>(&[0.0; 6]).unwrap_err(),
        Error::FixedOrderMismatch { fixed: 3, order: 2 }
    );
    let err = obs.lie_fixed::<2>(&x[..3]).unwrap_err();
    assert!(
        matches!(
            err,
            Error::LengthMismatch {
                name: "x",
                expected: 4,
                got: 3
            }
        ),
        "{err}"
    );
    let err = obs.lie_fixed::<2>(&[1.0, f64::NAN, 0.0, 0.0]).unwrap_err();
    assert!(
        matches!(
            err,
            Error::NonFinite {
                name: "x",
                index: 1,
                ..
            }
        ),
        "{err}"
    );
    let bar = Lie::zeros(2).unwrap();
    let mut short = [0.0; 3];
    let err = obs.lie_vjp_x_fixed::<2>(&x, &bar, &mut short).unwrap_err();
    assert!(
        matches!(err, Error::LengthMismatch { name: "x_bar", .. }),
        "{err}"
    );
    let mut x_bar = [0.0; 4];
    let err = obs
        .lie_vjp_x_fixed::<2>(&x, &Lie::zeros(3).unwrap(), &mut x_bar)
        .unwrap_err();
    assert!(
        matches!(
            err,
            Error::LengthMismatch {
                name: "lie_bar.eta",
                ..
            }
        ),
        "{err}"
    );
    let err = obs.lie_vjp_x_fixed::<1>(&x[..2], &Lie::zeros(1).unwrap(), &mut x_bar[..2]);
    assert_eq!(
        err.unwrap_err(),
        Error::FixedOrderMismatch { fixed: 1, order: 2 }
    );
    let msg = obs.lie_fixed::<3>(&[0.0; 6]).unwrap_err().to_string();
    assert!(msg.contains("r = 3") && msg.contains("r = 2"), "{msg}");
}
