//! The barrier abstraction: a smooth function `h(x; theta)` of the state whose
//! super-level set `{h >= 0}` is the safe set, with parameters `theta` (the environment
//! vector the alpha-net sees, e.g. an obstacle's centre, size and orientation).
//!
//! A [`Barrier`] is written once over a generic [`Scalar`] ([`Barrier::h_param`]); the Lie
//! derivatives along any [`dynamics::System`] and all their derivatives (in the state and in
//! `theta`) follow by forward-mode AD ([`crate::lie()`]). Shapes that are quadratic in the
//! position also expose that form ([`Barrier::quadric`]), which gives closed-form fast paths
//! on integrator chains (the same numbers, tested).
//!
//! Conventions: `h > 0` outside the obstacle (safe), `h = 0` on its boundary, `h < 0`
//! inside. Barriers on the position read the first [`Barrier::position_dim`] state entries
//! (the position of every shipped system).

// Index loops over small fixed dimensions mirror the formulas (sums over k, j, a).
#![allow(clippy::needless_range_loop)]

use dynamics::Scalar;

/// Most parameters a barrier may have (the stack buffer of the default [`Barrier::h`]).
pub const MAX_PARAMS: usize = 32;

/// Largest position dimension of a [`Quadric`].
pub const MAX_POS_DIM: usize = 3;

/// A barrier quadratic in the position `y` (the first `dim` state entries):
/// `h(y) = (y - c)^T Q (y - c) + g^T (y - c) + k` with `Q` symmetric positive semidefinite
/// (so `h` is convex). Ellipses, ellipsoids, circles and spheres have `g = 0`, `k = -1`,
/// half-planes `Q = 0`.
///
/// **Factored form.** Besides `Q` it holds a factor `S` with `Q = S^T S` (the rows of `S`
/// are the principal axes of `Q`, each scaled by the square root of its eigenvalue). The
/// value `h` (in [`Quadric::h`], the chain Lie derivatives' `eta_0` and the exact audit) is
/// evaluated as `|S w|^2`, not as `w^T (Q w)`: for a thin rotated ellipse (weights
/// `l_min << l_max`) near a tip the terms of `w^T Q w` are of order `l_max / l_min` while
/// their sum is of order one, so the rounding of `h` grows like `1e-16 l_max / l_min`
/// (`1e-4` at an aspect ratio `1e12`); the factored form loses only about
/// `1e-16 sqrt(l_max / l_min)`. Build it with [`Quadric::new`] (from `Q`) or
/// [`Quadric::from_axes`] (from the axes and weights), which keep the two forms consistent.
///
/// # Example
/// ```
/// use ecbf::Quadric;
/// // h = 4 y_0^2 + y_1^2 - 1 (an ellipse with semi-axes 0.5 and 1).
/// let q = Quadric::new([[4.0, 0.0], [0.0, 1.0]], [0.0, 0.0], [0.0, 0.0], -1.0).unwrap();
/// assert_eq!(q.h(&[0.5, 0.0]), 0.0);
/// assert_eq!(q.h(&[0.0, 2.0]), 3.0);
/// // Not positive semidefinite: not a quadric barrier (use the generic path).
/// assert!(Quadric::new([[1.0, 0.0], [0.0, -1.0]], [0.0; 2], [0.0; 2], -1.0).is_none());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quadric {
    /// Position dimension (`<= MAX_POS_DIM`).
    pub dim: usize,
    /// `Q`, row-major in the leading `dim x dim` block.
    pub q: [[f64; MAX_POS_DIM]; MAX_POS_DIM],
    /// The factor `S` of `Q = S^T S`, row-major in the leading block.
    pub s: [[f64; MAX_POS_DIM]; MAX_POS_DIM],
    /// The centre `c`.
    pub c: [f64; MAX_POS_DIM],
    /// The linear term `g`.
    pub g: [f64; MAX_POS_DIM],
    /// The constant `k`.
    pub k: f64,
}

impl Quadric {
    /// The quadric with the symmetric `Q` (its upper triangle is read), centre `c`, linear
    /// term `g` and constant `k` in `D <= MAX_POS_DIM` dimensions; the factor `S` comes from
    /// the eigenvectors of `Q` (cyclic Jacobi rotations, accurate to rounding for these
    /// sizes). `None` unless `Q` is positive semidefinite (eigenvalues below
    /// `-1e-12 max |lambda|`; smaller negative ones are rounding and count as 0) and finite.
    pub fn new<const D: usize>(q: [[f64; D]; D], c: [f64; D], g: [f64; D], k: f64) -> Option<Self> {
        const { assert!(D <= MAX_POS_DIM) };
        let mut a = [[0.0; MAX_POS_DIM]; MAX_POS_DIM];
        for i in 0..D {
            for j in 0..D {
                a[i][j] = if j >= i { q[i][j] } else { q[j][i] };
            }
        }
        if a.iter().flatten().any(|v| !v.is_finite()) {
            return None;
        }
        let (mut values, vectors) = jacobi_eigen(a, D);
        let top = values.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        for v in values.iter_mut().take(D) {
            if *v < -1e-12 * top {
                return None;
            }
            *v = v.max(0.0);
        }
        let mut cc = [0.0; MAX_POS_DIM];
        let mut gg = [0.0; MAX_POS_DIM];
        cc[..D].copy_from_slice(&c);
        gg[..D].copy_from_slice(&g);
        let mut out = Self::from_axes(D, vectors, values, cc, gg, k);
        // Keep `Q` exactly as given.
        out.q = a;
        Some(out)
    }

    /// The quadric `h(y) = sum_a weights_a (axes_a . (y - c))^2 + g^T (y - c) + k` with
    /// the rows `axes_a` orthonormal (the principal axes, `a < dim`) and `weights_a >= 0`
    /// (a negative weight is taken as 0): `S` has the rows `sqrt(weights_a) axes_a` and
    /// `Q = sum_a weights_a axes_a axes_a^T`.
    pub fn from_axes(
        dim: usize,
        axes: [[f64; MAX_POS_DIM]; MAX_POS_DIM],
        weights: [f64; MAX_POS_DIM],
        c: [f64; MAX_POS_DIM],
        g: [f64; MAX_POS_DIM],
        k: f64,
    ) -> Self {
        let d = dim.min(MAX_POS_DIM);
        let weights = weights.map(|w| w.max(0.0));
        let mut q = [[0.0; MAX_POS_DIM]; MAX_POS_DIM];
        let mut s = [[0.0; MAX_POS_DIM]; MAX_POS_DIM];
        for a in 0..d {
            let root = weights[a].sqrt();
            for i in 0..d {
                s[a][i] = root * axes[a][i];
            }
        }
        for i in 0..d {
            for j in 0..d {
                let mut acc = 0.0;
                for a in 0..d {
                    acc += weights[a] * axes[a][i] * axes[a][j];
                }
                q[i][j] = acc;
            }
        }
        Self {
            dim: d,
            q,
            s,
            c,
            g,
            k,
        }
    }

    /// `h(y)` (only the first `dim` entries of `y` are read), in the factored form.
    pub fn h(&self, y: &[f64]) -> f64 {
        let d = self.dim;
        let mut w = [0.0; MAX_POS_DIM];
        for i in 0..d {
            w[i] = y[i] - self.c[i];
        }
        let mut acc = self.k;
        for a in 0..d {
            let mut z = 0.0;
            for j in 0..d {
                z += self.s[a][j] * w[j];
            }
            acc += z * z + self.g[a] * w[a];
        }
        acc
    }
}

/// Eigenvalues and orthonormal eigenvectors (rows) of the symmetric leading `d x d` block
/// of `a`, by cyclic Jacobi rotations until the off-diagonal part is below rounding.
fn jacobi_eigen(
    mut a: [[f64; MAX_POS_DIM]; MAX_POS_DIM],
    d: usize,
) -> ([f64; MAX_POS_DIM], [[f64; MAX_POS_DIM]; MAX_POS_DIM]) {
    let mut v = [[0.0; MAX_POS_DIM]; MAX_POS_DIM];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..32 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for i in 0..d {
            diag += a[i][i] * a[i][i];
            for j in i + 1..d {
                off += a[i][j] * a[i][j];
            }
        }
        if off <= f64::EPSILON * f64::EPSILON * diag * 1e-4 {
            break;
        }
        for p in 0..d {
            for r in p + 1..d {
                let apr = a[p][r];
                if apr == 0.0 {
                    continue;
                }
                // The rotation that zeroes a[p][r] (Golub and Van Loan, Algorithm 8.5.1).
                let tau = (a[r][r] - a[p][p]) / (2.0 * apr);
                let t = tau.signum() / (tau.abs() + (1.0 + tau * tau).sqrt());
                let t = if tau.is_infinite() { 0.0 } else { t };
                let cs = 1.0 / (1.0 + t * t).sqrt();
                let sn = t * cs;
                for kk in 0..d {
                    let (akp, akr) = (a[kk][p], a[kk][r]);
                    a[kk][p] = cs * akp - sn * akr;
                    a[kk][r] = sn * akp + cs * akr;
                }
                for kk in 0..d {
                    let (apk, ark) = (a[p][kk], a[r][kk]);
                    a[p][kk] = cs * apk - sn * ark;
                    a[r][kk] = sn * apk + cs * ark;
                }
                for kk in 0..d {
                    let (vp, vr) = (v[p][kk], v[r][kk]);
                    v[p][kk] = cs * vp - sn * vr;
                    v[r][kk] = sn * vp + cs * vr;
                }
            }
        }
    }
    let mut values = [0.0; MAX_POS_DIM];
    for i in 0..d {
        values[i] = a[i][i];
    }
    (values, v)
}

/// A barrier `h(x; theta)` on states of length `N` (module docs for the conventions).
///
/// Implement [`params`](Self::params) and [`h_param`](Self::h_param); override
/// [`h`](Self::h) with precomputed constants where it pays (the hot path evaluates it once
/// per step on series types), and [`position_dim`](Self::position_dim),
/// [`convex_in_position`](Self::convex_in_position), [`quadric`](Self::quadric) where they
/// hold.
///
/// # Example
/// ```
/// use dynamics::Scalar;
/// use ecbf::Barrier;
/// /// Stay inside the corridor |y| <= w (y = x[1]): h = w^2 - y^2.
/// struct Corridor { w: [f64; 1] }
/// impl Barrier<4> for Corridor {
///     fn params(&self) -> &[f64] { &self.w }
///     fn h_param<S: Scalar>(&self, x: &[S; 4], theta: &[S]) -> S {
///         theta[0] * theta[0] - x[1] * x[1]
///     }
/// }
/// let c = Corridor { w: [0.5] };
/// assert_eq!(c.h(&[0.0, 0.3, 0.0, 0.0]), 0.25 - 0.09);
/// ```
pub trait Barrier<const N: usize>: Send + Sync {
    /// The parameters `theta` (at most [`MAX_PARAMS`]).
    fn params(&self) -> &[f64];

    /// `h(x; theta)` for any parameters `theta` (length of [`params`](Self::params)).
    fn h_param<S: Scalar>(&self, x: &[S; N], theta: &[S]) -> S;

    /// `h(x)` with the barrier's own parameters.
    #[inline]
    fn h<S: Scalar>(&self, x: &[S; N]) -> S {
        let p = self.params();
        let theta: [S; MAX_PARAMS] =
            std::array::from_fn(|i| S::from_f64(p.get(i).copied().unwrap_or(0.0)));
        self.h_param(x, &theta[..p.len().min(MAX_PARAMS)])
    }

    /// `Some(k)` if `h` depends on the state only through its first `k` entries (the
    /// position of the shipped systems); checked against the system's position dimension.
    fn position_dim(&self) -> Option<usize> {
        None
    }

    /// Whether `h` is convex in the position (with [`position_dim`](Self::position_dim)
    /// set). Enables the sampled-data safety row on integrator chains
    /// ([`crate::sampled`]).
    fn convex_in_position(&self) -> bool {
        false
    }

    /// The quadratic form of `h` in the position, if it has one.
    fn quadric(&self) -> Option<Quadric> {
        None
    }

    /// The size of `h`'s rounding near its boundary, in units of `f64::EPSILON`: about the
    /// magnitude of the terms `h` is computed from where `h` is near zero. The rows never use
    /// a margin below [`crate::MARGIN_FLOOR`] times it. The default `1` suits a barrier
    /// normalised to order one on its boundary (`|y - c|^2 / r^2 - 1`); override it when the
    /// terms are larger (a wall far from the origin: `1 + |offset|`; a thin ellipse:
    /// `1 + sqrt(l_max / l_min)`).
    fn rounding_scale(&self) -> f64 {
        1.0
    }

    /// A short name for messages (`"ellipse"`, ...).
    fn name(&self) -> &'static str {
        "barrier"
    }
}
