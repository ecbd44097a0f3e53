//! The dynamically extended unicycle: state `x = [px, py, theta, v]`, input `u = [a, omega]`,
//!
//! ```text
//! px' = v cos(theta),   py' = v sin(theta),   theta' = omega,   v' = a,
//! ```
//!
//! i.e. `f(x) = [v cos theta, v sin theta, 0, 0]`, `g = [[0, 0], [0, 0], [0, 1], [1, 0]]`.
//! `theta` is the heading measured counter-clockwise from the `+x` axis (a positive `omega`
//! turns left), `v` the signed forward speed (negative drives backwards). The position is
//! `(px, py)`, with `p' = v e`, `p'' = a e + v omega e_perp` (`e = (cos theta, sin theta)`,
//! `e_perp = (-sin theta, cos theta)`; [`System::position_kinematics`]). A barrier on the
//! position has relative degree 2 (`a` and `omega` enter `h''`), except where
//! `L_g L_f h = grad h . [e, v e_perp]` vanishes (at rest with the heading tangent to the
//! level set of `h`).
//!
//! The held input is integrated with RK4 ([`System::step`]'s default) with a configurable
//! number of substeps; [`System::vector_field_vjp`] is the hand-written Jacobian (tested
//! against the generic AD one; the `vector_field_vjp` benches of this crate measure both).

use crate::ad::Scalar;
use crate::system::{MAX_SUBSTEPS, PositionKinematics, System};
use crate::{Error, Result};

/// The dynamically extended unicycle (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unicycle {
    dt: f64,
    substeps: usize,
}

impl Unicycle {
    /// A unicycle sampled every `dt`, the held input integrated by `substeps` RK4 substeps.
    ///
    /// # Errors
    /// [`Error::InvalidDt`], [`Error::InvalidSubsteps`] unless `1 <= substeps <= 64`.
    ///
    /// # Example
    /// ```
    /// use dynamics::{System, Unicycle};
    /// let car = Unicycle::new(0.1, 2)?;
    /// // Driving straight along +x at 1 m/s without input.
    /// let x = car.step(&[0.0, 0.0, 0.0, 1.0], &[0.0, 0.0]);
    /// assert!((x[0] - 0.1).abs() < 1e-15 && x[1] == 0.0);
    /// # Ok::<(), dynamics::Error>(())
    /// ```
    pub fn new(dt: f64, substeps: usize) -> Result<Self> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::InvalidDt { dt });
        }
        if !(1..=MAX_SUBSTEPS).contains(&substeps) {
            return Err(Error::InvalidSubsteps {
                substeps,
                max: MAX_SUBSTEPS,
            });
        }
        Ok(Self { dt, substeps })
    }
}

impl System<4, 2> for Unicycle {
    #[inline]
    fn drift<S: Scalar>(&self, x: &[S; 4]) -> [S; 4] {
        let (s, c) = x[2].sin_cos();
        [x[3] * c, x[3] * s, S::zero(), S::zero()]
    }

    #[inline]
    fn input_matrix<S: Scalar>(&self, _x: &[S; 4]) -> [[S; 2]; 4] {
        let (o, l) = (S::zero(), S::one());
        [[o, o], [o, o], [o, l], [l, o]]
    }

    #[inline]
    fn dt(&self) -> f64 {
        self.dt
    }

    #[inline]
    fn position_dim(&self) -> usize {
        2
    }

    #[inline]
    fn substeps(&self) -> usize {
        self.substeps
    }

    /// `p' = v e`, `p'' = a e + v omega e_perp` with `e = (cos theta, sin theta)`,
    /// `e_perp = (-sin theta, cos theta)`: `a_0 = 0`, `B = [e, v e_perp]`.
    #[inline]
    fn position_kinematics<S: Scalar>(&self, x: &[S; 4]) -> Option<PositionKinematics<S, 2>> {
        let (s, c) = x[2].sin_cos();
        let v = x[3];
        let o = S::zero();
        Some(PositionKinematics {
            velocity: [v * c, v * s, o],
            drift: [o; 3],
            input: [[c, -(v * s)], [s, v * c], [o, o]],
        })
    }

    /// `J_x^T w` with the only non-zero Jacobian entries `d(v cos)/d theta = -v sin`,
    /// `d(v cos)/dv = cos`, `d(v sin)/d theta = v cos`, `d(v sin)/dv = sin`;
    /// `g^T w = [w_3, w_2]`.
    #[inline]
    fn vector_field_vjp(&self, x: &[f64; 4], _u: &[f64; 2], w: &[f64; 4]) -> ([f64; 4], [f64; 2]) {
        let (s, c) = x[2].sin_cos();
        let v = x[3];
        (
            [0.0, 0.0, v * (c * w[1] - s * w[0]), c * w[0] + s * w[1]],
            [w[3], w[2]],
        )
    }
}
