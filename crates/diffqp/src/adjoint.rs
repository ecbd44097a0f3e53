//! The KKT adjoint on the active set (OptNet, Amos & Kolter 2017, reduced to the active
//! rows).
//!
//! With `C` the active rows (equalities first, then active inequalities) and `P = L L^T`,
//! solve
//!
//! ```text
//! [ P  C^T ] [ d_z   ]   [ -z_bar ]
//! [ C  0   ] [ d_lam ] = [   0    ]
//! ```
//!
//! through the QR factorisation of `V = L^{-1} C^T = Q R` (modified Gram-Schmidt, two
//! passes): `y = -(I - Q Q^T) L^{-1} z_bar`, `d_z = L^{-T} y`, `R d_lam = -Q^T L^{-1} z_bar`.
//!
//! Rank deficiency (more active rows than variables, parallel rows, or rows that are
//! dependent on earlier ones): rows are processed in the order given; a row whose
//! `L^{-1}`-image has, after projecting out the kept rows, a residual of at most
//! `dependence_tol` times its norm is *dropped*: its `d_lam` is zero and its multiplier is
//! transferred exactly onto the kept rows it is a combination of
//! (`c_i = sum_t x_t c_t` gives `mult_t += x_t mult_i`), so that `C^T mult` and hence the
//! stationarity condition are unchanged. The adjoint is then that of the QP in which the
//! dropped rows are absent, which is always finite.

use crate::linalg::{dot, norm, solve_lower, solve_lower_t};

/// Inputs and buffers of [`kkt_adjoint`] (`k` rows, `n` variables).
pub(crate) struct Adjoint<'w> {
    /// Cholesky factor of `P`, row-major `n x n`.
    pub l: &'w [f64],
    /// Active rows, row-major `k x n`, in processing order.
    pub rows: &'w [f64],
    /// Their multipliers (sign of the Lagrangian `+ mult^T (C z - rhs)`).
    pub mult: &'w [f64],
    /// `dl/dz`.
    pub z_bar: &'w [f64],
    /// Out: `d_z` (`n`).
    pub d_z: &'w mut [f64],
    /// Out: `d_lam` (`k`, zero for dropped rows).
    pub d_lam: &'w mut [f64],
    /// Out: multipliers after the transfer from dropped rows (`k`, zero for dropped rows).
    pub mult_eff: &'w mut [f64],
    /// Out: whether each row was kept (`k`).
    pub kept: &'w mut [bool],
    /// Scratch: orthonormal columns of `Q`, stored as rows (`k x n`).
    pub qmat: &'w mut [f64],
    /// Scratch: `R`, row-major `k x k` (indexed by kept position).
    pub rmat: &'w mut [f64],
    /// Scratch: `k` coefficients.
    pub coef: &'w mut [f64],
    /// Scratch: `k` kept-position -> row index.
    pub pos: &'w mut [usize],
    /// Scratch: `n`.
    pub v: &'w mut [f64],
}

/// Solve the adjoint system; returns the number of dropped rows.
pub(crate) fn kkt_adjoint(n: usize, k: usize, dependence_tol: f64, w: &mut Adjoint<'_>) -> usize {
    let mut nk = 0;
    for j in 0..k {
        w.v[..n].copy_from_slice(&w.rows[j * n..(j + 1) * n]);
        solve_lower(n, w.l, &mut w.v[..n]);
        let norm0 = norm(&w.v[..n]);
        w.coef[..nk].fill(0.0);
        for _pass in 0..2 {
            for t in 0..nk {
                let qt = &w.qmat[t * n..(t + 1) * n];
                let c = dot(qt, &w.v[..n]);
                w.coef[t] += c;
                for (vi, qi) in w.v[..n].iter_mut().zip(qt) {
                    *vi -= c * qi;
                }
            }
        }
        let rho = norm(&w.v[..n]);
        w.mult_eff[j] = 0.0;
        w.d_lam[j] = 0.0;
        if norm0 > 0.0 && rho > dependence_tol * norm0 {
            for (qi, vi) in w.qmat[nk * n..(nk + 1) * n].iter_mut().zip(&w.v[..n]) {
                *qi = vi / rho;
            }
            for t in 0..nk {
                w.rmat[t * k + nk] = w.coef[t];
            }
            w.rmat[nk * k + nk] = rho;
            w.pos[nk] = j;
            w.kept[j] = true;
            w.mult_eff[j] += w.mult[j];
            nk += 1;
        } else {
            // rows_j = sum_t x_t rows_{pos[t]} with R x = coef.
            w.kept[j] = false;
            for t in (0..nk).rev() {
                let mut s = w.coef[t];
                for u in t + 1..nk {
                    s -= w.rmat[t * k + u] * w.coef[u];
                }
                w.coef[t] = s / w.rmat[t * k + t];
            }
            for t in 0..nk {
                w.mult_eff[w.pos[t]] += w.coef[t] * w.mult[j];
            }
        }
    }
    // w = L^{-1} z_bar; coef = Q^T w; y = -(w - Q Q^T w).
    w.v[..n].copy_from_slice(&w.z_bar[..n]);
    solve_lower(n, w.l, &mut w.v[..n]);
    for t in 0..nk {
        w.coef[t] = dot(&w.qmat[t * n..(t + 1) * n], &w.v[..n]);
    }
    w.d_z[..n].copy_from_slice(&w.v[..n]);
    for _pass in 0..2 {
        for t in 0..nk {
            let qt = &w.qmat[t * n..(t + 1) * n];
            let c = dot(qt, &w.d_z[..n]);
            for (yi, qi) in w.d_z[..n].iter_mut().zip(qt) {
                *yi -= c * qi;
            }
        }
    }
    for yi in &mut w.d_z[..n] {
        *yi = -*yi;
    }
    solve_lower_t(n, w.l, &mut w.d_z[..n]);
    for t in (0..nk).rev() {
        let mut s = -w.coef[t];
        for u in t + 1..nk {
            s -= w.rmat[t * k + u] * w.d_lam[w.pos[u]];
        }
        w.d_lam[w.pos[t]] = s / w.rmat[t * k + t];
    }
    k - nk
}
