//! Rounding of `h` next to the boundary of thin rotated ellipses, against a double-double
//! reference, and the margin floor of the rows.
//!
//! Near a tip of an ellipse with weights `l_min << l_max`, the terms of `w^T Q w` are of
//! order `l_max / l_min` while `h` is near zero: evaluated that way, `h` loses about
//! `1e-16 l_max / l_min` (`1e-4` at an aspect ratio `1e12`). Every evaluation the filter and
//! the audit use (`Ellipse::h`, `Quadric::h`, the chain closed form of the Lie derivatives,
//! the exact intersample minimum) goes through the factored form instead, and must stay
//! within a few `f64::EPSILON` times the barrier's `rounding_scale`
//! (`1 + sqrt(l_max / l_min)`), the scale of the rows' margin floor.

use dynamics::DoubleIntegrator2D;
use ecbf::{
    Barrier, Circle, Ellipse, FilterConfig, MARGIN_FLOOR, RowOptions, SafetyFilter, Shape, lie,
    step_min,
};
use proptest::prelude::*;

/// A double-double `hi + lo` (`|lo| <= ulp(hi) / 2`).
#[derive(Clone, Copy, Debug)]
struct Dd(f64, f64);

fn two_sum(a: f64, b: f64) -> Dd {
    let s = a + b;
    let bb = s - a;
    Dd(s, (a - (s - bb)) + (b - bb))
}

fn add(a: Dd, b: Dd) -> Dd {
    let s = two_sum(a.0, b.0);
    let lo = s.1 + a.1 + b.1;
    two_sum(s.0, lo)
}

fn mul(a: Dd, b: Dd) -> Dd {
    let p = a.0 * b.0;
    let e = a.0.mul_add(b.0, -p) + (a.0 * b.1 + a.1 * b.0);
    two_sum(p, e)
}

fn dd(v: f64) -> Dd {
    Dd(v, 0.0)
}

fn neg(a: Dd) -> Dd {
    Dd(-a.0, -a.1)
}

/// `h(y)` of the ellipse `[cx, cy, l1, l2, theta]` with `(s, c) = theta.sin_cos()` (the
/// library's own rotation), in double-double: exact to about `1e-32` relative to its terms.
fn h_reference(e: [f64; 5], y: [f64; 2]) -> f64 {
    let (s, c) = e[4].sin_cos();
    let w0 = two_sum(y[0], -e[0]);
    let w1 = two_sum(y[1], -e[1]);
    let z0 = add(mul(w0, dd(c)), neg(mul(w1, dd(s))));
    let z1 = add(mul(w0, dd(s)), mul(w1, dd(c)));
    let h = add(
        add(mul(mul(z0, z0), dd(e[2])), mul(mul(z1, z1), dd(e[3]))),
        dd(-1.0),
    );
    h.0 + h.1
}

/// A thin ellipse (weights `1` and `10^decades`, either way round, rotated by `theta`,
/// centred at `c`) and a point near a tip, `(1 + delta)` times a boundary point at the
/// angle `phi` from the long axis.
fn case() -> impl Strategy<Value = ([f64; 5], [f64; 2])> {
    (
        0u32..=12,
        any::<bool>(),
        -3.2f64..3.2,
        prop::array::uniform2(-10.0f64..10.0),
        -0.01f64..0.01,
        -1e-3f64..1e-3,
    )
        .prop_map(|(decades, swap, theta, c, phi, delta)| {
            let thin = 10f64.powi(decades as i32);
            let (l1, l2) = if swap { (thin, 1.0) } else { (1.0, thin) };
            // Body coordinates: the long axis is the one of weight 1.
            let (zl, zs) = (phi.cos() * (1.0 + delta), phi.sin() / thin.sqrt());
            let (z0, z1) = if swap { (zs, zl) } else { (zl, zs) };
            // y = c + R^T z, R = [[cos, -sin], [sin, cos]].
            let (s, co) = theta.sin_cos();
            let y = [c[0] + co * z0 + s * z1, c[1] - s * z0 + co * z1];
            ([c[0], c[1], l1, l2, theta], y)
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Every evaluation of `h` the rows and the audit use stays within `8 eps` times the
    /// rounding scale of the double-double reference.
    #[test]
    fn h_near_a_tip_is_accurate_to_the_rounding_scale((e, y) in case()) {
        let obs = Ellipse::new(e).unwrap();
        let h_ref = h_reference(e, y);
        let tol = 8.0 * f64::EPSILON * Barrier::<4>::rounding_scale(&obs);
        let x = [y[0], y[1], 0.0, 0.0];
        let di = DoubleIntegrator2D::new(0.02).unwrap();
        let values = [
            ("Ellipse::h", Barrier::<4>::h(&obs, &x)),
            ("Quadric::h", Barrier::<4>::quadric(&obs).unwrap().h(&y)),
            ("lie eta_0", lie(&di, &obs, &x, 2, 0.0).unwrap().eta[0]),
            // At rest with u = 0, h is constant over the step.
            ("step_min", step_min(&di, &obs, &x, &[0.0, 0.0]).unwrap().h_min),
        ];
        for (name, h) in values {
            prop_assert!(
                (h - h_ref).abs() <= tol,
                "{name}: {h:e} vs {h_ref:e} (tol {tol:e}, e = {e:?}, y = {y:?})"
            );
        }
    }
}

/// The rounding scales of the shipped shapes, and the margins the rows use with them.
#[test]
fn margin_floor_follows_the_rounding_scale() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let zero = RowOptions::default();
    assert_eq!(zero.margin, 0.0);
    let needle = Shape::Ellipse(Ellipse::new([0.0, 0.0, 1e12, 1.0, 0.3]).unwrap());
    assert_eq!(Barrier::<4>::rounding_scale(&needle), 1.0 + 1e6);
    assert_eq!(zero.margin_for(&di, &needle), (1.0 + 1e6) * MARGIN_FLOOR);
    let wall = Shape::new(ecbf::ShapeKind::HalfPlane, &[0.0, 2.0, -7.0]).unwrap();
    assert_eq!(Barrier::<4>::rounding_scale(&wall), 8.0);
    let triangle = Shape::new(ecbf::ShapeKind::Polygon, &[0.0, 0.0, 3.0, 0.0, 3.0, 4.0]).unwrap();
    assert_eq!(Barrier::<4>::rounding_scale(&triangle), 6.0);
    let disc = Shape::Circle(Circle::new(&[0.0, 0.0, 1.0]).unwrap());
    assert_eq!(Barrier::<4>::rounding_scale(&disc), 2.0);
    // A margin above the floor is kept; without the sampled-data row there is no floor.
    let set = RowOptions {
        margin: 1e-3,
        ..RowOptions::default()
    };
    assert_eq!(set.margin_for(&di, &needle), 1e-3);
    let off = RowOptions {
        sampled_data: false,
        ..RowOptions::default()
    };
    assert_eq!(off.margin_for(&di, &needle), 0.0);
}

/// The filter's rows and its start check use the floored margin: at a state on the floor's
/// level set of a circle (`h = 2 MARGIN_FLOOR`) the ECBF row's `b` is `L_f^2 h` alone,
/// and the start is refused just inside it.
#[test]
fn the_filter_enforces_the_floor() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let disc = Shape::Circle(Circle::new(&[0.0, 0.0, 1.0]).unwrap());
    let f = SafetyFilter::new(di, vec![disc], 2, &[1.0, 2.0], FilterConfig::default()).unwrap();
    let floor = 2.0 * MARGIN_FLOOR;
    // At rest at |y|^2 = 1 + floor + 1e-9: eta_0 = 1e-9 (to rounding), eta_1 = 0.
    let y = (1.0 + floor + 1e-9_f64).sqrt();
    let out = f.filter(&[y, 0.0, 0.0, 0.0], &[0.0, 0.0]).unwrap();
    // b = L_f^2 h + k_0 eta_0 = 0 + 2 * 1e-9 (k = (2, 3)); the sampled row is far larger.
    assert!((out.rows[0].b - 2e-9).abs() < 1e-15, "{:?}", out.rows);
    f.check_start(&[y, 0.0, 0.0, 0.0]).unwrap();
    let inside = (1.0 + floor - 1e-11_f64).sqrt();
    assert!(f.check_start(&[inside, 0.0, 0.0, 0.0]).is_err());
}
