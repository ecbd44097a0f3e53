//! Seeded samplers for the environment distribution `P_e` and the start distribution `P_0`,
//! with rejection of draws where the start or the goal is too close to an obstacle
//! (`h < env.min_h_start_goal`). For systems whose poles are capped at `pole_cap_dt / dt`
//! (those without the sampled-data row), a start is also rejected when a validity bound
//! `b_i` (every pole at its bound) exceeds the cap: no pole vector would be valid there.
//!
//! Every episode has its own generator, derived from `(seed, stream, index)` by a
//! SplitMix64 mix, so a sample never depends on how episodes are spread over threads.
//! Rejection gives up with an error after `env.max_rejections` draws in a row (bounded by
//! the config validation), so an unsatisfiable distribution cannot hang.

use ecbf::{Shape, ShapeKind};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

use std::sync::Arc;

use crate::config::{Config, ObstacleConfig};
use crate::problem::Problem;
use crate::{Error, Result};

/// One episode's environment and start: the parameter vector of every obstacle (its
/// barrier's `theta`, e.g. `[cx, cy, l1, l2, theta]` for an ellipse) and the initial
/// state `x_0`.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Obstacle parameters, one vector per obstacle.
    pub envs: Vec<Vec<f64>>,
    /// Initial state, length `n`.
    pub x0: Vec<f64>,
}

/// Which independent family of samples a draw belongs to (training iterations, test
/// experiments, ...). Distinct streams never share a generator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// Training: iteration `k` uses `Train(k)`.
    Train(u64),
    /// Test experiments.
    Test,
    /// Anything else keyed by a number (random baselines, restarts, ...).
    Other(u64),
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator of draw `index` of `stream` under `seed`.
pub fn episode_rng(seed: u64, stream: Stream, index: u64) -> Xoshiro256PlusPlus {
    let s = match stream {
        Stream::Train(k) => splitmix64(1 ^ splitmix64(k)),
        Stream::Test => splitmix64(2),
        Stream::Other(k) => splitmix64(3 ^ splitmix64(k)),
    };
    let mixed = splitmix64(splitmix64(seed) ^ s ^ splitmix64(index.wrapping_add(s)));
    Xoshiro256PlusPlus::seed_from_u64(mixed)
}

fn normal(rng: &mut Xoshiro256PlusPlus, mean: f64, std: f64) -> f64 {
    let z: f64 = StandardNormal.sample(rng);
    mean + std * z
}

/// A normal draw truncated to `[lo, hi]` by rejection; `None` after `tries` misses.
fn truncated_normal(
    rng: &mut Xoshiro256PlusPlus,
    mean: f64,
    std: f64,
    lo: f64,
    hi: f64,
    tries: usize,
) -> Option<f64> {
    (0..tries)
        .map(|_| normal(rng, mean, std))
        .find(|v| (lo..=hi).contains(v))
}

fn truncation_error(
    which: usize,
    field: &str,
    mean: f64,
    std: f64,
    lo: f64,
    hi: f64,
    tries: usize,
) -> Error {
    Error::Config {
        field: format!("env.obstacles[{which}].{field}"),
        value: mean.to_string(),
        reason: format!(
            "N({mean}, {std}^2) truncated to [{lo}, {hi}] rejected {tries} draws in a row"
        ),
    }
}

fn sample_obstacle(
    rng: &mut Xoshiro256PlusPlus,
    kind: ShapeKind,
    o: &ObstacleConfig,
    tries: usize,
    which: usize,
) -> Result<Vec<f64>> {
    let center: Vec<f64> = o
        .center_mean
        .iter()
        .map(|&m| normal(rng, m, o.center_std))
        .collect();
    let weight = |rng: &mut Xoshiro256PlusPlus| {
        truncated_normal(rng, o.l_mean, o.l_std, o.l_min, o.l_max, tries).ok_or_else(|| {
            truncation_error(which, "l_mean", o.l_mean, o.l_std, o.l_min, o.l_max, tries)
        })
    };
    Ok(match kind {
        ShapeKind::Ellipse => {
            let l1 = weight(rng)?;
            let l2 = weight(rng)?;
            let theta = normal(rng, o.theta_mean, o.theta_std);
            vec![center[0], center[1], l1, l2, theta]
        }
        ShapeKind::Ellipsoid => {
            let mut e = center;
            for _ in 0..3 {
                e.push(weight(rng)?);
            }
            e
        }
        ShapeKind::Circle | ShapeKind::Sphere => {
            let r = truncated_normal(
                rng,
                o.radius_mean,
                o.radius_std,
                o.radius_min,
                o.radius_max,
                tries,
            )
            .ok_or_else(|| {
                truncation_error(
                    which,
                    "radius_mean",
                    o.radius_mean,
                    o.radius_std,
                    o.radius_min,
                    o.radius_max,
                    tries,
                )
            })?;
            let mut e = center;
            e.push(r);
            e
        }
        ShapeKind::HalfPlane | ShapeKind::HalfSpace => {
            let mut e = o.normal.clone();
            e.push(normal(rng, o.offset_mean, o.offset_std));
            e
        }
        _ => o
            .vertices
            .iter()
            .enumerate()
            .map(|(i, v)| v + center[i % 2])
            .collect(),
    })
}

/// The barrier of obstacle `j` of `cfg` with parameters `env`.
///
/// # Errors
/// The shape's validation error (for example a non-positive axis).
pub fn barrier(cfg: &Config, j: usize, env: &[f64]) -> Result<Shape> {
    let kind = *cfg.shapes().get(j).ok_or_else(|| {
        Error::Shape(format!(
            "obstacle {j} of a config with {} obstacles",
            cfg.shapes().len()
        ))
    })?;
    Ok(Shape::new(kind, env)?)
}

/// `h` (no margin) of obstacle `j` with parameters `env` at the position `y` (the leading
/// entries of a state); `-inf` for invalid parameters, so that such a draw is rejected.
pub fn h_at(cfg: &Config, j: usize, env: &[f64], y: &[f64]) -> f64 {
    let Ok(b) = barrier(cfg, j, env) else {
        return f64::NEG_INFINITY;
    };
    let mut x = [0.0; ecbf::MAX_POS_DIM];
    let k = y.len().min(ecbf::MAX_POS_DIM);
    x[..k].copy_from_slice(&y[..k]);
    ecbf::Barrier::<{ ecbf::MAX_POS_DIM }>::h(&b, &x)
}

/// Draws one episode from `P_e x P_0` with rejection.
///
/// # Errors
/// [`Error::Config`] when `env.max_rejections` draws in a row are rejected.
pub fn sample_episode(cfg: &Config, rng: &mut Xoshiro256PlusPlus) -> Result<Episode> {
    let gate = pole_gate(cfg)?;
    sample_gated(cfg, rng, gate.as_deref())
}

/// For systems whose poles are capped (no sampled-data row), the problem whose `eta0`
/// decides if a start admits poles under the cap.
fn pole_gate(cfg: &Config) -> Result<Option<Arc<dyn Problem>>> {
    Ok(if cfg.pole_cap().is_finite() {
        Some(crate::problem::problem(cfg)?)
    } else {
        None
    })
}

/// Whether every obstacle's validity bounds (with every pole at its bound) stay under the
/// pole cap at the start `x0`: otherwise no pole vector the head may emit is valid there.
fn admits_capped_poles(problem: &dyn Problem, envs: &[Vec<f64>], x0: &[f64]) -> bool {
    let cfg = problem.config();
    let cap = cfg.pole_cap();
    envs.iter().enumerate().all(|(j, e)| {
        let Ok(eta0) = problem.eta0(j, e, x0) else {
            return false;
        };
        match ecbf::sequential_poles(&eta0, cfg.ecbf().eps, |_, b| b) {
            Ok((_, b)) => b.iter().all(|&b| b <= cap),
            Err(_) => false,
        }
    })
}

fn sample_gated(
    cfg: &Config,
    rng: &mut Xoshiro256PlusPlus,
    gate: Option<&dyn Problem>,
) -> Result<Episode> {
    let env = cfg.env();
    let goal = &cfg.task().goal;
    let (lo, hi) = (cfg.start_low(), cfg.start_high());
    let k = cfg.position_dim();
    let tries = env.max_rejections;
    for _ in 0..tries {
        let x0: Vec<f64> = lo
            .iter()
            .zip(hi)
            .map(|(&a, &b)| if a == b { a } else { rng.random_range(a..=b) })
            .collect();
        let mut envs = Vec::with_capacity(env.obstacles.len());
        for (j, (o, &kind)) in env.obstacles.iter().zip(cfg.shapes()).enumerate() {
            envs.push(sample_obstacle(rng, kind, o, tries, j)?);
        }
        let ok = envs.iter().enumerate().all(|(j, e)| {
            h_at(cfg, j, e, &x0[..k]) >= env.min_h_start_goal
                && h_at(cfg, j, e, goal) >= env.min_h_start_goal
        }) && gate.is_none_or(|p| admits_capped_poles(p, &envs, &x0));
        if ok {
            return Ok(Episode { envs, x0 });
        }
    }
    Err(Error::Config {
        field: "env.min_h_start_goal".to_owned(),
        value: env.min_h_start_goal.to_string(),
        reason: format!(
            "{tries} environment draws in a row put the start or the goal within it of an obstacle"
        ),
    })
}

/// Draws episodes `0..count` of `stream`, each from its own generator.
///
/// # Errors
/// Those of [`sample_episode`].
pub fn sample_episodes(
    cfg: &Config,
    seed: u64,
    stream: Stream,
    count: usize,
) -> Result<Vec<Episode>> {
    let gate = pole_gate(cfg)?;
    (0..count as u64)
        .map(|i| sample_gated(cfg, &mut episode_rng(seed, stream, i), gate.as_deref()))
        .collect()
}
