//! Sampled control-affine systems `x' = f(x) + g(x) u` for differentiable safety filters:
//! the [`System`] trait, forward-mode automatic differentiation ([`ad`]), the integrator
//! chain with its exact zero-order-hold step, nonlinear systems stepped by RK4 with an exact
//! adjoint, performance controllers and LQR.
//!
//! * [`System`]: a system written once over a generic [`Scalar`]; steps, their adjoints
//!   and the state inside a step follow (module [`system`] has the conventions).
//! * [`IntegratorChain`]: the chain of integrators of any order `r` in any dimension `d`
//!   (`IntegratorChain<N, D>` with `N = r d`), stepped exactly
//!   (`x_{t+1} = Phi x_t + Gamma u_t`).
//! * [`Unicycle`] (the dynamically extended unicycle `[px, py, theta, v]`, input
//!   `[a, omega]`) and [`PointMassDrag`] (a point mass with quadratic drag): nonlinear,
//!   stepped by RK4 with configurable substeps.
//! * [`Controller`]: performance controllers, [`LinearFeedback`] (with
//!   [`lqr_feedback`], the LQR gain of the linearisation, feature `lqr`) and
//!   [`UnicycleGoal`].
//!
//! Feature `lqr` (default) pulls in `faer` for the Riccati solve; without it the crate has no
//! dependency beyond `thiserror`.
//!
//! # Example
//! ```
//! use dynamics::{Controller, DoubleIntegrator2D, System, lqr_feedback};
//! let di = DoubleIntegrator2D::new(0.02)?;
//! let goal = [1.0, 0.0, 0.0, 0.0];
//! let (k, _) = lqr_feedback(&di, &goal, &[0.0; 2], &[1.0; 4], &[1.0; 2])?;
//! let mut x = [-1.0, 0.0, 0.0, 0.0];
//! for _ in 0..1000 {
//!     x = di.step(&x, &k.control(&x));
//! }
//! assert!((x[0] - 1.0).abs() < 1e-3);
//! # Ok::<(), dynamics::Error>(())
//! ```

pub mod ad;
mod chain;
mod controller;
mod drag;
mod error;
#[cfg(feature = "lqr")]
mod lqr;
pub mod system;
mod unicycle;

pub use ad::Scalar;
pub use chain::{DoubleIntegrator2D, DoubleIntegrator3D, IntegratorChain, QuadrupleIntegrator2D};
pub use controller::{Controller, LinearFeedback, UnicycleGains, UnicycleGoal};
pub use drag::{Drag, PointMassDrag};
pub use error::{Error, Result};
#[cfg(feature = "lqr")]
pub use lqr::{Lqr, RICCATI_TOLERANCE, lqr, lqr_feedback};
pub use system::{MAX_POSITION_DIM, MAX_SUBSTEPS, PositionKinematics, System, check_state};
pub use unicycle::Unicycle;

/// Largest order of an [`IntegratorChain`].
pub const MAX_ORDER: usize = 8;
