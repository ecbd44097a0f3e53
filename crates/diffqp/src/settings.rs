//! Tolerances shared by the dense solver, the ECBF fast path and the clarabel adapter.
//!
//! All tolerances are relative (scale-aware): each is multiplied by the magnitude of the
//! quantities it compares, never used as an absolute threshold on its own.

use crate::error::{QpError, Result};

/// Tolerances of the active-set forward and the KKT-adjoint backward.
///
/// Construct with [`Settings::default`] and change fields as needed; every consumer
/// validates them once ([`Settings::validate`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Combined active-set test (scale-invariant): row `i` of `G z <= h` is active iff
    ///
    /// ```text
    /// lambda_i M_ii + (G z - h)_i  >  active_tol * rho_i,      M_ii = G_i P^{-1} G_i^T,
    /// rho_i = |h_i| + sum_j |G_ij| (|z_j| + |zhat_j|) + lambda_i M_ii,   zhat = -P^{-1} q.
    /// ```
    ///
    /// `lambda_i M_ii` is the (first-order) amount by which releasing the row's multiplier
    /// would violate it, so both terms are in the row's own units, and `rho_i` is the
    /// row's magnitude at the solution and at the unconstrained minimiser `zhat` (the
    /// objective's scale: a row through the origin at a solution near the origin is
    /// measured against the size of the computation, not against the rounding noise of
    /// `z`). The test does not change when a row is multiplied by any `c > 0`
    /// (`lambda_i` becomes `lambda_i / c`), when the objective is multiplied by any
    /// `sigma > 0` (`lambda` becomes `sigma lambda`), or when the variables are rescaled
    /// by a positive diagonal; no absolute constant enters it. Rows with
    /// `|lambda_i M_ii + (G z - h)_i| <= active_tol * rho_i` are *weakly active*
    /// (degenerate) and follow the one-sided convention of [`crate::dense`]. The same
    /// `active_tol` bounds the relative violation `(G z - h)_i / (rho_i - lambda_i M_ii)`
    /// that the final feasibility check of every solve accepts (beyond it the solve fails
    /// with [`crate::QpError::Inaccurate`]). Default `1e-9`.
    pub active_tol: f64,
    /// Inside the active-set iterations, a row is violated (and must be added) when
    /// `(G z - h)_i > feasibility_tol * (|h_i| + sum_j |G_ij| (|z_j| + |zhat_j|))` (see
    /// [`Settings::active_tol`] for `zhat`); the same relative test decides whether the
    /// ECBF closed forms need a multiplier. Default `1e-12`.
    pub feasibility_tol: f64,
    /// A row counts as linearly dependent on a set of rows when, in the metric of `P^{-1}`,
    /// its component orthogonal to their span is at most `dependence_tol` times its norm.
    /// Default `1e-10`.
    pub dependence_tol: f64,
    /// Iteration cap of the active-set loops; `None` picks `50 (n + m + n_eq) + 100`.
    pub max_iter: Option<usize>,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            active_tol: 1e-9,
            feasibility_tol: 1e-12,
            dependence_tol: 1e-10,
            max_iter: None,
        }
    }
}

impl Settings {
    /// Check that every tolerance is finite and in `[0, 1)` and that `max_iter`, if given,
    /// is positive.
    ///
    /// # Example
    /// ```
    /// let s = diffqp::Settings { active_tol: 2.0, ..Default::default() };
    /// assert!(s.validate().is_err());
    /// assert!(diffqp::Settings::default().validate().is_ok());
    /// ```
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("active_tol", self.active_tol),
            ("feasibility_tol", self.feasibility_tol),
            ("dependence_tol", self.dependence_tol),
        ] {
            if !(value.is_finite() && (0.0..1.0).contains(&value)) {
                return Err(QpError::InvalidParameter {
                    name,
                    value,
                    reason: "tolerances must be finite and in [0, 1)",
                });
            }
        }
        if self.max_iter == Some(0) {
            return Err(QpError::InvalidParameter {
                name: "max_iter",
                value: 0.0,
                reason: "the iteration cap must be positive",
            });
        }
        Ok(())
    }

    /// The iteration cap for a problem with `n` variables, `m` inequality and `n_eq`
    /// equality rows.
    pub(crate) fn iteration_cap(&self, n: usize, m: usize, n_eq: usize) -> usize {
        self.max_iter.unwrap_or(50 * (n + m + n_eq) + 100)
    }

    /// The combined active-set test for one row: returns `(active, weakly_active)`.
    ///
    /// `pull = lambda_i M_ii`, `resid = (G z - h)_i`,
    /// `magnitude = |h_i| + sum_j |G_ij| (|z_j| + |zhat_j|)` as documented on
    /// [`Settings::active_tol`] (`rho_i = magnitude + pull`).
    #[inline]
    pub(crate) fn classify(&self, pull: f64, resid: f64, magnitude: f64) -> (bool, bool) {
        let score = pull + resid;
        let tau = self.active_tol * (magnitude + pull);
        (score > tau, score.abs() <= tau)
    }

    /// Whether the relative violation of a row exceeds what the final feasibility check
    /// accepts (`resid > active_tol * magnitude`, see [`Settings::active_tol`]).
    #[inline]
    pub(crate) fn violated(&self, resid: f64, magnitude: f64) -> bool {
        resid.is_nan() || resid > self.active_tol * magnitude
    }
}
