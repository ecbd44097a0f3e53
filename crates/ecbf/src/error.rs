//! The error type of the `ecbf` crate: every way a user-supplied value can be rejected.

/// Errors raised by the `ecbf` crate. Every variant names the offending field and value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A shape got the wrong number of parameters.
    #[error("{shape}: needs {expected} parameters, got {got}")]
    ParameterCount {
        /// The shape.
        shape: &'static str,
        /// Required count.
        expected: usize,
        /// Count received.
        got: usize,
    },
    /// A polygon's vertex list is not 3 to [`MAX_VERTICES`](crate::MAX_VERTICES) `(x, y)`
    /// pairs.
    #[error(
        "polygon: needs at least 3 and at most {max} vertices (an even number of 6 to \
         {max_params} parameters), got {got} parameters",
        max = crate::MAX_VERTICES,
        max_params = 2 * crate::MAX_VERTICES
    )]
    PolygonVertexCount {
        /// Number of parameters received.
        got: usize,
    },
    /// A shape parameter is not finite.
    #[error("{shape}: parameter {index} must be finite, got {value}")]
    NonFiniteParameter {
        /// The shape.
        shape: &'static str,
        /// Index in the parameter vector.
        index: usize,
        /// The rejected value.
        value: f64,
    },
    /// A shape parameter that must be positive is not.
    #[error("{shape}: {name} must be positive, got {value}")]
    NonPositiveParameter {
        /// The shape.
        shape: &'static str,
        /// The parameter.
        name: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// The vertices of a polygon do not turn strictly counter-clockwise.
    #[error(
        "polygon: the vertices must be in counter-clockwise order and strictly convex; the turn at vertex {vertex} has cross product {cross}"
    )]
    NotConvex {
        /// The vertex where the turn fails.
        vertex: usize,
        /// The cross product of the two edges there.
        cross: f64,
    },
    /// A shape name is not one of the shipped shapes.
    #[error(
        "unknown shape `{name}` (known: ellipse, ellipsoid, circle, sphere, half_plane, half_space, polygon)"
    )]
    UnknownShape {
        /// The name given.
        name: String,
    },
    /// The input appears in a time derivative of `h` below the relative degree claimed.
    #[error(
        "{barrier}: the input appears in the derivative of order {order} of h, below the relative degree r = {r}"
    )]
    RelativeDegree {
        /// The barrier.
        barrier: &'static str,
        /// The relative degree claimed.
        r: usize,
        /// The lowest order at which the input appears.
        order: usize,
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
    /// The initial state lies inside or on the obstacle (its `h <= 0`).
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
    /// More barriers than the QP supports.
    #[error("at most {max} barriers per filter, got {got}")]
    TooManyBarriers {
        /// Barriers given.
        got: usize,
        /// The QP's row limit.
        max: usize,
    },
    /// A pole is not finite and positive.
    #[error("pole {index} must be finite and positive, got {value}")]
    InvalidPoles {
        /// Flat index in the `m x r` poles.
        index: usize,
        /// The rejected value.
        value: f64,
    },
    /// A pole exceeds the filter's cap (or the cap itself is not positive).
    #[error(
        "pole {index} = {value} exceeds the filter's pole cap {cap} (fast poles are unsafe between samples on this system)"
    )]
    PoleAboveCap {
        /// Flat index in the `m x r` poles.
        index: usize,
        /// The rejected value.
        value: f64,
        /// The cap.
        cap: f64,
    },
    /// A pole is below its validity bound at the start state.
    #[error(
        "barrier {barrier}: pole p{index} = {pole} is below its validity bound b{index} = {bound} at the start state (forward invariance needs p_i >= b_i)"
    )]
    PoleBelowBound {
        /// The barrier.
        barrier: usize,
        /// 1-based pole index `i`.
        index: usize,
        /// The pole.
        pole: f64,
        /// Its bound.
        bound: f64,
    },
    /// The QP failed.
    #[error(transparent)]
    Qp(#[from] diffqp::QpError),
    /// A barrier used on an integrator chain of another order.
    #[error("relative degree {barrier} requested on a chain of order {chain}")]
    OrderMismatch {
        /// The relative degree requested.
        barrier: usize,
        /// The chain's order.
        chain: usize,
    },
    /// A barrier's position dimension differs from the system's.
    #[error(
        "a barrier on a {barrier}-dimensional position used on a system whose position has {system} entries"
    )]
    DimMismatch {
        /// The barrier's position dimension.
        barrier: usize,
        /// The system's.
        system: usize,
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

#[inline]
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
