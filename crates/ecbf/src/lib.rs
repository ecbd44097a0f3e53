//! Exponential control barrier functions: ellipse barrier, Lie derivatives and their
//! Jacobians, `K_alpha` from poles, validity bounds, constraint rows and their adjoints,
//! intersample safety check.
//!
//! The setting (DESIGN 2.1-2.3; the paper's Section on ECBFs): a planar chain of
//! integrators of order `r` (`dynamics::IntegratorChain` with `d = 2`), state
//! `x = [y, y', ..., y^(r-1)]`, input `u = y^(r)`, and an obstacle barrier `h(y)` of relative
//! degree `r`. The ECBF condition
//!
//! `L_f^r h(x) + L_g L_f^{r-1} h(x) u >= -K_alpha(p) eta(x)`, `eta = [h, h', ..., h^(r-1)]`,
//!
//! with `K_alpha` placing the poles `-p_1..-p_r` (`prod (s + p_i) = s^r + k_{r-1} s^{r-1}
//! + ... + k_0`), keeps `h >= 0` for all time when the poles satisfy the validity bounds
//! `p_i >= b_i(x_0)`.
//!
//! * [`Barrier`]: the shape-independent trait (Lie derivatives, their VJP, the exact
//!   intersample minimum); [`Ellipse`] implements it for `e = [c_x, c_y, l1, l2, theta]`.
//! * [`k_alpha`], [`k_alpha_jacobian`], [`k_alpha_vjp`]: gains from poles.
//! * [`v`], [`validity_bound`], [`validity_bound_vjp`], [`sequential_poles`]: the `v_i`
//!   family and the sequential bounds with the margin `eps`.
//! * [`constraint_row`], [`constraint_row_vjp`]: the QP row `a u + b >= 0` and its adjoint.
//! * [`polynomial_min`], [`Barrier::intersample_min`]: the exact minimum of `h` over one
//!   zero-order-hold step.
//! * [`Ellipse::lie_fixed`], [`Ellipse::lie_vjp_x_fixed`]: bit-identical fast paths of the
//!   ellipse's Lie derivatives and their state VJP for a compile-time order (hot loops).
//!
//! Hot-path functions work on fixed-size arrays (at most [`MAX_ORDER`] derivatives) and
//! allocate nothing; gradients are accumulated into caller buffers.
//!
//! # Performance
//! Measured medians (criterion, the workspace's bench profile, rustc 1.95, a 2-core machine
//! running other builds at the time, load average about 5, so these are upper bounds), from
//! `cargo bench -p ecbf --bench constraint_row -- --warm-up-time 1 --measurement-time 3`:
//!
//! | bench id | median |
//! |---|---|
//! | `constraint_row/fwd/r2` | 49 ns |
//! | `constraint_row/vjp/r2` | 135 ns |
//! | `constraint_row/fwd/r4` | 59 ns |
//! | `constraint_row/vjp/r4` | 187 ns |
//!
//! For scale (DESIGN 6): one ECBF-QP forward+backward through cvxpylayers takes 2.5-9 ms.

mod barrier;
mod ellipse;
mod error;
mod fixed;
mod gains;
mod intersample;
mod row;
mod validity;

pub use barrier::{Barrier, Lie, StepMin};
pub use ellipse::Ellipse;
pub use error::{Error, Result};
pub use gains::{k_alpha, k_alpha_jacobian, k_alpha_vjp};
pub use intersample::{MAX_POLY_DEGREE, polynomial_min};
pub use row::{ConstraintRow, constraint_row, constraint_row_vjp};
pub use validity::{sequential_poles, v, v_dot, validity_bound, validity_bound_vjp};

/// Largest supported relative degree `r` (fixed-size stack buffers).
pub const MAX_ORDER: usize = 8;

/// Dimension of the position `y` (the planar case of the paper).
pub const POS_DIM: usize = 2;
