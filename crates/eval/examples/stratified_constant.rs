//! Is there headroom that a function of the environment could learn? A diagnostic for one
//! scenario config, before (or instead of) training a net on it.
//!
//! A function `p(e, x_0)` can only beat the best constant poles if the best constant
//! differs between parts of the input space. This measures that directly, one feature at
//! a time: the training episodes are split into `BINS` quantile bins of one feature (an
//! obstacle parameter, an entry of `x_0`, or, for a planar ellipse and a planar goal, where
//! the obstacle sits relative to the straight path from the start position to the goal:
//! its signed distance `offset` from that line (positive to the left), `|offset|`, and
//! `|offset|` over the mean semi-axis, below about 1 for an obstacle that blocks the path
//! head-on), each bin gets its own best constant, and the
//! piecewise-constant poles are scored on the test set against the single best constant.
//! Every choice is made on training episodes only; the test set (the config's
//! `eval.experiments` episodes of its evaluation seed, the set Table I and the benchmark
//! score) only scores them.
//!
//! * The candidates are equal poles `c = (v, ..., v)` on a log-spaced grid of `GRID`
//!   values in `[0.5, 200]`, for every obstacle, through the alpha-net's head (so they are
//!   clamped to the validity bounds), scored by the test loss (hard QP with its
//!   infeasibility fallback), as the benchmark scores every method.
//! * A training episode is **unavoidable** if its hard QP is infeasible at some step for
//!   every grid value: no constant (of the grid) saves it, and its slack cost can dominate
//!   a mean over hundreds of episodes. The constants are chosen twice: by the mean over
//!   all training episodes, and by the mean over the avoidable ones.
//! * Also printed: the mean training and test loss of every grid value, and the
//!   per-episode best grid value on the test set (a hindsight oracle, not a method), with
//!   how much of its gain over the constant the largest single episode and the ten largest
//!   carry (a heavy-tailed mean can be one outlier).
//! * Each feature's line lists the bins' values `v` from the lowest quantile of the feature
//!   to the highest, the test loss of the piecewise-constant poles, and the paired
//!   difference to the one constant (mean +- standard error over the test episodes, and in
//!   how many episodes it is lower or higher). The losses are heavy-tailed (a deadlock or
//!   an infeasible start costs many times a typical episode), so the mean can be worse
//!   while most episodes are better.
//!
//! It takes about a second per scenario for the integrators and 10 s for the unicycle on
//! two cores (after the build).
//!
//! * `--effort W` scores `loss + W E` instead, with the filter's intervention
//!   `E = dt sum_t |u_t - u_perf,t|^2`, or with `--total-effort W` the total effort
//!   `E = dt sum_t |u_t|^2`: does a control cost make the best gains environment-dependent?
//!
//! `cargo run --release -p eval --example stratified_constant -- CONFIG [TRAIN] [BINS] [GRID]
//! [--effort W | --total-effort W]` with a scenario config such as
//! `configs/benchmark/limits.toml`, `TRAIN` training episodes (default 600), `BINS` bins per
//! feature (default 4) and `GRID` grid values (default 24). Deterministic (the seeds of the
//! config). `-h` or `--help` prints the usage.

#[path = "common/cli.rs"]
mod cli;
#[path = "common/features.rs"]
mod features;
#[path = "common/stats.rs"]
mod stats;

use cli::{BoxError, count};
use features::features;
use stats::mean_se;

use alphanet::HeadTape;
use eval::methods::{clamp_to_bounds, run_episode};
use eval::optimum::log_grid;
use eval::protocol::test_set;
use rayon::prelude::*;
use trainer::sampler::{Episode, Stream, sample_episodes};

/// Stream key of this diagnostic's training episodes (`Stream::Other`).
const STREAM: u64 = 0x7374_7261;

/// Test loss and infeasible steps of every grid value, per episode.
type Scores = Vec<Vec<(f64, usize)>>;

/// The control cost added to the loss: `weight` times the intervention or the total effort.
#[derive(Clone, Copy)]
struct Effort {
    weight: f64,
    total: bool,
}

fn score(
    problem: &dyn trainer::problem::Problem,
    episodes: &[Episode],
    grid: &[f64],
    effort: Effort,
) -> Result<Scores, BoxError> {
    let dt = problem.config().task().dt;
    let r = problem.config().order();
    episodes
        .par_iter()
        .map(|ep| {
            let mut rollout = problem.rollout()?;
            let mut tape = HeadTape::new(r)?;
            grid.iter()
                .map(|&v| {
                    let c = vec![v; ep.envs.len() * r];
                    let (p, _) = clamp_to_bounds(problem, ep, &c, &mut tape)?;
                    let e = run_episode(problem, &mut *rollout, ep, &p)?;
                    let cost = if effort.weight == 0.0 {
                        0.0
                    } else if effort.total {
                        let u = rollout.trajectory().u;
                        effort.weight * dt * u.iter().map(|v| v * v).sum::<f64>()
                    } else {
                        effort.weight * rollout.filter_effort()
                    };
                    Ok((e.loss + cost, e.infeasible_steps))
                })
                .collect()
        })
        .collect()
}

/// Index of the grid value with the least mean loss over `rows` (ties: the smaller value).
fn best(scores: &Scores, rows: &[usize]) -> usize {
    let k = scores.first().map_or(0, Vec::len);
    (0..k)
        .min_by(|&a, &b| {
            let sa: f64 = rows.iter().map(|&i| scores[i][a].0).sum();
            let sb: f64 = rows.iter().map(|&i| scores[i][b].0).sum();
            sa.total_cmp(&sb)
        })
        .unwrap_or(0)
}

const USAGE: &str =
    "usage: stratified_constant CONFIG [TRAIN] [BINS] [GRID] [--effort W | --total-effort W]";

fn main() {
    cli::exit_on_error(run);
}

fn run() -> Result<(), BoxError> {
    let mut args: Vec<String> = std::env::args().collect();
    if cli::help(&args, USAGE) {
        return Ok(());
    }
    let mut effort = Effort {
        weight: 0.0,
        total: false,
    };
    if let Some(k) = args
        .iter()
        .position(|a| a == "--effort" || a == "--total-effort")
    {
        let flag = args.remove(k);
        let value = (k < args.len())
            .then(|| args.remove(k))
            .ok_or(format!("{flag} needs a weight"))?;
        effort.weight = value
            .parse()
            .ok()
            .filter(|w: &f64| w.is_finite() && *w >= 0.0)
            .ok_or(format!(
                "{flag} must be a finite weight >= 0, got {value:?}"
            ))?;
        effort.total = flag == "--total-effort";
    }
    let Some((path, args)) = cli::config_args(args, USAGE, 4)? else {
        return Ok(());
    };
    let n_train = count(&args, 2, "TRAIN", 600)?;
    let bins = count(&args, 3, "BINS", 4)?;
    let points = count(&args, 4, "GRID", 24)?;
    if n_train > 100_000 || points > 1000 {
        return Err(format!(
            "TRAIN must be at most 100000 and GRID at most 1000 (got TRAIN = {n_train}, GRID = {points})"
        )
        .into());
    }
    if n_train < bins || bins == 0 || points == 0 {
        return Err(format!(
            "need TRAIN >= BINS >= 1 and GRID >= 1 (got TRAIN = {n_train}, BINS = {bins}, GRID = {points})"
        )
        .into());
    }
    let cfg = trainer::Config::load(&path)?;
    let problem = trainer::problem::problem(&cfg)?;
    let problem = &*problem;
    let grid = log_grid(0.5, 200.0, points);
    let train = sample_episodes(&cfg, cfg.train().seed, Stream::Other(STREAM), n_train)?;
    let test = test_set(&cfg)?;
    let st = score(problem, &train, &grid, effort)?;
    let ss = score(problem, &test, &grid, effort)?;

    let unavoidable: Vec<usize> = (0..train.len())
        .filter(|&i| st[i].iter().all(|&(_, inf)| inf > 0))
        .collect();
    if effort.weight > 0.0 {
        let kind = if effort.total {
            "total effort dt sum |u|^2"
        } else {
            "intervention dt sum |u - u_perf|^2"
        };
        println!("scores: test loss + {} x {kind}", effort.weight);
    }
    println!(
        "{}: {} training episodes ({} unavoidable: infeasible at every grid value), {} test episodes",
        path.display(),
        train.len(),
        unavoidable.len(),
        test.len()
    );
    println!("      v  train mean  train median  test mean");
    for (k, v) in grid.iter().enumerate() {
        let mut col: Vec<f64> = st.iter().map(|row| row[k].0).collect();
        col.sort_by(f64::total_cmp);
        let test_mean = ss.iter().map(|row| row[k].0).sum::<f64>() / ss.len() as f64;
        println!(
            "{v:8.3}  {:10.4e}  {:12.3}  {test_mean:9.4e}",
            col.iter().sum::<f64>() / col.len() as f64,
            col[col.len() / 2]
        );
    }
    let per_episode: Vec<f64> = ss
        .iter()
        .map(|row| row.iter().map(|s| s.0).fold(f64::INFINITY, f64::min))
        .collect();
    let oracle = per_episode.iter().sum::<f64>() / ss.len() as f64;

    let all: Vec<usize> = (0..train.len()).collect();
    let avoidable: Vec<usize> = all
        .iter()
        .copied()
        .filter(|i| !unavoidable.contains(i))
        .collect();
    let (ft, names) = {
        let pairs: Vec<_> = train.iter().map(|ep| features(&cfg, ep)).collect();
        let names = pairs.first().map(|p| p.1.clone()).unwrap_or_default();
        (pairs.into_iter().map(|p| p.0).collect::<Vec<_>>(), names)
    };
    let fs: Vec<Vec<f64>> = test.iter().map(|ep| features(&cfg, ep).0).collect();
    let mut pools = vec![("all training episodes", &all)];
    if !unavoidable.is_empty() {
        pools.push(("the avoidable training episodes", &avoidable));
    }
    for (label, pool) in pools {
        let g = best(&st, pool);
        let base: Vec<f64> = ss.iter().map(|row| row[g].0).collect();
        let (b, _) = mean_se(&base);
        println!(
            "\nchosen on {label}: one constant v = {:.3}: test {b:.3} (per-episode hindsight oracle {oracle:.3}, {:+.2} %)",
            grid[g],
            100.0 * (oracle / b - 1.0)
        );
        // How concentrated the oracle's gain is: a mean gain can be one outlier.
        let mut gains: Vec<f64> = base.iter().zip(&per_episode).map(|(c, o)| c - o).collect();
        let total: f64 = gains.iter().sum();
        gains.sort_by(|a, b| b.total_cmp(a));
        if total > 0.0 {
            println!(
                "  the oracle's gain over it: the largest single episode's is {:.0} % of the total, the 10 largest {:.0} %; median gain {:.3}",
                100.0 * gains[0] / total,
                100.0 * gains.iter().take(10).sum::<f64>() / total,
                gains[gains.len() / 2]
            );
        }
        // Only features that differ between episodes and have the same length in all.
        for (q, name) in names.iter().enumerate() {
            if ft.iter().chain(&fs).any(|f| f.len() != names.len()) {
                println!("  (episodes with different obstacle counts: features skipped)");
                break;
            }
            let mut vals: Vec<f64> = pool.iter().map(|&i| ft[i][q]).collect();
            vals.sort_by(f64::total_cmp);
            if vals.first() == vals.last() {
                println!("  by {name:<22} (the same in every training episode: skipped)");
                continue;
            }
            let cuts: Vec<f64> = (1..bins).map(|b| vals[b * vals.len() / bins]).collect();
            let bin = |x: f64| cuts.iter().filter(|&&c| x >= c).count();
            let picks: Vec<usize> = (0..bins)
                .map(|b| {
                    let rows: Vec<usize> = pool
                        .iter()
                        .copied()
                        .filter(|&i| bin(ft[i][q]) == b)
                        .collect();
                    best(&st, &rows)
                })
                .collect();
            let diffs: Vec<f64> = (0..ss.len())
                .map(|i| ss[i][picks[bin(fs[i][q])]].0 - base[i])
                .collect();
            let (d, se) = mean_se(&diffs);
            let wins = diffs.iter().filter(|&&d| d < 0.0).count();
            let losses = diffs.iter().filter(|&&d| d > 0.0).count();
            println!(
                "  by {name:<22} bins v = {:<32} test {:.3} ({:+.2} %), paired {d:+.3} +- {se:.3}, better in {wins}, worse in {losses} of {}",
                format!(
                    "{:?}",
                    picks
                        .iter()
                        .map(|&p| (grid[p] * 100.0).round() / 100.0)
                        .collect::<Vec<_>>()
                ),
                b + d,
                100.0 * d / b,
                ss.len()
            );
        }
    }
    Ok(())
}
