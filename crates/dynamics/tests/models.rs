//! The unicycle and the drag point mass: vector fields computed by hand, motions with
//! closed-form solutions, the exact constructor errors, drag slowing a coasting mass, and
//! the properties of the smoothed speed `|v|_s = sqrt(|v|^2 + sigma^2) - sigma`.

mod common;

use common::{assert_all_close, close};
use dynamics::{Drag, Error, MAX_SUBSTEPS, PointMassDrag, System, Unicycle};
use proptest::prelude::*;

#[test]
fn unicycle_vector_field_by_hand() {
    let car = Unicycle::new(0.1, 2).unwrap();
    // Heading +x at 2 m/s, accelerating 0.5, turning right at 0.3 rad/s.
    assert_eq!(
        car.vector_field(&[1.0, 2.0, 0.0, 2.0], &[0.5, -0.3]),
        [2.0, 0.0, -0.3, 0.5]
    );
    // Heading -y, reversing at 1.5 m/s: moves towards +y.
    let th = -std::f64::consts::FRAC_PI_2;
    assert_eq!(
        car.vector_field(&[0.0, 0.0, th, -1.5], &[0.0, 1.0]),
        [-1.5 * th.cos(), 1.5, 1.0, 0.0]
    );
    for th in [0.3, 2.0, -2.9] {
        let v = 0.8;
        assert_eq!(
            car.drift(&[5.0, -5.0, th, v]),
            [v * th.cos(), v * th.sin(), 0.0, 0.0]
        );
    }
    assert_eq!(
        car.input_matrix(&[1.0, 2.0, 3.0, 4.0]),
        [[0.0, 0.0], [0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]
    );
    assert_eq!(
        (
            car.dt(),
            car.substeps(),
            car.position_dim(),
            car.chain_order()
        ),
        (0.1, 2, 2, None)
    );
}

#[test]
fn unicycle_motions_with_closed_forms() {
    let car = Unicycle::new(0.1, 4).unwrap();
    // Straight line under constant acceleration: RK4 integrates the quadratic exactly.
    let x = car.step(&[1.0, 2.0, 0.0, 3.0], &[2.0, 0.0]);
    assert_all_close(&x, &[1.0 + 0.3 + 0.01, 2.0, 0.0, 3.2], 1e-15, "straight");
    // Constant speed and turn rate: an arc of radius v / omega, to the left for omega > 0.
    let (v, omega, th0) = (2.0, 1.5, 0.4);
    let mut x = [0.0, 0.0, th0, v];
    for _ in 0..10 {
        x = car.step(&x, &[0.0, omega]);
    }
    let th = th0 + omega;
    let want = [
        v / omega * (th.sin() - th0.sin()),
        -v / omega * (th.cos() - th0.cos()),
        th,
        v,
    ];
    assert_all_close(&x, &want, 1e-8, "arc");
    // After the turn the position is to the left of the start heading.
    let left = [-th0.sin(), th0.cos()];
    assert!(x[0] * left[0] + x[1] * left[1] > 0.0);
}

#[test]
fn unicycle_constructor_errors_are_exact() {
    for dt in [0.0, -0.1, f64::INFINITY] {
        assert_eq!(Unicycle::new(dt, 1), Err(Error::InvalidDt { dt }));
    }
    assert!(matches!(Unicycle::new(f64::NAN, 1), Err(Error::InvalidDt { dt }) if dt.is_nan()));
    for substeps in [0, MAX_SUBSTEPS + 1, usize::MAX] {
        assert_eq!(
            Unicycle::new(0.1, substeps),
            Err(Error::InvalidSubsteps {
                substeps,
                max: MAX_SUBSTEPS
            })
        );
    }
    assert!(Unicycle::new(0.1, MAX_SUBSTEPS).is_ok());
    // dt is checked first.
    assert_eq!(Unicycle::new(-1.0, 0), Err(Error::InvalidDt { dt: -1.0 }));
    assert_eq!(
        Unicycle::new(0.1, 65).unwrap_err().to_string(),
        "substeps must be in 1..=64, got 65"
    );
}

fn drag(c_lin: f64, c_quad: f64, sigma: f64) -> Drag {
    Drag {
        c_lin,
        c_quad,
        sigma,
    }
}

#[test]
fn drag_vector_fields_by_hand() {
    // |v| = 4, sigma = 3: |v|_s = 5 - 3 = 2, so the drag rate is 0.25 * 2 + 0.5 = 1.
    let sys = PointMassDrag::<4, 2>::new(drag(0.5, 0.25, 3.0), 0.1, 1).unwrap();
    assert_eq!(
        sys.vector_field(&[1.0, -1.0, 4.0, 0.0], &[1.0, 2.0]),
        [4.0, 0.0, -3.0, 2.0]
    );
    assert_eq!(sys.drag(), drag(0.5, 0.25, 3.0));
    // At rest there is no drag whatever the coefficients.
    assert_eq!(
        sys.vector_field(&[1.0, -1.0, 0.0, 0.0], &[1.0, 2.0]),
        [0.0, 0.0, 1.0, 2.0]
    );
    // |v| = 3, sigma = 4: |v|_s = 1, rate 1 (quadratic drag only).
    let sys = PointMassDrag::<6, 3>::new(drag(0.0, 1.0, 4.0), 0.1, 1).unwrap();
    assert_eq!(
        sys.vector_field(&[0.0, 0.0, 0.0, 1.0, 2.0, -2.0], &[0.5, 0.0, -1.0]),
        [1.0, 2.0, -2.0, -0.5, -2.0, 1.0]
    );
    // One dimension, backwards: |v| = 3, sigma = 4, rate 2 * 1 + 1 = 3, so v' = u + 9.
    let sys = PointMassDrag::<2, 1>::new(drag(1.0, 2.0, 4.0), 0.1, 1).unwrap();
    assert_eq!(sys.vector_field(&[7.0, -3.0], &[0.5]), [-3.0, 9.5]);
    assert_eq!(sys.input_matrix(&[7.0, -3.0]), [[0.0], [1.0]], "g = [0; I]");
    assert_eq!(
        (
            sys.dt(),
            sys.substeps(),
            sys.position_dim(),
            sys.chain_order()
        ),
        (0.1, 1, 1, None)
    );
}

#[test]
fn drag_constructor_errors_are_exact() {
    let ok = Drag::default();
    let shape = |states, inputs| Error::ChainShape {
        states,
        inputs,
        max_order: 2,
    };
    assert_eq!(PointMassDrag::<4, 1>::new(ok, 0.1, 1), Err(shape(4, 1)));
    assert_eq!(PointMassDrag::<2, 2>::new(ok, 0.1, 1), Err(shape(2, 2)));
    assert_eq!(PointMassDrag::<0, 0>::new(ok, 0.1, 1), Err(shape(0, 0)));
    let coef = |name, value| Error::InvalidParameter {
        name,
        value,
        reason: "a drag coefficient must be finite and non-negative",
    };
    let sigma = |value| Error::InvalidParameter {
        name: "sigma",
        value,
        reason: "the smoothing speed must be finite and positive",
    };
    let new = |d: Drag| PointMassDrag::<4, 2>::new(d, 0.1, 1);
    assert_eq!(new(drag(-0.1, 0.5, 0.1)), Err(coef("c_lin", -0.1)));
    assert_eq!(new(drag(0.1, -1.0, 0.1)), Err(coef("c_quad", -1.0)));
    assert_eq!(
        new(drag(0.1, f64::INFINITY, 0.1)),
        Err(coef("c_quad", f64::INFINITY))
    );
    assert!(matches!(
        new(drag(f64::NAN, 0.5, 0.1)),
        Err(Error::InvalidParameter { name: "c_lin", value, .. }) if value.is_nan()
    ));
    for s in [0.0, -0.1, f64::INFINITY] {
        assert_eq!(new(drag(0.1, 0.5, s)), Err(sigma(s)));
    }
    // Zero coefficients are allowed (no drag at all).
    assert!(new(drag(0.0, 0.0, 0.1)).is_ok());
    for dt in [0.0, -1.0, f64::NEG_INFINITY] {
        assert_eq!(
            PointMassDrag::<4, 2>::new(ok, dt, 1),
            Err(Error::InvalidDt { dt })
        );
    }
    for substeps in [0, MAX_SUBSTEPS + 1] {
        assert_eq!(
            PointMassDrag::<4, 2>::new(ok, 0.1, substeps),
            Err(Error::InvalidSubsteps {
                substeps,
                max: MAX_SUBSTEPS
            })
        );
    }
    // The order of the checks: shape, coefficients, sigma, dt, substeps.
    assert_eq!(
        PointMassDrag::<4, 1>::new(drag(-1.0, 0.0, 0.0), -1.0, 0),
        Err(shape(4, 1))
    );
    assert_eq!(new(drag(0.1, -1.0, 0.0)), Err(coef("c_quad", -1.0)));
    assert_eq!(
        PointMassDrag::<4, 2>::new(drag(0.1, 0.1, 0.0), -1.0, 0),
        Err(sigma(0.0))
    );
    assert_eq!(
        PointMassDrag::<4, 2>::new(ok, -1.0, 0),
        Err(Error::InvalidDt { dt: -1.0 })
    );
    assert_eq!(
        new(drag(0.1, 0.5, -0.1)).unwrap_err().to_string(),
        "sigma = -0.1: the smoothing speed must be finite and positive"
    );
}

fn speed(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

#[test]
fn drag_slows_a_coasting_mass_monotonically() {
    let sys = PointMassDrag::<4, 2>::new(Drag::default(), 0.05, 2).unwrap();
    let mut x = [0.0, 0.0, 3.0, -4.0];
    let mut last = speed(&x[2..]);
    let mut travelled = 0.0;
    for step in 0..400 {
        let next = sys.step(&x, &[0.0, 0.0]);
        let now = speed(&next[2..]);
        assert!(
            now < last && now > 0.0,
            "step {step}: speed {last} -> {now}"
        );
        // Drag acts along -v: the heading is kept and the mass moves forward.
        assert!(
            close(next[2] * 4.0, -next[3] * 3.0, 1e-12),
            "heading changed: {next:?}"
        );
        let moved = speed(&[next[0] - x[0], next[1] - x[1]]);
        assert!(moved > 0.0 && next[0] > x[0] && next[1] < x[1]);
        travelled += moved;
        last = now;
        x = next;
    }
    // Linear drag alone bounds the coasting distance by |v0| / c_lin = 50 m.
    assert!(travelled < 50.0, "{travelled}");
}

#[test]
fn coasting_with_closed_forms() {
    // Linear drag only: v = v0 e^(-c t), p = p0 + v0 (1 - e^(-c t)) / c.
    let c = 0.7;
    let sys = PointMassDrag::<2, 1>::new(drag(c, 0.0, 0.1), 0.05, 2).unwrap();
    let mut x = [1.0, 2.0];
    for _ in 0..40 {
        x = sys.step(&x, &[0.0]);
    }
    let e = (-c * 2.0f64).exp();
    assert_all_close(
        &x,
        &[1.0 + 2.0 * (1.0 - e) / c, 2.0 * e],
        1e-9,
        "linear drag",
    );
    // Quadratic drag with a negligible smoothing: |v|' = -c |v|^2, so
    // |v| = |v0| / (1 + c |v0| t) and the distance is ln(1 + c |v0| t) / c.
    let sys = PointMassDrag::<4, 2>::new(drag(0.0, c, 1e-12), 0.01, 4).unwrap();
    let mut x = [0.0, 0.0, 0.6, 0.8];
    for _ in 0..200 {
        x = sys.step(&x, &[0.0, 0.0]);
    }
    let s = 1.0 / (1.0 + c * 2.0);
    let dist = (1.0 + c * 2.0f64).ln() / c;
    assert_all_close(
        &x,
        &[0.6 * dist, 0.8 * dist, 0.6 * s, 0.8 * s],
        1e-9,
        "quadratic drag",
    );
}

/// `|v|_s` read back from the drift of a mass with quadratic drag only:
/// `v' = -|v|_s v`.
fn smoothed_speed<const N: usize, const D: usize>(sigma: f64, v: &[f64; D]) -> f64 {
    let sys = PointMassDrag::<N, D>::new(drag(0.0, 1.0, sigma), 0.1, 1).unwrap();
    let mut x = [0.0; N];
    x[D..].copy_from_slice(v);
    let f = sys.drift(&x);
    let (k, vk) = (0..D)
        .map(|i| (i, v[i]))
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        .unwrap();
    -f[D + k] / vk
}

proptest! {
    #![proptest_config(common::proptest_config(512, "tests/models.proptest-regressions"))]

    /// `|v| - sigma < |v|_s <= |v|`, the closed form, and `|v|_s` grows with `|v|`.
    #[test]
    fn smoothed_speed_bounds(
        v in prop::array::uniform3(prop_oneof![-1.0f64..1.0, -1e3f64..1e3, -1e-4f64..1e-4]),
        sigma in prop_oneof![1e-3f64..10.0, Just(1e-9)],
        grow in 1.0f64..4.0,
    ) {
        prop_assume!(speed(&v) > 0.0);
        let s = smoothed_speed::<6, 3>(sigma, &v);
        let n = speed(&v);
        let want = (n * n + sigma * sigma).sqrt() - sigma;
        prop_assert!(close(s, want, 1e-12 * (1.0 + n / sigma)), "{s} vs {want}");
        let tol = 1e-15 * n.max(sigma);
        prop_assert!(s <= n + tol && s > n - sigma - tol, "|v| {n}, |v|_s {s}, sigma {sigma}");
        let faster = smoothed_speed::<6, 3>(sigma, &v.map(|c| c * grow));
        prop_assert!(faster >= s, "{faster} < {s}");
    }
}

#[test]
fn smoothed_speed_at_rest_and_at_speed() {
    let sigma = 0.5;
    // Zero at rest, quadratic near rest (|v|^2 / (2 sigma)).
    let v = 1e-4;
    let s = smoothed_speed::<2, 1>(sigma, &[v]);
    assert!((s / (v * v / (2.0 * sigma)) - 1.0).abs() < 1e-6, "{s}");
    assert_eq!(smoothed_speed::<2, 1>(sigma, &[1e-300]), 0.0);
    // At |v| = sigma the gap is (2 - sqrt 2) sigma, above sigma / 2.
    let s = smoothed_speed::<2, 1>(sigma, &[sigma]);
    assert!(close(sigma - s, (2.0 - 2f64.sqrt()) * sigma, 1e-15), "{s}");
    // Fast: the gap tends to sigma, the ratio to one.
    let v = 1e4;
    let s = smoothed_speed::<2, 1>(sigma, &[-v]);
    assert!(
        close(v - s, sigma - sigma * sigma / (2.0 * v), 1e-9),
        "{}",
        v - s
    );
    assert!((s / v - 1.0).abs() < 1e-4);
}
