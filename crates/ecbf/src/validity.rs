//! The `v_i` family and the sequential validity bounds on the poles (the
//! paper's Theorem from Nguyen & Sreenath 2016 and its bound on `p_i`).
//!
//! `v_0 = h`, `v_i = v_{i-1}' + p_i v_{i-1}` (so `v_i = sum_{k=0..i} c^{(i)}_k h^(k)` with
//! `c^{(i)}` the coefficients of `prod_{j=1..i} (s + p_j)`, but evaluated in the nested
//! recursive form, which loses far less to cancellation for large poles); `v_r >= 0` is the
//! ECBF constraint. If `p_i > 0` and `v_i(x_0) >= 0` for `i < r`, enforcing `v_r >= 0` keeps
//! `h >= 0`. The bounds, computed **sequentially** (each needs the final `p_1..p_{i-1}`):
//!
//! `b_i(x_0) = max(-v_{i-1}'(x_0) / v_{i-1}(x_0), 0) + eps` for `i = 1..r-1`, `b_r = eps`.
//!
//! The margin `eps` (rather than the paper's `max(., eps)`) keeps
//! `v_i(x_0) >= eps v_{i-1}(x_0) > 0` when `p_i = b_i`, so the next bound never divides by
//! zero.
//!
//! **Kink convention** of `max(., 0)`: the gradient is that of the branch taken, with the
//! zero branch at a tie: `ratio = -v_{i-1}'/v_{i-1} > 0` gives the gradient of `ratio`,
//! `ratio <= 0` gives zero (one-sided from below).

use crate::error::{check_finite, check_len, check_min_len, check_order};
use crate::{Error, MAX_ORDER, Result};

fn check_eps(eps: f64) -> Result<()> {
    if eps.is_finite() && eps > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidEps { eps })
    }
}

/// `L[j][m] = v_j^(m)`, the time derivatives of the `v_j` at one state.
type Levels = [[f64; MAX_ORDER + 1]; MAX_ORDER + 1];

/// The levels `j <= levels` (`m < len - j`) of the recursion
/// `v_j^(m) = v_{j-1}^(m+1) + p_j v_{j-1}^(m)` from `L[0] = h_derivs[..len]`. Evaluated in
/// this nested form rather than through the expanded coefficients of `prod (s + p_j)`,
/// which cancel much worse when the poles are large.
fn v_levels(h_derivs: &[f64], p: &[f64], levels: usize) -> Levels {
    let len = h_derivs.len();
    let mut l = [[0.0; MAX_ORDER + 1]; MAX_ORDER + 1];
    l[0][..len].copy_from_slice(h_derivs);
    for j in 0..levels {
        for m in 0..(len - j - 1) {
            l[j + 1][m] = l[j][m + 1] + p[j] * l[j][m];
        }
    }
    l
}

/// `v_i` from `h_derivs = [h, h', ..., ]` (at least `i + 1` long, at most `MAX_ORDER + 1`;
/// pass `eta` with `h^(r)` appended for `v_r`) and the poles `p[..i]`. Allocation-free.
///
/// # Errors
/// [`Error::InvalidOrder`] for `i > MAX_ORDER`, [`Error::TooShort`] for `h_derivs` or `p`,
/// [`Error::NonFinite`].
///
/// # Example
/// ```
/// // v_1 = h' + p_1 h
/// let v1 = ecbf::v(1, &[2.0, -1.0], &[3.0])?;
/// assert_eq!(v1, -1.0 + 3.0 * 2.0);
/// # Ok::<(), ecbf::Error>(())
/// ```
pub fn v(i: usize, h_derivs: &[f64], p: &[f64]) -> Result<f64> {
    if i > MAX_ORDER {
        return Err(Error::InvalidOrder {
            r: i,
            max: MAX_ORDER,
        });
    }
    check_min_len("h_derivs", h_derivs, i + 1)?;
    check_min_len("p", p, i)?;
    check_finite("h_derivs", &h_derivs[..=i])?;
    check_finite("p", &p[..i])?;
    Ok(v_levels(&h_derivs[..=i], p, i)[i][0])
}

/// `v_i'` (`h_derivs` at least `i + 2` long).
///
/// # Errors
/// Those of [`v`].
pub fn v_dot(i: usize, h_derivs: &[f64], p: &[f64]) -> Result<f64> {
    check_min_len("h_derivs", h_derivs, i + 2)?;
    v(i, &h_derivs[1..], p)
}

/// Validation shared by the bound and its VJP; returns the recursion levels up to
/// `v_{i-1}` (`L[i-1][0] = v_{i-1}(x_0)`, `L[i-1][1] = v_{i-1}'(x_0)` for `i < r`).
fn bound_levels(i: usize, eta0: &[f64], p: &[f64], eps: f64) -> Result<Levels> {
    let r = eta0.len();
    check_order(r)?;
    if !(1..=r).contains(&i) {
        return Err(Error::InvalidBoundIndex { i, r });
    }
    check_min_len("p", p, i - 1)?;
    check_eps(eps)?;
    check_finite("eta0", eta0)?;
    check_finite("p", &p[..i - 1])?;
    if eta0[0] <= 0.0 {
        return Err(Error::StartInsideObstacle { h: eta0[0] });
    }
    let l = v_levels(eta0, p, i - 1);
    let v_prev = l[i - 1][0];
    if v_prev <= 0.0 {
        return Err(Error::NonPositiveV {
            index: i - 1,
            value: v_prev,
        });
    }
    Ok(l)
}

/// The validity bound `b_i(x_0)` on the pole `p_i` (`i` is 1-based, `1..=r`), from
/// `eta0 = [h, h', ..., h^(r-1)]` at `x_0` (`r = eta0.len()`) and the earlier poles
/// `p[..i-1]` (only those are read). Allocation-free.
///
/// `v_{i-1}(x_0) > 0` is checked for every `i` (for `i = 1` it is `h(x_0) > 0`): with poles
/// at or above their bounds it holds by construction.
///
/// # Errors
/// [`Error::StartInsideObstacle`] for `h(x_0) <= 0`, [`Error::NonPositiveV`] when
/// `v_{i-1}(x_0) <= 0` (the given earlier poles are below their bounds),
/// [`Error::InvalidBoundIndex`], [`Error::InvalidOrder`], [`Error::TooShort`] (`p`),
/// [`Error::InvalidEps`], [`Error::NonFinite`].
///
/// # Example
/// ```
/// // Double integrator approaching: h = 1, h' = -2, so b_1 = 2 + eps, b_2 = eps.
/// let eta0 = [1.0, -2.0];
/// let b1 = ecbf::validity_bound(1, &eta0, &[], 0.1)?;
/// assert!((b1 - 2.1).abs() < 1e-15);
/// assert_eq!(ecbf::validity_bound(2, &eta0, &[b1], 0.1)?, 0.1);
/// # Ok::<(), ecbf::Error>(())
/// ```
pub fn validity_bound(i: usize, eta0: &[f64], p: &[f64], eps: f64) -> Result<f64> {
    let l = bound_levels(i, eta0, p, eps)?;
    if i == eta0.len() {
        return Ok(eps);
    }
    Ok((-l[i - 1][1] / l[i - 1][0]).max(0.0) + eps)
}

/// Vector-Jacobian product of [`validity_bound`]: **adds** `b_bar db_i/deta0` to
/// `eta0_bar` (length `r`) and `b_bar db_i/dp_j` to `p_bar[j]` for `j < i - 1` (`p_bar` at
/// least `i - 1` long). Kink convention in the module docs. Allocation-free.
///
/// # Errors
/// Those of [`validity_bound`], [`Error::LengthMismatch`] (`eta0_bar`), [`Error::TooShort`]
/// (`p_bar`), [`Error::NonFinite`] (`b_bar`).
pub fn validity_bound_vjp(
    i: usize,
    eta0: &[f64],
    p: &[f64],
    eps: f64,
    b_bar: f64,
    eta0_bar: &mut [f64],
    p_bar: &mut [f64],
) -> Result<()> {
    let l = bound_levels(i, eta0, p, eps)?;
    let r = eta0.len();
    check_len("eta0_bar", eta0_bar, r)?;
    check_min_len("p_bar", p_bar, i - 1)?;
    check_finite("b_bar", &[b_bar])?;
    if i == r {
        return Ok(());
    }
    let (v_prev, v_prev_dot) = (l[i - 1][0], l[i - 1][1]);
    if -v_prev_dot / v_prev <= 0.0 {
        return Ok(());
    }
    // ratio = -vd / v, then back through the recursion levels.
    let mut bar = [0.0; MAX_ORDER + 1];
    bar[0] = b_bar * v_prev_dot / (v_prev * v_prev);
    bar[1] = -b_bar / v_prev;
    for j in (0..i - 1).rev() {
        // Level j has r - j entries, level j + 1 has r - j - 1.
        let mut prev = [0.0; MAX_ORDER + 1];
        for m in 0..(r - j - 1) {
            prev[m + 1] += bar[m];
            prev[m] += p[j] * bar[m];
            p_bar[j] += bar[m] * l[j][m];
        }
        bar = prev;
    }
    for (eb, b) in eta0_bar.iter_mut().zip(&bar[..r]) {
        *eb += b;
    }
    Ok(())
}

/// Picks the poles sequentially: for `i = 1..=r`, `b_i = validity_bound(i, eta0, p, eps)`
/// and `p_i = choose(i, b_i)` (for example `max(o_i, b_i)` for the alpha-net head, or
/// `b_i + width U` for the random baseline). Returns `(p, b)`, entries `r..` zero. The
/// caller is responsible for `p_i >= b_i`; a pole so low that `v_i(x_0) <= 0` makes the next
/// bound fail with [`Error::NonPositiveV`].
///
/// # Errors
/// Those of [`validity_bound`], [`Error::NonFinite`] if `choose` returns a non-finite pole.
///
/// # Example
/// ```
/// let eta0 = [1.0, -2.0];
/// let (p, b) = ecbf::sequential_poles(&eta0, 0.1, |_, b| b + 1.0)?;
/// assert!((p[0] - 3.1).abs() < 1e-15 && (b[1] - 0.1).abs() < 1e-15);
/// # Ok::<(), ecbf::Error>(())
/// ```
pub fn sequential_poles<F: FnMut(usize, f64) -> f64>(
    eta0: &[f64],
    eps: f64,
    mut choose: F,
) -> Result<([f64; MAX_ORDER], [f64; MAX_ORDER])> {
    let r = eta0.len();
    check_order(r)?;
    let mut p = [0.0; MAX_ORDER];
    let mut b = [0.0; MAX_ORDER];
    for i in 1..=r {
        b[i - 1] = validity_bound(i, eta0, &p[..i - 1], eps)?;
        p[i - 1] = choose(i, b[i - 1]);
        check_finite("p", &p[..i])?;
    }
    Ok((p, b))
}
