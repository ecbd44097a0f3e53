//! The shipped shapes: `h` at hand-computed points inside, on and outside every shape, the
//! rotation convention, parameter validation (variant and values), `quadric()` and
//! `h_param` against `h`, the polygon's convexity check and its log-sum-exp bound, and
//! `Shape` / `ShapeKind` for every name.

mod common;

use std::f64::consts::{FRAC_PI_2, PI};

use common::{planar_shape, polygon_vertices, spatial_shape};
use ecbf::{
    Ball, Barrier, Circle, ConvexPolygon, DEFAULT_KAPPA, Ellipse, Ellipsoid, Error, HalfPlane,
    HalfSpace, MAX_VERTICES, Shape, ShapeKind, Sphere,
};
use proptest::prelude::*;

/// `h` of a planar barrier at the position `(px, py)` (velocity entries zero).
fn h2<B: Barrier<4>>(b: &B, px: f64, py: f64) -> f64 {
    b.h(&[px, py, 0.0, 0.0])
}

/// `h` of a spatial barrier at `y`.
fn h3<B: Barrier<6>>(b: &B, y: [f64; 3]) -> f64 {
    b.h(&[y[0], y[1], y[2], 0.0, 0.0, 0.0])
}

/// `h_param` with the barrier's own parameters.
fn h_param_own<const N: usize, B: Barrier<N>>(b: &B, x: &[f64; N]) -> f64 {
    b.h_param(x, b.params())
}

#[test]
fn ellipse_axis_aligned_exact_values() {
    // Semi-axes 1/sqrt(4) = 0.5 along x and 1/sqrt(0.25) = 2 along y, centre (1, 2).
    let e = Ellipse::new([1.0, 2.0, 4.0, 0.25, 0.0]).unwrap();
    assert_eq!(h2(&e, 1.0, 2.0), -1.0);
    assert_eq!(h2(&e, 1.5, 2.0), 0.0);
    assert_eq!(h2(&e, 0.5, 2.0), 0.0);
    assert_eq!(h2(&e, 1.0, 4.0), 0.0);
    assert_eq!(h2(&e, 1.0, 0.0), 0.0);
    assert_eq!(h2(&e, 2.0, 3.0), 3.25);
    assert_eq!(h2(&e, 0.0, 0.0), 4.0);
    assert_eq!(h2(&e, 1.25, 2.0), -0.75);
    assert_eq!(e.q(), [[4.0, 0.0], [0.0, 0.25]]);
    assert_eq!(e.e(), [1.0, 2.0, 4.0, 0.25, 0.0]);
    assert_eq!(h_param_own(&e, &[2.0, 3.0, 0.0, 0.0]), 3.25);
}

#[test]
fn ellipse_rotation_convention() {
    // theta = pi/2: Q = R^T diag(l1, l2) R = diag(l2, l1).
    let e = Ellipse::new([0.0, 0.0, 4.0, 1.0, FRAC_PI_2]).unwrap();
    let q = e.q();
    assert!(
        (q[0][0] - 1.0).abs() < 1e-15 && (q[1][1] - 4.0).abs() < 1e-15 && q[0][1].abs() < 1e-15
    );
    // The l1 axis (semi-axis 0.5) points along (cos theta, -sin theta), clockwise of +x for
    // theta > 0; the l2 axis (semi-axis 1) along (sin theta, cos theta).
    let th: f64 = 0.3;
    let (s, c) = th.sin_cos();
    let e = Ellipse::new([0.4, -0.7, 4.0, 1.0, th]).unwrap();
    let at = |a: f64, b: f64| h2(&e, 0.4 + a * c + b * s, -0.7 - a * s + b * c);
    assert!(at(0.5, 0.0).abs() < 1e-15, "{}", at(0.5, 0.0));
    assert!(at(-0.5, 0.0).abs() < 1e-15);
    assert!(at(0.0, 1.0).abs() < 1e-15);
    assert!(at(0.0, -1.0).abs() < 1e-15);
    assert!((at(1.0, 0.0) - 3.0).abs() < 1e-14);
    assert!((at(0.0, 2.0) - 3.0).abs() < 1e-14);
    assert!((at(0.0, 0.0) + 1.0).abs() < 1e-15);
    // The counter-clockwise image of the l1 axis is outside: (cos, +sin) * 0.5 has
    // h = 4 * 0.25 (cos^2 2 theta) + (sin 2 theta)^2 * 0.25 - 1 != 0.
    let ccw = h2(&e, 0.4 + 0.5 * c, -0.7 + 0.5 * s);
    let expected = 4.0 * 0.25 * (2.0 * th).cos().powi(2) + 0.25 * (2.0 * th).sin().powi(2) - 1.0;
    assert!(
        (ccw - expected).abs() < 1e-14 && ccw < -0.1,
        "{ccw} vs {expected}"
    );
    // Q12 = (l2 - l1) sin cos.
    assert!((e.q()[0][1] - (1.0 - 4.0) * s * c).abs() < 1e-15);
}

#[test]
fn ellipsoid_exact_values() {
    // Semi-axes 0.5, 1, 2 about (1, -1, 2).
    let e = Ellipsoid::new(&[1.0, -1.0, 2.0, 4.0, 1.0, 0.25]).unwrap();
    assert_eq!(h3(&e, [1.0, -1.0, 2.0]), -1.0);
    assert_eq!(h3(&e, [1.5, -1.0, 2.0]), 0.0);
    assert_eq!(h3(&e, [1.0, 0.0, 2.0]), 0.0);
    assert_eq!(h3(&e, [1.0, -1.0, 4.0]), 0.0);
    assert_eq!(h3(&e, [1.0, -1.0, 0.0]), 0.0);
    assert_eq!(h3(&e, [2.0, 0.0, 4.0]), 5.0);
    assert_eq!(h3(&e, [1.25, -1.0, 2.0]), -0.75);
    assert_eq!(h_param_own(&e, &[2.0, 0.0, 4.0, 0.0, 0.0, 0.0]), 5.0);
}

#[test]
fn ball_exact_values() {
    let c = Circle::new(&[1.0, 0.0, 0.5]).unwrap();
    assert_eq!(h2(&c, 2.0, 0.0), 3.0);
    assert_eq!(h2(&c, 1.5, 0.0), 0.0);
    assert_eq!(h2(&c, 1.0, -0.5), 0.0);
    assert_eq!(h2(&c, 1.0, 0.0), -1.0);
    assert_eq!(h2(&c, 1.25, 0.0), -0.75);
    assert_eq!(h_param_own(&c, &[2.0, 0.0, 0.0, 0.0]), 3.0);
    let s = Sphere::new(&[0.0, 0.0, 1.0, 2.0]).unwrap();
    assert_eq!(h3(&s, [0.0, 0.0, 3.0]), 0.0);
    assert_eq!(h3(&s, [2.0, 0.0, 1.0]), 0.0);
    assert_eq!(h3(&s, [0.0, -2.0, 1.0]), 0.0);
    assert_eq!(h3(&s, [0.0, 0.0, 1.0]), -1.0);
    assert_eq!(h3(&s, [4.0, 0.0, 1.0]), 3.0);
    assert_eq!(h3(&s, [1.0, 0.0, 1.0]), -0.75);
    // A one-dimensional ball (an interval): [c, radius].
    let b = Ball::<1>::new(&[1.0, 2.0]).unwrap();
    assert_eq!(b.h(&[5.0, 0.0]), 3.0);
    assert_eq!(b.h(&[-1.0, 0.0]), 0.0);
    assert_eq!(b.h(&[1.0, 0.0]), -1.0);
}

#[test]
fn half_space_exact_values() {
    // Stay above y = -0.5: n = (0, 2) (not unit), offset -0.5.
    let w = HalfPlane::new(&[0.0, 2.0, -0.5]).unwrap();
    assert_eq!(h2(&w, 3.0, 0.25), 0.75);
    assert_eq!(h2(&w, -7.0, -0.5), 0.0);
    assert_eq!(h2(&w, 7.0, -1.0), -0.5);
    assert_eq!(h_param_own(&w, &[3.0, 0.25, 0.0, 0.0]), 0.75);
    // n = (3, 4): unit normal (0.6, 0.8), safe where 0.6 x + 0.8 y >= 1.
    let w = HalfPlane::new(&[3.0, 4.0, 1.0]).unwrap();
    assert!((h2(&w, 1.0, 1.0) - 0.4).abs() < 1e-15);
    assert!(h2(&w, 1.0 / 0.6, 0.0).abs() < 1e-15);
    assert!((h2(&w, 0.0, 0.0) + 1.0).abs() < 1e-15);
    // Safe below z = -1: n = (0, 0, -2), offset 1.
    let w = HalfSpace::<3>::new(&[0.0, 0.0, -2.0, 1.0]).unwrap();
    assert_eq!(h3(&w, [0.0, 0.0, -3.0]), 2.0);
    assert_eq!(h3(&w, [5.0, 5.0, -1.0]), 0.0);
    assert_eq!(h3(&w, [0.0, 0.0, 0.0]), -1.0);
}

/// `s_i(y)`, the signed distances to the edge lines (positive outside), from the vertices.
fn edge_distances(v: &[f64], y: [f64; 2]) -> Vec<f64> {
    let n = v.len() / 2;
    (0..n)
        .map(|i| {
            let j = (i + 1) % n;
            let (ex, ey) = (v[2 * j] - v[2 * i], v[2 * j + 1] - v[2 * i + 1]);
            let len = (ex * ex + ey * ey).sqrt();
            (ey * (y[0] - v[2 * i]) - ex * (y[1] - v[2 * i + 1])) / len
        })
        .collect()
}

const SQUARE: [f64; 8] = [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0];

#[test]
fn polygon_values() {
    let kappa = 50.0;
    let sq = ConvexPolygon::new(&SQUARE, kappa).unwrap();
    assert_eq!(sq.kappa(), 50.0);
    assert_eq!(sq.approximation_error(), 4f64.ln() / 50.0);
    // At the centre every s_i = -0.5: h = -0.5 exactly up to rounding.
    assert!((h2(&sq, 0.5, 0.5) + 0.5).abs() < 1e-15);
    // Right of the square, s = [-0.5, 1, -0.5, -2]: the formula written out.
    let lse = |s: &[f64]| s.iter().map(|si| (kappa * si).exp()).sum::<f64>().ln() / kappa;
    let y = [2.0, 0.5];
    let s = edge_distances(&SQUARE, y);
    assert_eq!(s, vec![-0.5, 1.0, -0.5, -2.0]);
    let expected = lse(&s) - 4f64.ln() / kappa;
    assert!((h2(&sq, y[0], y[1]) - expected).abs() < 1e-15);
    // Beyond a corner two edges tie: h = d - ln(2) / kappa up to e^{-kappa}.
    let d = 0.3;
    assert!((h2(&sq, 1.0 + d, 1.0 + d) - (d - 2f64.ln() / kappa)).abs() < 1e-12);
    // On an edge's midpoint (the true boundary) h is negative: the safe set is inside the
    // true complement.
    assert!(h2(&sq, 1.0, 0.5) < 0.0 && h2(&sq, 1.0, 0.5) > -4f64.ln() / kappa);
    // The true boundary moved outward by ln(V) / kappa contains {h >= 0}.
    assert!(h2(&sq, 1.0 + 4f64.ln() / kappa, 0.5) >= 0.0);
    assert_eq!(h_param_own(&sq, &[2.0, 0.5, 0.0, 0.0]), h2(&sq, 2.0, 0.5));
}

#[test]
fn parameter_validation_ellipse() {
    assert!(matches!(
        Ellipse::new([0.0, f64::NAN, 4.0, 4.0, 0.0]),
        Err(Error::NonFiniteParameter { shape: "ellipse", index: 1, value }) if value.is_nan()
    ));
    assert_eq!(
        Ellipse::new([0.0, 0.0, 4.0, 4.0, f64::INFINITY]),
        Err(Error::NonFiniteParameter {
            shape: "ellipse",
            index: 4,
            value: f64::INFINITY
        })
    );
    assert_eq!(
        Ellipse::new([0.0, 0.0, 0.0, 4.0, 0.0]),
        Err(Error::NonPositiveParameter {
            shape: "ellipse",
            name: "l1",
            value: 0.0
        })
    );
    assert_eq!(
        Ellipse::new([0.0, 0.0, 4.0, -1.0, 0.0]),
        Err(Error::NonPositiveParameter {
            shape: "ellipse",
            name: "l2",
            value: -1.0
        })
    );
    assert_eq!(
        Ellipse::from_slice(&[0.0; 4]),
        Err(Error::ParameterCount {
            shape: "ellipse",
            expected: 5,
            got: 4
        })
    );
    assert_eq!(
        Ellipse::from_slice(&[0.0; 6]),
        Err(Error::ParameterCount {
            shape: "ellipse",
            expected: 5,
            got: 6
        })
    );
    assert!(Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0]).is_ok());
    assert_eq!(
        Ellipse::new([0.0, 0.0, 0.0, 4.0, 0.0])
            .unwrap_err()
            .to_string(),
        "ellipse: l1 must be positive, got 0"
    );
}

#[test]
fn parameter_validation_other_shapes() {
    assert_eq!(
        Ellipsoid::new(&[0.0; 5]),
        Err(Error::ParameterCount {
            shape: "ellipsoid",
            expected: 6,
            got: 5
        })
    );
    assert_eq!(
        Ellipsoid::new(&[0.0, 0.0, 0.0, 1.0, 1.0, 0.0]),
        Err(Error::NonPositiveParameter {
            shape: "ellipsoid",
            name: "l3",
            value: 0.0
        })
    );
    assert_eq!(
        Ellipsoid::new(&[0.0, 0.0, 0.0, 1.0, -2.0, 1.0]),
        Err(Error::NonPositiveParameter {
            shape: "ellipsoid",
            name: "l2",
            value: -2.0
        })
    );
    assert_eq!(
        Ellipsoid::new(&[0.0, f64::NEG_INFINITY, 0.0, 1.0, 1.0, 1.0]),
        Err(Error::NonFiniteParameter {
            shape: "ellipsoid",
            index: 1,
            value: f64::NEG_INFINITY
        })
    );
    assert_eq!(
        Circle::new(&[0.0, 0.0]),
        Err(Error::ParameterCount {
            shape: "circle",
            expected: 3,
            got: 2
        })
    );
    assert_eq!(
        Circle::new(&[0.0, 0.0, 0.0]),
        Err(Error::NonPositiveParameter {
            shape: "circle",
            name: "radius",
            value: 0.0
        })
    );
    assert_eq!(
        Circle::new(&[0.0, 0.0, -1.0]),
        Err(Error::NonPositiveParameter {
            shape: "circle",
            name: "radius",
            value: -1.0
        })
    );
    assert!(matches!(
        Circle::new(&[0.0, 0.0, f64::NAN]),
        Err(Error::NonFiniteParameter { shape: "circle", index: 2, value }) if value.is_nan()
    ));
    assert_eq!(
        Sphere::new(&[0.0, 0.0, 0.0]),
        Err(Error::ParameterCount {
            shape: "sphere",
            expected: 4,
            got: 3
        })
    );
    assert_eq!(
        Sphere::new(&[0.0, 0.0, 0.0, -0.5]),
        Err(Error::NonPositiveParameter {
            shape: "sphere",
            name: "radius",
            value: -0.5
        })
    );
    assert_eq!(
        HalfPlane::new(&[0.0, 0.0, 1.0]),
        Err(Error::NonPositiveParameter {
            shape: "half-plane",
            name: "|n|",
            value: 0.0
        })
    );
    assert_eq!(
        HalfPlane::new(&[1.0, 0.0]),
        Err(Error::ParameterCount {
            shape: "half-plane",
            expected: 3,
            got: 2
        })
    );
    assert_eq!(
        HalfPlane::new(&[1.0, f64::INFINITY, 0.0]),
        Err(Error::NonFiniteParameter {
            shape: "half-plane",
            index: 1,
            value: f64::INFINITY
        })
    );
    assert_eq!(
        HalfSpace::<3>::new(&[1.0, 0.0, 0.0]),
        Err(Error::ParameterCount {
            shape: "half-space",
            expected: 4,
            got: 3
        })
    );
    assert_eq!(
        HalfSpace::<3>::new(&[0.0, 0.0, 0.0, 0.0]),
        Err(Error::NonPositiveParameter {
            shape: "half-space",
            name: "|n|",
            value: 0.0
        })
    );
}

#[test]
fn parameter_validation_polygon() {
    for n in [0usize, 2, 4, 7, 2 * MAX_VERTICES + 1, 2 * MAX_VERTICES + 2] {
        assert_eq!(
            ConvexPolygon::new(&vec![0.0; n], 10.0),
            Err(Error::PolygonVertexCount { got: n }),
            "{n} entries"
        );
    }
    // The message says what is allowed: 32 parameters is the most, not a requirement.
    assert_eq!(
        ConvexPolygon::new(&[0.0; 34], 10.0)
            .unwrap_err()
            .to_string(),
        "polygon: needs at least 3 and at most 16 vertices (an even number of 6 to 32 \
         parameters), got 34 parameters"
    );
    // 3 and 16 vertices (regular polygons) are accepted.
    for count in [3usize, MAX_VERTICES] {
        let v: Vec<f64> = (0..count)
            .flat_map(|i| {
                let a = std::f64::consts::TAU * i as f64 / count as f64;
                [a.cos(), a.sin()]
            })
            .collect();
        assert!(ConvexPolygon::new(&v, 10.0).is_ok(), "{count} vertices");
    }
    for kappa in [0.0, -1.0, f64::INFINITY] {
        assert_eq!(
            ConvexPolygon::new(&SQUARE, kappa),
            Err(Error::NonPositiveParameter {
                shape: "polygon",
                name: "kappa",
                value: kappa
            })
        );
    }
    assert!(matches!(
        ConvexPolygon::new(&SQUARE, f64::NAN),
        Err(Error::NonPositiveParameter { shape: "polygon", name: "kappa", value })
            if value.is_nan()
    ));
    let mut bad = SQUARE;
    bad[5] = f64::NAN;
    assert!(matches!(
        ConvexPolygon::new(&bad, 10.0),
        Err(Error::NonFiniteParameter { shape: "polygon", index: 5, value }) if value.is_nan()
    ));
    // The most vertices allowed.
    let gaps = vec![1.0; MAX_VERTICES];
    let v = polygon_vertices([0.0, 0.0], 1.0, 1.0, 0.0, 0.0, &gaps);
    assert!(ConvexPolygon::new(&v, 10.0).is_ok());
}

#[test]
fn polygon_convexity_and_orientation() {
    // Clockwise square: vertex 2 = (1, 1) lies on the right of the first edge (0,0)->(0,1),
    // cross product -1.
    let cw = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0];
    assert_eq!(
        ConvexPolygon::new(&cw, 10.0),
        Err(Error::NotConvex {
            vertex: 2,
            cross: -1.0
        })
    );
    // A reflex vertex: (0,0), (2,0), (2,2), (1,0.5): vertex 0 lies on the right of the edge
    // (2,2) -> (1,0.5), cross (-1)(-2) - (-1.5)(-2) = -1.
    let dart = [0.0, 0.0, 2.0, 0.0, 2.0, 2.0, 1.0, 0.5];
    assert_eq!(
        ConvexPolygon::new(&dart, 10.0),
        Err(Error::NotConvex {
            vertex: 0,
            cross: -1.0
        })
    );
    // Collinear vertices are not strictly convex: vertex 2 on the line of edge 0.
    let flat = [0.0, 0.0, 1.0, 0.0, 2.0, 0.0, 1.0, 1.0];
    assert_eq!(
        ConvexPolygon::new(&flat, 10.0),
        Err(Error::NotConvex {
            vertex: 2,
            cross: 0.0
        })
    );
    // A repeated vertex: vertex 2 coincides with the end of edge 0.
    let dup = [0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0];
    assert_eq!(
        ConvexPolygon::new(&dup, 10.0),
        Err(Error::NotConvex {
            vertex: 2,
            cross: 0.0
        })
    );
    // The counter-clockwise square and a triangle are accepted.
    assert!(ConvexPolygon::new(&SQUARE, 10.0).is_ok());
    assert!(ConvexPolygon::new(&[0.0, 0.0, 1.0, 0.0, 0.0, 1.0], 10.0).is_ok());
}

/// The regular pentagon's vertices visited in the order 0, 2, 4, 1, 3: a pentagram. Every
/// turn is a strict left turn (the local test passes), but the boundary winds twice around
/// the centre, so the polygon is not convex.
fn pentagram() -> Vec<f64> {
    [0, 2, 4, 1, 3]
        .iter()
        .flat_map(|&k| {
            let a = std::f64::consts::TAU * k as f64 / 5.0;
            [a.cos(), a.sin()]
        })
        .collect()
}

#[test]
fn polygon_rejects_a_self_intersecting_star() {
    assert!(
        matches!(
            ConvexPolygon::new(&pentagram(), 10.0),
            Err(Error::NotConvex { .. })
        ),
        "{:?}",
        ConvexPolygon::new(&pentagram(), 10.0)
    );
}

#[test]
fn pentagram_turns_are_all_left_turns() {
    // Documents why the check above lets the star through: every local cross product is
    // positive.
    let v = pentagram();
    for i in 0..5 {
        let (j, k) = ((i + 1) % 5, (i + 2) % 5);
        let (ax, ay) = (v[2 * j] - v[2 * i], v[2 * j + 1] - v[2 * i + 1]);
        let (bx, by) = (v[2 * k] - v[2 * j], v[2 * k + 1] - v[2 * j + 1]);
        assert!(ax * by - ay * bx > 0.0);
    }
}

#[test]
fn quadric_equals_h_at_fixed_points() {
    let shapes2: Vec<Shape> = vec![
        Shape::Ellipse(Ellipse::new([0.3, -0.2, 5.0, 2.0, 0.7]).unwrap()),
        Shape::Circle(Circle::new(&[0.3, -0.2, 0.6]).unwrap()),
        Shape::HalfPlane(HalfPlane::new(&[1.0, -2.0, 0.3]).unwrap()),
    ];
    for s in &shapes2 {
        let q = Barrier::<4>::quadric(s).unwrap();
        assert_eq!(q.dim, 2);
        for y in [[0.0, 0.0], [1.0, -0.5], [-2.0, 3.0]] {
            let h = h2(s, y[0], y[1]);
            assert!(
                (q.h(&y) - h).abs() < 1e-14 * (1.0 + h.abs()),
                "{s:?} at {y:?}"
            );
        }
    }
    let shapes3: Vec<Shape> = vec![
        Shape::Ellipsoid(Ellipsoid::new(&[0.1, 0.2, 0.3, 1.0, 2.0, 3.0]).unwrap()),
        Shape::Sphere(Sphere::new(&[0.1, 0.2, 0.3, 0.5]).unwrap()),
        Shape::HalfSpace(HalfSpace::<3>::new(&[1.0, 2.0, -2.0, 0.5]).unwrap()),
    ];
    for s in &shapes3 {
        let q = Barrier::<6>::quadric(s).unwrap();
        assert_eq!(q.dim, 3);
        for y in [[0.0, 0.0, 0.0], [1.0, -0.5, 2.0], [-2.0, 3.0, -1.0]] {
            let h = h3(s, y);
            assert!(
                (q.h(&y) - h).abs() < 1e-14 * (1.0 + h.abs()),
                "{s:?} at {y:?}"
            );
        }
    }
    let poly = Shape::Polygon(ConvexPolygon::new(&SQUARE, 10.0).unwrap());
    assert_eq!(Barrier::<4>::quadric(&poly), None);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// `quadric().h(y)` and `h_param(x, params())` both equal `h(x)` (three independent
    /// evaluations: the quadric form, the precomputed fast `h` and the parametric one).
    #[test]
    fn quadric_and_h_param_equal_h_planar(
        s in planar_shape(),
        y in prop::array::uniform2(-3.0f64..3.0),
    ) {
        let x = [y[0], y[1], 0.7, -0.3];
        let h = s.h(&x);
        let hp = h_param_own(&s, &x);
        prop_assert!((hp - h).abs() <= 1e-13 * (1.0 + h.abs()), "{hp} vs {h}");
        if let Some(q) = Barrier::<4>::quadric(&s) {
            prop_assert!((q.h(&y) - h).abs() <= 1e-13 * (1.0 + h.abs()), "{} vs {h}", q.h(&y));
        } else {
            prop_assert_eq!(s.kind(), ShapeKind::Polygon);
        }
    }

    #[test]
    fn quadric_and_h_param_equal_h_spatial(
        s in spatial_shape(),
        y in prop::array::uniform3(-3.0f64..3.0),
    ) {
        let x = [y[0], y[1], y[2], 0.7, -0.3, 0.1];
        let h = s.h(&x);
        let hp = h_param_own(&s, &x);
        prop_assert!((hp - h).abs() <= 1e-13 * (1.0 + h.abs()), "{hp} vs {h}");
        let q = Barrier::<6>::quadric(&s).unwrap();
        prop_assert!((q.h(&y) - h).abs() <= 1e-13 * (1.0 + h.abs()), "{} vs {h}", q.h(&y));
    }

    /// `max_i s_i - ln(V) / kappa <= h <= max_i s_i` on random points of random convex
    /// polygons (sharp and blunt), and the sign of `h` follows from it.
    #[test]
    fn polygon_lse_bound(
        c in prop::array::uniform2(-1.0f64..1.0),
        a in 0.05f64..2.0,
        b in 0.05f64..2.0,
        rot in -PI..PI,
        phase in 0.0f64..1.0,
        gaps in prop::collection::vec(0.3f64..1.0, 3..=MAX_VERTICES),
        log_kappa in 0.0f64..3.5,
        y in prop::array::uniform2(-4.0f64..4.0),
    ) {
        let v = polygon_vertices(c, a, b, rot, phase, &gaps);
        let kappa = 10f64.powf(log_kappa);
        let poly = ConvexPolygon::new(&v, kappa).unwrap();
        let s = edge_distances(&v, y);
        let smax = s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let h = h2(&poly, y[0], y[1]);
        let err = (gaps.len() as f64).ln() / kappa;
        prop_assert!((poly.approximation_error() - err).abs() <= 1e-15 * err);
        let tol = 1e-12 * (1.0 + smax.abs());
        prop_assert!(h <= smax + tol, "h {h} > max s {smax}");
        prop_assert!(h >= smax - err - tol, "h {h} < max s - ln V / kappa = {}", smax - err);
        if smax < -tol {
            prop_assert!(h < 0.0);
        }
    }
}

#[test]
fn shape_kind_names_round_trip() {
    let expected = [
        (ShapeKind::Ellipse, "ellipse", 2),
        (ShapeKind::Ellipsoid, "ellipsoid", 3),
        (ShapeKind::Circle, "circle", 2),
        (ShapeKind::Sphere, "sphere", 3),
        (ShapeKind::HalfPlane, "half_plane", 2),
        (ShapeKind::HalfSpace, "half_space", 3),
        (ShapeKind::Polygon, "polygon", 2),
    ];
    assert_eq!(ShapeKind::ALL.len(), expected.len());
    for ((kind, name, dim), (k_all, n_all)) in expected.iter().zip(ShapeKind::ALL) {
        assert_eq!((*kind, *name), (k_all, n_all));
        assert_eq!(ShapeKind::parse(name), Ok(*kind));
        assert_eq!(kind.name(), *name);
        assert_eq!(kind.dim(), *dim);
    }
    for bad in ["hexagon", "Ellipse", "half-plane", "", " circle"] {
        assert_eq!(
            ShapeKind::parse(bad),
            Err(Error::UnknownShape {
                name: bad.to_owned()
            })
        );
    }
    assert_eq!(
        ShapeKind::parse("hexagon").unwrap_err().to_string(),
        "unknown shape `hexagon` (known: ellipse, ellipsoid, circle, sphere, half_plane, \
         half_space, polygon)"
    );
}

#[test]
fn shape_new_for_every_kind() {
    let cases: [(&str, Vec<f64>, [f64; 3]); 7] = [
        ("ellipse", vec![0.1, 0.2, 4.0, 1.0, 0.3], [1.0, -0.4, 0.0]),
        (
            "ellipsoid",
            vec![0.1, 0.2, 0.3, 4.0, 1.0, 2.0],
            [1.0, -0.4, 0.5],
        ),
        ("circle", vec![0.1, 0.2, 0.5], [1.0, -0.4, 0.0]),
        ("sphere", vec![0.1, 0.2, 0.3, 0.5], [1.0, -0.4, 0.5]),
        ("half_plane", vec![1.0, 1.0, 0.2], [1.0, -0.4, 0.0]),
        ("half_space", vec![1.0, 1.0, -1.0, 0.2], [1.0, -0.4, 0.5]),
        ("polygon", SQUARE.to_vec(), [1.5, 0.4, 0.0]),
    ];
    for (name, theta, y) in cases {
        let kind = ShapeKind::parse(name).unwrap();
        let s = Shape::new(kind, &theta).unwrap();
        assert_eq!(s.kind(), kind);
        assert_eq!(Barrier::<6>::params(&s), &theta[..]);
        assert_eq!(Barrier::<6>::position_dim(&s), Some(kind.dim()));
        assert!(Barrier::<6>::convex_in_position(&s));
        let x = [y[0], y[1], y[2], 0.0, 0.0, 0.0];
        let direct: f64 = match kind {
            ShapeKind::Ellipse => Ellipse::from_slice(&theta).unwrap().h(&x),
            ShapeKind::Ellipsoid => Ellipsoid::new(&theta).unwrap().h(&x),
            ShapeKind::Circle => Circle::new(&theta).unwrap().h(&x),
            ShapeKind::Sphere => Sphere::new(&theta).unwrap().h(&x),
            ShapeKind::HalfPlane => HalfPlane::new(&theta).unwrap().h(&x),
            ShapeKind::HalfSpace => HalfSpace::<3>::new(&theta).unwrap().h(&x),
            ShapeKind::Polygon => ConvexPolygon::new(&theta, DEFAULT_KAPPA).unwrap().h(&x),
            _ => unreachable!("every shipped kind is listed"),
        };
        assert_eq!(Barrier::<6>::h(&s, &x), direct, "{name}");
        assert_eq!(
            Barrier::<6>::quadric(&s).is_some(),
            kind != ShapeKind::Polygon
        );
    }
    let names: Vec<&str> = ShapeKind::ALL
        .iter()
        .map(|(k, _)| {
            let theta: Vec<f64> = match k {
                ShapeKind::Ellipse => vec![0.0, 0.0, 1.0, 1.0, 0.0],
                ShapeKind::Ellipsoid => vec![0.0, 0.0, 0.0, 1.0, 1.0, 1.0],
                ShapeKind::Circle => vec![0.0, 0.0, 1.0],
                ShapeKind::Sphere => vec![0.0, 0.0, 0.0, 1.0],
                ShapeKind::HalfPlane => vec![1.0, 0.0, 0.0],
                ShapeKind::HalfSpace => vec![1.0, 0.0, 0.0, 0.0],
                _ => SQUARE.to_vec(),
            };
            Barrier::<6>::name(&Shape::new(*k, &theta).unwrap())
        })
        .collect();
    assert_eq!(
        names,
        [
            "ellipse",
            "ellipsoid",
            "circle",
            "sphere",
            "half-plane",
            "half-space",
            "polygon"
        ]
    );
    // The polygon built from a kind uses DEFAULT_KAPPA.
    match Shape::new(ShapeKind::Polygon, &SQUARE).unwrap() {
        Shape::Polygon(p) => assert_eq!(p.kappa(), DEFAULT_KAPPA),
        other => panic!("{other:?}"),
    }
    // Constructor errors pass through unchanged.
    assert_eq!(
        Shape::new(ShapeKind::Circle, &[0.0, 0.0, -1.0]),
        Err(Error::NonPositiveParameter {
            shape: "circle",
            name: "radius",
            value: -1.0
        })
    );
    assert_eq!(
        Shape::new(ShapeKind::Ellipse, &[0.0; 3]),
        Err(Error::ParameterCount {
            shape: "ellipse",
            expected: 5,
            got: 3
        })
    );
    assert_eq!(
        Shape::new(
            ShapeKind::Polygon,
            &[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0]
        ),
        Err(Error::NotConvex {
            vertex: 2,
            cross: -1.0
        })
    );
}
