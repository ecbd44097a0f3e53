//! Truncated univariate Taylor series `a(t) = sum_{k<K} a_k t^k` (Taylor-mode automatic
//! differentiation, Griewank & Walther, *Evaluating Derivatives*, ch. 13).
//!
//! Arithmetic on series is exact up to the truncation order: `(a b)_k = sum_j a_j b_{k-j}`,
//! `(a / b)_k = (a_k - sum_{j<k} (a/b)_j b_{k-j}) / b_0`, and every elementary function
//! `f` by the recurrence that follows from `f(a)' = f'(a) a'`, e.g. for `e = exp(a)`:
//! `e_k = (1/k) sum_{j=1..k} j a_j e_{k-j}`. So evaluating a smooth generic function on the
//! series `a(t) = x + t v` gives all its derivatives along `v` up to order `K - 1`
//! (`f^(k) = k! coefficient_k`), and evaluating a vector field on the series of a trajectory
//! gives the trajectory's Taylor expansion (the basis of the Lie derivatives in `ecbf`).
//!
//! The coefficient type `S` is generic: `Taylor<Dual<f64, N>, K>` carries, in every
//! coefficient, its gradient with respect to `N` inputs.

use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

use crate::ad::Scalar;

/// A Taylor series truncated after the coefficient of `t^(K-1)`.
///
/// # Example
/// ```
/// use dynamics::ad::{Scalar, Taylor};
/// // exp(t) = 1 + t + t^2/2 + t^3/6 + ...
/// let t = Taylor::<f64, 4>::variable(0.0);
/// let e = t.exp();
/// assert_eq!(e.c, [1.0, 1.0, 0.5, 1.0 / 6.0]);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Taylor<S, const K: usize> {
    /// The coefficients, `c[k]` of `t^k`.
    pub c: [S; K],
}

impl<S: Scalar, const K: usize> Taylor<S, K> {
    /// The constant series `v`.
    #[inline]
    pub fn constant(v: S) -> Self {
        const { assert!(K > 0, "a Taylor series needs at least one coefficient") };
        let mut c = [S::zero(); K];
        c[0] = v;
        Self { c }
    }

    /// The series `x + t` (the independent variable at `x`).
    #[inline]
    pub fn variable(x: S) -> Self {
        let mut s = Self::constant(x);
        if K > 1 {
            s.c[1] = S::one();
        }
        s
    }

    /// The series with the given coefficients.
    #[inline]
    pub fn new(c: [S; K]) -> Self {
        Self { c }
    }

    /// `k`-th derivative at `t = 0`: `k! c_k`.
    #[inline]
    pub fn derivative(&self, k: usize) -> S {
        let mut f = 1.0;
        for i in 2..=k {
            f *= i as f64;
        }
        self.c[k] * f
    }

    /// `sum_{j=1..k} j a_j b_{k-j} / k`, the convolution of the elementary-function
    /// recurrences.
    #[inline]
    fn dconv(a: &[S; K], b: &[S; K], k: usize) -> S {
        let mut acc = S::zero();
        for j in 1..=k {
            acc += a[j] * b[k - j] * (j as f64);
        }
        acc / (k as f64)
    }
}

impl<S: Scalar, const K: usize> Add for Taylor<S, K> {
    type Output = Self;
    #[inline]
    fn add(mut self, rhs: Self) -> Self {
        for (a, b) in self.c.iter_mut().zip(rhs.c) {
            *a += b;
        }
        self
    }
}

impl<S: Scalar, const K: usize> Sub for Taylor<S, K> {
    type Output = Self;
    #[inline]
    fn sub(mut self, rhs: Self) -> Self {
        for (a, b) in self.c.iter_mut().zip(rhs.c) {
            *a -= b;
        }
        self
    }
}

impl<S: Scalar, const K: usize> Mul for Taylor<S, K> {
    type Output = Self;
    #[inline]
    fn mul(self, rhs: Self) -> Self {
        let mut c = [S::zero(); K];
        for (k, ck) in c.iter_mut().enumerate() {
            let mut acc = self.c[0] * rhs.c[k];
            for j in 1..=k {
                acc += self.c[j] * rhs.c[k - j];
            }
            *ck = acc;
        }
        Self { c }
    }
}

impl<S: Scalar, const K: usize> Div for Taylor<S, K> {
    type Output = Self;
    #[inline]
    fn div(self, rhs: Self) -> Self {
        let inv = rhs.c[0].recip();
        let mut q = [S::zero(); K];
        for k in 0..K {
            let mut acc = self.c[k];
            for (j, qj) in q.iter().enumerate().take(k) {
                acc -= *qj * rhs.c[k - j];
            }
            q[k] = acc * inv;
        }
        Self { c: q }
    }
}

impl<S: Scalar, const K: usize> Neg for Taylor<S, K> {
    type Output = Self;
    #[inline]
    fn neg(mut self) -> Self {
        for v in &mut self.c {
            *v = -*v;
        }
        self
    }
}

impl<S: Scalar, const K: usize> Add<f64> for Taylor<S, K> {
    type Output = Self;
    #[inline]
    fn add(mut self, rhs: f64) -> Self {
        self.c[0] = self.c[0] + rhs;
        self
    }
}

impl<S: Scalar, const K: usize> Sub<f64> for Taylor<S, K> {
    type Output = Self;
    #[inline]
    fn sub(mut self, rhs: f64) -> Self {
        self.c[0] = self.c[0] - rhs;
        self
    }
}

impl<S: Scalar, const K: usize> Mul<f64> for Taylor<S, K> {
    type Output = Self;
    #[inline]
    fn mul(mut self, rhs: f64) -> Self {
        for v in &mut self.c {
            *v = *v * rhs;
        }
        self
    }
}

impl<S: Scalar, const K: usize> Div<f64> for Taylor<S, K> {
    type Output = Self;
    #[inline]
    fn div(mut self, rhs: f64) -> Self {
        for v in &mut self.c {
            *v = *v / rhs;
        }
        self
    }
}

impl<S: Scalar, const K: usize> AddAssign for Taylor<S, K> {
    #[inline]
    fn add_assign(&mut self, rhs: Self) {
        *self = *self + rhs;
    }
}

impl<S: Scalar, const K: usize> SubAssign for Taylor<S, K> {
    #[inline]
    fn sub_assign(&mut self, rhs: Self) {
        *self = *self - rhs;
    }
}

impl<S: Scalar, const K: usize> MulAssign for Taylor<S, K> {
    #[inline]
    fn mul_assign(&mut self, rhs: Self) {
        *self = *self * rhs;
    }
}

impl<S: Scalar, const K: usize> Scalar for Taylor<S, K> {
    #[inline]
    fn from_f64(v: f64) -> Self {
        Self::constant(S::from_f64(v))
    }

    #[inline]
    fn re(&self) -> f64 {
        self.c[0].re()
    }

    fn sqrt(self) -> Self {
        let a = &self.c;
        let mut s = [S::zero(); K];
        s[0] = a[0].sqrt();
        let inv = (s[0] * 2.0).recip();
        for k in 1..K {
            let mut acc = a[k];
            for j in 1..k {
                acc -= s[j] * s[k - j];
            }
            s[k] = acc * inv;
        }
        Self { c: s }
    }

    fn exp(self) -> Self {
        let a = &self.c;
        let mut e = [S::zero(); K];
        e[0] = a[0].exp();
        for k in 1..K {
            e[k] = Self::dconv(a, &e, k);
        }
        Self { c: e }
    }

    fn ln(self) -> Self {
        let a = &self.c;
        let mut l = [S::zero(); K];
        l[0] = a[0].ln();
        let inv = a[0].recip();
        for k in 1..K {
            let mut acc = S::zero();
            for j in 1..k {
                acc += l[j] * a[k - j] * (j as f64);
            }
            l[k] = (a[k] - acc / (k as f64)) * inv;
        }
        Self { c: l }
    }

    fn sin_cos(self) -> (Self, Self) {
        let a = &self.c;
        let mut s = [S::zero(); K];
        let mut c = [S::zero(); K];
        (s[0], c[0]) = a[0].sin_cos();
        for k in 1..K {
            s[k] = Self::dconv(a, &c, k);
            c[k] = -Self::dconv(a, &s, k);
        }
        (Self { c: s }, Self { c })
    }

    fn tanh(self) -> Self {
        // t' = (1 - t^2) a': w = 1 - t^2 is known up to order k - 1 when t_k is computed.
        let a = &self.c;
        let mut t = [S::zero(); K];
        let mut w = [S::zero(); K];
        t[0] = a[0].tanh();
        w[0] = -(t[0] * t[0]) + 1.0;
        for k in 1..K {
            t[k] = Self::dconv(a, &w, k);
            let mut sq = S::zero();
            for j in 0..=k {
                sq += t[j] * t[k - j];
            }
            w[k] = -sq;
        }
        Self { c: t }
    }

    fn atan(self) -> Self {
        // t' = a' / (1 + a^2) = a' r with r the series of 1 / (1 + a^2).
        let d = self * self + 1.0;
        let r = Self::one() / d;
        let a = &self.c;
        let mut t = [S::zero(); K];
        t[0] = a[0].atan();
        for (k, tk) in t.iter_mut().enumerate().skip(1) {
            *tk = Self::dconv(a, &r.c, k);
        }
        Self { c: t }
    }
}
