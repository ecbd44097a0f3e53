//! The scalar abstraction that systems, barriers and controllers are written over.
//!
//! A model written once over a generic `S: Scalar` is evaluated on `f64` for the forward
//! pass, on [`Dual`](crate::ad::Dual) numbers for gradients and Jacobians, and on
//! [`Taylor`](crate::ad::Taylor) series for Lie derivatives of any order: the same code
//! gives every derivative (forward-mode automatic differentiation).
//!
//! The trait is deliberately small: the field operations (also with an `f64` on the right),
//! and the smooth elementary functions a robot model needs. Write `x * 2.0`, not `2.0 * x`
//! (a foreign `f64` cannot be multiplied by a generic scalar on its left).

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A number type a model can be evaluated on: `f64`, and the differentiating types of
/// [`crate::ad`] (nested to any depth).
///
/// # Example
/// ```
/// use dynamics::ad::{Dual, Scalar};
/// // One generic function, its value and its derivative.
/// fn f<S: Scalar>(x: S) -> S {
///     x.sin() * x + 1.0
/// }
/// assert_eq!(f(0.5_f64), 0.5_f64.sin() * 0.5 + 1.0);
/// let d = f(Dual::<f64, 1>::variable(0.5, 0));
/// assert!((d.eps[0] - (0.5_f64.cos() * 0.5 + 0.5_f64.sin())).abs() < 1e-15);
/// ```
pub trait Scalar:
    Copy
    + Debug
    + Send
    + Sync
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + 'static
{
    /// The constant `v` (all derivative parts zero).
    fn from_f64(v: f64) -> Self;
    /// The value part (for nested types, the innermost real value).
    fn re(&self) -> f64;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Exponential.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Sine and cosine together.
    fn sin_cos(self) -> (Self, Self);
    /// Hyperbolic tangent.
    fn tanh(self) -> Self;
    /// Arc tangent.
    fn atan(self) -> Self;

    /// Zero.
    #[inline]
    fn zero() -> Self {
        Self::from_f64(0.0)
    }
    /// One.
    #[inline]
    fn one() -> Self {
        Self::from_f64(1.0)
    }
    /// Sine.
    #[inline]
    fn sin(self) -> Self {
        self.sin_cos().0
    }
    /// Cosine.
    #[inline]
    fn cos(self) -> Self {
        self.sin_cos().1
    }
    /// `1 / self`.
    #[inline]
    fn recip(self) -> Self {
        Self::one() / self
    }
    /// `self^2`.
    #[inline]
    fn square(self) -> Self {
        self * self
    }
    /// Integer power by repeated squaring (`n < 0` is the reciprocal).
    fn powi(self, n: i32) -> Self {
        let mut base = if n < 0 { self.recip() } else { self };
        let mut e = n.unsigned_abs();
        let mut acc = Self::one();
        while e > 0 {
            if e & 1 == 1 {
                acc *= base;
            }
            base *= base;
            e >>= 1;
        }
        acc
    }
}

impl Scalar for f64 {
    #[inline]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline]
    fn re(&self) -> f64 {
        *self
    }
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
    /// `f64::tanh` for `|x| < 0.35`; above, `sign(x) (1 - q) / (1 + q)` with
    /// `q = exp(-2 |x|) <= 0.5`: no cancellation in `1 - q`, so it is within a few ulp of
    /// `f64::tanh` (tested), and one `exp` costs a fraction of the `expm1` inside `f64::tanh`.
    #[inline]
    fn tanh(self) -> Self {
        let a = self.abs();
        if a >= 0.35 {
            let q = (-2.0 * a).exp();
            ((1.0 - q) / (1.0 + q)).copysign(self)
        } else {
            f64::tanh(self)
        }
    }
    #[inline]
    fn atan(self) -> Self {
        f64::atan(self)
    }
    #[inline]
    fn recip(self) -> Self {
        1.0 / self
    }
    #[inline]
    fn powi(self, n: i32) -> Self {
        f64::powi(self, n)
    }
}
