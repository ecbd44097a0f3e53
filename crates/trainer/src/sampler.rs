//! Seeded samplers for the environment distribution `P_e` and the start distribution `P_0`
//! (DESIGN 3), with rejection of draws where the start or the goal is too close to an
//! obstacle (`h < env.min_h_start_goal`).
//!
//! Every episode has its own generator, derived from `(seed, stream, index)` by a
//! SplitMix64 mix, so a sample never depends on how episodes are spread over threads.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

use crate::config::{Config, ObstacleConfig};
use crate::{Error, Result};

/// One episode's environment and start: `e_j = [cx, cy, l1, l2, theta]` per obstacle and
/// the initial state `x_0` (position from the start box, higher derivatives zero).
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Environment vectors, one per obstacle.
    pub envs: Vec<[f64; 5]>,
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

fn sample_obstacle(
    rng: &mut Xoshiro256PlusPlus,
    o: &ObstacleConfig,
    tries: usize,
    which: usize,
) -> Result<[f64; 5]> {
    let cx = normal(rng, o.center_mean[0], o.center_std);
    let cy = normal(rng, o.center_mean[1], o.center_std);
    let mut l = [0.0; 2];
    for li in &mut l {
        *li =
            truncated_normal(rng, o.l_mean, o.l_std, o.l_min, o.l_max, tries).ok_or_else(|| {
                Error::Config {
                    field: format!("env.obstacles[{which}].l_mean"),
                    value: o.l_mean.to_string(),
                    reason: format!(
                        "N({}, {}^2) truncated to [{}, {}] rejected {tries} draws in a row",
                        o.l_mean, o.l_std, o.l_min, o.l_max
                    ),
                }
            })?;
    }
    let theta = normal(rng, o.theta_mean, o.theta_std);
    Ok([cx, cy, l[0], l[1], theta])
}

/// `h(y) = (y - c)^T Q (y - c) - 1` of an environment vector (DESIGN 2.2); `-inf` for an
/// invalid one (non-positive or non-finite axes), so that it is always rejected.
pub fn h_at(e: &[f64; 5], y: [f64; 2]) -> f64 {
    ecbf::Ellipse::new(*e, 1).map_or(f64::NEG_INFINITY, |el| el.h_at(y))
}

/// Draws one episode from `P_e x P_0` with rejection.
pub fn sample_episode(cfg: &Config, rng: &mut Xoshiro256PlusPlus) -> Result<Episode> {
    let env = cfg.env();
    let task = cfg.task();
    let tries = env.max_rejections;
    for _ in 0..tries {
        let y0 = [
            rng.random_range(task.start_low[0]..=task.start_high[0]),
            rng.random_range(task.start_low[1]..=task.start_high[1]),
        ];
        let mut envs = Vec::with_capacity(env.obstacles.len());
        for (j, o) in env.obstacles.iter().enumerate() {
            envs.push(sample_obstacle(rng, o, tries, j)?);
        }
        let ok = envs.iter().all(|e| {
            h_at(e, y0) >= env.min_h_start_goal && h_at(e, task.goal) >= env.min_h_start_goal
        });
        if ok {
            let mut x0 = vec![0.0; cfg.state_dim()];
            x0[..2].copy_from_slice(&y0);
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
pub fn sample_episodes(
    cfg: &Config,
    seed: u64,
    stream: Stream,
    count: usize,
) -> Result<Vec<Episode>> {
    (0..count as u64)
        .map(|i| sample_episode(cfg, &mut episode_rng(seed, stream, i)))
        .collect()
}
