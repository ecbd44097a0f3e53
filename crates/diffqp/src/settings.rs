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
    /// Combined active-set test (DESIGN 2.5): row `i` is active iff
    /// `lambda_i + (G z - h)_i > active_tol * s_i`, with the row scale
    /// `s_i = 1 + |h_i| + sum_j |G_ij z_j| + max_k lambda_k`. Rows with
    /// `|lambda_i + (G z - h)_i| <= active_tol * s_i` are *weakly active* (degenerate) and
    /// follow the one-sided convention of [`crate::dense`]. Default `1e-9`.
    pub active_tol: f64,
    /// A row is violated when `(G z - h)_i > feasibility_tol * (|h_i| + sum_j |G_ij z_j|)`.
    /// Default `1e-12`.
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
    /// `resid = (G z - h)_i`, `lambda = lambda_i`, `scale = s_i` as documented on
    /// [`Settings::active_tol`].
    #[inline]
    pub(crate) fn classify(&self, lambda: f64, resid: f64, scale: f64) -> (bool, bool) {
        let score = lambda + resid;
        let tau = self.active_tol * scale;
        (score > tau, score.abs() <= tau)
    }
}
