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
//!    and its gradient through the head (`dL/dc` from [`alphanet::head_backward`]);
//! 3. a selection on the first `selection_batches` training batches (the episodes of
//!    iterations `0..selection_batches`, all at once): Adam's end point against every
//!    equal-pole vector of a log-spaced grid of `selection_points` values in
//!    `[grid_min, grid_max]`. The best grid value replaces Adam's end point if its mean
//!    slack-QP loss is more than `selection_margin` (relative) below Adam's, so that the
//!    selection catches a bad basin without trading Adam's result for sampling noise.
//!
//! The selection is there because gradient steps alone do not find the best constant when
//! the loss has a cliff: with actuator limits the mean loss falls with `c` up to the poles
//! at which some starts ask for more braking than the box allows, and then jumps by orders
//! of magnitude (the infeasibility fallback's slack cost). Batches that straddle the cliff
//! have huge gradients, and Adam settles well below it; a grid value just below the cliff
//! is better on training and test episodes alike (measured: limits at `c = (3.5, 4.6)`
//! after Adam against `(8.8, 8.8)` from the grid, 4 % apart on the test set).
//! `selection_batches = 0` or `selection_points = 0` turns the selection off. The Adam
//! phase ignores `train.clip_norm` (a norm of `dL/d ln c` is not comparable with one of
//! the net's parameter gradient); the selection is the constant's remedy for the cliff.
//!
//! Budget: the same rollouts as the net's training plus `grid_points x train.envs` forward
//! passes, plus `(selection_points + 1) x selection_batches x train.envs` for the selection.
//! Deterministic: episodes in parallel, reduced in order.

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
    /// Training batches (of `train.envs` episodes, iterations `0..selection_batches`) the
    /// final selection is scored on; 0 turns it off. At most 1000.
    pub selection_batches: usize,
    /// Log-spaced equal-pole values in `[grid_min, grid_max]` the selection compares with
    /// Adam's end point (1: `grid_min` alone); 0 turns it off. At most 1000.
    pub selection_points: usize,
    /// Relative margin by which the best grid value must beat Adam's end point to replace
    /// it (in `[0, 1)`).
    pub selection_margin: f64,
}

impl Default for ConstantConfig {
    fn default() -> Self {
        Self {
            grid_min: 0.5,
            grid_max: 200.0,
            grid_points: 8,
            learning_rate: 0.05,
            selection_batches: 10,
            selection_points: 24,
            selection_margin: 0.01,
        }
    }
}

/// The final selection of [`train_constant`] (module docs, step 3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Selection {
    /// Episodes it was scored on.
    pub episodes: usize,
    /// Their mean slack-QP loss at Adam's end point.
    pub adam_loss: f64,
    /// The best grid value `v` (poles `(v, ..., v)`).
    pub grid_value: f64,
    /// Its mean loss on the same episodes.
    pub grid_loss: f64,
    /// Whether the grid value replaced Adam's end point (its loss below
    /// `(1 - selection_margin)` times Adam's).
    pub chose_grid: bool,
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
    /// The final selection (`None` when turned off).
    #[serde(default)]
    pub selection: Option<Selection>,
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
    let mut c = if cfg.train().iterations == 0 {
        vec![best.1; r]
    } else {
        w.iter().map(|v| v.exp()).collect()
    };
    let mut selection = None;
    if settings.selection_batches > 0 && settings.selection_points > 0 {
        let mut pool = Vec::new();
        for k in 0..settings.selection_batches {
            pool.extend(iteration_episodes(cfg, k)?);
        }
        let (adam_loss, _) = batch(problem, &pool, &c, false)?;
        let mut grid = (f64::INFINITY, settings.grid_min);
        for v in log_grid(
            settings.grid_min,
            settings.grid_max,
            settings.selection_points,
        ) {
            let (loss, _) = batch(problem, &pool, &vec![v; r], false)?;
            if loss < grid.0 {
                grid = (loss, v);
            }
        }
        let chose_grid = grid.0 < adam_loss * (1.0 - settings.selection_margin);
        if chose_grid {
            c = vec![grid.1; r];
        }
        selection = Some(Selection {
            episodes: pool.len(),
            adam_loss,
            grid_value: grid.1,
            grid_loss: grid.0,
            chose_grid,
        });
    }
    Ok(ConstantOutcome {
        c,
        grid_start: best.1,
        losses,
        selection,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small double-integrator problem: 2 s episodes, 3 training iterations of 4 episodes.
    fn small() -> std::sync::Arc<dyn Problem> {
        let cfg = trainer::Config::from_toml_str(
            "[system]\norder = 2\n[task]\nhorizon = 2.0\n[train]\niterations = 3\nenvs = 4\n",
        )
        .unwrap();
        trainer::problem::problem(&cfg).unwrap()
    }

    /// Adam pinned to the grid start `0.5` (one grid point, a negligible learning rate),
    /// far below the good poles, so that the selection has something to find.
    fn pinned(margin: f64) -> ConstantConfig {
        ConstantConfig {
            grid_min: 0.5,
            grid_max: 0.5,
            grid_points: 1,
            learning_rate: 1e-12,
            selection_batches: 2,
            selection_points: 5,
            selection_margin: margin,
        }
    }

    #[test]
    fn the_selection_replaces_a_bad_end_point_by_the_best_grid_value() {
        let problem = small();
        let mut settings = pinned(0.01);
        // The selection's grid spans [grid_min, grid_max]: widen it, the Adam phase stays
        // pinned (its grid has one point, the smallest).
        settings.grid_max = 40.0;
        settings.grid_points = 1;
        let out = train_constant(&*problem, &settings).unwrap();
        let sel = out.selection.clone().unwrap();
        assert_eq!(sel.episodes, 8);
        assert_eq!(out.grid_start, 0.5);
        let pool: Vec<Episode> = (0..2)
            .flat_map(|k| iteration_episodes(problem.config(), k).unwrap())
            .collect();
        let adam_end: Vec<f64> = vec![0.5; 2];
        let (adam_loss, _) = batch(&*problem, &pool, &adam_end, false).unwrap();
        assert!(
            (sel.adam_loss - adam_loss).abs() <= 1e-9 * adam_loss,
            "{sel:?}"
        );
        // The grid value is the argmin of the five values, and its loss is theirs.
        let losses: Vec<(f64, f64)> = log_grid(0.5, 40.0, 5)
            .into_iter()
            .map(|v| (batch(&*problem, &pool, &[v, v], false).unwrap().0, v))
            .collect();
        let best = losses
            .iter()
            .copied()
            .fold((f64::INFINITY, 0.0), |a, b| if b.0 < a.0 { b } else { a });
        assert_eq!((sel.grid_loss, sel.grid_value), best);
        assert!(sel.grid_value > 0.5, "{losses:?}");
        assert!(sel.grid_loss < 0.99 * sel.adam_loss, "{sel:?}");
        assert!(sel.chose_grid);
        assert_eq!(out.c, vec![sel.grid_value; 2]);
    }

    #[test]
    fn the_margin_keeps_the_end_point_unless_the_grid_is_clearly_better() {
        let problem = small();
        let mut wide = pinned(0.0);
        wide.grid_max = 40.0;
        let free = train_constant(&*problem, &wide).unwrap();
        let sel = free.selection.clone().unwrap();
        let gain = 1.0 - sel.grid_loss / sel.adam_loss;
        assert!(gain > 0.0 && sel.chose_grid, "{sel:?}");
        // A margin just above the gain keeps Adam's end point, just below replaces it.
        for (margin, chosen) in [(gain * 1.01, false), (gain * 0.99, true)] {
            let mut s = wide;
            s.selection_margin = margin;
            let out = train_constant(&*problem, &s).unwrap();
            let sel = out.selection.unwrap();
            assert_eq!(sel.chose_grid, chosen, "margin {margin}");
            if chosen {
                assert_eq!(out.c, vec![sel.grid_value; 2]);
            } else {
                assert!(out.c.iter().all(|&c| (c - 0.5).abs() < 1e-9), "{:?}", out.c);
            }
        }
    }

    #[test]
    fn no_selection_when_turned_off() {
        let problem = small();
        for (batches, points) in [(0, 5), (2, 0)] {
            let mut s = pinned(0.01);
            s.grid_max = 40.0;
            s.selection_batches = batches;
            s.selection_points = points;
            let out = train_constant(&*problem, &s).unwrap();
            assert_eq!(out.selection, None);
            assert!(out.c.iter().all(|&c| (c - 0.5).abs() < 1e-9), "{:?}", out.c);
        }
    }
}
