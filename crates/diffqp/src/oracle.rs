//! Adapter to clarabel (interior point, Goedel et al.): the same dense QP solved by an
//! independent method. It is the oracle of this crate's tests and the fallback for
//! problems the active-set path should not take (large `n`, or when a second opinion is
//! wanted); its solution can be differentiated by [`crate::DenseSolver::backward`].
//!
//! Mapping (clarabel's form `min 1/2 x^T P x + q^T x`, `A x + s = b`, `s in K`):
//! `A = [A_eq; G]`, `b = [b_eq; h]`, `K = {0}^{n_eq} x R_+^m`; `P` is passed upper
//! triangular; clarabel's duals `z` satisfy `P x + q + A^T z = 0`, so they are
//! `[nu; lambda]` directly.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
    ZeroConeT,
};

use crate::dense::{DenseQp, DenseSolution};
use crate::error::{Infeasibility, QpError, Result};
use crate::linalg::cholesky;
use crate::settings::Settings;

/// Gap and feasibility tolerance handed to clarabel (its default is `1e-8`; the tests
/// compare with the exact active-set solution to `1e-7`).
pub const CLARABEL_TOL: f64 = 1e-10;

/// Solve `qp` with clarabel (verbose off, tolerances [`CLARABEL_TOL`]; should clarabel stall,
/// it is retried without equilibration and then with its default `1e-8` tolerances,
/// accepting a reduced-accuracy solution); the active set and status are then classified
/// by the combined test of `settings`.
///
/// # Errors
/// [`QpError::NotPositiveDefinite`] (checked first, by Cholesky),
/// [`QpError::Infeasible`] with [`Infeasibility::Certificate`], [`QpError::Clarabel`] for
/// any other non-solved status.
///
/// # Example
/// ```
/// use diffqp::{DenseQp, Settings, solve_clarabel};
/// let qp = DenseQp::new(&[1.0, 0.0, 0.0, 1.0], &[-1.0, -1.0], &[1.0, 1.0], &[1.0])?;
/// let sol = solve_clarabel(&qp, &Settings::default())?;
/// assert!((sol.z()[0] - 0.5).abs() < 1e-7 && (sol.lambda()[0] - 0.5).abs() < 1e-7);
/// # Ok::<(), diffqp::QpError>(())
/// ```
pub fn solve_clarabel(qp: &DenseQp<'_>, settings: &Settings) -> Result<DenseSolution> {
    let (n, m, n_eq) = (qp.n(), qp.m(), qp.n_eq());
    let mut l = vec![0.0; n * n];
    cholesky(n, qp.p(), &mut l)?;

    // Upper triangle of P, column by column.
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..n {
        for i in 0..=j {
            let v = qp.p()[i * n + j];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    let p = CscMatrix::new(n, n, colptr, rowval, nzval);

    let rows = n_eq + m;
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..n {
        for i in 0..rows {
            let v = if i < n_eq {
                qp.a()[i * n + j]
            } else {
                qp.g()[(i - n_eq) * n + j]
            };
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(rows, n, colptr, rowval, nzval);
    let mut b = Vec::with_capacity(rows);
    b.extend_from_slice(qp.b());
    b.extend_from_slice(qp.h());
    let mut cones: Vec<SupportedConeT<f64>> = Vec::with_capacity(2);
    if n_eq > 0 {
        cones.push(ZeroConeT(n_eq));
    }
    if m > 0 {
        cones.push(NonnegativeConeT(m));
    }

    // First with tight tolerances. clarabel can stall (iteration limit, insufficient
    // progress) on degenerate problems, and occasionally because of its equilibration;
    // then again without equilibration, and finally with its default tolerances,
    // accepting a reduced-accuracy solution.
    let mut last = SolverStatus::Unsolved;
    for (tol, equilibrate, accept_almost) in [
        (CLARABEL_TOL, true, false),
        (CLARABEL_TOL, false, false),
        (1e-8, false, true),
    ] {
        let clarabel_settings = DefaultSettings {
            verbose: false,
            tol_gap_abs: tol,
            tol_gap_rel: tol,
            tol_feas: tol,
            max_iter: 200,
            equilibrate_enable: equilibrate,
            ..DefaultSettings::default()
        };
        let mut solver = DefaultSolver::new(&p, qp.q(), &a, &b, &cones, clarabel_settings)
            .map_err(|e| QpError::Clarabel(e.to_string()))?;
        solver.solve();
        let sol = &solver.solution;
        last = sol.status;
        match sol.status {
            SolverStatus::Solved => {}
            SolverStatus::AlmostSolved if accept_almost => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Err(QpError::Infeasible(Infeasibility::Certificate));
            }
            _ => continue,
        }
        let nu = &sol.z[..n_eq];
        let lambda: Vec<f64> = sol.z[n_eq..].iter().map(|&v| v.max(0.0)).collect();
        return DenseSolution::from_primal_dual(qp, &sol.x, &lambda, nu, settings);
    }
    Err(QpError::Clarabel(format!("{last:?}")))
}
