//! Performance controllers: the nominal input `u_perf = k(x)` that the safety filter
//! modifies as little as possible.
//!
//! A [`Controller`] is written over a generic [`Scalar`], so its vector-Jacobian product
//! (back-propagation through time needs `du_perf/dx`) comes from forward-mode AD by default.
//! Shipped:
//! * [`LinearFeedback`]: `u = u_ref - K (x - x_ref)`, e.g. the continuous-time LQR gain of
//!   a linear(ised) system (`lqr_feedback`, feature `lqr`);
//! * [`UnicycleGoal`]: a smooth go-to-goal law for the [`crate::Unicycle`], for which no
//!   linear feedback can stabilise a point (its linearisation is not controllable).

use crate::ad::{Scalar, seed};
use crate::error::check_finite;
use crate::{Error, Result};

/// A state-feedback law `u = k(x)` with `N` states and `M` inputs.
///
/// # Example
/// ```
/// use dynamics::{Controller, LinearFeedback};
/// // u = -[1, 2] (x - [1, 0])
/// let k = LinearFeedback::<2, 1>::new([[1.0, 2.0]], [1.0, 0.0], [0.0])?;
/// assert_eq!(k.control(&[0.0, 1.0]), [-1.0]);
/// assert_eq!(k.control_vjp(&[0.0, 1.0], &[1.0]), [-1.0, -2.0]);
/// # Ok::<(), dynamics::Error>(())
/// ```
pub trait Controller<const N: usize, const M: usize>: Send + Sync {
    /// The control `k(x)`.
    fn control<S: Scalar>(&self, x: &[S; N]) -> [S; M];

    /// `(dk/dx)^T u_bar`. Default: one evaluation on `N`-direction duals.
    #[inline]
    fn control_vjp(&self, x: &[f64; N], u_bar: &[f64; M]) -> [f64; N] {
        let u = self.control(&seed(x));
        let mut x_bar = [0.0; N];
        for (ui, ub) in u.iter().zip(u_bar) {
            for (xb, e) in x_bar.iter_mut().zip(ui.eps) {
                *xb += e * ub;
            }
        }
        x_bar
    }
}

/// `u = u_ref - K (x - x_ref)` with the gain `K` (`M x N`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearFeedback<const N: usize, const M: usize> {
    gain: [[f64; N]; M],
    x_ref: [f64; N],
    u_ref: [f64; M],
}

impl<const N: usize, const M: usize> LinearFeedback<N, M> {
    /// The law with gain `gain` (row `i` for input `i`) around `(x_ref, u_ref)`.
    ///
    /// # Errors
    /// [`Error::NonFinite`] in any entry.
    pub fn new(gain: [[f64; N]; M], x_ref: [f64; N], u_ref: [f64; M]) -> Result<Self> {
        check_finite("gain", gain.as_flattened())?;
        check_finite("x_ref", &x_ref)?;
        check_finite("u_ref", &u_ref)?;
        Ok(Self { gain, x_ref, u_ref })
    }

    /// The gain `K`.
    pub fn gain(&self) -> &[[f64; N]; M] {
        &self.gain
    }

    /// The reference state.
    pub fn x_ref(&self) -> &[f64; N] {
        &self.x_ref
    }
}

impl<const N: usize, const M: usize> Controller<N, M> for LinearFeedback<N, M> {
    #[inline]
    fn control<S: Scalar>(&self, x: &[S; N]) -> [S; M] {
        // A plain loop over the outputs: a `from_fn` closure was not inlined into the
        // rollout's step.
        let mut u = [S::zero(); M];
        for (i, ui) in u.iter_mut().enumerate() {
            // -0.0, the additive identity: the first add folds away.
            let mut acc = S::from_f64(-0.0);
            for ((xk, rk), gk) in x.iter().zip(&self.x_ref).zip(&self.gain[i]) {
                acc += (*xk - *rk) * *gk;
            }
            *ui = -acc + self.u_ref[i];
        }
        u
    }

    /// `-K^T u_bar`.
    #[inline]
    fn control_vjp(&self, _x: &[f64; N], u_bar: &[f64; M]) -> [f64; N] {
        // From -0.0 the first subtraction is a negation.
        let mut x_bar = [-0.0; N];
        for (row, ub) in self.gain.iter().zip(u_bar) {
            for (xb, k) in x_bar.iter_mut().zip(row) {
                *xb -= k * ub;
            }
        }
        x_bar
    }
}

/// Gains of [`UnicycleGoal`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleGains {
    /// Speed gain `k_v` (1/s): the desired speed is `k_v` times the distance ahead.
    pub k_v: f64,
    /// Speed tracking gain `k_a` (1/s).
    pub k_a: f64,
    /// Heading gain `k_omega` (1/s).
    pub k_omega: f64,
    /// Speed limit `v_max` of the desired speed (m/s).
    pub v_max: f64,
    /// Smoothing distance `rho` of the heading law (m).
    pub rho: f64,
}

impl Default for UnicycleGains {
    fn default() -> Self {
        Self {
            k_v: 1.0,
            k_a: 2.0,
            k_omega: 3.0,
            v_max: 1.5,
            rho: 0.1,
        }
    }
}

/// A smooth go-to-goal law for the unicycle `x = [px, py, theta, v]`, `u = [a, omega]`.
/// With `e = goal - p`, the heading `t = (cos theta, sin theta)`:
///
/// ```text
/// v_des = v_max tanh(k_v (e . t) / v_max)        (signed: backs up to a goal behind)
/// a     = k_a (v_des - v)
/// omega = k_omega (t x e) / sqrt(|e|^2 + rho^2)   (t x e = |e| sin(angle to the goal))
/// ```
///
/// Every term is smooth (`rho > 0`), so BPTT through it is exact; at the goal `u = -k_a v`
/// brings the unicycle to rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleGoal {
    goal: [f64; 2],
    gains: UnicycleGains,
}

impl UnicycleGoal {
    /// The law driving to `goal` with `gains`.
    ///
    /// # Errors
    /// [`Error::NonFinite`] for a non-finite goal, [`Error::InvalidParameter`] unless every
    /// gain is finite and positive.
    ///
    /// # Example
    /// ```
    /// use dynamics::{Controller, UnicycleGains, UnicycleGoal};
    /// let k = UnicycleGoal::new([1.0, 0.0], UnicycleGains::default())?;
    /// // At rest at the origin facing the goal: accelerate, no turn.
    /// let u = k.control(&[0.0, 0.0, 0.0, 0.0]);
    /// assert!(u[0] > 0.0 && u[1] == 0.0);
    /// # Ok::<(), dynamics::Error>(())
    /// ```
    pub fn new(goal: [f64; 2], gains: UnicycleGains) -> Result<Self> {
        check_finite("goal", &goal)?;
        for (name, value) in [
            ("k_v", gains.k_v),
            ("k_a", gains.k_a),
            ("k_omega", gains.k_omega),
            ("v_max", gains.v_max),
            ("rho", gains.rho),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(Error::InvalidParameter {
                    name,
                    value,
                    reason: "unicycle controller gains must be finite and positive",
                });
            }
        }
        Ok(Self { goal, gains })
    }

    /// The goal position.
    pub fn goal(&self) -> [f64; 2] {
        self.goal
    }
}

impl Controller<4, 2> for UnicycleGoal {
    #[inline]
    fn control<S: Scalar>(&self, x: &[S; 4]) -> [S; 2] {
        let g = &self.gains;
        let ex = -x[0] + self.goal[0];
        let ey = -x[1] + self.goal[1];
        let (s, c) = x[2].sin_cos();
        let along = ex * c + ey * s;
        let cross = ey * c - ex * s;
        let v_des = (along * (g.k_v / g.v_max)).tanh() * g.v_max;
        let a = (v_des - x[3]) * g.k_a;
        let dist = (ex * ex + ey * ey + g.rho * g.rho).sqrt();
        let omega = cross / dist * g.k_omega;
        [a, omega]
    }

    /// The reverse sweep through the law by hand (module docs of [`UnicycleGoal`] for the
    /// formula; tested against the AD default and central differences). The derivative of
    /// `tanh` is `sech^2 z = 4 q / (1 + q)^2` with `q = exp(-2 |z|)`: one `exp` rather than a
    /// second `tanh`, and no cancellation where `tanh z` is near `+-1`.
    #[inline]
    fn control_vjp(&self, x: &[f64; 4], u_bar: &[f64; 2]) -> [f64; 4] {
        let g = &self.gains;
        let ex = -x[0] + self.goal[0];
        let ey = -x[1] + self.goal[1];
        let (s, c) = x[2].sin_cos();
        let along = ex * c + ey * s;
        let cross = ey * c - ex * s;
        let z = along * (g.k_v / g.v_max);
        let q = (-2.0 * z.abs()).exp();
        let sech2 = 4.0 * q / ((1.0 + q) * (1.0 + q));
        // One division, off the chain of products below.
        let inv_dist = 1.0 / (ex * ex + ey * ey + g.rho * g.rho).sqrt();
        // a = k_a (v_max tanh z - v), omega = k_omega cross / dist.
        let along_bar = u_bar[0] * g.k_a * g.v_max * sech2 * (g.k_v / g.v_max);
        let cross_bar = u_bar[1] * g.k_omega * inv_dist;
        let dist_bar = -cross_bar * cross * inv_dist;
        let ex_bar = along_bar * c - cross_bar * s + dist_bar * ex * inv_dist;
        let ey_bar = along_bar * s + cross_bar * c + dist_bar * ey * inv_dist;
        let c_bar = along_bar * ex + cross_bar * ey;
        let s_bar = along_bar * ey - cross_bar * ex;
        [-ex_bar, -ey_bar, s_bar * c - c_bar * s, -u_bar[0] * g.k_a]
    }
}
