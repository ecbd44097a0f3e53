//! The gain choices compared in Table I and the ablations, and the test-time evaluation of
//! one episode with given poles.
//!
//! - Ours: `p = alpha_net(e, x_0)` per obstacle ([`trainer::train::net_poles`]).
//! - Random valid `K_alpha` (DESIGN 2.8): sequentially for `i = 1..r`,
//!   `b_i = b_i(x_0, p_1..p_{i-1})` and `p_i ~ U[b_i, b_i + width]`, so every draw is valid.
//! - Scaled (ablation 2): `p_i = max(c p_i^ours, b_i)` sequentially, i.e. the alpha-net head
//!   ([`alphanet::head_forward`]) applied to `o = c p^ours`; entries where the bound branch
//!   was taken are counted as clamped.
//!
//! A test episode runs the hard ECBF-QP ([`QpKind::Hard`]): the loss is
//! `(dt / dt_ref) sum |x_t - x_goal|^2 + lambda_delta sum |delta_t|^2` with `delta = 0`
//! unless a step's hard QP is infeasible and the slack fallback is used (counted). Every
//! evaluation is followed by the continuous-time safety audit
//! ([`Rollout::min_h_continuous`]: the exact minimum of the true `h`, without the filter
//! margin, over every zero-order-hold step).

use alphanet::{AlphaNet, HeadTape, head_forward};
use rand::RngExt;
use rand::rngs::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};
use trainer::rollout::{Plant, QpKind, Rollout};
use trainer::sampler::Episode;
use trainer::train::{Scratch, net_poles};

use crate::Result;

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
    /// How much the filter changed the performance input: `dt sum_t |u_t - u_perf,t|^2`.
    pub filter_effort: f64,
    /// Distance `|y_T - y_goal|` of the final position from the goal.
    pub final_distance: f64,
    /// The poles used, `m x r` (row `j` for obstacle `j`).
    pub p: Vec<f64>,
}

/// Runs one test episode with poles `p` (`m x r`) through `rollout` (hard QP) and audits it.
/// The rollout keeps the trajectory for figures.
pub fn run_episode(
    plant: &Plant,
    rollout: &mut Rollout,
    episode: &Episode,
    p: &[f64],
) -> Result<EpisodeEval> {
    let out = rollout.forward(plant, &episode.envs, &episode.x0, p, QpKind::Hard)?;
    let min_h = rollout.min_h_continuous(plant)?;
    let dt = plant.chain().dt();
    let filter_effort = dt
        * rollout
            .solutions()
            .iter()
            .zip(rollout.u_perf().chunks_exact(2))
            .map(|(s, up)| {
                s.u()
                    .iter()
                    .zip(up)
                    .map(|(u, v)| (u - v) * (u - v))
                    .sum::<f64>()
            })
            .sum::<f64>();
    let n = plant.state_dim();
    let y_t = &rollout.states()[plant.steps() * n..plant.steps() * n + 2];
    let goal = plant.x_goal();
    let final_distance = ((y_t[0] - goal[0]).powi(2) + (y_t[1] - goal[1]).powi(2)).sqrt();
    Ok(EpisodeEval {
        loss: out.loss,
        state_cost: out.state_cost,
        slack_cost: out.slack_cost,
        infeasible_steps: out.infeasible_steps,
        min_h,
        filter_effort,
        final_distance,
        p: p.to_vec(),
    })
}

/// The alpha-net's poles for every obstacle of `episode` (`m x r`).
pub fn ours_poles(
    plant: &Plant,
    net: &AlphaNet,
    episode: &Episode,
    scratch: &mut Scratch,
) -> Result<Vec<f64>> {
    net_poles(plant, net, episode, scratch)?;
    Ok(scratch.poles().to_vec())
}

/// Random valid poles (`m x r`): for every obstacle in turn and `i = 1..r`,
/// `p_i = b_i + width U`, `U ~ U[0, 1)` from `rng`, with `b_i` the sequential validity
/// bound at `x_0` (margin `eps`, filter barrier `h - h_margin`).
///
/// # Example
/// ```
/// use rand::SeedableRng;
/// let cfg = trainer::Config::from_toml_str("[system]\norder = 2\n")?;
/// let plant = trainer::rollout::Plant::new(&cfg)?;
/// let ep = trainer::sampler::sample_episodes(&cfg, 1, trainer::sampler::Stream::Test, 1)?;
/// let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(7);
/// let p = eval::methods::random_poles(&plant, &ep[0], 5.0, &mut rng)?;
/// assert!(p.len() == 2 && p.iter().all(|&pi| pi >= 0.1));
/// # Ok::<(), eval::Error>(())
/// ```
pub fn random_poles(
    plant: &Plant,
    episode: &Episode,
    width: f64,
    rng: &mut Xoshiro256PlusPlus,
) -> Result<Vec<f64>> {
    let r = plant.order();
    let mut out = Vec::with_capacity(episode.envs.len() * r);
    for e in &episode.envs {
        let eta0 = plant.eta0(e, &episode.x0)?;
        let (p, _) = ecbf::sequential_poles(&eta0[..r], plant.eps(), |_, b| {
            b + width * rng.random::<f64>()
        })?;
        out.extend_from_slice(&p[..r]);
    }
    Ok(out)
}

/// Ours' poles scaled by `scale` and clamped to the validity bounds sequentially
/// (`p_i = max(scale p_i, b_i)`), with the number of clamped entries.
pub fn scaled_poles(
    plant: &Plant,
    episode: &Episode,
    p_ours: &[f64],
    scale: f64,
    tape: &mut HeadTape,
) -> Result<(Vec<f64>, usize)> {
    let r = plant.order();
    let mut out = vec![0.0; p_ours.len()];
    let mut o = vec![0.0; r];
    let mut clamped = 0;
    for (j, e) in episode.envs.iter().enumerate() {
        let eta0 = plant.eta0(e, &episode.x0)?;
        for (oi, pi) in o.iter_mut().zip(&p_ours[j * r..(j + 1) * r]) {
            *oi = scale * pi;
        }
        head_forward(
            &o,
            &eta0[..r],
            plant.eps(),
            &mut out[j * r..(j + 1) * r],
            tape,
        )?;
        clamped += tape.bound_active().iter().filter(|&&b| b).count();
    }
    Ok((out, clamped))
}
