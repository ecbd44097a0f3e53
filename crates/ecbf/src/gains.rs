//! `K_alpha` from the poles (the paper's remark on pole placement).
//!
//! `prod_{i=1..r} (s + p_i) = s^r + k_{r-1} s^{r-1} + ... + k_0`, `K_alpha = [k_0, ..., k_{r-1}]`:
//! `k_{r-j}` is the elementary symmetric polynomial `e_j(p)`. Then `F - G K_alpha` (the
//! companion matrix of the chain `eta' = F eta + G (L_f^r h + L_g L_f^{r-1} h u)`) has the
//! eigenvalues `-p_i`.
//!
//! Derivative: writing `prod_j (s + p_j) = (s + p_i) q_i(s)` with
//! `q_i = prod_{j != i} (s + p_j)`, `dk_m / dp_i` is the coefficient of `s^m` in `q_i`.

use crate::error::{check_finite, check_len, check_order};
use crate::{MAX_ORDER, Result};

/// Ascending coefficients of `prod_{j} (s + p_j)` (`p.len() <= MAX_ORDER`), the leading one
/// (`c[p.len()] = 1`) included; the rest of the array is zero.
pub(crate) fn poly_from_roots(p: &[f64]) -> [f64; MAX_ORDER + 1] {
    let mut c = [0.0; MAX_ORDER + 1];
    c[0] = 1.0;
    for (deg, &pj) in p.iter().enumerate() {
        // Multiply the degree-`deg` polynomial by (s + pj).
        for k in (0..=deg + 1).rev() {
            let shifted = if k > 0 { c[k - 1] } else { 0.0 };
            c[k] = shifted + pj * c[k];
        }
    }
    c
}

/// `p_bar[i] += sum_{m < len} c_bar[m] dc_m/dp_i` for the (non-leading) coefficients
/// `c_0..c_{len-1}` of `prod_j (s + p_j)`, `len = p.len()`.
pub(crate) fn poly_from_roots_vjp(p: &[f64], c_bar: &[f64], p_bar: &mut [f64]) {
    let m = p.len();
    let mut others = [0.0; MAX_ORDER];
    for (i, pb) in p_bar.iter_mut().enumerate().take(m) {
        let mut n_others = 0;
        for (j, &pj) in p.iter().enumerate() {
            if j != i {
                others[n_others] = pj;
                n_others += 1;
            }
        }
        let q = poly_from_roots(&others[..n_others]);
        *pb += c_bar.iter().zip(&q[..m]).map(|(a, b)| a * b).sum::<f64>();
    }
}

/// `K_alpha = [k_0, ..., k_{r-1}]` from the poles `p` (`r = p.len()`); entries `r..` of the
/// returned array are zero. Allocation-free.
///
/// # Errors
/// [`crate::Error::InvalidOrder`] unless `1 <= p.len() <= MAX_ORDER`,
/// [`crate::Error::NonFinite`] in `p`.
///
/// # Example
/// ```
/// // (s + 1)(s + 2) = s^2 + 3 s + 2
/// let k = ecbf::k_alpha(&[1.0, 2.0])?;
/// assert_eq!(&k[..2], &[2.0, 3.0]);
/// # Ok::<(), ecbf::Error>(())
/// ```
pub fn k_alpha(p: &[f64]) -> Result<[f64; MAX_ORDER]> {
    check_order(p.len())?;
    check_finite("p", p)?;
    let c = poly_from_roots(p);
    let mut k = [0.0; MAX_ORDER];
    k[..p.len()].copy_from_slice(&c[..p.len()]);
    Ok(k)
}

/// The Jacobian `dK_alpha / dp`, row-major `r x r`: `jac[m * r + i] = dk_m / dp_i`.
/// Allocation-free.
///
/// # Errors
/// Those of [`k_alpha`], and [`crate::Error::LengthMismatch`] unless `jac.len() == r * r`.
pub fn k_alpha_jacobian(p: &[f64], jac: &mut [f64]) -> Result<()> {
    let r = p.len();
    check_order(r)?;
    check_finite("p", p)?;
    check_len("jac", jac, r * r)?;
    let mut others = [0.0; MAX_ORDER];
    for i in 0..r {
        let mut n_others = 0;
        for (j, &pj) in p.iter().enumerate() {
            if j != i {
                others[n_others] = pj;
                n_others += 1;
            }
        }
        let q = poly_from_roots(&others[..n_others]);
        for m in 0..r {
            jac[m * r + i] = q[m];
        }
    }
    Ok(())
}

/// Vector-Jacobian product of [`k_alpha`]: **adds** `(dK_alpha/dp)^T k_bar` to `p_bar`.
/// Allocation-free.
///
/// # Errors
/// Those of [`k_alpha`], [`crate::Error::LengthMismatch`] for `k_bar` or `p_bar` not of
/// length `r`, [`crate::Error::NonFinite`] in `k_bar`.
pub fn k_alpha_vjp(p: &[f64], k_bar: &[f64], p_bar: &mut [f64]) -> Result<()> {
    let r = p.len();
    check_order(r)?;
    check_finite("p", p)?;
    check_len("k_bar", k_bar, r)?;
    check_len("p_bar", p_bar, r)?;
    check_finite("k_bar", k_bar)?;
    poly_from_roots_vjp(p, k_bar, p_bar);
    Ok(())
}
