//! Control-affine systems, the chain of integrators, exact zero-order-hold discretisation and
//! its adjoint, LQR.
//!
//! * [`ControlAffine`]: the system abstraction `x' = f(x) + g(x) u` used by the rest of the
//!   workspace.
//! * [`IntegratorChain`]: the chain of integrators of any order `r >= 1` in any dimension
//!   `d >= 1` (DESIGN 2.1), with the exact ZOH step `x_{t+1} = Phi x_t + Gamma u_t`
//!   ([`IntegratorChain::step`]), its vector-Jacobian product
//!   ([`IntegratorChain::step_vjp`]), the intra-step position polynomial
//!   ([`IntegratorChain::position_poly`]) and the dense `A`, `B`, `Phi`, `Gamma`.
//! * [`lqr`]: continuous-time LQR from the algebraic Riccati equation (DESIGN 2.6), with
//!   [`IntegratorChain::lqr`] / [`IntegratorChain::lqr_identity`] for the chain.
//!
//! Inputs are validated at the boundary and rejected with a typed [`Error`]; hot-path
//! functions (`step`, `step_vjp`, `state_at`, `position_poly`, [`Lqr::feedback`]) write into
//! caller buffers and allocate nothing.

mod chain;
mod error;
mod lqr;
mod system;

pub use chain::IntegratorChain;
pub use error::{Error, Result};
pub use lqr::{Lqr, RICCATI_TOLERANCE, lqr};
pub use system::ControlAffine;
