//! The chain of integrators of order `r` in `d` spatial dimensions and its exact
//! zero-order-hold discretisation (DESIGN 2.1; the paper's double and quadruple integrators
//! are `d = 2`, `r = 2` and `r = 4`).
//!
//! State in block order `x = [y, y', ..., y^(r-1)]`, each block `d` long, input `u = y^(r)`:
//! `x' = A x + B u`, `A` shifts the blocks up, `B = [0; ...; 0; I_d]`.
//!
//! With the input held over a step of length `dt` the flow is exact:
//! `x_{t+1} = Phi x_t + Gamma u_t`, `Phi = exp(A dt)` with block `(i, j) = dt^(j-i)/(j-i)! I`
//! for `j >= i`, and `Gamma` block `i = dt^(r-i)/(r-i)! I`. Inside the step the position is
//! the polynomial `y(s) = sum_{k=0}^{r-1} y^(k) s^k/k! + u s^r/r!`, `s in [0, dt]`.
//!
//! [`IntegratorChain::step`] and [`IntegratorChain::step_vjp`] use this block/scalar
//! structure directly (`O(r^2 d)` flops, no allocation); the dense matrices are available
//! for one-off use.

use faer::{Mat, MatRef};

use crate::error::{check_finite, check_len};
use crate::lqr::{Lqr, lqr};
use crate::{ControlAffine, Error, Result};

/// A chain of integrators of order `r >= 1` in `d >= 1` spatial dimensions, discretised with
/// a zero-order hold of period `dt`.
#[derive(Debug, Clone, PartialEq)]
pub struct IntegratorChain {
    order: usize,
    dim: usize,
    dt: f64,
    /// `coef[k] = dt^k / k!` for `k = 0..=r`: the scalar entries of `Phi` and `Gamma`.
    coef: Vec<f64>,
}

impl IntegratorChain {
    /// Creates the chain of order `order` (`r`) in dimension `dim` (`d`) with ZOH period `dt`.
    ///
    /// # Errors
    /// [`Error::ZeroOrder`], [`Error::ZeroDim`], or [`Error::InvalidDt`] for `dt <= 0` or a
    /// non-finite `dt`.
    ///
    /// # Example
    /// ```
    /// use dynamics::IntegratorChain;
    /// // The planar double integrator, x = [px, py, vx, vy].
    /// let di = IntegratorChain::new(2, 2, 0.1)?;
    /// let mut x_next = [0.0; 4];
    /// di.step(&[0.0, 0.0, 1.0, 0.0], &[2.0, 0.0], &mut x_next)?;
    /// // px = v dt + u dt^2 / 2
    /// assert!((x_next[0] - (0.1 + 2.0 * 0.01 / 2.0)).abs() < 1e-15);
    /// assert!((x_next[2] - (1.0 + 2.0 * 0.1)).abs() < 1e-15);
    /// # Ok::<(), dynamics::Error>(())
    /// ```
    pub fn new(order: usize, dim: usize, dt: f64) -> Result<Self> {
        if order == 0 {
            return Err(Error::ZeroOrder);
        }
        if dim == 0 {
            return Err(Error::ZeroDim);
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::InvalidDt { dt });
        }
        let mut coef = Vec::with_capacity(order + 1);
        let mut c = 1.0;
        for k in 0..=order {
            coef.push(c);
            c *= dt / (k + 1) as f64;
        }
        Ok(Self {
            order,
            dim,
            dt,
            coef,
        })
    }

    /// Order `r` of the chain (the input is the `r`-th derivative of the position).
    pub fn order(&self) -> usize {
        self.order
    }

    /// Spatial dimension `d` (length of one block, and of the input).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Zero-order-hold period `dt`.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// State dimension `n = r d`.
    pub fn state_dim(&self) -> usize {
        self.order * self.dim
    }

    /// Input dimension `d`.
    pub fn input_dim(&self) -> usize {
        self.dim
    }

    fn check_state_input(&self, x: &[f64], u: &[f64], x_out: &[f64]) -> Result<()> {
        let n = self.state_dim();
        check_len("x", x, n)?;
        check_len("u", u, self.dim)?;
        check_len("x_next", x_out, n)?;
        check_finite("x", x)?;
        check_finite("u", u)
    }

    /// One exact ZOH step `x_next = Phi x + Gamma u`. Allocation-free.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] (`x`, `x_next`: `n`; `u`: `d`), [`Error::NonFinite`] in `x`
    /// or `u`.
    pub fn step(&self, x: &[f64], u: &[f64], x_next: &mut [f64]) -> Result<()> {
        self.check_state_input(x, u, x_next)?;
        let (r, d) = (self.order, self.dim);
        for i in 0..r {
            for a in 0..d {
                let mut acc = self.coef[r - i] * u[a];
                for j in i..r {
                    acc += self.coef[j - i] * x[j * d + a];
                }
                x_next[i * d + a] = acc;
            }
        }
        Ok(())
    }

    /// Vector-Jacobian product of one step: given the cotangent `x_next_bar` of `x_next`,
    /// **adds** `Phi^T x_next_bar` to `x_bar` and `Gamma^T x_next_bar` to `u_bar`.
    /// The step is linear, so no primal values are needed. Allocation-free.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] (`x_next_bar`, `x_bar`: `n`; `u_bar`: `d`),
    /// [`Error::NonFinite`] in `x_next_bar`.
    pub fn step_vjp(&self, x_next_bar: &[f64], x_bar: &mut [f64], u_bar: &mut [f64]) -> Result<()> {
        let n = self.state_dim();
        check_len("x_next_bar", x_next_bar, n)?;
        check_len("x_bar", x_bar, n)?;
        check_len("u_bar", u_bar, self.dim)?;
        check_finite("x_next_bar", x_next_bar)?;
        let (r, d) = (self.order, self.dim);
        for a in 0..d {
            let mut ub = 0.0;
            for i in 0..r {
                ub += self.coef[r - i] * x_next_bar[i * d + a];
            }
            u_bar[a] += ub;
            for j in 0..r {
                let mut acc = 0.0;
                for i in 0..=j {
                    acc += self.coef[j - i] * x_next_bar[i * d + a];
                }
                x_bar[j * d + a] += acc;
            }
        }
        Ok(())
    }

    /// The exact state at time `s >= 0` after `x` under the input `u` held constant
    /// (`s = dt` is [`step`](Self::step)). Allocation-free.
    ///
    /// # Errors
    /// [`Error::InvalidTime`] for a negative or non-finite `s`, and the errors of
    /// [`step`](Self::step).
    pub fn state_at(&self, x: &[f64], u: &[f64], s: f64, x_out: &mut [f64]) -> Result<()> {
        if !(s.is_finite() && s >= 0.0) {
            return Err(Error::InvalidTime { s });
        }
        self.check_state_input(x, u, x_out)?;
        let (r, d) = (self.order, self.dim);
        for i in 0..r {
            for a in 0..d {
                let mut c = 1.0;
                let mut acc = 0.0;
                for j in i..r {
                    acc += c * x[j * d + a];
                    c *= s / (j - i + 1) as f64;
                }
                x_out[i * d + a] = acc + c * u[a];
            }
        }
        Ok(())
    }

    /// Monomial coefficients of the `deriv`-th derivative of the position inside one step
    /// under the held input: `y^(deriv)(s) = sum_j coeffs[j] s^j` with
    /// `coeffs[j] = w_{deriv + j} / j!` (`w_k = y^(k)` from `x` for `k < r`, `w_r = u`).
    ///
    /// `coeffs` has `(r + 1) d` entries, coefficient `j` of axis `a` at `j * d + a`; the
    /// entries above degree `r - deriv` are set to zero. Allocation-free.
    ///
    /// # Errors
    /// [`Error::DerivativeOrder`] for `deriv > r`, [`Error::LengthMismatch`] (`x`: `n`,
    /// `u`: `d`, `coeffs`: `(r + 1) d`), [`Error::NonFinite`] in `x` or `u`.
    pub fn position_poly(
        &self,
        x: &[f64],
        u: &[f64],
        deriv: usize,
        coeffs: &mut [f64],
    ) -> Result<()> {
        let (r, d) = (self.order, self.dim);
        if deriv > r {
            return Err(Error::DerivativeOrder { deriv, order: r });
        }
        check_len("x", x, r * d)?;
        check_len("u", u, d)?;
        check_len("coeffs", coeffs, (r + 1) * d)?;
        check_finite("x", x)?;
        check_finite("u", u)?;
        coeffs.fill(0.0);
        let mut inv_fact = 1.0;
        for j in 0..=(r - deriv) {
            let k = deriv + j;
            for a in 0..d {
                let w = if k < r { x[k * d + a] } else { u[a] };
                coeffs[j * d + a] = w * inv_fact;
            }
            inv_fact /= (j + 1) as f64;
        }
        Ok(())
    }

    /// The continuous-time drift matrix `A` (`n x n`, shifts the blocks up).
    pub fn a(&self) -> Mat<f64> {
        let (r, d) = (self.order, self.dim);
        Mat::from_fn(
            r * d,
            r * d,
            |row, col| {
                if col == row + d { 1.0 } else { 0.0 }
            },
        )
    }

    /// The continuous-time input matrix `B = [0; ...; 0; I_d]` (`n x d`).
    pub fn b(&self) -> Mat<f64> {
        let (r, d) = (self.order, self.dim);
        Mat::from_fn(
            r * d,
            d,
            |row, col| {
                if row == (r - 1) * d + col { 1.0 } else { 0.0 }
            },
        )
    }

    /// The dense transition matrix `Phi = exp(A dt)` (`n x n`).
    pub fn phi(&self) -> Mat<f64> {
        let (r, d) = (self.order, self.dim);
        Mat::from_fn(r * d, r * d, |row, col| {
            let (i, a) = (row / d, row % d);
            let (j, b) = (col / d, col % d);
            if a == b && j >= i {
                self.coef[j - i]
            } else {
                0.0
            }
        })
    }

    /// The dense input matrix of the step, `Gamma` (`n x d`).
    pub fn gamma(&self) -> Mat<f64> {
        let (r, d) = (self.order, self.dim);
        Mat::from_fn(r * d, d, |row, col| {
            let (i, a) = (row / d, row % d);
            if a == col { self.coef[r - i] } else { 0.0 }
        })
    }

    /// Continuous-time LQR for this chain with state weight `q` (`n x n`, symmetric positive
    /// semidefinite) and input weight `r` (`d x d`, symmetric positive definite); see
    /// [`lqr`].
    ///
    /// # Errors
    /// Those of [`lqr`].
    pub fn lqr(&self, q: MatRef<'_, f64>, r: MatRef<'_, f64>) -> Result<Lqr> {
        lqr(self.a().as_ref(), self.b().as_ref(), q, r)
    }

    /// Continuous-time LQR with `Q = I`, `R = I` (DESIGN 3 defaults).
    ///
    /// # Errors
    /// Those of [`lqr`] (not expected for a chain: it is controllable and `Q = I` observes
    /// every state).
    ///
    /// # Example
    /// ```
    /// use dynamics::IntegratorChain;
    /// let lqr = IntegratorChain::new(2, 1, 0.02)?.lqr_identity()?;
    /// // The double integrator with Q = I, R = I: K = [1, sqrt(3)].
    /// assert!((lqr.k()[(0, 0)] - 1.0).abs() < 1e-10);
    /// assert!((lqr.k()[(0, 1)] - 3f64.sqrt()).abs() < 1e-10);
    /// # Ok::<(), dynamics::Error>(())
    /// ```
    pub fn lqr_identity(&self) -> Result<Lqr> {
        let n = self.state_dim();
        let q = Mat::<f64>::identity(n, n);
        let r = Mat::<f64>::identity(self.dim, self.dim);
        self.lqr(q.as_ref(), r.as_ref())
    }
}

impl ControlAffine for IntegratorChain {
    fn state_dim(&self) -> usize {
        IntegratorChain::state_dim(self)
    }

    fn input_dim(&self) -> usize {
        self.dim
    }

    /// `f(x) = A x`: block `i` of the output is block `i + 1` of `x`, the last block is zero.
    fn f(&self, x: &[f64], f_out: &mut [f64]) -> Result<()> {
        let n = IntegratorChain::state_dim(self);
        check_len("x", x, n)?;
        check_len("f_out", f_out, n)?;
        check_finite("x", x)?;
        let d = self.dim;
        f_out[..n - d].copy_from_slice(&x[d..]);
        f_out[n - d..].fill(0.0);
        Ok(())
    }

    /// `g(x) = B`, row-major `n x d`.
    fn g(&self, x: &[f64], g_out: &mut [f64]) -> Result<()> {
        let n = IntegratorChain::state_dim(self);
        let d = self.dim;
        check_len("x", x, n)?;
        check_len("g_out", g_out, n * d)?;
        check_finite("x", x)?;
        g_out.fill(0.0);
        for a in 0..d {
            g_out[((self.order - 1) * d + a) * d + a] = 1.0;
        }
        Ok(())
    }
}
