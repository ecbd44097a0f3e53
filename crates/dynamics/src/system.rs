//! The control-affine system abstraction `x' = f(x) + g(x) u` (DESIGN 2.1).
//!
//! Everything above this crate (barriers, QP, trainer) talks to a system through
//! [`ControlAffine`] only: the drift `f(x)` and the input matrix `g(x)` are written into
//! caller-owned buffers, so evaluating them allocates nothing.

use crate::Result;

/// A control-affine system `x' = f(x) + g(x) u` with `x in R^n`, `u in R^m`.
///
/// Implementations write into caller buffers and must not allocate.
pub trait ControlAffine {
    /// State dimension `n`.
    fn state_dim(&self) -> usize;
    /// Input dimension `m`.
    fn input_dim(&self) -> usize;
    /// Writes the drift `f(x)` (length `n`) into `f_out`.
    ///
    /// # Errors
    /// A length mismatch of `x` or `f_out`, or a non-finite entry of `x`.
    fn f(&self, x: &[f64], f_out: &mut [f64]) -> Result<()>;
    /// Writes the input matrix `g(x)` (`n x m`, row-major: entry `(i, j)` at `i * m + j`)
    /// into `g_out`.
    ///
    /// # Errors
    /// A length mismatch of `x` or `g_out`, or a non-finite entry of `x`.
    fn g(&self, x: &[f64], g_out: &mut [f64]) -> Result<()>;
}
