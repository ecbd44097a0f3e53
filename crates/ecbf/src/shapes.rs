//! The shipped obstacle shapes. Each is a [`Barrier`] on the position `y` (the first `d`
//! state entries), positive outside the obstacle, zero on its boundary, negative inside, and
//! convex in `y` (so the sampled-data row of [`crate::sampled`] applies on chains).
//!
//! | shape | `d` | parameters `theta` | `h(y)` |
//! |---|---|---|---|
//! | [`Ellipse`] | 2 | `[cx, cy, l1, l2, theta]` | `(y - c)^T R(theta)^T diag(l1, l2) R(theta) (y - c) - 1` |
//! | [`Ellipsoid`] | 3 | `[cx, cy, cz, l1, l2, l3]` | `sum_i l_i (y_i - c_i)^2 - 1` (axis-aligned) |
//! | [`Ball`] (`Circle`, `Sphere`) | 2, 3 | `[c_1..c_d, radius]` | `|y - c|^2 / radius^2 - 1` |
//! | [`HalfSpace`] (`HalfPlane`) | 2, 3 | `[n_1..n_d, offset]` | `n . y / |n| - offset` (safe side `n . y >= offset |n|`) |
//! | [`ConvexPolygon`] | 2 | vertices `[x_0, y_0, x_1, y_1, ...]` | `LSE_kappa(s_i(y)) - ln(V) / kappa` |
//!
//! Ellipse and ellipsoid weights are `l_i = 1 / a_i^2` for the semi-axes `a_i`.
//!
//! What depends on the parameters only (the ellipse's `Q`, `1 / radius^2`, the unit normal,
//! the [`Quadric`] form the closed-form paths read) is computed once, by the constructor,
//! which also validates the parameters; evaluating `h` at a state does only the
//! state-dependent part.
//! `R(theta) = [[cos, -sin], [sin, cos]]`, so the axis with weight `l1` points along
//! `(cos theta, -sin theta)`: a positive `theta` turns the ellipse clockwise.
//!
//! Polygon: with `V` vertices in counter-clockwise order, edge `i` from `v_i` to `v_{i+1}`,
//! outward unit normal `n_i` and `s_i(y) = n_i . (y - v_i)` (positive outside edge `i`),
//! `max_i s_i >= 0` exactly outside the polygon. `h` is the smooth log-sum-exp
//! `LSE_kappa(s) = ln(sum_i exp(kappa s_i)) / kappa` shifted by `ln(V) / kappa`, so
//! `max_i s_i - ln(V) / kappa <= h <= max_i s_i`: the safe set `{h >= 0}` lies inside the true
//! one (conservative), and the region `h` keeps the robot out of is contained in the polygon
//! with every edge moved outward by at most `ln(V) / kappa` (the approximation error, in
//! length units since the normals are unit).

// Index loops over small fixed dimensions mirror the formulas (sums over k, j, a).
#![allow(clippy::needless_range_loop)]

use dynamics::Scalar;

use crate::barrier::{Barrier, MAX_POS_DIM, Quadric};
use crate::{Error, Result};

fn check_params(shape: &'static str, theta: &[f64], expected: usize) -> Result<()> {
    if theta.len() != expected {
        return Err(Error::ParameterCount {
            shape,
            expected,
            got: theta.len(),
        });
    }
    if let Some(index) = theta.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFiniteParameter {
            shape,
            index,
            value: theta[index],
        });
    }
    Ok(())
}

/// State entry `i`, or zero past the end: a barrier is only used on systems whose position
/// dimension was checked against it, and this keeps a misuse from panicking.
#[inline(always)]
fn at<S: Scalar, const N: usize>(x: &[S; N], i: usize) -> S {
    x.get(i).copied().unwrap_or_else(S::zero)
}

fn positive(shape: &'static str, name: &'static str, value: f64) -> Result<()> {
    if value > 0.0 {
        Ok(())
    } else {
        Err(Error::NonPositiveParameter { shape, name, value })
    }
}

/// A planar ellipse obstacle (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipse {
    e: [f64; 5],
    /// `Q` row-major.
    q: [[f64; 2]; 2],
    /// The factor `S = diag(sqrt(l1), sqrt(l2)) R(theta)` of `Q = S^T S`, row-major.
    s: [[f64; 2]; 2],
    quad: Quadric,
}

impl Ellipse {
    /// The ellipse `e = [cx, cy, l1, l2, theta]`: centre `c`, weights `l_i = 1 / a_i^2` of
    /// the semi-axes `a_i` (a larger `l` is a smaller obstacle), and
    /// `h(y) = (y - c)^T R^T diag(l1, l2) R (y - c) - 1` with `R = [[cos, -sin], [sin, cos]]`
    /// of `theta`: the `l1` axis points along `(cos theta, -sin theta)`, so a positive `theta`
    /// turns the ellipse clockwise (the unicycle's heading, by contrast, is counter-clockwise).
    ///
    /// # Errors
    /// [`Error::NonFiniteParameter`], [`Error::NonPositiveParameter`] for `l1`, `l2`.
    ///
    /// # Example
    /// ```
    /// use ecbf::{Barrier, Ellipse};
    /// // Circle of radius 0.5 at the origin: h = 4 |y|^2 - 1.
    /// let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0])?;
    /// assert_eq!(obs.h(&[1.0, 0.0, -1.0, 0.0]), 3.0);
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn new(e: [f64; 5]) -> Result<Self> {
        check_params("ellipse", &e, 5)?;
        positive("ellipse", "l1", e[2])?;
        positive("ellipse", "l2", e[3])?;
        let (s, c) = e[4].sin_cos();
        let (l1, l2) = (e[2], e[3]);
        let mut axes = [[0.0; MAX_POS_DIM]; MAX_POS_DIM];
        axes[0][..2].copy_from_slice(&[c, -s]);
        axes[1][..2].copy_from_slice(&[s, c]);
        let quad = Quadric::from_axes(
            2,
            axes,
            [l1, l2, 0.0],
            [e[0], e[1], 0.0],
            [0.0; MAX_POS_DIM],
            -1.0,
        );
        let q = [[quad.q[0][0], quad.q[0][1]], [quad.q[1][0], quad.q[1][1]]];
        let sf = [[quad.s[0][0], quad.s[0][1]], [quad.s[1][0], quad.s[1][1]]];
        Ok(Self { e, q, s: sf, quad })
    }

    /// [`Ellipse::new`] from a slice.
    ///
    /// # Errors
    /// [`Error::ParameterCount`] unless 5 entries, then those of [`Ellipse::new`].
    pub fn from_slice(e: &[f64]) -> Result<Self> {
        check_params("ellipse", e, 5)?;
        Self::new([e[0], e[1], e[2], e[3], e[4]])
    }

    /// The environment vector `[cx, cy, l1, l2, theta]`.
    pub fn e(&self) -> [f64; 5] {
        self.e
    }

    /// `Q = R(theta)^T diag(l1, l2) R(theta)`, row-major.
    pub fn q(&self) -> [[f64; 2]; 2] {
        self.q
    }
}

impl<const N: usize> Barrier<N> for Ellipse {
    fn params(&self) -> &[f64] {
        &self.e
    }

    // Both rotate into the ellipse's axes first, then weigh: `l1 z_0^2 + l2 z_1^2 - 1` with
    // `z = R w` has no cancellation, where the terms of `w^T Q w` for a thin rotated ellipse
    // reach `l_max / l_min` (the `Quadric` docs).
    fn h_param<S: Scalar>(&self, x: &[S; N], th: &[S]) -> S {
        let (s, c) = th[4].sin_cos();
        let (l1, l2) = (th[2], th[3]);
        let w0 = at(x, 0) - th[0];
        let w1 = at(x, 1) - th[1];
        let z0 = w0 * c - w1 * s;
        let z1 = w0 * s + w1 * c;
        z0 * z0 * l1 + z1 * z1 * l2 - 1.0
    }

    #[inline]
    fn h<S: Scalar>(&self, x: &[S; N]) -> S {
        let w0 = at(x, 0) - self.e[0];
        let w1 = at(x, 1) - self.e[1];
        let z0 = w0 * self.s[0][0] + w1 * self.s[0][1];
        let z1 = w0 * self.s[1][0] + w1 * self.s[1][1];
        z0 * z0 + z1 * z1 - 1.0
    }

    fn position_dim(&self) -> Option<usize> {
        Some(2)
    }

    fn convex_in_position(&self) -> bool {
        true
    }

    #[inline]
    fn quadric(&self) -> Option<Quadric> {
        Some(self.quad)
    }

    /// `1 + sqrt(l_max / l_min)`: next to a tip of a thin ellipse the rotation of `y - c`
    /// into the axes cancels terms that large.
    fn rounding_scale(&self) -> f64 {
        let (l1, l2) = (self.e[2], self.e[3]);
        1.0 + (l1.max(l2) / l1.min(l2)).sqrt()
    }

    fn name(&self) -> &'static str {
        "ellipse"
    }
}

/// An axis-aligned ellipsoid in 3D (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipsoid {
    e: [f64; 6],
    quad: Quadric,
}

impl Ellipsoid {
    /// The ellipsoid `e = [cx, cy, cz, l1, l2, l3]` (`l_i = 1 / a_i^2`).
    ///
    /// # Errors
    /// [`Error::ParameterCount`], [`Error::NonFiniteParameter`],
    /// [`Error::NonPositiveParameter`] for the weights.
    ///
    /// # Example
    /// ```
    /// use ecbf::{Barrier, Ellipsoid};
    /// let obs = Ellipsoid::new(&[0.0, 0.0, 1.0, 1.0, 4.0, 0.25])?;
    /// assert_eq!(obs.h(&[0.0, 0.0, 3.0, 0.0, 0.0, 0.0]), 0.0); // on the z axis tip
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn new(e: &[f64]) -> Result<Self> {
        check_params("ellipsoid", e, 6)?;
        for (name, v) in [("l1", e[3]), ("l2", e[4]), ("l3", e[5])] {
            positive("ellipsoid", name, v)?;
        }
        let mut axes = [[0.0; MAX_POS_DIM]; MAX_POS_DIM];
        for (i, row) in axes.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        Ok(Self {
            e: [e[0], e[1], e[2], e[3], e[4], e[5]],
            quad: Quadric::from_axes(
                3,
                axes,
                [e[3], e[4], e[5]],
                [e[0], e[1], e[2]],
                [0.0; MAX_POS_DIM],
                -1.0,
            ),
        })
    }
}

impl<const N: usize> Barrier<N> for Ellipsoid {
    fn params(&self) -> &[f64] {
        &self.e
    }

    fn h_param<S: Scalar>(&self, x: &[S; N], th: &[S]) -> S {
        let mut acc = S::from_f64(-1.0);
        for i in 0..3 {
            let w = at(x, i) - th[i];
            acc += w * w * th[3 + i];
        }
        acc
    }

    #[inline]
    fn h<S: Scalar>(&self, x: &[S; N]) -> S {
        let mut acc = S::from_f64(-1.0);
        for i in 0..3 {
            let w = at(x, i) - self.e[i];
            acc += w * w * self.e[3 + i];
        }
        acc
    }

    fn position_dim(&self) -> Option<usize> {
        Some(3)
    }

    fn convex_in_position(&self) -> bool {
        true
    }

    #[inline]
    fn quadric(&self) -> Option<Quadric> {
        Some(self.quad)
    }

    /// `1 + sqrt(l_max / l_min)`, as for [`Ellipse`] (the axes are not rotated, so this is
    /// cautious).
    fn rounding_scale(&self) -> f64 {
        let l = &self.e[3..6];
        let (lo, hi) = l.iter().fold((f64::INFINITY, 0.0_f64), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
        1.0 + (hi / lo).sqrt()
    }

    fn name(&self) -> &'static str {
        "ellipsoid"
    }
}

/// A disc (`D = 2`) or ball (`D = 3`) obstacle (module docs). `P = D + 1` parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ball<const D: usize> {
    theta: [f64; MAX_POS_DIM + 1],
    inv_r2: f64,
    quad: Quadric,
}

/// A disc obstacle in the plane, `[cx, cy, radius]`.
pub type Circle = Ball<2>;
/// A ball obstacle in space, `[cx, cy, cz, radius]`.
pub type Sphere = Ball<3>;

impl<const D: usize> Ball<D> {
    /// The ball `[c_1, .., c_D, radius]`.
    ///
    /// # Errors
    /// [`Error::ParameterCount`], [`Error::NonFiniteParameter`],
    /// [`Error::NonPositiveParameter`] for the radius.
    ///
    /// # Example
    /// ```
    /// use ecbf::{Barrier, Circle};
    /// let c = Circle::new(&[1.0, 0.0, 0.5])?;
    /// assert_eq!(c.h(&[2.0, 0.0, 0.0, 0.0]), 3.0);
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn new(theta: &[f64]) -> Result<Self> {
        const { assert!(D >= 1 && D <= MAX_POS_DIM) };
        let name = if D == 2 { "circle" } else { "sphere" };
        check_params(name, theta, D + 1)?;
        positive(name, "radius", theta[D])?;
        let mut t = [0.0; MAX_POS_DIM + 1];
        t[..=D].copy_from_slice(theta);
        let inv_r2 = 1.0 / (theta[D] * theta[D]);
        let mut axes = [[0.0; MAX_POS_DIM]; MAX_POS_DIM];
        let mut weights = [0.0; MAX_POS_DIM];
        let mut c = [0.0; MAX_POS_DIM];
        for i in 0..D {
            axes[i][i] = 1.0;
            weights[i] = inv_r2;
            c[i] = theta[i];
        }
        Ok(Self {
            theta: t,
            inv_r2,
            quad: Quadric::from_axes(D, axes, weights, c, [0.0; MAX_POS_DIM], -1.0),
        })
    }
}

impl<const D: usize, const N: usize> Barrier<N> for Ball<D> {
    fn params(&self) -> &[f64] {
        &self.theta[..=D]
    }

    fn h_param<S: Scalar>(&self, x: &[S; N], th: &[S]) -> S {
        let mut acc = S::zero();
        for i in 0..D {
            let w = at(x, i) - th[i];
            acc += w * w;
        }
        acc / (th[D] * th[D]) - 1.0
    }

    #[inline]
    fn h<S: Scalar>(&self, x: &[S; N]) -> S {
        let mut acc = S::zero();
        for i in 0..D {
            let w = at(x, i) - self.theta[i];
            acc += w * w;
        }
        acc * self.inv_r2 - 1.0
    }

    fn position_dim(&self) -> Option<usize> {
        Some(D)
    }

    fn convex_in_position(&self) -> bool {
        true
    }

    #[inline]
    fn quadric(&self) -> Option<Quadric> {
        Some(self.quad)
    }

    /// `2`, that of an [`Ellipse`] of aspect ratio one.
    fn rounding_scale(&self) -> f64 {
        2.0
    }

    fn name(&self) -> &'static str {
        if D == 2 { "circle" } else { "sphere" }
    }
}

/// A half-plane (`D = 2`) or half-space (`D = 3`) constraint, a wall (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfSpace<const D: usize> {
    theta: [f64; MAX_POS_DIM + 1],
    unit: [f64; MAX_POS_DIM],
    quad: Quadric,
}

/// A wall in the plane, `[nx, ny, offset]`: safe where `n . y >= offset |n|`.
pub type HalfPlane = HalfSpace<2>;

impl<const D: usize> HalfSpace<D> {
    /// The half-space `[n_1, .., n_D, offset]` (`n` need not be unit; it must not be zero).
    ///
    /// # Errors
    /// [`Error::ParameterCount`], [`Error::NonFiniteParameter`],
    /// [`Error::NonPositiveParameter`] for a zero normal.
    ///
    /// # Example
    /// ```
    /// use ecbf::{Barrier, HalfPlane};
    /// // Stay above the line y = -0.5: n = (0, 2), offset -0.5.
    /// let wall = HalfPlane::new(&[0.0, 2.0, -0.5])?;
    /// assert_eq!(wall.h(&[3.0, 0.25, 0.0, 0.0]), 0.75);
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn new(theta: &[f64]) -> Result<Self> {
        const { assert!(D >= 1 && D <= MAX_POS_DIM) };
        let name = if D == 2 { "half-plane" } else { "half-space" };
        check_params(name, theta, D + 1)?;
        let norm = theta[..D].iter().map(|v| v * v).sum::<f64>().sqrt();
        positive(name, "|n|", norm)?;
        let mut t = [0.0; MAX_POS_DIM + 1];
        t[..=D].copy_from_slice(theta);
        let mut unit = [0.0; MAX_POS_DIM];
        for i in 0..D {
            unit[i] = theta[i] / norm;
        }
        Ok(Self {
            theta: t,
            unit,
            quad: Quadric::from_axes(
                D,
                [[0.0; MAX_POS_DIM]; MAX_POS_DIM],
                [0.0; MAX_POS_DIM],
                [0.0; MAX_POS_DIM],
                unit,
                -theta[D],
            ),
        })
    }
}

impl<const D: usize, const N: usize> Barrier<N> for HalfSpace<D> {
    fn params(&self) -> &[f64] {
        &self.theta[..=D]
    }

    fn h_param<S: Scalar>(&self, x: &[S; N], th: &[S]) -> S {
        let mut nn = S::zero();
        let mut ny = S::zero();
        for i in 0..D {
            nn += th[i] * th[i];
            ny += th[i] * at(x, i);
        }
        ny / nn.sqrt() - th[D]
    }

    #[inline]
    fn h<S: Scalar>(&self, x: &[S; N]) -> S {
        let mut acc = S::from_f64(-self.theta[D]);
        for i in 0..D {
            acc += at(x, i) * self.unit[i];
        }
        acc
    }

    fn position_dim(&self) -> Option<usize> {
        Some(D)
    }

    fn convex_in_position(&self) -> bool {
        true
    }

    #[inline]
    fn quadric(&self) -> Option<Quadric> {
        Some(self.quad)
    }

    /// `1 + |offset|`: `h = n . y / |n| - offset` is a difference of terms that large.
    fn rounding_scale(&self) -> f64 {
        1.0 + self.theta[D].abs()
    }

    fn name(&self) -> &'static str {
        if D == 2 { "half-plane" } else { "half-space" }
    }
}

/// Most vertices of a [`ConvexPolygon`].
pub const MAX_VERTICES: usize = 16;

/// A convex polygon obstacle with a smooth log-sum-exp barrier (module docs, which state
/// the approximation error `ln(V) / kappa`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConvexPolygon {
    vertices: [f64; 2 * MAX_VERTICES],
    count: usize,
    kappa: f64,
}

impl ConvexPolygon {
    /// The polygon with `vertices = [x_0, y_0, x_1, y_1, ...]` (3 to [`MAX_VERTICES`], in
    /// counter-clockwise order, strictly convex) and sharpness `kappa > 0` (1/length).
    ///
    /// # Errors
    /// [`Error::PolygonVertexCount`] for an odd count or fewer than 3 or more than
    /// `MAX_VERTICES` vertices, [`Error::NonFiniteParameter`],
    /// [`Error::NonPositiveParameter`] for `kappa`, [`Error::NotConvex`] unless every turn
    /// is strictly counter-clockwise.
    ///
    /// # Example
    /// ```
    /// use ecbf::{Barrier, ConvexPolygon};
    /// // The unit square, kappa = 50: h is within ln(4)/50 = 0.028 of the distance to the
    /// // nearest edge line outside.
    /// let sq = ConvexPolygon::new(&[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0], 50.0)?;
    /// let h: f64 = sq.h(&[2.0, 0.5, 0.0, 0.0]);
    /// assert!(h <= 1.0 && h > 1.0 - 0.028);
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn new(vertices: &[f64], kappa: f64) -> Result<Self> {
        let n = vertices.len();
        if !n.is_multiple_of(2) || !(6..=2 * MAX_VERTICES).contains(&n) {
            return Err(Error::PolygonVertexCount { got: n });
        }
        check_params("polygon", vertices, n)?;
        if !(kappa.is_finite() && kappa > 0.0) {
            return Err(Error::NonPositiveParameter {
                shape: "polygon",
                name: "kappa",
                value: kappa,
            });
        }
        let count = n / 2;
        // Strictly convex and counter-clockwise: every vertex strictly on the left of every
        // edge it is not on (local left turns alone would accept a star polygon).
        for i in 0..count {
            let j = (i + 1) % count;
            let (ax, ay) = (
                vertices[2 * j] - vertices[2 * i],
                vertices[2 * j + 1] - vertices[2 * i + 1],
            );
            for k in (0..count).filter(|&k| k != i && k != j) {
                let (bx, by) = (
                    vertices[2 * k] - vertices[2 * i],
                    vertices[2 * k + 1] - vertices[2 * i + 1],
                );
                let cross = ax * by - ay * bx;
                if cross.is_nan() || cross <= 0.0 {
                    return Err(Error::NotConvex { vertex: k, cross });
                }
            }
        }
        let mut v = [0.0; 2 * MAX_VERTICES];
        v[..n].copy_from_slice(vertices);
        Ok(Self {
            vertices: v,
            count,
            kappa,
        })
    }

    /// The sharpness `kappa`.
    pub fn kappa(&self) -> f64 {
        self.kappa
    }

    /// The approximation error bound `ln(V) / kappa` (module docs).
    pub fn approximation_error(&self) -> f64 {
        (self.count as f64).ln() / self.kappa
    }
}

impl<const N: usize> Barrier<N> for ConvexPolygon {
    fn params(&self) -> &[f64] {
        &self.vertices[..2 * self.count]
    }

    fn h_param<S: Scalar>(&self, x: &[S; N], th: &[S]) -> S {
        let v = self.count;
        let mut s = [S::zero(); MAX_VERTICES];
        let mut best = 0;
        for i in 0..v {
            let j = (i + 1) % v;
            let ex = th[2 * j] - th[2 * i];
            let ey = th[2 * j + 1] - th[2 * i + 1];
            let len = (ex * ex + ey * ey).sqrt();
            // Outward normal of a counter-clockwise edge: (ey, -ex) / |e|.
            s[i] = (ey * (at(x, 0) - th[2 * i]) - ex * (at(x, 1) - th[2 * i + 1])) / len;
            if s[i].re() > s[best].re() {
                best = i;
            }
        }
        // LSE(s) = m + ln(sum exp(kappa (s_i - m))) / kappa for any m; m = the largest s_i.
        let m = s[best];
        let mut sum = S::zero();
        for si in &s[..v] {
            sum += ((*si - m) * self.kappa).exp();
        }
        m + sum.ln() / self.kappa - (v as f64).ln() / self.kappa
    }

    fn position_dim(&self) -> Option<usize> {
        Some(2)
    }

    fn convex_in_position(&self) -> bool {
        true
    }

    /// `1 + max_i |v_i|`: the sides `s_i = n_i . (y - v_i)` are differences of terms that
    /// large near the polygon.
    fn rounding_scale(&self) -> f64 {
        let v = &self.vertices[..2 * self.count];
        1.0 + v
            .chunks_exact(2)
            .map(|p| p[0].hypot(p[1]))
            .fold(0.0_f64, f64::max)
    }

    fn name(&self) -> &'static str {
        "polygon"
    }
}

/// Which shipped shape a [`Shape`] is (for configs and command lines).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ShapeKind {
    /// [`Ellipse`].
    Ellipse,
    /// [`Ellipsoid`].
    Ellipsoid,
    /// [`Circle`].
    Circle,
    /// [`Sphere`].
    Sphere,
    /// [`HalfPlane`].
    HalfPlane,
    /// A half-space in 3D.
    HalfSpace,
    /// [`ConvexPolygon`] (with its `kappa`).
    Polygon,
}

impl ShapeKind {
    /// Every kind, with its config name.
    pub const ALL: [(ShapeKind, &'static str); 7] = [
        (ShapeKind::Ellipse, "ellipse"),
        (ShapeKind::Ellipsoid, "ellipsoid"),
        (ShapeKind::Circle, "circle"),
        (ShapeKind::Sphere, "sphere"),
        (ShapeKind::HalfPlane, "half_plane"),
        (ShapeKind::HalfSpace, "half_space"),
        (ShapeKind::Polygon, "polygon"),
    ];

    /// The kind named `name` (the config names of [`ShapeKind::ALL`]).
    ///
    /// # Errors
    /// [`Error::UnknownShape`].
    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL
            .iter()
            .find(|(_, n)| *n == name)
            .map(|(k, _)| *k)
            .ok_or_else(|| Error::UnknownShape {
                name: name.to_owned(),
            })
    }

    /// The config name.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(k, _)| *k == self)
            .map_or("?", |(_, n)| n)
    }

    /// The position dimension of the shape.
    pub fn dim(self) -> usize {
        match self {
            ShapeKind::Ellipsoid | ShapeKind::Sphere | ShapeKind::HalfSpace => 3,
            _ => 2,
        }
    }
}

/// Any shipped shape: what configs and command lines build, so that one scene can mix
/// walls, ellipses and polygons behind one [`Barrier`] type.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Shape {
    /// An ellipse.
    Ellipse(Ellipse),
    /// An axis-aligned ellipsoid.
    Ellipsoid(Ellipsoid),
    /// A disc.
    Circle(Circle),
    /// A ball.
    Sphere(Sphere),
    /// A wall in the plane.
    HalfPlane(HalfPlane),
    /// A wall in space.
    HalfSpace(HalfSpace<3>),
    /// A convex polygon.
    Polygon(ConvexPolygon),
}

/// Sharpness of polygons built by [`Shape::new`] (so `ln(4) / kappa = 0.014` for a box).
pub const DEFAULT_KAPPA: f64 = 100.0;

impl Shape {
    /// The shape of `kind` with parameters `theta` (polygons with [`DEFAULT_KAPPA`]).
    ///
    /// # Errors
    /// Those of the shape's constructor.
    ///
    /// # Example
    /// ```
    /// use ecbf::{Barrier, Shape, ShapeKind};
    /// let s = Shape::new(ShapeKind::parse("circle")?, &[0.0, 0.0, 1.0])?;
    /// assert_eq!(s.h(&[2.0, 0.0, 0.0, 0.0]), 3.0);
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn new(kind: ShapeKind, theta: &[f64]) -> Result<Self> {
        Ok(match kind {
            ShapeKind::Ellipse => Shape::Ellipse(Ellipse::from_slice(theta)?),
            ShapeKind::Ellipsoid => Shape::Ellipsoid(Ellipsoid::new(theta)?),
            ShapeKind::Circle => Shape::Circle(Circle::new(theta)?),
            ShapeKind::Sphere => Shape::Sphere(Sphere::new(theta)?),
            ShapeKind::HalfPlane => Shape::HalfPlane(HalfPlane::new(theta)?),
            ShapeKind::HalfSpace => Shape::HalfSpace(HalfSpace::<3>::new(theta)?),
            ShapeKind::Polygon => Shape::Polygon(ConvexPolygon::new(theta, DEFAULT_KAPPA)?),
        })
    }

    /// Its kind.
    pub fn kind(&self) -> ShapeKind {
        match self {
            Shape::Ellipse(_) => ShapeKind::Ellipse,
            Shape::Ellipsoid(_) => ShapeKind::Ellipsoid,
            Shape::Circle(_) => ShapeKind::Circle,
            Shape::Sphere(_) => ShapeKind::Sphere,
            Shape::HalfPlane(_) => ShapeKind::HalfPlane,
            Shape::HalfSpace(_) => ShapeKind::HalfSpace,
            Shape::Polygon(_) => ShapeKind::Polygon,
        }
    }
}

macro_rules! delegate {
    ($self:ident, $b:ident => $e:expr) => {
        match $self {
            Shape::Ellipse($b) => $e,
            Shape::Ellipsoid($b) => $e,
            Shape::Circle($b) => $e,
            Shape::Sphere($b) => $e,
            Shape::HalfPlane($b) => $e,
            Shape::HalfSpace($b) => $e,
            Shape::Polygon($b) => $e,
        }
    };
}

impl<const N: usize> Barrier<N> for Shape {
    fn params(&self) -> &[f64] {
        delegate!(self, b => Barrier::<N>::params(b))
    }

    fn h_param<S: Scalar>(&self, x: &[S; N], theta: &[S]) -> S {
        delegate!(self, b => b.h_param(x, theta))
    }

    #[inline(always)]
    fn h<S: Scalar>(&self, x: &[S; N]) -> S {
        delegate!(self, b => Barrier::<N>::h(b, x))
    }

    #[inline]
    fn position_dim(&self) -> Option<usize> {
        delegate!(self, b => Barrier::<N>::position_dim(b))
    }

    #[inline]
    fn convex_in_position(&self) -> bool {
        delegate!(self, b => Barrier::<N>::convex_in_position(b))
    }

    #[inline]
    fn quadric(&self) -> Option<Quadric> {
        delegate!(self, b => Barrier::<N>::quadric(b))
    }

    fn rounding_scale(&self) -> f64 {
        delegate!(self, b => Barrier::<N>::rounding_scale(b))
    }

    fn name(&self) -> &'static str {
        delegate!(self, b => Barrier::<N>::name(b))
    }
}
