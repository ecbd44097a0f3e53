//! The gain choices compared in Table I, the benchmark and the ablations, and the
//! test-time evaluation of one episode with given poles.
//!
//! - Ours: `p = alpha_net(e, x_0)` per obstacle ([`trainer::problem::net_poles`]).
//! - Best constant: one vector `c in R^r` for every obstacle and episode, through the same
//!   head as the net, `p_i = max(c_i, b_i)` sequentially ([`constant_poles`]; `c` is trained
//!   in [`crate::constant`]).
//! - Random valid `K_alpha`: sequentially for `i = 1..r`, `b_i = b_i(x_0, p_1..p_{i-1})` and
//!   `p_i ~ U[b_i, b_i + width]`, so every draw is valid ([`random_poles`]).
//! - Scaled (ablation 2): `p_i = max(c p_i^ours, b_i)` sequentially ([`scaled_poles`]).
//! - The global per-environment optimum ([`crate::optimum`]).
//!
//! A test episode runs the hard ECBF-QP ([`QpKind::Hard`]): the loss is
//! `(dt / dt_ref) sum_t sum_i w_i (x_t,i - x_goal,i)^2 + lambda_delta sum |delta_t|^2` with
//! `delta = 0` unless a step's hard QP is infeasible and the slack fallback is used
//! (counted). Every evaluation is followed by the continuous-time safety audit
//! ([`trainer::rollout::Audit`]: the minimum of the true `h`, without the filter margin,
//! over every zero-order-hold step, exact on integrator chains).

use alphanet::{AlphaNet, AlphaNetWorkspace, HeadTape, head_forward};
use rand::RngExt;
use rand::rngs::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};
use trainer::problem::{DynRollout, Problem, net_poles};
use trainer::rollout::QpKind;
use trainer::sampler::Episode;

use crate::Result;

/// Final distance to the goal above which an episode counts as a deadlock.
pub const DEADLOCK_DISTANCE: f64 = 0.5;

/// One method's result on one test episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeEval {
    /// Test loss (hard QP).
    pub loss: f64,
    /// Its state term.
    pub state_cost: f64,
    /// Its slack term (non-zero only if the infeasibility fallback fired).
    pub slack_cost: f64,
    /// Steps whose hard QP was infeasible.
    pub infeasible_steps: usize,
    /// Continuous-time minimum of `h` over the episode and every obstacle.
    pub min_h: f64,
    /// The step of that minimum.
    pub min_h_step: usize,
    /// Its time since the episode start.
    pub min_h_time: f64,
    /// The obstacle, as an index from 0.
    pub min_h_obstacle: usize,
    /// How much the filter changed the performance input: `dt sum_t |u_t - u_perf,t|^2`.
    pub filter_effort: f64,
    /// Distance `|y_T - y_goal|` of the final position from the goal.
    pub final_distance: f64,
    /// The poles used, `m x r` (row `j` for obstacle `j`).
    pub p: Vec<f64>,
}

impl EpisodeEval {
    /// Whether the episode ends more than [`DEADLOCK_DISTANCE`] from the goal.
    pub fn deadlocked(&self) -> bool {
        self.final_distance > DEADLOCK_DISTANCE
    }
}

/// Runs one test episode with poles `p` (`m x r`) through `rollout` (hard QP) and audits it.
/// The rollout keeps the trajectory for figures.
///
/// # Errors
/// Those of the rollout and the audit.
pub fn run_episode(
    problem: &dyn Problem,
    rollout: &mut dyn DynRollout,
    episode: &Episode,
    p: &[f64],
) -> Result<EpisodeEval> {
    let out = rollout.forward(episode, p, QpKind::Hard)?;
    let audit = rollout.audit()?;
    let cfg = problem.config();
    let k = cfg.position_dim();
    let x_t = rollout.final_state();
    let goal = &cfg.task().goal;
    let final_distance = (0..k)
        .map(|i| (x_t[i] - goal[i]).powi(2))
        .sum::<f64>()
        .sqrt();
    Ok(EpisodeEval {
        loss: out.loss,
        state_cost: out.state_cost,
        slack_cost: out.slack_cost,
        infeasible_steps: out.infeasible_steps,
        min_h: audit.min_h,
        min_h_step: audit.step,
        min_h_time: audit.time,
        min_h_obstacle: audit.obstacle,
        filter_effort: rollout.filter_effort(),
        final_distance,
        p: p.to_vec(),
    })
}

/// The alpha-net's poles for every obstacle of `episode` (`m x r`).
///
/// # Errors
/// Those of [`net_poles`].
pub fn ours_poles(
    problem: &dyn Problem,
    net: &AlphaNet,
    episode: &Episode,
    ws: &mut [AlphaNetWorkspace],
) -> Result<Vec<f64>> {
    let mut p = vec![0.0; episode.envs.len() * problem.config().order()];
    net_poles(problem, net, episode, ws, &mut p)?;
    Ok(p)
}

/// Random valid poles (`m x r`): for every obstacle in turn and `i = 1..r`,
/// `p_i = min(b_i + width U, p_max)`, `U ~ U[0, 1)` from `rng`, with `b_i` the sequential
/// validity bound at `x_0` (margin `eps`, filter barrier `h - h_margin`) and `p_max` the
/// config's pole cap.
///
/// # Errors
/// Those of [`Problem::eta0`] and [`ecbf::sequential_poles`].
///
/// # Example
/// ```
/// use rand::SeedableRng;
/// let cfg = trainer::Config::from_toml_str("[system]\norder = 2\n")?;
/// let problem = trainer::problem::problem(&cfg)?;
/// let ep = trainer::sampler::sample_episodes(&cfg, 1, trainer::sampler::Stream::Test, 1)?;
/// let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(7);
/// let p = eval::methods::random_poles(&*problem, &ep[0], 5.0, &mut rng)?;
/// assert!(p.len() == 2 && p.iter().all(|&pi| pi >= 0.1));
/// # Ok::<(), eval::Error>(())
/// ```
pub fn random_poles(
    problem: &dyn Problem,
    episode: &Episode,
    width: f64,
    rng: &mut Xoshiro256PlusPlus,
) -> Result<Vec<f64>> {
    let cfg = problem.config();
    let r = cfg.order();
    let cap = cfg.pole_cap();
    let mut out = Vec::with_capacity(episode.envs.len() * r);
    for (j, e) in episode.envs.iter().enumerate() {
        let eta0 = problem.eta0(j, e, &episode.x0)?;
        let (p, b) = ecbf::sequential_poles(&eta0, cfg.ecbf().eps, |_, b| {
            (b + width * rng.random::<f64>()).min(cap)
        })?;
        if let Some(i) = (0..r).find(|&i| b[i] > cap) {
            return Err(crate::Error::Net(alphanet::AlphaNetError::BoundAboveCap {
                i: i + 1,
                bound: b[i],
                cap,
            }));
        }
        out.extend_from_slice(&p[..r]);
    }
    Ok(out)
}

/// Candidate poles `o` (`m x r`, one row per obstacle) clamped to the validity bounds
/// sequentially (`p_i = max(o_i, b_i)`, the alpha-net's head, and below the config's pole
/// cap), with the number of entries clamped to a bound.
///
/// # Errors
/// Those of [`Problem::eta0`] and the head.
pub fn clamp_to_bounds(
    problem: &dyn Problem,
    episode: &Episode,
    o: &[f64],
    tape: &mut HeadTape,
) -> Result<(Vec<f64>, usize)> {
    let cfg = problem.config();
    let r = cfg.order();
    tape.set_cap(cfg.pole_cap())?;
    let mut out = vec![0.0; o.len()];
    let mut clamped = 0;
    for (j, e) in episode.envs.iter().enumerate() {
        let eta0 = problem.eta0(j, e, &episode.x0)?;
        head_forward(
            &o[j * r..(j + 1) * r],
            &eta0,
            cfg.ecbf().eps,
            &mut out[j * r..(j + 1) * r],
            tape,
        )?;
        clamped += tape.bound_active().iter().filter(|&&b| b).count();
    }
    Ok((out, clamped))
}

/// Ours' poles scaled by `scale` and clamped to the validity bounds sequentially
/// (`p_i = max(scale p_i, b_i)`), with the number of clamped entries.
///
/// # Errors
/// Those of [`clamp_to_bounds`].
pub fn scaled_poles(
    problem: &dyn Problem,
    episode: &Episode,
    p_ours: &[f64],
    scale: f64,
    tape: &mut HeadTape,
) -> Result<(Vec<f64>, usize)> {
    let o: Vec<f64> = p_ours.iter().map(|p| scale * p).collect();
    clamp_to_bounds(problem, episode, &o, tape)
}

/// The constant poles `c` (length `r`) for every obstacle of `episode`, clamped to the
/// validity bounds (`m x r`).
///
/// # Errors
/// Those of [`clamp_to_bounds`].
pub fn constant_poles(
    problem: &dyn Problem,
    episode: &Episode,
    c: &[f64],
    tape: &mut HeadTape,
) -> Result<Vec<f64>> {
    let o = c.repeat(episode.envs.len());
    Ok(clamp_to_bounds(problem, episode, &o, tape)?.0)
}
