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
//! (KKT adjoint, [`diffqp::EcbfQp::backward`]), the LQR law and the rows (the VJP of
//! [`ecbf::constraint_row`]): the state carries gradient into every later QP (nothing is
//! detached). The result is `dL/dp_j` for every obstacle, and `dL/dx_0`.
//!
//! The tape is the states, the performance inputs, the rows `a`, `eta` of every obstacle
//! and the small `Copy` QP solutions; all buffers are sized once per [`Rollout`] (per
//! episode shape), so a step allocates nothing (`tests/no_alloc.rs`).
//!
//! Hot-path structure (the `rollout/fwd_bwd/*` benches, crate docs):
//! * the step loops are monomorphised for the order `r` (`forward_r::<R>`), so every loop
//!   over the state unrolls, and use the chain's `Phi`/`Gamma` coefficients and the LQR
//!   gain directly, with the arithmetic of [`IntegratorChain::step`],
//!   [`IntegratorChain::step_vjp`], [`Lqr::feedback`] and [`Lqr::feedback_vjp`] but
//!   without their per-call checks (the rollout sizes its buffers; `x` is checked at every
//!   step by [`Ellipse::lie_fixed`], the QP inputs by the QP);
//! * `K_alpha(p_j)` is computed once per episode and the Lie derivatives once per step and
//!   obstacle ([`Ellipse::lie_fixed`], bit-identical to [`Barrier::lie`]); the forward
//!   stores the `eta` the backward needs;
//! * the QP is solved straight into the tape ([`diffqp::EcbfQp::solve_in_place`]: copying
//!   a freshly written solution stalls on store-to-load forwarding);
//! * since `K_alpha` is constant over the episode, the backward sums
//!   `dL/dK_alpha = sum_t b_bar_t eta_t` and pulls it back to `p` once
//!   ([`ecbf::k_alpha_vjp`]); the row VJP needs only the state part
//!   ([`Ellipse::lie_vjp_x_fixed`], no environment gradient);
//! * a step whose QP has no active row passes `u_bar` straight to `u_perf` (there
//!   `u = u_perf` and `delta = 0` locally and every row cotangent is zero), skipping the
//!   QP adjoint and the row VJPs.

use diffqp::{ActiveSet, EcbfQp, EcbfSolution, Mode, QpError};
use dynamics::{IntegratorChain, Lqr};
use ecbf::{Barrier, Ellipse, Lie, MAX_ORDER, k_alpha, k_alpha_vjp};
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
    /// `dt^k / k!`, `k = 0..=r`: the scalar entries of `Phi` and `Gamma`, read from the
    /// chain's own matrices so that the rollout's step is bit-identical to
    /// [`IntegratorChain::step`].
    coef: [f64; MAX_ORDER + 1],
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
        let (phi, gamma) = (chain.phi(), chain.gamma());
        let mut coef = [0.0; MAX_ORDER + 1];
        for (k, c) in coef.iter_mut().enumerate().take(r) {
            *c = phi[(0, k * D)];
        }
        coef[r] = gamma[(0, 0)];
        Ok(Self {
            chain,
            coef,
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
    /// `eta_j(x_t)` of every step and obstacle, `T x m` (fixed-size entries, so a step
    /// stores it without a variable-length copy).
    eta: Vec<[f64; MAX_ORDER]>,
    /// `K_alpha(p_j)` of every obstacle, `m x r`.
    k: Vec<f64>,
    sols: Vec<EcbfSolution>,
    has_forward: bool,
}

fn order_error(r: usize) -> Error {
    Error::Shape(format!("chain order {r} outside 1..={MAX_ORDER}"))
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
            eta: vec![[0.0; MAX_ORDER]; steps * m],
            k: vec![0.0; m * r],
            sols: vec![sol; steps],
            has_forward: false,
        })
    }

    /// Number of obstacles `m`.
    pub fn obstacles(&self) -> usize {
        self.m
    }

    /// The plant must be the one the buffers were sized for (order and horizon).
    fn check_plant(&self, plant: &Plant) -> Result<()> {
        if plant.order() == self.r && plant.steps() == self.steps {
            return Ok(());
        }
        Err(Error::Shape(format!(
            "rollout for r = {} and {} steps used with a plant of r = {} and {} steps",
            self.r,
            self.steps,
            plant.order(),
            plant.steps()
        )))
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
        self.check_plant(plant)?;
        self.barriers.clear();
        for e in envs {
            self.barriers.push(plant.filter_barrier(e)?);
        }
        self.p.copy_from_slice(p);
        for j in 0..m {
            let k = k_alpha(&p[j * r..(j + 1) * r])?;
            self.k[j * r..(j + 1) * r].copy_from_slice(&k[..r]);
        }
        self.xs[..n].copy_from_slice(x0);
        let out = match r {
            1 => self.forward_r::<1>(plant, kind),
            2 => self.forward_r::<2>(plant, kind),
            3 => self.forward_r::<3>(plant, kind),
            4 => self.forward_r::<4>(plant, kind),
            5 => self.forward_r::<5>(plant, kind),
            6 => self.forward_r::<6>(plant, kind),
            7 => self.forward_r::<7>(plant, kind),
            8 => self.forward_r::<8>(plant, kind),
            _ => Err(order_error(r)),
        }?;
        if !out.loss.is_finite() {
            return Err(Error::NonFinite(format!("episode loss is {}", out.loss)));
        }
        self.has_forward = true;
        Ok(out)
    }

    /// The step loop of [`forward`](Self::forward) for the order `R` (a compile-time
    /// constant, so every loop over the state is unrolled). The buffers are sized by
    /// [`Rollout::new`] and checked by `forward`; `x` itself is checked (length,
    /// finiteness) by the barrier's Lie derivatives at every step, the inputs by the QP.
    // Index loops over compile-time bounds: they mirror the block formulas of `Phi`,
    // `Gamma` and `K` and unroll completely.
    #[allow(clippy::needless_range_loop)]
    fn forward_r<const R: usize>(&mut self, plant: &Plant, kind: QpKind) -> Result<Outcome> {
        let n = D * R;
        let m = self.m;
        let goal = &plant.x_goal[..n];
        let k_lqr = &plant.lqr.k_row_major()[..D * n];
        let c = &plant.coef;
        let mut state_cost = 0.0;
        let mut slack_sq = 0.0;
        let mut infeasible_steps = 0;
        let mut warm: Option<ActiveSet> = None;
        for t in 0..self.steps {
            let (past, future) = self.xs.split_at_mut((t + 1) * n);
            let x = &past[t * n..(t + 1) * n];
            let x_next = &mut future[..n];
            let mut dx = [0.0; 2 * MAX_ORDER];
            for k in 0..n {
                dx[k] = x[k] - goal[k];
                state_cost += dx[k] * dx[k];
            }
            // u_perf = -K (x - x_goal), as `Lqr::feedback`.
            let mut u_perf = [0.0; D];
            for (i, ui) in u_perf.iter_mut().enumerate() {
                let row = &k_lqr[i * n..(i + 1) * n];
                let mut acc = 0.0;
                for k in 0..n {
                    acc += row[k] * dx[k];
                }
                *ui = -acc;
            }
            self.u_perf[t * D..(t + 1) * D].copy_from_slice(&u_perf);
            let a = &mut self.a[t * m * D..(t + 1) * m * D];
            let b = &mut self.b[t * m..(t + 1) * m];
            let eta = &mut self.eta[t * m..(t + 1) * m];
            for j in 0..m {
                // The row of `ecbf::constraint_row` with the episode's K_alpha:
                // a = L_g L_f^{r-1} h, b = L_f^r h + K_alpha . eta.
                let lie = self.barriers[j].lie_fixed::<R>(x)?;
                let k = &self.k[j * R..(j + 1) * R];
                let mut kb = 0.0;
                for i in 0..R {
                    kb += k[i] * lie.eta[i];
                }
                a[j * D..(j + 1) * D].copy_from_slice(&lie.lg);
                b[j] = lie.lf_r + kb;
                eta[j] = lie.eta;
            }
            // Solved straight into the tape (no copy of the solution, see
            // `EcbfQp::solve_in_place`).
            let sol = &mut self.sols[t];
            match kind {
                QpKind::Slack => {
                    self.qp
                        .solve_in_place(&u_perf, a, b, Mode::Slack(plant.zeta), warm, sol)?;
                }
                QpKind::Hard => {
                    match self.qp.solve_in_place(&u_perf, a, b, Mode::Hard, warm, sol) {
                        Ok(()) => {}
                        Err(QpError::Infeasible(_)) => {
                            infeasible_steps += 1;
                            self.qp.solve_in_place(
                                &u_perf,
                                a,
                                b,
                                Mode::Slack(plant.zeta),
                                None,
                                sol,
                            )?;
                        }
                        Err(e) => return Err(e.into()),
                    }
                }
            }
            let sol = &self.sols[t];
            for d in sol.delta() {
                slack_sq += d * d;
            }
            warm = Some(sol.active());
            // x_next = Phi x + Gamma u, as `IntegratorChain::step` (same arithmetic).
            let u = sol.u();
            for i in 0..R {
                for ax in 0..D {
                    let mut acc = c[R - i] * u[ax];
                    for j in i..R {
                        acc += c[j - i] * x[j * D + ax];
                    }
                    x_next[i * D + ax] = acc;
                }
            }
        }
        let x_t = &self.xs[self.steps * n..(self.steps + 1) * n];
        for k in 0..n {
            let d = x_t[k] - goal[k];
            state_cost += d * d;
        }
        let state_cost = plant.state_weight * state_cost;
        let slack_cost = plant.lambda_delta * slack_sq;
        Ok(Outcome {
            loss: state_cost + slack_cost,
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
        self.check_plant(plant)?;
        match r {
            1 => self.backward_r::<1>(plant, p_bar, x0_bar),
            2 => self.backward_r::<2>(plant, p_bar, x0_bar),
            3 => self.backward_r::<3>(plant, p_bar, x0_bar),
            4 => self.backward_r::<4>(plant, p_bar, x0_bar),
            5 => self.backward_r::<5>(plant, p_bar, x0_bar),
            6 => self.backward_r::<6>(plant, p_bar, x0_bar),
            7 => self.backward_r::<7>(plant, p_bar, x0_bar),
            8 => self.backward_r::<8>(plant, p_bar, x0_bar),
            _ => Err(order_error(r)),
        }?;
        if p_bar.iter().chain(x0_bar.iter()).any(|v| !v.is_finite()) {
            return Err(Error::NonFinite("BPTT gradient".to_owned()));
        }
        Ok(())
    }

    /// The reverse sweep of [`backward`](Self::backward) for the order `R`.
    #[allow(clippy::needless_range_loop)]
    fn backward_r<const R: usize>(
        &self,
        plant: &Plant,
        p_bar: &mut [f64],
        x0_bar: &mut [f64],
    ) -> Result<()> {
        let n = D * R;
        let m = self.m;
        let goal = &plant.x_goal[..n];
        let k_lqr = &plant.lqr.k_row_major()[..D * n];
        let c = &plant.coef;
        let w2 = 2.0 * plant.state_weight;
        // x_bar (cotangent of x_{t+1}) and x_prev_bar (of x_t) alternate between two
        // arrays; swapping the references avoids copying them every step.
        let mut bufs = [[0.0; 2 * MAX_ORDER]; 2];
        let (first, second) = bufs.split_at_mut(1);
        let mut x_bar: &mut [f64; 2 * MAX_ORDER] = &mut first[0];
        let mut x_prev_bar: &mut [f64; 2 * MAX_ORDER] = &mut second[0];
        let x_t = &self.xs[self.steps * n..(self.steps + 1) * n];
        for k in 0..n {
            x_bar[k] = w2 * (x_t[k] - goal[k]);
        }
        // dL/dK_alpha of every obstacle, summed over the steps (K_alpha is constant).
        let mut k_bar = [0.0; diffqp::M_MAX * MAX_ORDER];
        let mut delta_bar = [0.0; diffqp::M_MAX];
        let mut a_bar = [0.0; diffqp::M_MAX * D];
        let mut b_bar = [0.0; diffqp::M_MAX];
        let mut lie_bar = Lie::zeros(R)?;
        for t in (0..self.steps).rev() {
            let x = &self.xs[t * n..(t + 1) * n];
            let sol = &self.sols[t];
            // x_prev_bar = Phi^T x_bar, u_bar = Gamma^T x_bar, as `IntegratorChain::step_vjp`.
            let mut u_bar = [0.0; D];
            for ax in 0..D {
                let mut ub = 0.0;
                for i in 0..R {
                    ub += c[R - i] * x_bar[i * D + ax];
                }
                u_bar[ax] = ub;
                for j in 0..R {
                    let mut acc = 0.0;
                    for i in 0..j + 1 {
                        acc += c[j - i] * x_bar[i * D + ax];
                    }
                    x_prev_bar[j * D + ax] = acc;
                }
            }
            let mut u_perf_bar = [0.0; D];
            if sol.active().is_empty() {
                u_perf_bar = u_bar;
            } else {
                for (db, d) in delta_bar.iter_mut().zip(sol.delta()) {
                    *db = 2.0 * plant.lambda_delta * d;
                }
                self.qp.backward(
                    sol,
                    &self.a[t * m * D..(t + 1) * m * D],
                    &u_bar,
                    &delta_bar[..m],
                    &mut u_perf_bar,
                    &mut a_bar[..m * D],
                    &mut b_bar[..m],
                )?;
                let eta = &self.eta[t * m..(t + 1) * m];
                for j in sol.active().iter() {
                    // The VJP of `ecbf::constraint_row`: eta_bar = b_bar K_alpha,
                    // lf_bar = b_bar, lg_bar = a_bar; K_bar = b_bar eta.
                    let bb = b_bar[j];
                    let k = &self.k[j * R..(j + 1) * R];
                    for (eb, ki) in lie_bar.eta_mut().iter_mut().zip(k) {
                        *eb = bb * ki;
                    }
                    lie_bar.lf_r = bb;
                    lie_bar.lg = [a_bar[j * D], a_bar[j * D + 1]];
                    self.barriers[j].lie_vjp_x_fixed::<R>(x, &lie_bar, &mut x_prev_bar[..n])?;
                    let kb = &mut k_bar[j * R..(j + 1) * R];
                    for i in 0..R {
                        kb[i] += bb * eta[j][i];
                    }
                }
            }
            // x_prev_bar -= K^T u_perf_bar (`Lqr::feedback_vjp`), plus the state cost.
            for (i, ub) in u_perf_bar.iter().enumerate() {
                let row = &k_lqr[i * n..(i + 1) * n];
                for k in 0..n {
                    x_prev_bar[k] -= row[k] * ub;
                }
            }
            for k in 0..n {
                x_prev_bar[k] += w2 * (x[k] - goal[k]);
            }
            std::mem::swap(&mut x_bar, &mut x_prev_bar);
        }
        x0_bar.copy_from_slice(&x_bar[..n]);
        p_bar.fill(0.0);
        for j in 0..m {
            let rows = j * R..(j + 1) * R;
            k_alpha_vjp(
                &self.p[rows.clone()],
                &k_bar[rows.clone()],
                &mut p_bar[rows],
            )?;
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
