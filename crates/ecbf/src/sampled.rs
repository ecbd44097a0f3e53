//! The sampled-data safety row: safety between samples for any accepted poles, on
//! integrator chains with barriers convex in the position.
//!
//! The ECBF condition `h^(r) >= -K_alpha eta` is a continuous-time statement; the filter
//! holds `u` for a period `dt`, and with large poles, small obstacles or fast approaches the
//! robot can cross the obstacle between two samples. For the chain of order `r` the
//! position inside a step is the polynomial
//! `y(s) = y_0 + sum_{j=1..r-1} y^(j) s^j / j! + u s^r / r!`, and for an `h` convex in `y`
//! the tangent plane at the sample is a lower bound everywhere:
//!
//! ```text
//! h(y) >= l(y) = h(y_0) + grad h(y_0) . (y - y_0).
//! ```
//!
//! The row asks for a little more, `l(y(s)) >= KAPPA (s / dt) h(y_0)` for all
//! `s in (0, dt]`. With `g_j = grad h(y_0) . y^(j)` and
//!
//! ```text
//! P(s) = h(y_0) (1 - KAPPA s / dt) + sum_{j=1..r-1} g_j s^j / j!,
//! ```
//!
//! `l(y(s)) - KAPPA (s / dt) h(y_0) = P(s) + (grad h . u) s^r / r!`, so the condition is
//! the single linear row
//!
//! ```text
//! grad h(y_0) . u + b_s >= 0,     b_s = min_{0 < s <= dt} psi(s),   psi(s) = r! P(s) / s^r.
//! ```
//!
//! It keeps `h(y(s)) >= l(y(s)) >= KAPPA (s / dt) h(y_0) > 0` inside the step and
//! `h >= KAPPA h(y_0)` at its end ([`KAPPA`] = 0.01: at most 99 % of the current value can
//! be lost in one step), so by induction over the steps `h(y(t)) > 0` for all `t`
//! whenever `h(y_0) > 0`, **whatever the poles, the obstacle and `dt`**.
//!
//! `psi -> +inf` as `s -> 0` (`h(y_0) > 0`), its critical points are the roots of
//! `s P'(s) - r P(s)`, a polynomial of degree `r - 1`, so `b_s` is exact: in closed form up
//! to `r = 4` (the root of a line, the quadratic formula, a cubic's monotone pieces from
//! the quadratic formula of its derivative with a bracketed Newton iteration in each) and
//! by root isolation beyond (the methods and tolerances of [`crate::polynomial_min`]).
//! `psi` is also evaluated at the stationary points of that polynomial, where rounding can
//! hide a double root: `psi` anywhere in the step is at least its minimum, so more points
//! only bring `b_s` closer to the exact minimum from above. What rounding leaves (relative
//! `1e-16` of the terms of `psi`) is absorbed by the reserve `KAPPA (s / dt) h(y_0)` unless
//! the terms of `P` exceed `h(y_0)` some `1e13` times. `h(y_0)` itself is computed to
//! about `1e-16` times the barrier's [`crate::Barrier::rounding_scale`] (quadrics in their
//! factored form, [`crate::Quadric`]), so the ECBF row's margin is floored at
//! [`crate::MARGIN_FLOOR`] times that scale, and the filter builds this row on `h` less
//! half that floor (where `h` exceeds it), so that `h` stays above half the floor between
//! samples: with a margin of 0 the robot would otherwise settle ever closer to the
//! boundary, or with poles far above `1 / dt` lose 99 % of `h` in each of several steps,
//! until `h` is as small as its own rounding. For `r = 1` it is
//! `(1 - KAPPA) h / dt`: at most a step `h -> KAPPA h`; for
//! `r = 2` with an approach `g_1 < 0` that would reach the tangent plane inside the step it
//! is about `-g_1^2 / (2 h)`: brake at least `v^2 / (2 d)`.
//!
//! Per step this costs little: for `r = 2` the minimum is the closed form
//! `min(psi(dt), -p_1^2 / (2 h))` (the second only when `s* = -2 h / p_1` lies in the
//! step, `p_1 = g_1 - KAPPA h / dt`), and for `r > 2` a sign bound
//! (`c_0 + sum_j dt^j max(0, c_j) < 0` for the coefficients `c_j` of `s P' - r P`) proves
//! on most steps that `psi` decreases over the whole step, so that `b_s = psi(dt)` without
//! a root search.
//!
//! On a chain `L_g L_f^(r-1) h = grad h(y_0)`, the ECBF row's own `a`, so the two rows
//! merge into `a . u + min(b, b_s) >= 0`: the QP keeps one row per obstacle. The row uses
//! the true barrier `h` (not the filter's `h - margin`; only the floor's reserve above is
//! taken off): the margin band then absorbs the
//! tangent plane's conservatism when the robot slides along a curved boundary (there the
//! ECBF row allows the centripetal `grad h . u = -2 y'^T Q y'` while `b_s ~ 2 margin / dt^2`
//! at the margin), so with the paper's settings the row never binds in Table I.
//!
//! Gradient (envelope theorem: at the minimiser `s*`, interior or `dt`, `d psi / d s = 0`
//! or `s*` is fixed): `db_s/dh = r! (1 - KAPPA s* / dt) / s*^r`,
//! `db_s/dg_j = r! s*^(j-r) / j!`, then `dh/dy_0 = grad h`, `dg_j/dy^(j) = grad h`,
//! `dg_j/dy_0 = hess h y^(j)`.

use dynamics::System;
use dynamics::ad::Dual;

use crate::barrier::Barrier;
use crate::intersample::{MAX_POLY_DEGREE, critical_points};
use crate::{MAX_ORDER, Result};

/// The fraction of `h` the row guarantees at the end of a step (module docs).
pub const KAPPA: f64 = 0.01;

const FACT: [f64; MAX_ORDER + 1] = {
    let mut f = [1.0; MAX_ORDER + 1];
    let mut k = 1;
    while k <= MAX_ORDER {
        f[k] = f[k - 1] * k as f64;
        k += 1;
    }
    f
};

/// The sampled-data row's offset and what its backward needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledRow {
    /// `b_s = min psi`.
    pub b: f64,
    /// The minimiser `s*` in `(0, dt]`.
    pub s_min: f64,
    /// The control period `dt`.
    pub dt: f64,
}

impl SampledRow {
    /// `(db_s/dh, db_s/dg_j)` at the minimiser (module docs; `dg[0]` unused).
    pub fn partials(&self, r: usize) -> (f64, [f64; MAX_ORDER]) {
        let s = self.s_min;
        let db_dh = FACT[r] * (1.0 - KAPPA * s / self.dt) / s.powi(r as i32);
        let mut db_dg = [0.0; MAX_ORDER];
        for (j, d) in db_dg.iter_mut().enumerate().take(r).skip(1) {
            *d = FACT[r] * s.powi(j as i32 - r as i32) / FACT[j];
        }
        (db_dh, db_dg)
    }
}

/// Whether the row applies: a chain, a barrier on its position that is convex there.
pub fn applies<Sys, B, const N: usize, const M: usize>(sys: &Sys, bar: &B) -> bool
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    sys.chain_order().is_some() && bar.convex_in_position() && bar.position_dim() == Some(M)
}

/// The sampled-data row offset `b_s` at `x`, given `h(y_0)` (`h0`, the true barrier) and
/// `grad h(y_0)` (`grad`, the ECBF row's `a` on a chain); `None` when `h0 <= 0` (the state
/// is already unsafe, nothing can be guaranteed) or the system is not a chain.
#[inline]
pub fn sampled_row<Sys, const N: usize, const M: usize>(
    sys: &Sys,
    x: &[f64; N],
    h0: f64,
    grad: &[f64; M],
) -> Option<SampledRow>
where
    Sys: System<N, M> + ?Sized,
{
    let r = sys.chain_order()?;
    if h0.is_nan() || h0 <= 0.0 {
        return None;
    }
    let dt = sys.dt();
    // P(s) = h0 - KAPPA h0 s / dt + sum_{j=1..r-1} g_j s^j / j!  (degree max(1, r - 1)).
    let deg = (r - 1).max(1);
    let mut pc = [0.0; MAX_ORDER + 1];
    pc[0] = h0;
    for j in 1..r {
        let mut gj = -0.0;
        for a in 0..M {
            gj += grad[a] * x[j * M + a];
        }
        pc[j] = gj / FACT[j];
    }
    // `KAPPA / dt` does not depend on the state: no division on the path to the row.
    pc[1] -= h0 * (KAPPA / dt);
    let best = min_psi_fast(&pc[..=deg], r, dt);
    best.b.is_finite().then_some(best)
}

/// `b_s` by the fastest exact path: [`min_psi_2`] for `r = 2`; otherwise `psi(dt)` when
/// [`no_interior_minimum`] proves that `psi` decreases over the whole step (most steps:
/// far from the obstacle or slow), else [`min_psi`] with the closed forms of
/// [`critical_points`].
#[inline(always)]
fn min_psi_fast(pc: &[f64], r: usize, dt: f64) -> SampledRow {
    if r == 2 {
        min_psi_2(pc[0], pc[1], dt)
    } else if no_interior_minimum(pc, r, dt) {
        SampledRow {
            b: psi_end(pc, r, dt),
            s_min: dt,
            dt,
        }
    } else {
        min_psi(pc, r, dt, critical_points)
    }
}

/// `psi(s) = r! P(s) / s^r` (Horner) inside the step.
#[inline(always)]
fn psi_at(pc: &[f64], r: usize, s: f64) -> f64 {
    let mut acc = 0.0;
    for c in pc.iter().rev() {
        acc = acc * s + c;
    }
    FACT[r] * acc / s.powi(r as i32)
}

/// `psi(dt)`, with the state-independent factor `r! / dt^r` computed apart (the end of the
/// step is a candidate on every path; this keeps the division off the path from the state
/// to the row, and every path agrees to the bit there).
#[inline(always)]
fn psi_end(pc: &[f64], r: usize, dt: f64) -> f64 {
    let mut acc = 0.0;
    for c in pc.iter().rev() {
        acc = acc * dt + c;
    }
    acc * (FACT[r] / dt.powi(r as i32))
}

/// Whether `c(s) = s P'(s) - r P(s) = sum_j (j - r) p_j s^j` is negative on all of
/// `(0, dt]`, so that `psi' = r! c / s^(r+1) < 0` and the minimum is `psi(dt)`: with
/// `c_0 = -r h < 0`, it is when `c_0 + sum_{j>=1} dt^j max(0, c_j) < 0` (each term bounded
/// by its largest positive value on the step), with a relative reserve of a few ulps of
/// the terms so that rounding cannot turn a root into none.
#[inline(always)]
fn no_interior_minimum(pc: &[f64], r: usize, dt: f64) -> bool {
    let c0 = -(r as f64) * pc[0];
    let (mut bound, mut scale, mut s) = (c0, c0.abs(), 1.0);
    for (j, p) in pc.iter().enumerate().skip(1) {
        s *= dt;
        let c = (j as f64 - r as f64) * p * s;
        bound += c.max(0.0);
        scale += c.abs();
    }
    bound < -8.0 * f64::EPSILON * scale
}

/// [`min_psi`] for `r = 2`, `P(s) = p0 + p1 s` (`p0 = h > 0`): `psi(s) = 2 P(s) / s^2`
/// has its one critical point at `s* = -2 p0 / p1` (a minimum, inside the step iff
/// `p1 < 0` and `s* < dt`), where `psi(s*) = -p1^2 / (2 p0)`. In this form one division
/// is on the path from the state to the row, where the root search took two in sequence,
/// and there is no cancellation in `P(s*) = -p0`.
#[inline(always)]
fn min_psi_2(p0: f64, p1: f64, dt: f64) -> SampledRow {
    let mut best = SampledRow {
        b: psi_end(&[p0, p1], 2, dt),
        s_min: dt,
        dt,
    };
    let root = -2.0 * p0 / p1;
    if root > 0.0 && root < dt {
        let v = -(p1 * p1) / (2.0 * p0);
        if v < best.b {
            best.b = v;
            best.s_min = root;
        }
    }
    best
}

/// `min_{0 < s <= dt} psi(s)` for `P = pc` (ascending) over `dt` and the critical points
/// of `psi` that `points` returns (the roots of `s P'(s) - r P(s)` in `(0, dt)`, or a
/// superset: `psi` anywhere in the step is at least its minimum). Inlined so that on a
/// chain `r` is the constant `N / M`: the fast path of `points` and the powers of `s` are
/// then picked at compile time.
#[inline(always)]
fn min_psi<F>(pc: &[f64], r: usize, dt: f64, points: F) -> SampledRow
where
    F: Fn(&[f64], f64, f64, &mut [f64; MAX_POLY_DEGREE]) -> usize,
{
    let psi = |s: f64| psi_at(pc, r, s);
    // s P'(s) - r P(s) = sum_j (j - r) pc_j s^j.
    let mut crit = [0.0; MAX_ORDER + 1];
    for (j, (c, p)) in crit.iter_mut().zip(pc).enumerate() {
        *c = (j as f64 - r as f64) * p;
    }
    let mut best = SampledRow {
        b: psi_end(pc, r, dt),
        s_min: dt,
        dt,
    };
    let mut roots = [0.0; MAX_POLY_DEGREE];
    let n = points(&crit[..pc.len()], 0.0, dt, &mut roots);
    for &s in &roots[..n] {
        let v = psi(s);
        if s > 0.0 && v < best.b {
            best.b = v;
            best.s_min = s;
        }
    }
    best
}

/// Vector-Jacobian product of [`sampled_row`]'s offset in the state, for the cotangent
/// `b_bar` of `b_s` (module docs): `dh/dx` and `dg_j/dx` through `grad h` and its Hessian,
/// from one evaluation of `h` on nested duals (a Hessian-vector product).
///
/// # Errors
/// [`crate::Error::NonFinite`] for an overflowing gradient.
pub fn sampled_row_vjp_x<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    row: &SampledRow,
    b_bar: f64,
) -> Result<[f64; N]>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let mut x_bar = [0.0; N];
    let Some(r) = sys.chain_order() else {
        return Ok(x_bar);
    };
    let (db_dh, db_dg) = row.partials(r);
    // w = sum_j db/dg_j y^(j), the direction of the Hessian-vector product.
    let mut w = [0.0; N];
    for j in 1..r {
        for a in 0..M {
            w[a] += db_dg[j] * x[j * M + a];
        }
    }
    // h on Dual<Dual<f64, N>, 1>: re = (h, grad h), eps = (grad h . w, hess h w).
    let xd: [Dual<Dual<f64, N>, 1>; N] =
        std::array::from_fn(|i| Dual::new(Dual::variable(x[i], i), [Dual::constant(w[i])]));
    let hd = bar.h(&xd);
    let grad = hd.re.eps;
    let hess_w = hd.eps[0].eps;
    for i in 0..N {
        x_bar[i] += b_bar * (db_dh * grad[i] + hess_w[i]);
    }
    for j in 1..r {
        for a in 0..M {
            x_bar[j * M + a] += b_bar * db_dg[j] * grad[a];
        }
    }
    crate::error::check_finite("sampled-data row gradient", &x_bar)?;
    Ok(x_bar)
}

#[cfg(test)]
mod tests {
    //! [`min_psi`] through the closed forms of [`critical_points`] (orders 1..4: the
    //! critical polynomial `s P' - r P` has degree `r - 1`) against the generic root
    //! search, on offsets built from the roots of that polynomial (inside the step, at its
    //! end, double, triple, outside) and from raw `h`, `g_j` with zero leading terms.

    use super::*;
    use crate::intersample::sign_changes;
    use proptest::prelude::*;

    /// The rounding scale of `psi` at `s`: `r! sum |pc_j| s^j / s^r`.
    fn psi_scale(pc: &[f64], r: usize, s: f64) -> f64 {
        let terms: f64 = pc
            .iter()
            .enumerate()
            .map(|(j, p)| p.abs() * s.powi(j as i32))
            .sum();
        FACT[r] * terms / s.powi(r as i32)
    }

    /// `P` (ascending, degree `max(1, r - 1)`) whose critical polynomial is
    /// `k prod (s - rho_i)` for `r - 1` roots `rho_i = dt t_i`, signed so that its constant
    /// term `-r h` is negative.
    fn offset_from_roots(r: usize, t: &[f64], dt: f64) -> Vec<f64> {
        let mut crit = vec![1.0];
        for &ti in &t[..r - 1] {
            let rho = dt * ti;
            let mut next = vec![0.0; crit.len() + 1];
            for (j, cj) in crit.iter().enumerate() {
                next[j + 1] += cj;
                next[j] -= rho * cj;
            }
            crit = next;
        }
        if crit[0] > 0.0 {
            crit.iter_mut().for_each(|c| *c = -*c);
        }
        let mut pc: Vec<f64> = crit
            .iter()
            .enumerate()
            .map(|(j, c)| c / (j as f64 - r as f64))
            .collect();
        pc.resize((r - 1).max(1) + 1, 0.0);
        pc
    }

    /// Root positions `t` in step units: inside, at the end, repeated, outside, tiny.
    fn root_t() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(1.0),
            Just(0.5),
            0.0f64..1.0,
            -1.0f64..2.0,
            (-12.0f64..-1.0).prop_map(|e| 10f64.powf(e)),
        ]
    }

    fn case() -> impl Strategy<Value = (usize, Vec<f64>, f64)> {
        let dt = (-3.0f64..1.0).prop_map(|e| 10f64.powf(e));
        let by_roots = (
            2usize..=4,
            prop::collection::vec(root_t(), 3),
            prop::collection::vec(0usize..3, 3),
            dt.clone(),
        )
            .prop_map(|(r, mut t, repeat, dt)| {
                // A repeat index below i copies an earlier root: double and triple roots.
                for i in 1..3 {
                    if repeat[i] < i {
                        t[i] = t[repeat[i]];
                    }
                }
                (r, offset_from_roots(r, &t, dt), dt)
            });
        let raw = (
            1usize..=4,
            (-3.0f64..3.0).prop_map(|e| 10f64.powf(e)),
            prop::collection::vec(prop_oneof![1 => Just(0.0), 3 => -50.0f64..50.0], 3),
            dt,
        )
            .prop_map(|(r, h, g, dt)| {
                let mut pc = vec![0.0; (r - 1).max(1) + 1];
                pc[0] = h;
                for j in 1..r {
                    pc[j] = g[j - 1] / FACT[j];
                }
                pc[1] -= KAPPA * h / dt;
                (r, pc, dt)
            });
        prop_oneof![by_roots, raw]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4096))]

        #[test]
        fn closed_forms_match_the_generic_search((r, pc, dt) in case()) {
            prop_assume!(pc[0] > 0.0);
            let fast = min_psi_fast(&pc, r, dt);
            let generic = min_psi(&pc, r, dt, sign_changes);
            let tol = 1e-12 * psi_scale(&pc, r, fast.s_min).max(psi_scale(&pc, r, generic.s_min));
            prop_assert!(fast.s_min > 0.0 && fast.s_min <= dt);
            prop_assert!(
                fast.b <= generic.b + tol && generic.b <= fast.b + tol,
                "closed form {fast:?} vs generic {generic:?} (tol {tol})"
            );
            let psi = |s: f64| FACT[r] * pc.iter().rev().fold(0.0, |a, c| a * s + c) / s.powi(r as i32);
            let n = 4000;
            for i in 1..=n {
                let s = dt * i as f64 / n as f64;
                let v = psi(s);
                let tol = 1e-12 * psi_scale(&pc, r, s).max(psi_scale(&pc, r, fast.s_min));
                prop_assert!(fast.b <= v + tol, "psi({s}) = {v} below b_s {fast:?}");
            }
        }
    }

    #[test]
    fn closed_forms_of_known_offsets() {
        // r = 3, dt = 1: crit = -(s - 0.5)^2, P = 1/12 - s/2 + s^2: a double root, psi
        // never rises, so the minimum is psi(dt) = 6 P(1) = 3.5 (psi(0.5) = 4).
        let pc = offset_from_roots(3, &[0.5, 0.5], 1.0);
        let m = min_psi(&pc, 3, 1.0, critical_points);
        let psi_dt = 6.0 * pc.iter().rev().sum::<f64>();
        assert!((psi_dt - 3.5).abs() < 1e-15);
        assert_eq!((m.b, m.s_min), (psi_dt, 1.0));
        // r = 3: crit = -(s - 0.25)(s - 0.75), P = 1/16 - s/2 + s^2: psi falls until 0.25,
        // rises until 0.75 and falls again; its minimum is the smaller of psi(0.25) = 0 and
        // psi(dt) = 3.375.
        let pc = offset_from_roots(3, &[0.25, 0.75], 1.0);
        let psi = |s: f64| 6.0 * (pc[0] + pc[1] * s + pc[2] * s * s) / (s * s * s);
        let m = min_psi(&pc, 3, 1.0, critical_points);
        assert_eq!((psi(0.25), psi(1.0)), (0.0, 3.375));
        assert!(m.b.abs() < 1e-15 && (m.s_min - 0.25).abs() < 1e-15, "{m:?}");
    }
}
