//! The error type of the `ecbf` crate: every way a user-supplied value can be rejected.

/// Errors raised by the `ecbf` crate. Every variant names the offending field and value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An entry of the environment vector `e = [cx, cy, l1, l2, theta]` is not finite.
    #[error("environment e[{index}] ({name}) must be finite, got {value}")]
    NonFiniteParameter {
        /// Index in `e`.
        index: usize,
        /// Name of the entry.
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// An ellipse weight `l_i = 1 / a_i^2` is not positive.
    #[error("ellipse weight {name} must be positive, got {value}")]
    NonPositiveAxis {
        /// `"l1"` or `"l2"`.
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// The barrier margin is negative or not finite.
    #[error("barrier margin must be finite and non-negative, got {margin}")]
    InvalidMargin {
        /// The rejected value.
        margin: f64,
    },
    /// The relative degree `r` is outside `1..=MAX_ORDER`.
    #[error("order r must be in 1..={max}, got {r}")]
    InvalidOrder {
        /// The rejected order.
        r: usize,
        /// [`crate::MAX_ORDER`].
        max: usize,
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
    /// A slice argument is shorter than required.
    #[error("{name} has length {got}, expected at least {min}")]
    TooShort {
        /// Name of the argument.
        name: &'static str,
        /// Minimum length.
        min: usize,
        /// Length received.
        got: usize,
    },
    /// An entry of an input is infinite or NaN.
    #[error("{name}[{index}] must be finite, got {value}")]
    NonFinite {
        /// Name of the argument.
        name: &'static str,
        /// Index of the entry.
        index: usize,
        /// The rejected value.
        value: f64,
    },
    /// The initial state lies inside or on the obstacle (DESIGN 2.3).
    #[error("x_0 is inside or on the obstacle: h(x_0) = {h} <= 0")]
    StartInsideObstacle {
        /// `h(x_0)`.
        h: f64,
    },
    /// `v_index(x_0) <= 0`: the earlier poles are below their validity bounds, so `x_0` is
    /// outside `C_index` and no valid next pole exists.
    #[error(
        "v_{index}(x_0) = {value} <= 0: the poles p_1..p_{index} are below their validity bounds"
    )]
    NonPositiveV {
        /// Index `i` of `v_i`.
        index: usize,
        /// `v_i(x_0)`.
        value: f64,
    },
    /// The validity margin `eps` is not positive and finite.
    #[error("validity margin eps must be positive and finite, got {eps}")]
    InvalidEps {
        /// The rejected value.
        eps: f64,
    },
    /// The 1-based bound index `i` is outside `1..=r`.
    #[error("bound index i must be in 1..={r}, got {i}")]
    InvalidBoundIndex {
        /// The rejected index.
        i: usize,
        /// Order `r`.
        r: usize,
    },
    /// The order of the barrier and of the integrator chain differ.
    #[error("barrier order r = {barrier} does not match the chain order r = {chain}")]
    OrderMismatch {
        /// Order of the barrier.
        barrier: usize,
        /// Order of the chain.
        chain: usize,
    },
    /// A fixed-order fast path ([`crate::Ellipse::lie_fixed`]) was called with a
    /// compile-time order other than the barrier's.
    #[error("fixed-order fast path for r = {fixed} called on a barrier of order r = {order}")]
    FixedOrderMismatch {
        /// The compile-time order `R` of the call.
        fixed: usize,
        /// The barrier's order `r`.
        order: usize,
    },
    /// The chain is not planar.
    #[error("the chain must have spatial dimension {expected}, got {got}")]
    DimMismatch {
        /// Required dimension ([`crate::POS_DIM`]).
        expected: usize,
        /// Dimension of the chain.
        got: usize,
    },
    /// The end of the interval for [`crate::polynomial_min`] is not positive and finite.
    #[error("interval end s_max must be positive and finite, got {s_max}")]
    InvalidInterval {
        /// The rejected value.
        s_max: f64,
    },
    /// An error from the `dynamics` crate (the integrator chain).
    #[error(transparent)]
    Dynamics(#[from] dynamics::Error),
}

/// The `Result` alias of the `ecbf` crate.
pub type Result<T> = std::result::Result<T, Error>;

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

pub(crate) fn check_min_len(name: &'static str, s: &[f64], min: usize) -> Result<()> {
    if s.len() >= min {
        Ok(())
    } else {
        Err(Error::TooShort {
            name,
            min,
            got: s.len(),
        })
    }
}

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

pub(crate) fn check_order(r: usize) -> Result<()> {
    if (1..=crate::MAX_ORDER).contains(&r) {
        Ok(())
    } else {
        Err(Error::InvalidOrder {
            r,
            max: crate::MAX_ORDER,
        })
    }
}
