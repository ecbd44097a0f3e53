//! The error type of the `dynamics` crate: every way a user-supplied value can be rejected.

/// Errors raised by the `dynamics` crate. Every variant names the offending field and value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The sampling period `dt` is zero, negative, infinite or NaN.
    #[error("time step dt must be positive and finite, got {dt}")]
    InvalidDt {
        /// The rejected value.
        dt: f64,
    },
    /// The state and input counts do not describe a supported system shape.
    #[error(
        "a system with {states} states and {inputs} inputs is not supported: a chain needs \
         states = r * inputs with 1 <= r <= {max_order} and inputs >= 1"
    )]
    ChainShape {
        /// Number of states `N`.
        states: usize,
        /// Number of inputs `M`.
        inputs: usize,
        /// Largest supported order.
        max_order: usize,
    },
    /// The number of RK4 substeps is out of range.
    #[error("substeps must be in 1..={max}, got {substeps}")]
    InvalidSubsteps {
        /// The rejected value.
        substeps: usize,
        /// Largest supported value.
        max: usize,
    },
    /// A model parameter is out of its range.
    #[error("{name} = {value}: {reason}")]
    InvalidParameter {
        /// Name of the parameter.
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// The linearisation point of an LQR design is not an equilibrium.
    #[error(
        "the LQR reference is not an equilibrium: entry {index} of f(x_ref) + g(x_ref) u_ref is {value}"
    )]
    NotEquilibrium {
        /// Entry of the vector field.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A derivative order above the chain order was requested.
    #[error("derivative order {deriv} exceeds the chain order r = {order}")]
    DerivativeOrder {
        /// Requested derivative order.
        deriv: usize,
        /// Order `r` of the chain.
        order: usize,
    },
    /// An entry of an input vector or matrix is infinite or NaN.
    #[error("{name}[{index}] must be finite, got {value}")]
    NonFinite {
        /// Name of the argument.
        name: &'static str,
        /// Flat index of the entry (row-major for matrices).
        index: usize,
        /// The rejected value.
        value: f64,
    },
    /// A slice argument has the wrong length.
    #[error("{name} has length {got}, expected {expected}")]
    LengthMismatch {
        /// Name of the argument.
        name: &'static str,
        /// Required length.
        expected: usize,
        /// Length received.
        got: usize,
    },
    /// A matrix argument has the wrong shape.
    #[error("{name} has shape {rows}x{cols}, expected {expected_rows}x{expected_cols}")]
    ShapeMismatch {
        /// Name of the argument.
        name: &'static str,
        /// Rows received.
        rows: usize,
        /// Columns received.
        cols: usize,
        /// Rows required.
        expected_rows: usize,
        /// Columns required.
        expected_cols: usize,
    },
    /// A weight matrix is not symmetric.
    #[error(
        "{name} must be symmetric: {name}[({row}, {col})] = {value} but {name}[({col}, {row})] = {transposed}"
    )]
    NotSymmetric {
        /// Name of the matrix.
        name: &'static str,
        /// Row of the offending entry.
        row: usize,
        /// Column of the offending entry.
        col: usize,
        /// Entry `(row, col)`.
        value: f64,
        /// Entry `(col, row)`.
        transposed: f64,
    },
    /// A weight matrix that must be positive semidefinite has a negative eigenvalue.
    #[error("{name} must be positive semidefinite, its smallest eigenvalue is {min_eigenvalue}")]
    NotPositiveSemidefinite {
        /// Name of the matrix.
        name: &'static str,
        /// Its smallest eigenvalue.
        min_eigenvalue: f64,
    },
    /// A weight matrix that must be positive definite is not.
    #[error("{name} must be positive definite, its smallest eigenvalue is {min_eigenvalue}")]
    NotPositiveDefinite {
        /// Name of the matrix.
        name: &'static str,
        /// Its smallest eigenvalue.
        min_eigenvalue: f64,
    },
    /// An eigenvalue decomposition inside faer did not converge.
    #[error("eigenvalue decomposition of {what} did not converge")]
    EigenFailed {
        /// Which matrix was being decomposed.
        what: &'static str,
    },
    /// The matrix sign iteration on the Hamiltonian did not converge: the Hamiltonian has
    /// eigenvalues on (or numerically near) the imaginary axis, which happens when `(A, B)` is
    /// not stabilisable or `(Q, A)` is not detectable.
    #[error(
        "Riccati solve failed: sign iteration did not converge after {iterations} iterations \
         (relative change {change}); (A, B) not stabilisable or (Q, A) not detectable?"
    )]
    RiccatiNoConvergence {
        /// Iterations performed.
        iterations: usize,
        /// Relative change of the last iteration.
        change: f64,
    },
    /// The stable invariant subspace of the Hamiltonian is not the graph `[I; P]` of a finite
    /// matrix (for example an unstable mode that the input cannot reach).
    #[error(
        "no stabilising Riccati solution: the stable invariant subspace of the Hamiltonian \
         is not of the form [I; P] ((A, B) not stabilisable?)"
    )]
    NoStabilisingSolution,
    /// The computed Riccati solution does not satisfy the equation to the required accuracy.
    #[error("Riccati residual {residual} (relative) exceeds the tolerance {tolerance}")]
    RiccatiResidual {
        /// Relative Frobenius residual reached.
        residual: f64,
        /// Tolerance required.
        tolerance: f64,
    },
    /// The closed loop `A - B K` is not Hurwitz.
    #[error("closed loop A - B K is not Hurwitz: largest eigenvalue real part {max_real_part}")]
    NotHurwitz {
        /// Largest real part of the closed-loop eigenvalues.
        max_real_part: f64,
    },
}

/// The `Result` alias of the `dynamics` crate.
pub type Result<T> = std::result::Result<T, Error>;

/// Checks a slice length.
pub(crate) fn check_len(name: &'static str, s: &[f64], expected: usize) -> Result<()> {
    if s.len() == expected {
        Ok(())
    } else {
        Err(Error::LengthMismatch {
            name,
            expected,
            got: s.len(),
        })
    }
}

/// Checks that every entry is finite.
pub(crate) fn check_finite(name: &'static str, s: &[f64]) -> Result<()> {
    match s.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(Error::NonFinite {
            name,
            index,
            value: s[index],
        }),
    }
}
