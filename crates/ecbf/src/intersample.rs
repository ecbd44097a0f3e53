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
//! Tolerance: each root is bisected until its bracket cannot be halved in floating point
//! (a few ulps of `s`). Since `h' = 0` there, the error this leaves in the minimum value is
//! `O(h'' ds^2)`, far below the rounding error of evaluating `h` (about
//! `1e-16 sum_k |c_k| s^k`); the returned value is `h` evaluated at the located point. A
//! root of even multiplicity of `h'` (no sign change) is not a minimum and is skipped.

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

/// The real roots in `(lo, hi)` at which the polynomial `c` (ascending coefficients,
/// degree below [`MAX_POLY_DEGREE`]) changes sign, ascending, into `out`; returns how many.
pub(crate) fn real_roots(c: &[f64], lo: f64, hi: f64, out: &mut [f64; MAX_POLY_DEGREE]) -> usize {
    sign_changes(c, lo, hi, out)
}

/// The points in `(lo, hi)` where the polynomial `c` (ascending coefficients, degree
/// `< MAX_POLY_DEGREE`) changes sign (or vanishes at a separator), ascending, into `out`;
/// returns how many.
fn sign_changes(c: &[f64], lo: f64, hi: f64, out: &mut [f64; MAX_POLY_DEGREE]) -> usize {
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
    let n = sign_changes(&deriv[..d.max(1)], 0.0, s_max, &mut roots);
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
        // h(s) = sum_{j,l} z_j^T Q z_l s^(j+l) + sum_j g^T z_j s^j + k.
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
        let mut hc = [0.0; MAX_POLY_DEGREE + 1];
        for j in 0..=r {
            let mut qz = [0.0; M];
            for (a, qa) in qz.iter_mut().enumerate() {
                for b in 0..M {
                    *qa += q.q[a][b] * z[j][b];
                }
            }
            for l in 0..=r {
                let mut acc = 0.0;
                for a in 0..M {
                    acc += z[l][a] * qz[a];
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
