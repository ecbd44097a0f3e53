//! The safety filter: one nominal control in, the closest safe control out, with its
//! gradients.
//!
//! For a system `x' = f(x) + g(x) u`, barriers `h_j` with poles `p_j` (relative degree `r`)
//! and optional input limits ([`SafetyFilter::with_limits`]), [`SafetyFilter::filter`]
//! solves the ECBF-QP
//!
//! ```text
//! hard:   min_u |u - u_nom|^2                  s.t. a_j . u + b_j >= 0,  u_min <= u <= u_max
//! slack:  min_{u,delta} |u - u_nom|^2 + zeta |delta|^2
//!                                              s.t. a_j . u + b_j + delta_j >= 0, limits
//! ```
//!
//! with the rows `(a_j, b_j)` of [`crate::constraint_row`] (`h_j - margin`, the sampled-data
//! condition merged in on chains). In [`FilterMode::Hard`] an infeasible QP (possible with
//! several barriers or with limits) falls back to the slack QP with the mode's `zeta`, and
//! the report says so; the limits are never softened. [`SafetyFilter::backward`] returns the
//! gradients of `u_bar . u*` with respect to `u_nom`, `x`, the poles, every barrier's
//! parameters and the limits (the QP's KKT adjoint, then the rows' adjoints).
//!
//! With limits the forward-invariance guarantee needs the braking the rows ask for to be
//! available: large poles on a fast approach ask for more than `u_max` gives, the hard QP
//! is infeasible, the slack fallback is used and the step is reported infeasible. Such
//! steps are where a state- or environment-dependent choice of poles matters.
//!
//! Poles are checked when set: finite and positive; [`SafetyFilter::check_start`] checks
//! the validity bounds `p_(j,i) >= b_i(x_0)` of every barrier at a start state (the
//! condition of the forward-invariance theorem). Where `L_g L_f^(r-1) h_j = 0` at a state
//! the row cannot be influenced by `u`; it is kept as is (the QP satisfies it or reports
//! infeasibility), never a NaN.
//!
//! The hot-path methods ([`SafetyFilter::rows_into`], [`SafetyFilter::solve_into`],
//! [`SafetyFilter::backward_step`]) write into caller buffers and allocate nothing; the
//! convenience methods allocate their outputs.

use diffqp::{ActiveSet, EcbfGrads, EcbfQp, EcbfSolution, InputLimits, Mode, QpError};
use dynamics::System;

use crate::barrier::Barrier;
use crate::gains::{k_alpha, k_alpha_vjp};
use crate::lie::check_dims;
use crate::row::{
    ConstraintRow, Prepared, RowOptions, RowTape, row_prepared_into, row_vjp_theta,
    row_vjp_x_prepared,
};
use crate::validity::validity_bound;
use crate::{Error, Result};

/// Which QP the filter solves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FilterMode {
    /// Hard rows; an infeasible step is solved with slack weight `fallback_zeta` and
    /// reported.
    Hard {
        /// Slack weight of the fallback.
        fallback_zeta: f64,
    },
    /// One slack per row with weight `zeta` (training).
    Slack {
        /// Slack weight.
        zeta: f64,
    },
}

/// Settings of a [`SafetyFilter`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterConfig {
    /// Hard or slack QP.
    pub mode: FilterMode,
    /// Margin and sampled-data row.
    pub rows: RowOptions,
    /// Margin `eps` of the validity bounds checked by [`SafetyFilter::check_start`].
    pub eps: f64,
    /// Largest pole accepted (`+inf`: none). Systems without the sampled-data row (every
    /// system but integrator chains with convex barriers) are only safe between samples
    /// for poles small against `1 / dt`; a cap of `0.5 / dt` is what the trainer uses.
    pub pole_cap: f64,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            mode: FilterMode::Hard { fallback_zeta: 1e3 },
            rows: RowOptions::default(),
            eps: 0.1,
            pole_cap: f64::INFINITY,
        }
    }
}

/// What one call of [`SafetyFilter::filter`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct Filtered<const M: usize> {
    /// The safe control `u*`.
    pub u: [f64; M],
    /// Slack of every row (zero for the hard QP).
    pub delta: Vec<f64>,
    /// Multiplier of every row.
    pub lambda: Vec<f64>,
    /// Rows active at the solution.
    pub active: Vec<usize>,
    /// The hard QP was infeasible and the slack fallback was used.
    pub infeasible: bool,
    /// Input coordinates at a limit.
    pub saturated: Vec<usize>,
    /// The rows, `a_j . u + b_j >= 0`.
    pub rows: Vec<ConstraintRow<M>>,
    sol: EcbfSolution,
    tapes: Vec<RowTape<M>>,
    a: Vec<f64>,
}

/// Gradients of `u_bar . u*` from [`SafetyFilter::backward`].
#[derive(Debug, Clone, PartialEq)]
pub struct FilterGradients<const N: usize, const M: usize> {
    /// With respect to the nominal control.
    pub u_nom: [f64; M],
    /// With respect to the state.
    pub x: [f64; N],
    /// With respect to the poles, `m x r` row-major.
    pub poles: Vec<f64>,
    /// With respect to each barrier's parameters.
    pub params: Vec<Vec<f64>>,
    /// With respect to the lower input limits (zero for inactive or infinite limits and
    /// without limits).
    pub u_min: [f64; M],
    /// With respect to the upper input limits.
    pub u_max: [f64; M],
}

/// A safety filter for a system, a set of barriers and their poles (module docs).
#[derive(Debug, Clone)]
pub struct SafetyFilter<Sys, B, const N: usize, const M: usize> {
    system: Sys,
    barriers: Vec<B>,
    /// What each barrier's rows need that does not depend on the state, checked when the
    /// barrier is set, so that a step does not repeat the checks.
    prepared: Vec<Prepared>,
    r: usize,
    poles: Vec<f64>,
    gains: Vec<f64>,
    config: FilterConfig,
    qp: EcbfQp,
}

fn check_zeta(zeta: f64) -> Result<()> {
    if zeta.is_finite() && zeta > 0.0 {
        Ok(())
    } else {
        Err(Error::Qp(QpError::InvalidParameter {
            name: "zeta",
            value: zeta,
            reason: "the slack weight must be finite and positive",
        }))
    }
}

impl<Sys, B, const N: usize, const M: usize> SafetyFilter<Sys, B, N, M>
where
    Sys: System<N, M>,
    B: Barrier<N>,
{
    /// A filter for `system` with the barriers `barriers` and their poles `poles`
    /// (`m x r` row-major: barrier `j`'s poles at `j * r..(j + 1) * r`), relative degree
    /// `r` (the chain order for integrator chains).
    ///
    /// # Errors
    /// [`Error::InvalidOrder`], [`Error::TooManyBarriers`] (more than
    /// `diffqp::M_MAX`), [`Error::DimMismatch`] / [`Error::OrderMismatch`] (a barrier that
    /// does not fit the system), [`Error::InvalidPoles`], [`Error::InvalidMargin`],
    /// [`Error::InvalidEps`], [`Error::Qp`] (input dimension, `zeta`).
    ///
    /// # Example
    /// ```
    /// use dynamics::DoubleIntegrator2D;
    /// use ecbf::{Circle, FilterConfig, SafetyFilter};
    /// let di = DoubleIntegrator2D::new(0.02)?;
    /// let obstacle = Circle::new(&[0.0, 0.0, 0.5])?;
    /// let filter = SafetyFilter::new(di, vec![obstacle], 2, &[6.0, 3.0], FilterConfig::default())?;
    /// // At (-1, 0) moving right at 2 m/s (b_1 = 16/3 + eps, so p_1 = 6 is valid), the
    /// // nominal control accelerates further right:
    /// let x = [-1.0, 0.0, 2.0, 0.0];
    /// filter.check_start(&x)?;
    /// let out = filter.filter(&x, &[1.0, 0.0])?;
    /// assert!(out.u[0] < -1.0 && out.active == vec![0] && !out.infeasible); // brakes
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn new(
        system: Sys,
        barriers: Vec<B>,
        r: usize,
        poles: &[f64],
        config: FilterConfig,
    ) -> Result<Self> {
        crate::error::check_order(r)?;
        if let Some(rc) = system.chain_order()
            && rc != r
        {
            return Err(Error::OrderMismatch {
                barrier: r,
                chain: rc,
            });
        }
        if barriers.len() > diffqp::M_MAX {
            return Err(Error::TooManyBarriers {
                got: barriers.len(),
                max: diffqp::M_MAX,
            });
        }
        for b in &barriers {
            check_dims(&system, b)?;
        }
        config.rows.validate()?;
        if !(config.eps.is_finite() && config.eps > 0.0) {
            return Err(Error::InvalidEps { eps: config.eps });
        }
        if config.pole_cap.is_nan() || config.pole_cap <= 0.0 {
            return Err(Error::PoleAboveCap {
                index: 0,
                value: config.pole_cap,
                cap: config.pole_cap,
            });
        }
        match config.mode {
            FilterMode::Hard { fallback_zeta } => check_zeta(fallback_zeta)?,
            FilterMode::Slack { zeta } => check_zeta(zeta)?,
        }
        let qp = EcbfQp::new(M, barriers.len())?;
        let m = barriers.len();
        let prepared = barriers
            .iter()
            .map(|b| Prepared::new(&system, b, r))
            .collect::<Result<Vec<_>>>()?;
        let mut filter = Self {
            system,
            barriers,
            prepared,
            r,
            poles: vec![0.0; m * r],
            gains: vec![0.0; m * r],
            config,
            qp,
        };
        filter.set_poles(poles)?;
        Ok(filter)
    }

    /// The same filter with the input limits `u_min <= u <= u_max` (componentwise; infinite
    /// entries for a one-sided or absent limit, `u_min_i = u_max_i` fixes `u_i`).
    ///
    /// # Errors
    /// [`Error::Qp`] with [`QpError::InvalidLimits`] for a NaN limit or `u_min_i > u_max_i`.
    ///
    /// # Example
    /// ```
    /// use dynamics::DoubleIntegrator2D;
    /// use ecbf::{Circle, FilterConfig, SafetyFilter};
    /// let di = DoubleIntegrator2D::new(0.02)?;
    /// let obstacle = Circle::new(&[0.0, 0.0, 0.5])?;
    /// let filter = SafetyFilter::new(di, vec![obstacle], 2, &[6.0, 3.0], FilterConfig::default())?
    ///     .with_limits([-1.0, -1.0], [1.0, 1.0])?;
    /// // Far from the obstacle only the limits act: the nominal (0, 3) is clipped.
    /// let out = filter.filter(&[-5.0, 0.0, 0.0, 0.0], &[0.0, 3.0])?;
    /// assert_eq!(out.u, [0.0, 1.0]);
    /// assert_eq!(out.saturated, vec![1]);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn with_limits(mut self, u_min: [f64; M], u_max: [f64; M]) -> Result<Self> {
        let limits = InputLimits::new(&u_min, &u_max)?;
        self.qp = self.qp.with_limits(limits)?;
        Ok(self)
    }

    /// The input limits, if any: `(u_min, u_max)`.
    pub fn limits(&self) -> Option<(&[f64], &[f64])> {
        self.qp.limits().map(|l| (l.u_min(), l.u_max()))
    }

    /// Replaces the poles (`m x r`, finite and positive). Allocation-free.
    ///
    /// # Errors
    /// [`Error::InvalidPoles`]; the filter is unchanged on error.
    pub fn set_poles(&mut self, poles: &[f64]) -> Result<()> {
        let (m, r) = (self.barriers.len(), self.r);
        if poles.len() != m * r {
            return Err(Error::LengthMismatch {
                name: "poles",
                expected: m * r,
                got: poles.len(),
            });
        }
        if let Some(index) = poles.iter().position(|p| !(p.is_finite() && *p > 0.0)) {
            return Err(Error::InvalidPoles {
                index,
                value: poles[index],
            });
        }
        if let Some(index) = poles.iter().position(|p| *p > self.config.pole_cap) {
            return Err(Error::PoleAboveCap {
                index,
                value: poles[index],
                cap: self.config.pole_cap,
            });
        }
        for j in 0..m {
            let k = k_alpha(&poles[j * r..(j + 1) * r])?;
            self.gains[j * r..(j + 1) * r].copy_from_slice(&k[..r]);
        }
        self.poles.copy_from_slice(poles);
        Ok(())
    }

    /// Switches between the hard and the slack QP.
    ///
    /// # Errors
    /// [`Error::Qp`] for a non-positive or non-finite `zeta`; the filter is unchanged.
    pub fn set_mode(&mut self, mode: FilterMode) -> Result<()> {
        match mode {
            FilterMode::Hard { fallback_zeta } => check_zeta(fallback_zeta)?,
            FilterMode::Slack { zeta } => check_zeta(zeta)?,
        }
        self.config.mode = mode;
        Ok(())
    }

    /// Replaces barrier `j` (same position dimension). Allocation-free.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] for a `j` out of range, [`Error::DimMismatch`].
    pub fn set_barrier(&mut self, j: usize, barrier: B) -> Result<()> {
        check_dims(&self.system, &barrier)?;
        let m = self.barriers.len();
        if j >= m {
            return Err(Error::LengthMismatch {
                name: "barrier index",
                expected: m,
                got: j,
            });
        }
        self.prepared[j] = Prepared::new(&self.system, &barrier, self.r)?;
        self.barriers[j] = barrier;
        Ok(())
    }

    /// The system.
    pub fn system(&self) -> &Sys {
        &self.system
    }
    /// The barriers.
    pub fn barriers(&self) -> &[B] {
        &self.barriers
    }
    /// The relative degree `r`.
    pub fn order(&self) -> usize {
        self.r
    }
    /// The poles, `m x r`.
    pub fn poles(&self) -> &[f64] {
        &self.poles
    }
    /// `K_alpha` of every barrier, `m x r`.
    pub fn gains(&self) -> &[f64] {
        &self.gains
    }
    /// The settings.
    pub fn config(&self) -> &FilterConfig {
        &self.config
    }
    /// Number of barriers `m`.
    pub fn len(&self) -> usize {
        self.barriers.len()
    }
    /// Whether there are no barriers.
    pub fn is_empty(&self) -> bool {
        self.barriers.is_empty()
    }

    /// Checks a start state: strictly inside every filter safe set (`h_j - margin > 0`) and
    /// every pole at or above its validity bound, `p_(j,i) >= b_i(x_0, p_(j,1..i-1))`.
    ///
    /// # Errors
    /// [`Error::StartInsideObstacle`], [`Error::PoleBelowBound`], and those of
    /// [`crate::lie()`].
    pub fn check_start(&self, x0: &[f64; N]) -> Result<()> {
        let r = self.r;
        for (j, b) in self.barriers.iter().enumerate() {
            let margin = self.config.rows.margin_for(&self.system, b);
            let lie = crate::lie(&self.system, b, x0, r, margin)?;
            let p = &self.poles[j * r..(j + 1) * r];
            for i in 1..=r {
                let bound = validity_bound(i, lie.eta(), &p[..i - 1], self.config.eps)?;
                if p[i - 1] < bound {
                    return Err(Error::PoleBelowBound {
                        barrier: j,
                        index: i,
                        pole: p[i - 1],
                        bound,
                    });
                }
            }
        }
        Ok(())
    }

    /// The rows at `x` into `a` (`m x M` row-major), `b` (`m`) and their tapes (`m`).
    /// Allocation-free.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] for the buffers, and those of [`crate::lie()`].
    #[inline]
    pub fn rows_into(
        &self,
        x: &[f64; N],
        a: &mut [f64],
        b: &mut [f64],
        tapes: &mut [RowTape<M>],
    ) -> Result<()> {
        let (m, r) = (self.barriers.len(), self.r);
        for (name, got, expected) in [
            ("a", a.len(), m * M),
            ("b", b.len(), m),
            ("tapes", tapes.len(), m),
        ] {
            if got != expected {
                return Err(Error::LengthMismatch {
                    name,
                    expected,
                    got,
                });
            }
        }
        for (j, (bar, prep)) in self.barriers.iter().zip(&self.prepared).enumerate() {
            row_prepared_into(
                &self.system,
                bar,
                prep,
                x,
                &self.gains[j * r..(j + 1) * r],
                &self.config.rows,
                (&mut a[j * M..(j + 1) * M], &mut b[j], &mut tapes[j]),
            )?;
        }
        Ok(())
    }

    /// Solves the QP for `u_nom` and the rows `(a, b)` into `sol`, warm-started; returns
    /// whether the hard QP was infeasible (and the slack fallback used). Allocation-free.
    ///
    /// # Errors
    /// [`Error::Qp`] for failures other than hard infeasibility.
    #[inline]
    pub fn solve_into(
        &self,
        u_nom: &[f64; M],
        a: &[f64],
        b: &[f64],
        warm: Option<ActiveSet>,
        sol: &mut EcbfSolution,
    ) -> Result<bool> {
        match self.config.mode {
            FilterMode::Slack { zeta } => {
                self.qp
                    .solve_in_place(u_nom, a, b, Mode::Slack(zeta), warm, sol)?;
                Ok(false)
            }
            FilterMode::Hard { fallback_zeta } => {
                match self.qp.solve_in_place(u_nom, a, b, Mode::Hard, warm, sol) {
                    Ok(()) => Ok(false),
                    Err(QpError::Infeasible(_)) => {
                        self.qp.solve_in_place(
                            u_nom,
                            a,
                            b,
                            Mode::Slack(fallback_zeta),
                            None,
                            sol,
                        )?;
                        Ok(true)
                    }
                    Err(e) => Err(e.into()),
                }
            }
        }
    }

    /// The backward of one filter step: given `u_bar = dl/du*` and `delta_bar = dl/ddelta*`
    /// (`m`, or empty for none), **adds** `dl/dx` to `x_bar` and `dl/dK_alpha` (`m x r`) to
    /// `k_bar`, and **overwrites** `u_nom_bar`. `a_bar`, `b_bar` (`m x M`, `m`) are scratch.
    /// Allocation-free.
    ///
    /// # Errors
    /// [`Error::Qp`], and those of [`crate::row_vjp_x`].
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub fn backward_step(
        &self,
        x: &[f64; N],
        a: &[f64],
        tapes: &[RowTape<M>],
        sol: &EcbfSolution,
        u_bar: &[f64; M],
        delta_bar: &[f64],
        scratch: (&mut [f64], &mut [f64]),
        x_bar: &mut [f64; N],
        u_nom_bar: &mut [f64; M],
        k_bar: &mut [f64],
    ) -> Result<()> {
        if sol.active().is_empty() && sol.active_bounds().is_empty() {
            *u_nom_bar = *u_bar;
            return Ok(());
        }
        let (a_bar, b_bar) = scratch;
        // A static, not a local array: no zeroing per step.
        static ZEROS: [f64; diffqp::M_MAX] = [0.0; diffqp::M_MAX];
        let delta_bar = if delta_bar.is_empty() {
            &ZEROS[..sol.m()]
        } else {
            delta_bar
        };
        self.qp
            .backward(sol, a, u_bar, delta_bar, u_nom_bar, a_bar, b_bar)?;
        self.rows_backward(x, tapes, sol, (a_bar, b_bar), x_bar, k_bar)
    }

    /// The rows' adjoints of the active rows given the QP's `a_bar`, `b_bar`.
    #[inline]
    fn rows_backward(
        &self,
        x: &[f64; N],
        tapes: &[RowTape<M>],
        sol: &EcbfSolution,
        (a_bar, b_bar): (&[f64], &[f64]),
        x_bar: &mut [f64; N],
        k_bar: &mut [f64],
    ) -> Result<()> {
        let r = self.r;
        for j in sol.active().iter() {
            let mut row_bar = ConstraintRow {
                a: [0.0; M],
                b: b_bar[j],
            };
            row_bar.a.copy_from_slice(&a_bar[j * M..(j + 1) * M]);
            let k = &self.gains[j * r..(j + 1) * r];
            let (xb, kb) = row_vjp_x_prepared(
                &self.system,
                &self.barriers[j],
                &self.prepared[j],
                x,
                k,
                &tapes[j],
                &row_bar,
            )?;
            for (o, v) in x_bar.iter_mut().zip(xb) {
                *o += v;
            }
            for (o, v) in k_bar[j * r..(j + 1) * r].iter_mut().zip(&kb[..r]) {
                *o += v;
            }
        }
        Ok(())
    }

    /// Filters `u_nom` at `x` (module docs).
    ///
    /// # Errors
    /// Those of [`SafetyFilter::rows_into`] and [`SafetyFilter::solve_into`].
    pub fn filter(&self, x: &[f64; N], u_nom: &[f64; M]) -> Result<Filtered<M>> {
        let m = self.barriers.len();
        let mut a = vec![0.0; m * M];
        let mut b = vec![0.0; m];
        let zero_lie = crate::Lie::zeros(self.r)?;
        let mut tapes = vec![
            RowTape {
                lie: zero_lie,
                sampled: None,
                sampled_active: false,
            };
            m
        ];
        self.rows_into(x, &mut a, &mut b, &mut tapes)?;
        let mut sol = self.qp.solve(u_nom, &[], &[], Mode::Hard, None)?;
        let infeasible = self.solve_into(u_nom, &a, &b, None, &mut sol)?;
        let mut u = [0.0; M];
        u.copy_from_slice(sol.u());
        let rows = (0..m)
            .map(|j| {
                let mut row = ConstraintRow {
                    a: [0.0; M],
                    b: b[j],
                };
                row.a.copy_from_slice(&a[j * M..(j + 1) * M]);
                row
            })
            .collect();
        Ok(Filtered {
            u,
            delta: sol.delta().collect(),
            lambda: sol.lambda().to_vec(),
            active: sol.active().iter().collect(),
            infeasible,
            saturated: (0..M)
                .filter(|&i| sol.active_bounds().lower(i) || sol.active_bounds().upper(i))
                .collect(),
            rows,
            sol,
            tapes,
            a,
        })
    }

    /// Gradients of `u_bar . u*` of a [`SafetyFilter::filter`] result at the same `x`
    /// (module docs). The slack does not enter the objective here (`delta_bar = 0`).
    ///
    /// # Errors
    /// [`Error::Qp`], and those of [`crate::row_vjp_x`] and [`crate::row_vjp_theta`].
    pub fn backward(
        &self,
        x: &[f64; N],
        out: &Filtered<M>,
        u_bar: &[f64; M],
    ) -> Result<FilterGradients<N, M>> {
        let (m, r) = (self.barriers.len(), self.r);
        let mut x_bar = [0.0; N];
        let mut u_nom_bar = [0.0; M];
        let mut k_bar = vec![0.0; m * r];
        let mut a_bar = vec![0.0; m * M];
        let mut b_bar = vec![0.0; m];
        let delta_bar = vec![0.0; m];
        let mut u_min = [0.0; M];
        let mut u_max = [0.0; M];
        self.qp.backward_full(
            &out.sol,
            &out.a,
            u_bar,
            &delta_bar,
            EcbfGrads {
                u_perf: &mut u_nom_bar,
                a: &mut a_bar,
                b: &mut b_bar,
                u_min: &mut u_min,
                u_max: &mut u_max,
            },
        )?;
        self.rows_backward(
            x,
            &out.tapes,
            &out.sol,
            (&a_bar, &b_bar),
            &mut x_bar,
            &mut k_bar,
        )?;
        let mut poles = vec![0.0; m * r];
        let mut params = Vec::with_capacity(m);
        for j in 0..m {
            let range = j * r..(j + 1) * r;
            k_alpha_vjp(
                &self.poles[range.clone()],
                &k_bar[range.clone()],
                &mut poles[range],
            )?;
            let bar = &self.barriers[j];
            let mut tb = vec![0.0; bar.params().len()];
            if out.sol.active().contains(j) {
                let mut row_bar = ConstraintRow {
                    a: [0.0; M],
                    b: b_bar[j],
                };
                row_bar.a.copy_from_slice(&a_bar[j * M..(j + 1) * M]);
                let k = &self.gains[j * r..(j + 1) * r];
                row_vjp_theta(&self.system, bar, x, k, &out.tapes[j], &row_bar, &mut tb)?;
            }
            params.push(tb);
        }
        Ok(FilterGradients {
            u_nom: u_nom_bar,
            x: x_bar,
            poles,
            params,
            u_min,
            u_max,
        })
    }
}
