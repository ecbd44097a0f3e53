//! Forward-mode automatic differentiation for models written over a generic [`Scalar`].
//!
//! * [`Scalar`]: the number trait models are written over (`f64`, [`Dual`], [`Taylor`]).
//! * [`Dual`]: `N`-direction dual numbers (gradients, Jacobians), nestable.
//! * [`Taylor`]: truncated Taylor series in one variable (derivatives of any order along a
//!   direction, Taylor expansions of trajectories).
//! * [`jacobian`], [`seed`]: the Jacobian of a vector function of `N` inputs in one dual
//!   pass.
//!
//! Why not the `num-dual` crate: Lie derivatives of a barrier to an arbitrary relative
//! degree need the Taylor expansion of the flow (a truncated-series type, which `num-dual`
//! 0.15 does not have), and its vector-valued duals need `nalgebra`; the three types here
//! are plain `Copy` arrays that the compiler unrolls for the fixed dimensions of a system.

mod dual;
mod scalar;
mod taylor;

pub use dual::Dual;
pub use scalar::Scalar;
pub use taylor::Taylor;

/// `x` as `N` independent dual variables (`x_j` seeded with `e_j`).
#[inline]
pub fn seed<const N: usize>(x: &[f64; N]) -> [Dual<f64, N>; N] {
    std::array::from_fn(|j| Dual::variable(x[j], j))
}

/// The value and the Jacobian (`jac[i][j] = d f_i / d x_j`) of `f` at `x`, from one
/// evaluation on dual numbers seeded with the identity.
///
/// # Example
/// ```
/// use dynamics::ad::{Scalar, jacobian};
/// let (v, jac) = jacobian(&[1.0, 2.0], |x| [x[0] * x[1], x[0].sin()]);
/// assert_eq!(v, [2.0, 1.0_f64.sin()]);
/// assert_eq!(jac, [[2.0, 1.0], [1.0_f64.cos(), 0.0]]);
/// ```
#[inline]
pub fn jacobian<const N: usize, const M: usize, F>(x: &[f64; N], f: F) -> ([f64; M], [[f64; N]; M])
where
    F: FnOnce(&[Dual<f64, N>; N]) -> [Dual<f64, N>; M],
{
    let out = f(&seed(x));
    (out.map(|d| d.re), out.map(|d| d.eps))
}
