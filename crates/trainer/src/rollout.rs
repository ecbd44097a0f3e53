//! One episode with its tape, and the back-propagation-through-time sweep, for any system,
//! controller and barrier shape (monomorphised: `Rollout<Sys, Ctrl, N, M>`).
//!
//! Forward, for `t = 0..T-1`: `u_perf = k(x_t)` (the performance controller), the rows
//! `a_j . u + b_j >= 0` of every obstacle with its poles `p_j` (the [`SafetyFilter`]'s
//! rows: ECBF with the sampled-data condition merged in on chains), the QP
//! `(u_t, delta_t)`, and the step `x_{t+1} = F(x_t, u_t)` of the system (exact for chains,
//! RK4 otherwise). The loss is
//!
//! `L = (dt / dt_ref) sum_{t=0..T} sum_i w_i (x_t,i - x_goal,i)^2 + lambda_delta sum_t |delta_t|^2`.
//!
//! Backward: the adjoint `x_bar` runs from `t = T` down to `0` through the step
//! ([`System::step_vjp`]), the QP and the rows ([`SafetyFilter::backward_step`]) and the
//! controller ([`Controller::control_vjp`]): the state carries gradient into every later QP
//! (nothing is detached). `K_alpha` is constant over the episode, so the sweep sums
//! `dL/dK_alpha` and pulls it back to the poles once ([`ecbf::k_alpha_vjp`]).
//!
//! All buffers are sized once per [`Rollout`] (episode shape), so a step allocates nothing.

use diffqp::{ActiveSet, EcbfSolution};
use dynamics::{Controller, System};
use ecbf::{FilterConfig, FilterMode, Lie, RowOptions, RowTape, SafetyFilter, Shape, ShapeKind};

use crate::{Error, Result};

/// Which QP the rollout solves at every step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum QpKind {
    /// Training: one slack per obstacle row, weight `zeta`.
    Slack,
    /// Test time: hard constraints; a step whose hard QP is infeasible falls back to the
    /// slack QP and is counted in [`Outcome::infeasible_steps`].
    Hard,
}

/// What does not change between episodes of one configuration: the system, the
/// controller, the goal, the loss weights and the filter settings.
#[derive(Clone, Debug)]
pub struct Plant<Sys, Ctrl, const N: usize, const M: usize> {
    /// The system.
    pub system: Sys,
    /// The performance controller.
    pub controller: Ctrl,
    x_goal: [f64; N],
    weights: [f64; N],
    steps: usize,
    state_weight: f64,
    lambda_delta: f64,
    zeta: f64,
    eps: f64,
    r: usize,
    rows: RowOptions,
    pole_cap: f64,
    shapes: Vec<ShapeKind>,
    limits: Option<(Vec<f64>, Vec<f64>)>,
}

/// The scalar settings of a [`Plant`].
#[derive(Clone, Debug, PartialEq)]
pub struct PlantSettings<const N: usize> {
    /// Goal state.
    pub x_goal: [f64; N],
    /// Loss weights `w`.
    pub weights: [f64; N],
    /// Steps per episode `T`.
    pub steps: usize,
    /// `dt / dt_ref`.
    pub state_weight: f64,
    /// Slack penalty weight.
    pub lambda_delta: f64,
    /// Slack weight of the QP.
    pub zeta: f64,
    /// Margin of the validity bounds.
    pub eps: f64,
    /// Relative degree.
    pub r: usize,
    /// Row margin and sampled-data option.
    pub rows: RowOptions,
    /// Upper cap of the poles (`+inf`: none).
    pub pole_cap: f64,
    /// Shape of every obstacle.
    pub shapes: Vec<ShapeKind>,
    /// Input limits `(u_min, u_max)` (length `M` each), hard in both QPs.
    pub limits: Option<(Vec<f64>, Vec<f64>)>,
}

/// Summary of one forward pass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// The loss `L`.
    pub loss: f64,
    /// Its state term.
    pub state_cost: f64,
    /// Its slack term `lambda_delta sum |delta_t|^2`.
    pub slack_cost: f64,
    /// Steps whose hard QP was infeasible (slack fallback used); 0 in training.
    pub infeasible_steps: usize,
}

/// The continuous-time safety audit of one episode: the smallest true `h` (no margin) of
/// any obstacle over every step, and where.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Audit {
    /// The minimum.
    pub min_h: f64,
    /// The step in which it occurs.
    pub step: usize,
    /// The time since the episode start.
    pub time: f64,
    /// The obstacle.
    pub obstacle: usize,
    /// Whether every step's minimum was exact (chains with quadric barriers) rather than
    /// the sampled estimate.
    pub exact: bool,
}

impl<Sys, Ctrl, const N: usize, const M: usize> Plant<Sys, Ctrl, N, M>
where
    Sys: System<N, M> + Clone,
    Ctrl: Controller<N, M>,
{
    /// A plant from its parts.
    pub fn new(system: Sys, controller: Ctrl, settings: PlantSettings<N>) -> Self {
        Self {
            system,
            controller,
            x_goal: settings.x_goal,
            weights: settings.weights,
            steps: settings.steps,
            state_weight: settings.state_weight,
            lambda_delta: settings.lambda_delta,
            zeta: settings.zeta,
            eps: settings.eps,
            r: settings.r,
            rows: settings.rows,
            pole_cap: settings.pole_cap,
            shapes: settings.shapes,
            limits: settings.limits,
        }
    }

    /// The goal state.
    pub fn x_goal(&self) -> &[f64; N] {
        &self.x_goal
    }
    /// Relative degree `r`.
    pub fn order(&self) -> usize {
        self.r
    }
    /// Steps per episode `T`.
    pub fn steps(&self) -> usize {
        self.steps
    }
    /// Margin `eps` of the validity bounds.
    pub fn eps(&self) -> f64 {
        self.eps
    }
    /// Row options (margin, sampled-data row).
    pub fn row_options(&self) -> &RowOptions {
        &self.rows
    }
    /// The obstacle shapes.
    pub fn shapes(&self) -> &[ShapeKind] {
        &self.shapes
    }

    /// The barrier of obstacle `j` with parameters `env`.
    ///
    /// # Errors
    /// [`Error::Shape`] for `j` out of range, the shape's validation error.
    pub fn barrier(&self, j: usize, env: &[f64]) -> Result<Shape> {
        let kind = *self.shapes.get(j).ok_or_else(|| {
            Error::Shape(format!(
                "obstacle {j} of a plant with {} obstacles",
                self.shapes.len()
            ))
        })?;
        Ok(Shape::new(kind, env)?)
    }

    /// `eta0 = [h, ..., h^(r-1)]` of the filter barrier `h - h_margin` (floored as in
    /// [`ecbf::RowOptions::margin_for`]) of obstacle `j` at
    /// `x0` (what the validity bounds and the alpha-net head see).
    ///
    /// # Errors
    /// The barrier's and the Lie derivatives' errors.
    pub fn eta0(&self, j: usize, env: &[f64], x0: &[f64; N]) -> Result<Lie<M>> {
        let b = self.barrier(j, env)?;
        let margin = self.rows.margin_for(&self.system, &b);
        Ok(ecbf::lie(&self.system, &b, x0, self.r, margin)?)
    }

    /// `h` of obstacle `j` at `x0` and the margin its rows subtract from `h`: `h_margin`,
    /// or the rounding floor of [`ecbf::RowOptions::margin_for`] where that is larger.
    ///
    /// # Errors
    /// The barrier's validation error, [`Error::Shape`].
    pub fn h_and_margin(&self, j: usize, env: &[f64], x0: &[f64; N]) -> Result<(f64, f64)> {
        let b = self.barrier(j, env)?;
        Ok((
            ecbf::Barrier::<N>::h(&b, x0),
            self.rows.margin_for(&self.system, &b),
        ))
    }
}

/// Buffers and tape of episodes with `m` obstacles; reuse it for many episodes.
#[derive(Clone, Debug)]
pub struct Rollout<Sys, Ctrl, const N: usize, const M: usize> {
    filter: SafetyFilter<Sys, Shape, N, M>,
    m: usize,
    r: usize,
    steps: usize,
    xs: Vec<[f64; N]>,
    u_perf: Vec<[f64; M]>,
    a: Vec<f64>,
    b: Vec<f64>,
    tapes: Vec<RowTape<M>>,
    sols: Vec<EcbfSolution>,
    a_bar: Vec<f64>,
    b_bar: Vec<f64>,
    delta_bar: Vec<f64>,
    k_bar: Vec<f64>,
    has_forward: bool,
    _ctrl: std::marker::PhantomData<fn() -> Ctrl>,
}

fn placeholder(kind: ShapeKind) -> Result<Shape> {
    let theta: &[f64] = match kind {
        ShapeKind::Ellipse => &[0.0, 0.0, 1.0, 1.0, 0.0],
        ShapeKind::Ellipsoid => &[0.0, 0.0, 0.0, 1.0, 1.0, 1.0],
        ShapeKind::Circle | ShapeKind::HalfPlane => &[0.0, 1.0, 1.0],
        ShapeKind::Sphere | ShapeKind::HalfSpace => &[0.0, 0.0, 1.0, 1.0],
        _ => &[0.0, 0.0, 1.0, 0.0, 0.0, 1.0],
    };
    Ok(Shape::new(kind, theta)?)
}

impl<Sys, Ctrl, const N: usize, const M: usize> Rollout<Sys, Ctrl, N, M>
where
    Sys: System<N, M> + Clone,
    Ctrl: Controller<N, M>,
{
    /// Buffers for episodes of `plant` (`1 <= m <= diffqp::M_MAX` obstacles).
    ///
    /// # Errors
    /// [`Error::Config`] for no obstacles, the filter's errors.
    pub fn new(plant: &Plant<Sys, Ctrl, N, M>) -> Result<Self> {
        let m = plant.shapes.len();
        if m == 0 {
            return Err(Error::Config {
                field: "env.obstacles".to_owned(),
                value: "0".to_owned(),
                reason: "a rollout needs at least one obstacle".to_owned(),
            });
        }
        let (r, steps) = (plant.r, plant.steps);
        let barriers = plant
            .shapes
            .iter()
            .map(|&k| placeholder(k))
            .collect::<Result<Vec<_>>>()?;
        let config = FilterConfig {
            mode: FilterMode::Hard {
                fallback_zeta: plant.zeta,
            },
            rows: plant.rows,
            eps: plant.eps,
            pole_cap: plant.pole_cap,
        };
        let mut filter =
            SafetyFilter::new(plant.system.clone(), barriers, r, &vec![1.0; m * r], config)?;
        if let Some((lo, hi)) = &plant.limits {
            let len = |name: &str, v: &[f64]| {
                <[f64; M]>::try_from(v).map_err(|_| Error::Config {
                    field: format!("system.{name}"),
                    value: format!("{v:?}"),
                    reason: format!("needs {M} entries, one per input"),
                })
            };
            filter = filter.with_limits(len("u_min", lo)?, len("u_max", hi)?)?;
        }
        let tape = RowTape {
            lie: Lie::zeros(r)?,
            sampled: None,
            sampled_active: false,
        };
        let sol =
            diffqp::EcbfQp::new(M, 0)?.solve(&[0.0; M], &[], &[], diffqp::Mode::Hard, None)?;
        Ok(Self {
            filter,
            m,
            r,
            steps,
            xs: vec![[0.0; N]; steps + 1],
            u_perf: vec![[0.0; M]; steps],
            a: vec![0.0; steps * m * M],
            b: vec![0.0; steps * m],
            tapes: vec![tape; steps * m],
            sols: vec![sol; steps],
            a_bar: vec![0.0; m * M],
            b_bar: vec![0.0; m],
            delta_bar: vec![0.0; m],
            k_bar: vec![0.0; m * r],
            has_forward: false,
            _ctrl: std::marker::PhantomData,
        })
    }

    /// Number of obstacles `m`.
    pub fn obstacles(&self) -> usize {
        self.m
    }

    /// Runs one episode from `x0` among the obstacles `envs` (parameter vectors) with the
    /// poles `p` (`m x r`, row `j` for obstacle `j`), recording the tape.
    ///
    /// # Errors
    /// [`Error::Shape`] for mismatched lengths, the barriers', the filter's and the QP's
    /// errors, [`Error::NonFinite`] for a state or loss that overflows.
    pub fn forward(
        &mut self,
        plant: &Plant<Sys, Ctrl, N, M>,
        envs: &[Vec<f64>],
        x0: &[f64],
        p: &[f64],
        kind: QpKind,
    ) -> Result<Outcome> {
        self.has_forward = false;
        let (m, r) = (self.m, self.r);
        if envs.len() != m || x0.len() != N || p.len() != m * r {
            return Err(Error::Shape(format!(
                "rollout for {m} obstacles, n = {N}, r = {r} got {} obstacles, x0 of length {}, {} poles",
                envs.len(),
                x0.len(),
                p.len()
            )));
        }
        if plant.steps != self.steps || plant.r != r {
            return Err(Error::Shape(format!(
                "rollout for r = {r} and {} steps used with a plant of r = {} and {} steps",
                self.steps, plant.r, plant.steps
            )));
        }
        for (j, e) in envs.iter().enumerate() {
            self.filter.set_barrier(j, plant.barrier(j, e)?)?;
        }
        self.filter.set_poles(p)?;
        self.filter.set_mode(match kind {
            QpKind::Slack => FilterMode::Slack { zeta: plant.zeta },
            QpKind::Hard => FilterMode::Hard {
                fallback_zeta: plant.zeta,
            },
        })?;
        self.xs[0] = dynamics::check_state::<N>("x0", x0)?;
        let mut state_cost = 0.0;
        let mut slack_sq = 0.0;
        let mut infeasible_steps = 0;
        let mut warm: Option<ActiveSet> = None;
        let goal = &plant.x_goal;
        for t in 0..self.steps {
            let x = &self.xs[t];
            for k in 0..N {
                let d = x[k] - goal[k];
                state_cost += d * d * plant.weights[k];
            }
            let u_perf = plant.controller.control(x);
            let a = &mut self.a[t * m * M..(t + 1) * m * M];
            let b = &mut self.b[t * m..(t + 1) * m];
            let tapes = &mut self.tapes[t * m..(t + 1) * m];
            self.filter.rows_into(x, a, b, tapes)?;
            let sol = &mut self.sols[t];
            if self.filter.solve_into(&u_perf, a, b, warm, sol)? {
                infeasible_steps += 1;
            }
            for d in sol.delta() {
                slack_sq += d * d;
            }
            // Recorded after the solve: copied whole straight after the controller wrote it
            // entry by entry, it was reloaded before the stores retired (a store-forwarding
            // stall).
            self.u_perf[t] = u_perf;
            warm = Some(sol.active());
            let mut u = [0.0; M];
            u.copy_from_slice(sol.u());
            let x_next = plant.system.step(x, &u);
            if !x_next.iter().all(|v| v.is_finite()) {
                return Err(Error::NonFinite(format!(
                    "state at step {} overflowed",
                    t + 1
                )));
            }
            self.xs[t + 1] = x_next;
        }
        let x_t = &self.xs[self.steps];
        for k in 0..N {
            let d = x_t[k] - goal[k];
            state_cost += d * d * plant.weights[k];
        }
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
    ///
    /// # Errors
    /// [`Error::Shape`] before a forward or for wrong lengths, the filter's errors,
    /// [`Error::NonFinite`] for an overflowing gradient.
    pub fn backward(
        &mut self,
        plant: &Plant<Sys, Ctrl, N, M>,
        p_bar: &mut [f64],
        x0_bar: &mut [f64],
    ) -> Result<()> {
        let (m, r) = (self.m, self.r);
        if !self.has_forward {
            return Err(Error::Shape(
                "rollout backward before a successful forward".to_owned(),
            ));
        }
        if p_bar.len() != m * r || x0_bar.len() != N {
            return Err(Error::Shape(format!(
                "rollout backward needs p_bar of {} and x0_bar of {N}, got {} and {}",
                m * r,
                p_bar.len(),
                x0_bar.len()
            )));
        }
        let goal = &plant.x_goal;
        let w2 = 2.0 * plant.state_weight;
        let x_t = &self.xs[self.steps];
        let mut x_bar = [0.0; N];
        for k in 0..N {
            x_bar[k] = w2 * plant.weights[k] * (x_t[k] - goal[k]);
        }
        self.k_bar.fill(0.0);
        for t in (0..self.steps).rev() {
            let x = &self.xs[t];
            let sol = &self.sols[t];
            let mut u = [0.0; M];
            u.copy_from_slice(sol.u());
            let (mut x_prev_bar, u_bar) = plant.system.step_vjp(x, &u, &x_bar);
            for (db, d) in self.delta_bar.iter_mut().zip(sol.delta()) {
                *db = 2.0 * plant.lambda_delta * d;
            }
            let mut u_perf_bar = [0.0; M];
            self.filter.backward_step(
                x,
                &self.a[t * m * M..(t + 1) * m * M],
                &self.tapes[t * m..(t + 1) * m],
                sol,
                &u_bar,
                &self.delta_bar,
                (&mut self.a_bar, &mut self.b_bar),
                &mut x_prev_bar,
                &mut u_perf_bar,
                &mut self.k_bar,
            )?;
            let xc = plant.controller.control_vjp(x, &u_perf_bar);
            for k in 0..N {
                x_prev_bar[k] += xc[k];
                x_prev_bar[k] += w2 * plant.weights[k] * (x[k] - goal[k]);
            }
            x_bar = x_prev_bar;
        }
        x0_bar.copy_from_slice(&x_bar);
        p_bar.fill(0.0);
        let poles = self.filter.poles();
        for j in 0..m {
            let rows = j * r..(j + 1) * r;
            ecbf::k_alpha_vjp(
                &poles[rows.clone()],
                &self.k_bar[rows.clone()],
                &mut p_bar[rows],
            )?;
        }
        if p_bar.iter().chain(x0_bar.iter()).any(|v| !v.is_finite()) {
            return Err(Error::NonFinite("BPTT gradient".to_owned()));
        }
        Ok(())
    }

    /// States `x_0..x_T` of the last forward pass.
    pub fn states(&self) -> &[[f64; N]] {
        &self.xs
    }
    /// Performance inputs `u_perf,t`.
    pub fn u_perf(&self) -> &[[f64; M]] {
        &self.u_perf
    }
    /// QP solutions of the steps (filtered inputs, slacks, multipliers).
    pub fn solutions(&self) -> &[EcbfSolution] {
        &self.sols
    }
    /// The safety filter (barriers and poles of the last episode).
    pub fn filter(&self) -> &SafetyFilter<Sys, Shape, N, M> {
        &self.filter
    }

    /// The continuous-time safety audit of the last forward pass ([`Audit`]): the minimum
    /// of every obstacle's true `h` over every zero-order-hold step ([`ecbf::step_min`]).
    ///
    /// # Errors
    /// Those of [`ecbf::step_min`].
    pub fn audit(&self, plant: &Plant<Sys, Ctrl, N, M>) -> Result<Audit> {
        let mut out = Audit {
            min_h: f64::INFINITY,
            step: 0,
            time: 0.0,
            obstacle: 0,
            exact: true,
        };
        let dt = plant.system.dt();
        for (j, bar) in self.filter.barriers().iter().enumerate() {
            for t in 0..self.steps {
                let mut u = [0.0; M];
                u.copy_from_slice(self.sols[t].u());
                let s = ecbf::step_min(&plant.system, bar, &self.xs[t], &u)?;
                out.exact &= s.exact;
                if s.h_min < out.min_h {
                    out = Audit {
                        min_h: s.h_min,
                        step: t,
                        time: t as f64 * dt + s.s_min,
                        obstacle: j,
                        exact: out.exact,
                    };
                }
            }
        }
        Ok(out)
    }
}
