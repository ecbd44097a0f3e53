//! The crate's error type: every failure on user data is one of these variants, never a
//! panic and never a silent NaN.

use std::fmt;

use crate::ecbf::ActiveSet;

/// Why a QP has no feasible point, as detected by the solver that reported it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Infeasibility {
    /// Inequality row `G_i z <= h_i` cannot be satisfied together with the rows already
    /// active: the Goldfarb-Idnani step towards it is unbounded in the dual (dense path).
    Inequality(usize),
    /// Equality row `A_k z = b_k` is a linear combination of earlier equality rows with a
    /// different right-hand side.
    Equality(usize),
    /// clarabel returned a certificate of primal infeasibility.
    Certificate,
    /// Hard-mode ECBF-QP: the ECBF (obstacle) rows `rows` cannot hold together, within the
    /// input limits if `limits` is set (the limits alone are always satisfiable, so at
    /// least one ECBF row is named). `rows` and `limits` are the rows of a Farkas
    /// certificate: a non-negative combination of exactly these rows (and, if `limits`,
    /// some input limits) is a contradiction `0 >= c > 0`.
    EcbfRows {
        /// The ECBF rows involved.
        rows: ActiveSet,
        /// Whether input limits are involved.
        limits: bool,
    },
}

impl fmt::Display for Infeasibility {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Inequality(i) => write!(
                f,
                "inequality row {i} cannot be satisfied together with the active rows"
            ),
            Self::Equality(k) => {
                write!(f, "equality row {k} contradicts the earlier equality rows")
            }
            Self::Certificate => write!(f, "clarabel found a primal infeasibility certificate"),
            Self::EcbfRows { rows, limits } => {
                let mut list = String::new();
                for (k, j) in rows.iter().enumerate() {
                    if k > 0 {
                        list.push_str(", ");
                    }
                    list.push_str(&j.to_string());
                }
                let what = if rows.len() == 1 {
                    format!("ECBF row {list} cannot be satisfied")
                } else {
                    format!("ECBF rows [{list}] cannot be satisfied together")
                };
                if *limits {
                    write!(f, "{what} within the input limits")
                } else {
                    write!(f, "{what}")
                }
            }
        }
    }
}

/// Everything that can go wrong in this crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum QpError {
    /// An input slice has the wrong length.
    #[error("{name} has length {got}, expected {expected}")]
    Dimension {
        /// Which input (`"P"`, `"q"`, `"G"`, `"u_perf"`, ...).
        name: &'static str,
        /// The length the other inputs imply.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An input entry is NaN or infinite.
    #[error("{name}[{index}] is not finite: {value}")]
    NonFinite {
        /// Which input.
        name: &'static str,
        /// Flat (row-major) index of the entry.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// `P` is not symmetric (relative tolerance `1e-10` of `max |P_ij|`).
    #[error("P is not symmetric: P[{row}][{col}] = {upper} but P[{col}][{row}] = {lower}")]
    NotSymmetric {
        /// Row of the upper entry.
        row: usize,
        /// Column of the upper entry.
        col: usize,
        /// `P[row][col]`.
        upper: f64,
        /// `P[col][row]`.
        lower: f64,
    },
    /// `P` is not positive definite to working precision: a diagonal entry `P_ii <= 0`, or
    /// a Cholesky pivot `s_i` (the Schur complement, before the square root) with
    /// `s_i <= 8 n eps P_ii`, i.e. zero or negative within the rounding error of its
    /// computation (the pivot test of the Jacobi-scaled matrix `D P D`,
    /// `D = diag(P)^{-1/2}`, whose diagonal is 1).
    #[error("P is not positive definite: Cholesky pivot {pivot} at row {row}")]
    NotPositiveDefinite {
        /// Row at which the factorisation broke down.
        row: usize,
        /// The pivot found there (before the square root).
        pivot: f64,
    },
    /// `P` is positive definite but too ill-conditioned for the exact active-set tests in
    /// f64: a Jacobi-scaled Cholesky pivot `s_i / P_ii` is positive but at most `1e-12`
    /// (the scaled condition number exceeds about `1e12`).
    #[error(
        "P is too ill-conditioned: relative Cholesky pivot {ratio:e} at row {row} \
         (the Jacobi-scaled condition number exceeds 1e12)"
    )]
    IllConditioned {
        /// Row of the pivot.
        row: usize,
        /// The relative pivot `s_i / P_ii`.
        ratio: f64,
    },
    /// The constraints have no common point.
    #[error("the QP is infeasible: {0}")]
    Infeasible(Infeasibility),
    /// A scalar parameter or setting is out of its range.
    #[error("{name} = {value} is invalid: {reason}")]
    InvalidParameter {
        /// Which parameter (`"zeta"`, `"d"`, `"active_tol"`, ...).
        name: &'static str,
        /// Its value (converted to `f64`).
        value: f64,
        /// What the valid range is.
        reason: &'static str,
    },
    /// A warm-start index does not name an inequality row.
    #[error("warm-start index {index} is out of range for {m} inequality rows")]
    WarmStartIndex {
        /// The index given.
        index: usize,
        /// Number of inequality rows.
        m: usize,
    },
    /// The active-set method stopped after its iteration limit (only possible through
    /// rounding in extremely ill-conditioned problems).
    #[error("the active-set method did not converge within {0} iterations")]
    IterationLimit(usize),
    /// Finite inputs produced a non-finite result (overflow on huge data).
    #[error("numerical failure: {0}")]
    Numerical(&'static str),
    /// A quantity derived from finite data left the range of f64 (overflow to infinity,
    /// e.g. a right-hand side that is `1e300` times its row's largest coefficient, or a
    /// multiplier beyond `1e308`).
    #[error("{name}[{index}] is out of the range of f64 after scaling: {value}")]
    Range {
        /// Which quantity (`"h / max |G_i|"`, `"lambda"`, `"z"`, ...).
        name: &'static str,
        /// Its index.
        index: usize,
        /// The value it reached.
        value: f64,
    },
    /// The computed solution violates a row by more than `active_tol` relative to the
    /// row's magnitude (`|h_i| + sum_j |G_ij| (|z_j| + |zhat_j|)`, see
    /// [`crate::Settings::active_tol`]): the data are too badly
    /// conditioned for f64. Returned instead of a wrong answer.
    #[error(
        "the computed solution violates {kind} row {row} by {violation:e} relative to the \
         row's magnitude: the problem is too badly conditioned for f64"
    )]
    Inaccurate {
        /// `"inequality"` or `"equality"`.
        kind: &'static str,
        /// The row.
        row: usize,
        /// The residual over the row's magnitude (absolute value for equalities).
        violation: f64,
    },
    /// Input limits `u_min <= u <= u_max` that are not a valid box.
    #[error(
        "input limits at index {index} are invalid: u_min = {u_min}, u_max = {u_max} \
         (need u_min <= u_max, u_min < inf, u_max > -inf, no NaN)"
    )]
    InvalidLimits {
        /// The coordinate.
        index: usize,
        /// `u_min[index]`.
        u_min: f64,
        /// `u_max[index]`.
        u_max: f64,
    },
    /// clarabel stopped without a solution or an infeasibility certificate (only with the
    /// `clarabel` feature).
    #[error("clarabel stopped with status {0}")]
    Clarabel(String),
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, QpError>;

/// Check that `values` has `expected` entries, all finite.
#[inline]
pub(crate) fn check_slice(name: &'static str, values: &[f64], expected: usize) -> Result<()> {
    if values.len() != expected {
        return Err(QpError::Dimension {
            name,
            expected,
            got: values.len(),
        });
    }
    check_finite(name, values)
}

/// Check that every entry of `values` is finite.
#[inline]
pub(crate) fn check_finite(name: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(QpError::NonFinite {
            name,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// Check that an output/adjoint slice has the right length (values are not inspected).
#[inline]
pub(crate) fn check_len(name: &'static str, len: usize, expected: usize) -> Result<()> {
    if len == expected {
        Ok(())
    } else {
        Err(QpError::Dimension {
            name,
            expected,
            got: len,
        })
    }
}
