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
//! Applies to relative degree `r = 2` and barriers with a position dimension equal to the
//! system's; it gives the generic path's numbers up to rounding (tested against it).

use dynamics::ad::{Dual, Taylor, seed};
use dynamics::{MAX_POSITION_DIM, Scalar, System};

use crate::Result;
use crate::barrier::Barrier;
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
        finite_lie(lie)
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
