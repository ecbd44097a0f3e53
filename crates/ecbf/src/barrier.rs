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
/// `h(y) = (y - c)^T Q (y - c) + g^T (y - c) + k`, `Q` symmetric positive semidefinite
/// (so `h` is convex). Ellipses, ellipsoids, circles and spheres have `g = 0`, `k = -1`
/// (or `-r^2` scaled), half-planes `Q = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quadric {
    /// Position dimension (`<= MAX_POS_DIM`).
    pub dim: usize,
    /// `Q`, row-major in the leading `dim x dim` block.
    pub q: [[f64; MAX_POS_DIM]; MAX_POS_DIM],
    /// The centre `c`.
    pub c: [f64; MAX_POS_DIM],
    /// The linear term `g`.
    pub g: [f64; MAX_POS_DIM],
    /// The constant `k`.
    pub k: f64,
}

impl Quadric {
    /// `h(y)` (only the first `dim` entries of `y` are read).
    pub fn h(&self, y: &[f64]) -> f64 {
        let d = self.dim;
        let mut w = [0.0; MAX_POS_DIM];
        for i in 0..d {
            w[i] = y[i] - self.c[i];
        }
        let mut acc = self.k;
        for i in 0..d {
            let mut qw = 0.0;
            for j in 0..d {
                qw += self.q[i][j] * w[j];
            }
            acc += w[i] * qw + self.g[i] * w[i];
        }
        acc
    }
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

    /// A short name for messages (`"ellipse"`, ...).
    fn name(&self) -> &'static str {
        "barrier"
    }
}
