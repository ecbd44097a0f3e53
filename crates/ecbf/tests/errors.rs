//! Every typed error of the gains, the validity bounds and the constraint row is produced
//! and asserted with its values (the shapes, Lie derivatives, step minimum and filter
//! errors are in their own test files).

use dynamics::{DoubleIntegrator2D, Unicycle};
use ecbf::{
    Circle, ConstraintRow, Error, MAX_ORDER, RowOptions, constraint_row, constraint_row_vjp,
    k_alpha, k_alpha_jacobian, k_alpha_vjp, row_vjp_theta, row_vjp_x, row_with_gains,
    sequential_poles, v, validity_bound, validity_bound_vjp,
};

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
fn row_arguments() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let c = Circle::new(&[0.0, 0.0, 0.5]).unwrap();
    let x = [1.0, 0.0, -1.0, 0.0];
    let opts = RowOptions::default();
    for p in [&[][..], &[1.0; MAX_ORDER + 1][..]] {
        assert_eq!(
            constraint_row(&di, &c, &x, p, &opts),
            Err(Error::InvalidOrder {
                r: p.len(),
                max: MAX_ORDER
            })
        );
    }
    // A pole vector of the wrong order on the chain.
    assert_eq!(
        constraint_row(&di, &c, &x, &[1.0], &opts),
        Err(Error::OrderMismatch {
            barrier: 1,
            chain: 2
        })
    );
    assert!(matches!(
        constraint_row(&di, &c, &x, &[1.0, f64::NAN], &opts),
        Err(Error::NonFinite { name: "p", index: 1, value }) if value.is_nan()
    ));
    assert!(matches!(
        constraint_row(&di, &c, &[1.0, 0.0, f64::INFINITY, 0.0], &[1.0, 2.0], &opts),
        Err(Error::NonFinite {
            name: "x",
            index: 2,
            ..
        })
    ));
    for margin in [-1e-3, f64::INFINITY] {
        let bad = RowOptions {
            margin,
            sampled_data: true,
        };
        assert_eq!(
            constraint_row(&di, &c, &x, &[1.0, 2.0], &bad),
            Err(Error::InvalidMargin { margin })
        );
        assert_eq!(bad.validate(), Err(Error::InvalidMargin { margin }));
    }
    assert_eq!(
        RowOptions {
            margin: -0.5,
            sampled_data: false
        }
        .validate()
        .unwrap_err()
        .to_string(),
        "barrier margin must be finite and non-negative, got -0.5"
    );
    assert_eq!(
        RowOptions::default(),
        RowOptions {
            margin: 0.0,
            sampled_data: true
        }
    );
    let rb = ConstraintRow {
        a: [1.0, 0.0],
        b: 1.0,
    };
    let mut x_bar = [0.0; 4];
    assert_eq!(
        constraint_row_vjp(
            &di,
            &c,
            &x,
            &[1.0, 2.0],
            &opts,
            &rb,
            &mut x_bar,
            &mut [0.0; 3],
            None
        ),
        Err(Error::LengthMismatch {
            name: "p_bar",
            expected: 2,
            got: 3
        })
    );
    assert_eq!(
        constraint_row_vjp(
            &di,
            &c,
            &x,
            &[1.0, 2.0],
            &opts,
            &rb,
            &mut x_bar,
            &mut [0.0; 2],
            Some(&mut [0.0; 2])
        ),
        Err(Error::LengthMismatch {
            name: "theta_bar",
            expected: 3,
            got: 2
        })
    );
    let mut x_bar = [0.0; 4];
    let nan_a = ConstraintRow {
        a: [1.0, f64::NAN],
        b: 1.0,
    };
    assert!(matches!(
        constraint_row_vjp(
            &di,
            &c,
            &x,
            &[1.0, 2.0],
            &opts,
            &nan_a,
            &mut x_bar,
            &mut [0.0; 2],
            None
        ),
        Err(Error::NonFinite {
            name: "row_bar.a",
            index: 1,
            ..
        })
    ));
    let inf_b = ConstraintRow {
        a: [1.0, 0.0],
        b: f64::INFINITY,
    };
    assert_eq!(
        constraint_row_vjp(
            &di,
            &c,
            &x,
            &[1.0, 2.0],
            &opts,
            &inf_b,
            &mut x_bar,
            &mut [0.0; 2],
            None
        ),
        Err(Error::NonFinite {
            name: "row_bar.b",
            index: 0,
            value: f64::INFINITY
        })
    );
    // Nothing was added on these errors.
    assert_eq!(x_bar, [0.0; 4]);
    // The tape-level functions check the gains' order against the chain.
    let (_, tape) = row_with_gains(&di, &c, &x, &[2.0, 3.0], &opts).unwrap();
    assert_eq!(
        row_vjp_x(&di, &c, &x, &[2.0], &tape, &rb),
        Err(Error::OrderMismatch {
            barrier: 1,
            chain: 2
        })
    );
    assert_eq!(
        row_vjp_theta(&di, &c, &x, &[2.0, 3.0], &tape, &rb, &mut [0.0; 4]),
        Err(Error::LengthMismatch {
            name: "theta_bar",
            expected: 3,
            got: 4
        })
    );
    assert_eq!(
        row_with_gains(&di, &c, &x, &[], &opts).map(|_| ()),
        Err(Error::InvalidOrder {
            r: 0,
            max: MAX_ORDER
        })
    );
    // Off the chain, an order above the relative degree is the Lie error.
    let car = Unicycle::new(0.02, 1).unwrap();
    assert_eq!(
        constraint_row(&car, &c, &[1.0, 0.0, 0.0, 1.0], &[1.0, 2.0, 3.0], &opts),
        Err(Error::RelativeDegree {
            barrier: "circle",
            r: 3,
            order: 2
        })
    );
}

#[test]
fn row_vjp_leaves_the_buffers_alone_on_a_bad_theta_bar() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let c = Circle::new(&[0.0, 0.0, 0.5]).unwrap();
    let x = [1.0, 0.0, -1.0, 0.0];
    let rb = ConstraintRow {
        a: [1.0, 0.0],
        b: 1.0,
    };
    let (mut x_bar, mut p_bar) = ([0.0; 4], [0.0; 2]);
    let r = constraint_row_vjp(
        &di,
        &c,
        &x,
        &[1.0, 2.0],
        &RowOptions::default(),
        &rb,
        &mut x_bar,
        &mut p_bar,
        Some(&mut [0.0; 2]),
    );
    assert!(r.is_err());
    assert_eq!((x_bar, p_bar), ([0.0; 4], [0.0; 2]));
}
