//! Exponential control barrier functions for any control-affine system and any barrier
//! shape: Lie derivatives to the relative degree and their adjoints, `K_alpha` from poles,
//! validity bounds, constraint rows, the sampled-data safety row, the continuous-time audit
//! and the [`SafetyFilter`].
//!
//! For `x' = f(x) + g(x) u` ([`dynamics::System`]) and a barrier `h` ([`Barrier`]) of
//! relative degree `r`, the ECBF condition (Nguyen & Sreenath 2016; the paper's ECBF-QP)
//!
//! ```text
//! L_f^r h(x) + L_g L_f^(r-1) h(x) u >= -K_alpha(p) eta(x),   eta = [h, h', ..., h^(r-1)],
//! ```
//!
//! with `K_alpha` placing the poles `-p_1..-p_r` (`prod (s + p_i) = s^r + k_(r-1) s^(r-1) +
//! ... + k_0`), keeps `h >= 0` for all time when the poles satisfy the validity bounds
//! `p_i >= b_i(x_0)` at the start. The filter solves
//! `min |u - u_nom|^2 (+ zeta |delta|^2)` subject to these rows (and input limits).
//!
//! * [`Barrier`] and the shapes ([`Ellipse`], [`Ellipsoid`], [`Circle`], [`Sphere`],
//!   [`HalfPlane`], [`HalfSpace`], [`ConvexPolygon`], the enum [`Shape`]); user barriers
//!   implement the trait.
//! * [`lie()`], [`lie_vjp_x`], [`lie_vjp_theta`]: Lie derivatives for any system (Taylor-mode
//!   AD), with closed forms on integrator chains and, for barriers on the position, on
//!   systems whose position has relative degree 2 (the unicycle).
//! * [`k_alpha`], [`k_alpha_jacobian`], [`k_alpha_vjp`]: gains from poles.
//! * [`v`], [`validity_bound`], [`validity_bound_vjp`], [`sequential_poles`]: the `v_i`
//!   family and the sequential bounds with the margin `eps`.
//! * [`constraint_row`], [`constraint_row_vjp`], [`row_with_gains`], [`row_vjp_x`]: the QP
//!   row `a . u + b >= 0` and its adjoint, with the sampled-data condition of [`sampled`]
//!   merged in on chains.
//! * [`step_min`], [`polynomial_min`]: the minimum of `h` over one zero-order-hold step.
//!
//! Conventions: rows read `a . u + b >= 0`; `h > 0` is safe; positions are the first
//! entries of the state; vector-Jacobian products either return the gradient or **add**
//! into the caller's buffer, as each function says.

pub mod barrier;
mod error;
pub mod filter;
pub mod gains;
pub mod intersample;
mod kinematic;
pub mod lie;
pub mod row;
pub mod sampled;
pub mod shapes;
pub mod validity;

pub use barrier::{Barrier, MAX_PARAMS, MAX_POS_DIM, Quadric};
pub use diffqp;
pub use dynamics;
pub use error::{Error, Result};
pub use filter::{FilterConfig, FilterGradients, FilterMode, Filtered, SafetyFilter};
pub use gains::{k_alpha, k_alpha_jacobian, k_alpha_vjp};
pub use intersample::{AUDIT_SUBSTEPS, MAX_POLY_DEGREE, StepMin, polynomial_min, step_min};
pub use lie::{
    Lie, MAX_GENERIC_ORDER, lie, lie_generic, lie_vjp_theta, lie_vjp_x, lie_vjp_x_generic,
};
pub use row::{
    ConstraintRow, MARGIN_FLOOR, RowOptions, RowTape, constraint_row, constraint_row_vjp,
    row_vjp_theta, row_vjp_x, row_with_gains,
};
pub use shapes::{
    Ball, Circle, ConvexPolygon, DEFAULT_KAPPA, Ellipse, Ellipsoid, HalfPlane, HalfSpace,
    MAX_VERTICES, Shape, ShapeKind, Sphere,
};
pub use validity::{sequential_poles, v, v_dot, validity_bound, validity_bound_vjp};

/// Largest supported relative degree `r` (fixed-size stack buffers).
pub const MAX_ORDER: usize = 8;
