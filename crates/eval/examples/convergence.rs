//! Is a training run converged, and would training longer (or stopping earlier) beat the
//! best constant? Trains a fresh alpha-net on one config for `ITERATIONS` iterations
//! (default: the config's `train.iterations`) and every `EVERY` iterations prints the mean
//! loss of the net on held-out episodes and on the test set.
//!
//! * The held-out episodes are `VAL` episodes (default 200) of the training distribution
//!   from their own stream (`eval::curve::validation_set`, the stream of Table I's training
//!   curve), disjoint from the training batches and from the test set. Choosing an
//!   iteration count by them is legitimate; choosing it by the test column is not.
//! * The test set is the config's `eval.experiments` episodes of its evaluation seed,
//!   the set Table I and the benchmark score.
//! * Both losses are the test loss (hard QP with its infeasibility fallback), as the
//!   benchmark scores every method. The training itself is exactly `cargo xtask train`'s
//!   (the same seeds and batches), so the row at the config's own iteration count is the
//!   net the benchmark evaluates.
//! * The last lines give the iteration with the lowest held-out loss, its test loss, and
//!   the test loss at the end.
//!
//! `cargo run --release -p eval --example convergence -- CONFIG [ITERATIONS] [EVERY] [VAL]`,
//! for example with `configs/benchmark/limits.toml 4000 200`. Deterministic (the seeds of the
//! config). The limits scenario's 4000 iterations take about 10 s on two cores. `-h` or
//! `--help` prints the usage.

#[path = "common/cli.rs"]
mod cli;

use cli::{BoxError, count};

use alphanet::AlphaNet;
use eval::curve::validation_set;
use eval::methods::{ours_poles, run_episode};
use eval::protocol::test_set;
use rayon::prelude::*;
use trainer::problem::Problem;
use trainer::sampler::Episode;
use trainer::train::{TrainState, train_iteration};

const USAGE: &str = "usage: convergence CONFIG [ITERATIONS] [EVERY] [VAL]";

fn main() {
    cli::exit_on_error(run);
}

/// Mean test loss of the net's poles over `episodes` (in parallel; the sum in episode
/// order, so the result does not depend on the thread count).
fn mean_loss(problem: &dyn Problem, net: &AlphaNet, episodes: &[Episode]) -> Result<f64, BoxError> {
    let losses = episodes
        .par_iter()
        .map(|ep| {
            let mut ws: Vec<_> = ep.envs.iter().map(|_| net.workspace()).collect();
            let mut rollout = problem.rollout()?;
            let p = ours_poles(problem, net, ep, &mut ws)?;
            Ok(run_episode(problem, &mut *rollout, ep, &p)?.loss)
        })
        .collect::<Result<Vec<f64>, BoxError>>()?;
    Ok(losses.iter().sum::<f64>() / losses.len().max(1) as f64)
}

fn run() -> Result<(), BoxError> {
    let Some((path, args)) = cli::config_args(std::env::args().collect(), USAGE, 4)? else {
        return Ok(());
    };
    let base = trainer::Config::load(&path)?;
    let iterations = count(&args, 2, "ITERATIONS", base.train().iterations)?;
    let every = count(&args, 3, "EVERY", 25)?;
    let n_val = count(&args, 4, "VAL", 200)?;
    if every == 0 || n_val == 0 {
        return Err(format!("EVERY and VAL must be at least 1 (got {every} and {n_val})").into());
    }
    if iterations > 1_000_000 || n_val > 100_000 {
        return Err(format!(
            "ITERATIONS must be at most 1000000 and VAL at most 100000 (got {iterations} and {n_val})"
        )
        .into());
    }
    let cfg = base.with(|r| r.train.iterations = iterations)?;
    let problem = trainer::problem::problem(&cfg)?;
    let problem = &*problem;
    let val = validation_set(&cfg, n_val)?;
    let test = test_set(&cfg)?;
    println!(
        "{}: {iterations} iterations, {n_val} held-out episodes, {} test episodes",
        path.display(),
        test.len()
    );
    println!("{:>10} {:>12} {:>12}", "iteration", "held-out", "test");
    let mut state = TrainState::new(&cfg)?;
    let mut best: Option<(usize, f64, f64)> = None;
    let mut last = (0.0, 0.0);
    loop {
        let it = state.iteration;
        if it.is_multiple_of(every) || it == iterations {
            let (v, t) = (
                mean_loss(problem, &state.net, &val)?,
                mean_loss(problem, &state.net, &test)?,
            );
            println!("{it:>10} {v:>12.4} {t:>12.4}");
            if best.is_none_or(|(_, bv, _)| v < bv) {
                best = Some((it, v, t));
            }
            last = (v, t);
        }
        if it >= iterations {
            break;
        }
        train_iteration(problem, &mut state)?;
    }
    if let Some((it, v, t)) = best {
        println!("lowest held-out loss: iteration {it} ({v:.4}), test loss there {t:.4}");
    }
    println!(
        "at the end (iteration {iterations}): held-out {:.4}, test {:.4}",
        last.0, last.1
    );
    Ok(())
}
