//! How the alpha-net's input vector is laid out, and its affine normalisation.
//!
//! The raw input is the concatenation
//!
//! ```text
//! l_0 = [e, x_0, c]    e in R^{env_dim}, x_0 in R^{state_dim}, c in R^{context_dim},
//! ```
//!
//! entries `0..env_dim` the barrier's parameter vector `e` of the obstacle the poles are
//! for (for the paper's ellipse `e = [c_x, c_y, l1, l2, theta]`, `env_dim = 5`), then the
//! initial state `x_0` of the system (`state_dim = n`), then an optional context `c`
//! (`context_dim >= 0`; for example the parameters of the other obstacles, so that the net
//! sees them). `env_dim >= 1` and `state_dim >= 1`; the total
//! `input_dim = env_dim + state_dim + context_dim` is at most
//! [`MAX_LAYER_SIZE`].
//!
//! The network sees the normalised input
//!
//! ```text
//! u = (l_0 - offset) .* scale        (entrywise; offset, scale in R^{input_dim}),
//! ```
//!
//! with `offset` finite and `scale` finite and non-zero (so the map is invertible and a
//! sign flip is allowed). The default `offset = 0`, `scale = 1` is the identity, and bit
//! for bit so: `(x - 0) * 1 == x` for every finite `x`. Its backward is
//! `dL/dl_0 = dL/du .* scale`. Typical use: `offset` the mean and `scale` the inverse
//! standard deviation of the training inputs, so that every input is of order one.

use std::ops::Range;

use serde::{Deserialize, Serialize};

use crate::error::{AlphaNetError, Result, check_limit};
use crate::limits::MAX_LAYER_SIZE;

/// Length of the paper's ellipse parameter vector `e = [c_x, c_y, l1, l2, theta]`, the
/// environment part of every version-1 alpha-net file.
pub const ELLIPSE_ENV_DIM: usize = 5;

/// How the net's input vector is laid out: `[e (env_dim), x0 (state_dim), context
/// (context_dim)]` (math in the [module docs](self)).
///
/// The fields are public; a layout is checked ([`InputLayout::input_dim`]) when a net is
/// built from it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputLayout {
    /// Length of the barrier parameter vector `e`, at least 1.
    pub env_dim: usize,
    /// Length of the initial state `x_0` (the system's state dimension `n`), at least 1.
    pub state_dim: usize,
    /// Length of the context vector, possibly 0.
    pub context_dim: usize,
}

impl InputLayout {
    /// The paper's layout and that of version-1 files: one ellipse
    /// (`env_dim =` [`ELLIPSE_ENV_DIM`]), the state, no context.
    ///
    /// # Example
    /// ```
    /// use alphanet::InputLayout;
    /// let layout = InputLayout::single_ellipse(4); // double integrator
    /// assert_eq!((layout.env_dim, layout.state_dim, layout.context_dim), (5, 4, 0));
    /// assert_eq!(layout.input_dim()?, 9);
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    #[must_use]
    pub const fn single_ellipse(state_dim: usize) -> Self {
        Self {
            env_dim: ELLIPSE_ENV_DIM,
            state_dim,
            context_dim: 0,
        }
    }

    /// Checks the layout and returns `input_dim = env_dim + state_dim + context_dim`.
    ///
    /// # Errors
    /// [`AlphaNetError::ZeroDimension`] for `env_dim == 0` or `state_dim == 0`,
    /// [`AlphaNetError::TooLarge`] if a field or the total exceeds
    /// [`MAX_LAYER_SIZE`].
    ///
    /// # Example
    /// ```
    /// use alphanet::InputLayout;
    /// let layout = InputLayout { env_dim: 3, state_dim: 4, context_dim: 6 };
    /// assert_eq!(layout.input_dim()?, 13);
    /// let bad = InputLayout { env_dim: 3, state_dim: 0, context_dim: 0 };
    /// assert_eq!(bad.input_dim().unwrap_err().to_string(), "layout.state_dim must be at least 1, got 0");
    /// # Ok::<(), alphanet::AlphaNetError>(())
    /// ```
    pub fn input_dim(&self) -> Result<usize> {
        for (what, value) in [
            ("layout.env_dim", self.env_dim),
            ("layout.state_dim", self.state_dim),
        ] {
            if value == 0 {
                return Err(AlphaNetError::ZeroDimension { what: what.into() });
            }
        }
        for (what, value) in [
            ("layout.env_dim", self.env_dim),
            ("layout.state_dim", self.state_dim),
            ("layout.context_dim", self.context_dim),
        ] {
            check_limit(|| what.into(), value, MAX_LAYER_SIZE)?;
        }
        // Each term is at most MAX_LAYER_SIZE, so the sum cannot overflow.
        let total = self.env_dim + self.state_dim + self.context_dim;
        check_limit(
            || "input_dim = env_dim + state_dim + context_dim".into(),
            total,
            MAX_LAYER_SIZE,
        )?;
        Ok(total)
    }

    /// Indices of `e` in the input vector, `0..env_dim`.
    #[must_use]
    pub fn env_range(&self) -> Range<usize> {
        0..self.env_dim
    }

    /// Indices of `x_0` in the input vector, `env_dim..env_dim + state_dim`.
    #[must_use]
    pub fn state_range(&self) -> Range<usize> {
        // Saturating: a layout that has not been checked must not panic here.
        self.env_dim..self.env_dim.saturating_add(self.state_dim)
    }

    /// Indices of the context in the input vector, after `x_0`.
    #[must_use]
    pub fn context_range(&self) -> Range<usize> {
        let start = self.env_dim.saturating_add(self.state_dim);
        start..start.saturating_add(self.context_dim)
    }
}
