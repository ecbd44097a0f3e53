//! Every typed error of the crate is produced and asserted.

use dynamics::IntegratorChain;
use ecbf::{
    Barrier, ConstraintRow, Ellipse, Error, Lie, MAX_ORDER, constraint_row, constraint_row_vjp,
    k_alpha, k_alpha_jacobian, k_alpha_vjp, polynomial_min, sequential_poles, v, validity_bound,
    validity_bound_vjp,
};

const E: [f64; 5] = [0.0, 0.0, 4.0, 4.0, 0.0];

#[test]
fn ellipse_construction() {
    assert_eq!(
        Ellipse::new([0.0, f64::NAN, 4.0, 4.0, 0.0], 2)
            .unwrap_err()
            .to_string(),
        "environment e[1] (cy) must be finite, got NaN"
    );
    assert!(matches!(
        Ellipse::new([0.0, 0.0, 4.0, 4.0, f64::INFINITY], 2),
        Err(Error::NonFiniteParameter {
            index: 4,
            name: "theta",
            ..
        })
    ));
    assert_eq!(
        Ellipse::new([0.0, 0.0, 0.0, 4.0, 0.0], 2),
        Err(Error::NonPositiveAxis {
            name: "l1",
            value: 0.0
        })
    );
    assert_eq!(
        Ellipse::new([0.0, 0.0, 4.0, -1.0, 0.0], 2),
        Err(Error::NonPositiveAxis {
            name: "l2",
            value: -1.0
        })
    );
    assert_eq!(
        Ellipse::new(E, 0),
        Err(Error::InvalidOrder {
            r: 0,
            max: MAX_ORDER
        })
    );
    assert_eq!(
        Ellipse::new(E, MAX_ORDER + 1),
        Err(Error::InvalidOrder {
            r: MAX_ORDER + 1,
            max: MAX_ORDER
        })
    );
    assert!(Ellipse::new(E, MAX_ORDER).is_ok());
    assert_eq!(
        Ellipse::from_slice(&[0.0; 4], 2),
        Err(Error::LengthMismatch {
            name: "e",
            expected: 5,
            got: 4
        })
    );
    let obs = Ellipse::new(E, 2).unwrap();
    assert_eq!(
        obs.with_margin(-1e-3),
        Err(Error::InvalidMargin { margin: -1e-3 })
    );
    assert!(matches!(
        obs.with_margin(f64::NAN),
        Err(Error::InvalidMargin { .. })
    ));
    assert_eq!(
        Lie::zeros(0),
        Err(Error::InvalidOrder {
            r: 0,
            max: MAX_ORDER
        })
    );
}

#[test]
fn lie_and_row_arguments() {
    let obs = Ellipse::new(E, 2).unwrap();
    assert_eq!(
        obs.lie(&[1.0; 3]),
        Err(Error::LengthMismatch {
            name: "x",
            expected: 4,
            got: 3
        })
    );
    assert!(matches!(
        obs.lie(&[1.0, f64::NAN, 0.0, 0.0]),
        Err(Error::NonFinite {
            name: "x",
            index: 1,
            ..
        })
    ));
    let x = [1.0, 0.0, 0.0, 0.0];
    let (mut xb, mut eb) = ([0.0; 4], [0.0; 5]);
    let bar3 = Lie::zeros(3).unwrap();
    assert_eq!(
        obs.lie_vjp(&x, &bar3, &mut xb, &mut eb),
        Err(Error::LengthMismatch {
            name: "lie_bar.eta",
            expected: 2,
            got: 3
        })
    );
    let mut bar = Lie::zeros(2).unwrap();
    assert_eq!(
        obs.lie_vjp(&x, &bar, &mut xb, &mut [0.0; 4]),
        Err(Error::LengthMismatch {
            name: "e_bar",
            expected: 5,
            got: 4
        })
    );
    bar.lf_r = f64::NAN;
    assert!(matches!(
        obs.lie_vjp(&x, &bar, &mut xb, &mut eb),
        Err(Error::NonFinite {
            name: "lie_bar.lf_r",
            ..
        })
    ));
    assert_eq!(
        obs.eta_vjp(&x, &[1.0], &mut xb, &mut eb),
        Err(Error::LengthMismatch {
            name: "eta_bar",
            expected: 2,
            got: 1
        })
    );
    assert_eq!(
        constraint_row(&obs, &x, &[1.0]),
        Err(Error::LengthMismatch {
            name: "p",
            expected: 2,
            got: 1
        })
    );
    assert!(matches!(
        constraint_row(&obs, &x, &[1.0, f64::INFINITY]),
        Err(Error::NonFinite {
            name: "p",
            index: 1,
            ..
        })
    ));
    let row_bar = ConstraintRow {
        a: [1.0, 0.0],
        b: 1.0,
    };
    assert_eq!(
        constraint_row_vjp(
            &obs,
            &x,
            &[1.0, 2.0],
            &row_bar,
            &mut xb,
            &mut [0.0; 3],
            &mut eb
        ),
        Err(Error::LengthMismatch {
            name: "p_bar",
            expected: 2,
            got: 3
        })
    );
}

#[test]
fn gains_arguments() {
    assert_eq!(
        k_alpha(&[]),
        Err(Error::InvalidOrder {
            r: 0,
            max: MAX_ORDER
        })
    );
    assert_eq!(
        k_alpha(&[1.0; MAX_ORDER + 1]),
        Err(Error::InvalidOrder {
            r: MAX_ORDER + 1,
            max: MAX_ORDER
        })
    );
    assert!(matches!(
        k_alpha(&[f64::NAN]),
        Err(Error::NonFinite {
            name: "p",
            index: 0,
            ..
        })
    ));
    assert_eq!(
        k_alpha_jacobian(&[1.0, 2.0], &mut [0.0; 3]),
        Err(Error::LengthMismatch {
            name: "jac",
            expected: 4,
            got: 3
        })
    );
    assert_eq!(
        k_alpha_vjp(&[1.0, 2.0], &[1.0], &mut [0.0; 2]),
        Err(Error::LengthMismatch {
            name: "k_bar",
            expected: 2,
            got: 1
        })
    );
}

#[test]
fn validity_arguments() {
    let eta0 = [1.0, -2.0, 1.0];
    assert_eq!(
        validity_bound(1, &[0.0, -1.0], &[], 0.1),
        Err(Error::StartInsideObstacle { h: 0.0 })
    );
    assert_eq!(
        validity_bound(1, &[-0.5, 1.0], &[], 0.1),
        Err(Error::StartInsideObstacle { h: -0.5 })
    );
    // p_1 = 1 < b_1 = 2.1: v_1 = h' + p_1 h = -1 <= 0.
    assert_eq!(
        validity_bound(2, &eta0, &[1.0], 0.1),
        Err(Error::NonPositiveV {
            index: 1,
            value: -1.0
        })
    );
    // The last bound checks v_{r-1} too: p_2 = 1 < b_2 = 5.1 after p_1 = 3 (v_1 = 1,
    // v_1' = -5): v_2 = -5 + 1 = -4.
    assert_eq!(
        validity_bound(3, &eta0, &[3.0, 1.0], 0.1),
        Err(Error::NonPositiveV {
            index: 2,
            value: -4.0
        })
    );
    assert!(matches!(
        sequential_poles(&eta0, 0.1, |_, _| 0.5),
        Err(Error::NonPositiveV { index: 1, .. })
    ));
    assert!(matches!(
        sequential_poles(&eta0, 0.1, |_, _| f64::NAN),
        Err(Error::NonFinite { name: "p", .. })
    ));
    assert_eq!(
        validity_bound(0, &eta0, &[], 0.1),
        Err(Error::InvalidBoundIndex { i: 0, r: 3 })
    );
    assert_eq!(
        validity_bound(4, &eta0, &[1.0; 3], 0.1),
        Err(Error::InvalidBoundIndex { i: 4, r: 3 })
    );
    assert_eq!(
        validity_bound(3, &eta0, &[3.0], 0.1),
        Err(Error::TooShort {
            name: "p",
            min: 2,
            got: 1
        })
    );
    for eps in [0.0, -0.1, f64::NAN] {
        assert!(matches!(
            validity_bound(1, &eta0, &[], eps),
            Err(Error::InvalidEps { .. })
        ));
    }
    assert_eq!(
        validity_bound(1, &[], &[], 0.1),
        Err(Error::InvalidOrder {
            r: 0,
            max: MAX_ORDER
        })
    );
    assert!(matches!(
        validity_bound(1, &[1.0, f64::NAN], &[], 0.1),
        Err(Error::NonFinite {
            name: "eta0",
            index: 1,
            ..
        })
    ));
    let mut p_bar = [0.0; 3];
    assert_eq!(
        validity_bound_vjp(1, &eta0, &[], 0.1, 1.0, &mut [0.0; 2], &mut p_bar),
        Err(Error::LengthMismatch {
            name: "eta0_bar",
            expected: 3,
            got: 2
        })
    );
    assert_eq!(
        validity_bound_vjp(
            3,
            &eta0,
            &[3.0, 6.0],
            0.1,
            1.0,
            &mut [0.0; 3],
            &mut [0.0; 1]
        ),
        Err(Error::TooShort {
            name: "p_bar",
            min: 2,
            got: 1
        })
    );
    assert!(matches!(
        validity_bound_vjp(1, &eta0, &[], 0.1, f64::NAN, &mut [0.0; 3], &mut p_bar),
        Err(Error::NonFinite { name: "b_bar", .. })
    ));
    assert_eq!(
        v(2, &[1.0, 2.0], &[1.0, 1.0]),
        Err(Error::TooShort {
            name: "h_derivs",
            min: 3,
            got: 2
        })
    );
    assert_eq!(
        v(MAX_ORDER + 1, &[1.0; 10], &[1.0; 9]),
        Err(Error::InvalidOrder {
            r: MAX_ORDER + 1,
            max: MAX_ORDER
        })
    );
}

#[test]
fn intersample_arguments() {
    let obs = Ellipse::new(E, 2).unwrap();
    let x = [1.0, 0.0, 0.0, 0.0];
    let chain3 = IntegratorChain::new(3, 2, 0.1).unwrap();
    assert_eq!(
        obs.intersample_min(&chain3, &[0.0; 6], &[0.0; 2]),
        Err(Error::OrderMismatch {
            barrier: 2,
            chain: 3
        })
    );
    let chain1d = IntegratorChain::new(2, 1, 0.1).unwrap();
    assert_eq!(
        obs.intersample_min(&chain1d, &[0.0; 2], &[0.0]),
        Err(Error::DimMismatch {
            expected: 2,
            got: 1
        })
    );
    let chain = IntegratorChain::new(2, 2, 0.1).unwrap();
    assert_eq!(
        obs.intersample_min(&chain, &x, &[0.0; 3]),
        Err(Error::Dynamics(dynamics::Error::LengthMismatch {
            name: "u",
            expected: 2,
            got: 3
        }))
    );
    for s_max in [0.0, -1.0, f64::INFINITY] {
        assert!(matches!(
            polynomial_min(&[1.0], s_max),
            Err(Error::InvalidInterval { .. })
        ));
    }
    assert_eq!(
        polynomial_min(&[], 1.0),
        Err(Error::TooShort {
            name: "coeffs",
            min: 1,
            got: 0
        })
    );
    assert_eq!(
        polynomial_min(&[1.0; 18], 1.0),
        Err(Error::LengthMismatch {
            name: "coeffs",
            expected: 17,
            got: 18
        })
    );
    assert!(matches!(
        polynomial_min(&[1.0, f64::NAN], 1.0),
        Err(Error::NonFinite {
            name: "coeffs",
            index: 1,
            ..
        })
    ));
}
