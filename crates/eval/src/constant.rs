//! The best constant poles: one vector `c in R^r` for every obstacle of every episode,
//! through the same head as the alpha-net (`p_i = max(c_i, b_i)` sequentially, so the
//! poles stay valid where the bounds bind), optimised on the **training** distribution
//! with the net's budget.
//!
//! This is the strongest simple baseline for "gains chosen from the environment": if a
//! single tuned constant does as well as the net, the net has learned nothing that depends
//! on the environment. The search mirrors Algorithm 1:
//!
//! 1. a log-spaced grid of equal poles `c = (v, ..., v)` is evaluated on the first training
//!    batch (`train.envs` episodes of iteration 0, slack QP) and the best `v` kept (the
//!    loss is not convex in `c`: the grid avoids starting in a deadlock basin);
//! 2. `train.iterations` Adam steps on `w = ln c` (so `c > 0`), step `k` on the episodes of
//!    training iteration `k` (the same episodes the net sees), with the mean slack-QP loss
//!    and its gradient through the head (`dL/dc` from [`alphanet::head_backward`]).
//!
//! Budget: the same rollouts as the net's training plus `grid_points x train.envs` forward
//! passes. Deterministic: episodes in parallel, reduced in order.

use alphanet::{Adam, AdamConfig, HeadTape, head_backward, head_forward};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use trainer::problem::Problem;
use trainer::rollout::QpKind;
use trainer::sampler::Episode;
use trainer::train::iteration_episodes;

use crate::optimum::log_grid;
use crate::{Error, Result};

/// Settings of the constant baseline (`[constant]` of the protocol configs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConstantConfig {
    /// Smallest grid value.
    pub grid_min: f64,
    /// Largest grid value.
    pub grid_max: f64,
    /// Number of log-spaced grid values.
    pub grid_points: usize,
    /// Adam learning rate on `ln c`.
    pub learning_rate: f64,
}

impl Default for ConstantConfig {
    fn default() -> Self {
        Self {
            grid_min: 0.5,
            grid_max: 200.0,
            grid_points: 8,
            learning_rate: 0.05,
        }
    }
}

/// The trained constant and its training curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConstantOutcome {
    /// The constant `c` (length `r`).
    pub c: Vec<f64>,
    /// The grid value that started the Adam phase.
    pub grid_start: f64,
    /// Mean training loss of every Adam iteration (before its step).
    pub losses: Vec<f64>,
}

/// Mean loss and `dL/dc` of the constant `c` over `episodes` (slack QP), in parallel,
/// reduced in episode order.
fn batch(
    problem: &dyn Problem,
    episodes: &[Episode],
    c: &[f64],
    grad: bool,
) -> Result<(f64, Vec<f64>)> {
    let cfg = problem.config();
    let r = cfg.order();
    let eps = cfg.ecbf().eps;
    let per: Vec<Result<(f64, Vec<f64>)>> = episodes
        .par_iter()
        .map_init(
            || problem.rollout(),
            |rollout, ep| {
                let rollout = rollout
                    .as_mut()
                    .map_err(|e| Error::Trainer(trainer::Error::Shape(e.to_string())))?;
                let tape = &mut HeadTape::new(r)?;
                tape.set_cap(cfg.pole_cap())?;
                let m = ep.envs.len();
                let mut p = vec![0.0; m * r];
                let mut eta0s = Vec::with_capacity(m);
                for (j, e) in ep.envs.iter().enumerate() {
                    let eta0 = problem.eta0(j, e, &ep.x0)?;
                    head_forward(c, &eta0, eps, &mut p[j * r..(j + 1) * r], tape)?;
                    eta0s.push(eta0);
                }
                let out = rollout.forward(ep, &p, QpKind::Slack)?;
                let mut c_bar = vec![0.0; r];
                if grad {
                    let mut p_bar = vec![0.0; m * r];
                    let mut x0_bar = vec![0.0; ep.x0.len()];
                    rollout.backward(&mut p_bar, &mut x0_bar)?;
                    for (j, eta0) in eta0s.iter().enumerate() {
                        // Re-run the head of obstacle j so its tape matches, then pull back.
                        let mut pj = vec![0.0; r];
                        head_forward(c, eta0, eps, &mut pj, tape)?;
                        head_backward(tape, &p_bar[j * r..(j + 1) * r], &mut c_bar, None)?;
                    }
                }
                Ok((out.loss, c_bar))
            },
        )
        .collect();
    let n = episodes.len().max(1) as f64;
    let mut loss = 0.0;
    let mut g = vec![0.0; r];
    for item in per {
        let (l, cb) = item?;
        loss += l;
        for (a, b) in g.iter_mut().zip(cb) {
            *a += b;
        }
    }
    Ok((loss / n, g.into_iter().map(|v| v / n).collect()))
}

/// Trains the constant baseline on `problem`'s training distribution (module docs).
///
/// # Errors
/// Those of the sampler, the rollouts, the head and the optimiser.
pub fn train_constant(problem: &dyn Problem, settings: &ConstantConfig) -> Result<ConstantOutcome> {
    let cfg = problem.config();
    let r = cfg.order();
    let first = iteration_episodes(cfg, 0)?;
    let mut best = (f64::INFINITY, settings.grid_min);
    for v in log_grid(settings.grid_min, settings.grid_max, settings.grid_points) {
        let (loss, _) = batch(problem, &first, &vec![v; r], false)?;
        if loss < best.0 {
            best = (loss, v);
        }
    }
    let mut w = vec![best.1.ln(); r];
    let mut adam = Adam::new(
        r,
        AdamConfig {
            lr: settings.learning_rate,
            ..AdamConfig::default()
        },
    )?;
    let mut losses = Vec::with_capacity(cfg.train().iterations);
    for k in 0..cfg.train().iterations {
        let c: Vec<f64> = w.iter().map(|v| v.exp()).collect();
        let episodes = if k == 0 {
            first.clone()
        } else {
            iteration_episodes(cfg, k)?
        };
        let (loss, c_bar) = batch(problem, &episodes, &c, true)?;
        losses.push(loss);
        let w_bar: Vec<f64> = c_bar.iter().zip(&c).map(|(g, c)| g * c).collect();
        adam.step(&mut w, &w_bar)?;
    }
    let c = if cfg.train().iterations == 0 {
        vec![best.1; r]
    } else {
        w.iter().map(|v| v.exp()).collect()
    };
    Ok(ConstantOutcome {
        c,
        grid_start: best.1,
        losses,
    })
}
