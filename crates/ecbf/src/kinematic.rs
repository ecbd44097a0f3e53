//! Closed-form Lie derivatives of barriers on the position of systems whose position has
//! relative degree 2 ([`System::position_kinematics`]: `p' = v(x)` without the input,
//! `p'' = a_0(x) + B(x) u`), e.g. the unicycle (`p' = v e`, `a_0 = 0`, `B = [e, v e_perp]`).
//!
//! For a barrier `h(p)` on the position, with `grad h` and the Hessian `H` at `p`:
//!
//! ```text
//! h' = L_f h = grad h . v,
//! h'' = v^T H v + grad h . (a_0 + B u):   L_f^2 h = v^T H v + grad h . a_0,
//!                                         L_g L_f h = B^T grad h.
//! ```
//!
//! These are `k! c_k` of the Taylor coefficients of `h` along the quadratic path
//! `p(t) = p + t v + t^2/2 (a_0 + B u)` (`c_2 = (v^T H v + grad h . (a_0 + B u)) / 2`), so
//! one evaluation of the barrier on `Taylor<Dual<f64, M>, 3>` with `u` as dual variables at
//! `u = 0` gives all of them without forming `grad h` or `H`, and without the generic path's
//! evaluations of the vector field on series (the flow's expansion to second order is the
//! path itself). `c_0` and `c_1` do not depend on `u` by construction (relative degree 2).
//!
//! State VJP, as the generic path: the scalar
//! `s = eta_bar_0 h + eta_bar_1 L_f h + lf_bar L_f^2 h + lg_bar . L_g L_f h` equals
//! `eta_bar_0 c_0 + eta_bar_1 c_1 + 2 lf_bar c_2(u = lg_bar / lf_bar)` by the affinity of `c_2`
//! in `u` (two passes at `u = lg_bar` and `u = 0` when `lf_bar` is nearly zero), with `x` on
//! `N`-direction duals through the kinematics and the barrier: one pass gives `ds/dx`.
//!
//! **Quadric barriers** ([`Barrier::quadric`]: `h = w^T Q w + g^T w + k`, `w = p - c`) need
//! no series at all: `grad h = G = 2 Q w + g`, `H = 2 Q`, so
//! `L_f h = G . v`, `L_f^2 h = 2 v^T Q v + G . a_0`, `L_g L_f h = B^T G` in plain arithmetic,
//! and with `z = eta_bar_1 v + lf_bar a_0 + B lg_bar` the state VJP is
//! `ds/dp = eta_bar_0 G + 2 Q z` through the position and, through the kinematics,
//! `ds/dv = eta_bar_1 G + 4 lf_bar Q v`, `ds/da_0 = lf_bar G`, `ds/dB_ij = G_i lg_bar_j`,
//! pulled back by the kinematics' Jacobian in `x` (one evaluation on `N`-direction duals).
//!
//! Applies to relative degree `r = 2` and barriers with a position dimension equal to the
//! system's; it gives the generic path's numbers up to rounding (tested against it).

// Index loops over small fixed dimensions mirror the formulas (sums over i, j).
#![allow(clippy::needless_range_loop)]

use dynamics::ad::{Dual, Taylor, seed};
use dynamics::{MAX_POSITION_DIM, PositionKinematics, Scalar, System};

use crate::Result;
use crate::barrier::{Barrier, Quadric};
use crate::lie::{Lie, UPasses, finite_lie, u_passes, vjp_combine};

/// The position dimension if the closed form applies to a barrier of relative degree `r`.
#[inline]
fn applies<Sys, B, const N: usize, const M: usize>(sys: &Sys, bar: &B, r: usize) -> Option<usize>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let d = bar.position_dim()?;
    (r == 2 && d == sys.position_dim() && d <= MAX_POSITION_DIM.min(N)).then_some(d)
}

/// `c_0, c_1, c_2` of `h(x(t))` with the position on `p + t v + t^2 acc / 2` and the rest of
/// the state held at `x`.
#[inline]
fn path_coeffs<B, S, const N: usize>(
    bar: &B,
    x: &[S; N],
    vel: &[S; MAX_POSITION_DIM],
    acc: &[S; MAX_POSITION_DIM],
    d: usize,
) -> [S; 3]
where
    B: Barrier<N> + ?Sized,
    S: Scalar,
{
    let mut xs: [Taylor<S, 3>; N] = std::array::from_fn(|i| Taylor::constant(x[i]));
    for i in 0..d {
        xs[i].c[1] = vel[i];
        xs[i].c[2] = acc[i] * 0.5;
    }
    bar.h(&xs).c
}

/// [`crate::lie()`] by the closed form (module docs), `None` where it does not apply.
#[inline]
pub(crate) fn lie<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    r: usize,
    margin: f64,
) -> Option<Result<Lie<M>>>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let d = applies(sys, bar, r)?;
    let kin = sys.position_kinematics(x)?;
    if let Some(q) = bar.quadric().filter(|q| q.dim == d) {
        return Some(Lie::zeros(r).and_then(|mut lie| {
            let (w, qw, g) = gradient(&q, x, d);
            let v = &kin.velocity;
            let qv = mat_vec(&q, v, d);
            let mut h = q.k;
            for i in 0..d {
                h += w[i] * qw[i] + q.g[i] * w[i];
            }
            lie.eta[0] = h - margin;
            lie.eta[1] = dot(&g, v, d);
            lie.lf_r = 2.0 * dot(v, &qv, d) + dot(&g, &kin.drift, d);
            for j in 0..M {
                lie.lg[j] = (0..d).map(|i| g[i] * kin.input[i][j]).sum();
            }
            finite_lie(lie, 2)
        }));
    }
    let xd: [Dual<f64, M>; N] = std::array::from_fn(|i| Dual::constant(x[i]));
    let vel = kin.velocity.map(Dual::constant);
    let acc: [Dual<f64, M>; MAX_POSITION_DIM] =
        std::array::from_fn(|i| Dual::new(kin.drift[i], kin.input[i]));
    let c = path_coeffs(bar, &xd, &vel, &acc, d);
    Some(Lie::zeros(r).and_then(|mut lie| {
        lie.eta[0] = c[0].re - margin;
        lie.eta[1] = c[1].re;
        lie.lf_r = 2.0 * c[2].re;
        lie.lg = c[2].eps.map(|e| 2.0 * e);
        finite_lie(lie, 2)
    }))
}

/// [`crate::lie_vjp_x`] by the closed form (module docs), `None` where it does not apply.
#[inline]
pub(crate) fn lie_vjp_x<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    lie_bar: &Lie<M>,
) -> Option<[f64; N]>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let d = applies(sys, bar, lie_bar.order())?;
    let xd: [Dual<f64, N>; N] = seed(x);
    let kin = sys.position_kinematics(&xd)?;
    if let Some(q) = bar.quadric().filter(|q| q.dim == d) {
        return Some(quadric_vjp_x(&q, x, &kin, lie_bar, d));
    }
    let pass = |u: [f64; M]| {
        let acc: [Dual<f64, N>; MAX_POSITION_DIM] = std::array::from_fn(|i| {
            let mut a = kin.drift[i];
            for (b, uj) in kin.input[i].iter().zip(u) {
                a += *b * uj;
            }
            a
        });
        path_coeffs(bar, &xd, &kin.velocity, &acc, d)
    };
    Some(match u_passes(lie_bar) {
        UPasses::One(u, w) => vjp_combine(&lie_bar.eta, 2, &[(pass(u), w)]),
        UPasses::Two(lg) => vjp_combine(
            &lie_bar.eta,
            2,
            &[(pass(lg), 1.0), (pass([0.0; M]), lie_bar.lf_r - 1.0)],
        ),
    })
}

#[inline]
fn dot<const D: usize>(a: &[f64; D], b: &[f64; D], d: usize) -> f64 {
    let mut acc = 0.0;
    for i in 0..d {
        acc += a[i] * b[i];
    }
    acc
}

/// `Q a` in the leading `d x d` block.
#[inline]
fn mat_vec(q: &Quadric, a: &[f64; MAX_POSITION_DIM], d: usize) -> [f64; MAX_POSITION_DIM] {
    let mut out = [0.0; MAX_POSITION_DIM];
    for i in 0..d {
        for j in 0..d {
            out[i] += q.q[i][j] * a[j];
        }
    }
    out
}

/// `w = p - c`, `Q w` and `G = grad h = 2 Q w + g` at the position of `x`.
#[inline]
fn gradient<const N: usize>(
    q: &Quadric,
    x: &[f64; N],
    d: usize,
) -> (
    [f64; MAX_POSITION_DIM],
    [f64; MAX_POSITION_DIM],
    [f64; MAX_POSITION_DIM],
) {
    let mut w = [0.0; MAX_POSITION_DIM];
    for i in 0..d {
        w[i] = x[i] - q.c[i];
    }
    let qw = mat_vec(q, &w, d);
    let mut g = [0.0; MAX_POSITION_DIM];
    for i in 0..d {
        g[i] = 2.0 * qw[i] + q.g[i];
    }
    (w, qw, g)
}

/// The state VJP on a quadric (module docs). Inlined so that the quadric is read where
/// the barrier holds it (a call takes a fresh copy and stalls on reading it back).
#[inline(always)]
fn quadric_vjp_x<const N: usize, const M: usize>(
    q: &Quadric,
    x: &[f64; N],
    kin: &PositionKinematics<Dual<f64, N>, M>,
    bar: &Lie<M>,
    d: usize,
) -> [f64; N] {
    let (_, _, g) = gradient(q, x, d);
    let v = kin.velocity.map(|e| e.re);
    let mut z = [0.0; MAX_POSITION_DIM];
    for i in 0..d {
        z[i] = bar.eta[1] * v[i] + bar.lf_r * kin.drift[i].re;
        for j in 0..M {
            z[i] += kin.input[i][j].re * bar.lg[j];
        }
    }
    let qz = mat_vec(q, &z, d);
    let qv = mat_vec(q, &v, d);
    let mut out = [0.0; N];
    for i in 0..d {
        out[i] = bar.eta[0] * g[i] + 2.0 * qz[i];
    }
    for i in 0..d {
        let dv = bar.eta[1] * g[i] + 4.0 * bar.lf_r * qv[i];
        let da = bar.lf_r * g[i];
        for (o, (ev, ea)) in out
            .iter_mut()
            .zip(kin.velocity[i].eps.iter().zip(&kin.drift[i].eps))
        {
            *o += dv * ev + da * ea;
        }
        for j in 0..M {
            let db = g[i] * bar.lg[j];
            for (o, e) in out.iter_mut().zip(&kin.input[i][j].eps) {
                *o += db * e;
            }
        }
    }
    out
}
