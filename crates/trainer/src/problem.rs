//! From a configuration to a running problem: the one place where the runtime
//! configuration (system kind, order, dimension) picks the compile-time types
//! (`Rollout<Sys, Ctrl, N, M>`), behind the object-safe [`Problem`] and [`DynRollout`].
//!
//! Everything above (training, evaluation, the command line, the Python bindings) talks to
//! a [`Problem`]; every hot loop below runs monomorphised for the concrete system, so the
//! integrator chain keeps its unrolled fast path.

use std::sync::Arc;

use alphanet::{AlphaNet, AlphaNetWorkspace};
use dynamics::{
    Controller, Drag, IntegratorChain, LinearFeedback, PointMassDrag, System, Unicycle,
    UnicycleGains, UnicycleGoal, lqr_feedback,
};
use ecbf::RowOptions;
use rayon::prelude::*;

use crate::config::{Config, ContextKind, ControllerKind, SystemSpec};
use crate::rollout::{Audit, Outcome, Plant, PlantSettings, QpKind, Rollout};
use crate::sampler::Episode;
use crate::{Error, Result};

/// One episode's recorded trajectory, flattened row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// States `x_0..x_T`, `(T + 1) x n`.
    pub states: Vec<f64>,
    /// Performance inputs, `T x M`.
    pub u_perf: Vec<f64>,
    /// Filtered inputs, `T x M`.
    pub u: Vec<f64>,
    /// Slacks, `T x m`.
    pub delta: Vec<f64>,
    /// The true `h` of every obstacle at every sample, `(T + 1) x m`.
    pub h: Vec<f64>,
    /// State dimension `n`.
    pub n: usize,
    /// Input dimension `M`.
    pub inputs: usize,
    /// Number of obstacles `m`.
    pub obstacles: usize,
}

/// A rollout of some system behind a trait object (a [`Rollout`] with its plant).
pub trait DynRollout: Send {
    /// Runs one episode with poles `p` (`m x r`); see [`Rollout::forward`].
    ///
    /// # Errors
    /// Those of [`Rollout::forward`].
    fn forward(&mut self, episode: &Episode, p: &[f64], kind: QpKind) -> Result<Outcome>;
    /// BPTT of the last forward; see [`Rollout::backward`].
    ///
    /// # Errors
    /// Those of [`Rollout::backward`].
    fn backward(&mut self, p_bar: &mut [f64], x0_bar: &mut [f64]) -> Result<()>;
    /// The continuous-time audit of the last forward; see [`Rollout::audit`].
    ///
    /// # Errors
    /// Those of [`Rollout::audit`].
    fn audit(&self) -> Result<Audit>;
    /// The recorded trajectory of the last forward.
    fn trajectory(&self) -> Trajectory;
    /// `dt sum_t |u_t - u_perf,t|^2` of the last forward.
    fn filter_effort(&self) -> f64;
    /// The final state `x_T` of the last forward.
    fn final_state(&self) -> Vec<f64>;
}

/// A configured problem: system, controller, obstacles, loss (object-safe).
pub trait Problem: Send + Sync {
    /// The configuration it was built from.
    fn config(&self) -> &Config;
    /// Fresh rollout buffers.
    ///
    /// # Errors
    /// Those of [`Rollout::new`].
    fn rollout(&self) -> Result<Box<dyn DynRollout>>;
    /// `eta0 = [h - margin, h', ..., h^(r-1)]` of the filter barrier of obstacle `j`
    /// (parameters `env`) at `x0`, with the margin of [`Problem::h_and_margin`].
    ///
    /// # Errors
    /// The barrier's and the Lie derivatives' errors, [`Error::Shape`].
    fn eta0(&self, j: usize, env: &[f64], x0: &[f64]) -> Result<Vec<f64>>;
    /// `h` of obstacle `j` at `x0`, and the margin its rows subtract from `h`:
    /// `ecbf.h_margin`, or the rounding floor (`ecbf::RowOptions::margin_for`) where that
    /// is larger.
    ///
    /// # Errors
    /// The barrier's validation error, [`Error::Shape`].
    fn h_and_margin(&self, j: usize, env: &[f64], x0: &[f64]) -> Result<(f64, f64)>;
    /// Mean loss and mean gradient of `net` over `episodes` (parallel, reduced in episode
    /// order: bit-identical for any thread count).
    ///
    /// # Errors
    /// Those of the net, the rollouts and the sampler.
    fn batch_loss_grad(&self, net: &AlphaNet, episodes: &[Episode], kind: QpKind) -> Result<Batch>;
}

/// One episode's result inside a [`Batch`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeSummary {
    /// Loss terms and infeasibility count.
    pub outcome: Outcome,
    /// Smallest pole of the episode.
    pub p_min: f64,
    /// Largest pole of the episode.
    pub p_max: f64,
}

/// Losses of a batch of episodes and their mean gradient.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// Per-episode results, in episode order.
    pub episodes: Vec<EpisodeSummary>,
    /// Mean of the episodes' `dL/dtheta`.
    pub grad: Vec<f64>,
}

/// The alpha-net's poles for every obstacle of `episode` (`m x r` into `p`), one
/// workspace per obstacle (`ws`).
///
/// # Errors
/// [`Error::Shape`] for buffers of the wrong size, and those of [`Problem::eta0`] and the
/// net.
pub fn net_poles(
    problem: &dyn Problem,
    net: &AlphaNet,
    episode: &Episode,
    ws: &mut [AlphaNetWorkspace],
    p: &mut [f64],
) -> Result<()> {
    let cfg = problem.config();
    let r = cfg.order();
    if ws.len() < episode.envs.len() || p.len() != episode.envs.len() * r {
        return Err(Error::Shape(format!(
            "episode with {} obstacles for buffers of {} workspaces and {} poles",
            episode.envs.len(),
            ws.len(),
            p.len()
        )));
    }
    let mut ctx = vec![0.0; net.layout().context_dim];
    let cap = cfg.pole_cap();
    for (j, e) in episode.envs.iter().enumerate() {
        ws[j].set_cap(cap)?;
        let eta0 = problem.eta0(j, e, &episode.x0)?;
        context_into(cfg.net().context, &episode.envs, j, &mut ctx);
        net.poles(
            e,
            &episode.x0,
            &ctx,
            &eta0,
            cfg.ecbf().eps,
            &mut ws[j],
            &mut p[j * r..(j + 1) * r],
        )?;
    }
    Ok(())
}

/// Length of the context input for `kind` with parameter vectors of length `env_dim`.
pub fn context_dim(kind: ContextKind, env_dim: usize) -> usize {
    match kind {
        ContextKind::None => 0,
        ContextKind::MeanOthers => env_dim,
    }
}

/// The context of obstacle `j` among `envs` into `out` (length [`context_dim`]): for
/// [`ContextKind::MeanOthers`] the mean of the other obstacles' parameter vectors (zeros
/// when there is no other).
pub fn context_into(kind: ContextKind, envs: &[Vec<f64>], j: usize, out: &mut [f64]) {
    out.fill(0.0);
    if kind == ContextKind::MeanOthers && envs.len() > 1 {
        let w = 1.0 / (envs.len() - 1) as f64;
        for (_, e) in envs.iter().enumerate().filter(|(k, _)| *k != j) {
            for (o, v) in out.iter_mut().zip(e) {
                *o += w * v;
            }
        }
    }
}

struct Typed<Sys, Ctrl, const N: usize, const M: usize> {
    cfg: Config,
    plant: Arc<Plant<Sys, Ctrl, N, M>>,
}

struct TypedRollout<Sys, Ctrl, const N: usize, const M: usize> {
    plant: Arc<Plant<Sys, Ctrl, N, M>>,
    rollout: Rollout<Sys, Ctrl, N, M>,
}

impl<Sys, Ctrl, const N: usize, const M: usize> DynRollout for TypedRollout<Sys, Ctrl, N, M>
where
    Sys: System<N, M> + Clone + 'static,
    Ctrl: Controller<N, M> + 'static,
{
    fn forward(&mut self, episode: &Episode, p: &[f64], kind: QpKind) -> Result<Outcome> {
        self.rollout
            .forward(&self.plant, &episode.envs, &episode.x0, p, kind)
    }

    fn backward(&mut self, p_bar: &mut [f64], x0_bar: &mut [f64]) -> Result<()> {
        self.rollout.backward(&self.plant, p_bar, x0_bar)
    }

    fn audit(&self) -> Result<Audit> {
        self.rollout.audit(&self.plant)
    }

    fn trajectory(&self) -> Trajectory {
        let r = &self.rollout;
        let m = r.obstacles();
        let states: Vec<f64> = r.states().iter().flatten().copied().collect();
        let u_perf: Vec<f64> = r.u_perf().iter().flatten().copied().collect();
        let u: Vec<f64> = r.solutions().iter().flat_map(|s| s.u().to_vec()).collect();
        let delta: Vec<f64> = r.solutions().iter().flat_map(|s| s.delta()).collect();
        let mut h = Vec::with_capacity(r.states().len() * m);
        for x in r.states() {
            for b in r.filter().barriers() {
                h.push(ecbf::Barrier::<N>::h(b, x));
            }
        }
        Trajectory {
            states,
            u_perf,
            u,
            delta,
            h,
            n: N,
            inputs: M,
            obstacles: m,
        }
    }

    fn filter_effort(&self) -> f64 {
        let r = &self.rollout;
        let dt = self.plant.system.dt();
        dt * r
            .solutions()
            .iter()
            .zip(r.u_perf())
            .map(|(s, up)| {
                s.u()
                    .iter()
                    .zip(up)
                    .map(|(u, v)| (u - v) * (u - v))
                    .sum::<f64>()
            })
            .sum::<f64>()
    }

    fn final_state(&self) -> Vec<f64> {
        self.rollout
            .states()
            .last()
            .map_or_else(Vec::new, |x| x.to_vec())
    }
}

impl<Sys, Ctrl, const N: usize, const M: usize> Problem for Typed<Sys, Ctrl, N, M>
where
    Sys: System<N, M> + Clone + 'static,
    Ctrl: Controller<N, M> + Clone + 'static,
{
    fn config(&self) -> &Config {
        &self.cfg
    }

    fn rollout(&self) -> Result<Box<dyn DynRollout>> {
        Ok(Box::new(TypedRollout {
            plant: Arc::clone(&self.plant),
            rollout: Rollout::new(&self.plant)?,
        }))
    }

    fn eta0(&self, j: usize, env: &[f64], x0: &[f64]) -> Result<Vec<f64>> {
        let x0 = dynamics::check_state::<N>("x0", x0)?;
        Ok(self.plant.eta0(j, env, &x0)?.eta().to_vec())
    }

    fn h_and_margin(&self, j: usize, env: &[f64], x0: &[f64]) -> Result<(f64, f64)> {
        let x0 = dynamics::check_state::<N>("x0", x0)?;
        self.plant.h_and_margin(j, env, &x0)
    }

    fn batch_loss_grad(&self, net: &AlphaNet, episodes: &[Episode], kind: QpKind) -> Result<Batch> {
        let m = self.plant.shapes().len();
        let r = self.plant.order();
        let plant = &*self.plant;
        let mut tapes: Vec<(Vec<AlphaNetWorkspace>, Vec<f64>)> = episodes
            .iter()
            .map(|_| ((0..m).map(|_| net.workspace()).collect(), vec![0.0; m * r]))
            .collect();
        let per: Vec<Result<EpisodeSummary>> = episodes
            .par_iter()
            .zip(tapes.par_iter_mut())
            .map_init(
                || (Rollout::new(plant), vec![0.0; m * r], vec![0.0; N]),
                |(rollout, p, x0_bar), (ep, (ws, p_bar))| {
                    let rollout = rollout.as_mut().map_err(|e| Error::Shape(e.to_string()))?;
                    if ep.envs.len() != m {
                        return Err(Error::Shape(format!(
                            "batch of {m}-obstacle episodes holds one with {}",
                            ep.envs.len()
                        )));
                    }
                    net_poles(self, net, ep, ws, p)?;
                    let outcome = rollout.forward(plant, &ep.envs, &ep.x0, p, kind)?;
                    rollout.backward(plant, p_bar, x0_bar)?;
                    Ok(EpisodeSummary {
                        outcome,
                        p_min: p.iter().copied().fold(f64::INFINITY, f64::min),
                        p_max: p.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    })
                },
            )
            .collect();
        let mut grad = vec![0.0; net.num_params()];
        let mut summaries = Vec::with_capacity(episodes.len());
        let inv = 1.0 / episodes.len().max(1) as f64;
        for (item, (ws, p_bar)) in per.into_iter().zip(&mut tapes) {
            summaries.push(item?);
            p_bar.iter_mut().for_each(|g| *g *= inv);
            for (j, w) in ws.iter_mut().enumerate() {
                net.poles_backward(w, &p_bar[j * r..(j + 1) * r], &mut grad, None)?;
            }
        }
        Ok(Batch {
            episodes: summaries,
            grad,
        })
    }
}

/// The plant settings of `cfg` (goal, loss weights, steps, QP and row options, pole cap,
/// shapes, limits), as [`problem`] builds every plant; for driving a typed
/// [`crate::rollout::Rollout`] directly.
///
/// # Errors
/// [`Error::Shape`] unless `N` is the state dimension of `cfg`.
pub fn plant_settings<const N: usize>(cfg: &Config) -> Result<PlantSettings<N>> {
    if cfg.state_dim() != N {
        return Err(Error::Shape(format!(
            "plant settings of dimension {N} for a config with state dimension {}",
            cfg.state_dim()
        )));
    }
    let mut x_goal = [0.0; N];
    x_goal.copy_from_slice(&cfg.x_goal());
    let mut weights = [0.0; N];
    weights.copy_from_slice(cfg.loss_weights());
    Ok(PlantSettings {
        x_goal,
        weights,
        steps: cfg.steps(),
        state_weight: cfg.dt() / cfg.task().dt_ref,
        lambda_delta: cfg.ecbf().lambda_delta,
        zeta: cfg.ecbf().zeta,
        eps: cfg.ecbf().eps,
        r: cfg.order(),
        rows: RowOptions {
            margin: cfg.ecbf().h_margin,
            sampled_data: cfg.ecbf().sampled_data,
        },
        pole_cap: cfg.pole_cap(),
        shapes: cfg.shapes().to_vec(),
        limits: cfg.limits().map(|(lo, hi)| (lo.to_vec(), hi.to_vec())),
    })
}

fn typed<Sys, Ctrl, const N: usize, const M: usize>(
    cfg: &Config,
    system: Sys,
    controller: Ctrl,
) -> Result<Arc<dyn Problem>>
where
    Sys: System<N, M> + Clone + 'static,
    Ctrl: Controller<N, M> + Clone + 'static,
{
    Ok(Arc::new(Typed {
        cfg: cfg.clone(),
        plant: Arc::new(Plant::new(system, controller, plant_settings::<N>(cfg)?)),
    }))
}

fn lqr<Sys, const N: usize, const M: usize>(cfg: &Config, sys: Sys) -> Result<Arc<dyn Problem>>
where
    Sys: System<N, M> + Clone + 'static,
{
    let mut x_goal = [0.0; N];
    x_goal.copy_from_slice(&cfg.x_goal());
    let mut q = [0.0; N];
    q.copy_from_slice(cfg.q_lqr());
    let mut r = [0.0; M];
    r.copy_from_slice(cfg.r_lqr());
    let (k, design): (LinearFeedback<N, M>, _) = lqr_feedback(&sys, &x_goal, &[0.0; M], &q, &r)?;
    if sys.chain_order().is_some() {
        check_sampled_lqr(cfg, &sys, design.k_row_major())?;
    }
    typed(cfg, sys, k)
}

/// Largest growth (as a power of ten) of the nominal sampled loop over a horizon.
pub const MAX_LQR_GROWTH_LOG10: f64 = 50.0;

/// Refuses a continuous-time LQR gain `K` that is too fast for the control period: the
/// sampled nominal loop `x+ = Phi x - Gamma K x` (exact on a chain, whose `step` is the
/// zero-order hold) has spectral radius `rho`, and over the horizon's `T` steps it may
/// amplify the state by `rho^T`; beyond `10^MAX_LQR_GROWTH_LOG10` the rollout's squares and
/// products overflow. Without the check, weights such as `q_lqr = 1e9`, `r_lqr = 1e-9`
/// pass validation and the first rollout fails with an internal message. (A loop that
/// diverges more slowly, or over a short horizon, is computed as it is.)
fn check_sampled_lqr<Sys, const N: usize, const M: usize>(
    cfg: &Config,
    sys: &Sys,
    k: &[f64],
) -> Result<()>
where
    Sys: System<N, M>,
{
    // Column j of Phi - Gamma K is the step of e_j under u = -K e_j.
    let mut a = vec![0.0; N * N];
    for j in 0..N {
        let mut e = [0.0; N];
        e[j] = 1.0;
        let mut u = [0.0; M];
        for (i, u) in u.iter_mut().enumerate() {
            *u = -k[i * N + j];
        }
        for (i, v) in sys.step(&e, &u).iter().enumerate() {
            a[i * N + j] = *v;
        }
    }
    let rho = spectral_radius(N, a);
    let growth = cfg.steps() as f64 * rho.log10();
    if growth.is_nan() || growth > MAX_LQR_GROWTH_LOG10 {
        let k_max = k.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        return Err(Error::Config {
            field: "task.q_lqr".to_owned(),
            value: format!("{:?}", cfg.raw().task.q_lqr),
            reason: format!(
                "with task.r_lqr = {:?} the LQR gain (largest entry {k_max:.3e}) is too fast for task.dt = {}: the sampled closed loop Phi - Gamma K has spectral radius {rho:.6}, which amplifies the state by about 1e{growth:.0} over the {} steps (at most 1e{MAX_LQR_GROWTH_LOG10:.0}; lower q_lqr, raise r_lqr, or shorten dt)",
                cfg.raw().task.r_lqr,
                cfg.dt(),
                cfg.steps()
            ),
        });
    }
    Ok(())
}

/// The spectral radius of the `n x n` row-major matrix `a`, as `lim ||A^k||^(1/k)` over
/// `k = 2^40` by repeated squaring (normalised at every step, so nothing overflows): the
/// estimate is exact to a relative 1e-10 or so for any Jordan structure of size up to `n`.
fn spectral_radius(n: usize, mut a: Vec<f64>) -> f64 {
    let norm = |m: &[f64]| m.iter().fold(0.0_f64, |s, v| s.max(v.abs()));
    let mut log_scale = 0.0;
    let mut weight = 1.0;
    let mut next = vec![0.0; n * n];
    for _ in 0..40 {
        let s = norm(&a);
        if !(s > 0.0 && s.is_finite()) {
            return if s == 0.0 { 0.0 } else { f64::NAN };
        }
        a.iter_mut().for_each(|v| *v /= s);
        log_scale += weight * s.ln();
        weight *= 0.5;
        for i in 0..n {
            for j in 0..n {
                next[i * n + j] = (0..n).map(|l| a[i * n + l] * a[l * n + j]).sum();
            }
        }
        std::mem::swap(&mut a, &mut next);
    }
    let s = norm(&a);
    if s == 0.0 {
        return 0.0;
    }
    (log_scale + weight * s.ln()).exp()
}

macro_rules! chains {
    ($cfg:expr, $order:expr, $dim:expr; $(($r:literal, $d:literal, $n:literal)),* $(,)?) => {
        match ($order, $dim) {
            $(($r, $d) => lqr::<_, $n, $d>($cfg, IntegratorChain::<$n, $d>::new($cfg.dt())?),)*
            (r, d) => Err(Error::Config {
                field: "system.order".to_owned(),
                value: r.to_string(),
                reason: format!("no integrator chain of order {r} in {d} dimensions is built in"),
            }),
        }
    };
}

/// The problem of a validated configuration (solves the LQR design once).
///
/// # Errors
/// [`Error::Dynamics`] from the system constructors or the Riccati solve, [`Error::Config`]
/// for a system that is not built in.
///
/// # Example
/// ```
/// let cfg = trainer::Config::from_toml_str("[system]\norder = 2\n")?;
/// let problem = trainer::problem::problem(&cfg)?;
/// assert_eq!(problem.config().state_dim(), 4);
/// # Ok::<(), trainer::Error>(())
/// ```
pub fn problem(cfg: &Config) -> Result<Arc<dyn Problem>> {
    let substeps = cfg.raw().system.substeps;
    match (cfg.system(), cfg.controller()) {
        (SystemSpec::Integrator { order, dim }, _) => chains!(cfg, order, dim;
            (1, 2, 2), (2, 2, 4), (3, 2, 6), (4, 2, 8), (5, 2, 10), (6, 2, 12), (7, 2, 14), (8, 2, 16),
            (1, 3, 3), (2, 3, 6), (3, 3, 9), (4, 3, 12),
        ),
        (SystemSpec::Unicycle, _) => {
            let c = cfg.controller_config();
            let goal = [cfg.task().goal[0], cfg.task().goal[1]];
            let gains = UnicycleGains {
                k_v: c.k_v,
                k_a: c.k_a,
                k_omega: c.k_omega,
                v_max: c.v_max,
                rho: c.rho,
            };
            let ctrl = UnicycleGoal::new(goal, gains)?;
            debug_assert_eq!(cfg.controller(), ControllerKind::Unicycle);
            typed::<_, _, 4, 2>(cfg, Unicycle::new(cfg.dt(), substeps)?, ctrl)
        }
        (SystemSpec::Drag { dim }, _) => {
            let d = cfg.raw().system.drag;
            let drag = Drag {
                c_lin: d.c_lin,
                c_quad: d.c_quad,
                sigma: d.sigma,
            };
            match dim {
                2 => lqr::<_, 4, 2>(cfg, PointMassDrag::<4, 2>::new(drag, cfg.dt(), substeps)?),
                _ => lqr::<_, 6, 3>(cfg, PointMassDrag::<6, 3>::new(drag, cfg.dt(), substeps)?),
            }
        }
    }
}

/// Why `x0` cannot start an episode among the obstacles `envs`, if it cannot: the filter
/// and the validity bounds need `eta_0 = h - margin > 0` for every obstacle (the margin
/// of [`Problem::h_and_margin`]). The reason reads after the name of the state's field
/// (`--x0` on the command line): `starts inside obstacle #j (h = ... < 0)`, or, for a
/// start outside the obstacle but not above its margin, `starts within the margin of
/// obstacle #j (h = ... <= margin ...)`. Obstacles are numbered from 1.
///
/// # Errors
/// Those of [`Problem::eta0`] and [`Problem::h_and_margin`] (a bad obstacle or state).
pub fn start_refusal(
    problem: &dyn Problem,
    envs: &[Vec<f64>],
    x0: &[f64],
) -> Result<Option<String>> {
    for (j, e) in envs.iter().enumerate() {
        let eta0 = problem.eta0(j, e, x0)?;
        if eta0[0] <= 0.0 {
            let (h, margin) = problem.h_and_margin(j, e, x0)?;
            let h_margin = problem.config().ecbf().h_margin;
            return Ok(Some(if h < 0.0 {
                format!("starts inside obstacle #{} (h = {} < 0)", j + 1, h_text(h))
            } else {
                format!(
                    "starts within the margin of obstacle #{} (h = {} <= margin {})",
                    j + 1,
                    h_text(h),
                    margin_text(margin, h_margin)
                )
            }));
        }
    }
    Ok(None)
}

/// The margin `margin` of [`Problem::h_and_margin`] for a message: the number (in exponent form
/// below `1e-4`), and where the rounding floor raised it above the configured `h_margin`,
/// that too.
///
/// ```
/// assert_eq!(trainer::problem::margin_text(0.001, 0.001), "0.001");
/// assert_eq!(
///     trainer::problem::margin_text(2e-10, 0.0),
///     "2e-10 (ecbf.h_margin = 0, raised to the rounding floor of this obstacle)"
/// );
/// ```
#[must_use]
pub fn margin_text(margin: f64, h_margin: f64) -> String {
    let num = |v: f64| {
        if v != 0.0 && v.abs() < 1e-4 {
            format!("{v:e}")
        } else {
            format!("{v}")
        }
    };
    if margin > h_margin {
        format!(
            "{} (ecbf.h_margin = {}, raised to the rounding floor of this obstacle)",
            num(margin),
            num(h_margin)
        )
    } else {
        num(margin)
    }
}

/// `h` for a message: six decimals, or six significant digits in exponent form where
/// six decimals would show no digit (`0 < |h| < 1e-4`).
///
/// ```
/// assert_eq!(trainer::problem::h_text(-0.94), "-0.940000");
/// assert_eq!(trainer::problem::h_text(1.25e-11), "1.250000e-11");
/// ```
#[must_use]
pub fn h_text(h: f64) -> String {
    if h != 0.0 && h.abs() < 1e-4 {
        format!("{h:.6e}")
    } else {
        format!("{h:.6}")
    }
}

#[cfg(test)]
mod sampled_lqr_tests {
    use super::spectral_radius;

    #[test]
    fn spectral_radius_of_known_matrices() {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.max(1.0);
        // Diagonal: the largest modulus, whatever its sign.
        assert!(close(spectral_radius(2, vec![0.5, 0.0, 0.0, -0.9]), 0.9));
        // A rotation scaled by 0.7: a complex pair of modulus 0.7.
        let (c, s) = (0.7 * 0.3_f64.cos(), 0.7 * 0.3_f64.sin());
        assert!(close(spectral_radius(2, vec![c, -s, s, c]), 0.7));
        // A Jordan block at 1: ||J^k|| = k grows, the radius is still 1.
        let j = spectral_radius(2, vec![1.0, 1.0, 0.0, 1.0]);
        assert!((1.0..1.0 + 1e-9).contains(&j), "{j}");
        // Nilpotent, zero and slightly unstable.
        assert_eq!(spectral_radius(2, vec![0.0, 1.0, 0.0, 0.0]), 0.0);
        assert_eq!(spectral_radius(1, vec![0.0]), 0.0);
        assert!(close(spectral_radius(1, vec![-1.01]), 1.01));
        // A non-normal matrix whose norm is far above its radius.
        assert!(close(spectral_radius(2, vec![0.5, 1e6, 0.0, 0.25]), 0.5));
    }
}
