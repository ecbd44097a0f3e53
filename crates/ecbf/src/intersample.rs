//! The continuous-time safety audit: the minimum of `h` over one zero-order-hold step.
//!
//! **Exact, integrator chains with quadric barriers** ([`step_min`]). Inside a step the
//! position is a polynomial of degree `r` in the time `s` since the step start, so a quadric
//! barrier is a polynomial `h(s)` of degree `2r`, minimised exactly by [`polynomial_min`].
//!
//! **Sampled, every other pair.** The step is cut into [`AUDIT_SUBSTEPS`] equal
//! sub-intervals; the state at their ends comes from `System::state_at` one sub-interval at
//! a time (exact for chains; for RK4 systems one RK4 step per sub-interval, a finer
//! integration than the plant's), `h` and `h' = grad h . (f + g u)` there, and on each
//! sub-interval the minimum of the cubic Hermite interpolant of `(h, h')` at its ends. This
//! is an estimate, not a bound: its error is `O(delta^4 max |h^(4)|)` for the sub-interval
//! `delta = dt / AUDIT_SUBSTEPS` ([`StepMin::exact`] says which method was used).
//!
//! # The exact minimum of a polynomial
//!
//! With a zero-order hold the position inside a step is a polynomial of degree `r` in the
//! time `s` since the step start, so a quadratic barrier is a polynomial `h(s)` of degree
//! `2r`. Its minimum over `[0, s_max]` is attained at an endpoint or at a real root of
//! `h'(s)` in `(0, s_max)` where `h'` changes sign.
//!
//! Root isolation without a grid (nothing can be missed between grid points): the sign
//! changes of the `j`-th derivative split `[0, s_max]` into intervals on which the
//! `(j-1)`-th derivative is monotone, hence has at most one root there, found by bisection
//! of a sign change. Starting from the linear `(deg-1)`-th derivative and going down to
//! `h'` gives every sign change of `h'`.
//!
//! Closed forms where `h'` has degree 3 or less (the double integrator's audit, the
//! Hermite cubics, the sampled-data row up to `r = 4`): the root of a line; the quadratic
//! formula in its cancellation-free form `q = -(c_1 + sign(c_1) sqrt(c_1^2 - 4 c_0 c_2)) / 2`,
//! roots `q / c_2` and `c_0 / q`; for a cubic, the quadratic formula of its derivative for
//! the intervals of monotonicity and, in each with a sign change, Newton's method kept
//! inside the bracket (a bisection step whenever Newton leaves it or fails to halve its
//! step). They also return the stationary points of `h'` in `(0, s_max)`: a double root
//! whose sign change rounding hides sits there, and a minimum over more points of the
//! interval can only come closer to the exact one, never pass below it.
//!
//! Tolerance: each root is bisected until its bracket cannot be halved in floating point,
//! or Newton's step falls below an ulp (a few ulps of `s` either way). Since `h' = 0`
//! there, the error this leaves in the minimum value is `O(h'' ds^2)`, far below the
//! rounding error of evaluating `h` (about `1e-16 sum_k |c_k| s^k`); the returned value is
//! `h` evaluated at the located point. A root of even multiplicity of `h'` (no sign change)
//! is not a minimum; it is skipped or, at low degree, evaluated as one more point.

// Index loops over small fixed dimensions mirror the formulas (sums over k, j, a).
#![allow(clippy::needless_range_loop)]

use dynamics::System;
use dynamics::ad::Dual;

use crate::barrier::Barrier;
use crate::error::check_finite;
use crate::{Error, MAX_ORDER, Result};

/// Sub-intervals per step of the sampled audit.
pub const AUDIT_SUBSTEPS: usize = 16;

/// The minimum of `h` over one zero-order-hold step and where it is attained.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMin {
    /// `min_{s in [0, dt]} h(x(s))`.
    pub h_min: f64,
    /// The time `s in [0, dt]` since the start of the step at which it is attained.
    pub s_min: f64,
    /// Whether the minimum is exact (chain and quadric) or the sampled estimate.
    pub exact: bool,
}

/// Largest supported polynomial degree (`2 MAX_ORDER`, a quadratic barrier on the chain).
pub const MAX_POLY_DEGREE: usize = 2 * MAX_ORDER;

fn horner(c: &[f64], s: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &ck| acc * s + ck)
}

/// Bisects the sign change of `c` on `[a, b]` (`fa = c(a)`, `c(b)` of the other sign).
fn bisect(c: &[f64], mut a: f64, mut b: f64, fa: f64) -> f64 {
    let positive_at_a = fa > 0.0;
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if m <= a || m >= b {
            break;
        }
        let fm = horner(c, m);
        if fm == 0.0 {
            return m;
        }
        if (fm > 0.0) == positive_at_a {
            a = m;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

/// `(c(s), c'(s))` by Horner's rule.
#[inline]
fn horner_d(c: &[f64], s: f64) -> (f64, f64) {
    let n = c.len() - 1;
    let (mut f, mut d) = (c[n], 0.0);
    for k in (0..n).rev() {
        d = d * s + f;
        f = f * s + c[k];
    }
    (f, d)
}

/// Whether `fa` and `fb` have strictly opposite signs (a product would underflow to zero
/// for tiny values and miss the change).
#[inline]
fn opposite(fa: f64, fb: f64) -> bool {
    (fa < 0.0 && fb > 0.0) || (fa > 0.0 && fb < 0.0)
}

/// The sign change of `c` on `[a, b]` (`fa = c(a)`, `c(b)` of the other sign, `c`
/// monotone there) by Newton's method kept inside the bracket, with a bisection step
/// whenever Newton leaves the bracket or does not halve its step: the bracket shrinks at
/// every iteration, and the result is within an ulp or two of the sign change, as
/// [`bisect`]'s.
fn bracketed_root(c: &[f64], mut a: f64, mut b: f64, fa: f64) -> f64 {
    let rising = fa < 0.0;
    let mut s = 0.5 * (a + b);
    let mut step_old = b - a;
    for _ in 0..200 {
        let (f, df) = horner_d(c, s);
        if f == 0.0 {
            return s;
        }
        if (f < 0.0) == rising {
            a = s;
        } else {
            b = s;
        }
        let step = f / df;
        let newton = s - step;
        let next = if newton > a && newton < b && 2.0 * step.abs() <= step_old.abs() {
            step_old = step;
            newton
        } else {
            step_old = 0.5 * (b - a);
            0.5 * (a + b)
        };
        if next <= a || next >= b || next == s {
            return s;
        }
        s = next;
    }
    s
}

/// Keeps the points of `pts` inside `(lo, hi)`, ascending and distinct, in `out`;
/// returns how many.
fn inside_sorted(mut pts: [f64; 3], lo: f64, hi: f64, out: &mut [f64]) -> usize {
    // A three-element sorting network (the points are finite or infinite, never NaN).
    for (i, j) in [(0, 1), (1, 2), (0, 1)] {
        if pts[j] < pts[i] {
            pts.swap(i, j);
        }
    }
    let mut n = 0;
    for p in pts {
        if p > lo && p < hi && (n == 0 || p > out[n - 1]) {
            out[n] = p;
            n += 1;
        }
    }
    n
}

/// The real roots of `c0 + c1 s + c2 s^2` (`c2 != 0`) in `(lo, hi)` together with its
/// stationary point `-c1 / (2 c2)` there, ascending and distinct; `None` when the
/// discriminant overflows (the caller then takes the generic search).
///
/// The stationary point is where a double root sits: a discriminant that rounds below
/// zero loses the two roots it stands for, not that point.
fn quadratic_points(c: [f64; 3], lo: f64, hi: f64, out: &mut [f64]) -> Option<usize> {
    let [c0, c1, c2] = c;
    let vertex = -c1 / (2.0 * c2);
    let disc = c1 * c1 - 4.0 * c0 * c2;
    if !(disc.is_finite() && vertex.is_finite()) {
        return None;
    }
    let mut pts = [vertex; 3];
    if disc >= 0.0 {
        // `q` has the sign of `-c1` and `|q| >= |c1| / 2`: neither root cancels.
        let q = -0.5 * (c1 + disc.sqrt().copysign(c1));
        // `q = 0` only for `c1 = 0 = c0`: the double root at the stationary point 0.
        if q != 0.0 {
            pts[1] = q / c2;
            pts[2] = c0 / q;
        }
    }
    Some(inside_sorted(pts, lo, hi, out))
}

/// The sign changes of the cubic `c` (`c[3] != 0`) in `(lo, hi)` and the stationary points
/// of `c` there (from [`quadratic_points`] of `c'`, which split `(lo, hi)` into intervals
/// on which `c` is monotone), ascending; `None` when `c'`'s discriminant overflows.
fn cubic_points(c: &[f64], lo: f64, hi: f64, out: &mut [f64]) -> Option<usize> {
    let mut seps = [0.0; 3];
    let ns = quadratic_points([c[1], 2.0 * c[2], 3.0 * c[3]], lo, hi, &mut seps)?;
    let mut n = 0;
    let mut left = lo;
    let mut f_left = horner(c, lo);
    for t in 0..=ns {
        let right = if t < ns { seps[t] } else { hi };
        let f_right = horner(c, right);
        if opposite(f_left, f_right) {
            // Within an ulp of an end the root is that end, which the callers evaluate.
            let root = bracketed_root(c, left, right, f_left);
            if root > left && root < right {
                out[n] = root;
                n += 1;
            }
        }
        if t < ns {
            out[n] = right;
            n += 1;
        }
        left = right;
        f_left = f_right;
    }
    Some(n)
}

/// Candidates for the minimiser of a function whose derivative has the sign of the
/// polynomial `c` (ascending coefficients, degree below [`MAX_POLY_DEGREE`]) on
/// `(lo, hi)`: every point where `c` changes sign, ascending, into `out`; returns how
/// many.
///
/// Below degree 4 in closed form: the linear root; the quadratic formula (in its
/// cancellation-free form); for the cubic the quadratic formula of `c'` for the intervals
/// of monotonicity and a bracketed Newton iteration in each. These also return the
/// stationary points of `c` (where a double root hides when rounding hides its sign
/// change): a minimum taken over more points of the interval can only come closer to
/// the exact one, never pass below it. From degree 4, and for coefficients whose
/// discriminant overflows, the generic root isolation ([`sign_changes`]).
#[inline]
pub(crate) fn critical_points(
    c: &[f64],
    lo: f64,
    hi: f64,
    out: &mut [f64; MAX_POLY_DEGREE],
) -> usize {
    let mut deg = c.len().saturating_sub(1);
    while deg > 0 && c[deg] == 0.0 {
        deg -= 1;
    }
    let fast = match deg {
        0 => Some(0),
        1 => {
            let root = -c[0] / c[1];
            let inside = root > lo && root < hi;
            if inside {
                out[0] = root;
            }
            Some(usize::from(inside))
        }
        2 => quadratic_points([c[0], c[1], c[2]], lo, hi, out),
        3 => cubic_points(&c[..4], lo, hi, out),
        _ => None,
    };
    fast.unwrap_or_else(|| sign_changes(&c[..=deg], lo, hi, out))
}

/// The points in `(lo, hi)` where the polynomial `c` (ascending coefficients, degree
/// `< MAX_POLY_DEGREE`) changes sign (or vanishes at a separator), ascending, into `out`;
/// returns how many.
pub(crate) fn sign_changes(c: &[f64], lo: f64, hi: f64, out: &mut [f64; MAX_POLY_DEGREE]) -> usize {
    let mut deg = c.len().saturating_sub(1);
    while deg > 0 && c[deg] == 0.0 {
        deg -= 1;
    }
    if deg == 0 {
        return 0;
    }
    // table[j] = coefficients of the j-th derivative of c (degree deg - j).
    let mut table = [[0.0; MAX_POLY_DEGREE]; MAX_POLY_DEGREE];
    table[0][..=deg].copy_from_slice(&c[..=deg]);
    for j in 1..deg {
        for k in 0..=(deg - j) {
            table[j][k] = (k + 1) as f64 * table[j - 1][k + 1];
        }
    }
    // The (deg-1)-th derivative is linear with a non-zero slope.
    let lin = &table[deg - 1];
    let root = -lin[0] / lin[1];
    let mut roots = [0.0; MAX_POLY_DEGREE];
    let mut n = 0;
    if root > lo && root < hi {
        roots[0] = root;
        n = 1;
    }
    for j in (0..deg - 1).rev() {
        let cj = &table[j][..=(deg - j)];
        let mut next = [0.0; MAX_POLY_DEGREE];
        let mut nn = 0;
        let mut left = lo;
        let mut f_left = horner(cj, lo);
        for t in 0..=n {
            let separator = roots.get(t).copied().filter(|_| t < n);
            let right = separator.unwrap_or(hi);
            let f_right = horner(cj, right);
            if separator.is_some() && f_right == 0.0 {
                next[nn] = right;
                nn += 1;
            } else if f_left * f_right < 0.0 {
                next[nn] = bisect(cj, left, right, f_left);
                nn += 1;
            }
            left = right;
            f_left = f_right;
        }
        roots = next;
        n = nn;
    }
    *out = roots;
    n
}

/// The exact minimum over `s in [0, s_max]` of the polynomial
/// `p(s) = sum_k coeffs[k] s^k` (degree at most [`MAX_POLY_DEGREE`]) and its location
/// (module docs give the method and the tolerance). On ties the earliest point is
/// returned. Allocation-free.
///
/// # Errors
/// [`Error::InvalidInterval`] unless `s_max` is positive and finite,
/// [`Error::TooShort`] for empty `coeffs`, [`Error::LengthMismatch`] above
/// `MAX_POLY_DEGREE + 1` coefficients, [`Error::NonFinite`] in `coeffs`.
///
/// # Example
/// ```
/// // p(s) = (s - 0.3)^2 + 0.1 on [0, 1]: minimum 0.1 at s = 0.3.
/// let m = ecbf::polynomial_min(&[0.19, -0.6, 1.0], 1.0)?;
/// assert!((m.s_min - 0.3).abs() < 1e-12 && (m.h_min - 0.1).abs() < 1e-15);
/// # Ok::<(), ecbf::Error>(())
/// ```
pub fn polynomial_min(coeffs: &[f64], s_max: f64) -> Result<StepMin> {
    if !(s_max.is_finite() && s_max > 0.0) {
        return Err(Error::InvalidInterval { s_max });
    }
    if coeffs.is_empty() {
        return Err(Error::TooShort {
            name: "coeffs",
            min: 1,
            got: 0,
        });
    }
    if coeffs.len() > MAX_POLY_DEGREE + 1 {
        return Err(Error::LengthMismatch {
            name: "coeffs",
            expected: MAX_POLY_DEGREE + 1,
            got: coeffs.len(),
        });
    }
    check_finite("coeffs", coeffs)?;
    let mut best = StepMin {
        h_min: horner(coeffs, 0.0),
        s_min: 0.0,
        exact: true,
    };
    let mut consider = |s: f64| {
        let v = horner(coeffs, s);
        if v < best.h_min {
            best.h_min = v;
            best.s_min = s;
        }
    };
    let mut deriv = [0.0; MAX_POLY_DEGREE];
    let d = coeffs.len() - 1;
    for k in 0..d {
        deriv[k] = (k + 1) as f64 * coeffs[k + 1];
    }
    let mut roots = [0.0; MAX_POLY_DEGREE];
    let n = critical_points(&deriv[..d.max(1)], 0.0, s_max, &mut roots);
    for &s in &roots[..n] {
        consider(s);
    }
    consider(s_max);
    Ok(best)
}

/// The minimum of the true barrier `h` (no margin) over one step from `x` under the held
/// `u` (module docs: exact for chains with quadric barriers, sampled otherwise).
///
/// # Errors
/// [`Error::NonFinite`] in `x`, `u` or the values along the step, [`Error::DimMismatch`].
///
/// # Example
/// ```
/// use dynamics::DoubleIntegrator2D;
/// use ecbf::{Circle, step_min};
/// let di = DoubleIntegrator2D::new(0.1)?;
/// // Passing the unit circle at distance 1.5, tangentially: h = 1.5^2 - 1 at the closest
/// // point, reached at s = 0.05.
/// let c = Circle::new(&[0.0, 0.0, 1.0])?;
/// let m = step_min(&di, &c, &[-0.05, 1.5, 1.0, 0.0], &[0.0, 0.0])?;
/// assert!(m.exact && (m.h_min - 1.25).abs() < 1e-12 && (m.s_min - 0.05).abs() < 1e-9);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn step_min<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    u: &[f64; M],
) -> Result<StepMin>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    check_finite("x", x)?;
    check_finite("u", u)?;
    crate::lie::check_dims(sys, bar)?;
    let dt = sys.dt();
    if let (Some(r), Some(q)) = (sys.chain_order(), bar.quadric())
        && q.dim == M
    {
        // z(s) = y(s) - c = sum_j z_j s^j, then
        // h(s) = sum_{j,l} z_j^T Q z_l s^(j+l) + sum_j g^T z_j s^j + k, with
        // z_j^T Q z_l = (S z_j) . (S z_l) (the factored form of the `Quadric` docs).
        let mut z = [[0.0; M]; MAX_ORDER + 1];
        let mut inv_fact = 1.0;
        for (j, zj) in z.iter_mut().enumerate().take(r + 1) {
            for a in 0..M {
                let w = if j < r { x[j * M + a] } else { u[a] };
                zj[a] = w * inv_fact;
            }
            inv_fact /= (j + 1) as f64;
        }
        for a in 0..M {
            z[0][a] -= q.c[a];
        }
        let mut sz = [[0.0; M]; MAX_ORDER + 1];
        for j in 0..=r {
            for a in 0..M {
                for b in 0..M {
                    sz[j][a] += q.s[a][b] * z[j][b];
                }
            }
        }
        let mut hc = [0.0; MAX_POLY_DEGREE + 1];
        for j in 0..=r {
            for l in 0..=r {
                let mut acc = 0.0;
                for a in 0..M {
                    acc += sz[l][a] * sz[j][a];
                }
                hc[j + l] += acc;
            }
            for a in 0..M {
                hc[j] += q.g[a] * z[j][a];
            }
        }
        hc[0] += q.k;
        return polynomial_min(&hc[..=2 * r], dt);
    }
    let delta = dt / AUDIT_SUBSTEPS as f64;
    let eval = |xs: &[f64; N]| -> (f64, f64) {
        let f = sys.vector_field(xs, u);
        let xd: [Dual<f64, 1>; N] = std::array::from_fn(|i| Dual::new(xs[i], [f[i]]));
        let h = bar.h(&xd);
        (h.re, h.eps[0])
    };
    let mut xa = *x;
    let (mut ha, mut da) = eval(&xa);
    let mut best = StepMin {
        h_min: ha,
        s_min: 0.0,
        exact: false,
    };
    for i in 0..AUDIT_SUBSTEPS {
        let xb = sys.state_at(&xa, u, delta);
        let (hb, db) = eval(&xb);
        if !(hb.is_finite() && db.is_finite()) {
            return Err(Error::NonFinite {
                name: "h along the step",
                index: i,
                value: hb,
            });
        }
        // Cubic Hermite on tau in [0, 1]: h(tau) = sum_k c_k tau^k.
        let (m0, m1) = (da * delta, db * delta);
        let c = [
            ha,
            m0,
            -3.0 * ha - 2.0 * m0 + 3.0 * hb - m1,
            2.0 * ha + m0 - 2.0 * hb + m1,
        ];
        let m = polynomial_min(&c, 1.0)?;
        if m.h_min < best.h_min {
            best.h_min = m.h_min;
            best.s_min = (i as f64 + m.s_min) * delta;
        }
        xa = xb;
        ha = hb;
        da = db;
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    //! The closed forms of [`critical_points`] against the generic [`sign_changes`]: for
    //! polynomials `c` of degree 0..3 built from roots (random, at the interval ends,
    //! double and triple, outside) or from raw coefficients, with zero leading
    //! coefficients and scales from 1e-150 to 1e150, the minimum over `[lo, hi]` of
    //! `p = int c` taken over the closed form's points agrees with the one over the
    //! generic points to rounding, is never above it, and never above a dense sample.

    use super::*;
    use proptest::prelude::*;

    /// `p(s) = int_0^s c`, ascending.
    fn antiderivative(c: &[f64]) -> Vec<f64> {
        let mut p = vec![0.0];
        p.extend(c.iter().enumerate().map(|(k, ck)| ck / (k + 1) as f64));
        p
    }

    /// `min p` over `lo`, `hi` and the points.
    fn min_over(p: &[f64], lo: f64, hi: f64, pts: &[f64]) -> f64 {
        pts.iter()
            .chain([lo, hi].iter())
            .map(|&s| horner(p, s))
            .fold(f64::INFINITY, f64::min)
    }

    /// `sum |p_k| |s|^k` at the worst end: the rounding scale of evaluating `p`.
    fn scale(p: &[f64], lo: f64, hi: f64) -> f64 {
        let at = |s: f64| {
            p.iter()
                .enumerate()
                .map(|(k, pk)| pk.abs() * s.abs().powi(k as i32))
                .sum::<f64>()
        };
        at(lo).max(at(hi))
    }

    #[derive(Debug, Clone)]
    enum Root {
        Lo,
        Hi,
        Inside(f64),
        Outside(f64),
        Repeat,
    }

    fn root() -> impl Strategy<Value = Root> {
        prop_oneof![
            Just(Root::Lo),
            Just(Root::Hi),
            (0.0f64..1.0).prop_map(Root::Inside),
            (-1.0f64..2.0).prop_map(Root::Outside),
            Just(Root::Repeat),
        ]
    }

    /// `k prod (s - rho_i)` with the roots placed on `[lo, hi]`, ascending coefficients.
    fn from_roots(k: f64, roots: &[Root], lo: f64, hi: f64) -> Vec<f64> {
        let mut c = vec![k];
        let mut last = 0.5 * (lo + hi);
        for r in roots {
            let rho = match r {
                Root::Lo => lo,
                Root::Hi => hi,
                Root::Inside(t) | Root::Outside(t) => lo + t * (hi - lo),
                Root::Repeat => last,
            };
            last = rho;
            let mut next = vec![0.0; c.len() + 1];
            for (j, cj) in c.iter().enumerate() {
                next[j + 1] += cj;
                next[j] -= rho * cj;
            }
            c = next;
        }
        c
    }

    fn poly() -> impl Strategy<Value = (Vec<f64>, f64, f64)> {
        let lead = prop_oneof![
            1 => Just(0.0),
            4 => (-1.0f64..1.0, -150.0f64..150.0).prop_map(|(m, e)| m * 10f64.powf(e)),
        ];
        let interval = prop_oneof![
            Just((0.0, 1.0)),
            (0.0f64..1.0, -3.0f64..1.0).prop_map(|(lo, w)| (lo, lo + 10f64.powf(w))),
        ];
        let by_roots = (lead, prop::collection::vec(root(), 0..=3), interval.clone())
            .prop_map(|(k, roots, (lo, hi))| (from_roots(k, &roots, lo, hi), lo, hi));
        let raw = (
            prop::collection::vec(prop_oneof![1 => Just(0.0), 4 => -10.0f64..10.0], 1..=4),
            interval,
        )
            .prop_map(|(c, (lo, hi))| (c, lo, hi));
        prop_oneof![by_roots, raw]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4096))]

        #[test]
        fn closed_forms_match_the_generic_search((c, lo, hi) in poly()) {
            let mut fast = [0.0; MAX_POLY_DEGREE];
            let nf = critical_points(&c, lo, hi, &mut fast);
            let mut generic = [0.0; MAX_POLY_DEGREE];
            let ng = sign_changes(&c, lo, hi, &mut generic);
            let fast = &fast[..nf];
            prop_assert!(fast.iter().all(|&s| s > lo && s < hi), "{fast:?} outside ({lo}, {hi})");
            prop_assert!(fast.windows(2).all(|w| w[0] < w[1]), "{fast:?} not ascending");
            let p = antiderivative(&c);
            let tol = 1e-13 * scale(&p, lo, hi);
            let m_fast = min_over(&p, lo, hi, fast);
            let m_generic = min_over(&p, lo, hi, &generic[..ng]);
            prop_assert!(
                m_fast <= m_generic + tol && m_generic <= m_fast + tol,
                "min {m_fast} (closed form at {fast:?}) vs {m_generic} (generic at {:?})",
                &generic[..ng]
            );
            let n = 4000;
            for i in 0..=n {
                let s = lo + (hi - lo) * i as f64 / n as f64;
                let v = horner(&p, s);
                prop_assert!(m_fast <= v + tol, "p({s}) = {v} below the minimum {m_fast}");
            }
        }
    }

    #[test]
    fn closed_forms_of_known_polynomials() {
        let pts = |c: &[f64]| {
            let mut out = [0.0; MAX_POLY_DEGREE];
            let n = critical_points(c, 0.0, 1.0, &mut out);
            out[..n].to_vec()
        };
        // 2 s - 1: its root.
        assert_eq!(pts(&[-1.0, 2.0]), vec![0.5]);
        // (s - 0.25)(s - 0.75) = s^2 - s + 0.1875: both roots and the vertex between.
        assert_eq!(pts(&[0.1875, -1.0, 1.0]), vec![0.25, 0.5, 0.75]);
        // (s - 0.5)^2: the double root (no sign change) is still a point.
        assert_eq!(pts(&[0.25, -1.0, 1.0]), vec![0.5]);
        // 3 (s - a)^2 rounded: its discriminant rounds to -3.6e-15; the double root
        // survives as the stationary point.
        assert_eq!(
            pts(&[2.1544318154982087, -5.084602421623396, 3.0]),
            vec![0.8474337369372327]
        );
        // (s - 0.5)^3: the triple root is the stationary point of `c` (a double root of
        // `c'`) at which `c` vanishes exactly; no interval has a sign change.
        assert_eq!(pts(&[-0.125, 0.75, -1.5, 1.0]), vec![0.5]);
        // s^2 + 1: no root; its vertex 0 is not inside.
        assert_eq!(pts(&[1.0, 0.0, 1.0]), Vec::<f64>::new());
        // (s - 0.25)(s - 0.5)(s - 0.75): three roots and the two stationary points
        // 0.5 -+ 1 / sqrt(48) and the inflection 0.5 (a root too).
        let c = [-0.09375, 0.6875, -1.5, 1.0];
        let p = pts(&c);
        let d = 1.0 / 48f64.sqrt();
        let expected = [0.25, 0.5 - d, 0.5, 0.5 + d, 0.75];
        assert_eq!(p.len(), 5, "{p:?}");
        for (got, want) in p.iter().zip(expected) {
            assert!((got - want).abs() < 1e-15, "{p:?} vs {expected:?}");
        }
        // Zero leading coefficients are a lower degree: 2 s - 1 again.
        assert_eq!(pts(&[-1.0, 2.0, 0.0, 0.0]), vec![0.5]);
        // Overflowing discriminants take the generic search: 1e300 (s - 0.5)^2 - 1e299 has
        // roots 0.5 -+ 1 / sqrt(10).
        let p = pts(&[0.25e300 - 1e299, -1e300, 1e300]);
        let d = 0.1f64.sqrt();
        assert!(
            p.len() == 2 && (p[0] - (0.5 - d)).abs() < 1e-15 && (p[1] - (0.5 + d)).abs() < 1e-15,
            "{p:?}"
        );
    }
}
