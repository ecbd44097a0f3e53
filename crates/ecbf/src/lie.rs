//! Lie derivatives of a barrier along a system, to the relative degree `r`, and their
//! vector-Jacobian products in the state and in the barrier's parameters.
//!
//! For `x' = f(x) + g(x) u` and a barrier `h` of relative degree `r` (the input first
//! appears in the `r`-th time derivative), the ECBF needs
//!
//! ```text
//! eta(x) = [h, L_f h, ..., L_f^(r-1) h],   L_f^r h(x),   L_g L_f^(r-1) h(x) in R^M,
//! h^(r) = L_f^r h + L_g L_f^(r-1) h . u.
//! ```
//!
//! **Generic path (any system, any barrier, `r <= MAX_GENERIC_ORDER`).** Hold `u` constant
//! and expand the trajectory `x(t)` of `x' = f(x) + g(x) u` from `x` as a Taylor series:
//! `x_{k+1} = [f(x(t)) + g(x(t)) u]_k / (k + 1)`, one vector-field evaluation on truncated
//! series ([`dynamics::ad::Taylor`]) per coefficient (the first, `x_1 = f(x) + g(x) u`,
//! in plain arithmetic: it needs the field at the point only). Then `h(x(t)) = sum_k c_k t^k` with
//! `h^(k) = k! c_k`. For `k < r`, `c_k` does not depend on `u` (that is the relative degree;
//! it is checked: an input dependence below order `r` is [`Error::RelativeDegree`]), so
//! `eta_k = k! c_k`, and `c_r` is affine in `u`: evaluating with `u` as dual variables at
//! `u = 0` gives `L_f^r h = r! c_r(0)` and `L_g L_f^(r-1) h = r! dc_r/du` in one pass.
//!
//! VJP in `x` (what back-propagation through time needs): with the cotangent
//! `(eta_bar, lf_bar, lg_bar)`, the scalar
//! `s = sum_k eta_bar_k eta_k + lf_bar L_f^r h + lg_bar . L_g L_f^(r-1) h`
//! equals `sum_k eta_bar_k k! c_k + r! lf_bar c_r(u = lg_bar / lf_bar)` by the affinity
//! of `c_r` (when `lf_bar = 0`, two passes at `u = lg_bar` and `u = 0`), so one pass on
//! `N`-direction duals gives `ds/dx`. The VJP in the parameters `theta` seeds them instead,
//! one direction per pass.
//!
//! **Closed form on integrator chains.** For a [`Quadric`] barrier
//! `h(y) = w^T Q w + g^T w + k` (`w = y - c`) on the chain of order `r` (`w_0 = y - c`,
//! `w_j = y^(j)`), Leibniz' rule gives
//! `h^(k) = sum_{j=0..k} C(k, j) w_j^T Q w_{k-j} + g^T w_k` (plus `k` for `k = 0`),
//! `L_g L_f^(r-1) h = 2 Q w_0 + g` and `L_f^r h = sum_{j=1..r-1} C(r, j) w_j^T Q w_{r-j}`;
//! its state VJP uses `d h^(k) / d w_m = 2 C(k, m) Q w_{k-m}` (`+ g` for `m = k`). [`lie()`]
//! and [`lie_vjp_x`] take this path automatically (the system reports its chain order and
//! the barrier its quadric); it gives the generic path's numbers (tested) at a fraction of
//! the cost.
//!
//! **Closed form on position kinematics.** For a barrier on the position `p` of a system
//! whose position has relative degree 2 (`p' = v(x)`, `p'' = a_0(x) + B(x) u`,
//! [`System::position_kinematics`], e.g. the unicycle) and `r = 2`:
//! `L_f h = grad h . v`, `L_f^2 h = v^T H v + grad h . a_0`, `L_g L_f h = B^T grad h`, taken
//! as the Taylor coefficients of `h` along `p + t v + t^2/2 (a_0 + B u)` (one barrier
//! evaluation on series, no vector field on series), or for a [`Quadric`] in plain
//! arithmetic from `grad h = 2 Q (p - c) + g` and `H = 2 Q`, with the state VJP by hand
//! through `grad h`, `H` and the kinematics' Jacobian.
//! [`lie()`] and [`lie_vjp_x`] take it automatically; same numbers as the generic path up
//! to rounding (tested).
//!
//! **Cost** (criterion medians, `cargo bench -p ecbf -- lie/`, 2-core x86-64, idle): on the
//! planar double integrator with an ellipse the generic path takes 206 ns forward and
//! 355 ns for the VJP against 11.0 ns and 14.2 ns for the chain closed form (19x and 25x);
//! on the unicycle with an ellipse the position-kinematics closed form takes 19.3 ns and
//! 28.1 ns (the generic path: about 250 ns and 406 ns).
//!
//! Degenerate states: where `L_g L_f^(r-1) h = 0` the row does not depend on `u`; it is
//! returned as is (never a NaN), and the QP either satisfies it or reports infeasibility.

// Index loops over small fixed dimensions mirror the formulas (sums over k, j, a).
#![allow(clippy::needless_range_loop)]

use dynamics::ad::{Dual, Taylor};
use dynamics::{Scalar, System};

use crate::barrier::{Barrier, MAX_PARAMS, Quadric};
use crate::{Error, MAX_ORDER, Result};

/// Largest relative degree of the generic (Taylor-mode) path.
pub const MAX_GENERIC_ORDER: usize = 4;

/// Binomial coefficients `C(n, k)` for `n, k <= MAX_ORDER`.
pub(crate) const BINOM: [[f64; MAX_ORDER + 1]; MAX_ORDER + 1] = {
    let mut t = [[0.0; MAX_ORDER + 1]; MAX_ORDER + 1];
    let mut n = 0;
    while n <= MAX_ORDER {
        t[n][0] = 1.0;
        let mut k = 1;
        while k <= n {
            t[n][k] = t[n - 1][k - 1] + if k < n { t[n - 1][k] } else { 0.0 };
            k += 1;
        }
        n += 1;
    }
    t
};

const FACT: [f64; MAX_ORDER + 1] = {
    let mut f = [1.0; MAX_ORDER + 1];
    let mut k = 1;
    while k <= MAX_ORDER {
        f[k] = f[k - 1] * k as f64;
        k += 1;
    }
    f
};

/// Lie derivatives of a barrier at one state (also used as their cotangent in a backward
/// pass). Entries `eta[order..]` are zero and ignored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lie<const M: usize> {
    order: usize,
    /// `eta = [h, h', ..., h^(r-1)]` in `eta[..r]`.
    pub eta: [f64; MAX_ORDER],
    /// `L_f^r h`.
    pub lf_r: f64,
    /// `L_g L_f^(r-1) h`, one entry per input.
    pub lg: [f64; M],
}

impl<const M: usize> Lie<M> {
    /// All-zero Lie data of order `r` (a cotangent to fill in a backward pass).
    ///
    /// # Errors
    /// [`Error::InvalidOrder`] unless `1 <= r <= MAX_ORDER`.
    ///
    /// # Example
    /// ```
    /// let mut bar = ecbf::Lie::<2>::zeros(2)?;
    /// bar.eta[0] = 1.0; // d(loss)/dh
    /// assert_eq!(bar.eta(), &[1.0, 0.0]);
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    #[inline]
    pub fn zeros(r: usize) -> Result<Self> {
        crate::error::check_order(r)?;
        Ok(Self {
            order: r,
            eta: [0.0; MAX_ORDER],
            lf_r: 0.0,
            lg: [0.0; M],
        })
    }

    /// The order `r`.
    #[inline]
    pub fn order(&self) -> usize {
        self.order
    }

    /// `eta[..r]`.
    #[inline]
    pub fn eta(&self) -> &[f64] {
        &self.eta[..self.order]
    }

    /// `eta[..r]`, mutable.
    #[inline]
    pub fn eta_mut(&mut self) -> &mut [f64] {
        &mut self.eta[..self.order]
    }

    /// `h^(r) = L_f^r h + L_g L_f^(r-1) h . u`.
    #[inline]
    pub fn h_r(&self, u: &[f64; M]) -> f64 {
        let mut acc = self.lf_r;
        for (l, ui) in self.lg.iter().zip(u) {
            acc += l * ui;
        }
        acc
    }
}

/// The closed-form path applies: a chain of order `r` and a quadric on its position.
#[inline]
fn chain_quadric<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    r: usize,
) -> Result<Option<Quadric>>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    match (sys.chain_order(), bar.quadric()) {
        (Some(rc), Some(q)) => {
            if rc != r {
                return Err(Error::OrderMismatch {
                    barrier: r,
                    chain: rc,
                });
            }
            if q.dim != M {
                return Err(Error::DimMismatch {
                    barrier: q.dim,
                    system: M,
                });
            }
            Ok(Some(q))
        }
        _ => Ok(None),
    }
}

/// Checks the barrier's position dimension against the system's.
pub(crate) fn check_dims<Sys, B, const N: usize, const M: usize>(sys: &Sys, bar: &B) -> Result<()>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    match bar.position_dim() {
        Some(k) if k != sys.position_dim() => Err(Error::DimMismatch {
            barrier: k,
            system: sys.position_dim(),
        }),
        _ => Ok(()),
    }
}

/// A barrier on the position of a chain of order `rc` has relative degree `rc`; any other
/// `r` is [`Error::OrderMismatch`] (whatever the path that would compute it).
fn check_chain_order<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    r: usize,
) -> Result<()>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    match (sys.chain_order(), bar.position_dim()) {
        (Some(rc), Some(_)) if rc != r => Err(Error::OrderMismatch {
            barrier: r,
            chain: rc,
        }),
        _ => Ok(()),
    }
}

#[inline]
fn qv<const M: usize>(q: &Quadric, v: &[f64; M]) -> [f64; M] {
    std::array::from_fn(|i| {
        let mut acc = -0.0;
        for j in 0..M {
            acc += q.q[i][j] * v[j];
        }
        acc
    })
}

#[inline]
fn dot<const M: usize>(a: &[f64; M], b: &[f64; M]) -> f64 {
    // -0.0 is the additive identity (`0.0 + x` is not `x` for `x = -0.0`), so the first
    // add folds away; the sums here and in `qv` and `chain_lie` start there.
    let mut acc = -0.0;
    for i in 0..M {
        acc += a[i] * b[i];
    }
    acc
}

/// `w_m`: the `m`-th block of the chain's state, less the centre for `m = 0`
/// (`w_0 = y - c`), read from `x` where it is used. (Copied into an array first, the
/// blocks were stored in pieces and reloaded whole, which stalls on store forwarding.)
#[inline(always)]
fn block<const N: usize, const M: usize>(q: &Quadric, x: &[f64; N], m: usize) -> [f64; M] {
    std::array::from_fn(|a| if m == 0 { x[a] - q.c[a] } else { x[m * M + a] })
}

/// `Q w_m` for `m < r` on the chain (the blocks [`block`]).
#[inline(always)]
fn chain_qw<const N: usize, const M: usize>(q: &Quadric, x: &[f64; N]) -> [[f64; M]; MAX_ORDER] {
    let r = N / M;
    let mut qw = [[0.0; M]; MAX_ORDER];
    for m in 0..r {
        qw[m] = qv(q, &block(q, x, m));
    }
    qw
}

/// The quadratic part `w^T Q w` of `h` in the factored form `|S w|^2` of the [`Quadric`]
/// docs: next to a tip of a thin rotated
/// ellipse `w^T (Q w)` cancels terms of order `l_max / l_min`. (The derivatives `eta_k`,
/// `k >= 1`, have no such cancellation beyond what the rounding of `w` itself brings, and
/// keep `Q w_m`, which `L_g` needs anyway.)
#[inline(always)]
fn factored_value<const M: usize>(q: &Quadric, w: &[f64; M]) -> f64 {
    let mut acc = -0.0;
    for a in 0..M {
        let mut z = -0.0;
        for b in 0..M {
            z += q.s[a][b] * w[b];
        }
        acc += z * z;
    }
    acc
}

/// The chain Lie derivatives of `q` at `x`, and `h(x)` itself (`eta_0 + margin`, summed
/// without the margin, which `(h - margin) + margin` would lose next to the boundary).
#[inline(always)]
fn chain_lie<const N: usize, const M: usize>(
    q: &Quadric,
    x: &[f64; N],
    margin: f64,
) -> (Lie<M>, f64) {
    let r = N / M;
    let qw = chain_qw::<N, M>(q, x);
    let mut g = [0.0; M];
    g.copy_from_slice(&q.g[..M]);
    let mut lie = Lie {
        order: r,
        eta: [0.0; MAX_ORDER],
        lf_r: 0.0,
        lg: [0.0; M],
    };
    let w0: [f64; M] = block(q, x, 0);
    let quad = factored_value(q, &w0) + dot(&g, &w0);
    lie.eta[0] = quad;
    // Plain loops, not iterator sums: the sums' folds were left out of line.
    for k in 1..r {
        let mut acc = -0.0;
        for j in 0..=k {
            acc += BINOM[k][j] * dot(&block(q, x, j), &qw[k - j]);
        }
        lie.eta[k] = acc + dot(&g, &block(q, x, k));
    }
    lie.eta[0] += q.k - margin;
    let h = quad + q.k;
    let mut lf = -0.0;
    for j in 1..r {
        lf += BINOM[r][j] * dot(&block(q, x, j), &qw[r - j]);
    }
    lie.lf_r = lf;
    for a in 0..M {
        lie.lg[a] = 2.0 * qw[0][a] + g[a];
    }
    (lie, h)
}

#[inline]
fn chain_lie_vjp_x<const N: usize, const M: usize>(
    q: &Quadric,
    x: &[f64; N],
    bar: &Lie<M>,
) -> [f64; N] {
    let r = N / M;
    let qw = chain_qw::<N, M>(q, x);
    let ql = qv(q, &bar.lg);
    let mut x_bar = [0.0; N];
    for m in 0..r {
        let mut g = [-0.0; M];
        for k in m..r {
            let s = 2.0 * bar.eta[k] * BINOM[k][m];
            for a in 0..M {
                g[a] += s * qw[k - m][a];
            }
        }
        if m >= 1 {
            let s = 2.0 * bar.lf_r * BINOM[r][m];
            for a in 0..M {
                g[a] += s * qw[r - m][a];
            }
        }
        if m == 0 {
            for a in 0..M {
                g[a] += 2.0 * ql[a];
            }
        }
        for a in 0..M {
            x_bar[m * M + a] = g[a] + bar.eta[m] * q.g[a];
        }
    }
    x_bar
}

/// The Taylor coefficients `c_0..c_{K-1}` of `h(x(t))` along `x' = f(x) + g(x) u` with `u`
/// held, from `x` (module docs). `theta`: `Some` evaluates `h_param` with those parameters.
#[inline]
fn flow_coeffs<Sys, B, S, const N: usize, const M: usize, const K: usize>(
    sys: &Sys,
    bar: &B,
    x: &[S; N],
    u: &[S; M],
    theta: Option<&[S]>,
) -> [S; K]
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
    S: Scalar,
{
    // `from_fn`, not `map`: the closures of `map` on arrays of series do not inline.
    let mut xs: [Taylor<S, K>; N] = std::array::from_fn(|i| Taylor::constant(x[i]));
    let ut: [Taylor<S, K>; M] = std::array::from_fn(|j| Taylor::constant(u[j]));
    // x_1 = f(x) + g(x) u needs the field at the point only: plain arithmetic, not series.
    if K > 1 {
        let f0 = sys.vector_field(x, u);
        for i in 0..N {
            xs[i].c[1] = f0[i];
        }
    }
    for k in 1..K - 1 {
        let f = sys.vector_field(&xs, &ut);
        for i in 0..N {
            xs[i].c[k + 1] = f[i].c[k] / (k + 1) as f64;
        }
    }
    let h = match theta {
        Some(th) => {
            let tt: [Taylor<S, K>; MAX_PARAMS] = std::array::from_fn(|i| {
                Taylor::constant(th.get(i).copied().unwrap_or_else(S::zero))
            });
            bar.h_param(&xs, &tt[..th.len().min(MAX_PARAMS)])
        }
        None => bar.h(&xs),
    };
    h.c
}

fn generic_lie<Sys, B, const N: usize, const M: usize, const K: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    margin: f64,
) -> Result<Lie<M>>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let r = K - 1;
    let xd: [Dual<f64, M>; N] = std::array::from_fn(|i| Dual::constant(x[i]));
    let ud: [Dual<f64, M>; M] = std::array::from_fn(|j| Dual::variable(0.0, j));
    let c = flow_coeffs::<Sys, B, Dual<f64, M>, N, M, K>(sys, bar, &xd, &ud, None);
    let mut lie = Lie {
        order: r,
        eta: [0.0; MAX_ORDER],
        lf_r: FACT[r] * c[r].re,
        lg: c[r].eps.map(|e| FACT[r] * e),
    };
    let lg_scale: f64 = lie.lg.iter().map(|v| v.abs()).sum();
    for k in 0..r {
        lie.eta[k] = FACT[k] * c[k].re;
        let dep: f64 = c[k].eps.iter().map(|v| v.abs()).sum::<f64>() * FACT[k];
        if dep > 1e-10 * (lg_scale + lie.eta[k].abs()).max(f64::MIN_POSITIVE) {
            return Err(Error::RelativeDegree {
                barrier: bar.name(),
                r,
                order: k,
            });
        }
    }
    lie.eta[0] -= margin;
    finite_lie(lie, r)
}

/// `lie` (of order `r`, passed for loops of a length known at compile time) if every entry
/// is finite, else [`Error::NonFinite`].
#[inline]
pub(crate) fn finite_lie<const M: usize>(lie: Lie<M>, r: usize) -> Result<Lie<M>> {
    if !(lie.eta[..r].iter().all(|v| v.is_finite())
        && lie.lf_r.is_finite()
        && lie.lg.iter().all(|v| v.is_finite()))
    {
        return Err(Error::NonFinite {
            name: "Lie derivatives",
            index: 0,
            value: f64::NAN,
        });
    }
    Ok(lie)
}

/// How the input enters the VJP passes (module docs): one pass at `u = lg_bar / lf_bar`, or
/// two when `lf_bar` is (nearly) zero: `r! c_r(lg_bar)` with weight 1 and `r! c_r(0)` with
/// weight `lf_bar - 1` (`lf_bar c_r(0) + D_u c_r[lg_bar]` by the affinity of `c_r`).
#[derive(Clone, Copy)]
pub(crate) enum UPasses<const M: usize> {
    One([f64; M], f64),
    Two([f64; M]),
}

pub(crate) fn u_passes<const M: usize>(bar: &Lie<M>) -> UPasses<M> {
    let lg_max = bar.lg.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    if lg_max == 0.0 || bar.lf_r.abs() >= 1e-6 * lg_max {
        let u = if lg_max == 0.0 {
            [0.0; M]
        } else {
            bar.lg.map(|v| v / bar.lf_r)
        };
        UPasses::One(u, bar.lf_r)
    } else {
        UPasses::Two(bar.lg)
    }
}

/// `sum_k eta_bar_k k! dc_k + ...` for the gradient parts `G` (`N` or 1 directions) of one
/// or two passes.
pub(crate) fn vjp_combine<const D: usize, const K: usize>(
    bar: &[f64; MAX_ORDER],
    r: usize,
    passes: &[([Dual<f64, D>; K], f64)],
) -> [f64; D] {
    let mut out = [0.0; D];
    let c0 = &passes[0].0;
    for k in 0..r {
        let s = bar[k] * FACT[k];
        for (o, e) in out.iter_mut().zip(c0[k].eps) {
            *o += s * e;
        }
    }
    for (c, w) in passes {
        let s = w * FACT[r];
        for (o, e) in out.iter_mut().zip(c[r].eps) {
            *o += s * e;
        }
    }
    out
}

fn generic_vjp_x<Sys, B, const N: usize, const M: usize, const K: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    lie_bar: &Lie<M>,
) -> [f64; N]
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let r = K - 1;
    let xd: [Dual<f64, N>; N] = dynamics::ad::seed(x);
    let pass = |u: [f64; M]| {
        let ud = u.map(Dual::constant);
        flow_coeffs::<Sys, B, Dual<f64, N>, N, M, K>(sys, bar, &xd, &ud, None)
    };
    match u_passes(lie_bar) {
        UPasses::One(u, w) => vjp_combine(&lie_bar.eta, r, &[(pass(u), w)]),
        UPasses::Two(lg) => vjp_combine(
            &lie_bar.eta,
            r,
            &[(pass(lg), 1.0), (pass([0.0; M]), lie_bar.lf_r - 1.0)],
        ),
    }
}

fn generic_vjp_theta<Sys, B, const N: usize, const M: usize, const K: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    lie_bar: &Lie<M>,
    theta_bar: &mut [f64],
) where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let r = K - 1;
    let params = bar.params();
    let xd: [Dual<f64, 1>; N] = x.map(Dual::constant);
    for (i, tb) in theta_bar.iter_mut().enumerate().take(params.len()) {
        let th: [Dual<f64, 1>; MAX_PARAMS] = std::array::from_fn(|j| {
            let v = params.get(j).copied().unwrap_or(0.0);
            if j == i {
                Dual::variable(v, 0)
            } else {
                Dual::constant(v)
            }
        });
        let th = &th[..params.len()];
        let pass = |u: [f64; M]| {
            let ud = u.map(Dual::constant);
            flow_coeffs::<Sys, B, Dual<f64, 1>, N, M, K>(sys, bar, &xd, &ud, Some(th))
        };
        let g = match u_passes(lie_bar) {
            UPasses::One(u, w) => vjp_combine(&lie_bar.eta, r, &[(pass(u), w)]),
            UPasses::Two(lg) => vjp_combine(
                &lie_bar.eta,
                r,
                &[(pass(lg), 1.0), (pass([0.0; M]), lie_bar.lf_r - 1.0)],
            ),
        };
        *tb += g[0];
    }
}

macro_rules! dispatch_order {
    ($r:expr, $f:ident :: <$($t:ty),*> ($($arg:expr),*)) => {
        match $r {
            1 => Ok($f::<$($t,)* 2>($($arg),*)),
            2 => Ok($f::<$($t,)* 3>($($arg),*)),
            3 => Ok($f::<$($t,)* 4>($($arg),*)),
            4 => Ok($f::<$($t,)* 5>($($arg),*)),
            r => Err(Error::InvalidOrder { r, max: MAX_GENERIC_ORDER }),
        }
    };
}

/// The Lie derivatives of the barrier `bar - margin` (the margin lowers `eta[0]` only) of
/// relative degree `r` along `sys` at `x` (module docs for the method and the fast path).
///
/// # Errors
/// [`Error::InvalidOrder`] (`r` outside `1..=MAX_ORDER`, or above
/// [`MAX_GENERIC_ORDER`] off the closed-form path), [`Error::OrderMismatch`] (a chain of
/// another order), [`Error::DimMismatch`] (barrier and system positions differ),
/// [`Error::RelativeDegree`], [`Error::NonFinite`].
///
/// # Example
/// ```
/// use dynamics::DoubleIntegrator2D;
/// use ecbf::{Ellipse, lie};
/// let di = DoubleIntegrator2D::new(0.02)?;
/// // Circle of radius 0.5 at the origin; at y = (1, 0) moving with y' = (-1, 0):
/// // h = 3, h' = 2 w0^T Q w1 = -8, L_f^2 h = 2 y'^T Q y' = 8, L_g L_f h = 2 Q w0 = (8, 0).
/// let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0])?;
/// let l = lie(&di, &obs, &[1.0, 0.0, -1.0, 0.0], 2, 0.0)?;
/// assert_eq!(l.eta(), &[3.0, -8.0]);
/// assert_eq!((l.lf_r, l.lg), (8.0, [8.0, 0.0]));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn lie<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    r: usize,
    margin: f64,
) -> Result<Lie<M>>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    if let Some(q) = closed_form(sys, bar, r)? {
        return closed_lie(&q, x, margin).map(|(lie, _)| lie);
    }
    crate::error::check_finite("x", x)?;
    if let Some(lie) = crate::kinematic::lie(sys, bar, x, r, margin) {
        return lie;
    }
    dispatch_order!(r, generic_lie::<Sys, B, N, M>(sys, bar, x, margin))?
}

/// The chain closed form of `bar` on `sys` at order `r`, after every check [`lie()`] makes
/// that does not depend on the state: `Some(q)` iff [`lie()`] takes the closed form (an
/// integrator chain of order `r` and a quadric barrier on its position), so that a caller
/// holding the barrier fixed (the safety filter) validates once and then calls
/// [`closed_lie`] and [`closed_lie_vjp_x`] per step.
///
/// # Errors
/// Those of [`lie()`] that do not depend on `x`.
pub(crate) fn closed_form<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    r: usize,
) -> Result<Option<Quadric>>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    crate::error::check_order(r)?;
    check_dims(sys, bar)?;
    check_chain_order(sys, bar, r)?;
    chain_quadric(sys, bar, r)
}

/// [`lie()`] on the closed form `q` of [`closed_form`]: the same numbers and errors, and
/// `h(x)` of the quadric (for the sampled-data row, which would otherwise evaluate it
/// again).
#[inline(always)]
pub(crate) fn closed_lie<const N: usize, const M: usize>(
    q: &Quadric,
    x: &[f64; N],
    margin: f64,
) -> Result<(Lie<M>, f64)> {
    let (lie, h) = chain_lie::<N, M>(q, x, margin);
    if lie.eta.iter().all(|v| v.is_finite()) && lie.lf_r.is_finite() {
        Ok((lie, h))
    } else {
        crate::error::check_finite("x", x).and(Err(Error::NonFinite {
            name: "Lie derivatives",
            index: 0,
            value: f64::INFINITY,
        }))
    }
}

/// [`lie_vjp_x`] on the closed form `q` of [`closed_form`]: the same numbers, and the same
/// errors (a non-finite result reruns the checked path, which names the bad input).
#[inline]
pub(crate) fn closed_lie_vjp_x<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    q: &Quadric,
    x: &[f64; N],
    lie_bar: &Lie<M>,
) -> Result<[f64; N]>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let out = chain_lie_vjp_x::<N, M>(q, x, lie_bar);
    if out.iter().all(|v| v.is_finite()) {
        Ok(out)
    } else {
        lie_vjp_x(sys, bar, x, lie_bar)
    }
}

/// [`lie()`] for a barrier without a chain closed form whose state-independent checks
/// ([`closed_form`]) passed once: the position-kinematics closed form straight away where
/// it applies to finite `x` and gives finite numbers, [`lie()`] itself otherwise (the
/// generic path, or the checked path that names a bad input). The same numbers and errors.
#[inline]
pub(crate) fn prepared_lie<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    r: usize,
    margin: f64,
) -> Result<Lie<M>>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    if x.iter().all(|v| v.is_finite())
        && let Some(Ok(lie)) = crate::kinematic::lie(sys, bar, x, r, margin)
    {
        return Ok(lie);
    }
    lie(sys, bar, x, r, margin)
}

/// [`lie_vjp_x`] for a barrier prepared as in [`prepared_lie`]: the same numbers and errors.
#[inline]
pub(crate) fn prepared_lie_vjp_x<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    lie_bar: &Lie<M>,
) -> Result<[f64; N]>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let finite = x.iter().all(|v| v.is_finite())
        && lie_bar.eta[..lie_bar.order].iter().all(|v| v.is_finite())
        && lie_bar.lf_r.is_finite()
        && lie_bar.lg.iter().all(|v| v.is_finite());
    if finite
        && let Some(out) = crate::kinematic::lie_vjp_x(sys, bar, x, lie_bar)
        && out.iter().all(|v| v.is_finite())
    {
        return Ok(out);
    }
    lie_vjp_x(sys, bar, x, lie_bar)
}

/// The generic (Taylor-mode) Lie derivatives even where the closed form applies: the
/// reference the fast path is tested against.
///
/// # Errors
/// As [`lie()`], with `r <= MAX_GENERIC_ORDER`.
pub fn lie_generic<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    r: usize,
    margin: f64,
) -> Result<Lie<M>>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    crate::error::check_order(r)?;
    check_dims(sys, bar)?;
    check_chain_order(sys, bar, r)?;
    crate::error::check_finite("x", x)?;
    dispatch_order!(r, generic_lie::<Sys, B, N, M>(sys, bar, x, margin))?
}

fn check_bar<const M: usize>(lie_bar: &Lie<M>, r: usize) -> Result<()> {
    if lie_bar.order() != r {
        return Err(Error::LengthMismatch {
            name: "lie_bar.eta",
            expected: r,
            got: lie_bar.order(),
        });
    }
    crate::error::check_finite("lie_bar.eta", lie_bar.eta())?;
    crate::error::check_finite("lie_bar.lf_r", &[lie_bar.lf_r])?;
    crate::error::check_finite("lie_bar.lg", &lie_bar.lg)
}

/// Vector-Jacobian product of [`lie()`] in the state: `d<lie_bar, lie(x)>/dx` (the margin
/// does not matter).
///
/// # Errors
/// Those of [`lie()`], [`Error::LengthMismatch`] for a `lie_bar` of another order,
/// [`Error::NonFinite`] in `lie_bar`.
pub fn lie_vjp_x<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    lie_bar: &Lie<M>,
) -> Result<[f64; N]>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let r = lie_bar.order();
    check_bar(lie_bar, r)?;
    check_dims(sys, bar)?;
    check_chain_order(sys, bar, r)?;
    if let Some(q) = chain_quadric(sys, bar, r)? {
        let out = chain_lie_vjp_x::<N, M>(&q, x, lie_bar);
        // Finite inputs give a finite result unless it overflows; name the input if not.
        if !out.iter().all(|v| v.is_finite()) {
            crate::error::check_finite("x", x)?;
            crate::error::check_finite("Lie derivative gradient", &out)?;
        }
        return Ok(out);
    }
    crate::error::check_finite("x", x)?;
    if let Some(out) = crate::kinematic::lie_vjp_x(sys, bar, x, lie_bar) {
        return Ok(out);
    }
    dispatch_order!(r, generic_vjp_x::<Sys, B, N, M>(sys, bar, x, lie_bar))
}

/// [`lie_vjp_x`] by the generic path (the reference of the closed form).
///
/// # Errors
/// As [`lie_vjp_x`].
pub fn lie_vjp_x_generic<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    lie_bar: &Lie<M>,
) -> Result<[f64; N]>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let r = lie_bar.order();
    check_bar(lie_bar, r)?;
    check_dims(sys, bar)?;
    check_chain_order(sys, bar, r)?;
    crate::error::check_finite("x", x)?;
    dispatch_order!(r, generic_vjp_x::<Sys, B, N, M>(sys, bar, x, lie_bar))
}

/// Vector-Jacobian product of [`lie()`] in the barrier's parameters: **adds**
/// `d<lie_bar, lie(x; theta)>/dtheta` to `theta_bar` (length of [`Barrier::params`]).
/// One generic pass per parameter.
///
/// # Errors
/// Those of [`lie_vjp_x`], [`Error::LengthMismatch`] for `theta_bar`.
pub fn lie_vjp_theta<Sys, B, const N: usize, const M: usize>(
    sys: &Sys,
    bar: &B,
    x: &[f64; N],
    lie_bar: &Lie<M>,
    theta_bar: &mut [f64],
) -> Result<()>
where
    Sys: System<N, M> + ?Sized,
    B: Barrier<N> + ?Sized,
{
    let r = lie_bar.order();
    check_bar(lie_bar, r)?;
    check_dims(sys, bar)?;
    check_chain_order(sys, bar, r)?;
    crate::error::check_finite("x", x)?;
    crate::error::check_len("theta_bar", theta_bar, bar.params().len())?;
    dispatch_order!(
        r,
        generic_vjp_theta::<Sys, B, N, M>(sys, bar, x, lie_bar, theta_bar)
    )
}
