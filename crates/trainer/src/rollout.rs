//! One episode of DESIGN 2.7 with its tape, and the back-propagation-through-time sweep.
//!
//! Forward, for `t = 0..T-1`:
//! `u_perf = -K (x_t - x_goal)` (LQR), the ECBF rows `a_j u + b_j >= 0` of every obstacle
//! with its poles `p_j`, `(u_t, delta_t) = QP(u_perf, rows)`, and the exact step
//! `x_{t+1} = Phi x_t + Gamma u_t`. The loss is
//!
//! `L = (dt / dt_ref) sum_{t=0..T} |x_t - x_goal|^2 + lambda_delta sum_t |delta_t|^2`.
//!
//! Backward: the adjoint `x_bar` runs from `t = T` down to `0` through the step, the QP
//! (KKT adjoint, [`diffqp::EcbfQp::backward`]), the LQR law and the rows
//! ([`ecbf::constraint_row_vjp`]): the state carries gradient into every later QP (nothing
//! is detached). The result is `dL/dp_j` for every obstacle, and `dL/dx_0`.
//!
//! The tape is the states, the performance inputs, the rows `a` and the small `Copy` QP
//! solutions; all buffers are sized once per [`Rollout`] (per episode shape), so a step
//! allocates nothing.

use diffqp::{ActiveSet, EcbfQp, EcbfSolution, Mode, QpError};
use dynamics::{IntegratorChain, Lqr};
use ecbf::{Barrier, ConstraintRow, Ellipse, MAX_ORDER, constraint_row, constraint_row_vjp};
use faer::Mat;

use crate::config::Config;
use crate::{Error, Result};

/// Input dimension of the planar systems (`d = 2`).
pub const D: usize = 2;

/// Which QP the rollout solves at every step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum QpKind {
    /// Training: one slack per obstacle row, weight `zeta` (DESIGN 2.5).
    Slack,
    /// Test time: hard constraints; a step whose hard QP is infeasible falls back to the
    /// slack QP and is counted in [`Outcome::infeasible_steps`].
    Hard,
}

/// What does not change between episodes of one configuration: the chain, its exact
/// discretisation, the LQR gain, the goal and the loss weights.
#[derive(Clone, Debug)]
pub struct Plant {
    chain: IntegratorChain,
    lqr: Lqr,
    x_goal: Vec<f64>,
    steps: usize,
    state_weight: f64,
    lambda_delta: f64,
    zeta: f64,
    h_margin: f64,
    eps: f64,
}

impl Plant {
    /// Builds the plant of a validated configuration (solves the Riccati equation once).
    pub fn new(cfg: &Config) -> Result<Self> {
        let r = cfg.order();
        let chain = IntegratorChain::new(r, D, cfg.dt())?;
        let n = cfg.state_dim();
        let q = Mat::from_fn(n, n, |i, j| if i == j { cfg.q_lqr()[i] } else { 0.0 });
        let rr = Mat::from_fn(D, D, |i, j| if i == j { cfg.r_lqr()[i] } else { 0.0 });
        let lqr = chain.lqr(q.as_ref(), rr.as_ref())?;
        Ok(Self {
            chain,
            lqr,
            x_goal: cfg.x_goal(),
            steps: cfg.steps(),
            state_weight: cfg.dt() / cfg.task().dt_ref,
            lambda_delta: cfg.ecbf().lambda_delta,
            zeta: cfg.ecbf().zeta,
            h_margin: cfg.ecbf().h_margin,
            eps: cfg.ecbf().eps,
        })
    }

    /// The integrator chain with its exact step.
    pub fn chain(&self) -> &IntegratorChain {
        &self.chain
    }
    /// The LQR performance controller.
    pub fn lqr(&self) -> &Lqr {
        &self.lqr
    }
    /// The goal state.
    pub fn x_goal(&self) -> &[f64] {
        &self.x_goal
    }
    /// Chain order `r`.
    pub fn order(&self) -> usize {
        self.chain.order()
    }
    /// State dimension `n`.
    pub fn state_dim(&self) -> usize {
        self.chain.state_dim()
    }
    /// Steps per episode `T`.
    pub fn steps(&self) -> usize {
        self.steps
    }
    /// Margin `eps` of the validity bounds.
    pub fn eps(&self) -> f64 {
        self.eps
    }
    /// Margin on `h` enforced by the filter.
    pub fn h_margin(&self) -> f64 {
        self.h_margin
    }

    /// The barrier the filter enforces for obstacle `e`: `h - h_margin`.
    pub fn filter_barrier(&self, e: &[f64; 5]) -> Result<Ellipse> {
        Ok(Ellipse::new(*e, self.order())?.with_margin(self.h_margin)?)
    }

    /// `eta0 = [h, ..., h^(r-1)]` of the filter barrier at `x0` (what the validity bounds
    /// and the alpha-net head see).
    pub fn eta0(&self, e: &[f64; 5], x0: &[f64]) -> Result<[f64; MAX_ORDER]> {
        Ok(self.filter_barrier(e)?.eta(x0)?)
    }
}

/// Summary of one forward pass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// The loss `L` of DESIGN 2.7.
    pub loss: f64,
    /// Its state term `(dt / dt_ref) sum |x_t - x_goal|^2`.
    pub state_cost: f64,
    /// Its slack term `lambda_delta sum |delta_t|^2`.
    pub slack_cost: f64,
    /// Steps whose hard QP was infeasible (slack fallback used); 0 in training.
    pub infeasible_steps: usize,
}

/// Buffers and tape of episodes with `m` obstacles; reuse it for many episodes.
#[derive(Clone, Debug)]
pub struct Rollout {
    m: usize,
    n: usize,
    r: usize,
    steps: usize,
    qp: EcbfQp,
    barriers: Vec<Ellipse>,
    /// Poles, `m x r`.
    p: Vec<f64>,
    /// States `x_0..x_T`, `(T + 1) x n`.
    xs: Vec<f64>,
    /// Performance inputs, `T x d`.
    u_perf: Vec<f64>,
    /// Rows `a`, `T x m x d`.
    a: Vec<f64>,
    /// Offsets `b`, `T x m`.
    b: Vec<f64>,
    sols: Vec<EcbfSolution>,
    has_forward: bool,
}

fn sq_dist(x: &[f64], g: &[f64]) -> f64 {
    x.iter().zip(g).map(|(a, b)| (a - b) * (a - b)).sum()
}

impl Rollout {
    /// Buffers for episodes of `plant` with `m` obstacles (`1 <= m <= diffqp::M_MAX`).
    pub fn new(plant: &Plant, m: usize) -> Result<Self> {
        if m == 0 || m > diffqp::M_MAX {
            return Err(Error::Config {
                field: "env.obstacles".to_owned(),
                value: m.to_string(),
                reason: format!("the rollout supports 1..={} obstacles", diffqp::M_MAX),
            });
        }
        let (n, r, steps) = (plant.state_dim(), plant.order(), plant.steps());
        let qp = EcbfQp::new(D, m)?;
        let sol = qp.solve(
            &[0.0; D],
            &vec![1.0; m * D],
            &vec![1.0; m],
            Mode::Hard,
            None,
        )?;
        Ok(Self {
            m,
            n,
            r,
            steps,
            qp,
            barriers: Vec::with_capacity(m),
            p: vec![0.0; m * r],
            xs: vec![0.0; (steps + 1) * n],
            u_perf: vec![0.0; steps * D],
            a: vec![0.0; steps * m * D],
            b: vec![0.0; steps * m],
            sols: vec![sol; steps],
            has_forward: false,
        })
    }

    /// Number of obstacles `m`.
    pub fn obstacles(&self) -> usize {
        self.m
    }

    /// Runs one episode from `x0` among the obstacles `envs` (`m` of them) with the poles
    /// `p` (`m x r`, row `j` for obstacle `j`), recording the tape.
    pub fn forward(
        &mut self,
        plant: &Plant,
        envs: &[[f64; 5]],
        x0: &[f64],
        p: &[f64],
        kind: QpKind,
    ) -> Result<Outcome> {
        self.has_forward = false;
        let (m, n, r) = (self.m, self.n, self.r);
        if envs.len() != m || x0.len() != n || p.len() != m * r {
            return Err(Error::Shape(format!(
                "rollout for {m} obstacles, n = {n}, r = {r} got {} obstacles, x0 of length {}, {} poles",
                envs.len(),
                x0.len(),
                p.len()
            )));
        }
        self.barriers.clear();
        for e in envs {
            self.barriers.push(plant.filter_barrier(e)?);
        }
        self.p.copy_from_slice(p);
        self.xs[..n].copy_from_slice(x0);
        let goal = &plant.x_goal;
        let mut state_cost = 0.0;
        let mut slack_sq = 0.0;
        let mut infeasible_steps = 0;
        let mut warm: Option<ActiveSet> = None;
        for t in 0..self.steps {
            let (past, future) = self.xs.split_at_mut((t + 1) * n);
            let x = &past[t * n..];
            state_cost += sq_dist(x, goal);
            let u_perf = &mut self.u_perf[t * D..(t + 1) * D];
            plant.lqr.feedback(x, goal, u_perf)?;
            let a = &mut self.a[t * m * D..(t + 1) * m * D];
            let b = &mut self.b[t * m..(t + 1) * m];
            for j in 0..m {
                let row = constraint_row(&self.barriers[j], x, &self.p[j * r..(j + 1) * r])?;
                a[j * D..(j + 1) * D].copy_from_slice(&row.a);
                b[j] = row.b;
            }
            let sol = match kind {
                QpKind::Slack => self.qp.solve(u_perf, a, b, Mode::Slack(plant.zeta), warm)?,
                QpKind::Hard => match self.qp.solve(u_perf, a, b, Mode::Hard, warm) {
                    Ok(s) => s,
                    Err(QpError::Infeasible(_)) => {
                        infeasible_steps += 1;
                        self.qp.solve(u_perf, a, b, Mode::Slack(plant.zeta), None)?
                    }
                    Err(e) => return Err(e.into()),
                },
            };
            slack_sq += sol.delta().iter().map(|d| d * d).sum::<f64>();
            warm = Some(sol.active());
            plant.chain.step(x, sol.u(), &mut future[..n])?;
            self.sols[t] = sol;
        }
        state_cost += sq_dist(&self.xs[self.steps * n..], goal);
        let state_cost = plant.state_weight * state_cost;
        let slack_cost = plant.lambda_delta * slack_sq;
        let loss = state_cost + slack_cost;
        if !loss.is_finite() {
            return Err(Error::NonFinite(format!("episode loss is {loss}")));
        }
        self.has_forward = true;
        Ok(Outcome {
            loss,
            state_cost,
            slack_cost,
            infeasible_steps,
        })
    }

    /// BPTT through the last [`forward`](Self::forward): **overwrites** `p_bar` (`m x r`)
    /// with `dL/dp` and `x0_bar` (`n`) with `dL/dx_0` (the direct dependence through the
    /// trajectory; the alpha-net adds its own through the bounds).
    pub fn backward(&self, plant: &Plant, p_bar: &mut [f64], x0_bar: &mut [f64]) -> Result<()> {
        let (m, n, r) = (self.m, self.n, self.r);
        if !self.has_forward {
            return Err(Error::Shape(
                "rollout backward before a successful forward".to_owned(),
            ));
        }
        if p_bar.len() != m * r || x0_bar.len() != n {
            return Err(Error::Shape(format!(
                "rollout backward needs p_bar of {} and x0_bar of {n}, got {} and {}",
                m * r,
                p_bar.len(),
                x0_bar.len()
            )));
        }
        p_bar.fill(0.0);
        let goal = &plant.x_goal;
        let w2 = 2.0 * plant.state_weight;
        let mut x_bar = [0.0; 2 * MAX_ORDER];
        let mut x_prev_bar = [0.0; 2 * MAX_ORDER];
        let x_t = &self.xs[self.steps * n..];
        for k in 0..n {
            x_bar[k] = w2 * (x_t[k] - goal[k]);
        }
        let mut e_bar = [0.0; 5];
        let mut delta_bar = [0.0; diffqp::M_MAX];
        let mut a_bar = [0.0; diffqp::M_MAX * D];
        let mut b_bar = [0.0; diffqp::M_MAX];
        for t in (0..self.steps).rev() {
            let x = &self.xs[t * n..(t + 1) * n];
            let sol = &self.sols[t];
            let mut u_bar = [0.0; D];
            x_prev_bar[..n].fill(0.0);
            plant
                .chain
                .step_vjp(&x_bar[..n], &mut x_prev_bar[..n], &mut u_bar)?;
            for (db, d) in delta_bar.iter_mut().zip(sol.delta()) {
                *db = 2.0 * plant.lambda_delta * d;
            }
            let mut u_perf_bar = [0.0; D];
            self.qp.backward(
                sol,
                &self.a[t * m * D..(t + 1) * m * D],
                &u_bar,
                &delta_bar[..m],
                &mut u_perf_bar,
                &mut a_bar[..m * D],
                &mut b_bar[..m],
            )?;
            plant.lqr.feedback_vjp(&u_perf_bar, &mut x_prev_bar[..n])?;
            for j in 0..m {
                if b_bar[j] == 0.0 && a_bar[j * D] == 0.0 && a_bar[j * D + 1] == 0.0 {
                    continue;
                }
                let row_bar = ConstraintRow {
                    a: [a_bar[j * D], a_bar[j * D + 1]],
                    b: b_bar[j],
                };
                constraint_row_vjp(
                    &self.barriers[j],
                    x,
                    &self.p[j * r..(j + 1) * r],
                    &row_bar,
                    &mut x_prev_bar[..n],
                    &mut p_bar[j * r..(j + 1) * r],
                    &mut e_bar,
                )?;
            }
            for k in 0..n {
                x_prev_bar[k] += w2 * (x[k] - goal[k]);
            }
            x_bar[..n].copy_from_slice(&x_prev_bar[..n]);
        }
        x0_bar.copy_from_slice(&x_bar[..n]);
        if p_bar.iter().chain(x0_bar.iter()).any(|v| !v.is_finite()) {
            return Err(Error::NonFinite("BPTT gradient".to_owned()));
        }
        Ok(())
    }

    /// States `x_0..x_T` of the last forward pass, `(T + 1) x n` row-major.
    pub fn states(&self) -> &[f64] {
        &self.xs
    }
    /// Performance inputs `u_perf,t`, `T x d`.
    pub fn u_perf(&self) -> &[f64] {
        &self.u_perf
    }
    /// QP solutions of the steps (filtered inputs, slacks, multipliers).
    pub fn solutions(&self) -> &[EcbfSolution] {
        &self.sols
    }

    /// The continuous-time safety audit of the last forward pass: the smallest `h` (the
    /// true barrier, without the filter margin) of any obstacle over every step, from the
    /// exact intersample minimum.
    pub fn min_h_continuous(&self, plant: &Plant) -> Result<f64> {
        let n = self.n;
        let mut min_h = f64::INFINITY;
        for bar in &self.barriers {
            let truth = Ellipse::new(bar.e(), self.r)?;
            for t in 0..self.steps {
                let x = &self.xs[t * n..(t + 1) * n];
                let s = truth.intersample_min(&plant.chain, x, self.sols[t].u())?;
                min_h = min_h.min(s.h_min);
            }
        }
        Ok(min_h)
    }
}
