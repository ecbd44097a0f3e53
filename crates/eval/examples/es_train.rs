//! Does the alpha-net learn more when it is trained without gradients through the rollout?
//! An experiment: the net of a scenario config trained by evolution strategies instead of
//! back-propagation, on the same training episodes, and scored on the test set.
//!
//! Back-propagation through the rollout sees the loss only locally: where the choice of
//! poles decides between passing an obstacle and stalling in front of it (two obstacles),
//! the loss jumps between basins and its gradient does not point across the jump.
//! Evolution strategies follow the gradient of the loss **smoothed** over a Gaussian
//! perturbation of the net's parameters, `E[L(theta + sigma eps)]`, which does see such jumps
//! within `sigma`.
//!
//! * Iteration `k` uses the training episodes of iteration `k` of Algorithm 1
//!   (`train.envs` of them, the same episodes the gradient-trained net sees), the slack QP
//!   (the training loss), and `PAIRS` antithetic pairs `theta +- sigma eps_i`,
//!   `eps_i ~ N(0, I)` drawn from a generator seeded by `(train.seed, k, i)`.
//! * The search direction is `sum_i (u(L_i^+) - u(L_i^-)) eps_i / (2 PAIRS sigma)` with `u` the
//!   centred rank of a loss among the `2 PAIRS` losses (in `[-0.5, 0.5]`: robust to the
//!   heavy tail of the losses), and Adam (learning rate `LR`) steps along it.
//! * The net starts where the gradient-trained one does (`train.seed`, the config's init
//!   and input normalisation).
//! * Scored on the config's test set (`eval.experiments` episodes of its evaluation seed,
//!   hard QP) before training, every `max(1, ITERATIONS / 8)` iterations and after the
//!   last, against the best equal constant of a
//!   10-value log grid in `[0.5, 200]` chosen on 600 training episodes (paired: mean +-
//!   standard error, lower and higher). The test set only scores; nothing is selected on
//!   it. Deadlocks (final distance to the goal above 0.5) are counted, and the constant's
//!   continuous-time violations (`h < 0`). A test episode of the net that goes below
//!   `h = 0` stops the run with an error (exit 2).
//!
//! `cargo run --release -p eval --example es_train -- CONFIG [ITERATIONS] [PAIRS] [SIGMA]
//! [LR]` (defaults: `train.iterations`, 16, 0.02, 0.01; `ITERATIONS = 0` scores the initial
//! net only; `SIGMA` in `[1e-8, 10]`, `LR` in `[1e-12, 1]`). Deterministic, whatever the
//! thread count. `-h` or `--help` prints the usage.

#[path = "common/cli.rs"]
mod cli;
#[path = "common/es.rs"]
mod es;
#[path = "common/stats.rs"]
mod stats;

use cli::{BoxError, count};
use stats::mean_se;

use alphanet::{Adam, AdamConfig, AlphaNet, HeadTape};
use eval::methods::{clamp_to_bounds, ours_poles, run_episode};
use eval::optimum::log_grid;
use eval::protocol::test_set;
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use trainer::problem::Problem;
use trainer::rollout::QpKind;
use trainer::sampler::{Episode, Stream, sample_episodes};
use trainer::train::{TrainState, episode_loss_grad, iteration_episodes};

const USAGE: &str = "usage: es_train CONFIG [ITERATIONS] [PAIRS] [SIGMA] [LR]";
/// Stream key of the training episodes that choose the constant (`Stream::Other`).
const STREAM: u64 = 0x7374_7261;

/// Mean slack-QP loss of `net` over `episodes`.
fn mean_loss(problem: &dyn Problem, net: &AlphaNet, episodes: &[Episode]) -> Result<f64, BoxError> {
    let m = episodes.iter().map(|e| e.envs.len()).max().unwrap_or(0);
    let mut ws: Vec<_> = (0..m).map(|_| net.workspace()).collect();
    let mut sum = 0.0;
    for ep in episodes {
        sum += episode_loss_grad(problem, net, ep, QpKind::Slack, &mut ws, None)?.loss;
    }
    Ok(sum / episodes.len() as f64)
}

/// Key of this example's perturbations, so that no `eps_i` shares its generator with the
/// net's initialisation (seeded by `train.seed` alone).
const NOISE_STREAM: u64 = 0x6573_5f6e_6f69_7365;

/// `eps_i` of iteration `k`.
fn noise(seed: u64, k: usize, i: usize, n: usize) -> Vec<f64> {
    let key = (seed ^ NOISE_STREAM)
        .wrapping_mul(0x9e37_79b9_7f4a_7c15)
        .wrapping_add((k as u64).wrapping_mul(0xbf58_476d_1ce4_e5b9))
        .wrapping_add((i as u64 + 1).wrapping_mul(0x94d0_49bb_1331_11eb));
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(key);
    (0..n).map(|_| StandardNormal.sample(&mut rng)).collect()
}

/// The poles of a method for one episode (a head tape to clamp with).
type PolesOf<'a> = dyn Fn(&Episode, &mut HeadTape) -> Result<Vec<f64>, BoxError> + Sync + 'a;

/// Test losses, deadlock flags and continuous-time minima of `h` of `poles` per episode.
fn test_scores(
    problem: &dyn Problem,
    test: &[Episode],
    poles: &PolesOf<'_>,
) -> Result<Vec<(f64, bool, f64)>, BoxError> {
    let r = problem.config().order();
    test.par_iter()
        .map(|ep| {
            let mut rollout = problem.rollout()?;
            let mut tape = HeadTape::new(r)?;
            let p = poles(ep, &mut tape)?;
            let e = run_episode(problem, &mut *rollout, ep, &p)?;
            Ok((e.loss, e.deadlocked(), e.min_h))
        })
        .collect()
}

fn main() {
    cli::exit_on_error(run);
}

fn run() -> Result<(), BoxError> {
    let Some((path, args)) = cli::config_args(std::env::args().collect(), USAGE, 5)? else {
        return Ok(());
    };
    let real = |k: usize, name: &str, default: f64, lo: f64, hi: f64| -> Result<f64, BoxError> {
        args.get(k).map_or(Ok(default), |s| {
            s.parse()
                .ok()
                .filter(|v: &f64| (lo..=hi).contains(v))
                .ok_or_else(|| {
                    format!("{name} must be a number in [{lo:e}, {hi}], got {s:?}").into()
                })
        })
    };
    let cfg = trainer::Config::load(&path)?;
    let iterations = count(&args, 2, "ITERATIONS", cfg.train().iterations)?;
    let pairs = count(&args, 3, "PAIRS", 16)?;
    let sigma = real(4, "SIGMA", 0.02, 1e-8, 10.0)?;
    let lr = real(5, "LR", 0.01, 1e-12, 1.0)?;
    if iterations > 100_000 || !(1..=1000).contains(&pairs) {
        return Err(format!(
            "need ITERATIONS <= 100000 and 1 <= PAIRS <= 1000 (got ITERATIONS = {iterations}, PAIRS = {pairs})"
        )
        .into());
    }
    let problem = trainer::problem::problem(&cfg)?;
    let problem = &*problem;
    let r = cfg.order();
    let seed = cfg.train().seed;
    let test = test_set(&cfg)?;

    // The best equal constant of a 10-value grid, on 600 training episodes.
    let grid = log_grid(0.5, 200.0, 10);
    let choose = sample_episodes(&cfg, seed, Stream::Other(STREAM), 600)?;
    let train_of = |v: f64| -> Result<f64, BoxError> {
        let l: Vec<f64> = choose
            .par_iter()
            .map(|ep| -> Result<f64, BoxError> {
                let mut rollout = problem.rollout()?;
                let mut tape = HeadTape::new(r)?;
                let (p, _) = clamp_to_bounds(problem, ep, &vec![v; ep.envs.len() * r], &mut tape)?;
                Ok(run_episode(problem, &mut *rollout, ep, &p)?.loss)
            })
            .collect::<Result<_, _>>()?;
        Ok(l.iter().sum::<f64>() / l.len() as f64)
    };
    let mut best_v = (f64::INFINITY, grid[0]);
    for &v in &grid {
        let l = train_of(v)?;
        if l < best_v.0 {
            best_v = (l, v);
        }
    }
    let v = best_v.1;
    let constant = test_scores(problem, &test, &|ep, tape| {
        Ok(clamp_to_bounds(problem, ep, &vec![v; ep.envs.len() * r], tape)?.0)
    })?;
    let c_loss: Vec<f64> = constant.iter().map(|s| s.0).collect();
    let (c_mean, _) = mean_se(&c_loss);
    println!(
        "{}: equal constant {v:.2} (on 600 training episodes): test {c_mean:.3}, deadlocks {}, violations {}",
        path.display(),
        constant.iter().filter(|s| s.1).count(),
        constant.iter().filter(|s| s.2 < 0.0).count()
    );

    let mut net = TrainState::new(&cfg)?.net;
    let n = net.num_params();
    let mut adam = Adam::new(
        n,
        AdamConfig {
            lr,
            ..AdamConfig::default()
        },
    )?;
    println!(
        "evolution strategies: {n} parameters, {iterations} iterations of {} episodes, {pairs} pairs, sigma {sigma}, lr {lr}",
        cfg.train().envs
    );
    let report = |k: usize, net: &AlphaNet| -> Result<(), BoxError> {
        let m = test.iter().map(|e| e.envs.len()).max().unwrap_or(0);
        let ours = test_scores(problem, &test, &|ep, _| {
            let mut ws: Vec<_> = (0..m).map(|_| net.workspace()).collect();
            Ok(ours_poles(problem, net, ep, &mut ws)?)
        })?;
        let viol = ours.iter().filter(|s| s.2 < 0.0).count();
        if viol > 0 {
            return Err(format!(
                "iteration {k}: {viol} test episodes go below h = 0 in continuous time (a safety violation)"
            )
            .into());
        }
        let l: Vec<f64> = ours.iter().map(|s| s.0).collect();
        let diffs: Vec<f64> = l.iter().zip(&c_loss).map(|(a, c)| a - c).collect();
        let (d, se) = mean_se(&diffs);
        println!(
            "  iteration {k:5}: test {:.3} ({:+.2} % vs the constant), paired {d:+.3} +- {se:.3}, lower in {}, higher in {}; deadlocks {}",
            mean_se(&l).0,
            100.0 * d / c_mean,
            diffs.iter().filter(|&&d| d < 0.0).count(),
            diffs.iter().filter(|&&d| d > 0.0).count(),
            ours.iter().filter(|s| s.1).count()
        );
        Ok(())
    };
    report(0, &net)?;
    let every = (iterations / 8).max(1);
    for k in 0..iterations {
        let episodes = iteration_episodes(&cfg, k)?;
        let theta = net.params().to_vec();
        let losses: Vec<(f64, f64)> = (0..pairs)
            .into_par_iter()
            .map(|i| -> Result<(f64, f64), BoxError> {
                let eps = noise(seed, k, i, n);
                let mut trial = net.clone();
                let mut side = |s: f64| -> Result<f64, BoxError> {
                    for ((w, &t), &e) in trial.params_mut().iter_mut().zip(&theta).zip(&eps) {
                        *w = t + s * sigma * e;
                    }
                    mean_loss(problem, &trial, &episodes)
                };
                Ok((side(1.0)?, side(-1.0)?))
            })
            .collect::<Result<_, _>>()?;
        let g = es::direction(&losses, sigma, n, |i| noise(seed, k, i, n));
        adam.step(net.params_mut(), &g)?;
        if (k + 1) % every == 0 || k + 1 == iterations {
            report(k + 1, &net)?;
        }
    }
    Ok(())
}
