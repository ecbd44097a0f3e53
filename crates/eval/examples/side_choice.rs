//! Can a gradient-free choice of per-obstacle poles, learned from the environment, escape
//! the deadlocks that gradient training of the alpha-net does not? A diagnostic for a
//! scenario with a few obstacles (two in `configs/benchmark/two_obstacles.toml`).
//!
//! With two obstacles most of the per-episode optimum's gain over the best constant poles
//! comes from episodes where the constant deadlocks between the obstacles and the optimum
//! passes outside one of them. Which obstacle to make conservative (small poles: the
//! barrier acts early and pushes the robot out) is a discrete choice; the loss is flat
//! inside a deadlock basin, so its gradient does not lead out. This measures whether the
//! choice is a learnable function of the environment, without gradients:
//!
//! * **Candidates**: per obstacle `j` equal poles `(v_j, ..., v_j)`, `v_j` on a log-spaced
//!   grid of `GRID` values in `[0.5, 200]`, every combination over the obstacles
//!   (`GRID^m` of them), each through the alpha-net's head (clamped to the validity
//!   bounds) and scored by the test loss (hard QP with its infeasibility fallback), as the
//!   benchmark scores every method.
//! * **Baselines**, chosen on `TRAIN` training episodes: the best **equal constant** (one
//!   `v` for every obstacle, the benchmark's constant restricted to the grid) and the best
//!   **per-slot constant** (one `v_j` per obstacle slot; the slots are drawn from
//!   different distributions, so this is a stronger constant).
//! * **Learned choice**: for a test episode, its `K` nearest training episodes (Euclidean
//!   distance between standardised features: the obstacles' parameters, `x_0`, and where
//!   each obstacle sits relative to the straight path from the start to the goal) and the
//!   candidate with the least summed loss over them. `K` and the feature subset (greedy
//!   forward selection, up to `MAX_FEATURES`) are chosen by leave-one-out on the training
//!   episodes only. A nonparametric estimate of the best candidate given the features:
//!   it can represent any side-choice rule that is smooth in the features at the scale of
//!   the training set's spacing.
//! * **Choice net**: a regression of the candidates' losses. An MLP (hidden 64 x 64) maps
//!   every usable standardised feature to a predicted `ln (L_c / L_equal)` per candidate
//!   `c` (the loss relative to the equal constant's), trained by Adam on the squared error
//!   over the first four fifths of the training episodes; the epoch (of 200) is chosen by
//!   the relative loss of its choice on the last fifth. At test time it takes the
//!   candidate with the least prediction. The parametric counterpart of the neighbour
//!   choice.
//! * Also printed: the per-episode best candidate on the test set (a hindsight oracle, not
//!   a method), deadlocks (final distance to the goal above 0.5), and continuous-time
//!   violations (`h < 0`). With actuator limits a candidate whose hard QP is infeasible can
//!   collide (the guarantee holds only on feasible steps); the header counts such scored
//!   rollouts, and a printed choice (constant, learned or oracle) that collides in any test
//!   episode makes the run fail (exit 2) after printing.
//!
//! The test set is the config's `eval.experiments` episodes of its evaluation seed (the
//! set Table I and the benchmark score); it only scores. Paired differences are mean +-
//! standard error over the test episodes, with how many are lower and higher.
//!
//! `cargo run --release -p eval --example side_choice -- CONFIG [TRAIN] [GRID] [CHOICES]`
//! (defaults 600, 10 and `all`). `CHOICES` is `all`, `neighbours` or `net`: which learned
//! choices to fit (the neighbour choice's leave-one-out grows with `TRAIN^2`).
//! `2 <= TRAIN <= 100000`, `GRID >= 1`, `GRID^m <= 4096`. Results go to stdout, progress
//! to stderr. Deterministic (the seeds of the config). `-h` or `--help` prints the
//! usage. For the two-obstacle benchmark scenario on two cores it takes about 10 s with the
//! defaults, 45 s with 3000 training episodes and 5 minutes with 12000 (as many as the
//! benchmark's net trains on: 400 iterations of 30, of the same distribution).
//! `TRAIN x GRID^m` is at most 5 million.

#[path = "common/choice_net.rs"]
mod choice_net;
#[path = "common/cli.rs"]
mod cli;
#[path = "common/features.rs"]
mod features;
#[path = "common/neighbours.rs"]
mod neighbours;
#[path = "common/stats.rs"]
mod stats;

use cli::{BoxError, count};
use features::features;
use neighbours::{KS, Scores, choices, loo, neighbours, standardise};
use stats::mean_se;

use alphanet::HeadTape;
use eval::methods::{clamp_to_bounds, run_episode};
use eval::optimum::log_grid;
use eval::protocol::test_set;
use rayon::prelude::*;
use trainer::sampler::{Episode, Stream, sample_episodes};

/// Stream key of this diagnostic's training episodes (`Stream::Other`); the same
/// training episodes as `stratified_constant`.
const STREAM: u64 = 0x7374_7261;
/// Most features the greedy selection keeps.
const MAX_FEATURES: usize = 6;
/// Most candidates (`GRID^m`).
const MAX_CANDIDATES: usize = 4096;
/// Most training scores (`TRAIN x GRID^m`, 24 bytes each; 12000 x 100 takes 5 minutes).
const MAX_SCORES: usize = 5_000_000;

const USAGE: &str = "usage: side_choice CONFIG [TRAIN] [GRID] [CHOICES]";

fn score(
    problem: &dyn trainer::problem::Problem,
    episodes: &[Episode],
    candidates: &[Vec<f64>],
) -> Result<Scores, BoxError> {
    let r = problem.config().order();
    episodes
        .par_iter()
        .map(|ep| {
            let mut rollout = problem.rollout()?;
            let mut tape = HeadTape::new(r)?;
            candidates
                .iter()
                .map(|v| {
                    let c: Vec<f64> = v.iter().flat_map(|&x| std::iter::repeat_n(x, r)).collect();
                    let (p, _) = clamp_to_bounds(problem, ep, &c, &mut tape)?;
                    let e = run_episode(problem, &mut *rollout, ep, &p)?;
                    Ok((e.loss, e.deadlocked(), e.min_h))
                })
                .collect()
        })
        .collect()
}

/// Index of the candidate among `among` with the least summed loss over `rows`
/// (ties: the first).
fn best(scores: &Scores, rows: &[usize], among: &[usize]) -> usize {
    let sum = |c: usize| rows.iter().map(|&i| scores[i][c].0).sum::<f64>();
    among
        .iter()
        .copied()
        .min_by(|&a, &b| sum(a).total_cmp(&sum(b)))
        .unwrap_or(0)
}

fn main() {
    cli::exit_on_error(run);
}

fn run() -> Result<(), BoxError> {
    let Some((path, args)) = cli::config_args(std::env::args().collect(), USAGE, 4)? else {
        return Ok(());
    };
    let n_train = count(&args, 2, "TRAIN", 600)?;
    let points = count(&args, 3, "GRID", 10)?;
    if !(2..=100_000).contains(&n_train) || points == 0 {
        return Err(format!(
            "need 2 <= TRAIN <= 100000 and GRID >= 1 (got TRAIN = {n_train}, GRID = {points})"
        )
        .into());
    }
    let (fit_neighbours, fit_net) = match args.get(4).map_or("all", String::as_str) {
        "all" => (true, true),
        "neighbours" => (true, false),
        "net" => (false, true),
        other => {
            return Err(format!("CHOICES must be all, neighbours or net, got {other:?}").into());
        }
    };
    let cfg = trainer::Config::load(&path)?;
    let problem = trainer::problem::problem(&cfg)?;
    let problem = &*problem;
    let m = cfg.env().obstacles.len();
    let n_cand = u32::try_from(m)
        .ok()
        .and_then(|m| points.checked_pow(m))
        .filter(|&n| n <= MAX_CANDIDATES)
        .ok_or(format!(
            "GRID^m must be at most {MAX_CANDIDATES} (got GRID = {points} and m = {m} obstacle(s))"
        ))?;
    if n_train.saturating_mul(n_cand) > MAX_SCORES {
        return Err(format!(
            "TRAIN x GRID^m must be at most {MAX_SCORES} (got TRAIN = {n_train}, {n_cand} candidates)"
        )
        .into());
    }
    let grid = log_grid(0.5, 200.0, points);
    let candidates: Vec<Vec<f64>> = (0..n_cand)
        .map(|mut c| {
            (0..m)
                .map(|_| {
                    let v = grid[c % points];
                    c /= points;
                    v
                })
                .collect()
        })
        .collect();
    let diagonal: Vec<usize> = (0..n_cand)
        .filter(|&c| candidates[c].iter().all(|&v| v == candidates[c][0]))
        .collect();
    let all: Vec<usize> = (0..n_cand).collect();

    let train = sample_episodes(&cfg, cfg.train().seed, Stream::Other(STREAM), n_train)?;
    let test = test_set(&cfg)?;
    if train.iter().chain(&test).any(|ep| ep.envs.len() != m) {
        return Err("every episode must have the config's obstacle count".into());
    }
    eprintln!(
        "scoring {} training and {} test episodes at {n_cand} candidates",
        train.len(),
        test.len()
    );
    let st = score(problem, &train, &candidates)?;
    let ss = score(problem, &test, &candidates)?;
    let rows: Vec<usize> = (0..train.len()).collect();
    // With actuator limits a candidate whose hard QP is infeasible can collide; such
    // rollouts are counted here, and a printed choice that collides fails the run (below).
    let unsafe_runs = st.iter().chain(&ss).flatten().filter(|s| s.2 < 0.0).count();
    let fmt = |c: usize| {
        format!(
            "{:?}",
            candidates[c]
                .iter()
                .map(|v| (v * 100.0).round() / 100.0)
                .collect::<Vec<_>>()
        )
    };
    // Test losses, deadlocks and continuous-time violations (h < 0) of a choice.
    let test_of = |pick: &dyn Fn(usize) -> usize| -> (Vec<f64>, (usize, usize)) {
        let l: Vec<f64> = (0..ss.len()).map(|i| ss[i][pick(i)].0).collect();
        let dl = (0..ss.len()).filter(|&i| ss[i][pick(i)].1).count();
        let viol = (0..ss.len()).filter(|&i| ss[i][pick(i)].2 < 0.0).count();
        (l, (dl, viol))
    };
    println!(
        "{}: {} training episodes, {} test episodes, {} candidates ({} per obstacle, {m} obstacle(s)); {unsafe_runs} of the {} scored rollouts go below h = 0",
        path.display(),
        train.len(),
        test.len(),
        n_cand,
        points,
        n_cand * (train.len() + test.len())
    );

    let eq = best(&st, &rows, &diagonal);
    let slot = best(&st, &rows, &all);
    let (l_eq, d_eq) = test_of(&|_| eq);
    let (l_slot, d_slot) = test_of(&|_| slot);
    let oracle: Vec<usize> = (0..ss.len()).map(|i| best(&ss, &[i], &all)).collect();
    let (l_or, d_or) = test_of(&|i| oracle[i]);
    let (b, _) = mean_se(&l_eq);
    let collided = std::cell::Cell::new(0);
    let line = |name: &str, l: &[f64], (dl, viol): (usize, usize)| {
        collided.set(collided.get() + viol);
        let (mu, sd) = mean_se(l);
        let diffs: Vec<f64> = l.iter().zip(&l_eq).map(|(a, c)| a - c).collect();
        let (d, se) = mean_se(&diffs);
        println!(
            "  {name:<46} test {mu:9.3} (sd {:8.3})  {:+6.2} % vs equal constant, paired {d:+.3} +- {se:.3}, lower in {:3}, higher in {:3}; deadlocks {dl}, violations {viol}",
            sd * (l.len() as f64).sqrt(),
            100.0 * d / b,
            diffs.iter().filter(|&&d| d < 0.0).count(),
            diffs.iter().filter(|&&d| d > 0.0).count(),
        );
    };
    line(&format!("equal constant {}", fmt(eq)), &l_eq, d_eq);
    line(&format!("per-slot constant {}", fmt(slot)), &l_slot, d_slot);

    // Learned choice: features, K and subset by leave-one-out on training episodes.
    let (ft_raw, names) = {
        let pairs: Vec<_> = train.iter().map(|ep| features(&cfg, ep)).collect();
        let names = pairs.first().map(|p| p.1.clone()).unwrap_or_default();
        (pairs.into_iter().map(|p| p.0).collect::<Vec<_>>(), names)
    };
    let fs_raw: Vec<Vec<f64>> = test.iter().map(|ep| features(&cfg, ep).0).collect();
    let (ft, fs) = standardise(&ft_raw, &fs_raw);
    let usable: Vec<usize> = (0..names.len())
        .filter(|&q| ft.iter().any(|f| f[q] != ft[0][q]))
        .collect();
    let slot_train = st.iter().map(|row| row[slot].0).sum::<f64>() / st.len() as f64;
    if fit_neighbours {
        println!(
            "  leave-one-out on training (per-slot constant {slot_train:.3} there): greedy feature selection"
        );
        let mut subset: Vec<usize> = Vec::new();
        let (mut best_loo, mut best_k) = (slot_train, 0);
        while subset.len() < MAX_FEATURES {
            let trial = usable
                .iter()
                .filter(|q| !subset.contains(q))
                .map(|&q| {
                    let mut s = subset.clone();
                    s.push(q);
                    let l = loo(&st, &ft, &s);
                    // Only neighbour counts that leave-one-out can fill.
                    let (k, v) = l
                        .iter()
                        .enumerate()
                        .filter(|&(k, _)| KS[k] < ft.len())
                        .min_by(|a, b| a.1.total_cmp(b.1))
                        .map(|(k, v)| (k, *v))
                        .unwrap_or((0, f64::INFINITY));
                    (v, q, k)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let Some((v, q, k)) = trial else { break };
            if v >= best_loo {
                break;
            }
            subset.push(q);
            best_loo = v;
            best_k = k;
            println!(
                "    + {:<24} K = {:2}: leave-one-out {v:.3}",
                names[q], KS[k]
            );
        }
        if subset.is_empty() {
            println!("    no feature lowers the leave-one-out loss below the per-slot constant");
        } else {
            let k = KS[best_k];
            let picks: Vec<usize> = fs
                .par_iter()
                .map(|f| {
                    let nb = neighbours(&ft, f, &subset, k, None);
                    choices(&st, &nb, &[k])[0]
                })
                .collect();
            let (l_nn, d_nn) = test_of(&|i| picks[i]);
            line(
                &format!(
                    "learned choice ({} feature{}, K = {k})",
                    subset.len(),
                    if subset.len() == 1 { "" } else { "s" }
                ),
                &l_nn,
                d_nn,
            );
            let diffs: Vec<f64> = l_nn.iter().zip(&l_slot).map(|(a, c)| a - c).collect();
            let (d, se) = mean_se(&diffs);
            println!(
                "  {:<46} paired {d:+.3} +- {se:.3} ({:+.2} %)",
                "learned choice against the per-slot constant:",
                100.0 * d / mean_se(&l_slot).0
            );
        }
    }
    // The choice net: a regression of the candidates' losses, on every usable feature.
    if fit_net && usable.is_empty() {
        println!("  choice net: no feature differs between the training episodes (skipped)");
    } else if fit_net {
        let xin = |f: &Vec<f64>| usable.iter().map(|&q| f[q]).collect::<Vec<f64>>();
        let xt: Vec<Vec<f64>> = ft.iter().map(xin).collect();
        eprintln!("training the choice net on {} episodes", xt.len());
        let (net, epoch) = choice_net::train(&xt, &st, eq, cfg.train().seed)?;
        let mut ws = net.workspace();
        let picks = fs
            .iter()
            .map(|f| Ok(choice_net::argmin(net.forward(&xin(f), &mut ws)?)))
            .collect::<Result<Vec<usize>, BoxError>>()?;
        let (l_cn, d_cn) = test_of(&|i| picks[i]);
        line(
            &format!(
                "choice net ({} features, epoch {epoch} of {})",
                usable.len(),
                choice_net::EPOCHS
            ),
            &l_cn,
            d_cn,
        );
    }
    line("per-episode best candidate (hindsight oracle)", &l_or, d_or);
    match collided.get() {
        0 => Ok(()),
        n => Err(format!(
            "the printed choices go below h = 0 in continuous time in {n} test episode runs (a safety violation)"
        )
        .into()),
    }
}
