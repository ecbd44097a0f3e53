//! The barrier abstraction: what the QP rows, the validity bounds, the trainer and the
//! safety audit need from an obstacle, independent of its shape (DESIGN 2.2).
//!
//! A barrier `h(y)` on the position `y in R^2` of a planar chain of integrators of order `r`
//! (state `x = [y, y', ..., y^(r-1)]`, input `u = y^(r)`) has relative degree `r`:
//! `eta(x) = [h, h', ..., h^(r-1)]` (`h^(k) = L_f^k h`) depends on the state only, and
//! `h^(r) = L_f^r h(x) + L_g L_f^{r-1} h(x) u`.

use dynamics::IntegratorChain;

use crate::error::check_order;
use crate::{MAX_ORDER, POS_DIM, Result};

/// Lie derivatives of a barrier at one state, and (the same shape) their cotangent in a
/// backward pass.
///
/// Entries `eta[order..]` are zero and ignored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lie {
    order: usize,
    /// `eta = [h, h', ..., h^(r-1)]` in `eta[..r]`.
    pub eta: [f64; MAX_ORDER],
    /// `L_f^r h`.
    pub lf_r: f64,
    /// `L_g L_f^{r-1} h` (a row of length [`POS_DIM`]).
    pub lg: [f64; POS_DIM],
}

impl Lie {
    /// All-zero Lie data of order `r` (a cotangent to fill in a backward pass).
    ///
    /// # Errors
    /// [`crate::Error::InvalidOrder`] unless `1 <= r <= MAX_ORDER`.
    ///
    /// # Example
    /// ```
    /// let mut bar = ecbf::Lie::zeros(2)?;
    /// bar.eta[0] = 1.0; // d(loss)/dh
    /// assert_eq!(bar.eta(), &[1.0, 0.0]);
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    #[inline]
    pub fn zeros(r: usize) -> Result<Self> {
        check_order(r)?;
        Ok(Self {
            order: r,
            eta: [0.0; MAX_ORDER],
            lf_r: 0.0,
            lg: [0.0; POS_DIM],
        })
    }

    /// The order `r`.
    #[inline]
    pub fn order(&self) -> usize {
        self.order
    }

    /// `eta[..r]`.
    pub fn eta(&self) -> &[f64] {
        &self.eta[..self.order]
    }

    /// `eta[..r]`, mutable.
    pub fn eta_mut(&mut self) -> &mut [f64] {
        &mut self.eta[..self.order]
    }

    /// `h^(r) = L_f^r h + L_g L_f^{r-1} h u` for the input `u`.
    pub fn h_r(&self, u: [f64; POS_DIM]) -> f64 {
        self.lf_r + self.lg[0] * u[0] + self.lg[1] * u[1]
    }
}

/// The minimum of `h` over one zero-order-hold step and where it is attained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMin {
    /// `min_{s in [0, dt]} h(y(s))`.
    pub h_min: f64,
    /// The time `s in [0, dt]` since the start of the step at which it is attained.
    pub s_min: f64,
}

/// A barrier `h` of relative degree `r` on the planar chain of integrators.
///
/// Implementations validate their parameters at construction, so the methods only check
/// argument lengths and finiteness, and allocate nothing. Vector-Jacobian products **add**
/// into their output buffers.
pub trait Barrier {
    /// The relative degree `r` (the order of the chain it is used with).
    fn order(&self) -> usize;

    /// Length of the environment vector `e` (the gradient buffer `e_bar`).
    fn num_params(&self) -> usize;

    /// The state dimension `n = POS_DIM * r`.
    fn state_dim(&self) -> usize {
        POS_DIM * self.order()
    }

    /// `eta(x)`, `L_f^r h(x)` and `L_g L_f^{r-1} h(x)` at the state `x` (length `n`).
    ///
    /// # Errors
    /// [`crate::Error::LengthMismatch`], [`crate::Error::NonFinite`] in `x`.
    fn lie(&self, x: &[f64]) -> Result<Lie>;

    /// Vector-Jacobian product of [`lie`](Self::lie): given the cotangent `lie_bar`,
    /// **adds** `d<lie_bar, lie(x, e)>/dx` to `x_bar` (length `n`) and `.../de` to `e_bar`
    /// (length [`num_params`](Self::num_params)).
    ///
    /// # Errors
    /// [`crate::Error::LengthMismatch`] (also for `lie_bar` of another order),
    /// [`crate::Error::NonFinite`].
    fn lie_vjp(&self, x: &[f64], lie_bar: &Lie, x_bar: &mut [f64], e_bar: &mut [f64])
    -> Result<()>;

    /// The exact minimum of `h` over one ZOH step of `chain` from `x` under the held input
    /// `u`: the primitive of the continuous-time safety audit (DESIGN 2.8).
    ///
    /// # Errors
    /// [`crate::Error::OrderMismatch`], [`crate::Error::DimMismatch`], length and
    /// finiteness errors.
    fn intersample_min(&self, chain: &IntegratorChain, x: &[f64], u: &[f64]) -> Result<StepMin>;

    /// `eta(x) = [h, ..., h^(r-1)]` (entries `r..` zero).
    ///
    /// # Errors
    /// Those of [`lie`](Self::lie).
    fn eta(&self, x: &[f64]) -> Result<[f64; MAX_ORDER]> {
        Ok(self.lie(x)?.eta)
    }

    /// Vector-Jacobian product of [`eta`](Self::eta) (`eta_bar` of length `r`): **adds**
    /// into `x_bar` and `e_bar`.
    ///
    /// # Errors
    /// Those of [`lie_vjp`](Self::lie_vjp), and [`crate::Error::LengthMismatch`] for
    /// `eta_bar`.
    fn eta_vjp(
        &self,
        x: &[f64],
        eta_bar: &[f64],
        x_bar: &mut [f64],
        e_bar: &mut [f64],
    ) -> Result<()> {
        crate::error::check_len("eta_bar", eta_bar, self.order())?;
        let mut bar = Lie::zeros(self.order())?;
        bar.eta_mut().copy_from_slice(eta_bar);
        self.lie_vjp(x, &bar, x_bar, e_bar)
    }
}
