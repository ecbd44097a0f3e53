//! The crate's error type: every failure on user data is one of these variants, never a
//! panic and never a silent NaN.

use std::fmt;

/// Why a QP has no feasible point, as detected by the solver that reported it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Infeasibility {
    /// Inequality row `G_i z <= h_i` (or, on the ECBF path, constraint `j`) cannot be
    /// satisfied together with the rows already active: the Goldfarb-Idnani step towards it
    /// is unbounded in the dual.
    Inequality(usize),
    /// Equality row `A_k z = b_k` is a linear combination of earlier equality rows with a
    /// different right-hand side.
    Equality(usize),
    /// clarabel returned a certificate of primal infeasibility.
    Certificate,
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
    /// `P` is not (numerically) positive definite: a Cholesky pivot is at most
    /// `1e-12 * max_i P_ii`.
    #[error("P is not positive definite: Cholesky pivot {pivot} at row {row}")]
    NotPositiveDefinite {
        /// Row at which the factorisation broke down.
        row: usize,
        /// The pivot found there (before the square root).
        pivot: f64,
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
    /// clarabel stopped without a solution or an infeasibility certificate.
    #[error("clarabel stopped with status {0}")]
    Clarabel(String),
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, QpError>;

/// Check that `values` has `expected` entries, all finite.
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
