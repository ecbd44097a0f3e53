//! Continuous-time LQR from the algebraic Riccati equation.
//!
//! For `x' = A x + B u` and the cost `int x^T Q x + u^T R u dt`, the optimal feedback is
//! `u = -K x` with `K = R^{-1} B^T P` and `P` the stabilising solution of
//! `A^T P + P A - P B R^{-1} B^T P + Q = 0`.
//!
//! Method (one-off dense linear algebra with faer):
//! 1. the **matrix sign function** of the Hamiltonian `H = [[A, -S], [-Q, -A^T]]`
//!    (`S = B R^{-1} B^T`) by the scaled Newton iteration `Z <- (mu Z + Z^{-1}/mu)/2`
//!    (real arithmetic, insensitive to repeated eigenvalues such as the identical axes of a
//!    planar chain). The stable invariant subspace is `range [I; P]`, so
//!    `(sign(H) + I) [I; P] = 0`, solved for `P` in the least-squares sense;
//! 2. two **Newton-Kleinman** refinement steps (`(A - S P)^T X + X (A - S P) = -Res(P)`,
//!    a Lyapunov equation solved through its Kronecker form, for `n <= 32`);
//! 3. a **residual check** (relative Frobenius residual `<= 1e-8`, see [`Lqr::residual`])
//!    and a check that `A - B K` is Hurwitz.
//!
//! Eigenvalues of `H` on the imaginary axis (`(A, B)` not stabilisable or `(Q, A)` not
//! detectable) make the sign iteration fail to converge, which is reported as
//! [`Error::RiccatiNoConvergence`].

use faer::linalg::solvers::DenseSolveCore;
use faer::prelude::*;
use faer::{Mat, MatRef, Side};

use crate::ad::{Dual, jacobian};
use crate::error::{check_finite, check_len};
use crate::{Error, LinearFeedback, Result, System};

/// Relative residual above which a Riccati solution is rejected.
pub const RICCATI_TOLERANCE: f64 = 1e-8;

/// Largest state dimension for which the Newton-Kleinman refinement (an `n^2 x n^2` solve)
/// runs; above it the sign-function solution is used as is (still residual-checked).
const MAX_REFINE_DIM: usize = 32;

/// A continuous-time LQR solution: gain `K` (`m x n`), Riccati solution `P` (`n x n`).
#[derive(Debug, Clone)]
pub struct Lqr {
    k: Mat<f64>,
    p: Mat<f64>,
    /// `K` row-major, for the allocation-free feedback.
    k_row_major: Vec<f64>,
    residual: f64,
    abs_residual: f64,
    abscissa: f64,
}

impl Lqr {
    /// The gain `K = R^{-1} B^T P` (`m x n`), `u = -K x`.
    pub fn k(&self) -> MatRef<'_, f64> {
        self.k.as_ref()
    }

    /// `K` row-major (`m x n`, entry `(i, j)` at `i * n + j`).
    pub fn k_row_major(&self) -> &[f64] {
        &self.k_row_major
    }

    /// The stabilising Riccati solution `P` (`n x n`, symmetric).
    pub fn p(&self) -> MatRef<'_, f64> {
        self.p.as_ref()
    }

    /// Relative Frobenius residual
    /// `||A^T P + P A - P S P + Q|| / max(1, ||Q|| + 2 ||A|| ||P|| + ||P S P||)`.
    pub fn residual(&self) -> f64 {
        self.residual
    }

    /// Absolute Frobenius residual `||A^T P + P A - P S P + Q||`.
    pub fn abs_residual(&self) -> f64 {
        self.abs_residual
    }

    /// Largest real part of the eigenvalues of `A - B K` (negative: Hurwitz).
    pub fn closed_loop_abscissa(&self) -> f64 {
        self.abscissa
    }

    /// State dimension `n`.
    pub fn state_dim(&self) -> usize {
        self.k.ncols()
    }

    /// Input dimension `m`.
    pub fn input_dim(&self) -> usize {
        self.k.nrows()
    }

    /// The performance control `u = -K (x - x_goal)` written into `u` (length `m`).
    /// Allocation-free.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`], [`Error::NonFinite`] in `x` or `x_goal`.
    pub fn feedback(&self, x: &[f64], x_goal: &[f64], u: &mut [f64]) -> Result<()> {
        let (m, n) = (self.input_dim(), self.state_dim());
        check_len("x", x, n)?;
        check_len("x_goal", x_goal, n)?;
        check_len("u", u, m)?;
        check_finite("x", x)?;
        check_finite("x_goal", x_goal)?;
        for (i, ui) in u.iter_mut().enumerate() {
            let row = &self.k_row_major[i * n..(i + 1) * n];
            *ui = -row
                .iter()
                .zip(x.iter().zip(x_goal))
                .map(|(k, (xi, gi))| k * (xi - gi))
                .sum::<f64>();
        }
        Ok(())
    }

    /// Vector-Jacobian product of [`feedback`](Self::feedback) with respect to `x`:
    /// **adds** `-K^T u_bar` to `x_bar` (the gradient with respect to `x_goal` is its
    /// negative). Allocation-free.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`], [`Error::NonFinite`] in `u_bar`.
    pub fn feedback_vjp(&self, u_bar: &[f64], x_bar: &mut [f64]) -> Result<()> {
        let (m, n) = (self.input_dim(), self.state_dim());
        check_len("u_bar", u_bar, m)?;
        check_len("x_bar", x_bar, n)?;
        check_finite("u_bar", u_bar)?;
        for (i, ub) in u_bar.iter().enumerate() {
            let row = &self.k_row_major[i * n..(i + 1) * n];
            for (xb, k) in x_bar.iter_mut().zip(row) {
                *xb -= k * ub;
            }
        }
        Ok(())
    }
}

fn frob(m: MatRef<'_, f64>) -> f64 {
    let mut s = 0.0;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            s += m[(i, j)] * m[(i, j)];
        }
    }
    s.sqrt()
}

fn check_shape(name: &'static str, m: MatRef<'_, f64>, rows: usize, cols: usize) -> Result<()> {
    if m.nrows() == rows && m.ncols() == cols {
        Ok(())
    } else {
        Err(Error::ShapeMismatch {
            name,
            rows: m.nrows(),
            cols: m.ncols(),
            expected_rows: rows,
            expected_cols: cols,
        })
    }
}

fn check_mat_finite(name: &'static str, m: MatRef<'_, f64>) -> Result<()> {
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            let value = m[(i, j)];
            if !value.is_finite() {
                return Err(Error::NonFinite {
                    name,
                    index: i * m.ncols() + j,
                    value,
                });
            }
        }
    }
    Ok(())
}

/// Checks symmetry (to `1e-10` relative to the largest entry) and returns the symmetrised
/// matrix with its smallest eigenvalue.
fn symmetric_part(name: &'static str, m: MatRef<'_, f64>) -> Result<(Mat<f64>, f64)> {
    let n = m.nrows();
    let scale = m.norm_max().max(1.0);
    for i in 0..n {
        for j in (i + 1)..n {
            if (m[(i, j)] - m[(j, i)]).abs() > 1e-10 * scale {
                return Err(Error::NotSymmetric {
                    name,
                    row: i,
                    col: j,
                    value: m[(i, j)],
                    transposed: m[(j, i)],
                });
            }
        }
    }
    let sym = Mat::from_fn(n, n, |i, j| 0.5 * (m[(i, j)] + m[(j, i)]));
    let eig = sym
        .self_adjoint_eigenvalues(Side::Lower)
        .map_err(|_| Error::EigenFailed { what: name })?;
    let min = eig.iter().copied().fold(f64::INFINITY, f64::min);
    Ok((sym, min))
}

/// Solves the continuous-time algebraic Riccati equation
/// `A^T P + P A - P B R^{-1} B^T P + Q = 0` for its stabilising solution `P` and returns
/// the LQR gain `K = R^{-1} B^T P` with diagnostics (module docs give the method).
///
/// Shapes: `a` `n x n`, `b` `n x m`, `q` `n x n` symmetric positive semidefinite, `r`
/// `m x m` symmetric positive definite (symmetry is checked to `1e-10` relative to the
/// largest entry, then the symmetric part is used).
///
/// # Errors
/// [`Error::ShapeMismatch`], [`Error::NonFinite`], [`Error::NotSymmetric`],
/// [`Error::NotPositiveSemidefinite`] (`Q`), [`Error::NotPositiveDefinite`] (`R`),
/// [`Error::RiccatiNoConvergence`], [`Error::NoStabilisingSolution`],
/// [`Error::RiccatiResidual`], [`Error::NotHurwitz`],
/// [`Error::EigenFailed`].
///
/// # Example
/// ```
/// use dynamics::lqr;
/// use faer::Mat;
/// // Scalar integrator x' = u with Q = 4, R = 1: P = 2, K = 2.
/// let a = Mat::<f64>::zeros(1, 1);
/// let b = Mat::<f64>::identity(1, 1);
/// let q = Mat::from_fn(1, 1, |_, _| 4.0);
/// let r = Mat::<f64>::identity(1, 1);
/// let sol = lqr(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref())?;
/// assert!((sol.k()[(0, 0)] - 2.0).abs() < 1e-12);
/// # Ok::<(), dynamics::Error>(())
/// ```
pub fn lqr(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
) -> Result<Lqr> {
    let n = a.nrows();
    let m = b.ncols();
    check_shape("A", a, n, n)?;
    check_shape("B", b, n, m)?;
    check_shape("Q", q, n, n)?;
    check_shape("R", r, m, m)?;
    check_mat_finite("A", a)?;
    check_mat_finite("B", b)?;
    check_mat_finite("Q", q)?;
    check_mat_finite("R", r)?;
    let (q, q_min) = symmetric_part("Q", q)?;
    if q_min < -1e-10 * q.norm_max().max(1.0) {
        return Err(Error::NotPositiveSemidefinite {
            name: "Q",
            min_eigenvalue: q_min,
        });
    }
    let (r, r_min) = symmetric_part("R", r)?;
    let not_pd = Error::NotPositiveDefinite {
        name: "R",
        min_eigenvalue: r_min,
    };
    if r_min <= 0.0 {
        return Err(not_pd);
    }
    let r_llt = r.llt(Side::Lower).map_err(|_| not_pd)?;

    // R^{-1} B^T (m x n) and S = B R^{-1} B^T (n x n).
    let rinv_bt = r_llt.solve(b.transpose());
    let s = b * rinv_bt.as_ref();

    let mut p = sign_function_solution(a, s.as_ref(), q.as_ref())?;
    if n <= MAX_REFINE_DIM {
        for _ in 0..2 {
            let res = riccati_residual(a, s.as_ref(), q.as_ref(), p.as_ref());
            let ac = a - s.as_ref() * p.as_ref();
            let x = solve_lyapunov(ac.as_ref(), res.as_ref());
            let cand = Mat::from_fn(n, n, |i, j| p[(i, j)] + 0.5 * (x[(i, j)] + x[(j, i)]));
            let cand_res = riccati_residual(a, s.as_ref(), q.as_ref(), cand.as_ref());
            // A refinement step is kept only if it helps (it cannot hurt near the solution,
            // but a singular Lyapunov operator would produce garbage).
            if frob(cand_res.as_ref()).is_finite() && frob(cand_res.as_ref()) < frob(res.as_ref()) {
                p = cand;
            } else {
                break;
            }
        }
    }

    let res = riccati_residual(a, s.as_ref(), q.as_ref(), p.as_ref());
    let abs_residual = frob(res.as_ref());
    let psp = p.as_ref() * s.as_ref() * p.as_ref();
    let scale = (frob(q.as_ref()) + 2.0 * frob(a) * frob(p.as_ref()) + frob(psp.as_ref())).max(1.0);
    let residual = abs_residual / scale;
    if residual.is_nan() || residual > RICCATI_TOLERANCE {
        return Err(Error::RiccatiResidual {
            residual,
            tolerance: RICCATI_TOLERANCE,
        });
    }

    let k = rinv_bt.as_ref() * p.as_ref();
    let acl = a - b * k.as_ref();
    let eig = acl
        .eigenvalues()
        .map_err(|_| Error::EigenFailed { what: "A - B K" })?;
    let abscissa = eig.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
    if abscissa.is_nan() || abscissa >= 0.0 {
        return Err(Error::NotHurwitz {
            max_real_part: abscissa,
        });
    }
    let k_row_major = (0..m)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| k[(i, j)])
        .collect();
    Ok(Lqr {
        k,
        p,
        k_row_major,
        residual,
        abs_residual,
        abscissa,
    })
}

/// `A^T P + P A - P S P + Q`.
fn riccati_residual(
    a: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    p: MatRef<'_, f64>,
) -> Mat<f64> {
    let atp = a.transpose() * p;
    let psp = p * s * p;
    let n = a.nrows();
    Mat::from_fn(n, n, |i, j| {
        atp[(i, j)] + atp[(j, i)] - psp[(i, j)] + q[(i, j)]
    })
}

/// Solves `Ac^T X + X Ac = -Res` through the Kronecker form (column-major `vec`).
fn solve_lyapunov(ac: MatRef<'_, f64>, res: MatRef<'_, f64>) -> Mat<f64> {
    let n = ac.nrows();
    let nn = n * n;
    // Unknown X[(k, l)] at l * n + k; equation (i, j) at j * n + i.
    // (Ac^T X)_{ij} = sum_k Ac_{ki} X_{kj};  (X Ac)_{ij} = sum_l X_{il} Ac_{lj}.
    let mut op = Mat::<f64>::zeros(nn, nn);
    for j in 0..n {
        for i in 0..n {
            let row = j * n + i;
            for k in 0..n {
                op[(row, j * n + k)] += ac[(k, i)];
            }
            for l in 0..n {
                op[(row, l * n + i)] += ac[(l, j)];
            }
        }
    }
    let rhs = Mat::from_fn(nn, 1, |idx, _| -res[(idx % n, idx / n)]);
    let sol = op.partial_piv_lu().solve(rhs.as_ref());
    Mat::from_fn(n, n, |i, j| sol[(j * n + i, 0)])
}

/// The stabilising Riccati solution from the matrix sign function of the Hamiltonian.
fn sign_function_solution(
    a: MatRef<'_, f64>,
    s: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
) -> Result<Mat<f64>> {
    const MAX_ITER: usize = 100;
    let n = a.nrows();
    let n2 = 2 * n;
    let mut z = Mat::from_fn(n2, n2, |i, j| match (i < n, j < n) {
        (true, true) => a[(i, j)],
        (true, false) => -s[(i, j - n)],
        (false, true) => -q[(i - n, j)],
        (false, false) => -a[(j - n, i - n)],
    });
    let mut scaling = true;
    let mut prev_change = f64::INFINITY;
    let mut change = f64::INFINITY;
    let mut converged = false;
    for iteration in 0..MAX_ITER {
        let zinv = z.partial_piv_lu().inverse();
        let (nz, nzinv) = (frob(z.as_ref()), frob(zinv.as_ref()));
        if !(nzinv.is_finite() && nz > 0.0) {
            // Singular iterate: an eigenvalue of H at (or rounded onto) zero.
            return Err(Error::RiccatiNoConvergence {
                iterations: iteration,
                change,
            });
        }
        let mu = if scaling { (nzinv / nz).sqrt() } else { 1.0 };
        let znew = Mat::from_fn(n2, n2, |i, j| 0.5 * (mu * z[(i, j)] + zinv[(i, j)] / mu));
        let diff = Mat::from_fn(n2, n2, |i, j| znew[(i, j)] - z[(i, j)]);
        change = frob(diff.as_ref()) / frob(znew.as_ref());
        z = znew;
        if change < 1e-2 {
            // Close to convergence: unscaled Newton converges quadratically.
            scaling = false;
        }
        if change <= 1e-13 || (change < 1e-8 && change >= prev_change) {
            converged = true;
            break;
        }
        prev_change = change;
    }
    if !converged {
        return Err(Error::RiccatiNoConvergence {
            iterations: MAX_ITER,
            change,
        });
    }
    // (W + I) [I; P] = 0  =>  [W12; W22 + I] P = -[W11 + I; W21].
    let lhs = Mat::from_fn(n2, n, |i, j| {
        z[(i, j + n)] + if i == j + n { 1.0 } else { 0.0 }
    });
    let rhs = Mat::from_fn(n2, n, |i, j| -(z[(i, j)] + if i == j { 1.0 } else { 0.0 }));
    let p = lhs.qr().solve_lstsq(rhs.as_ref());
    let p = Mat::from_fn(n, n, |i, j| 0.5 * (p[(i, j)] + p[(j, i)]));
    let mut finite = true;
    for i in 0..n {
        for j in 0..n {
            finite &= p[(i, j)].is_finite();
        }
    }
    if !finite {
        return Err(Error::NoStabilisingSolution);
    }
    Ok(p)
}

/// The LQR state feedback of a [`System`] linearised at the equilibrium `(x_ref, u_ref)`:
/// `A = d(f + g u)/dx`, `B = g(x_ref)` (by forward-mode AD, exact for linear systems such
/// as the integrator chain), weights `Q = diag(q_diag)`, `R = diag(r_diag)`, and
/// `u = u_ref - K (x - x_ref)` with `K` from [`lqr`].
///
/// # Errors
/// [`Error::NonFinite`], [`Error::NotEquilibrium`] when `f(x_ref) + g(x_ref) u_ref` is not
/// zero (relative to the size of its terms, `1e-9`), and those of [`lqr`].
///
/// # Example
/// ```
/// use dynamics::{Controller, DoubleIntegrator2D, lqr_feedback};
/// let di = DoubleIntegrator2D::new(0.02)?;
/// let (k, _) = lqr_feedback(&di, &[1.0, 0.0, 0.0, 0.0], &[0.0; 2], &[1.0; 4], &[1.0; 2])?;
/// // Q = I, R = I per axis: K = [1, sqrt(3)].
/// assert!((k.gain()[0][0] - 1.0).abs() < 1e-10 && (k.gain()[0][2] - 3f64.sqrt()).abs() < 1e-10);
/// assert_eq!(k.control(&[1.0, 0.0, 0.0, 0.0]), [0.0, 0.0]);
/// # Ok::<(), dynamics::Error>(())
/// ```
pub fn lqr_feedback<Sys: System<N, M> + ?Sized, const N: usize, const M: usize>(
    sys: &Sys,
    x_ref: &[f64; N],
    u_ref: &[f64; M],
    q_diag: &[f64; N],
    r_diag: &[f64; M],
) -> Result<(LinearFeedback<N, M>, Lqr)> {
    check_finite("x_ref", x_ref)?;
    check_finite("u_ref", u_ref)?;
    let (phi, jac) = jacobian(x_ref, |x| {
        let u: [Dual<f64, N>; M] = u_ref.map(Dual::constant);
        sys.vector_field(x, &u)
    });
    let g = sys.input_matrix(x_ref);
    let f = sys.drift(x_ref);
    for i in 0..N {
        let scale: f64 = f[i].abs()
            + g[i]
                .iter()
                .zip(u_ref)
                .map(|(a, b)| (a * b).abs())
                .sum::<f64>();
        if phi[i].abs() > 1e-9 * scale.max(f64::MIN_POSITIVE) && phi[i] != 0.0 {
            return Err(Error::NotEquilibrium {
                index: i,
                value: phi[i],
            });
        }
    }
    let a = Mat::from_fn(N, N, |i, j| jac[i][j]);
    let b = Mat::from_fn(N, M, |i, j| g[i][j]);
    let q = Mat::from_fn(N, N, |i, j| if i == j { q_diag[i] } else { 0.0 });
    let r = Mat::from_fn(M, M, |i, j| if i == j { r_diag[i] } else { 0.0 });
    let sol = lqr(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref())?;
    let gain: [[f64; N]; M] = std::array::from_fn(|i| std::array::from_fn(|j| sol.k()[(i, j)]));
    Ok((LinearFeedback::new(gain, *x_ref, *u_ref)?, sol))
}
