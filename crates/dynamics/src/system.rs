//! The system abstraction: a sampled control-affine system `x' = f(x) + g(x) u`,
//! `x in R^N`, `u in R^M`, whose input is held constant over each sampling period `dt`
//! (zero-order hold).
//!
//! A [`System`] is written once over a generic [`Scalar`]: [`System::drift`] (`f`) and
//! [`System::input_matrix`] (`g`, row `i` = `[g_i1, ..., g_iM]`). Everything a
//! differentiable rollout needs follows from those two functions by forward-mode AD:
//!
//! * the discrete step `x_{t+1} = F(x_t, u_t)` ([`System::step`]): by default the classical
//!   fourth-order Runge-Kutta method with [`System::substeps`] equal substeps
//!   `h = dt / substeps` of the held input (each substep
//!   `k_1 = phi(x)`, `k_2 = phi(x + h/2 k_1)`, `k_3 = phi(x + h/2 k_2)`,
//!   `k_4 = phi(x + h k_3)`, `x+ = x + h/6 (k_1 + 2 k_2 + 2 k_3 + k_4)` with
//!   `phi(x) = f(x) + g(x) u`); systems with an exact discretisation (the integrator chain)
//!   override it;
//! * its exact adjoint ([`System::step_vjp`]): the reverse sweep through the RK4 stages
//!   (recomputed from `x_t`), with the stage Jacobians from one dual evaluation each
//!   ([`System::vector_field_vjp`]), so it is the exact derivative of the discrete map that
//!   the forward computes, not of the continuous flow;
//! * the state inside a step ([`System::state_at`]), for the intersample safety audit.
//!
//! Conventions: the *position* is the first [`System::position_dim`] entries of the state
//! (barriers on positions read them there); [`System::chain_order`] is `Some(r)` exactly for
//! chains of integrators in block order `x = [y, y', ..., y^(r-1)]`, `u = y^(r)`, which lets
//! barrier code use closed-form fast paths. [`System::position_kinematics`] is `Some`
//! exactly for systems whose position has relative degree 2 (the input first enters `p''`):
//! `p' = v(x)` without the input and `p'' = a_0(x) + B(x) u`, which gives closed forms of
//! the Lie derivatives of barriers on the position.

use crate::ad::{Scalar, seed};

/// Most RK4 substeps per sampling period that [`rk4_step_vjp`] (and every default
/// [`System::step_vjp`]) supports; constructors of systems refuse more.
pub const MAX_SUBSTEPS: usize = 64;

/// Largest position dimension of [`PositionKinematics`].
pub const MAX_POSITION_DIM: usize = 3;

/// The second-order kinematics of the position `p` (the first `d =`
/// [`System::position_dim`] state entries) at a state `x`, for a system on which `p` has
/// relative degree 2:
///
/// ```text
/// p' = v(x)                  (no input),
/// p'' = a_0(x) + B(x) u      (a_0 = (dv/dx) f(x),  B = (dv/dx) g(x)).
/// ```
///
/// Entries past `d` are zero. Evaluated on any [`Scalar`], so its derivatives in `x` come by
/// forward-mode AD like every other model function.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionKinematics<S, const M: usize> {
    /// The velocity `v(x) = p'`.
    pub velocity: [S; MAX_POSITION_DIM],
    /// The input-free acceleration `a_0(x)`.
    pub drift: [S; MAX_POSITION_DIM],
    /// The input matrix of the acceleration `B(x)`, row `i` = `[dp_i''/du_1, ...]`.
    pub input: [[S; M]; MAX_POSITION_DIM],
}

/// A sampled control-affine system `x' = f(x) + g(x) u` with `N` states and `M` inputs
/// (module docs for the conventions).
///
/// Implement [`drift`](Self::drift), [`input_matrix`](Self::input_matrix), [`dt`](Self::dt)
/// and [`position_dim`](Self::position_dim); the rest has exact generic defaults.
/// Hot-path methods take fixed-size arrays, never allocate and never fail: validate
/// parameters in the constructor and states at the boundary ([`check_state`]).
///
/// # Example
/// ```
/// use dynamics::System;
/// use dynamics::ad::Scalar;
/// /// A damped point on a line: x = [p, v], v' = -c v + u.
/// struct Damped { c: f64, dt: f64 }
/// impl System<2, 1> for Damped {
///     fn drift<S: Scalar>(&self, x: &[S; 2]) -> [S; 2] { [x[1], -x[1] * self.c] }
///     fn input_matrix<S: Scalar>(&self, _x: &[S; 2]) -> [[S; 1]; 2] {
///         [[S::zero()], [S::one()]]
///     }
///     fn dt(&self) -> f64 { self.dt }
///     fn position_dim(&self) -> usize { 1 }
/// }
/// let sys = Damped { c: 0.5, dt: 0.1 };
/// let x1 = sys.step(&[0.0, 1.0], &[0.0]);
/// // v(t) = e^{-c t}: RK4 is accurate to O(dt^5) per step.
/// assert!((x1[1] - (-0.05_f64).exp()).abs() < 1e-8);
/// ```
pub trait System<const N: usize, const M: usize>: Send + Sync {
    /// The drift `f(x)`.
    fn drift<S: Scalar>(&self, x: &[S; N]) -> [S; N];

    /// The input matrix `g(x)`, row `i` = `[g_i1, ..., g_iM]`.
    fn input_matrix<S: Scalar>(&self, x: &[S; N]) -> [[S; M]; N];

    /// The sampling period `dt` (the input is held over it).
    fn dt(&self) -> f64;

    /// Number of leading state entries that form the position (what barriers on
    /// positions read).
    fn position_dim(&self) -> usize;

    /// `Some(r)` iff the system is the chain of integrators of order `r` in block order
    /// (`x = [y, ..., y^(r-1)]`, `u = y^(r)`, blocks of `M` entries); enables closed forms.
    fn chain_order(&self) -> Option<usize> {
        None
    }

    /// `Some` iff the position has relative degree 2, with its kinematics at `x`
    /// ([`PositionKinematics`]; `position_dim() <= MAX_POSITION_DIM`). It must agree with
    /// [`drift`](Self::drift) and [`input_matrix`](Self::input_matrix) (test it against
    /// them); barrier code then computes the Lie derivatives of barriers on the position in
    /// closed form. Default `None`.
    #[inline]
    fn position_kinematics<S: Scalar>(&self, _x: &[S; N]) -> Option<PositionKinematics<S, M>> {
        None
    }

    /// RK4 substeps per sampling period used by the default [`step`](Self::step).
    fn substeps(&self) -> usize {
        1
    }

    /// The vector field `f(x) + g(x) u`.
    #[inline]
    fn vector_field<S: Scalar>(&self, x: &[S; N], u: &[S; M]) -> [S; N] {
        let f = self.drift(x);
        let g = self.input_matrix(x);
        std::array::from_fn(|i| {
            let mut acc = f[i];
            for (gij, uj) in g[i].iter().zip(u) {
                acc += *gij * *uj;
            }
            acc
        })
    }

    /// Vector-Jacobian product of the vector field: `(J_x^T v, g(x)^T v)` with
    /// `J_x = d(f + g u)/dx`. Default: [`vector_field_vjp_ad`] (one evaluation on
    /// `N`-direction duals); override only with a hand-written form that is measured to be
    /// faster and tested against the default.
    #[inline]
    fn vector_field_vjp(&self, x: &[f64; N], u: &[f64; M], v: &[f64; N]) -> ([f64; N], [f64; M]) {
        vector_field_vjp_ad(self, x, u, v)
    }

    /// One sampling period under the held input: `x_{t+1} = F(x_t, u_t)`.
    #[inline]
    fn step(&self, x: &[f64; N], u: &[f64; M]) -> [f64; N] {
        rk4(self, x, u, self.dt(), self.substeps())
    }

    /// The adjoint of [`step`](Self::step): `(dF/dx^T x_next_bar, dF/du^T x_next_bar)`.
    #[inline]
    fn step_vjp(&self, x: &[f64; N], u: &[f64; M], x_next_bar: &[f64; N]) -> ([f64; N], [f64; M]) {
        rk4_step_vjp(self, x, u, self.dt(), self.substeps(), x_next_bar)
    }

    /// The state a time `s` (`0 <= s <= dt`) into a step from `x` under the held `u`
    /// (`s = dt` agrees with [`step`](Self::step) up to the integration error; exact for
    /// the chain). Default: RK4 with `ceil(substeps * s / dt)` equal substeps.
    fn state_at(&self, x: &[f64; N], u: &[f64; M], s: f64) -> [f64; N] {
        if s <= 0.0 {
            return *x;
        }
        // `s / dt` first: it is exactly 1 at `s = dt`, so the end of the step takes the
        // step's own substeps (`substeps * dt / dt` can round above `substeps`).
        let k = ((self.substeps() as f64) * (s / self.dt())).ceil().max(1.0) as usize;
        rk4(self, x, u, s, k)
    }
}

/// Checks that a state has `N` entries and all are finite.
///
/// # Errors
/// [`crate::Error::LengthMismatch`], [`crate::Error::NonFinite`].
///
/// # Example
/// ```
/// let x = dynamics::check_state::<2>("x0", &[1.0, 2.0])?;
/// assert_eq!(x, [1.0, 2.0]);
/// assert!(dynamics::check_state::<2>("x0", &[1.0, f64::NAN]).is_err());
/// # Ok::<(), dynamics::Error>(())
/// ```
pub fn check_state<const N: usize>(name: &'static str, x: &[f64]) -> crate::Result<[f64; N]> {
    crate::error::check_len(name, x, N)?;
    crate::error::check_finite(name, x)?;
    let mut out = [0.0; N];
    out.copy_from_slice(x);
    Ok(out)
}

/// The vector-Jacobian product of `f(x) + g(x) u` by forward-mode AD: `f` and `g` are
/// evaluated once on `N`-direction duals seeded with the identity, which gives `J_x` and
/// `g(x)` together. The default of [`System::vector_field_vjp`].
#[inline]
pub fn vector_field_vjp_ad<Sys: System<N, M> + ?Sized, const N: usize, const M: usize>(
    sys: &Sys,
    x: &[f64; N],
    u: &[f64; M],
    v: &[f64; N],
) -> ([f64; N], [f64; M]) {
    let xd = seed(x);
    let fx = sys.drift(&xd);
    let gx = sys.input_matrix(&xd);
    let mut x_bar = [0.0; N];
    let mut u_bar = [0.0; M];
    for i in 0..N {
        let mut phi = fx[i];
        for j in 0..M {
            phi += gx[i][j] * u[j];
            u_bar[j] += gx[i][j].re * v[i];
        }
        for (xb, e) in x_bar.iter_mut().zip(phi.eps) {
            *xb += e * v[i];
        }
    }
    (x_bar, u_bar)
}

#[inline]
fn axpy<const N: usize>(x: &[f64; N], a: f64, k: &[f64; N]) -> [f64; N] {
    std::array::from_fn(|i| x[i] + a * k[i])
}

/// The four stage values of one RK4 substep of length `h` from `x`.
#[inline]
fn stages<Sys: System<N, M> + ?Sized, const N: usize, const M: usize>(
    sys: &Sys,
    x: &[f64; N],
    u: &[f64; M],
    h: f64,
) -> [[f64; N]; 4] {
    let k1 = sys.vector_field(x, u);
    let k2 = sys.vector_field(&axpy(x, 0.5 * h, &k1), u);
    let k3 = sys.vector_field(&axpy(x, 0.5 * h, &k2), u);
    let k4 = sys.vector_field(&axpy(x, h, &k3), u);
    [k1, k2, k3, k4]
}

/// `substeps` RK4 substeps of total length `t` from `x` under the held `u`.
#[inline]
pub fn rk4<Sys: System<N, M> + ?Sized, const N: usize, const M: usize>(
    sys: &Sys,
    x: &[f64; N],
    u: &[f64; M],
    t: f64,
    substeps: usize,
) -> [f64; N] {
    let h = t / substeps as f64;
    let mut x = *x;
    for _ in 0..substeps {
        let [k1, k2, k3, k4] = stages(sys, &x, u, h);
        for i in 0..N {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    x
}

/// The exact adjoint of [`rk4`] (`substeps <= MAX_SUBSTEPS`; more are clamped, which the
/// system constructors prevent): the stages are recomputed from `x`, then swept in
/// reverse.
pub fn rk4_step_vjp<Sys: System<N, M> + ?Sized, const N: usize, const M: usize>(
    sys: &Sys,
    x: &[f64; N],
    u: &[f64; M],
    t: f64,
    substeps: usize,
    x_next_bar: &[f64; N],
) -> ([f64; N], [f64; M]) {
    let substeps = substeps.clamp(1, MAX_SUBSTEPS);
    let h = t / substeps as f64;
    let mut starts = [[0.0; N]; MAX_SUBSTEPS];
    let mut xs = *x;
    for start in starts.iter_mut().take(substeps) {
        *start = xs;
        let [k1, k2, k3, k4] = stages(sys, &xs, u, h);
        for i in 0..N {
            xs[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    let mut x_bar = *x_next_bar;
    let mut u_bar = [0.0; M];
    for start in starts[..substeps].iter().rev() {
        let [k1, k2, k3, _] = stages(sys, start, u, h);
        // x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4): the stage cotangents.
        let kb4 = x_bar.map(|v| v * (h / 6.0));
        let mut kb3 = x_bar.map(|v| v * (h / 3.0));
        let mut kb2 = kb3;
        let mut kb1 = kb4;
        let mut xb = x_bar;
        // k4 = phi(x + h k3)
        let (xa, ua) = sys.vector_field_vjp(&axpy(start, h, &k3), u, &kb4);
        for i in 0..N {
            xb[i] += xa[i];
            kb3[i] += h * xa[i];
        }
        let mut add_u = |ua: [f64; M]| {
            for (a, b) in u_bar.iter_mut().zip(ua) {
                *a += b;
            }
        };
        add_u(ua);
        // k3 = phi(x + h/2 k2)
        let (xa, ua) = sys.vector_field_vjp(&axpy(start, 0.5 * h, &k2), u, &kb3);
        for i in 0..N {
            xb[i] += xa[i];
            kb2[i] += 0.5 * h * xa[i];
        }
        add_u(ua);
        // k2 = phi(x + h/2 k1)
        let (xa, ua) = sys.vector_field_vjp(&axpy(start, 0.5 * h, &k1), u, &kb2);
        for i in 0..N {
            xb[i] += xa[i];
            kb1[i] += 0.5 * h * xa[i];
        }
        add_u(ua);
        // k1 = phi(x)
        let (xa, ua) = sys.vector_field_vjp(start, u, &kb1);
        for i in 0..N {
            xb[i] += xa[i];
        }
        add_u(ua);
        x_bar = xb;
    }
    (x_bar, u_bar)
}
