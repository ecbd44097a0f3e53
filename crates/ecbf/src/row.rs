//! The ECBF constraint row and its vector-Jacobian product (DESIGN 2.3, 2.5; the paper's
//! ECBF-QP constraint).
//!
//! The ECBF condition `L_f^r h + L_g L_f^{r-1} h u >= -K_alpha(p) eta` is the row
//! `a u + b >= 0` with `a = L_g L_f^{r-1} h(x)` and `b = L_f^r h(x) + K_alpha(p) . eta(x)`
//! (equivalently `v_r(x, u) >= 0`). BPTT consumes its adjoint: given `(a_bar, b_bar)`,
//! `eta_bar = b_bar K_alpha`, `K_bar = b_bar eta`, `lf_bar = b_bar`, `lg_bar = a_bar`,
//! pulled back to `x`, `e` (through the barrier) and `p` (through `K_alpha`).

use crate::barrier::{Barrier, Lie};
use crate::error::{check_len, check_order};
use crate::gains::{k_alpha, k_alpha_vjp};
use crate::{MAX_ORDER, POS_DIM, Result};

/// One constraint row `a u + b >= 0` (also used as its cotangent `(a_bar, b_bar)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstraintRow {
    /// `a = L_g L_f^{r-1} h(x)`.
    pub a: [f64; POS_DIM],
    /// `b = L_f^r h(x) + K_alpha(p) . eta(x)`.
    pub b: f64,
}

fn check_poles<B: Barrier + ?Sized>(barrier: &B, p: &[f64]) -> Result<()> {
    check_order(barrier.order())?;
    check_len("p", p, barrier.order())
}

/// The ECBF row `(a, b)` of `barrier` at the state `x` with the poles `p` (length `r`).
/// Allocation-free.
///
/// # Errors
/// [`crate::Error::LengthMismatch`] (`x`: `n`, `p`: `r`), [`crate::Error::NonFinite`].
///
/// # Example
/// ```
/// use ecbf::{Ellipse, constraint_row};
/// let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0], 2)?;
/// let row = constraint_row(&obs, &[1.0, 0.0, -1.0, 0.0], &[1.0, 2.0])?;
/// // a = 2 Q (y - c) = (8, 0); b = L_f^2 h + k_0 h + k_1 h' = 8 + 2*3 + 3*(-8).
/// assert_eq!(row.a, [8.0, 0.0]);
/// assert_eq!(row.b, 8.0 + 6.0 - 24.0);
/// # Ok::<(), ecbf::Error>(())
/// ```
pub fn constraint_row<B: Barrier + ?Sized>(
    barrier: &B,
    x: &[f64],
    p: &[f64],
) -> Result<ConstraintRow> {
    check_poles(barrier, p)?;
    let k = k_alpha(p)?;
    let lie = barrier.lie(x)?;
    let b = lie.lf_r + (0..p.len()).map(|i| k[i] * lie.eta[i]).sum::<f64>();
    Ok(ConstraintRow { a: lie.lg, b })
}

/// Vector-Jacobian product of [`constraint_row`]: given the cotangent `row_bar =
/// (a_bar, b_bar)`, **adds** the gradients to `x_bar` (length `n`), `p_bar` (length `r`) and
/// `e_bar` (length [`Barrier::num_params`]). Allocation-free.
///
/// # Errors
/// Those of [`constraint_row`] and of [`Barrier::lie_vjp`], [`crate::Error::LengthMismatch`]
/// (`p_bar`).
pub fn constraint_row_vjp<B: Barrier + ?Sized>(
    barrier: &B,
    x: &[f64],
    p: &[f64],
    row_bar: &ConstraintRow,
    x_bar: &mut [f64],
    p_bar: &mut [f64],
    e_bar: &mut [f64],
) -> Result<()> {
    check_poles(barrier, p)?;
    check_len("p_bar", p_bar, p.len())?;
    let r = p.len();
    let k = k_alpha(p)?;
    let lie = barrier.lie(x)?;
    let mut lie_bar = Lie::zeros(r)?;
    for (eb, ki) in lie_bar.eta.iter_mut().zip(&k[..r]) {
        *eb = row_bar.b * ki;
    }
    lie_bar.lf_r = row_bar.b;
    lie_bar.lg = row_bar.a;
    barrier.lie_vjp(x, &lie_bar, x_bar, e_bar)?;
    let mut k_bar = [0.0; MAX_ORDER];
    for (kb, eta) in k_bar.iter_mut().zip(&lie.eta[..r]) {
        *kb = row_bar.b * eta;
    }
    k_alpha_vjp(p, &k_bar[..r], p_bar)
}
