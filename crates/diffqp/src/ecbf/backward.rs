//! The backward of [`EcbfQp`]: the KKT adjoint on the active rows and active input
//! limits, specialised to the diagonal Hessian (formulas in the parent module).

// Loops over coordinates `i < d` and rows `j < m` index several arrays at once, as the
// formulas do; iterator chains would hide them.
#![allow(clippy::needless_range_loop)]

use super::forward::{SAFE_HI, SAFE_LO, all_finite};
use super::stack::with_rows;
use super::types::{ActiveBounds, EcbfGrads, EcbfSolution};
use super::{D_MAX, EcbfQp, Mode};
use crate::adjoint::{Adjoint, kkt_adjoint};
use crate::error::{QpError, Result, check_len, check_slice};
use crate::linalg::{cholesky, dot, solve_lower, solve_lower_t};
use crate::scaling::row_normaliser;

/// Where the gradients go: `u_perf` (`d`), `a` (`m x d`), `b` (`m`), and, if wanted, the
/// limits (`u_min`, `u_max`, `d` each).
pub(super) struct Outputs<'g> {
    pub u_perf: &'g mut [f64],
    pub a: &'g mut [f64],
    pub b: &'g mut [f64],
    pub limits: Option<(&'g mut [f64], &'g mut [f64])>,
}

impl<'g> From<EcbfGrads<'g>> for Outputs<'g> {
    fn from(g: EcbfGrads<'g>) -> Self {
        Self {
            u_perf: g.u_perf,
            a: g.a,
            b: g.b,
            limits: Some((g.u_min, g.u_max)),
        }
    }
}

impl EcbfQp {
    /// The body of `backward` and `backward_full`: validation, then the one-row
    /// straight-line adjoint (at most one active row: every step of a one-obstacle rollout)
    /// or the general one. Always inlined into the two public
    /// wrappers: an extra call would pass the seven slices through the stack once more,
    /// and reloading them stalls on store-to-load forwarding.
    #[inline(always)]
    pub(super) fn backward_core(
        &self,
        sol: &EcbfSolution,
        a: &[f64],
        u_bar: &[f64],
        delta_bar: &[f64],
        out: Outputs<'_>,
    ) -> Result<()> {
        let (d, m) = (sol.d(), sol.m());
        check_len("solution d", d, self.d)?;
        check_slice("a", a, m * d)?;
        check_slice("u_bar", u_bar, d)?;
        match sol.mode() {
            Mode::Slack(_) => check_slice("delta_bar", delta_bar, m)?,
            Mode::Hard if delta_bar.is_empty() => {}
            Mode::Hard => check_slice("delta_bar", delta_bar, m)?,
        }
        check_len("u_perf_bar", out.u_perf.len(), d)?;
        check_len("a_bar", out.a.len(), m * d)?;
        check_len("b_bar", out.b.len(), m)?;
        if let Some((lo, hi)) = &out.limits {
            check_len("u_min_bar", lo.len(), d)?;
            check_len("u_max_bar", hi.len(), d)?;
        }
        if sol.active.len() <= 1 {
            let tol = self.settings.dependence_tol;
            if sol.active_bounds().is_empty() {
                one_row_adjoint::<false>(sol, a, u_bar, delta_bar, tol, out)
            } else {
                one_row_adjoint::<true>(sol, a, u_bar, delta_bar, tol, out)
            }
        } else {
            if sol.active_bounds().is_empty() {
                with_rows!(m, M => self.backward_rows::<M, false>(sol, a, u_bar, delta_bar, out))
            } else {
                with_rows!(m, M => self.backward_rows::<M, true>(sol, a, u_bar, delta_bar, out))
            }
        }
    }

    /// The general backward with scratch for at most `M` rows (zeroing `M_MAX`-entry
    /// arrays would cost more than a one-row backward); `LIMITS = false` (no active limit)
    /// compiles the limit bookkeeping away.
    fn backward_rows<const M: usize, const LIMITS: bool>(
        &self,
        sol: &EcbfSolution,
        a: &[f64],
        u_bar: &[f64],
        delta_bar: &[f64],
        out: Outputs<'_>,
    ) -> Result<()> {
        let (d, m) = (sol.d(), sol.m());
        let bounds = if LIMITS {
            sol.active_bounds()
        } else {
            ActiveBounds::EMPTY
        };
        // Coordinates fixed at an active limit drop out of the adjoint: their rows of the
        // KKT system give d_u_i = 0, and the ECBF rows act on the free coordinates only.
        let mut free = [0.0; D_MAX];
        let mut u_bar_f = [0.0; D_MAX];
        for i in 0..d {
            if !bounds.fixed(i) {
                free[i] = 1.0;
                u_bar_f[i] = u_bar[i];
            }
        }
        let mut rows_of = [0usize; M];
        let mut k = 0;
        for j in sol.active.iter() {
            rows_of[k] = j;
            k += 1;
        }
        let mut d_u = [0.0; D_MAX];
        let mut d_lam = [0.0; M];
        let mut mult = [0.0; M];
        // Adjoint multipliers of the active limits (`d_lam` of the rows `u_i <= u_max_i`
        // and `-u_i <= -u_min_i`), by coordinate.
        let mut d_bound = [0.0; D_MAX];
        match sol.mode() {
            Mode::Slack(zeta) => {
                let inv_2zeta = 0.5 / zeta;
                if k > 0 {
                    with_rows!(k, K => slack_adjoint::<K, LIMITS>(
                        d, k, &rows_of, a, &free, &u_bar_f, delta_bar, inv_2zeta, &mut d_lam
                    ))?;
                }
                for i in 0..d {
                    d_u[i] = -0.5 * u_bar_f[i];
                }
                for s in 0..k {
                    let aj = &a[rows_of[s] * d..(rows_of[s] + 1) * d];
                    mult[s] = sol.lambda()[rows_of[s]];
                    for i in 0..d {
                        d_u[i] += 0.5 * d_lam[s] * free[i] * aj[i];
                    }
                }
                // Row i of the u-block of the adjoint system with d_u_i = 0:
                // d_lam of the active limit = +-(sum_s a_si d_lam_s - u_bar_i).
                for i in 0..d {
                    if bounds.fixed(i) {
                        let mut s_i = -u_bar[i];
                        for s in 0..k {
                            s_i += a[rows_of[s] * d + i] * d_lam[s];
                        }
                        d_bound[i] = if bounds.upper(i) { s_i } else { -s_i };
                    }
                }
            }
            Mode::Hard => {
                let lambda = sol.lambda();
                // Processing order of the rank-safe adjoint: by decreasing force
                // lambda_j max_i |a_ji| (ties by index), as the dense path orders rows.
                let force = |j: usize| {
                    let aj = &a[j * d..(j + 1) * d];
                    lambda[j] * aj.iter().fold(0.0_f64, |s, v| s.max(v.abs()))
                };
                rows_of[..k]
                    .sort_unstable_by(|&x, &y| force(y).total_cmp(&force(x)).then(x.cmp(&y)));
                with_rows!(k, K => hard_adjoint::<{ K + D_MAX }>(
                    d,
                    k,
                    &rows_of,
                    a,
                    lambda,
                    bounds,
                    sol.has_limits.then_some((sol.bounds.mu_lower, sol.bounds.mu_upper)),
                    u_bar,
                    self.settings.dependence_tol,
                    &mut d_u,
                    &mut d_lam,
                    &mut mult,
                    &mut d_bound,
                ));
            }
        }
        for i in 0..d {
            out.u_perf[i] = -2.0 * d_u[i];
        }
        let mut slot = [usize::MAX; M];
        for (s, &j) in rows_of[..k].iter().enumerate() {
            slot[j] = s;
        }
        for j in 0..m {
            let (dl, mu) = match slot[j] {
                usize::MAX => (0.0, 0.0),
                s => (d_lam[s], mult[s]),
            };
            for i in 0..d {
                out.a[j * d + i] = -(dl * sol.u[i] + mu * d_u[i]);
            }
            out.b[j] = -dl;
        }
        if let Some((lo, hi)) = out.limits {
            // Upper row (h = u_max): dl/du_max = -d_lam; lower row (h = -u_min):
            // dl/du_min = d_lam.
            for i in 0..d {
                hi[i] = if bounds.upper(i) { -d_bound[i] } else { 0.0 };
                lo[i] = if bounds.lower(i) { d_bound[i] } else { 0.0 };
            }
            check_output(&[out.u_perf, out.a, out.b, lo, hi])
        } else {
            check_output(&[out.u_perf, out.a, out.b])
        }
    }
}

/// At most one active row `j` (both modes; hard mode is the limit `1 / (2 zeta) -> 0`),
/// any active limits `B`: with `a_F` the row on the free coordinates,
/// `d_lam = (a_F . u_bar / 2 + delta_bar_j / (2 zeta)) / (|a_F|^2 / 2 + 1 / (2 zeta))`,
/// `d_u_F = (a_F d_lam - u_bar_F) / 2`, `d_u_B = 0`, and the limits' adjoint multipliers
/// `+-(a_ji d_lam - u_bar_i)`. In hard mode the row is dropped (`d_lam = 0`, its multiplier
/// moved onto the limits) when `|a_F| <= dependence_tol |a|`, as the rank-safe adjoint does
/// with the limit rows processed first. `LIMITS = false` (no active limit) compiles the
/// limit bookkeeping away.
#[inline(always)]
fn one_row_adjoint<const LIMITS: bool>(
    sol: &EcbfSolution,
    a: &[f64],
    u_bar: &[f64],
    delta_bar: &[f64],
    dependence_tol: f64,
    mut out: Outputs<'_>,
) -> Result<()> {
    let (d, m) = (sol.d(), sol.m());
    let bounds = if LIMITS {
        sol.active_bounds()
    } else {
        ActiveBounds::EMPTY
    };
    let row = sol.active.iter().next();
    let mut a_row = [0.0; D_MAX];
    let (mut d_lam, mut lambda) = (0.0, 0.0);
    if let Some(j) = row {
        // A fixed-length loop: a variable-length copy of a few entries would be a libc
        // call.
        for (i, v) in a_row.iter_mut().enumerate() {
            *v = if i < d { a[j * d + i] } else { 0.0 };
        }
        let (mut af_u, mut af_af, mut aa) = (0.0, 0.0, 0.0);
        for i in 0..d {
            aa += a_row[i] * a_row[i];
            if !bounds.fixed(i) {
                af_u += a_row[i] * u_bar[i];
                af_af += a_row[i] * a_row[i];
            }
        }
        let (num, den, kept) = match sol.mode() {
            Mode::Slack(zeta) => {
                let inv_2zeta = 0.5 / zeta;
                (
                    0.5 * af_u + delta_bar[j] * inv_2zeta,
                    0.5 * af_af + inv_2zeta,
                    true,
                )
            }
            Mode::Hard if aa > SAFE_LO && aa < SAFE_HI => (
                0.5 * af_u,
                0.5 * af_af,
                af_af > dependence_tol * dependence_tol * aa,
            ),
            // `|a|^2` near or beyond the ends of f64 (rows below about 1e-154 or above
            // 1e154): the same ratio on the row normalised by a power of two `c`,
            // `d_lam = c (c a_F . u_bar) / |c a_F|^2`, exact in the scaling.
            Mode::Hard => {
                let c = row_normaliser(&a_row[..d], 0.0);
                let (mut cf_u, mut cf_cf, mut cc) = (0.0, 0.0, 0.0);
                for i in 0..d {
                    let v = c * a_row[i];
                    cc += v * v;
                    if !bounds.fixed(i) {
                        cf_u += v * u_bar[i];
                        cf_cf += v * v;
                    }
                }
                (
                    0.5 * c * cf_u,
                    0.5 * cf_cf,
                    cf_cf > dependence_tol * dependence_tol * cc,
                )
            }
        };
        if kept && den > 0.0 {
            d_lam = num / den;
            lambda = sol.lambda()[j];
        }
    }
    for i in 0..d {
        // u_perf_bar = -2 d_u; on a limit, d_u_i = 0 and the limit takes
        // u_bar_i - a_ji d_lam.
        let g = u_bar[i] - a_row[i] * d_lam;
        out.u_perf[i] = if bounds.fixed(i) { 0.0 } else { g };
        if let Some((lo, hi)) = &mut out.limits {
            // Upper row (h = u_max): dl/du_max = -d_lam_upper = g; lower row (h = -u_min):
            // dl/du_min = d_lam_lower = g.
            hi[i] = if bounds.upper(i) { g } else { 0.0 };
            lo[i] = if bounds.lower(i) { g } else { 0.0 };
        }
    }
    for j in 0..m {
        let (dl, mu) = if Some(j) == row {
            (d_lam, lambda)
        } else {
            (0.0, 0.0)
        };
        for i in 0..d {
            // d_u_i = -u_perf_bar_i / 2.
            out.a[j * d + i] = -(dl * sol.u[i] - 0.5 * mu * out.u_perf[i]);
        }
        out.b[j] = -dl;
    }
    match out.limits {
        Some((lo, hi)) => check_output(&[out.u_perf, out.a, out.b, lo, hi]),
        None => check_output(&[out.u_perf, out.a, out.b]),
    }
}

/// Every gradient finite, or the overflow error.
#[inline]
fn check_output(parts: &[&mut [f64]]) -> Result<()> {
    if parts.iter().all(|p| all_finite(p)) {
        Ok(())
    } else {
        Err(QpError::Numerical(
            "the ECBF-QP backward overflowed (beyond the range of f64: the data are too large)",
        ))
    }
}

/// Slack mode, `k >= 2` active rows `rows_of[..k]` acting on the free coordinates
/// (`free[i] = 1`): solve `(1/2 A_SF A_SF^T + I / (2 zeta)) d_lam = 1/2 A_SF u_bar_F +
/// delta_bar_S / (2 zeta)`.
#[allow(clippy::too_many_arguments)]
#[inline]
fn slack_adjoint<const K: usize, const LIMITS: bool>(
    d: usize,
    k: usize,
    rows_of: &[usize],
    a: &[f64],
    free: &[f64; D_MAX],
    u_bar_f: &[f64; D_MAX],
    delta_bar: &[f64],
    inv_2zeta: f64,
    d_lam: &mut [f64],
) -> Result<()> {
    let mut af = [[0.0; D_MAX]; K];
    for s in 0..k {
        let aj = &a[rows_of[s] * d..(rows_of[s] + 1) * d];
        for i in 0..d {
            af[s][i] = if LIMITS { free[i] * aj[i] } else { aj[i] };
        }
    }
    let mut mm = [[0.0; K]; K];
    let mm = mm.as_flattened_mut();
    let mut ll = [[0.0; K]; K];
    let ll = ll.as_flattened_mut();
    for s in 0..k {
        d_lam[s] = 0.5 * dot(&af[s][..d], &u_bar_f[..d]) + delta_bar[rows_of[s]] * inv_2zeta;
        for t in 0..=s {
            let v = 0.5 * dot(&af[s][..d], &af[t][..d]);
            mm[s * k + t] = v;
            mm[t * k + s] = v;
        }
        mm[s * k + s] += inv_2zeta;
    }
    cholesky(k, &mm[..k * k], &mut ll[..k * k])
        .map_err(|_| QpError::Numerical("the active-row Gram matrix is singular"))?;
    solve_lower(k, ll, &mut d_lam[..k]);
    solve_lower_t(k, ll, &mut d_lam[..k]);
    Ok(())
}

/// Hard mode: the generic rank-safe adjoint on the active limit rows (`u_i <= u_max_i` as
/// `e_i`, `-u_i <= -u_min_i` as `-e_i`, first) and then the rows `-a_j`,
/// `j in rows_of[..k]` (already ordered). A row dependent on the rows before it is
/// dropped and its multiplier transferred (see `crate::adjoint`). It is run with `P = I`:
/// if `(d_z', d_lam')` solves `[I C^T; C 0] = [-u_bar; 0]`, then `(d_z' / 2, d_lam')`
/// solves the system of `P = 2 I`. `K` is the capacity for limit rows plus ECBF rows.
#[allow(clippy::too_many_arguments)]
fn hard_adjoint<const K: usize>(
    d: usize,
    k: usize,
    rows_of: &[usize],
    a: &[f64],
    lambda: &[f64],
    bounds: ActiveBounds,
    mu: Option<([f64; D_MAX], [f64; D_MAX])>,
    u_bar: &[f64],
    dependence_tol: f64,
    d_u: &mut [f64; D_MAX],
    d_lam: &mut [f64],
    mult: &mut [f64],
    d_bound: &mut [f64; D_MAX],
) {
    let mut l = [0.0; D_MAX * D_MAX];
    for i in 0..d {
        l[i * d + i] = 1.0;
    }
    // Rows with the problem's stride d in a buffer of capacity K * D_MAX.
    let mut rows = [[0.0; D_MAX]; K];
    let rows = rows.as_flattened_mut();
    let mut mult_in = [0.0; K];
    let mut coord = [0usize; D_MAX];
    let mut nb = 0;
    let (mu_lower, mu_upper) = mu.unwrap_or(([0.0; D_MAX], [0.0; D_MAX]));
    for i in 0..d {
        if bounds.fixed(i) {
            let upper = bounds.upper(i);
            rows[nb * d + i] = if upper { 1.0 } else { -1.0 };
            mult_in[nb] = if upper { mu_upper[i] } else { mu_lower[i] };
            coord[nb] = i;
            nb += 1;
        }
    }
    // A row whose `|a_j|^2` leaves the safe range (below about 1e-154 or above 1e154)
    // enters normalised by a power of two `c_j` (exact): the row `c_j a_j` has the
    // multiplier `lambda_j / c_j`, and its adjoint multipliers come back times `c_j`.
    let mut scale = [1.0; K];
    for s in 0..k {
        let aj = &a[rows_of[s] * d..(rows_of[s] + 1) * d];
        let aa = dot(aj, aj);
        let c = if aa > SAFE_LO && aa < SAFE_HI {
            1.0
        } else {
            row_normaliser(aj, 0.0)
        };
        scale[s] = c;
        for (o, v) in rows[(nb + s) * d..(nb + s + 1) * d].iter_mut().zip(aj) {
            *o = -(c * v);
        }
        mult_in[nb + s] = lambda[rows_of[s]] / c;
    }
    let total = nb + k;
    let mut d_all = [0.0; K];
    let mut mult_all = [0.0; K];
    let mut kept = [false; K];
    let mut qmat = [[0.0; D_MAX]; K];
    let mut rmat = [[0.0; K]; K];
    let mut coef = [0.0; K];
    let mut pos = [0usize; K];
    let mut v = [0.0; D_MAX];
    let mut adj = Adjoint {
        l: &l[..d * d],
        rows: &rows[..total * d],
        mult: &mult_in[..total],
        z_bar: u_bar,
        d_z: &mut d_u[..d],
        d_lam: &mut d_all[..total],
        mult_eff: &mut mult_all[..total],
        kept: &mut kept[..total],
        qmat: &mut qmat.as_flattened_mut()[..total * d],
        rmat: &mut rmat.as_flattened_mut()[..total * total],
        coef: &mut coef[..total],
        pos: &mut pos[..total],
        v: &mut v[..d],
    };
    kkt_adjoint(d, total, dependence_tol, &mut adj);
    for du in &mut d_u[..d] {
        *du *= 0.5;
    }
    for t in 0..nb {
        d_bound[coord[t]] = d_all[t];
    }
    for s in 0..k {
        d_lam[s] = scale[s] * d_all[nb + s];
        mult[s] = scale[s] * mult_all[nb + s];
    }
}
