//! Forward-mode dual numbers with `N` directions: `x = re + sum_i eps_i e_i` with
//! `e_i e_j = 0`, so that `f(x) = f(re) + f'(re) sum_i eps_i e_i` carries the value and `N`
//! directional derivatives (a gradient, or a Jacobian column block) through any generic
//! computation.
//!
//! The base scalar `S` is itself generic, so duals nest: `Dual<Dual<f64, N>, 1>` carries a
//! directional derivative whose entries are themselves gradients (second derivatives).

use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

use crate::ad::Scalar;

/// A dual number with value `re` and `N` derivative parts `eps`.
///
/// # Example
/// ```
/// use dynamics::ad::{Dual, Scalar};
/// // The gradient of f(x, y) = x y + sin(x) at (2, 3).
/// let x = Dual::<f64, 2>::variable(2.0, 0);
/// let y = Dual::<f64, 2>::variable(3.0, 1);
/// let f = x * y + x.sin();
/// assert_eq!(f.re, 6.0 + 2.0_f64.sin());
/// assert_eq!(f.eps, [3.0 + 2.0_f64.cos(), 2.0]);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual<S, const N: usize> {
    /// The value.
    pub re: S,
    /// The derivative parts.
    pub eps: [S; N],
}

impl<S: Scalar, const N: usize> Dual<S, N> {
    /// A constant (zero derivative parts).
    #[inline]
    pub fn constant(re: S) -> Self {
        Self {
            re,
            eps: [S::zero(); N],
        }
    }

    /// The `i`-th independent variable at the value `re` (`eps = e_i`; `i >= N` gives a
    /// constant).
    #[inline]
    pub fn variable(re: S, i: usize) -> Self {
        let mut d = Self::constant(re);
        if let Some(e) = d.eps.get_mut(i) {
            *e = S::one();
        }
        d
    }

    /// A value with the given derivative parts.
    #[inline]
    pub fn new(re: S, eps: [S; N]) -> Self {
        Self { re, eps }
    }

    /// `f(self)` from `f(re)` and `f'(re)` (the chain rule).
    #[inline]
    fn chain(self, f: S, df: S) -> Self {
        let mut eps = self.eps;
        for e in &mut eps {
            *e *= df;
        }
        Self { re: f, eps }
    }
}

impl<S: Scalar, const N: usize> Add for Dual<S, N> {
    type Output = Self;
    #[inline]
    fn add(mut self, rhs: Self) -> Self {
        self.re += rhs.re;
        for (a, b) in self.eps.iter_mut().zip(rhs.eps) {
            *a += b;
        }
        self
    }
}

impl<S: Scalar, const N: usize> Sub for Dual<S, N> {
    type Output = Self;
    #[inline]
    fn sub(mut self, rhs: Self) -> Self {
        self.re -= rhs.re;
        for (a, b) in self.eps.iter_mut().zip(rhs.eps) {
            *a -= b;
        }
        self
    }
}

impl<S: Scalar, const N: usize> Mul for Dual<S, N> {
    type Output = Self;
    #[inline]
    fn mul(self, rhs: Self) -> Self {
        let mut eps = [S::zero(); N];
        for (i, e) in eps.iter_mut().enumerate() {
            *e = self.re * rhs.eps[i] + self.eps[i] * rhs.re;
        }
        Self {
            re: self.re * rhs.re,
            eps,
        }
    }
}

impl<S: Scalar, const N: usize> Div for Dual<S, N> {
    type Output = Self;
    #[inline]
    fn div(self, rhs: Self) -> Self {
        let inv = rhs.re.recip();
        let q = self.re * inv;
        let mut eps = [S::zero(); N];
        for (i, e) in eps.iter_mut().enumerate() {
            *e = (self.eps[i] - q * rhs.eps[i]) * inv;
        }
        Self { re: q, eps }
    }
}

impl<S: Scalar, const N: usize> Neg for Dual<S, N> {
    type Output = Self;
    #[inline]
    fn neg(mut self) -> Self {
        self.re = -self.re;
        for e in &mut self.eps {
            *e = -*e;
        }
        self
    }
}

impl<S: Scalar, const N: usize> Add<f64> for Dual<S, N> {
    type Output = Self;
    #[inline]
    fn add(mut self, rhs: f64) -> Self {
        self.re = self.re + rhs;
        self
    }
}

impl<S: Scalar, const N: usize> Sub<f64> for Dual<S, N> {
    type Output = Self;
    #[inline]
    fn sub(mut self, rhs: f64) -> Self {
        self.re = self.re - rhs;
        self
    }
}

impl<S: Scalar, const N: usize> Mul<f64> for Dual<S, N> {
    type Output = Self;
    #[inline]
    fn mul(mut self, rhs: f64) -> Self {
        self.re = self.re * rhs;
        for e in &mut self.eps {
            *e = *e * rhs;
        }
        self
    }
}

impl<S: Scalar, const N: usize> Div<f64> for Dual<S, N> {
    type Output = Self;
    #[inline]
    fn div(mut self, rhs: f64) -> Self {
        self.re = self.re / rhs;
        for e in &mut self.eps {
            *e = *e / rhs;
        }
        self
    }
}

impl<S: Scalar, const N: usize> AddAssign for Dual<S, N> {
    #[inline]
    fn add_assign(&mut self, rhs: Self) {
        *self = *self + rhs;
    }
}

impl<S: Scalar, const N: usize> SubAssign for Dual<S, N> {
    #[inline]
    fn sub_assign(&mut self, rhs: Self) {
        *self = *self - rhs;
    }
}

impl<S: Scalar, const N: usize> MulAssign for Dual<S, N> {
    #[inline]
    fn mul_assign(&mut self, rhs: Self) {
        *self = *self * rhs;
    }
}

impl<S: Scalar, const N: usize> Scalar for Dual<S, N> {
    #[inline]
    fn from_f64(v: f64) -> Self {
        Self::constant(S::from_f64(v))
    }
    #[inline]
    fn re(&self) -> f64 {
        self.re.re()
    }
    #[inline]
    fn sqrt(self) -> Self {
        let s = self.re.sqrt();
        self.chain(s, (s * 2.0).recip())
    }
    #[inline]
    fn exp(self) -> Self {
        let e = self.re.exp();
        self.chain(e, e)
    }
    #[inline]
    fn ln(self) -> Self {
        self.chain(self.re.ln(), self.re.recip())
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.re.sin_cos();
        (self.chain(s, c), self.chain(c, -s))
    }
    #[inline]
    fn tanh(self) -> Self {
        let t = self.re.tanh();
        self.chain(t, -(t * t) + 1.0)
    }
    #[inline]
    fn atan(self) -> Self {
        self.chain(self.re.atan(), (self.re * self.re + 1.0).recip())
    }
    #[inline]
    fn recip(self) -> Self {
        let inv = self.re.recip();
        self.chain(inv, -(inv * inv))
    }
}
