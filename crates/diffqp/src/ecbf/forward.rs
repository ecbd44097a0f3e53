//! The forward solvers of [`EcbfQp`]: the one-row closed forms (with and without input
//! limits), Murty's principal pivoting on the dual LCP (slack mode), Goldfarb-Idnani (hard
//! mode, and every problem with limits and `m >= 2` rows), and the combined active-set
//! test of the rows and limits. The mathematics is stated in the parent module.

// Loops over coordinates `i < d` and rows `j < m` index several arrays at once, as the
// formulas do; iterator chains would hide them.
#![allow(clippy::needless_range_loop)]

use super::stack::{GiStack, with_rows};
use super::types::{ActiveSet, Bounds, EcbfSolution, InputLimits};
use super::{D_MAX, EcbfQp, Mode};
use crate::dense::Status;
use crate::error::{Infeasibility, QpError, Result, check_finite, check_slice};
use crate::linalg::{cholesky, dot, solve_lower, solve_lower_t};
use crate::scaling::{normaliser, row_normaliser};
use crate::settings::Settings;

/// Range of `|a|^2` in which a row is used as given (squares and products of its entries
/// stay far from overflow and underflow); outside it the row is first normalised by a
/// power of two, which changes no result (the scaling is exact).
pub(super) const SAFE_LO: f64 = 1e-250;
pub(super) const SAFE_HI: f64 = 1e250;

/// The power of two that normalises ECBF row `j` as the dense form writes it: the row
/// `-[a_j, 1]` in slack mode (`inv2z > 0`), `-a_j` with right-hand side `b_j` in hard mode.
#[inline]
pub(super) fn row_factor(a: &[f64], b: f64, inv2z: f64) -> f64 {
    if inv2z > 0.0 {
        normaliser(a.iter().fold(1.0_f64, |s, v| s.max(v.abs())))
    } else {
        row_normaliser(a, b)
    }
}

/// `c^2 / (2 zeta)`, the slack's share of the mass of a row normalised by `c`: `0` in hard
/// mode (`inv2z = 0`). There `c` normalises the row by its own size and exceeds `2^512`
/// for rows below about `1e-154`, where `c^2 inv2z` would be `inf * 0 = NaN`. (In slack
/// mode `c <= 1`.)
#[inline(always)]
fn slack_weight(c: f64, inv2z: f64) -> f64 {
    if inv2z > 0.0 { c * c * inv2z } else { 0.0 }
}

/// `ActiveSet` holding row 0 only.
const ROW_0: ActiveSet = ActiveSet::EMPTY.with(0, true);

/// Whether every entry is finite.
#[inline]
pub(super) fn all_finite(x: &[f64]) -> bool {
    x.iter().all(|v| v.is_finite())
}

impl EcbfQp {
    /// The limits if some limit is finite (limits that are all infinite are no rows).
    #[inline(always)]
    fn finite_limits(&self) -> Option<&InputLimits> {
        match &self.limits {
            Some(l) if l.any_finite() => Some(l),
            _ => None,
        }
    }

    /// Validate the inputs and solve into `sol` (the body of `solve` and
    /// `solve_in_place`). Always inlined into them: called, the slices would be passed
    /// through the stack and reloaded with wider loads than they were stored with, which
    /// stalls on store-to-load forwarding (measured: a third of a one-row solve).
    #[inline(always)]
    pub(super) fn solve_core(
        &self,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        mode: Mode,
        warm_start: Option<ActiveSet>,
        sol: &mut EcbfSolution,
    ) -> Result<()> {
        let (d, m) = (self.d, b.len());
        if m > self.m_max {
            return Err(QpError::InvalidParameter {
                name: "m",
                value: m as f64,
                reason: "more constraint rows than the solver's m_max",
            });
        }
        check_slice("u_perf", u_perf, d)?;
        check_slice("a", a, m * d)?;
        check_finite("b", b)?;
        let inv2z = match mode {
            Mode::Slack(zeta) if zeta.is_finite() && zeta > 0.0 => 0.5 / zeta,
            Mode::Slack(zeta) => {
                return Err(QpError::InvalidParameter {
                    name: "zeta",
                    value: zeta,
                    reason: "the slack weight must be finite and positive",
                });
            }
            Mode::Hard => 0.0,
        };
        if !inv2z.is_finite() {
            return Err(QpError::Range {
                name: "1 / (2 zeta)",
                index: 0,
                value: inv2z,
            });
        }
        sol.set_shape(d, m, mode);
        sol.active = ActiveSet::EMPTY;
        sol.status = Status::Optimal;
        // A fixed-length loop: a variable-length copy of a few bytes would be a libc call,
        // a noticeable part of a ~50 ns solve.
        for (i, ui) in sol.u.iter_mut().enumerate() {
            *ui = if i < d { u_perf[i] } else { 0.0 };
        }
        let warm = warm_start.unwrap_or_default().restrict(m);
        // Limits that are all infinite are no rows: the paths without limits solve it.
        match self.finite_limits() {
            None => {
                sol.reset_bounds(self.limits.is_some());
                match m {
                    0 => return Ok(()),
                    1 => return self.one_row(sol, u_perf, a, b[0], inv2z),
                    // Murty's pivoting writes every row; Goldfarb-Idnani only the active ones.
                    _ if inv2z > 0.0 => {
                        with_rows!(m, M => self.solve_slack::<M>(sol, u_perf, a, b, inv2z, warm))?;
                    }
                    _ => {
                        sol.rows_mut(m)[..m].fill(0.0);
                        with_rows!(m, M => self.solve_hard::<M>(sol, u_perf, a, b, warm))?;
                    }
                }
            }
            Some(limits) => {
                sol.reset_bounds(true);
                match m {
                    0 => clip_only(sol, u_perf, limits),
                    1 => self.one_row_box(sol, u_perf, a, b[0], inv2z, limits)?,
                    _ => {
                        sol.rows_mut(m)[..m].fill(0.0);
                        if inv2z > 0.0 {
                            with_rows!(m, M => self.solve_box::<{ D_MAX + M }, { M + 2 * D_MAX }>(
                                sol, u_perf, a, b, inv2z, warm, limits
                            ))?;
                        } else {
                            with_rows!(m, M => self.solve_box::<D_MAX, { M + 2 * D_MAX }>(
                                sol, u_perf, a, b, inv2z, warm, limits
                            ))?;
                        }
                    }
                }
            }
        }
        if !(all_finite(&sol.u[..d]) && all_finite(sol.lambda()) && sol.delta().all(f64::is_finite))
        {
            return Err(QpError::Numerical(
                "the ECBF-QP solution overflowed (beyond the range of f64: the data are too large)",
            ));
        }
        self.classify_rows(sol, u_perf, a, b, inv2z)?;
        if let Some(limits) = self.finite_limits() {
            self.classify_bounds(sol, u_perf, limits)?;
        }
        Ok(())
    }

    /// One row, no limits: the closed form in straight-line code (every step of a
    /// one-obstacle rollout), inlined into `solve_core` for the same reason as
    /// `backward_core`.
    #[inline(always)]
    fn one_row(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        a: &[f64],
        b: f64,
        inv2z: f64,
    ) -> Result<()> {
        let aa = dot(a, a);
        if aa > SAFE_LO && aa < SAFE_HI {
            self.one_row_scaled(sol, u_perf, a, b, inv2z, 1.0)
        } else {
            self.one_row_scaled(sol, u_perf, a, b, inv2z, row_factor(a, b, inv2z))
        }
    }

    /// The closed form on the row `(c a, c b)` (`c` a power of two): with
    /// `r = a' . u_perf + b'`, `M = |a'|^2 / 2 + c^2 / (2 zeta)`: `lambda' = -r / M` if
    /// `r < 0`, then `u = u_perf + lambda' a' / 2`, `lambda = c lambda'`,
    /// `delta = lambda / (2 zeta)`.
    #[inline(always)]
    fn one_row_scaled(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        a: &[f64],
        b: f64,
        inv2z: f64,
        c: f64,
    ) -> Result<()> {
        let d = self.d;
        let mut ap = [0.0; D_MAX];
        let bp = c * b;
        let mut r = bp;
        let mut magnitude = bp.abs();
        let mut aa = 0.0;
        for i in 0..d {
            let ai = c * a[i];
            ap[i] = ai;
            r += ai * u_perf[i];
            // At u = u_perf = zhat both terms of the magnitude are |a_i u_perf_i|.
            magnitude += 2.0 * (ai * u_perf[i]).abs();
            aa += ai * ai;
        }
        // The row value at u_perf must be a number: with `a . u_perf` and `b` near the top
        // of f64 it overflows to +-inf and the tests below would compare inf with inf.
        if !(r.is_finite() && magnitude.is_finite()) {
            return Err(QpError::Range {
                name: "a . u_perf + b",
                index: 0,
                value: if r.is_nan() { magnitude } else { r },
            });
        }
        let mass = 0.5 * aa + slack_weight(c, inv2z);
        let (mut lambda, mut delta, mut pull) = (0.0, 0.0, 0.0);
        if -r > self.settings.feasibility_tol * magnitude {
            if mass.is_nan() || mass <= 0.0 {
                return Err(QpError::Infeasible(Infeasibility::EcbfRows {
                    rows: ROW_0,
                    limits: false,
                }));
            }
            let lam_s = -r / mass;
            for i in 0..d {
                sol.u[i] = u_perf[i] + 0.5 * lam_s * ap[i];
            }
            lambda = c * lam_s;
            delta = lambda * inv2z;
            pull = lam_s * mass;
        }
        // The combined test in the row's normalised units.
        let cd = c * delta;
        let mut value = bp + cd;
        let mut row_magnitude = bp.abs() + cd.abs();
        for i in 0..d {
            value += ap[i] * sol.u[i];
            row_magnitude += ap[i].abs() * (sol.u[i].abs() + u_perf[i].abs());
        }
        if self.settings.violated(-value, row_magnitude) {
            return Err(inaccurate(0, -value, row_magnitude));
        }
        let (active, weak) = self.settings.classify(pull, -value, row_magnitude);
        if !(all_finite(&sol.u[..d]) && lambda.is_finite() && delta.is_finite()) {
            return Err(QpError::Numerical(
                "the ECBF-QP solution overflowed (beyond the range of f64: the data are too large)",
            ));
        }
        sol.rows_mut(1)[0] = lambda;
        sol.active = ActiveSet::EMPTY.with(0, active);
        sol.status = if weak {
            Status::Degenerate
        } else {
            Status::Optimal
        };
        Ok(())
    }

    /// One row with input limits: the root of the piecewise-linear row value.
    ///
    /// For a multiplier `t >= 0` of the (normalised) row the minimiser over the box is
    /// `u(t) = clip(u_perf + t a / 2)` and the row value
    /// `g(t) = a . u(t) + b + t / (2 zeta)` is non-decreasing and piecewise linear, with
    /// breakpoints where a coordinate enters or leaves its interval. `g` is evaluated at
    /// every breakpoint; its root lies between the largest breakpoint with `g < 0` and the
    /// smallest with `g >= 0`, where the set `F` of free coordinates is fixed, so
    /// `lambda = -(b + sum_{i not in F} a_i c_i + sum_{i in F} a_i u_perf_i) /
    /// (sum_{i in F} a_i^2 / 2 + 1 / (2 zeta))` exactly (`c_i` the clipped values).
    fn one_row_box(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        a: &[f64],
        b: f64,
        inv2z: f64,
        limits: &InputLimits,
    ) -> Result<()> {
        let d = self.d;
        let aa = dot(a, a);
        let c = if aa > SAFE_LO && aa < SAFE_HI {
            1.0
        } else {
            row_factor(a, b, inv2z)
        };
        let mut ap = [0.0; D_MAX];
        for i in 0..d {
            ap[i] = c * a[i];
        }
        let bp = c * b;
        let w = slack_weight(c, inv2z);
        // g(t) and the magnitude of its terms.
        let g = |t: f64| {
            let mut s = bp + t * w;
            let mut magnitude = bp.abs() + t * w;
            for i in 0..d {
                let v = limits.clip(i, u_perf[i] + 0.5 * t * ap[i]);
                s += ap[i] * v;
                magnitude += ap[i].abs() * (v.abs() + u_perf[i].abs());
            }
            (s, magnitude)
        };
        let (g0, mag0) = g(0.0);
        let mut lam_s = 0.0;
        let mut free = [false; D_MAX];
        let mut fixed = [0.0; D_MAX];
        if -g0 > self.settings.feasibility_tol * mag0 {
            // Entry and exit multipliers of each coordinate's interval.
            let mut enter = [f64::NEG_INFINITY; D_MAX];
            let mut exit = [f64::INFINITY; D_MAX];
            let (mut t_neg, mut t_pos) = (0.0_f64, f64::INFINITY);
            for i in 0..d {
                if ap[i] == 0.0 {
                    continue;
                }
                let t_lo = 2.0 * (limits.lo(i) - u_perf[i]) / ap[i];
                let t_hi = 2.0 * (limits.hi(i) - u_perf[i]) / ap[i];
                (enter[i], exit[i]) = if ap[i] > 0.0 {
                    (t_lo, t_hi)
                } else {
                    (t_hi, t_lo)
                };
                for t in [enter[i], exit[i]] {
                    if t > 0.0 && t.is_finite() {
                        if g(t).0 < 0.0 {
                            t_neg = t_neg.max(t);
                        } else {
                            t_pos = t_pos.min(t);
                        }
                    }
                }
            }
            // The segment (t_neg, t_pos): free coordinates and clipped values.
            let mut num = bp;
            let mut den = w;
            let mut magnitude = bp.abs();
            for i in 0..d {
                let up = u_perf[i];
                if ap[i] != 0.0 && enter[i] <= t_neg && exit[i] >= t_pos {
                    free[i] = true;
                    num += ap[i] * up;
                    magnitude += 2.0 * (ap[i] * up).abs();
                    den += 0.5 * ap[i] * ap[i];
                } else {
                    let at_far_end = exit[i] <= t_neg;
                    fixed[i] = if ap[i] == 0.0 {
                        limits.clip(i, up)
                    } else if (ap[i] > 0.0) == at_far_end {
                        limits.hi(i)
                    } else {
                        limits.lo(i)
                    };
                    num += ap[i] * fixed[i];
                    magnitude += ap[i].abs() * (fixed[i].abs() + up.abs());
                }
            }
            if den > 0.0 {
                lam_s = (-num / den).max(0.0);
            } else if -num <= self.settings.feasibility_tol * magnitude {
                // Hard mode, every coordinate the row acts on clipped, the row holding
                // with equality: the smallest multiplier that gets there.
                lam_s = t_neg;
            } else {
                return Err(QpError::Infeasible(Infeasibility::EcbfRows {
                    rows: ROW_0,
                    limits: ap[..d].iter().any(|&v| v != 0.0),
                }));
            }
        } else {
            for i in 0..d {
                free[i] = limits.lo(i) < u_perf[i] && u_perf[i] < limits.hi(i);
                fixed[i] = limits.clip(i, u_perf[i]);
            }
        }
        let bounds = &mut sol.bounds;
        for i in 0..d {
            let up = u_perf[i];
            if free[i] {
                sol.u[i] = limits.clip(i, up + 0.5 * lam_s * ap[i]);
                bounds.mu_lower[i] = 0.0;
                bounds.mu_upper[i] = 0.0;
            } else {
                sol.u[i] = fixed[i];
                // Stationarity 2 (u_i - u_perf_i) - lambda a_i + mu_upper_i - mu_lower_i = 0.
                let s = lam_s * ap[i] + 2.0 * (up - fixed[i]);
                let upper = fixed[i] == limits.hi(i) && (s >= 0.0 || fixed[i] != limits.lo(i));
                bounds.mu_upper[i] = if upper { s.max(0.0) } else { 0.0 };
                bounds.mu_lower[i] = if upper { 0.0 } else { (-s).max(0.0) };
            }
        }
        let lambda = c * lam_s;
        sol.rows_mut(1)[0] = lambda;
        Ok(())
    }

    /// Slack mode, `m >= 2`, no limits: Murty's least-index principal pivoting on the dual
    /// LCP of the rows normalised by powers of two `c_j`:
    /// `M'_jk = c_j c_k (a_j . a_k / 2 + [j = k] / (2 zeta))`, `r'_j = c_j (a_j . u_perf + b_j)`.
    fn solve_slack<const M: usize>(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        inv2z: f64,
        warm: ActiveSet,
    ) -> Result<()> {
        let m = b.len();
        let mut c = [0.0; M];
        let mut r = [0.0; M];
        let mut rmag = [0.0; M];
        let mut mm = [[0.0; M]; M];
        let mm = mm.as_flattened_mut();
        // With `d` a constant the short loops over `i < d` unroll and lose their bounds
        // checks (measured: the fill was a third of an eight-row solve).
        let dual = DualData {
            c: &mut c,
            r: &mut r,
            rmag: &mut rmag,
            mm,
        };
        match self.d {
            1 => dual.fill::<M, 1>(u_perf, a, b, inv2z),
            2 => dual.fill::<M, 2>(u_perf, a, b, inv2z),
            3 => dual.fill::<M, 3>(u_perf, a, b, inv2z),
            _ => dual.fill::<M, D_MAX>(u_perf, a, b, inv2z),
        }
        let d = self.d;
        let mut x = [0.0; M];
        let solved = murty::<M>(
            m,
            mm,
            &r,
            &rmag,
            warm,
            self.settings.feasibility_tol,
            &mut x,
        )?;
        if !solved {
            // Goldfarb-Idnani on the dual: min 1/2 x^T M' x + r'^T x  s.t.  -x <= 0.
            let mut st = GiStack::<M, M>::new();
            st.p_flat()[..m * m].copy_from_slice(&mm[..m * m]);
            st.c[..m].copy_from_slice(&r[..m]);
            for j in 0..m {
                st.g_flat()[j * m + j] = -1.0;
            }
            st.solve(m, m, &[], &self.settings)?;
            x[..m].copy_from_slice(&st.z[..m]);
        }
        // lambda_j = c_j x_j, u = u_perf + 1/2 sum_j lambda_j a_j.
        for j in 0..m {
            let lj = c[j] * x[j].max(0.0);
            x[j] = lj;
            for i in 0..d {
                sol.u[i] += 0.5 * lj * a[j * d + i];
            }
        }
        sol.rows_mut(m)[..m].copy_from_slice(&x[..m]);
        Ok(())
    }

    /// Hard mode, `m >= 2`, no limits: Goldfarb-Idnani with `P = 2 I`, `c = -2 u_perf` on
    /// the rows `-c_j a_j . u <= c_j b_j` (normalised by powers of two `c_j`).
    fn solve_hard<const M: usize>(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        warm: ActiveSet,
    ) -> Result<()> {
        let (d, m) = (self.d, b.len());
        let mut st = GiStack::<D_MAX, M>::new();
        for (i, up) in u_perf[..d].iter().enumerate() {
            st.p_flat()[i * d + i] = 2.0;
            st.c[i] = -2.0 * up;
        }
        let mut c = [0.0; M];
        for j in 0..m {
            let aj = &a[j * d..(j + 1) * d];
            c[j] = row_normaliser(aj, b[j]);
            for i in 0..d {
                st.g_flat()[j * d + i] = -c[j] * aj[i];
            }
            st.h[j] = c[j] * b[j];
        }
        let mut warm_idx = [0usize; M];
        let mut n_warm = 0;
        for j in warm.iter() {
            warm_idx[n_warm] = j;
            n_warm += 1;
        }
        let q = match st.solve(d, m, &warm_idx[..n_warm], &self.settings) {
            Ok(q) => q,
            Err(QpError::Infeasible(_)) => {
                return Err(certificate(&st.in_act[..m], false));
            }
            Err(e) => return Err(e),
        };
        sol.u[..d].copy_from_slice(&st.z[..d]);
        let lambda = sol.rows_mut(m);
        for (&j, &u) in st.act[..q].iter().zip(&st.u[..q]) {
            lambda[j] = c[j] * u.max(0.0);
        }
        Ok(())
    }

    /// Input limits and `m >= 2` rows: Goldfarb-Idnani on `z = [u; delta]` (slack mode,
    /// `P = diag(2 I, 2 zeta I)`) or `z = u` (hard mode, `P = 2 I`), `c = [-2 u_perf; 0]`,
    /// with the normalised ECBF rows `-c_j (a_j . u + delta_j) <= c_j b_j` and the finite
    /// limits `u_i <= u_max_i`, `-u_i <= -u_min_i`.
    #[allow(clippy::too_many_arguments)]
    fn solve_box<const N: usize, const R: usize>(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        inv2z: f64,
        warm: ActiveSet,
        limits: &InputLimits,
    ) -> Result<()> {
        let (d, m) = (self.d, b.len());
        let slack = inv2z > 0.0;
        let n = if slack { d + m } else { d };
        let mut st = GiStack::<N, R>::new();
        for i in 0..d {
            st.p_flat()[i * n + i] = 2.0;
            st.c[i] = -2.0 * u_perf[i];
        }
        if slack {
            for j in 0..m {
                st.p_flat()[(d + j) * n + d + j] = 1.0 / inv2z;
            }
        }
        let mut c = [0.0; R];
        for j in 0..m {
            let aj = &a[j * d..(j + 1) * d];
            c[j] = row_factor(aj, b[j], inv2z);
            let g = st.g_flat();
            for i in 0..d {
                g[j * n + i] = -c[j] * aj[i];
            }
            if slack {
                g[j * n + d + j] = -c[j];
            }
            st.h[j] = c[j] * b[j];
        }
        // Limit rows: (coordinate, is upper) of row m + k.
        let mut limit_of = [(0usize, false); R];
        let mut rows = m;
        for i in 0..d {
            for (upper, value) in [(true, limits.hi(i)), (false, limits.lo(i))] {
                if value.is_finite() {
                    let sign = if upper { 1.0 } else { -1.0 };
                    st.g_flat()[rows * n + i] = sign;
                    st.h[rows] = sign * value;
                    limit_of[rows] = (i, upper);
                    rows += 1;
                }
            }
        }
        let mut warm_idx = [0usize; R];
        let mut n_warm = 0;
        for j in warm.iter() {
            warm_idx[n_warm] = j;
            n_warm += 1;
        }
        let q = match st.solve(n, rows, &warm_idx[..n_warm], &self.settings) {
            Ok(q) => q,
            Err(QpError::Infeasible(_)) => {
                let limits_involved = st.in_act[m..rows].iter().any(|&x| x);
                return Err(certificate(&st.in_act[..m], limits_involved));
            }
            Err(e) => return Err(e),
        };
        // The limits are hard: rounding (relative to the problem's magnitudes) must not
        // leave u outside them, and clipping changes u by no more than that rounding.
        for i in 0..d {
            sol.u[i] = limits.clip(i, st.z[i]);
        }
        let mut bounds = Bounds::ZERO;
        let lambda = sol.rows_mut(m);
        for (&k, &u) in st.act[..q].iter().zip(&st.u[..q]) {
            let u = u.max(0.0);
            if k < m {
                lambda[k] = c[k] * u;
            } else {
                let (i, upper) = limit_of[k];
                if upper {
                    bounds.mu_upper[i] = u;
                } else {
                    bounds.mu_lower[i] = u;
                }
            }
        }
        sol.bounds = bounds;
        Ok(())
    }

    /// The combined test (and the final feasibility check) of every ECBF row, in the
    /// row's normalised units (see [`Settings::active_tol`]): the dense row is
    /// `-(a_j . u + delta_j) <= b_j` with `M_jj = |a_j|^2 / 2 + 1 / (2 zeta)` and the
    /// unconstrained minimiser `zhat = [u_perf; 0]`.
    fn classify_rows(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        inv2z: f64,
    ) -> Result<()> {
        let (d, m) = (self.d, b.len());
        // By reference: a copy of the array just written entry by entry would reload it
        // with wider loads (a store-forwarding stall).
        let u = &sol.u;
        let mut active_rows = ActiveSet::EMPTY;
        let mut degenerate = false;
        let lambdas = sol.lambda();
        for j in 0..m {
            let aj = &a[j * d..(j + 1) * d];
            // The slack as `EcbfSolution::delta` derives it.
            let (lambda, delta) = (lambdas[j], lambdas[j] * inv2z);
            let mut value = b[j] + delta;
            let mut magnitude = b[j].abs() + delta.abs();
            let mut aa = 0.0;
            for i in 0..d {
                value += aj[i] * u[i];
                magnitude += aj[i].abs() * (u[i].abs() + u_perf[i].abs());
                aa += aj[i] * aj[i];
            }
            let mut pull = if lambda > 0.0 {
                lambda * (0.5 * aa + inv2z)
            } else {
                0.0
            };
            if !(aa > SAFE_LO && aa < SAFE_HI && magnitude < SAFE_HI && pull < SAFE_HI) {
                (value, magnitude, pull) =
                    normalised_terms(aj, b[j], delta, lambda, u, u_perf, inv2z);
            }
            if self.settings.violated(-value, magnitude) {
                return Err(inaccurate(j, -value, magnitude));
            }
            let (active, weak) = self.settings.classify(pull, -value, magnitude);
            active_rows = active_rows.with(j, active);
            degenerate |= weak;
        }
        sol.active = active_rows;
        if degenerate {
            sol.status = Status::Degenerate;
        }
        Ok(())
    }

    /// The combined test (and the feasibility check) of the finite limits: the dense rows
    /// `u_i <= u_max_i` and `-u_i <= -u_min_i` have `M = 1/2`.
    fn classify_bounds(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        limits: &InputLimits,
    ) -> Result<()> {
        let settings: &Settings = &self.settings;
        let mut bounds = sol.bounds;
        bounds.active = super::types::ActiveBounds::EMPTY;
        for i in 0..self.d {
            let u = sol.u[i];
            for (upper, value) in [(true, limits.hi(i)), (false, limits.lo(i))] {
                if !value.is_finite() {
                    continue;
                }
                let (resid, mu) = if upper {
                    (u - value, bounds.mu_upper[i])
                } else {
                    (value - u, bounds.mu_lower[i])
                };
                let magnitude = value.abs() + u.abs() + u_perf[i].abs();
                if settings.violated(resid, magnitude) {
                    return Err(QpError::Inaccurate {
                        kind: "input limit",
                        row: i,
                        violation: resid / magnitude,
                    });
                }
                let (active, weak) = settings.classify(0.5 * mu, resid, magnitude);
                bounds.active = bounds.active.with(i, upper, active);
                if weak {
                    sol.status = Status::Degenerate;
                }
            }
        }
        sol.bounds = bounds;
        Ok(())
    }
}

/// No rows, limits: `u = clip(u_perf)`, multipliers `2 |u_perf - u|` of the clipping side.
fn clip_only(sol: &mut EcbfSolution, u_perf: &[f64], limits: &InputLimits) {
    let bounds = &mut sol.bounds;
    for (i, &up) in u_perf.iter().enumerate() {
        let u = limits.clip(i, up);
        sol.u[i] = u;
        bounds.mu_upper[i] = (2.0 * (up - u)).max(0.0);
        bounds.mu_lower[i] = (2.0 * (u - up)).max(0.0);
    }
}

/// The infeasibility error of a Goldfarb-Idnani certificate on the ECBF rows `in_act`.
fn certificate(in_act: &[bool], limits: bool) -> QpError {
    let mut rows = ActiveSet::EMPTY;
    for (j, &x) in in_act.iter().enumerate() {
        rows = rows.with(j, x);
    }
    QpError::Infeasible(Infeasibility::EcbfRows { rows, limits })
}

/// The final feasibility check's error for ECBF row `j`.
fn inaccurate(j: usize, resid: f64, magnitude: f64) -> QpError {
    QpError::Inaccurate {
        kind: "ECBF",
        row: j,
        violation: resid / magnitude,
    }
}

/// The combined test's quantities of ECBF row `(a, b)` normalised by its power of two `c`
/// (the same test for every `c`): `(a' . u + b' + delta', magnitude, lambda' M'_jj)`.
/// Only needed where the plain ones could overflow or underflow.
#[cold]
fn normalised_terms(
    a: &[f64],
    b: f64,
    delta: f64,
    lambda: f64,
    u: &[f64],
    u_perf: &[f64],
    inv2z: f64,
) -> (f64, f64, f64) {
    let c = row_factor(a, b, inv2z);
    let (bp, cd) = (c * b, c * delta);
    let mut value = bp + cd;
    let mut magnitude = bp.abs() + cd.abs();
    let mut aa = 0.0;
    for ((ai, ui), pi) in a.iter().zip(u).zip(u_perf) {
        let v = c * ai;
        value += v * ui;
        magnitude += v.abs() * (ui.abs() + pi.abs());
        aa += v * v;
    }
    let pull = if lambda > 0.0 {
        (lambda / c) * (0.5 * aa + slack_weight(c, inv2z))
    } else {
        0.0
    };
    (value, magnitude, pull)
}

/// The slack-mode dual LCP of `m` ECBF rows, to be filled: the rows' powers of two `c_j`,
/// `r'_j = c_j (a_j . u_perf + b_j)`, the magnitudes `rmag_j = c_j (|b_j| + 2 sum_i
/// |a_ji u_perf_i|)` of `r_j`'s terms, and `M'` (`m x m`, row-major with stride `m`).
struct DualData<'a> {
    c: &'a mut [f64],
    r: &'a mut [f64],
    rmag: &'a mut [f64],
    mm: &'a mut [f64],
}

impl DualData<'_> {
    /// Fill the data for `D = d` inputs (`D = D_MAX` also serves `d = D_MAX`).
    #[inline(always)]
    fn fill<const M: usize, const D: usize>(
        self,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        inv2z: f64,
    ) {
        let m = b.len();
        let u_perf: &[f64; D] = u_perf[..D].try_into().expect("d inputs");
        let row = |j: usize| -> &[f64; D] { a[j * D..(j + 1) * D].try_into().expect("d entries") };
        let mut aa = [0.0; M];
        for j in 0..m {
            let aj = row(j);
            aa[j] = dot(aj, aj);
            // Normalised only where squares could overflow or underflow (exact either way).
            self.c[j] = if aa[j] > SAFE_LO && aa[j] < SAFE_HI {
                1.0
            } else {
                row_factor(aj, b[j], inv2z)
            };
            let mut rj = b[j];
            let mut mag = b[j].abs();
            for i in 0..D {
                let t = aj[i] * u_perf[i];
                rj += t;
                mag += 2.0 * t.abs();
            }
            self.r[j] = self.c[j] * rj;
            self.rmag[j] = self.c[j] * mag;
        }
        for i in 0..m {
            let ai = row(i);
            for j in 0..i {
                let v = (0.5 * self.c[i] * self.c[j]) * dot(ai, row(j));
                self.mm[i * m + j] = v;
                self.mm[j * m + i] = v;
            }
            self.mm[i * m + i] = self.c[i] * self.c[i] * (0.5 * aa[i] + inv2z);
        }
    }
}

/// Murty's least-index principal pivoting for the LCP `w = M x + r >= 0`, `x >= 0`,
/// `x^T w = 0` (`M` positive definite, `m x m` row-major with stride `m`), started from
/// the free set `start`. A free `x_j` is negative when `x_j M_jj` (its pull on row `j`) is
/// below `-tol` times row `j`'s magnitude `rmag_j + sum_k |M_jk x_k|` (`rmag_j` the
/// magnitude of `r_j`'s terms), a fixed `w_j` when it is below `-tol` times the same: the
/// tests do not change when a row of the QP is rescaled. Returns `Ok(false)` if the pivot
/// cap was hit (the caller then uses Goldfarb-Idnani).
fn murty<const M: usize>(
    m: usize,
    mm: &[f64],
    r: &[f64],
    rmag: &[f64],
    start: ActiveSet,
    tol: f64,
    x: &mut [f64; M],
) -> Result<bool> {
    let mut free = start;
    let cap = (50 * m + 100).min(2 * (1usize << m.min(20)) + 8);
    let mut sub = [[0.0; M]; M];
    let sub = sub.as_flattened_mut();
    let mut ll = [[0.0; M]; M];
    let ll = ll.as_flattened_mut();
    let mut idx = [0usize; M];
    let mut rhs = [0.0; M];
    for _ in 0..cap {
        let mut k = 0;
        for j in free.iter() {
            idx[k] = j;
            k += 1;
        }
        for s in 0..k {
            rhs[s] = -r[idx[s]];
            for t in 0..k {
                sub[s * k + t] = mm[idx[s] * m + idx[t]];
            }
        }
        if k > 0 {
            cholesky(k, &sub[..k * k], &mut ll[..k * k]).map_err(|_| {
                QpError::Numerical("the ECBF dual matrix is singular to working precision")
            })?;
            solve_lower(k, ll, &mut rhs[..k]);
            solve_lower_t(k, ll, &mut rhs[..k]);
        }
        *x = [0.0; M];
        for s in 0..k {
            x[idx[s]] = rhs[s];
        }
        let mut flip = None;
        for j in 0..m {
            let mut w = r[j];
            let mut magnitude = rmag[j];
            for s in 0..k {
                let t = mm[j * m + idx[s]] * rhs[s];
                w += t;
                magnitude += t.abs();
            }
            let bad = if free.contains(j) {
                x[j] * mm[j * m + j] < -tol * magnitude
            } else {
                w < -tol * magnitude
            };
            if bad {
                flip = Some(j);
                break;
            }
        }
        match flip {
            None => return Ok(true),
            Some(j) => free = free.with(j, !free.contains(j)),
        }
    }
    Ok(false)
}

#[cfg(test)]
impl EcbfQp {
    /// [`EcbfQp::solve`] with Goldfarb-Idnani on the limit rows for every row count: the
    /// general path, to check the one-row fast path against.
    fn solve_general(
        &self,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        mode: Mode,
    ) -> Result<EcbfSolution> {
        let (d, m) = (self.d, b.len());
        let inv2z = match mode {
            Mode::Slack(zeta) => 0.5 / zeta,
            Mode::Hard => 0.0,
        };
        let none = InputLimits::new(
            &[f64::NEG_INFINITY; D_MAX][..d],
            &[f64::INFINITY; D_MAX][..d],
        )?;
        let limits = self.limits.unwrap_or(none);
        let mut sol = EcbfSolution::shell(d, mode);
        sol.set_shape(d, m, mode);
        sol.u[..d].copy_from_slice(u_perf);
        sol.reset_bounds(true);
        if inv2z > 0.0 {
            with_rows!(m, M => self.solve_box::<{ D_MAX + M }, { M + 2 * D_MAX }>(
                &mut sol, u_perf, a, b, inv2z, ActiveSet::EMPTY, &limits
            ))?;
        } else {
            with_rows!(m, M => self.solve_box::<D_MAX, { M + 2 * D_MAX }>(
                &mut sol, u_perf, a, b, inv2z, ActiveSet::EMPTY, &limits
            ))?;
        }
        self.classify_rows(&mut sol, u_perf, a, b, inv2z)?;
        self.classify_bounds(&mut sol, u_perf, &limits)?;
        Ok(sol)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::collection::vec;
    use proptest::prelude::*;

    fn coordinate_limits() -> impl Strategy<Value = (f64, f64)> {
        prop_oneof![
            1 => Just((f64::NEG_INFINITY, f64::INFINITY)),
            1 => (-1.5..0.5f64).prop_map(|lo| (lo, f64::INFINITY)),
            1 => (-0.5..1.5f64).prop_map(|hi| (f64::NEG_INFINITY, hi)),
            4 => (-1.5..0.5f64, 0.2..2.5f64).prop_map(|(lo, w)| (lo, lo + w)),
            1 => (-1.0..1.0f64).prop_map(|v| (v, v)),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            failure_persistence: Some(Box::new(
                proptest::test_runner::FileFailurePersistence::Direct(
                    "proptest-regressions/one_row_box.txt",
                ),
            )),
            ..ProptestConfig::with_cases(2000)
        })]

        /// The one-row piecewise-linear root with limits equals Goldfarb-Idnani on the same
        /// row and limit rows: values, multipliers, verdicts (and the named rows), and the
        /// classification wherever neither is degenerate.
        #[test]
        fn one_row_with_limits_equals_goldfarb_idnani(
            d in 1..=4usize,
            u_perf in vec(-2.0..2.0f64, 4),
            a in vec(-3.0..3.0f64, 4),
            zero in vec(prop::bool::weighted(0.15), 4),
            offset in -2.0..2.0f64,
            lims in vec(coordinate_limits(), 4),
            zeta in prop::option::of((-1.0..4.0f64).prop_map(|e| 10f64.powf(e))),
        ) {
            let a: Vec<f64> = (0..d).map(|i| if zero[i] { 0.0 } else { a[i] }).collect();
            let (lo, hi): (Vec<f64>, Vec<f64>) = lims[..d].iter().copied().unzip();
            let qp = EcbfQp::new(d, 1).unwrap().with_limits(InputLimits::new(&lo, &hi).unwrap()).unwrap();
            let b = [offset - dot(&a, &u_perf[..d])];
            let mode = zeta.map_or(Mode::Hard, Mode::Slack);
            let fast = qp.solve(&u_perf[..d], &a, &b, mode, None);
            let general = qp.solve_general(&u_perf[..d], &a, &b, mode);
            let (fast, general) = match (fast, general) {
                (Ok(f), Ok(g)) => (f, g),
                (Err(e), Err(f)) => {
                    prop_assert_eq!(e, f);
                    return Ok(());
                }
                (f, g) => {
                    prop_assert!(false, "verdicts differ: fast {f:?}, general {g:?}");
                    unreachable!()
                }
            };
            let scale = 1.0 + general.lambda()[0].abs() + general.u().iter().fold(0.0_f64, |s, v| s.max(v.abs()));
            let close = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(p, q)| (p - q).abs() <= 1e-10 * scale);
            prop_assert!(close(fast.u(), general.u()), "{fast:?} vs {general:?}");
            prop_assert!(close(fast.lambda(), general.lambda()), "{fast:?} vs {general:?}");
            prop_assert!(close(&fast.delta().collect::<Vec<_>>(), &general.delta().collect::<Vec<_>>()), "{fast:?} vs {general:?}");
            prop_assert!(close(fast.mu_lower(), general.mu_lower()), "{fast:?} vs {general:?}");
            prop_assert!(close(fast.mu_upper(), general.mu_upper()), "{fast:?} vs {general:?}");
            if fast.status() == Status::Optimal && general.status() == Status::Optimal {
                prop_assert_eq!(fast.active(), general.active());
                prop_assert_eq!(fast.active_bounds(), general.active_bounds());
            }
        }
    }

    /// The Goldfarb-Idnani fallback of the slack path agrees with Murty's pivoting.
    #[test]
    fn murty_and_dual_goldfarb_idnani_agree() {
        let m = 3;
        // M = 1/2 A A^T + I/2 for A = [[1, 0], [0, 1], [1, 1]], r = A u_perf + b.
        let a = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
        let mut mm = [0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                mm[i * 3 + j] = 0.5 * dot(&a[i * 2..i * 2 + 2], &a[j * 2..j * 2 + 2]);
            }
            mm[i * 3 + i] += 0.5;
        }
        let r = [-1.0, 0.5, -2.0];
        let rmag = [1.0, 0.5, 2.0];
        let mut x = [0.0; 4];
        assert!(murty::<4>(m, &mm, &r, &rmag, ActiveSet::EMPTY, 1e-12, &mut x).unwrap());
        let mut st = GiStack::<4, 4>::new();
        st.p_flat()[..9].copy_from_slice(&mm);
        st.c[..3].copy_from_slice(&r);
        for j in 0..3 {
            st.g_flat()[j * 3 + j] = -1.0;
        }
        st.solve(3, 3, &[], &Settings::default()).unwrap();
        for j in 0..3 {
            assert!((x[j] - st.z[j]).abs() < 1e-12, "{x:?} vs {:?}", &st.z[..3]);
        }
        // Complementarity of the LCP solution.
        for j in 0..3 {
            let w: f64 = r[j] + (0..3).map(|t| mm[j * 3 + t] * x[t]).sum::<f64>();
            assert!(x[j] >= 0.0 && w >= -1e-12 && (x[j] * w).abs() < 1e-12);
        }
        assert!(x[0] > 0.0 && x[2] > 0.0);
    }
}
