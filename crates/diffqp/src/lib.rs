//! A differentiable dense QP layer: exact active-set forward, KKT-adjoint backward, and a
//! structured fast path for the ECBF-QP safety filter (with actuator limits).
//!
//! # Problem
//!
//! ```text
//! min_z  1/2 z^T P z + q^T z     s.t.   G z <= h,   A z = b        (P symmetric PD)
//! ```
//!
//! Lagrangian `1/2 z^T P z + q^T z + lambda^T (G z - h) + nu^T (A z - b)`, `lambda >= 0`.
//! The forward ([`DenseSolver::solve`]) is the Goldfarb-Idnani dual active-set method:
//! exact (no interior-point tolerance), warm-startable from the previous active set, and
//! it returns `z`, `lambda`, `nu`, the active set and a [`Status`]. The backward
//! ([`DenseSolver::backward`]) is the KKT adjoint on the active set with the corrected
//! OptNet gradient `dG = d_lam z^T + lambda d_z^T`; see [`dense`] for the formulas, the
//! combined active-set test and the one-sided conventions at degenerate points.
//!
//! # Scale invariance, never silently wrong
//! Every test is relative to the magnitudes it is about (no absolute constant): a row is
//! active iff `lambda_i M_ii + (G z - h)_i > active_tol * rho_i` with
//! `M_ii = G_i P^{-1} G_i^T` and `rho_i` the row's magnitude at the solution and at the
//! unconstrained minimiser (see [`Settings::active_tol`]), so multiplying any row or the
//! objective by any positive factor changes nothing but the multipliers. The problem is
//! equilibrated by powers of two before the solve (exact in binary floating point), so
//! rows near `1e200` or `1e-200` are as good as rows near 1. `P` is factorised with the
//! pivot test of its Jacobi scaling (`diag(1, 1e13)` is fine; "not positive definite"
//! means so to working precision, and a positive definite but hopelessly ill-conditioned
//! `P` is a separate error). The returned `z` is checked against every row: a violation
//! beyond `active_tol` is the error [`QpError::Inaccurate`], never a returned solution.
//!
//! # The ECBF-QP
//! The ECBF-QP of the paper (`min |u - u_perf|^2 + zeta |delta|^2` s.t.
//! `a_j . u + b_j + delta_j >= 0`, or without slack at test time), optionally with input
//! limits `u_min <= u <= u_max` ([`InputLimits`], always hard), has a diagonal Hessian;
//! [`EcbfQp`] solves and differentiates it in stack buffers for up to [`M_MAX`] = 32 rows
//! (exact closed forms for one row, with or without limits), with results equal to the
//! generic path's, the same active-set test, and infeasibility certificates that name the
//! rows involved ([`Infeasibility::EcbfRows`]); see [`ecbf`] for the mathematics.
//!
//! # Cargo feature `clarabel`
//! Off by default, so that users of this crate do not compile clarabel. It adds
//! `solve_clarabel` and `CLARABEL_TOL`: the same dense QP solved by clarabel's
//! interior-point method, the independent oracle of the tests. The crate's tests and
//! benches turn it on themselves (a dev-dependency of the crate on itself with the
//! feature), so `cargo test -p diffqp` and `cargo bench -p diffqp` need no flag
//! (`cargo bench -p diffqp --features clarabel` is the same).
//!
//! ```
//! use diffqp::{DenseGrads, DenseQp, DenseSolution, DenseSolver, Settings};
//! // min 1/2 |z|^2 + q^T z  s.t.  z_0 + z_1 <= 1,  z_0 >= 0
//! let (p, q) = ([1.0, 0.0, 0.0, 1.0], [-2.0, 0.0]);
//! let (g, h) = ([1.0, 1.0, -1.0, 0.0], [1.0, 0.0]);
//! let qp = DenseQp::new(&p, &q, &g, &h)?;
//! let mut solver = DenseSolver::new(Settings::default())?;
//! let mut sol = DenseSolution::new();
//! solver.solve(&qp, None, &mut sol)?;
//! assert_eq!(sol.active(), &[0]);
//! let mut grads = DenseGrads::new();
//! solver.backward(&qp, &sol, &[1.0, 0.0], &mut grads)?; // l = z_0
//! # Ok::<(), diffqp::QpError>(())
//! ```
//!
//! # Errors
//! Every failure is a [`QpError`]: mismatched dimensions, NaN or infinite entries, `P` not
//! symmetric, not positive definite or too ill-conditioned, an infeasible QP (hard ECBF
//! mode: the caller falls back to slack mode), invalid parameters or limits, data beyond
//! the range of f64. Nothing panics on user data.
//!
//! # Performance
//! Criterion medians (`cargo bench -p diffqp`) on an idle 2-core x86-64 machine, forward +
//! backward:
//!
//! | bench id | median |
//! |---|---|
//! | `ecbf_qp/fwd_bwd/m1` (one row, 2 inputs, `solve` returning the solution; measured with a former 704-byte solution; today's 384-byte one, built as a plain local and moved out once, takes about a fifth less, measured side by side) | 55.7 ns |
//! | `ecbf_qp/fwd_bwd_in_place/m1` (the same with `solve_in_place` into a reused solution) | 32.9 ns |
//! | `ecbf_qp/fwd_bwd/m1_box` (one row and box limits on both inputs) | 104.9 ns |
//! | `ecbf_qp/fwd_bwd/m32` (32 rows) | 4.46 us |
//! | `dense_qp/fwd_bwd/n3_m3` (measured before the size-specialised loop below, which takes 31 % off side by side) | 509 ns |
//!
//! The dense solver's active-set loop has size-specialised copies for up to 12 variables
//! (the number of variables a compile-time constant, so its short loops unroll); they
//! compute the same bits as the general loop, which larger problems run.
//! The slack ECBF-QP with two or more rows fills its dual LCP with the input dimension a
//! compile-time constant too (the same bits).

mod adjoint;
pub mod dense;
pub mod ecbf;
mod error;
mod gi;
mod linalg;
#[cfg(feature = "clarabel")]
mod oracle;
mod scaling;
mod settings;

pub use dense::{DenseGrads, DenseQp, DenseSolution, DenseSolver, Status};
pub use ecbf::{
    ActiveBounds, ActiveSet, D_MAX, EcbfGrads, EcbfQp, EcbfSolution, InputLimits, M_MAX, Mode,
    Slacks,
};
pub use error::{Infeasibility, QpError, Result};
#[cfg(feature = "clarabel")]
pub use oracle::{CLARABEL_TOL, solve_clarabel};
pub use settings::Settings;
