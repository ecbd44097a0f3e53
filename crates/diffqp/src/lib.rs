//! A differentiable dense QP layer: exact active-set forward, KKT-adjoint backward, a
//! structured fast path for the ECBF-QP safety filter, and a clarabel adapter (DESIGN 2.5,
//! 4, 5).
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
//! The ECBF-QP of the paper (`min |u - u_perf|^2 + zeta |delta|^2` s.t.
//! `a_j . u + b_j + delta_j >= 0`, or without slack at test time) has a diagonal Hessian;
//! [`EcbfQp`] solves and differentiates it in stack buffers (closed form for one row),
//! with results equal to the generic path's ([`ecbf`]).
//!
//! [`solve_clarabel`] solves the same dense QP by clarabel's interior-point method: the
//! independent oracle of the tests, and the solver for problems the active-set path should
//! not take.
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
//! symmetric or not positive definite, an infeasible QP (hard ECBF mode: the caller falls
//! back to slack mode), invalid parameters. Nothing panics on user data.
//!
//! # Performance
//! Criterion medians on the 2-core development machine, measured with
//! `cargo bench -p diffqp -- --warm-up-time 1 --measurement-time 3` while other jobs shared
//! it (load average about 4, so these are pessimistic; the quietest run gave 58 ns for
//! `m1`):
//!
//! | benchmark | what | median |
//! |---|---|---|
//! | `ecbf_qp/fwd_bwd/m1` | slack ECBF-QP, `d = 2`, 1 row, forward + backward | 70 ns |
//! | `ecbf_qp/fwd_bwd/m2` | same, 2 rows, warm-started | 215 ns |
//! | `ecbf_qp/fwd_bwd/m8` | same, 8 rows, warm-started | 0.60 us |
//! | `dense_qp/fwd_bwd/n3_m3` | generic path, cold start, forward + backward | 0.49 us |
//! | `dense_qp/fwd_bwd/n9_m11` | generic path, cold start, forward + backward | 3.65 us |
//! | `clarabel/fwd/n3_m3` | clarabel forward only (incl. setup), same problem | 58.6 us |
//! | `clarabel/fwd/n9_m11` | clarabel forward only (incl. setup), same problem | 130 us |
//!
//! Forward + backward is thus about 120x (`n3_m3`) and 36x (`n9_m11`) faster than
//! clarabel's forward alone on the same problem. For comparison (DESIGN 6): cvxpylayers
//! 2.5-9 ms, proxsuite's QPLayer about 39 us per forward + backward of this QP.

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
};
pub use error::{Infeasibility, QpError, Result};
#[cfg(feature = "clarabel")]
pub use oracle::{CLARABEL_TOL, solve_clarabel};
pub use settings::Settings;
