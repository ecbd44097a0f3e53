//! Shared helpers of the ecbf tests: finite differences, tolerances, barriers rebuilt from
//! perturbed parameters, a general quadric barrier, and strategies for random shapes.
// Each test binary uses its own subset of these helpers.
#![allow(dead_code)]

use dynamics::Scalar;
use ecbf::{
    Ball, Barrier, Circle, ConvexPolygon, Ellipse, Ellipsoid, HalfPlane, HalfSpace, Quadric, Shape,
    ShapeKind, Sphere,
};
use proptest::prelude::*;

/// Default central finite-difference step.
pub const FD_STEP: f64 = 1e-4;

/// Fourth-order central difference (5-point stencil, truncation `O(h^4)`) of `f` at `x`
/// along coordinate `k` with step `h`.
pub fn fd_step<F: FnMut(&[f64]) -> f64>(mut f: F, x: &[f64], k: usize, h: f64) -> f64 {
    let mut at = |t: f64| {
        let mut xt = x.to_vec();
        xt[k] += t * h;
        f(&xt)
    };
    (-at(2.0) + 8.0 * at(1.0) - 8.0 * at(-1.0) + at(-2.0)) / (12.0 * h)
}

/// [`fd_step`] with [`FD_STEP`].
pub fn fd<F: FnMut(&[f64]) -> f64>(f: F, x: &[f64], k: usize) -> f64 {
    fd_step(f, x, k, FD_STEP)
}

/// [`fd`] of a function of a fixed-size array.
pub fn fd_arr<const N: usize, F: FnMut(&[f64; N]) -> f64>(mut f: F, x: &[f64; N], k: usize) -> f64 {
    fd(|v| f(&arr(v)), x, k)
}

/// `|a - b| <= tol (1 + |b|)`.
pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

/// `|a - b| <= tol max(1, |a|, |b|)`: relative agreement for values of any size.
pub fn rel_close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * 1.0_f64.max(a.abs()).max(b.abs())
}

/// The first `N` entries of `v` as an array.
pub fn arr<const N: usize>(v: &[f64]) -> [f64; N] {
    std::array::from_fn(|i| v[i])
}

/// `a . b`.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// A barrier that can be rebuilt with other parameters (for finite differences in them).
pub trait Rebuild<const N: usize>: Barrier<N> + Sized {
    /// The same barrier with parameters `theta`.
    fn rebuild(&self, theta: &[f64]) -> Self;
}

impl<const N: usize> Rebuild<N> for Shape {
    fn rebuild(&self, theta: &[f64]) -> Self {
        match self {
            Shape::Polygon(p) => Shape::Polygon(ConvexPolygon::new(theta, p.kappa()).unwrap()),
            s => Shape::new(s.kind(), theta).unwrap(),
        }
    }
}

impl<const N: usize> Rebuild<N> for Ellipse {
    fn rebuild(&self, theta: &[f64]) -> Self {
        Ellipse::from_slice(theta).unwrap()
    }
}

impl<const N: usize, const D: usize> Rebuild<N> for Ball<D> {
    fn rebuild(&self, theta: &[f64]) -> Self {
        Ball::<D>::new(theta).unwrap()
    }
}

impl<const N: usize, const D: usize> Rebuild<N> for HalfSpace<D> {
    fn rebuild(&self, theta: &[f64]) -> Self {
        HalfSpace::<D>::new(theta).unwrap()
    }
}

impl<const N: usize> Rebuild<N> for Ellipsoid {
    fn rebuild(&self, theta: &[f64]) -> Self {
        Ellipsoid::new(theta).unwrap()
    }
}

impl<const N: usize> Rebuild<N> for ConvexPolygon {
    fn rebuild(&self, theta: &[f64]) -> Self {
        ConvexPolygon::new(theta, self.kappa()).unwrap()
    }
}

/// A user-defined quadric with every term the closed forms handle at once:
/// `h(y) = |L^T (y - c)|^2 + g . (y - c) + k` (`Q = L L^T`, `L` lower triangular), which no
/// shipped shape has (they have either `Q` or `g`). Parameters
/// `[c (D), L row by row (D (D + 1) / 2), g (D), k]`.
#[derive(Debug, Clone, PartialEq)]
pub struct GeneralQuadric<const D: usize> {
    pub theta: Vec<f64>,
}

impl<const D: usize> GeneralQuadric<D> {
    pub fn count() -> usize {
        D + D * (D + 1) / 2 + D + 1
    }

    /// Builds it from `theta` (length [`Self::count`]).
    pub fn new(theta: &[f64]) -> Self {
        assert_eq!(theta.len(), Self::count());
        Self {
            theta: theta.to_vec(),
        }
    }

    fn l_index(i: usize, j: usize) -> usize {
        D + i * (i + 1) / 2 + j
    }

    /// `Q = L L^T`.
    pub fn q(&self) -> [[f64; D]; D] {
        let l = |i: usize, j: usize| {
            if j <= i {
                self.theta[Self::l_index(i, j)]
            } else {
                0.0
            }
        };
        std::array::from_fn(|i| std::array::from_fn(|j| (0..D).map(|k| l(i, k) * l(j, k)).sum()))
    }
}

impl<const N: usize, const D: usize> Barrier<N> for GeneralQuadric<D> {
    fn params(&self) -> &[f64] {
        &self.theta
    }

    fn h_param<S: Scalar>(&self, x: &[S; N], th: &[S]) -> S {
        let w: [S; D] = std::array::from_fn(|i| x[i] - th[i]);
        let gk = D + D * (D + 1) / 2;
        let mut acc = th[gk + D];
        for j in 0..D {
            // (L^T w)_j = sum_{i >= j} L_ij w_i
            let mut lt = S::zero();
            for (i, wi) in w.iter().enumerate().skip(j) {
                lt += th[Self::l_index(i, j)] * *wi;
            }
            acc += lt * lt;
        }
        for (i, wi) in w.iter().enumerate() {
            acc += th[gk + i] * *wi;
        }
        acc
    }

    fn position_dim(&self) -> Option<usize> {
        Some(D)
    }

    fn convex_in_position(&self) -> bool {
        true
    }

    fn quadric(&self) -> Option<Quadric> {
        let gk = D + D * (D + 1) / 2;
        let c = std::array::from_fn(|i| self.theta[i]);
        let g = std::array::from_fn(|i| self.theta[gk + i]);
        Quadric::new(self.q(), c, g, self.theta[gk + D])
    }

    fn name(&self) -> &'static str {
        "general quadric"
    }
}

impl<const N: usize, const D: usize> Rebuild<N> for GeneralQuadric<D> {
    fn rebuild(&self, theta: &[f64]) -> Self {
        Self::new(theta)
    }
}

/// Vertices `[x_0, y_0, ...]` of a strictly convex polygon: `n` points on the ellipse with
/// semi-axes `(a, b)` rotated by `rot` about `c`, at increasing angles with the gaps
/// `gaps` (normalised to sum to `2 pi`).
pub fn polygon_vertices(
    c: [f64; 2],
    a: f64,
    b: f64,
    rot: f64,
    phase: f64,
    gaps: &[f64],
) -> Vec<f64> {
    let total: f64 = gaps.iter().sum();
    let (sr, cr) = rot.sin_cos();
    let mut angle = phase;
    let mut v = Vec::with_capacity(2 * gaps.len());
    for g in gaps {
        let (s, co) = angle.sin_cos();
        let (px, py) = (a * co, b * s);
        v.push(c[0] + cr * px - sr * py);
        v.push(c[1] + sr * px + cr * py);
        angle += g / total * std::f64::consts::TAU;
    }
    v
}

/// A random planar shape for derivative tests: ellipse, circle, half-plane or polygon,
/// centred near the origin with moderate curvature.
pub fn planar_shape() -> impl Strategy<Value = Shape> {
    prop_oneof![
        (
            -0.5f64..0.5,
            -0.5f64..0.5,
            3.0f64..12.0,
            3.0f64..12.0,
            -3.2f64..3.2
        )
            .prop_map(|(cx, cy, l1, l2, th)| Shape::Ellipse(
                Ellipse::new([cx, cy, l1, l2, th]).unwrap()
            )),
        (-0.5f64..0.5, -0.5f64..0.5, 0.2f64..0.8)
            .prop_map(|(cx, cy, r)| Shape::Circle(Circle::new(&[cx, cy, r]).unwrap())),
        (-3.2f64..3.2, 0.3f64..2.0, -1.0f64..1.0).prop_map(|(phi, len, off)| {
            Shape::HalfPlane(HalfPlane::new(&[len * phi.cos(), len * phi.sin(), off]).unwrap())
        }),
        (
            -0.3f64..0.3,
            -0.3f64..0.3,
            0.2f64..0.6,
            0.2f64..0.6,
            -3.2f64..3.2,
            0.0f64..1.0,
            prop::collection::vec(0.5f64..1.0, 3..=7),
            2.0f64..12.0,
        )
            .prop_map(|(cx, cy, a, b, rot, phase, gaps, kappa)| {
                let v = polygon_vertices([cx, cy], a, b, rot, phase, &gaps);
                Shape::Polygon(ConvexPolygon::new(&v, kappa).unwrap())
            }),
    ]
}

/// A random 3D shape for derivative tests: ellipsoid, sphere or half-space.
pub fn spatial_shape() -> impl Strategy<Value = Shape> {
    prop_oneof![
        (
            prop::array::uniform3(-0.5f64..0.5),
            prop::array::uniform3(2.0f64..10.0)
        )
            .prop_map(|(c, l)| Shape::Ellipsoid(
                Ellipsoid::new(&[c[0], c[1], c[2], l[0], l[1], l[2]]).unwrap()
            )),
        (prop::array::uniform3(-0.5f64..0.5), 0.2f64..0.8)
            .prop_map(|(c, r)| Shape::Sphere(Sphere::new(&[c[0], c[1], c[2], r]).unwrap())),
        (prop::array::uniform3(-1.0f64..1.0), -1.0f64..1.0).prop_filter_map(
            "normal too short",
            |(n, off)| {
                (dot(&n, &n) > 0.05).then(|| {
                    Shape::HalfSpace(HalfSpace::<3>::new(&[n[0], n[1], n[2], off]).unwrap())
                })
            }
        ),
    ]
}

/// The kind of a shape as its config name (for messages).
pub fn kind_name(s: &Shape) -> &'static str {
    ShapeKind::name(s.kind())
}
