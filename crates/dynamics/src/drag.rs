//! A point mass with aerodynamic drag in `D` dimensions: state `x = [p, v]` (`N = 2 D`),
//! input `u` an acceleration command,
//!
//! ```text
//! p' = v,   v' = u - c_lin v - c_quad |v|_s v,   |v|_s = sqrt(|v|^2 + sigma^2) - sigma,
//! ```
//!
//! a nonlinear drift with a constant input matrix `g = [0; I]`. `|v|_s` is a smooth stand-in
//! for the speed `|v|`: `|v| - sigma < |v|_s <= |v|`, both vanish at rest, the gap
//! `|v| - |v|_s` grows to `sigma` and the ratio `|v|_s / |v|` tends to 1 as `|v| -> infinity`,
//! and it is smooth at rest (`|v|_s ~ |v|^2 / (2 sigma)`), so the Lie derivatives of every
//! order exist. The position is `p`; a barrier on it has relative degree 2
//! ([`System::position_kinematics`]: `p' = v`, `p'' = -(c_lin + c_quad |v|_s) v + u`). The held input
//! is integrated with RK4 ([`System::step`]'s default).

use crate::ad::Scalar;
use crate::system::{MAX_POSITION_DIM, MAX_SUBSTEPS, PositionKinematics, System};
use crate::{Error, Result};

/// Drag coefficients of a [`PointMassDrag`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drag {
    /// Linear (viscous) coefficient `c_lin >= 0` (1/s).
    pub c_lin: f64,
    /// Quadratic (aerodynamic) coefficient `c_quad >= 0` (1/m).
    pub c_quad: f64,
    /// Smoothing speed `sigma > 0` of `|v|_s` (m/s).
    pub sigma: f64,
}

impl Default for Drag {
    fn default() -> Self {
        Self {
            c_lin: 0.1,
            c_quad: 0.5,
            sigma: 0.1,
        }
    }
}

/// A point mass with drag (module docs), `N = 2 D` states, `D` inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointMassDrag<const N: usize, const D: usize> {
    drag: Drag,
    dt: f64,
    substeps: usize,
}

impl<const N: usize, const D: usize> PointMassDrag<N, D> {
    /// The point mass with drag `drag`, sampled every `dt`, `substeps` RK4 substeps.
    ///
    /// # Errors
    /// [`Error::ChainShape`] unless `N = 2 D`, `D >= 1`; [`Error::InvalidParameter`] for a
    /// negative or non-finite drag coefficient or a non-positive `sigma`;
    /// [`Error::InvalidDt`]; [`Error::InvalidSubsteps`].
    ///
    /// # Example
    /// ```
    /// use dynamics::{Drag, PointMassDrag, System};
    /// let sys = PointMassDrag::<4, 2>::new(Drag::default(), 0.02, 1)?;
    /// // Coasting: drag slows the point down.
    /// let x = sys.step(&[0.0, 0.0, 2.0, 0.0], &[0.0, 0.0]);
    /// assert!(x[2] < 2.0 && x[2] > 1.9);
    /// # Ok::<(), dynamics::Error>(())
    /// ```
    pub fn new(drag: Drag, dt: f64, substeps: usize) -> Result<Self> {
        if D == 0 || N != 2 * D {
            return Err(Error::ChainShape {
                states: N,
                inputs: D,
                max_order: 2,
            });
        }
        for (name, value) in [("c_lin", drag.c_lin), ("c_quad", drag.c_quad)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(Error::InvalidParameter {
                    name,
                    value,
                    reason: "a drag coefficient must be finite and non-negative",
                });
            }
        }
        if !(drag.sigma.is_finite() && drag.sigma > 0.0) {
            return Err(Error::InvalidParameter {
                name: "sigma",
                value: drag.sigma,
                reason: "the smoothing speed must be finite and positive",
            });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::InvalidDt { dt });
        }
        if !(1..=MAX_SUBSTEPS).contains(&substeps) {
            return Err(Error::InvalidSubsteps {
                substeps,
                max: MAX_SUBSTEPS,
            });
        }
        Ok(Self { drag, dt, substeps })
    }

    /// The drag coefficients.
    pub fn drag(&self) -> Drag {
        self.drag
    }

    /// `c_lin + c_quad |v|_s`, the factor of `-v` in `v'`.
    #[inline]
    fn drag_factor<S: Scalar>(&self, x: &[S; N]) -> S {
        let mut v2 = S::zero();
        for xi in &x[D..] {
            v2 += *xi * *xi;
        }
        let sigma = self.drag.sigma;
        let speed = (v2 + sigma * sigma).sqrt() - sigma;
        speed * self.drag.c_quad + self.drag.c_lin
    }
}

impl<const N: usize, const D: usize> System<N, D> for PointMassDrag<N, D> {
    #[inline]
    fn drift<S: Scalar>(&self, x: &[S; N]) -> [S; N] {
        let k = self.drag_factor(x);
        std::array::from_fn(|i| if i < D { x[i + D] } else { -(k * x[i]) })
    }

    #[inline]
    fn input_matrix<S: Scalar>(&self, _x: &[S; N]) -> [[S; D]; N] {
        std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                if i >= D && i - D == j {
                    S::one()
                } else {
                    S::zero()
                }
            })
        })
    }

    #[inline]
    fn dt(&self) -> f64 {
        self.dt
    }

    #[inline]
    fn position_dim(&self) -> usize {
        D
    }

    #[inline]
    fn substeps(&self) -> usize {
        self.substeps
    }

    /// `p' = v`, `p'' = -(c_lin + c_quad |v|_s) v + u` (`D <= MAX_POSITION_DIM`).
    #[inline]
    fn position_kinematics<S: Scalar>(&self, x: &[S; N]) -> Option<PositionKinematics<S, D>> {
        if D > MAX_POSITION_DIM || N != 2 * D {
            return None;
        }
        let k = self.drag_factor(x);
        let o = S::zero();
        let v = |i: usize| if i < D { x[D + i] } else { o };
        Some(PositionKinematics {
            velocity: std::array::from_fn(v),
            drift: std::array::from_fn(|i| if i < D { -(k * x[D + i]) } else { o }),
            input: std::array::from_fn(|i| {
                std::array::from_fn(|j| if i == j { S::one() } else { o })
            }),
        })
    }
}
