//! Training curves: the held-out loss of the alpha-net as Algorithm 1 runs, beside the
//! levels of the best constant poles and of the global per-environment optimum on the same
//! held-out episodes.
//!
//! The held-out set is drawn from its own stream ([`VALIDATION_STREAM`]), disjoint from the
//! training batches and from the test set, so tuning the training on it never touches the
//! test numbers. Every `every` iterations (and at 0 and the end) the net is evaluated with
//! the hard QP on every held-out episode; the curve records the mean loss.

use std::path::Path;

use alphanet::AlphaNet;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use trainer::problem::{Problem, problem};
use trainer::sampler::{Episode, Stream, sample_episodes};
use trainer::train::{TrainState, train_iteration};

use crate::methods::{constant_poles, ours_poles, run_episode};
use crate::optimum::{Incumbent, OptimumConfig, global_optimum};
use crate::progress::{Reporter, StageKind};
use crate::{Error, Result};

/// Stream key of the held-out episodes: `Stream::Other(VALIDATION_STREAM)`.
pub const VALIDATION_STREAM: u64 = 0x76_616c;

/// One point of a training curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Iterations done.
    pub iteration: usize,
    /// Mean held-out loss (hard QP).
    pub validation_loss: f64,
    /// Mean training loss of the last iteration (slack QP; `None` at iteration 0).
    pub train_loss: Option<f64>,
}

/// A training curve with its reference levels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainingCurve {
    /// The scenario.
    pub name: String,
    /// Held-out episodes.
    pub validation_episodes: usize,
    /// The curve.
    pub points: Vec<CurvePoint>,
    /// Mean held-out loss of the best constant poles.
    pub constant_level: f64,
    /// Mean held-out loss of the global per-environment optimum.
    pub optimum_level: f64,
}

impl TrainingCurve {
    /// The held-out loss at `iteration` (the point recorded there).
    pub fn at(&self, iteration: usize) -> Option<f64> {
        self.points
            .iter()
            .find(|p| p.iteration == iteration)
            .map(|p| p.validation_loss)
    }
}

/// The held-out episodes of `cfg`.
///
/// # Errors
/// Those of the sampler.
pub fn validation_set(cfg: &trainer::Config, count: usize) -> Result<Vec<Episode>> {
    Ok(sample_episodes(
        cfg,
        cfg.eval().seed,
        Stream::Other(VALIDATION_STREAM),
        count,
    )?)
}

fn mean_loss(problem: &dyn Problem, net: &AlphaNet, episodes: &[Episode]) -> Result<f64> {
    let m = episodes.first().map_or(1, |e| e.envs.len());
    let mut ws: Vec<_> = (0..m).map(|_| net.workspace()).collect();
    let mut rollout = problem.rollout()?;
    let mut sum = 0.0;
    for ep in episodes {
        let p = ours_poles(problem, net, ep, &mut ws)?;
        sum += run_episode(problem, &mut *rollout, ep, &p)?.loss;
    }
    Ok(sum / episodes.len().max(1) as f64)
}

/// Trains a fresh net on `cfg` for `iterations` (overriding `train.iterations`), recording
/// the held-out loss every `every` iterations, and the constant's and the optimum's levels
/// on the same held-out episodes. Returns the final net and the curve.
///
/// # Errors
/// Those of training, the rollouts and the search; [`Error::Config`] for `every = 0`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn training_curve(
    name: &str,
    cfg: &trainer::Config,
    iterations: usize,
    every: usize,
    validation: &[Episode],
    constant: &[f64],
    optimum: &OptimumConfig,
    reporter: &mut Reporter<'_>,
) -> Result<(AlphaNet, TrainingCurve)> {
    if every == 0 {
        return Err(Error::Config {
            field: "curve.every".to_owned(),
            value: "0".to_owned(),
            reason: "must be at least 1".to_owned(),
        });
    }
    let cfg = cfg.with(|r| r.train.iterations = iterations)?;
    let problem = problem(&cfg)?;
    let problem = &*problem;
    reporter.start(StageKind::Curve, format!("curve {name}"), iterations + 2);
    let mut state = TrainState::new(&cfg)?;
    let mut points = vec![CurvePoint {
        iteration: 0,
        validation_loss: mean_loss(problem, &state.net, validation)?,
        train_loss: None,
    }];
    while state.iteration < iterations {
        let rep = train_iteration(problem, &mut state)?;
        if state.iteration.is_multiple_of(every) || state.iteration == iterations {
            points.push(CurvePoint {
                iteration: state.iteration,
                validation_loss: mean_loss(problem, &state.net, validation)?,
                train_loss: Some(rep.loss),
            });
        }
        reporter.tick(1, Some(format!("loss {:.3}", rep.loss)));
    }
    let mut rollout = problem.rollout()?;
    let mut tape = alphanet::HeadTape::new(cfg.order())?;
    let m = validation.first().map_or(1, |e| e.envs.len());
    let mut ws: Vec<_> = (0..m).map(|_| state.net.workspace()).collect();
    let (mut c_sum, mut o_sum) = (0.0, 0.0);
    for ep in validation {
        let pc = constant_poles(problem, ep, constant, &mut tape)?;
        let c = run_episode(problem, &mut *rollout, ep, &pc)?;
        let po = ours_poles(problem, &state.net, ep, &mut ws)?;
        let o = run_episode(problem, &mut *rollout, ep, &po)?;
        c_sum += c.loss;
        let inc = [
            Incumbent {
                name: "ours",
                eval: &o,
            },
            Incumbent {
                name: "constant",
                eval: &c,
            },
        ];
        o_sum += global_optimum(problem, &mut *rollout, ep, &inc, optimum)?
            .eval
            .loss;
    }
    reporter.tick(2, None);
    reporter.finish();
    let n = validation.len().max(1) as f64;
    Ok((
        state.net,
        TrainingCurve {
            name: name.to_owned(),
            validation_episodes: validation.len(),
            points,
            constant_level: c_sum / n,
            optimum_level: o_sum / n,
        },
    ))
}

fn draw_err(e: impl std::fmt::Display) -> Error {
    Error::Plot(e.to_string())
}

/// The curve as an SVG: held-out loss against iterations, the constant's and the optimum's
/// levels as horizontal lines.
///
/// # Errors
/// [`Error::Io`], [`Error::Plot`].
pub fn curve_figure(path: &Path, title: &str, curve: &TrainingCurve) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| crate::io_err(dir, e))?;
    }
    let root = SVGBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let x_max = curve.points.last().map_or(1, |p| p.iteration).max(1) as f64;
    let ys: Vec<f64> = curve
        .points
        .iter()
        .map(|p| p.validation_loss)
        .chain([curve.constant_level, curve.optimum_level])
        .filter(|v| v.is_finite())
        .collect();
    let (lo, hi) = ys
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let pad = ((hi - lo) * 0.08).max(1e-3);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, (lo - pad)..(hi + pad))
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("training iteration")
        .y_desc(format!(
            "mean held-out loss ({} episodes, hard QP)",
            curve.validation_episodes
        ))
        .draw()
        .map_err(draw_err)?;
    let blue = RGBColor(31, 119, 180);
    chart
        .draw_series(LineSeries::new(
            curve
                .points
                .iter()
                .map(|p| (p.iteration as f64, p.validation_loss)),
            blue.stroke_width(2),
        ))
        .map_err(draw_err)?
        .label("Ours (alpha-net)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], blue.stroke_width(2)));
    for (level, label, color) in [
        (
            curve.constant_level,
            "best constant poles",
            RGBColor(255, 127, 14),
        ),
        (
            curve.optimum_level,
            "global per-environment optimum",
            RGBColor(44, 160, 44),
        ),
    ] {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, level), (x_max, level)],
                8,
                5,
                color.stroke_width(2),
            ))
            .map_err(draw_err)?
            .label(format!("{label} ({level:.3})"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(draw_err)?;
    root.present().map_err(draw_err)?;
    Ok(())
}
