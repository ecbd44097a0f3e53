//! The ECBF constraint row and its vector-Jacobian products (the paper's ECBF-QP
//! constraint).
//!
//! The ECBF condition `L_f^r h + L_g L_f^(r-1) h u >= -K_alpha(p) eta` is the row
//! `a . u + b >= 0` with `a = L_g L_f^(r-1) h(x)` and `b = L_f^r h(x) + K_alpha(p) . eta(x)`
//! (equivalently `v_r(x, u) >= 0`), for the filter's barrier `h - margin`. On integrator
//! chains with barriers convex in the position the row also carries the sampled-data
//! condition of [`crate::sampled`]: `b = min(b_ecbf, b_s)` (same `a`), which keeps `h >= 0`
//! between samples for any poles ([`RowOptions::sampled_data`]).
//!
//! Backward, given `(a_bar, b_bar)`: `lg_bar = a_bar` always; on the ECBF branch
//! `eta_bar = b_bar K_alpha`, `lf_bar = b_bar`, `K_bar = b_bar eta`; on the sampled-data
//! branch `b_bar` flows through `b_s` instead (its kink: the branch taken, ties to ECBF).

// Index loops over small fixed dimensions mirror the formulas (sums over k, j, a).
#![allow(clippy::needless_range_loop)]

use dynamics::System;
use dynamics::ad::Dual;

use crate::barrier::{Barrier, MAX_PARAMS, Quadric};
use crate::error::{check_len, check_order};
use crate::gains::{k_alpha, k_alpha_vjp};
use crate::lie::{
    Lie, closed_lie, closed_lie_vjp_x, lie_vjp_theta, prepared_lie, prepared_lie_vjp_x,
};
use crate::sampled::{SampledRow, applies, sampled_row, sampled_row_vjp_x};
use crate::{Error, MAX_ORDER, Result};

/// One constraint row `a . u + b >= 0` (also used as its cotangent `(a_bar, b_bar)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstraintRow<const M: usize> {
    /// `a = L_g L_f^(r-1) h(x)`.
    pub a: [f64; M],
    /// `b = L_f^r h(x) + K_alpha(p) . eta(x)` (or the sampled-data offset where smaller).
    pub b: f64,
}

/// The smallest margin the rows use with the sampled-data row, in units of the barrier's
/// [`Barrier::rounding_scale`]: the filter enforces the ECBF condition on `h - margin_eff`
/// with `margin_eff = max(margin, MARGIN_FLOOR * rounding_scale)` ([`RowOptions::margin_for`]).
///
/// Why: the sampled-data row keeps `h >= KAPPA h(y_0) > 0` between samples for the `h` it
/// computes, and with `margin = 0` the robot may settle ever closer to the boundary (or,
/// with poles far above `1 / dt`, lose 99 % of `h` in each of several steps) until `h` is
/// as small as its own rounding (about `1e-16` times the scale) and the computed sign is no
/// longer the true one. With the floor, the ECBF row settles `h` at least `1e-10` times the
/// scale away, and the sampled-data row is built on `h - MARGIN_FLOOR * scale / 2` (where
/// `h` exceeds that), so that `h` stays above half the floor between samples: some `1e5`
/// times its rounding. It is far below any margin a user would choose (`2e-10` for a
/// circle).
pub const MARGIN_FLOOR: f64 = 1e-10;

/// How rows are built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowOptions {
    /// The filter enforces the ECBF condition on `h - margin` (`margin >= 0`), or on
    /// `h - MARGIN_FLOOR * rounding_scale` where that is larger ([`MARGIN_FLOOR`]).
    pub margin: f64,
    /// Merge the sampled-data row where it applies (integrator chains, barriers convex in
    /// the position); default `true`.
    pub sampled_data: bool,
}

impl Default for RowOptions {
    fn default() -> Self {
        Self {
            margin: 0.0,
            sampled_data: true,
        }
    }
}

impl RowOptions {
    /// The margin the rows of `bar` on `sys` use: `max(margin, MARGIN_FLOOR *
    /// bar.rounding_scale())` where the sampled-data row is on and applies (it is what the
    /// floor protects, [`MARGIN_FLOOR`]), `margin` otherwise.
    ///
    /// # Example
    /// ```
    /// use dynamics::DoubleIntegrator2D;
    /// use ecbf::{Circle, Ellipse, MARGIN_FLOOR, RowOptions};
    /// let zero = RowOptions { margin: 0.0, ..RowOptions::default() };
    /// let circle = Circle::new(&[0.0, 0.0, 1.0])?;
    /// let di = DoubleIntegrator2D::new(0.02)?;
    /// assert_eq!(zero.margin_for(&di, &circle), 2.0 * MARGIN_FLOOR);
    /// // A needle with semi-axes 1 and 1e-6 (aspect ratio of the weights 1e12).
    /// let needle = Ellipse::new([0.0, 0.0, 1.0, 1e12, 0.3])?;
    /// assert_eq!(zero.margin_for(&di, &needle), (1.0 + 1e6) * MARGIN_FLOOR);
    /// let set = RowOptions { margin: 1e-3, ..RowOptions::default() };
    /// assert_eq!(set.margin_for(&di, &circle), 1e-3);
    /// // Without the sampled-data row (or off integrator chains) there is no floor.
    /// let off = RowOptions { margin: 0.0, sampled_data: false };
    /// assert_eq!(off.margin_for(&di, &circle), 0.0);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn margin_for<Sys, B, const N: usize, const M: usize>(&self, sys: &Sys, bar: &B) -> f64
    where
        Sys: System<N, M> + ?Sized,
        B: Barrier<N> + ?Sized,
    {
        if self.sampled_data && applies(sys, bar) {
            self.margin.max(MARGIN_FLOOR * bar.rounding_scale())
        } else {
            self.margin
        }
    }

    /// Checks the margin.
    ///
    /// # Errors
    /// [`Error::InvalidMargin`] for a negative or non-finite margin.
    pub fn validate(&self) -> Result<()> {
        if self.margin.is_finite() && self.margin >= 0.0 {
            Ok(())
        } else {
            Err(Error::InvalidMargin {
                margin: self.margin,
            })
        }
    }
}

/// What the backward of one row needs: the Lie derivatives and the sampled-data branch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowTape<const M: usize> {
    /// The Lie derivatives of `h - margin` at the state (the margin of
    /// [`RowOptions::margin_for`]).
    pub lie: Lie<M>,
    /// The sampled-data row where it was computed.
    pub sampled: Option<SampledRow>,
    /// Whether `b` is the sampled-data offset (it was strictly smaller).
    pub sampled_active: bool,
}

/// The row at `x` with the gains `k = K_alpha(p)` (length `r`): the hot-path form, with the
/// tape of its backward. Allocation-free.
///
/// # Errors
/// Those of [`lie()`](crate::lie()).
#[inline]
pub fn row_with_gains<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    k: &[f64],
    opts: &RowOptions,
) -> Result<(ConstraintRow<M>, RowTape<M>)>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let prep = Prepared::new(sys, bar, k.len())?;
    let mut row = ConstraintRow {
        a: [0.0; M],
        b: 0.0,
    };
    let mut tape = RowTape {
        lie: Lie::zeros(k.len())?,
        sampled: None,
        sampled_active: false,
    };
    row_prepared_into(
        sys,
        bar,
        &prep,
        x,
        k,
        opts,
        (&mut row.a, &mut row.b, &mut tape),
    )?;
    Ok((row, tape))
}

/// What a caller holding a barrier fixed (the safety filter) checks once instead of per
/// step: the chain closed form ([`crate::lie::closed_form`]), whether the sampled-data
/// row applies ([`applies`]), and the barrier's [`Barrier::rounding_scale`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Prepared {
    pub(crate) closed: Option<Quadric>,
    pub(crate) sampled: bool,
    /// `MARGIN_FLOOR * rounding_scale` where the sampled-data row applies, else 0.
    pub(crate) floor: f64,
}

impl Prepared {
    /// The checks of `bar` on `sys` at order `r`.
    ///
    /// # Errors
    /// Those of [`crate::lie::closed_form`].
    pub(crate) fn new<Sys, B, const N: usize, const M: usize>(
        sys: &Sys,
        bar: &B,
        r: usize,
    ) -> Result<Self>
    where
        Sys: System<N, M> + ?Sized,
        B: Barrier<N> + ?Sized,
    {
        let sampled = applies(sys, bar);
        Ok(Self {
            closed: crate::lie::closed_form(sys, bar, r)?,
            sampled,
            floor: if sampled {
                MARGIN_FLOOR * bar.rounding_scale()
            } else {
                0.0
            },
        })
    }
}

/// [`row_with_gains`] for a barrier `prep`ared once: the same row (into `a`, `b`) and tape.
#[inline]
pub(crate) fn row_prepared_into<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    prep: &Prepared,
    x: &[f64; N],
    k: &[f64],
    opts: &RowOptions,
    (a, b, tape): (&mut [f64], &mut f64, &mut RowTape<M>),
) -> Result<()>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    // The floor only with the sampled-data row on (`prep.floor` is 0 where it does not
    // apply).
    let margin = if opts.sampled_data && prep.floor > opts.margin {
        prep.floor
    } else {
        opts.margin
    };
    // The closed form also gives `h(x)` (the quadric's, in its factored form), which the
    // sampled-data row needs: no second evaluation of `h` per step.
    let h_closed = match &prep.closed {
        Some(q) => {
            let (lie, h) = closed_lie(q, x, margin)?;
            tape.lie = lie;
            Some(h)
        }
        None => {
            tape.lie = prepared_lie(sys, bar, x, k.len(), margin)?;
            None
        }
    };
    let mut kb = -0.0;
    if prep.closed.is_some() && k.len() == N / M {
        // The chain closed form's order `N / M`: the same sum in the same order, in a loop
        // of constant length.
        for i in 0..N / M {
            kb += k[i] * tape.lie.eta[i];
        }
    } else {
        for i in 0..k.len() {
            kb += k[i] * tape.lie.eta[i];
        }
    }
    let lie = &tape.lie;
    a.copy_from_slice(&lie.lg);
    *b = lie.lf_r + kb;
    tape.sampled = None;
    tape.sampled_active = false;
    if opts.sampled_data && prep.sampled {
        // The true h, not (h - margin) + margin, which loses h next to the boundary, less
        // half the margin floor: the row then keeps h above that reserve between samples
        // (not only above KAPPA times the last sample's h, which a run of steps that each
        // lose 99 % takes down to the rounding of h), while h is above it.
        let h0 = match h_closed {
            Some(h) => h,
            None => bar.h(x),
        };
        let reserve = 0.5 * prep.floor;
        let h_row = if h0 > reserve { h0 - reserve } else { h0 };
        if let Some(s) = sampled_row(sys, x, h_row, &lie.lg) {
            tape.sampled = Some(s);
            if s.b < *b {
                *b = s.b;
                tape.sampled_active = true;
            }
        }
    }
    Ok(())
}

/// The ECBF row `(a, b)` of `bar` at the state `x` with the poles `p` (length `r`).
///
/// # Errors
/// [`Error::InvalidOrder`], [`Error::InvalidMargin`], and those of [`lie()`](crate::lie())
/// ([`Error::NonFinite`] in `x` or `p` among them).
///
/// # Example
/// ```
/// use dynamics::DoubleIntegrator2D;
/// use ecbf::{Ellipse, RowOptions, constraint_row};
/// let di = DoubleIntegrator2D::new(0.02)?;
/// let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0])?;
/// let opts = RowOptions { sampled_data: false, ..RowOptions::default() };
/// let row = constraint_row(&di, &obs, &[1.0, 0.0, -1.0, 0.0], &[1.0, 2.0], &opts)?;
/// // a = 2 Q (y - c) = (8, 0); b = L_f^2 h + k_0 h + k_1 h' = 8 + 2*3 + 3*(-8).
/// assert_eq!(row.a, [8.0, 0.0]);
/// assert_eq!(row.b, 8.0 + 6.0 - 24.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn constraint_row<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    p: &[f64],
    opts: &RowOptions,
) -> Result<ConstraintRow<M>>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    check_order(p.len())?;
    opts.validate()?;
    let k = k_alpha(p)?;
    Ok(row_with_gains(sys, bar, x, &k[..p.len()], opts)?.0)
}

/// State part of the row's backward: `(d<row_bar, row>/dx, d<row_bar, row>/dK_alpha)`
/// from the tape of [`row_with_gains`] (`k` the gains it was built with). Allocation-free.
///
/// # Errors
/// Those of [`lie_vjp_x`](crate::lie_vjp_x).
#[inline]
pub fn row_vjp_x<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    k: &[f64],
    tape: &RowTape<M>,
    row_bar: &ConstraintRow<M>,
) -> Result<([f64; N], [f64; MAX_ORDER])>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    row_vjp_x_prepared(
        sys,
        bar,
        &Prepared::new(sys, bar, k.len())?,
        x,
        k,
        tape,
        row_bar,
    )
}

/// [`row_vjp_x`] for a barrier `prep`ared once: the same numbers.
#[inline]
pub(crate) fn row_vjp_x_prepared<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    prep: &Prepared,
    x: &[f64; N],
    k: &[f64],
    tape: &RowTape<M>,
    row_bar: &ConstraintRow<M>,
) -> Result<([f64; N], [f64; MAX_ORDER])>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let r = k.len();
    let mut lie_bar = Lie::zeros(r)?;
    lie_bar.lg = row_bar.a;
    let mut k_bar = [0.0; MAX_ORDER];
    if !tape.sampled_active {
        for (eb, ki) in lie_bar.eta.iter_mut().zip(&k[..r]) {
            *eb = row_bar.b * ki;
        }
        lie_bar.lf_r = row_bar.b;
        for (kb, eta) in k_bar.iter_mut().zip(&tape.lie.eta[..r]) {
            *kb = row_bar.b * eta;
        }
    }
    let mut x_bar = match &prep.closed {
        Some(q) => closed_lie_vjp_x(sys, bar, q, x, &lie_bar)?,
        None => prepared_lie_vjp_x(sys, bar, x, &lie_bar)?,
    };
    if let (true, Some(s)) = (tape.sampled_active, &tape.sampled) {
        let xs = sampled_row_vjp_x(sys, bar, x, s, row_bar.b)?;
        for (a, b) in x_bar.iter_mut().zip(xs) {
            *a += b;
        }
    }
    Ok((x_bar, k_bar))
}

/// Parameter part of the row's backward: **adds** `d<row_bar, row>/dtheta` to `theta_bar`
/// (length of [`Barrier::params`]).
///
/// # Errors
/// Those of [`lie_vjp_theta`].
pub fn row_vjp_theta<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    k: &[f64],
    tape: &RowTape<M>,
    row_bar: &ConstraintRow<M>,
    theta_bar: &mut [f64],
) -> Result<()>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let r = k.len();
    let mut lie_bar = Lie::zeros(r)?;
    lie_bar.lg = row_bar.a;
    if !tape.sampled_active {
        for (eb, ki) in lie_bar.eta.iter_mut().zip(&k[..r]) {
            *eb = row_bar.b * ki;
        }
        lie_bar.lf_r = row_bar.b;
    }
    lie_vjp_theta(sys, bar, x, &lie_bar, theta_bar)?;
    if let (true, Some(s), Some(r)) = (tape.sampled_active, &tape.sampled, sys.chain_order()) {
        sampled_vjp_theta(bar, x, s, r, M, row_bar.b, theta_bar);
    }
    Ok(())
}

/// `b_bar d b_s / d theta` with `b_s = psi(s*; h, g_j)`:
/// `d/dtheta_i (db/dh h + grad h . w)`, `w = sum_j db/dg_j y^(j)`, one nested-dual pass per
/// parameter.
fn sampled_vjp_theta<B, const N: usize>(
    bar: &B,
    x: &[f64; N],
    s: &SampledRow,
    r: usize,
    m: usize,
    b_bar: f64,
    theta_bar: &mut [f64],
) where
    B: Barrier<N> + ?Sized,
{
    let (db_dh, db_dg) = s.partials(r);
    let mut w = [0.0; N];
    for j in 1..r {
        for a in 0..m {
            w[a] += db_dg[j] * x[j * m + a];
        }
    }
    let params = bar.params();
    let xd: [Dual<Dual<f64, 1>, 1>; N] =
        std::array::from_fn(|i| Dual::new(Dual::constant(x[i]), [Dual::constant(w[i])]));
    for (i, tb) in theta_bar.iter_mut().enumerate().take(params.len()) {
        let th: [Dual<Dual<f64, 1>, 1>; MAX_PARAMS] = std::array::from_fn(|j| {
            let v = params.get(j).copied().unwrap_or(0.0);
            Dual::constant(if j == i {
                Dual::variable(v, 0)
            } else {
                Dual::constant(v)
            })
        });
        let hd = bar.h_param(&xd, &th[..params.len()]);
        *tb += b_bar * (db_dh * hd.re.eps[0] + hd.eps[0].eps[0]);
    }
}

/// Vector-Jacobian product of [`constraint_row`]: given the cotangent `row_bar`, **adds**
/// the gradients to `x_bar` (`N`), `p_bar` (`r`) and, if given, `theta_bar` (the
/// barrier's parameters).
///
/// # Errors
/// Those of [`constraint_row`], [`Error::LengthMismatch`] (`p_bar`, `theta_bar`).
#[allow(clippy::too_many_arguments)]
pub fn constraint_row_vjp<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    p: &[f64],
    opts: &RowOptions,
    row_bar: &ConstraintRow<M>,
    x_bar: &mut [f64; N],
    p_bar: &mut [f64],
    theta_bar: Option<&mut [f64]>,
) -> Result<()>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    check_order(p.len())?;
    opts.validate()?;
    check_len("p_bar", p_bar, p.len())?;
    if let Some(tb) = &theta_bar {
        check_len("theta_bar", tb, bar.params().len())?;
    }
    crate::error::check_finite("row_bar.a", &row_bar.a)?;
    crate::error::check_finite("row_bar.b", &[row_bar.b])?;
    let r = p.len();
    let k = k_alpha(p)?;
    let (_, tape) = row_with_gains(sys, bar, x, &k[..r], opts)?;
    let (xb, kb) = row_vjp_x(sys, bar, x, &k[..r], &tape, row_bar)?;
    for (a, b) in x_bar.iter_mut().zip(xb) {
        *a += b;
    }
    k_alpha_vjp(p, &kb[..r], p_bar)?;
    if let Some(tb) = theta_bar {
        row_vjp_theta(sys, bar, x, &k[..r], &tape, row_bar, tb)?;
    }
    Ok(())
}
