//! Structured fast path for the ECBF-QP safety filter (Ma et al., ECC 2022, eq. (9) with
//! one slack per constraint, and its hard test-time form), optionally with actuator limits:
//!
//! ```text
//! slack mode (zeta > 0):  min_{u, delta} |u - u_perf|^2 + zeta |delta|^2
//!                         s.t. a_j . u + b_j + delta_j >= 0 (j < m),   u_min <= u <= u_max
//! hard mode:              min_u |u - u_perf|^2
//!                         s.t. a_j . u + b_j >= 0 (j < m),             u_min <= u <= u_max
//! ```
//!
//! with `u in R^d` (`d <= D_MAX`), `m <= M_MAX` ECBF rows, `a_j = L_g L_f^(r-1) h_j`,
//! `b_j = L_f^r h_j + K_alpha eta_j`. The limits ([`InputLimits`], set by
//! [`EcbfQp::with_limits`]) are optional, always hard (the slack never softens them) and
//! may be infinite (one-sided or absent on a coordinate); `u_min_i = u_max_i` fixes `u_i`.
//!
//! # The same QP in the generic form
//! In the form of [`crate::dense`] this is `z = [u; delta]`, `P = diag(2 I_d, 2 zeta I_m)`,
//! `q = [-2 u_perf; 0]`, the ECBF rows `-[a_j  e_j] z <= b_j` and the limit rows
//! `u_i <= u_max_i`, `-u_i <= -u_min_i` (finite ones only); hard mode has `z = u`,
//! `-a_j . u <= b_j`. The multipliers `lambda_j >= 0` of the ECBF rows and
//! `mu_lower, mu_upper >= 0` of the limits are the same in both forms, and stationarity
//! reads
//!
//! ```text
//! u = u_perf + (A^T lambda + mu_lower - mu_upper) / 2,     delta = lambda / (2 zeta).
//! ```
//!
//! # Forward (exact)
//! * `m = 1`, no limits: `lambda = -r / (|a|^2 / 2 + 1 / (2 zeta))` (slack) or
//!   `-2 r / |a|^2` (hard) if `r = a . u_perf + b < 0`, else `lambda = 0`, `u = u_perf`.
//! * `m = 1` with limits: for a fixed `lambda >= 0` the minimiser over the box is
//!   `u(lambda) = clip(u_perf + lambda a / 2, u_min, u_max)`, and the row value
//!   `g(lambda) = a . u(lambda) + b + lambda / (2 zeta)` (no last term in hard mode) is
//!   non-decreasing and piecewise linear with at most `2 d` breakpoints (where a coordinate
//!   enters or leaves its interval). `lambda = 0` if `g(0) >= 0`, else the root of `g`:
//!   `g` is evaluated at every breakpoint, which brackets the root in one linear piece,
//!   where the free coordinates `F` are fixed and
//!   `lambda = -(b + sum_{i not in F} a_i c_i + sum_{i in F} a_i u_perf_i) /
//!   (sum_{i in F} a_i^2 / 2 + 1 / (2 zeta))` exactly (`c_i` the clipped values). Hard mode
//!   is infeasible iff `g(lambda) < 0` as `lambda -> infinity`, i.e.
//!   `b + max_{u in box} a . u < 0`.
//! * slack mode, `m >= 2`, no limits: the dual is the linear complementarity problem
//!   `w = M lambda + r >= 0`, `lambda >= 0`, `lambda^T w = 0`, `M = 1/2 A A^T + I / (2 zeta)`
//!   positive definite, `r = A u_perf + b` (`w_j` is the value of row `j`), solved exactly
//!   by Murty's least-index principal pivoting from the warm-start set (Goldfarb-Idnani on
//!   the dual is the fallback should rounding ever make it cycle).
//! * hard mode `m >= 2`, and every problem with limits and `m >= 2`: Goldfarb-Idnani
//!   ([`crate::dense`]'s method) on `z = u` (hard) or `z = [u; delta]` (slack) with the
//!   limit rows.
//!
//! Rows are normalised by powers of two internally (exact), so a row multiplied by any
//! `c > 0` gives the same `u` and the multiplier `lambda_j / c`, as in the dense path.
//!
//! # Active set, status, never silently wrong
//! Rows and limits are classified by the combined test of [`Settings::active_tol`] with
//! the dense form's quantities (`M_jj = |a_j|^2 / 2 + 1 / (2 zeta)` for an ECBF row, `1/2`
//! for a limit), so [`EcbfSolution::active`], [`EcbfSolution::active_bounds`] and
//! [`EcbfSolution::status`] equal the dense path's. The returned solution is checked
//! against every row and limit (relative violation at most `active_tol`, else
//! [`QpError::Inaccurate`]).
//!
//! # Infeasibility (hard mode)
//! [`QpError::Infeasible`] with [`Infeasibility::EcbfRows`]: the ECBF rows of a Farkas
//! certificate and whether the limits take part (a limit is never reported as a row);
//! the caller then falls back to slack mode. With limits, slack mode is always feasible.
//!
//! # Backward (the KKT adjoint of [`crate::dense`] on the active set, specialised)
//! Let `S` be the active ECBF rows, `B` the coordinates at an active limit and `F` the
//! others. The limit rows give `d_u_i = 0` for `i in B`, so the ECBF rows act on `F`
//! only: slack mode solves
//! `(1/2 A_SF A_SF^T + I / (2 zeta)) d_lam = 1/2 A_SF u_bar_F + delta_bar_S / (2 zeta)`,
//! `d_u_F = 1/2 (A_SF^T d_lam - u_bar_F)`; hard mode uses the generic rank-safe adjoint with
//! `P = 2 I` on the limit rows followed by the ECBF rows. Then
//!
//! ```text
//! u_perf_bar = -2 d_u,   a_bar_j = -(d_lam_j u + lambda_j d_u),   b_bar_j = -d_lam_j  (j in S)
//! u_max_bar_i = u_min_bar_i = u_bar_i - sum_{j in S} a_ji d_lam_j    (i in B, its active side)
//! ```
//!
//! and zero for inactive rows and limits.
//!
//! **Conventions at degenerate points** (those of [`crate::dense`]): a weakly active row
//! or limit (multiplier and residual both zero within `active_tol`) is treated as
//! inactive, so the gradient is the one-sided derivative for perturbations that loosen it.
//! With `u_min_i = u_max_i` the side without multiplier is weakly active (the status is
//! [`Status::Degenerate`]) and only the side with the multiplier gets a gradient. In hard
//! mode a row that depends on the active limits and the rows before it (by decreasing
//! force `lambda_j max_i |a_ji|`, ties by index) is dropped and its multiplier transferred,
//! as in the dense backward.
//!
//! Nothing here allocates: all scratch lives in stack arrays sized for the actual number
//! of rows (buckets of 2, 4, 8, 16, 32), and a one-row solve touches no 32-entry array.

mod backward;
mod forward;
mod stack;
mod types;

pub use types::{ActiveBounds, ActiveSet, EcbfGrads, EcbfSolution, InputLimits, Slacks};

#[cfg(doc)]
use crate::dense::Status;
#[cfg(doc)]
use crate::error::Infeasibility;
use crate::error::{QpError, Result};
use crate::settings::Settings;

/// Largest input dimension `d` of [`EcbfQp`].
pub const D_MAX: usize = 4;
/// Largest number of constraint rows `m` of [`EcbfQp`].
pub const M_MAX: usize = 32;

/// Which ECBF-QP to solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// Training form: one slack per row, weight `zeta > 0` (the paper's defaults use
    /// `zeta = 1e3`).
    Slack(f64),
    /// Test-time form: hard constraints, no slack.
    Hard,
}

/// The ECBF-QP solver for a fixed input dimension `d`, at most `m_max` rows and optional
/// input limits; create it once per episode. It holds no heap memory: [`EcbfQp::solve`]
/// and [`EcbfQp::backward`] work in fixed-size stack buffers and never allocate.
#[derive(Debug, Clone)]
pub struct EcbfQp {
    d: usize,
    m_max: usize,
    settings: Settings,
    limits: Option<InputLimits>,
}

impl EcbfQp {
    /// A solver for `u in R^d` with up to `m_max` rows and default [`Settings`].
    ///
    /// # Errors
    /// [`QpError::InvalidParameter`] unless `1 <= d <= D_MAX` and `m_max <= M_MAX`.
    ///
    /// # Example
    /// ```
    /// use diffqp::{EcbfQp, Mode};
    /// // Keep u_0 >= 0 (a = [1, 0], b = 0) while the performance controller wants u = (-1, 2).
    /// let qp = EcbfQp::new(2, 1)?;
    /// let sol = qp.solve(&[-1.0, 2.0], &[1.0, 0.0], &[0.0], Mode::Hard, None)?;
    /// assert_eq!(sol.u(), &[0.0, 2.0]);
    /// assert_eq!(sol.lambda(), &[2.0]);
    /// // d(u_0)/d(b): raising b lowers the bound -b on u_0 one for one.
    /// let (mut up_bar, mut a_bar, mut b_bar) = ([0.0; 2], [0.0; 2], [0.0; 1]);
    /// qp.backward(&sol, &[1.0, 0.0], &[1.0, 0.0], &[], &mut up_bar, &mut a_bar, &mut b_bar)?;
    /// assert_eq!(b_bar, [-1.0]);
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn new(d: usize, m_max: usize) -> Result<Self> {
        Self::with_settings(d, m_max, Settings::default())
    }

    /// As [`EcbfQp::new`] with explicit tolerances.
    ///
    /// # Errors
    /// As [`EcbfQp::new`], plus invalid settings ([`Settings::validate`]).
    ///
    /// # Example
    /// ```
    /// let qp = diffqp::EcbfQp::with_settings(2, 8, diffqp::Settings::default())?;
    /// assert_eq!((qp.d(), qp.m_max()), (2, 8));
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn with_settings(d: usize, m_max: usize, settings: Settings) -> Result<Self> {
        settings.validate()?;
        if !(1..=D_MAX).contains(&d) {
            return Err(QpError::InvalidParameter {
                name: "d",
                value: d as f64,
                reason: "the input dimension must be in 1..=D_MAX (4)",
            });
        }
        if m_max > M_MAX {
            return Err(QpError::InvalidParameter {
                name: "m_max",
                value: m_max as f64,
                reason: "at most M_MAX (32) constraint rows are supported",
            });
        }
        Ok(Self {
            d,
            m_max,
            settings,
            limits: None,
        })
    }

    /// The same solver with input limits `u_min <= u <= u_max` (see [`InputLimits`]),
    /// honoured by every later [`EcbfQp::solve`].
    ///
    /// # Errors
    /// [`QpError::Dimension`] (`name: "limits"`) if the limits are for another `d`.
    ///
    /// # Example
    /// ```
    /// use diffqp::{EcbfQp, InputLimits, Mode};
    /// // u_0 >= 1 (a = [1, 0], b = -1) with |u| <= 2 componentwise, u_perf = (0, 3):
    /// // the row pushes u_0 up to 1, the limit clips u_1 to 2.
    /// let lim = InputLimits::new(&[-2.0, -2.0], &[2.0, 2.0])?;
    /// let qp = EcbfQp::new(2, 1)?.with_limits(lim)?;
    /// let sol = qp.solve(&[0.0, 3.0], &[1.0, 0.0], &[-1.0], Mode::Hard, None)?;
    /// assert_eq!(sol.u(), &[1.0, 2.0]);
    /// assert_eq!(sol.lambda(), &[2.0]);
    /// assert!(sol.active_bounds().upper(1));
    /// assert_eq!(sol.mu_upper(), &[0.0, 2.0]);
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn with_limits(self, limits: InputLimits) -> Result<Self> {
        if limits.d() != self.d {
            return Err(QpError::Dimension {
                name: "limits",
                expected: self.d,
                got: limits.d(),
            });
        }
        Ok(Self {
            limits: Some(limits),
            ..self
        })
    }

    /// The input limits, if any.
    pub fn limits(&self) -> Option<&InputLimits> {
        self.limits.as_ref()
    }
    /// Input dimension `d`.
    pub fn d(&self) -> usize {
        self.d
    }
    /// Largest number of rows accepted.
    pub fn m_max(&self) -> usize {
        self.m_max
    }
    /// The tolerances in use.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Solve the ECBF-QP for `u_perf` (`d`), rows `a` (`m x d` row-major) and offsets `b`
    /// (`m = b.len() <= m_max`), within the solver's input limits if it has any,
    /// warm-started from a previous step's active set (rows `>= m` are ignored).
    ///
    /// # Errors
    /// [`QpError::Dimension`], [`QpError::NonFinite`], [`QpError::InvalidParameter`]
    /// (`m > m_max`, `zeta` not finite and positive), [`QpError::Infeasible`] (hard mode
    /// only), and for pathological magnitudes [`QpError::Numerical`], [`QpError::Range`],
    /// [`QpError::Inaccurate`] or [`QpError::IterationLimit`].
    // Always inlined: the solution is then built in the caller's frame; a call would
    // return it by a copy of the whole (mostly unused) row storage.
    #[inline(always)]
    pub fn solve(
        &self,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        mode: Mode,
        warm_start: Option<ActiveSet>,
    ) -> Result<EcbfSolution> {
        // A plain local, moved into the result. Built inside the `Result` instead and
        // filled by reference, the inlined code copied the unused row storage once more
        // (measured: 67 more instructions and 16 % more time for a one-row forward +
        // backward).
        let mut sol = EcbfSolution::shell(self.d, mode);
        self.solve_core(u_perf, a, b, mode, warm_start, &mut sol)?;
        Ok(sol)
    }

    /// [`EcbfQp::solve`] into an existing solution, which is overwritten: for callers that
    /// keep one solution per step in a buffer (a rollout's tape). It avoids the copy of the
    /// returned solution into the buffer, which, coming right after the solver's narrow
    /// stores, stalls on store-to-load forwarding. The result is identical to `solve`'s
    /// (`==`); on error `sol` holds an unspecified (but valid) solution.
    ///
    /// # Errors
    /// Those of [`EcbfQp::solve`].
    ///
    /// # Example
    /// ```
    /// use diffqp::{EcbfQp, Mode};
    /// let qp = EcbfQp::new(2, 1)?;
    /// let mut tape = vec![qp.solve(&[0.0; 2], &[1.0, 0.0], &[1.0], Mode::Hard, None)?; 3];
    /// qp.solve_in_place(&[-1.0, 2.0], &[1.0, 0.0], &[0.0], Mode::Hard, None, &mut tape[1])?;
    /// assert_eq!(tape[1], qp.solve(&[-1.0, 2.0], &[1.0, 0.0], &[0.0], Mode::Hard, None)?);
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    #[inline]
    pub fn solve_in_place(
        &self,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        mode: Mode,
        warm_start: Option<ActiveSet>,
        sol: &mut EcbfSolution,
    ) -> Result<()> {
        self.solve_core(u_perf, a, b, mode, warm_start, sol)
    }

    /// Backward of [`EcbfQp::solve`]: given `u_bar = dl/du*` (`d`) and `delta_bar =
    /// dl/d delta*` (`m` in slack mode; ignored and may be empty in hard mode), **overwrite**
    /// `u_perf_bar` (`d`), `a_bar` (`m x d`) and `b_bar` (`m`) with the gradients of `l`
    /// with respect to `u_perf`, `a` and `b`. `a` must be the rows `sol` was solved with.
    /// With input limits the gradients with respect to them are not reported (see
    /// [`EcbfQp::backward_full`]).
    ///
    /// # Errors
    /// [`QpError::Dimension`] if a length does not match `sol`, [`QpError::NonFinite`] for
    /// non-finite adjoints, [`QpError::Numerical`] on overflow.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        sol: &EcbfSolution,
        a: &[f64],
        u_bar: &[f64],
        delta_bar: &[f64],
        u_perf_bar: &mut [f64],
        a_bar: &mut [f64],
        b_bar: &mut [f64],
    ) -> Result<()> {
        self.backward_core(
            sol,
            a,
            u_bar,
            delta_bar,
            backward::Outputs {
                u_perf: u_perf_bar,
                a: a_bar,
                b: b_bar,
                limits: None,
            },
        )
    }

    /// [`EcbfQp::backward`] that also reports the gradients with respect to the input
    /// limits: every buffer of `grads` is overwritten (`u_min`, `u_max`: `d` entries, zero
    /// for inactive or infinite limits and for a solver without limits).
    ///
    /// # Errors
    /// Those of [`EcbfQp::backward`] (`Dimension` names `"u_min_bar"`/`"u_max_bar"` for the
    /// new buffers).
    ///
    /// # Example
    /// ```
    /// use diffqp::{EcbfGrads, EcbfQp, InputLimits, Mode};
    /// // u_perf = (0, 3) clipped to u_1 <= 2 while the row u_0 >= 1 binds: l = u_0 + u_1
    /// // has dl/du_max = (0, 1) and dl/db = -1.
    /// let lim = InputLimits::new(&[-2.0, -2.0], &[2.0, 2.0])?;
    /// let qp = EcbfQp::new(2, 1)?.with_limits(lim)?;
    /// let (u_perf, a, b) = ([0.0, 3.0], [1.0, 0.0], [-1.0]);
    /// let sol = qp.solve(&u_perf, &a, &b, Mode::Hard, None)?;
    /// let (mut up, mut ab, mut bb, mut lo, mut hi) = ([0.0; 2], [0.0; 2], [0.0; 1], [0.0; 2], [0.0; 2]);
    /// let grads = EcbfGrads { u_perf: &mut up, a: &mut ab, b: &mut bb, u_min: &mut lo, u_max: &mut hi };
    /// qp.backward_full(&sol, &a, &[1.0, 1.0], &[], grads)?;
    /// assert_eq!((hi, lo, bb, up), ([0.0, 1.0], [0.0, 0.0], [-1.0], [0.0, 0.0]));
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn backward_full(
        &self,
        sol: &EcbfSolution,
        a: &[f64],
        u_bar: &[f64],
        delta_bar: &[f64],
        grads: EcbfGrads<'_>,
    ) -> Result<()> {
        self.backward_core(sol, a, u_bar, delta_bar, grads.into())
    }
}
