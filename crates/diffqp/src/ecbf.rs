//! Structured fast path for the ECBF-QP of DESIGN 2.5 (the paper's safety filter):
//!
//! ```text
//! slack mode (zeta > 0):  min_{u, delta} |u - u_perf|^2 + zeta |delta|^2
//!                         s.t. a_j . u + b_j + delta_j >= 0,  j = 1..m
//! hard mode:              min_u |u - u_perf|^2   s.t.  a_j . u + b_j >= 0
//! ```
//!
//! with `u in R^d` (`d <= D_MAX`), `m <= M_MAX` rows, `a_j = L_g L_f^(r-1) h_j`,
//! `b_j = L_f^r h_j + K_alpha eta_j`. In the generic form of [`crate::dense`] this is
//! `z = [u; delta]`, `P = diag(2 I_d, 2 zeta I_m)`, `q = [-2 u_perf; 0]`,
//! `G = -[A  I_m]`, `h = b` (hard mode: `z = u`, `G = -A`); the multipliers `lambda_j >= 0`
//! of the rows are the same in both forms, and `u = u_perf + 1/2 A^T lambda`,
//! `delta = lambda / (2 zeta)`.
//!
//! Forward:
//! * `m = 1`, both modes: closed form. With `r = a . u_perf + b < 0`,
//!   `lambda = -r / (|a|^2 / 2 + 1 / (2 zeta))` (slack) or `-2 r / |a|^2` (hard; infeasible
//!   if `a = 0`); otherwise `lambda = 0`, `u = u_perf`.
//! * slack mode, `m >= 2`: the dual is the linear complementarity problem
//!   `w = M lambda + r >= 0`, `lambda >= 0`, `lambda^T w = 0` with
//!   `M = 1/2 A A^T + I / (2 zeta)` positive definite, `r = A u_perf + b` (`w_j` is the
//!   value of constraint `j`). It is solved exactly by Murty's least-index principal
//!   pivoting (finite for positive definite `M`), started from the warm-start set;
//!   Goldfarb-Idnani on the dual is the fallback should rounding ever make it cycle.
//! * hard mode, `m >= 2`: Goldfarb-Idnani ([`crate::dense`]'s method) on `d` variables in
//!   stack buffers; infeasibility is [`QpError::Infeasible`] (the caller then falls back to
//!   slack mode, DESIGN 2.5).
//!
//! Backward (the KKT adjoint of [`crate::dense`], specialised): on the active set `S`,
//! slack mode solves `(1/2 A_S A_S^T + I / (2 zeta)) d_lam = 1/2 A_S u_bar + delta_bar_S /
//! (2 zeta)` and `d_u = 1/2 (A_S^T d_lam - u_bar)`; hard mode uses the generic rank-safe
//! adjoint with `P = 2 I`. Then
//!
//! ```text
//! u_perf_bar = -2 d_u,   a_bar_j = -(d_lam_j u + lambda_j d_u),   b_bar_j = -d_lam_j
//! ```
//!
//! for `j in S`, zero for the other rows (the same weakly-active convention as
//! [`crate::dense`]). Results equal the generic path's up to rounding (tested).
//!
//! Nothing here allocates: all scratch is fixed-size arrays on the stack.

use crate::adjoint::{Adjoint, kkt_adjoint};
use crate::dense::Status;
use crate::error::{Infeasibility, QpError, Result, check_finite, check_len, check_slice};
use crate::gi;
use crate::linalg::{cholesky, dot, solve_lower, solve_lower_t};
use crate::settings::Settings;

/// Largest input dimension `d` of [`EcbfQp`].
pub const D_MAX: usize = 4;
/// Largest number of constraint rows `m` of [`EcbfQp`].
pub const M_MAX: usize = 8;

/// Capacity of the stack Goldfarb-Idnani buffers (hard mode: `n = d`; dual fallback:
/// `n = m`).
const NS: usize = if D_MAX > M_MAX { D_MAX } else { M_MAX };

/// Which ECBF-QP to solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// Training form: one slack per row, weight `zeta > 0` (DESIGN 3: `zeta = 1e3`).
    Slack(f64),
    /// Test-time form: hard constraints, no slack.
    Hard,
}

/// A set of constraint rows `j < M_MAX` (bit `j` set iff row `j` is in the set). `Copy`
/// and two bytes, so a rollout can store one per step as the next step's warm start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct ActiveSet(u16);

impl ActiveSet {
    /// The empty set.
    pub const EMPTY: Self = Self(0);

    /// The set of the given row indices.
    ///
    /// # Errors
    /// [`QpError::WarmStartIndex`] if an index is `>= M_MAX`.
    ///
    /// # Example
    /// ```
    /// let s = diffqp::ActiveSet::from_indices(&[0, 2])?;
    /// assert!(s.contains(2) && !s.contains(1));
    /// assert_eq!(s.iter().collect::<Vec<_>>(), vec![0, 2]);
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn from_indices(indices: &[usize]) -> Result<Self> {
        let mut bits = 0u16;
        for &j in indices {
            if j >= M_MAX {
                return Err(QpError::WarmStartIndex { index: j, m: M_MAX });
            }
            bits |= 1 << j;
        }
        Ok(Self(bits))
    }

    /// Whether row `j` is in the set.
    pub fn contains(self, j: usize) -> bool {
        j < M_MAX && self.0 & (1 << j) != 0
    }

    /// Number of rows in the set.
    pub fn len(self) -> usize {
        self.0.count_ones() as usize
    }

    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The rows in increasing order.
    pub fn iter(self) -> impl Iterator<Item = usize> {
        (0..M_MAX).filter(move |&j| self.contains(j))
    }

    /// The bit mask.
    pub fn bits(self) -> u16 {
        self.0
    }

    fn with(self, j: usize, on: bool) -> Self {
        if on {
            Self(self.0 | (1 << j))
        } else {
            Self(self.0 & !(1 << j))
        }
    }

    fn restrict(self, m: usize) -> Self {
        Self(self.0 & ((1u16 << m) - 1))
    }
}

/// Solution of one ECBF-QP: small and `Copy`, it is everything [`EcbfQp::backward`] needs
/// besides the rows `a`, so a rollout can store one per step as its tape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EcbfSolution {
    d: usize,
    m: usize,
    mode: Mode,
    u: [f64; D_MAX],
    delta: [f64; M_MAX],
    lambda: [f64; M_MAX],
    active: ActiveSet,
    status: Status,
}

impl EcbfSolution {
    /// The filtered input `u*` (`d`).
    pub fn u(&self) -> &[f64] {
        &self.u[..self.d]
    }
    /// The slacks `delta* >= 0` (`m`; zeros in hard mode).
    pub fn delta(&self) -> &[f64] {
        &self.delta[..self.m]
    }
    /// Multipliers `lambda >= 0` of the rows (`m`).
    pub fn lambda(&self) -> &[f64] {
        &self.lambda[..self.m]
    }
    /// Active rows (combined test, see [`crate::dense`]); the warm start of the next step.
    pub fn active(&self) -> ActiveSet {
        self.active
    }
    /// [`Status::Optimal`] or [`Status::Degenerate`] (some row weakly active).
    pub fn status(&self) -> Status {
        self.status
    }
    /// The mode it was solved in.
    pub fn mode(&self) -> Mode {
        self.mode
    }
    /// Input dimension `d`.
    pub fn d(&self) -> usize {
        self.d
    }
    /// Number of rows `m`.
    pub fn m(&self) -> usize {
        self.m
    }
    /// Objective `|u - u_perf|^2 + zeta |delta|^2` (without the slack term in hard mode).
    pub fn objective(&self, u_perf: &[f64]) -> f64 {
        let du: f64 = self
            .u()
            .iter()
            .zip(u_perf)
            .map(|(u, p)| (u - p) * (u - p))
            .sum();
        match self.mode {
            Mode::Slack(zeta) => du + zeta * dot(self.delta(), self.delta()),
            Mode::Hard => du,
        }
    }
}

/// Stack buffers for Goldfarb-Idnani on at most `NS` variables and `M_MAX` rows.
struct GiStack {
    p: [f64; NS * NS],
    c: [f64; NS],
    g: [f64; M_MAX * NS],
    h: [f64; M_MAX],
    l: [f64; NS * NS],
    j: [f64; NS * NS],
    r: [f64; NS * NS],
    z: [f64; NS],
    d: [f64; NS],
    step: [f64; NS],
    rv: [f64; NS],
    u: [f64; NS],
    np: [f64; NS],
    act: [usize; NS],
    norms: [f64; M_MAX],
    in_act: [bool; M_MAX],
}

impl GiStack {
    fn new() -> Self {
        Self {
            p: [0.0; NS * NS],
            c: [0.0; NS],
            g: [0.0; M_MAX * NS],
            h: [0.0; M_MAX],
            l: [0.0; NS * NS],
            j: [0.0; NS * NS],
            r: [0.0; NS * NS],
            z: [0.0; NS],
            d: [0.0; NS],
            step: [0.0; NS],
            rv: [0.0; NS],
            u: [0.0; NS],
            np: [0.0; NS],
            act: [0; NS],
            norms: [0.0; M_MAX],
            in_act: [false; M_MAX],
        }
    }

    /// Run Goldfarb-Idnani on the data in `p, c, g, h` (`n` variables, `m` rows); returns
    /// the working-set size (`act[..q]`, `u[..q]`, `z[..n]` hold the solution).
    fn solve(&mut self, n: usize, m: usize, warm: &[usize], settings: &Settings) -> Result<usize> {
        let pb = gi::Problem {
            n,
            m,
            n_eq: 0,
            p: &self.p[..n * n],
            c: &self.c[..n],
            g: &self.g[..m * n],
            h: &self.h[..m],
            a: &[],
            b: &[],
        };
        let mut work = gi::Work {
            l: &mut self.l,
            j: &mut self.j,
            r: &mut self.r,
            z: &mut self.z,
            d: &mut self.d,
            step: &mut self.step,
            rv: &mut self.rv,
            u: &mut self.u,
            np: &mut self.np,
            act: &mut self.act,
            norms: &mut self.norms,
            in_act: &mut self.in_act,
        };
        Ok(gi::solve(&pb, &mut work, warm, settings)?.q)
    }
}

/// The ECBF-QP solver for a fixed input dimension `d` and at most `m_max` rows; create it
/// once per episode. It holds no heap memory: [`EcbfQp::solve`] and [`EcbfQp::backward`]
/// work in fixed-size stack buffers and never allocate.
#[derive(Debug, Clone)]
pub struct EcbfQp {
    d: usize,
    m_max: usize,
    settings: Settings,
}

impl EcbfQp {
    /// A solver for `u in R^d` with up to `m_max` rows and default [`Settings`].
    ///
    /// # Errors
    /// [`QpError::InvalidParameter`] unless `1 <= d <= D_MAX` and `m_max <= M_MAX`.
    ///
    /// # Example
    /// ```
    /// use diffqp::{EcbfQp, Mode};
    /// // Keep u_0 >= 0 (a = [1, 0], b = 0) while the performance controller wants u = (-1, 2).
    /// let qp = EcbfQp::new(2, 1)?;
    /// let sol = qp.solve(&[-1.0, 2.0], &[1.0, 0.0], &[0.0], Mode::Hard, None)?;
    /// assert_eq!(sol.u(), &[0.0, 2.0]);
    /// assert_eq!(sol.lambda(), &[2.0]);
    /// // d(u_0)/d(b): raising b lowers the bound -b on u_0 one for one.
    /// let (mut up_bar, mut a_bar, mut b_bar) = ([0.0; 2], [0.0; 2], [0.0; 1]);
    /// qp.backward(&sol, &[1.0, 0.0], &[1.0, 0.0], &[], &mut up_bar, &mut a_bar, &mut b_bar)?;
    /// assert_eq!(b_bar, [-1.0]);
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn new(d: usize, m_max: usize) -> Result<Self> {
        Self::with_settings(d, m_max, Settings::default())
    }

    /// As [`EcbfQp::new`] with explicit tolerances.
    ///
    /// # Errors
    /// As [`EcbfQp::new`], plus invalid settings ([`Settings::validate`]).
    ///
    /// # Example
    /// ```
    /// let qp = diffqp::EcbfQp::with_settings(2, 8, diffqp::Settings::default())?;
    /// assert_eq!((qp.d(), qp.m_max()), (2, 8));
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn with_settings(d: usize, m_max: usize, settings: Settings) -> Result<Self> {
        settings.validate()?;
        if !(1..=D_MAX).contains(&d) {
            return Err(QpError::InvalidParameter {
                name: "d",
                value: d as f64,
                reason: "the input dimension must be in 1..=D_MAX (4)",
            });
        }
        if m_max > M_MAX {
            return Err(QpError::InvalidParameter {
                name: "m_max",
                value: m_max as f64,
                reason: "at most M_MAX (8) constraint rows are supported",
            });
        }
        Ok(Self { d, m_max, settings })
    }

    /// Input dimension `d`.
    pub fn d(&self) -> usize {
        self.d
    }
    /// Largest number of rows accepted.
    pub fn m_max(&self) -> usize {
        self.m_max
    }
    /// The tolerances in use.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Solve the ECBF-QP for `u_perf` (`d`), rows `a` (`m x d` row-major) and offsets `b`
    /// (`m = b.len() <= m_max`), warm-started from a previous step's active set (rows
    /// `>= m` are ignored).
    ///
    /// # Errors
    /// [`QpError::Dimension`], [`QpError::NonFinite`], [`QpError::InvalidParameter`]
    /// (`m > m_max`, `zeta` not finite and positive), [`QpError::Infeasible`] (hard mode
    /// only), and for pathological magnitudes [`QpError::Numerical`] or
    /// [`QpError::IterationLimit`].
    #[inline]
    pub fn solve(
        &self,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        mode: Mode,
        warm_start: Option<ActiveSet>,
    ) -> Result<EcbfSolution> {
        // Built here and filled by reference so that inlining this wrapper lets the
        // solution be constructed in the caller's frame (no copies of ~200 bytes).
        // (`from_fn` rather than a slice copy: a variable-length copy of a few bytes
        // would be a libc call, a noticeable part of a ~50 ns solve.)
        let mut sol = EcbfSolution {
            d: self.d,
            m: b.len(),
            mode,
            u: std::array::from_fn(|i| {
                if i < self.d {
                    u_perf.get(i).copied().unwrap_or(0.0)
                } else {
                    0.0
                }
            }),
            delta: [0.0; M_MAX],
            lambda: [0.0; M_MAX],
            active: ActiveSet::EMPTY,
            status: Status::Optimal,
        };
        self.solve_into(u_perf, a, b, warm_start, &mut sol)?;
        Ok(sol)
    }

    /// [`EcbfQp::solve`] into an existing solution, which is overwritten: for callers that
    /// keep one solution per step in a buffer (a rollout's tape). It avoids the copy of the
    /// returned ~200-byte solution into the buffer, which, coming right after the solver's
    /// narrow stores, stalls on store-to-load forwarding (measured at about a fifth of a
    /// double-integrator training episode). The result is identical to `solve`'s; on error
    /// `sol` holds an unspecified (but valid) solution.
    ///
    /// # Errors
    /// Those of [`EcbfQp::solve`].
    ///
    /// # Example
    /// ```
    /// use diffqp::{EcbfQp, Mode};
    /// let qp = EcbfQp::new(2, 1)?;
    /// let mut tape = vec![qp.solve(&[0.0; 2], &[1.0, 0.0], &[1.0], Mode::Hard, None)?; 3];
    /// qp.solve_in_place(&[-1.0, 2.0], &[1.0, 0.0], &[0.0], Mode::Hard, None, &mut tape[1])?;
    /// assert_eq!(tape[1], qp.solve(&[-1.0, 2.0], &[1.0, 0.0], &[0.0], Mode::Hard, None)?);
    /// # Ok::<(), diffqp::QpError>(())
    /// ```
    pub fn solve_in_place(
        &self,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        mode: Mode,
        warm_start: Option<ActiveSet>,
        sol: &mut EcbfSolution,
    ) -> Result<()> {
        if b.len() == 1 && self.one_row_in_place(u_perf, a, b[0], mode, sol) {
            return Ok(());
        }
        sol.d = self.d;
        sol.m = b.len();
        sol.mode = mode;
        for (i, ui) in sol.u.iter_mut().enumerate() {
            *ui = if i < self.d {
                u_perf.get(i).copied().unwrap_or(0.0)
            } else {
                0.0
            };
        }
        sol.delta = [0.0; M_MAX];
        sol.lambda = [0.0; M_MAX];
        sol.active = ActiveSet::EMPTY;
        sol.status = Status::Optimal;
        self.solve_into(u_perf, a, b, warm_start, sol)
    }

    /// The single-row case of [`EcbfQp::solve_in_place`] (every step of a one-obstacle
    /// rollout) in straight-line code: the operations of `closed_form` and `classify` in
    /// the same order, so the result is bit-identical (tested against `solve`). Returns
    /// `false`, leaving `sol` untouched, whenever the general path has to decide (wrong
    /// lengths, non-finite input, invalid `zeta`, infeasible, overflow): it then produces
    /// the same result or error as `solve`.
    #[inline]
    fn one_row_in_place(
        &self,
        u_perf: &[f64],
        a: &[f64],
        b: f64,
        mode: Mode,
        sol: &mut EcbfSolution,
    ) -> bool {
        let d = self.d;
        if self.m_max < 1 || u_perf.len() != d || a.len() != d {
            return false;
        }
        let zeta = match mode {
            Mode::Slack(z) if z.is_finite() && z > 0.0 => Some(z),
            Mode::Slack(_) => return false,
            Mode::Hard => None,
        };
        if !(b.is_finite() && all_finite(u_perf) && all_finite(a)) {
            return false;
        }
        let mut r = b;
        let mut scale = b.abs();
        let mut aa = 0.0;
        for (ai, ui) in a.iter().zip(u_perf) {
            r += ai * ui;
            scale += (ai * ui).abs();
            aa += ai * ai;
        }
        let mut u = [0.0; D_MAX];
        for (i, ui) in u.iter_mut().enumerate().take(d) {
            *ui = u_perf[i];
        }
        let (mut lambda, mut delta) = (0.0, 0.0);
        if -r > self.settings.feasibility_tol * scale {
            let mass = match zeta {
                Some(zeta) => 0.5 * aa + 0.5 / zeta,
                None if aa > 0.0 => 0.5 * aa,
                None => return false,
            };
            lambda = -r / mass;
            for (ui, ai) in u[..d].iter_mut().zip(a) {
                *ui += 0.5 * lambda * ai;
            }
            if let Some(zeta) = zeta {
                delta = 0.5 * lambda / zeta;
            }
        }
        if !(all_finite(&u[..d]) && lambda.is_finite() && delta.is_finite()) {
            return false;
        }
        let lambda_max = 0.0_f64.max(lambda);
        let mut c = b + delta;
        let mut row_scale = 1.0 + b.abs() + delta.abs() + lambda_max;
        for (aj, uj) in a.iter().zip(&u[..d]) {
            c += aj * uj;
            row_scale += (aj * uj).abs();
        }
        let (active, weak) = self.settings.classify(lambda, -c, row_scale);
        sol.d = d;
        sol.m = 1;
        sol.mode = mode;
        sol.u = u;
        sol.delta = [0.0; M_MAX];
        sol.delta[0] = delta;
        sol.lambda = [0.0; M_MAX];
        sol.lambda[0] = lambda;
        sol.active = ActiveSet::EMPTY.with(0, active);
        sol.status = if weak {
            Status::Degenerate
        } else {
            Status::Optimal
        };
        true
    }

    fn solve_into(
        &self,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        warm_start: Option<ActiveSet>,
        sol: &mut EcbfSolution,
    ) -> Result<()> {
        let (d, m, mode) = (self.d, b.len(), sol.mode);
        if m > self.m_max {
            return Err(QpError::InvalidParameter {
                name: "m",
                value: m as f64,
                reason: "more constraint rows than the solver's m_max",
            });
        }
        check_slice("u_perf", u_perf, d)?;
        check_slice("a", a, m * d)?;
        check_finite("b", b)?;
        if let Mode::Slack(zeta) = mode
            && !(zeta.is_finite() && zeta > 0.0)
        {
            return Err(QpError::InvalidParameter {
                name: "zeta",
                value: zeta,
                reason: "the slack weight must be finite and positive",
            });
        }
        let warm = warm_start.unwrap_or_default().restrict(m);
        match (mode, m) {
            (_, 0) => {}
            (Mode::Slack(zeta), 1) => self.closed_form(sol, u_perf, a, b[0], Some(zeta))?,
            (Mode::Hard, 1) => self.closed_form(sol, u_perf, a, b[0], None)?,
            (Mode::Slack(zeta), _) => self.solve_slack(sol, u_perf, a, b, zeta, warm)?,
            (Mode::Hard, _) => self.solve_hard(sol, u_perf, a, b, warm)?,
        }
        if !(all_finite(&sol.u[..d]) && all_finite(&sol.delta[..m]) && all_finite(&sol.lambda[..m]))
        {
            return Err(QpError::Numerical(
                "the ECBF-QP solution overflowed (input magnitudes too large)",
            ));
        }
        self.classify(sol, a, b);
        Ok(())
    }

    /// Single row: `lambda = -r / M` with `r = a . u_perf + b`, `M = |a|^2 / 2 + 1 / (2 zeta)`
    /// (`zeta = None`: hard mode, no slack term).
    fn closed_form(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        a: &[f64],
        b: f64,
        zeta: Option<f64>,
    ) -> Result<()> {
        let d = self.d;
        let mut r = b;
        let mut scale = b.abs();
        let mut aa = 0.0;
        for (ai, ui) in a[..d].iter().zip(u_perf) {
            r += ai * ui;
            scale += (ai * ui).abs();
            aa += ai * ai;
        }
        if -r <= self.settings.feasibility_tol * scale {
            return Ok(());
        }
        let mass = match zeta {
            Some(zeta) => 0.5 * aa + 0.5 / zeta,
            None if aa > 0.0 => 0.5 * aa,
            None => return Err(QpError::Infeasible(Infeasibility::Inequality(0))),
        };
        let lambda = -r / mass;
        sol.lambda[0] = lambda;
        for (ui, ai) in sol.u[..d].iter_mut().zip(a) {
            *ui += 0.5 * lambda * ai;
        }
        if let Some(zeta) = zeta {
            sol.delta[0] = 0.5 * lambda / zeta;
        }
        Ok(())
    }

    /// Slack mode, `m >= 2`: Murty's least-index principal pivoting on the dual LCP.
    fn solve_slack(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        zeta: f64,
        warm: ActiveSet,
    ) -> Result<()> {
        let (d, m) = (self.d, b.len());
        let mut mm = [0.0; M_MAX * M_MAX];
        let mut r = [0.0; M_MAX];
        for i in 0..m {
            let ai = &a[i * d..(i + 1) * d];
            r[i] = dot(ai, u_perf) + b[i];
            for j in 0..=i {
                let v = 0.5 * dot(ai, &a[j * d..(j + 1) * d]);
                mm[i * m + j] = v;
                mm[j * m + i] = v;
            }
            mm[i * m + i] += 0.5 / zeta;
        }
        let mut lambda = [0.0; M_MAX];
        let solved = murty(m, &mm, &r, warm, self.settings.feasibility_tol, &mut lambda)?;
        if !solved {
            // Goldfarb-Idnani on the dual: min 1/2 l^T M l + r^T l  s.t.  -l <= 0.
            let mut st = GiStack::new();
            st.p[..m * m].copy_from_slice(&mm[..m * m]);
            st.c[..m].copy_from_slice(&r[..m]);
            for j in 0..m {
                st.g[j * m + j] = -1.0;
            }
            st.solve(m, m, &[], &self.settings)?;
            lambda[..m].copy_from_slice(&st.z[..m]);
        }
        for j in 0..m {
            let l = lambda[j].max(0.0);
            sol.lambda[j] = l;
            sol.delta[j] = 0.5 * l / zeta;
            for (ui, aij) in sol.u[..d].iter_mut().zip(&a[j * d..(j + 1) * d]) {
                *ui += 0.5 * l * aij;
            }
        }
        Ok(())
    }

    /// Hard mode, `m >= 2`: Goldfarb-Idnani with `P = 2 I`, `c = -2 u_perf`, `G = -A`.
    fn solve_hard(
        &self,
        sol: &mut EcbfSolution,
        u_perf: &[f64],
        a: &[f64],
        b: &[f64],
        warm: ActiveSet,
    ) -> Result<()> {
        let (d, m) = (self.d, b.len());
        let mut st = GiStack::new();
        for (i, up) in u_perf[..d].iter().enumerate() {
            st.p[i * d + i] = 2.0;
            st.c[i] = -2.0 * up;
        }
        for (g, ai) in st.g[..m * d].iter_mut().zip(&a[..m * d]) {
            *g = -ai;
        }
        st.h[..m].copy_from_slice(b);
        let mut warm_idx = [0usize; M_MAX];
        let mut n_warm = 0;
        for j in warm.iter() {
            warm_idx[n_warm] = j;
            n_warm += 1;
        }
        let q = st.solve(d, m, &warm_idx[..n_warm], &self.settings)?;
        sol.u[..d].copy_from_slice(&st.z[..d]);
        for (&j, &u) in st.act[..q].iter().zip(&st.u[..q]) {
            sol.lambda[j] = u.max(0.0);
        }
        Ok(())
    }

    /// Active set and status by the combined test, with the generic form's row scale.
    fn classify(&self, sol: &mut EcbfSolution, a: &[f64], b: &[f64]) {
        let (d, m) = (self.d, b.len());
        let lambda_max = sol.lambda[..m].iter().fold(0.0_f64, |x, &l| x.max(l));
        for j in 0..m {
            let mut c = b[j] + sol.delta[j];
            let mut scale = 1.0 + b[j].abs() + sol.delta[j].abs() + lambda_max;
            for (aj, uj) in a[j * d..(j + 1) * d].iter().zip(&sol.u[..d]) {
                c += aj * uj;
                scale += (aj * uj).abs();
            }
            let (active, weak) = self.settings.classify(sol.lambda[j], -c, scale);
            sol.active = sol.active.with(j, active);
            if weak {
                sol.status = Status::Degenerate;
            }
        }
    }

    /// Backward of [`EcbfQp::solve`]: given `u_bar = dl/du*` (`d`) and `delta_bar =
    /// dl/d delta*` (`m` in slack mode; ignored and may be empty in hard mode), **overwrite**
    /// `u_perf_bar` (`d`), `a_bar` (`m x d`) and `b_bar` (`m`) with the gradients of `l`
    /// with respect to `u_perf`, `a` and `b`. `a` must be the rows `sol` was solved with.
    ///
    /// # Errors
    /// [`QpError::Dimension`] if a length does not match `sol`, [`QpError::NonFinite`] for
    /// non-finite adjoints, [`QpError::Numerical`] on overflow.
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        sol: &EcbfSolution,
        a: &[f64],
        u_bar: &[f64],
        delta_bar: &[f64],
        u_perf_bar: &mut [f64],
        a_bar: &mut [f64],
        b_bar: &mut [f64],
    ) -> Result<()> {
        let (d, m) = (sol.d, sol.m);
        check_len("solution d", d, self.d)?;
        check_slice("a", a, m * d)?;
        check_slice("u_bar", u_bar, d)?;
        match sol.mode {
            Mode::Slack(_) => check_slice("delta_bar", delta_bar, m)?,
            Mode::Hard if delta_bar.is_empty() => {}
            Mode::Hard => check_slice("delta_bar", delta_bar, m)?,
        }
        check_len("u_perf_bar", u_perf_bar.len(), d)?;
        check_len("a_bar", a_bar.len(), m * d)?;
        check_len("b_bar", b_bar.len(), m)?;

        let mut d_u = [0.0; D_MAX];
        let mut d_lam = [0.0; M_MAX];
        let mut mult = [0.0; M_MAX];
        let mut rows_of = [0usize; M_MAX];
        let mut k = 0;
        for j in sol.active.iter() {
            rows_of[k] = j;
            k += 1;
        }
        match sol.mode {
            Mode::Slack(zeta) => {
                let inv_2zeta = 0.5 / zeta;
                match k {
                    0 => {}
                    1 => {
                        let j = rows_of[0];
                        let aj = &a[j * d..(j + 1) * d];
                        d_lam[0] = (0.5 * dot(aj, u_bar) + delta_bar[j] * inv_2zeta)
                            / (0.5 * dot(aj, aj) + inv_2zeta);
                    }
                    _ => slack_adjoint(d, k, &rows_of, a, u_bar, delta_bar, inv_2zeta, &mut d_lam)?,
                }
                for (du, ub) in d_u[..d].iter_mut().zip(u_bar) {
                    *du = -0.5 * ub;
                }
                for s in 0..k {
                    mult[s] = sol.lambda[rows_of[s]];
                    for (du, aj) in d_u[..d].iter_mut().zip(&a[rows_of[s] * d..]) {
                        *du += 0.5 * d_lam[s] * aj;
                    }
                }
            }
            Mode::Hard => {
                let lambda = &sol.lambda;
                rows_of[..k]
                    .sort_unstable_by(|&x, &y| lambda[y].total_cmp(&lambda[x]).then(x.cmp(&y)));
                hard_adjoint(
                    d,
                    k,
                    &rows_of,
                    a,
                    lambda,
                    u_bar,
                    self.settings.dependence_tol,
                    &mut d_u,
                    &mut d_lam,
                    &mut mult,
                );
            }
        }
        for (o, du) in u_perf_bar.iter_mut().zip(&d_u[..d]) {
            *o = -2.0 * du;
        }
        // Row by row rather than `fill(0.0)` first: see the note in `solve`.
        let mut slot = [usize::MAX; M_MAX];
        for (s, &j) in rows_of[..k].iter().enumerate() {
            slot[j] = s;
        }
        for j in 0..m {
            let (dl, mu) = match slot[j] {
                usize::MAX => (0.0, 0.0),
                s => (d_lam[s], mult[s]),
            };
            for i in 0..d {
                a_bar[j * d + i] = -(dl * sol.u[i] + mu * d_u[i]);
            }
            b_bar[j] = -dl;
        }
        if all_finite(u_perf_bar) && all_finite(a_bar) && all_finite(b_bar) {
            Ok(())
        } else {
            Err(QpError::Numerical(
                "the ECBF-QP backward overflowed (input magnitudes too large)",
            ))
        }
    }
}

/// Whether every entry is finite.
#[inline]
fn all_finite(x: &[f64]) -> bool {
    x.iter().all(|v| v.is_finite())
}

/// Slack mode, `k >= 2` active rows `rows_of[..k]`: solve
/// `(1/2 A_S A_S^T + I / (2 zeta)) d_lam = 1/2 A_S u_bar + delta_bar_S / (2 zeta)`.
#[allow(clippy::too_many_arguments)]
fn slack_adjoint(
    d: usize,
    k: usize,
    rows_of: &[usize; M_MAX],
    a: &[f64],
    u_bar: &[f64],
    delta_bar: &[f64],
    inv_2zeta: f64,
    d_lam: &mut [f64; M_MAX],
) -> Result<()> {
    let mut mm = [0.0; M_MAX * M_MAX];
    let mut ll = [0.0; M_MAX * M_MAX];
    for s in 0..k {
        let ai = &a[rows_of[s] * d..(rows_of[s] + 1) * d];
        d_lam[s] = 0.5 * dot(ai, u_bar) + delta_bar[rows_of[s]] * inv_2zeta;
        for t in 0..=s {
            let v = 0.5 * dot(ai, &a[rows_of[t] * d..(rows_of[t] + 1) * d]);
            mm[s * k + t] = v;
            mm[t * k + s] = v;
        }
        mm[s * k + s] += inv_2zeta;
    }
    cholesky(k, &mm[..k * k], &mut ll[..k * k])
        .map_err(|_| QpError::Numerical("the active-row Gram matrix is singular"))?;
    solve_lower(k, &ll, &mut d_lam[..k]);
    solve_lower_t(k, &ll, &mut d_lam[..k]);
    Ok(())
}

/// Hard mode: the generic rank-safe adjoint on the rows `-a_j`, `j in rows_of[..k]`
/// (already ordered by decreasing `lambda`). It is run with `P = I`: if
/// `(d_z', d_lam')` solves `[I C^T; C 0] = [-u_bar; 0]`, then `(d_z' / 2, d_lam')` solves
/// the system of `P = 2 I`.
#[allow(clippy::too_many_arguments)]
fn hard_adjoint(
    d: usize,
    k: usize,
    rows_of: &[usize; M_MAX],
    a: &[f64],
    lambda: &[f64; M_MAX],
    u_bar: &[f64],
    dependence_tol: f64,
    d_u: &mut [f64; D_MAX],
    d_lam: &mut [f64; M_MAX],
    mult: &mut [f64; M_MAX],
) {
    let mut l = [0.0; D_MAX * D_MAX];
    for i in 0..d {
        l[i * d + i] = 1.0;
    }
    let mut rows = [0.0; M_MAX * D_MAX];
    let mut mult_in = [0.0; M_MAX];
    for s in 0..k {
        for (o, aj) in rows[s * d..(s + 1) * d]
            .iter_mut()
            .zip(&a[rows_of[s] * d..])
        {
            *o = -aj;
        }
        mult_in[s] = lambda[rows_of[s]];
    }
    let mut kept = [false; M_MAX];
    let mut qmat = [0.0; M_MAX * D_MAX];
    let mut rmat = [0.0; M_MAX * M_MAX];
    let mut coef = [0.0; M_MAX];
    let mut pos = [0usize; M_MAX];
    let mut v = [0.0; D_MAX];
    let mut adj = Adjoint {
        l: &l[..d * d],
        rows: &rows[..k * d],
        mult: &mult_in[..k],
        z_bar: u_bar,
        d_z: &mut d_u[..d],
        d_lam: &mut d_lam[..k],
        mult_eff: &mut mult[..k],
        kept: &mut kept[..k],
        qmat: &mut qmat[..k * d],
        rmat: &mut rmat[..k * k],
        coef: &mut coef[..k],
        pos: &mut pos[..k],
        v: &mut v[..d],
    };
    kkt_adjoint(d, k, dependence_tol, &mut adj);
    for du in &mut d_u[..d] {
        *du *= 0.5;
    }
}

/// Murty's least-index principal pivoting for the LCP `w = M x + r >= 0`, `x >= 0`,
/// `x^T w = 0` (`M` positive definite, `m x m` row-major with stride `m`), started from
/// the free set `start`. Returns `Ok(false)` if the pivot cap was hit (the caller then
/// uses Goldfarb-Idnani).
fn murty(
    m: usize,
    mm: &[f64],
    r: &[f64],
    start: ActiveSet,
    tol: f64,
    x: &mut [f64; M_MAX],
) -> Result<bool> {
    let mut free = start;
    let cap = 2 * (1usize << m) + 8;
    let mut sub = [0.0; M_MAX * M_MAX];
    let mut ll = [0.0; M_MAX * M_MAX];
    let mut idx = [0usize; M_MAX];
    let mut rhs = [0.0; M_MAX];
    for _ in 0..cap {
        let mut k = 0;
        for j in free.iter() {
            idx[k] = j;
            k += 1;
        }
        for s in 0..k {
            rhs[s] = -r[idx[s]];
            for t in 0..k {
                sub[s * k + t] = mm[idx[s] * m + idx[t]];
            }
        }
        if k > 0 {
            cholesky(k, &sub[..k * k], &mut ll[..k * k])
                .map_err(|_| QpError::Numerical("the ECBF dual matrix is not positive definite"))?;
            solve_lower(k, &ll, &mut rhs[..k]);
            solve_lower_t(k, &ll, &mut rhs[..k]);
        }
        x.fill(0.0);
        for s in 0..k {
            x[idx[s]] = rhs[s];
        }
        let x_max = x[..m].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let mut flip = None;
        for j in 0..m {
            let bad = if free.contains(j) {
                x[j] < -tol * x_max
            } else {
                let mut w = r[j];
                let mut scale = r[j].abs();
                for s in 0..k {
                    let t = mm[j * m + idx[s]] * rhs[s];
                    w += t;
                    scale += t.abs();
                }
                w < -tol * scale
            };
            if bad {
                flip = Some(j);
                break;
            }
        }
        match flip {
            None => return Ok(true),
            Some(j) => free = free.with(j, !free.contains(j)),
        }
    }
    Ok(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Goldfarb-Idnani fallback of the slack path agrees with Murty's pivoting.
    #[test]
    fn murty_and_dual_goldfarb_idnani_agree() {
        let m = 3;
        // M = 1/2 A A^T + I/2 for A = [[1, 0], [0, 1], [1, 1]], r = A u_perf + b.
        let a = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
        let mut mm = [0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                mm[i * 3 + j] = 0.5 * dot(&a[i * 2..i * 2 + 2], &a[j * 2..j * 2 + 2]);
            }
            mm[i * 3 + i] += 0.5;
        }
        let r = [-1.0, 0.5, -2.0];
        let mut x = [0.0; M_MAX];
        assert!(murty(m, &mm, &r, ActiveSet::EMPTY, 1e-12, &mut x).unwrap());
        let mut st = GiStack::new();
        st.p[..9].copy_from_slice(&mm);
        st.c[..3].copy_from_slice(&r);
        for j in 0..3 {
            st.g[j * 3 + j] = -1.0;
        }
        st.solve(3, 3, &[], &Settings::default()).unwrap();
        for j in 0..3 {
            assert!((x[j] - st.z[j]).abs() < 1e-12, "{x:?} vs {:?}", &st.z[..3]);
        }
        // Complementarity of the LCP solution.
        for j in 0..3 {
            let w: f64 = r[j] + (0..3).map(|t| mm[j * 3 + t] * x[t]).sum::<f64>();
            assert!(x[j] >= 0.0 && w >= -1e-12 && (x[j] * w).abs() < 1e-12);
        }
        assert!(x[0] > 0.0 && x[2] > 0.0);
    }
}
