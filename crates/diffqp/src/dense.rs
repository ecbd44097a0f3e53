//! The generic dense QP layer: exact forward by the Goldfarb-Idnani active-set method,
//! backward by the KKT adjoint on the active set.
//!
//! Problem (`P` symmetric positive definite, `n >= 1` variables, `m >= 0` inequality and
//! `n_eq >= 0` equality rows):
//!
//! ```text
//! min_z 1/2 z^T P z + q^T z   s.t.   G z <= h,   A z = b
//! ```
//!
//! with Lagrangian `1/2 z^T P z + q^T z + lambda^T (G z - h) + nu^T (A z - b)`, so
//! `P z + q + G^T lambda + A^T nu = 0` and `lambda >= 0` at the solution.
//!
//! # Scale invariance
//! Every solve first equilibrates the problem by powers of two (exact in binary floating
//! point): each row of `G` and `A` is divided by the power of two nearest its largest
//! coefficient, the objective by the power of two nearest the geometric mean of the
//! extreme diagonal entries of `P`. The solution does not depend on how the rows or the
//! objective were scaled (up to rounding), and rows with coefficients near `1e200` or
//! `1e-200` are as good as rows near 1. Every test below is relative to the magnitudes of
//! the row (or pivot) it is about; no absolute constant enters any of them.
//!
//! # Active set
//! Row `i` is *active* iff `lambda_i M_ii + (G z - h)_i > active_tol * rho_i` with
//! `M_ii = G_i P^{-1} G_i^T` and `rho_i = |h_i| + sum_j |G_ij| (|z_j| + |zhat_j|) +
//! lambda_i M_ii`, `zhat = -P^{-1} q` the unconstrained minimiser (the
//! combined test, see [`Settings::active_tol`]: `lambda_i M_ii` is how far the row would be
//! violated if its multiplier were released, so both terms are in the row's units). Rows
//! with `|lambda_i M_ii + (G z - h)_i| <= active_tol * rho_i` are *weakly active*: the
//! constraint holds with equality but its multiplier is zero, the solution map has a kink
//! there and the solution reports [`Status::Degenerate`].
//!
//! # Never silently wrong
//! After the active-set iterations the returned `z` is checked against every row: a
//! relative violation `(G z - h)_i / (|h_i| + sum_j |G_ij| (|z_j| + |zhat_j|)) > active_tol`
//! (likewise `|A z - b|_k` for the equalities) is the error
//! [`QpError::Inaccurate`], never a returned solution. `P` is factorised with the pivot test
//! of its Jacobi scaling: [`QpError::NotPositiveDefinite`] when it is not positive definite
//! to working precision, [`QpError::IllConditioned`] when it is, but its scaled condition
//! number exceeds about `1e12`. Overflow of a derived quantity is [`QpError::Range`] or
//! [`QpError::Numerical`].
//!
//! # Backward
//! Given `z_bar = dl/dz`, with `C = [A; G_S]` the equality rows and the active rows `S`,
//! solve `[P C^T; C 0] [d_z; d_lam] = [-z_bar; 0]` (OptNet's sign convention) and return
//!
//! ```text
//! dq = d_z                      dP = 1/2 (d_z z^T + z d_z^T)
//! dG_i = d_lam_i z^T + lambda_i d_z^T,   dh_i = -d_lam_i        (i in S; zero otherwise)
//! dA_k = d_nu_k  z^T + nu_k     d_z^T,   db_k = -d_nu_k
//! ```
//!
//! `dG` is the corrected OptNet formula (OptNet's printed `grad_G` squares `lambda`); `dP` treats
//! the entries of `P` as independent in `1/2 sum P_ij z_i z_j` and is therefore symmetric.
//!
//! **One-sided convention at weakly active rows**: they are treated as *inactive* (zero
//! `dG_i`, `dh_i`). The result is the derivative of the branch of the solution map on which
//! those rows stay slack, i.e. the one-sided directional derivative for every perturbation
//! under which they become strictly inactive (for `h_i`: the derivative from the right,
//! loosening the row).
//!
//! When the backward follows the forward of the same problem on the same
//! [`DenseSolver`] and the active set is the working set, it reuses the forward's
//! factorisation: `d_z = -J_2 J_2^T z_bar`, `d_lam = R^{-1} J_1^T z_bar` (sign per row
//! form), `O(n^2)`; otherwise it factorises from scratch (Cholesky of `P`, QR of the
//! active rows, with the rank handling below). Both give the same result up to rounding
//! (tested).
//!
//! **Rank-deficient active set** (parallel rows, more active rows than variables, possible
//! when the solution comes from another solver through
//! [`DenseSolution::from_primal_dual`]; the Goldfarb-Idnani working set itself is always
//! independent): rows are processed equalities first, then active inequalities by
//! decreasing force `lambda_i max_j |G_ij|` (ties by the lower index first; the force, unlike
//! `lambda_i`, does not change when a row is rescaled); a row dependent on the rows kept
//! before it (see
//! [`Settings::dependence_tol`]) is dropped and its multiplier is moved exactly onto the
//! rows it is a combination of. The gradient is then that of the QP without the dropped
//! rows: always finite, and the one-sided derivative for perturbations that loosen the
//! dropped rows whenever the transferred multipliers stay non-negative.

use crate::adjoint::{Adjoint, kkt_adjoint};
use crate::error::{QpError, Result, check_finite, check_len, check_slice};
use crate::gi;
use crate::linalg::{cholesky, dot, residual, residual_scaled, solve_lower, solve_lower_t};
use crate::scaling::Scaled;
use crate::settings::Settings;

/// Relative symmetry tolerance for `P` (of `max |P_ij|`).
const SYMMETRY_TOL: f64 = 1e-10;

/// Why the solution is reported the way it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Status {
    /// Optimal and strictly complementary: every row is clearly active or clearly
    /// inactive, so the backward is the true derivative (the Goldfarb-Idnani working set
    /// is also linearly independent; for a [`DenseSolution::from_primal_dual`] solution
    /// dependent active rows are not detected here but handled by the backward as
    /// documented above).
    Optimal,
    /// Optimal, but at least one row is weakly active (`lambda_i ~ 0` and
    /// `(G z - h)_i ~ 0`): the backward is the documented one-sided derivative.
    Degenerate,
}

/// A borrowed, validated dense QP (all matrices row-major).
///
/// Construction checks the lengths, finiteness and the symmetry of `P`; positive
/// definiteness is checked by the solvers' Cholesky factorisation.
#[derive(Debug, Clone, Copy)]
pub struct DenseQp<'a> {
    n: usize,
    m: usize,
    n_eq: usize,
    p: &'a [f64],
    q: &'a [f64],
    g: &'a [f64],
    h: &'a [f64],
    a: &'a [f64],
    b: &'a [f64],
}

impl<'a> DenseQp<'a> {
    /// `min 1/2 z^T P z + q^T z s.t. G z <= h` with `n = q.len()`, `m = h.len()`;
    /// `p` is `n x n` and `g` is `m x n`, both row-major.
    ///
    /// # Errors
    /// [`QpError::InvalidParameter`] if `n = 0`, [`QpError::Dimension`] for wrong lengths,
    /// [`QpError::NonFinite`] for NaN or infinite entries, [`QpError::NotSymmetric`].
    ///
    /// # Example
    /// ```
    /// use diffqp::DenseQp;
    /// // min 1/2 |z|^2 - z_0  s.t.  z_0 <= 0.5
    /// let qp = DenseQp::new(&[1.0, 0.0, 0.0, 1.0], &[-1.0, 0.0], &[1.0, 0.0], &[0.5])?;
    /// assert_eq!((qp.n(), qp.m(), qp.n_eq()), (2, 1, 0));
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn new(p: &'a [f64], q: &'a [f64], g: &'a [f64], h: &'a [f64]) -> Result<Self> {
        let n = q.len();
        let m = h.len();
        if n == 0 {
            return Err(QpError::InvalidParameter {
                name: "n",
                value: 0.0,
                reason: "the QP needs at least one variable (q is empty)",
            });
        }
        check_slice("P", p, n * n)?;
        check_finite("q", q)?;
        check_slice("G", g, m * n)?;
        check_finite("h", h)?;
        let scale = p.iter().fold(0.0_f64, |s, v| s.max(v.abs()));
        for i in 0..n {
            for j in i + 1..n {
                let (upper, lower) = (p[i * n + j], p[j * n + i]);
                if (upper - lower).abs() > SYMMETRY_TOL * scale {
                    return Err(QpError::NotSymmetric {
                        row: i,
                        col: j,
                        upper,
                        lower,
                    });
                }
            }
        }
        Ok(Self {
            n,
            m,
            n_eq: 0,
            p,
            q,
            g,
            h,
            a: &[],
            b: &[],
        })
    }

    /// Add equality rows `A z = b` (`a` is `n_eq x n` row-major, `n_eq = b.len()`).
    ///
    /// # Errors
    /// [`QpError::Dimension`], [`QpError::NonFinite`].
    ///
    /// # Example
    /// ```
    /// use diffqp::DenseQp;
    /// let qp = DenseQp::new(&[1.0, 0.0, 0.0, 1.0], &[0.0, 0.0], &[], &[])?
    ///     .with_equalities(&[1.0, 1.0], &[1.0])?;
    /// assert_eq!(qp.n_eq(), 1);
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn with_equalities(self, a: &'a [f64], b: &'a [f64]) -> Result<Self> {
        check_slice("A", a, b.len() * self.n)?;
        check_finite("b", b)?;
        Ok(Self {
            n_eq: b.len(),
            a,
            b,
            ..self
        })
    }

    /// Number of variables.
    pub fn n(&self) -> usize {
        self.n
    }
    /// Number of inequality rows.
    pub fn m(&self) -> usize {
        self.m
    }
    /// Number of equality rows.
    pub fn n_eq(&self) -> usize {
        self.n_eq
    }
    /// `P`, row-major `n x n`.
    pub fn p(&self) -> &'a [f64] {
        self.p
    }
    /// `q`.
    pub fn q(&self) -> &'a [f64] {
        self.q
    }
    /// `G`, row-major `m x n`.
    pub fn g(&self) -> &'a [f64] {
        self.g
    }
    /// `h`.
    pub fn h(&self) -> &'a [f64] {
        self.h
    }
    /// `A`, row-major `n_eq x n`.
    pub fn a(&self) -> &'a [f64] {
        self.a
    }
    /// `b`.
    pub fn b(&self) -> &'a [f64] {
        self.b
    }

    /// Objective `1/2 z^T P z + q^T z` (no length check beyond `z.len() >= n`).
    pub fn objective(&self, z: &[f64]) -> f64 {
        let n = self.n;
        (0..n)
            .map(|i| {
                let pz: f64 = (0..n).map(|j| self.p[i * n + j] * z[j]).sum();
                z[i] * (0.5 * pz + self.q[i])
            })
            .sum()
    }
}

/// Primal-dual solution of a [`DenseQp`], reusable across calls (buffers keep their
/// capacity, so a solve into an already sized solution does not allocate).
#[derive(Debug, Clone, PartialEq)]
pub struct DenseSolution {
    z: Vec<f64>,
    lambda: Vec<f64>,
    nu: Vec<f64>,
    active: Vec<usize>,
    status: Status,
    iterations: usize,
}

impl Default for DenseSolution {
    fn default() -> Self {
        Self::new()
    }
}

impl DenseSolution {
    /// An empty solution to be filled by [`DenseSolver::solve`].
    ///
    /// # Example
    /// ```
    /// let sol = diffqp::DenseSolution::new();
    /// assert!(sol.z().is_empty());
    /// ```
    pub fn new() -> Self {
        Self {
            z: Vec::new(),
            lambda: Vec::new(),
            nu: Vec::new(),
            active: Vec::new(),
            status: Status::Optimal,
            iterations: 0,
        }
    }

    /// Wrap a primal-dual pair computed elsewhere (e.g. by clarabel, see `solve_clarabel`
    /// with the `clarabel` feature) so that [`DenseSolver::backward`] can differentiate
    /// it; the active set and status are determined by the combined test.
    ///
    /// # Errors
    /// [`QpError::Dimension`], [`QpError::NonFinite`], [`QpError::InvalidParameter`] if
    /// some `lambda_i < 0`, and the factorisation errors of `P`
    /// ([`QpError::NotPositiveDefinite`], [`QpError::IllConditioned`]) or [`QpError::Range`]
    /// for data beyond the range of f64.
    ///
    /// # Example
    /// ```
    /// use diffqp::{DenseQp, DenseSolution, Settings, Status};
    /// let qp = DenseQp::new(&[1.0], &[-1.0], &[1.0], &[0.5])?;
    /// let sol = DenseSolution::from_primal_dual(&qp, &[0.5], &[0.5], &[], &Settings::default())?;
    /// assert_eq!((sol.active(), sol.status()), (&[0usize][..], Status::Optimal));
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn from_primal_dual(
        qp: &DenseQp<'_>,
        z: &[f64],
        lambda: &[f64],
        nu: &[f64],
        settings: &Settings,
    ) -> Result<Self> {
        settings.validate()?;
        check_slice("z", z, qp.n)?;
        check_slice("lambda", lambda, qp.m)?;
        check_slice("nu", nu, qp.n_eq)?;
        if let Some(i) = lambda.iter().position(|&l| l < 0.0) {
            return Err(QpError::InvalidParameter {
                name: "lambda",
                value: lambda[i],
                reason: "multipliers of G z <= h must be non-negative",
            });
        }
        let n = qp.n;
        let mut scaled = Scaled::default();
        scaled.fill(qp)?;
        let mut l = vec![0.0; n * n];
        cholesky(n, &scaled.p, &mut l)?;
        let mut lambda_s = Vec::with_capacity(qp.m);
        for (i, (&li, &c)) in lambda.iter().zip(&scaled.row_scale).enumerate() {
            let v = li * scaled.sigma / c;
            if !v.is_finite() {
                return Err(QpError::Range {
                    name: "scaled lambda",
                    index: i,
                    value: v,
                });
            }
            lambda_s.push(v);
        }
        let mut sol = Self::new();
        sol.z.extend_from_slice(z);
        sol.lambda.extend_from_slice(lambda);
        sol.nu.extend_from_slice(nu);
        let mut zhat: Vec<f64> = scaled.q.iter().map(|q| -q).collect();
        solve_lower(n, &l, &mut zhat);
        solve_lower_t(n, &l, &mut zhat);
        // pull_i = lambda'_i M'_ii with M'_ii = |L^{-1} G'_i^T|^2.
        let mut pulls = vec![0.0; qp.m];
        let mut v = vec![0.0; n];
        for (i, (pull, &lam)) in pulls.iter_mut().zip(&lambda_s).enumerate() {
            if lam > 0.0 {
                v.copy_from_slice(&scaled.g[i * n..(i + 1) * n]);
                solve_lower(n, &l, &mut v);
                *pull = lam * dot(&v, &v);
            }
        }
        sol.status = classify_rows(&scaled, z, &zhat, &pulls, settings, false, &mut sol.active)?;
        Ok(sol)
    }

    /// The minimiser `z*` (`n`).
    pub fn z(&self) -> &[f64] {
        &self.z
    }
    /// Multipliers `lambda >= 0` of `G z <= h` (`m`).
    pub fn lambda(&self) -> &[f64] {
        &self.lambda
    }
    /// Multipliers `nu` of `A z = b` (`n_eq`; zero for redundant rows).
    pub fn nu(&self) -> &[f64] {
        &self.nu
    }
    /// Indices of the active inequality rows (combined test), increasing; pass them as the
    /// warm start of the next, similar QP.
    pub fn active(&self) -> &[usize] {
        &self.active
    }
    /// [`Status::Optimal`] or [`Status::Degenerate`].
    pub fn status(&self) -> Status {
        self.status
    }
    /// Add/drop steps the active-set method took (0 for [`DenseSolution::from_primal_dual`]).
    pub fn iterations(&self) -> usize {
        self.iterations
    }
}

/// The combined test (see [`Settings::active_tol`]) and the final feasibility check of
/// every inequality row of the equilibrated problem `s` at `z` (`zhat` the unconstrained
/// minimiser), with the scaled pulls `pulls_i = lambda'_i M'_ii`: fills `active`
/// (increasing) and returns the status. The test is invariant under the scaling, so this
/// is the test of the original problem.
/// `check = false` skips the feasibility check (a solution computed elsewhere).
fn classify_rows(
    s: &Scaled,
    z: &[f64],
    zhat: &[f64],
    pulls: &[f64],
    settings: &Settings,
    check: bool,
    active: &mut Vec<usize>,
) -> Result<Status> {
    let n = z.len();
    active.clear();
    let mut status = Status::Optimal;
    for (i, &pull) in pulls.iter().enumerate() {
        let (mut resid, mut magnitude) = residual(&s.g[i * n..(i + 1) * n], s.h[i], z, zhat);
        let mut pull = pull;
        if !(magnitude + pull).is_finite() {
            // The same tests on the row's terms scaled by 2^-4 (they are homogeneous).
            (resid, magnitude) = residual_scaled(&s.g[i * n..(i + 1) * n], s.h[i], z, zhat, SHRINK);
            pull *= SHRINK;
            check_measurable(magnitude + pull)?;
        }
        if check && settings.violated(resid, magnitude) {
            return Err(QpError::Inaccurate {
                kind: "inequality",
                row: i,
                violation: resid / magnitude,
            });
        }
        let (is_active, weak) = settings.classify(pull, resid, magnitude);
        if is_active {
            active.push(i);
        }
        if weak {
            status = Status::Degenerate;
        }
    }
    Ok(status)
}

/// The power of two by which a row's terms are scaled when its magnitude overflows.
const SHRINK: f64 = 0.0625;

/// [`QpError::Numerical`] unless a row's magnitude (the scale its residual and multiplier
/// are measured against) is finite: beyond the range of f64 both tests would pass whatever
/// the residual (`x > tol * inf` is false), and a violated row would pass as satisfied or
/// a binding one as inactive.
fn check_measurable(magnitude: f64) -> Result<()> {
    if magnitude.is_finite() {
        Ok(())
    } else {
        Err(QpError::Numerical(
            "a row's scale overflowed in the feasibility and active-set tests (beyond the range of f64: the data, or q against P, are too large)",
        ))
    }
}

/// The final feasibility check of the equality rows of the equilibrated problem `s` at
/// `z`, relative to each row's magnitude.
fn check_equalities(s: &Scaled, z: &[f64], zhat: &[f64], settings: &Settings) -> Result<()> {
    let n = z.len();
    for (k, &b) in s.b.iter().enumerate() {
        let (mut resid, mut magnitude) = residual(&s.a[k * n..(k + 1) * n], b, z, zhat);
        if !magnitude.is_finite() {
            (resid, magnitude) = residual_scaled(&s.a[k * n..(k + 1) * n], b, z, zhat, SHRINK);
            check_measurable(magnitude)?;
        }
        if settings.violated(resid.abs(), magnitude) {
            return Err(QpError::Inaccurate {
                kind: "equality",
                row: k,
                violation: resid.abs() / magnitude,
            });
        }
    }
    Ok(())
}

/// Gradients of a scalar loss with respect to the QP data, as computed by
/// [`DenseSolver::backward`] (row-major like the inputs).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DenseGrads {
    dp: Vec<f64>,
    dq: Vec<f64>,
    dg: Vec<f64>,
    dh: Vec<f64>,
    da: Vec<f64>,
    db: Vec<f64>,
}

impl DenseGrads {
    /// Empty gradients to be filled by [`DenseSolver::backward`].
    ///
    /// # Example
    /// ```
    /// let g = diffqp::DenseGrads::new();
    /// assert!(g.dq().is_empty());
    /// ```
    pub fn new() -> Self {
        Self::default()
    }
    /// `dl/dP`, symmetric, `n x n`.
    pub fn dp(&self) -> &[f64] {
        &self.dp
    }
    /// `dl/dq` (`n`).
    pub fn dq(&self) -> &[f64] {
        &self.dq
    }
    /// `dl/dG` (`m x n`).
    pub fn dg(&self) -> &[f64] {
        &self.dg
    }
    /// `dl/dh` (`m`).
    pub fn dh(&self) -> &[f64] {
        &self.dh
    }
    /// `dl/dA` (`n_eq x n`).
    pub fn da(&self) -> &[f64] {
        &self.da
    }
    /// `dl/db` (`n_eq`).
    pub fn db(&self) -> &[f64] {
        &self.db
    }
}

/// Growable scratch of the Goldfarb-Idnani loop.
#[derive(Debug, Clone, Default)]
struct GiBuffers {
    l: Vec<f64>,
    j: Vec<f64>,
    r: Vec<f64>,
    z: Vec<f64>,
    d: Vec<f64>,
    step: Vec<f64>,
    rv: Vec<f64>,
    u: Vec<f64>,
    np: Vec<f64>,
    act: Vec<usize>,
    norms: Vec<f64>,
    in_act: Vec<bool>,
    /// Scaled multipliers of the inequality rows (`m`).
    lam_s: Vec<f64>,
    /// Their pulls `lambda'_i M'_ii` (`m`).
    pull: Vec<f64>,
    zhat: Vec<f64>,
}

/// What the last successful forward left behind: the factorisation `J`, `R` of its working
/// set (in [`GiBuffers`]) and copies of the data it depends on, so that a backward of the
/// same problem can reuse it instead of refactorising.
#[derive(Debug, Clone, Default)]
struct Factorisation {
    valid: bool,
    n: usize,
    m: usize,
    n_eq: usize,
    /// Working-set size.
    q: usize,
    /// Copy of `P`.
    p: Vec<f64>,
    /// Copies of the working rows (`G_i` or `A_k`, original sign), in working-set order.
    rows: Vec<f64>,
}

/// Growable scratch of the backward.
#[derive(Debug, Clone, Default)]
struct AdjBuffers {
    scaled: Scaled,
    l: Vec<f64>,
    /// Force `sigma lambda_i max_j |G_ij|` of each inequality row (`m`; only active rows
    /// are set), the processing order of the rank-safe adjoint.
    force: Vec<f64>,
    rows: Vec<f64>,
    mult: Vec<f64>,
    order: Vec<usize>,
    d_z: Vec<f64>,
    d_lam: Vec<f64>,
    mult_eff: Vec<f64>,
    kept: Vec<bool>,
    qmat: Vec<f64>,
    rmat: Vec<f64>,
    coef: Vec<f64>,
    pos: Vec<usize>,
    v: Vec<f64>,
}

/// Resize without shrinking capacity (no allocation once the buffer is large enough).
fn fit<T: Clone + Default>(v: &mut Vec<T>, len: usize) {
    v.resize(len, T::default());
}

/// Reusable workspace of the dense active-set forward and KKT-adjoint backward.
///
/// Buffers grow to the largest problem seen and are then reused: after the first call of
/// a given size, [`DenseSolver::solve`] and [`DenseSolver::backward`] do not allocate.
/// A backward of the problem just solved reuses the forward's factorisation (checked by
/// comparing the data, so a stale factorisation is never used).
#[derive(Debug, Clone)]
pub struct DenseSolver {
    settings: Settings,
    /// The equilibrated copy of the problem of the last forward (see `crate::scaling`).
    scaled: Scaled,
    gi: GiBuffers,
    fact: Factorisation,
    adj: AdjBuffers,
}

impl DenseSolver {
    /// A solver with the given tolerances.
    ///
    /// # Errors
    /// [`QpError::InvalidParameter`] if the settings are invalid ([`Settings::validate`]).
    ///
    /// # Example
    /// ```
    /// use diffqp::{DenseGrads, DenseQp, DenseSolution, DenseSolver, Settings};
    /// // min 1/2 |z|^2 - z_0 - z_1  s.t.  z_0 + z_1 <= 1   ->   z = (0.5, 0.5), lambda = 0.5
    /// let qp = DenseQp::new(&[1.0, 0.0, 0.0, 1.0], &[-1.0, -1.0], &[1.0, 1.0], &[1.0])?;
    /// let mut solver = DenseSolver::new(Settings::default())?;
    /// let mut sol = DenseSolution::new();
    /// solver.solve(&qp, None, &mut sol)?;
    /// assert!((sol.z()[0] - 0.5).abs() < 1e-12 && (sol.lambda()[0] - 0.5).abs() < 1e-12);
    /// assert_eq!(sol.active(), &[0]);
    /// // gradient of l = z_0 with respect to h: z_0 = h / 2
    /// let mut grads = DenseGrads::new();
    /// solver.backward(&qp, &sol, &[1.0, 0.0], &mut grads)?;
    /// assert!((grads.dh()[0] - 0.5).abs() < 1e-12);
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn new(settings: Settings) -> Result<Self> {
        settings.validate()?;
        Ok(Self {
            settings,
            scaled: Scaled::default(),
            gi: GiBuffers::default(),
            fact: Factorisation::default(),
            adj: AdjBuffers::default(),
        })
    }

    /// The tolerances in use.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Solve `qp` into `out`, optionally warm-started from the active set of a previous,
    /// similar QP (e.g. `prev.active()`; indices must be `< m`).
    ///
    /// # Errors
    /// [`QpError::NotPositiveDefinite`], [`QpError::IllConditioned`],
    /// [`QpError::Infeasible`], [`QpError::WarmStartIndex`], and for data beyond what f64
    /// resolves [`QpError::Range`], [`QpError::Inaccurate`], [`QpError::IterationLimit`] or
    /// [`QpError::Numerical`]. On error `out` is unspecified.
    pub fn solve(
        &mut self,
        qp: &DenseQp<'_>,
        warm_start: Option<&[usize]>,
        out: &mut DenseSolution,
    ) -> Result<()> {
        let (n, m, n_eq) = (qp.n, qp.m, qp.n_eq);
        self.fact.valid = false;
        self.scaled.fill(qp)?;
        let sc = &self.scaled;
        let b = &mut self.gi;
        for v in [&mut b.l, &mut b.j, &mut b.r] {
            fit(v, n * n);
        }
        for v in [
            &mut b.z,
            &mut b.d,
            &mut b.step,
            &mut b.rv,
            &mut b.u,
            &mut b.np,
            &mut b.zhat,
        ] {
            fit(v, n);
        }
        fit(&mut b.act, n);
        fit(&mut b.norms, m);
        fit(&mut b.in_act, m);
        let pb = gi::Problem {
            n,
            m,
            n_eq,
            p: &sc.p,
            c: &sc.q,
            g: &sc.g,
            h: &sc.h,
            a: &sc.a,
            b: &sc.b,
        };
        let mut work = gi::Work {
            l: &mut b.l,
            j: &mut b.j,
            r: &mut b.r,
            z: &mut b.z,
            d: &mut b.d,
            step: &mut b.step,
            rv: &mut b.rv,
            u: &mut b.u,
            np: &mut b.np,
            act: &mut b.act,
            norms: &mut b.norms,
            in_act: &mut b.in_act,
            zhat: &mut b.zhat,
        };
        let outcome = gi::solve(&pb, &mut work, warm_start.unwrap_or(&[]), &self.settings)?;
        let q = outcome.q;
        check_equalities(sc, &b.z[..n], &b.zhat[..n], &self.settings)?;
        out.z.clear();
        out.z.extend_from_slice(&b.z[..n]);
        b.lam_s.clear();
        b.lam_s.resize(m, 0.0);
        out.lambda.clear();
        out.lambda.resize(m, 0.0);
        out.nu.clear();
        out.nu.resize(n_eq, 0.0);
        for (&id, &u) in b.act[..q].iter().zip(&b.u[..q]) {
            // lambda = c lambda' / sigma, nu = e nu' / sigma (and nu' = -u).
            let (value, slot) = if id < m {
                // Rounding can leave a multiplier a few ulps below zero.
                let u = u.max(0.0);
                b.lam_s[id] = u;
                (u * sc.row_scale[id] / sc.sigma, &mut out.lambda[id])
            } else {
                (-u * sc.row_scale[id] / sc.sigma, &mut out.nu[id - m])
            };
            if !value.is_finite() {
                return Err(QpError::Range {
                    name: if id < m { "lambda" } else { "nu" },
                    index: if id < m { id } else { id - m },
                    value,
                });
            }
            *slot = value;
        }
        out.iterations = outcome.iterations;
        // pull_i = lambda'_i M'_ii, and for a working row M'_ii = |L^{-1} n_i|^2 is the
        // squared norm of its column of R (L^{-1} N = Q R with Q orthogonal).
        b.pull.clear();
        b.pull.resize(m, 0.0);
        for (t, &id) in b.act[..q].iter().enumerate() {
            if id < m {
                let col = &b.r[t * n..t * n + t + 1];
                b.pull[id] = b.lam_s[id] * dot(col, col);
            }
        }
        out.status = classify_rows(
            sc,
            &b.z[..n],
            &b.zhat[..n],
            &b.pull,
            &self.settings,
            true,
            &mut out.active,
        )?;

        let f = &mut self.fact;
        f.p.clear();
        f.p.extend_from_slice(qp.p);
        f.rows.clear();
        for &id in &b.act[..q] {
            f.rows.extend_from_slice(qp.row(id));
        }
        (f.n, f.m, f.n_eq, f.q, f.valid) = (n, m, n_eq, q, true);
        Ok(())
    }

    /// Backward of [`DenseSolver::solve`]: gradients of a loss `l(z*)` with respect to all
    /// QP data, given `z_bar = dl/dz*` (overwrites `grads`). See the module docs for the
    /// formulas and the conventions at degenerate points.
    ///
    /// `sol` must be a solution of `qp` (from [`DenseSolver::solve`] or
    /// [`DenseSolution::from_primal_dual`]).
    ///
    /// # Errors
    /// [`QpError::Dimension`] if `z_bar` or `sol` do not match `qp`,
    /// [`QpError::NonFinite`] for a non-finite `z_bar`, [`QpError::NotPositiveDefinite`],
    /// [`QpError::IllConditioned`], [`QpError::Range`] or [`QpError::Numerical`] on
    /// overflow.
    pub fn backward(
        &mut self,
        qp: &DenseQp<'_>,
        sol: &DenseSolution,
        z_bar: &[f64],
        grads: &mut DenseGrads,
    ) -> Result<()> {
        let (n, m, n_eq) = (qp.n, qp.m, qp.n_eq);
        check_slice("z_bar", z_bar, n)?;
        check_len("solution z", sol.z.len(), n)?;
        check_len("solution lambda", sol.lambda.len(), m)?;
        check_len("solution nu", sol.nu.len(), n_eq)?;
        if let Some(&i) = sol.active.iter().find(|&&i| i >= m) {
            return Err(QpError::WarmStartIndex { index: i, m });
        }
        grads.reset(n, m, n_eq);
        if self.factorisation_applies(qp, sol) {
            self.backward_from_factorisation(qp, sol, z_bar, grads);
        } else {
            self.backward_general(qp, sol, z_bar, grads)?;
        }
        let all_finite = [
            &grads.dp, &grads.dq, &grads.dg, &grads.dh, &grads.da, &grads.db,
        ]
        .iter()
        .all(|v| v.iter().all(|x| x.is_finite()));
        if all_finite {
            Ok(())
        } else {
            Err(QpError::Numerical(
                "the backward overflowed (beyond the range of f64: the data are too large, or P too small against q)",
            ))
        }
    }

    /// Whether the last forward's working set is exactly `sol`'s active rows plus all
    /// equality rows, on the same `P` and rows (compared by value).
    fn factorisation_applies(&self, qp: &DenseQp<'_>, sol: &DenseSolution) -> bool {
        let f = &self.fact;
        let (n, m) = (qp.n, qp.m);
        if !f.valid || (f.n, f.m, f.n_eq) != (n, m, qp.n_eq) || f.q != qp.n_eq + sol.active.len() {
            return false;
        }
        let act = &self.gi.act[..f.q];
        let n_eq_in = act.iter().filter(|&&id| id >= m).count();
        if n_eq_in != qp.n_eq || !sol.active.iter().all(|i| act.contains(i)) {
            return false;
        }
        f.p == qp.p
            && act
                .iter()
                .enumerate()
                .all(|(t, &id)| f.rows[t * n..(t + 1) * n] == *qp.row(id))
    }

    /// `d_z = -J_2 J_2^T z_bar`, `d_w = -R^{-1} J_1^T z_bar` from the Goldfarb-Idnani
    /// factorisation (`d_w` are the adjoint multipliers of the `>=`-form rows, so
    /// `d_lam = -d_w` for inequalities and `d_nu = d_w` for equalities).
    fn backward_from_factorisation(
        &mut self,
        qp: &DenseQp<'_>,
        sol: &DenseSolution,
        z_bar: &[f64],
        grads: &mut DenseGrads,
    ) {
        let (n, m, q) = (qp.n, qp.m, self.fact.q);
        let (j, r, act) = (&self.gi.j, &self.gi.r, &self.gi.act);
        let b = &mut self.adj;
        fit(&mut b.d_z, n);
        fit(&mut b.d_lam, q);
        b.d_z.fill(0.0);
        for k in 0..n {
            let col = &j[k * n..(k + 1) * n];
            let c = dot(col, z_bar);
            if k < q {
                b.d_lam[k] = c;
            } else {
                for (dz, jk) in b.d_z.iter_mut().zip(col) {
                    *dz -= jk * c;
                }
            }
        }
        for i in (0..q).rev() {
            let mut s = b.d_lam[i];
            for k in i + 1..q {
                s -= r[k * n + i] * b.d_lam[k];
            }
            b.d_lam[i] = s / r[i * n + i];
        }
        // Back from the equilibrated problem: d_z = sigma d_z', d_lam_i = c_i d_lam'_i.
        let sc = &self.scaled;
        for dz in &mut b.d_z {
            *dz *= sc.sigma;
        }
        grads.set_primal(&sol.z, &b.d_z);
        for (t, &id) in act[..q].iter().enumerate() {
            let d_w = -b.d_lam[t] * sc.row_scale[id];
            if id < m {
                grads.set_row(id, -d_w, sol.lambda[id], &sol.z, &b.d_z, m);
            } else {
                grads.set_row(id, d_w, sol.nu[id - m], &sol.z, &b.d_z, m);
            }
        }
    }

    /// The rank-safe adjoint of [`crate::dense`] from scratch (any valid solution), on the
    /// equilibrated problem.
    fn backward_general(
        &mut self,
        qp: &DenseQp<'_>,
        sol: &DenseSolution,
        z_bar: &[f64],
        grads: &mut DenseGrads,
    ) -> Result<()> {
        let (n, m, n_eq) = (qp.n, qp.m, qp.n_eq);
        let b = &mut self.adj;
        b.scaled.fill(qp)?;
        let sc = &b.scaled;
        fit(&mut b.l, n * n);
        cholesky(n, &sc.p, &mut b.l)?;
        let k = n_eq + sol.active.len();
        // Scaled multiplier of row id: sigma lambda / c (sigma nu / e).
        let scaled_mult = |id: usize| {
            let mult = if id < m {
                sol.lambda[id]
            } else {
                sol.nu[id - m]
            };
            mult * sc.sigma / sc.row_scale[id]
        };
        fit(&mut b.force, m);
        for &i in &sol.active {
            let big = sc.g[i * n..(i + 1) * n]
                .iter()
                .fold(0.0_f64, |s, v| s.max(v.abs()));
            b.force[i] = scaled_mult(i) * big;
        }
        b.order.clear();
        b.order.extend(m..m + n_eq);
        b.order.extend_from_slice(&sol.active);
        let force = &b.force;
        b.order[n_eq..].sort_unstable_by(|&x, &y| force[y].total_cmp(&force[x]).then(x.cmp(&y)));
        fit(&mut b.rows, k * n);
        fit(&mut b.mult, k);
        for (t, &id) in b.order.iter().enumerate() {
            let row = if id < m {
                &sc.g[id * n..(id + 1) * n]
            } else {
                &sc.a[(id - m) * n..(id - m + 1) * n]
            };
            b.rows[t * n..(t + 1) * n].copy_from_slice(row);
            b.mult[t] = scaled_mult(id);
        }
        for v in [&mut b.d_z, &mut b.v] {
            fit(v, n);
        }
        for v in [&mut b.d_lam, &mut b.mult_eff, &mut b.coef] {
            fit(v, k);
        }
        fit(&mut b.kept, k);
        fit(&mut b.pos, k);
        fit(&mut b.qmat, k * n);
        fit(&mut b.rmat, k * k);
        let mut adj = Adjoint {
            l: &b.l,
            rows: &b.rows,
            mult: &b.mult,
            z_bar,
            d_z: &mut b.d_z,
            d_lam: &mut b.d_lam,
            mult_eff: &mut b.mult_eff,
            kept: &mut b.kept,
            qmat: &mut b.qmat,
            rmat: &mut b.rmat,
            coef: &mut b.coef,
            pos: &mut b.pos,
            v: &mut b.v,
        };
        kkt_adjoint(n, k, self.settings.dependence_tol, &mut adj);
        // Back from the equilibrated problem: d_z = sigma d_z', d_lam = c d_lam',
        // mult = c mult' / sigma.
        for dz in &mut b.d_z {
            *dz *= sc.sigma;
        }
        grads.set_primal(&sol.z, &b.d_z);
        for (t, &id) in b.order.iter().enumerate() {
            let c = sc.row_scale[id];
            grads.set_row(
                id,
                b.d_lam[t] * c,
                b.mult_eff[t] * c / sc.sigma,
                &sol.z,
                &b.d_z,
                m,
            );
        }
        Ok(())
    }
}

impl DenseQp<'_> {
    /// Row `id` of `[G; A]` (ids `< m` are inequality rows, `m + k` equality row `k`).
    fn row(&self, id: usize) -> &[f64] {
        let n = self.n;
        if id < self.m {
            &self.g[id * n..(id + 1) * n]
        } else {
            let k = id - self.m;
            &self.a[k * n..(k + 1) * n]
        }
    }
}

impl DenseGrads {
    /// Size for `(n, m, n_eq)` and zero the row gradients.
    fn reset(&mut self, n: usize, m: usize, n_eq: usize) {
        fit(&mut self.dp, n * n);
        fit(&mut self.dq, n);
        for (v, len) in [
            (&mut self.dg, m * n),
            (&mut self.dh, m),
            (&mut self.da, n_eq * n),
            (&mut self.db, n_eq),
        ] {
            v.clear();
            v.resize(len, 0.0);
        }
    }

    /// `dq = d_z`, `dP = 1/2 (d_z z^T + z d_z^T)`.
    fn set_primal(&mut self, z: &[f64], d_z: &[f64]) {
        let n = z.len();
        for i in 0..n {
            for j in 0..n {
                // Halved before the sum, which would overflow at 1e308 (same value
                // otherwise: halving is exact).
                self.dp[i * n + j] = 0.5 * (d_z[i] * z[j]) + 0.5 * (z[i] * d_z[j]);
            }
        }
        self.dq.copy_from_slice(&d_z[..n]);
    }

    /// Gradients of row `id`: `d_lam z^T + mult d_z^T` and `-d_lam`.
    fn set_row(&mut self, id: usize, d_lam: f64, mult: f64, z: &[f64], d_z: &[f64], m: usize) {
        let n = z.len();
        let (row, rhs) = if id < m {
            (&mut self.dg[id * n..(id + 1) * n], &mut self.dh[id])
        } else {
            let k = id - m;
            (&mut self.da[k * n..(k + 1) * n], &mut self.db[k])
        };
        for ((o, zj), dzj) in row.iter_mut().zip(z).zip(d_z) {
            *o = d_lam * zj + mult * dzj;
        }
        *rhs = -d_lam;
    }
}
