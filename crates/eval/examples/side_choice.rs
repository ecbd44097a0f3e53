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
//! * Also printed: the per-episode best candidate on the test set (a hindsight oracle, not
//!   a method), and deadlocks (final distance to the goal above 0.5).
//!
//! The test set is the config's `eval.experiments` episodes of its evaluation seed (the
//! set Table I and the benchmark score); it only scores. Paired differences are mean +-
//! standard error over the test episodes, with how many are lower and higher.
//!
//! `cargo run --release -p eval --example side_choice -- CONFIG [TRAIN] [GRID]` (defaults
//! 600 and 10). Deterministic (the seeds of the config). `-h` or `--help` prints the
//! usage. For the two-obstacle benchmark scenario on two cores it takes about 10 s with the
//! defaults, 45 s with 3000 training episodes and 5 minutes with 12000 (the episodes the
//! benchmark's net trains on: 400 iterations of 30).

#[path = "common/cli.rs"]
mod cli;
#[path = "common/features.rs"]
mod features;

use cli::{BoxError, count};
use features::features;
use std::path::PathBuf;

use alphanet::HeadTape;
use eval::methods::{clamp_to_bounds, run_episode};
use eval::optimum::log_grid;
use eval::protocol::test_set;
use rayon::prelude::*;
use trainer::sampler::{Episode, Stream, sample_episodes};

/// Stream key of this diagnostic's training episodes (`Stream::Other`); the same
/// training episodes as `stratified_constant`.
const STREAM: u64 = 0x7374_7261;
/// Neighbour counts tried by the leave-one-out selection.
const KS: [usize; 8] = [3, 5, 10, 20, 40, 80, 160, 320];
/// Most features the greedy selection keeps.
const MAX_FEATURES: usize = 6;
/// Most candidates (`GRID^m`).
const MAX_CANDIDATES: usize = 4096;

const USAGE: &str = "usage: side_choice CONFIG [TRAIN] [GRID]";

/// Loss, deadlock flag and continuous-time minimum of `h` of every candidate, per episode.
type Scores = Vec<Vec<(f64, bool, f64)>>;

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

/// Mean and standard error of `xs`.
fn mean_se(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, (var / n).sqrt())
}

/// Training features standardised by their own mean and deviation; the same map for `rows`.
fn standardise(train: &[Vec<f64>], rows: &[Vec<f64>]) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let d = train.first().map_or(0, Vec::len);
    let n = train.len() as f64;
    let (mut mu, mut sd) = (vec![0.0; d], vec![0.0; d]);
    for q in 0..d {
        mu[q] = train.iter().map(|f| f[q]).sum::<f64>() / n;
        let var = train.iter().map(|f| (f[q] - mu[q]).powi(2)).sum::<f64>() / n;
        sd[q] = if var > 0.0 { var.sqrt() } else { 1.0 };
    }
    let map = |fs: &[Vec<f64>]| {
        fs.iter()
            .map(|f| (0..d).map(|q| (f[q] - mu[q]) / sd[q]).collect())
            .collect()
    };
    (map(train), map(rows))
}

/// The `k_max` nearest training episodes of `f` on features `subset` (nearest first),
/// skipping training episode `skip`.
fn neighbours(
    train: &[Vec<f64>],
    f: &[f64],
    subset: &[usize],
    k_max: usize,
    skip: Option<usize>,
) -> Vec<usize> {
    let mut d: Vec<(f64, usize)> = train
        .iter()
        .enumerate()
        .filter(|&(i, _)| Some(i) != skip)
        .map(|(i, t)| (subset.iter().map(|&q| (t[q] - f[q]).powi(2)).sum(), i))
        .collect();
    let order = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    if d.len() > k_max {
        d.select_nth_unstable_by(k_max, order);
        d.truncate(k_max);
    }
    d.sort_by(order);
    d.into_iter().map(|(_, i)| i).collect()
}

/// The candidate with the least summed training loss over each of `ks` neighbour counts,
/// for one query (`nb` nearest first).
fn choices(scores: &Scores, nb: &[usize], ks: &[usize]) -> Vec<usize> {
    let n_c = scores.first().map_or(0, Vec::len);
    let mut sums = vec![0.0; n_c];
    let mut out = Vec::with_capacity(ks.len());
    let mut taken = 0;
    for &k in ks {
        for &i in &nb[taken..k.min(nb.len())] {
            for (s, row) in sums.iter_mut().zip(&scores[i]) {
                *s += row.0;
            }
        }
        taken = k.min(nb.len());
        let c = (0..n_c)
            .min_by(|&a, &b| sums[a].total_cmp(&sums[b]))
            .unwrap_or(0);
        out.push(c);
    }
    out
}

/// Leave-one-out mean training loss of the neighbour choice on `subset`, per entry of `KS`.
fn loo(scores: &Scores, ft: &[Vec<f64>], subset: &[usize]) -> Vec<f64> {
    let k_max = KS[KS.len() - 1];
    let per: Vec<Vec<f64>> = (0..ft.len())
        .into_par_iter()
        .map(|i| {
            let nb = neighbours(ft, &ft[i], subset, k_max, Some(i));
            choices(scores, &nb, &KS)
                .into_iter()
                .map(|c| scores[i][c].0)
                .collect()
        })
        .collect();
    (0..KS.len())
        .map(|k| per.iter().map(|row| row[k]).sum::<f64>() / ft.len() as f64)
        .collect()
}

fn main() {
    cli::exit_on_error(run);
}

fn run() -> Result<(), BoxError> {
    let args: Vec<String> = std::env::args().collect();
    if cli::help(&args, USAGE) {
        return Ok(());
    }
    let path = PathBuf::from(args.get(1).ok_or(USAGE)?);
    if args.len() > 4 {
        return Err(format!("unexpected argument {:?}; {USAGE}", args[4]).into());
    }
    let n_train = count(&args, 2, "TRAIN", 600)?;
    let points = count(&args, 3, "GRID", 10)?;
    if !(2..=100_000).contains(&n_train) || points == 0 {
        return Err(format!(
            "need 2 <= TRAIN <= 100000 and GRID >= 1 (got TRAIN = {n_train}, GRID = {points})"
        )
        .into());
    }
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
    let st = score(problem, &train, &candidates)?;
    let ss = score(problem, &test, &candidates)?;
    let rows: Vec<usize> = (0..train.len()).collect();
    let unsafe_runs = st.iter().chain(&ss).flatten().filter(|s| s.2 < 0.0).count();
    if unsafe_runs > 0 {
        return Err(format!(
            "{unsafe_runs} scored rollouts go below h = 0 in continuous time (a safety violation)"
        )
        .into());
    }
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
        "{}: {} training episodes, {} test episodes, {} candidates ({} per obstacle, {m} obstacles)",
        path.display(),
        train.len(),
        test.len(),
        n_cand,
        points
    );

    let eq = best(&st, &rows, &diagonal);
    let slot = best(&st, &rows, &all);
    let (l_eq, d_eq) = test_of(&|_| eq);
    let (l_slot, d_slot) = test_of(&|_| slot);
    let oracle: Vec<usize> = (0..ss.len()).map(|i| best(&ss, &[i], &all)).collect();
    let (l_or, d_or) = test_of(&|i| oracle[i]);
    let (b, _) = mean_se(&l_eq);
    let line = |name: &str, l: &[f64], (dl, viol): (usize, usize)| {
        let (mu, sd) = mean_se(l);
        let diffs: Vec<f64> = l.iter().zip(&l_eq).map(|(a, c)| a - c).collect();
        let (d, se) = mean_se(&diffs);
        println!(
            "  {name:<44} test {mu:9.3} (sd {:8.3})  {:+6.2} % vs equal constant, paired {d:+.3} +- {se:.3}, lower in {:3}, higher in {:3}; deadlocks {dl}, violations {viol}",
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
                let (k, v) = l
                    .iter()
                    .enumerate()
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
            &format!("learned choice ({} features, K = {k})", subset.len()),
            &l_nn,
            d_nn,
        );
        let diffs: Vec<f64> = l_nn.iter().zip(&l_slot).map(|(a, c)| a - c).collect();
        let (d, se) = mean_se(&diffs);
        println!(
            "  {:<44} paired {d:+.3} +- {se:.3} ({:+.2} %)",
            "learned choice against the per-slot constant:",
            100.0 * d / mean_se(&l_slot).0
        );
    }
    line("per-episode best candidate (hindsight oracle)", &l_or, d_or);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_are_the_nearest_on_the_subset_nearest_first() {
        let train = vec![
            vec![0.0, 100.0],
            vec![3.0, 0.0],
            vec![1.0, -50.0],
            vec![2.0, 7.0],
        ];
        // Only feature 0 counts: distances 0.9, 2.1, 0.1, 1.1 from 0.9.
        assert_eq!(
            neighbours(&train, &[0.9, 0.0], &[0], 3, None),
            vec![2, 0, 3]
        );
        assert_eq!(
            neighbours(&train, &[0.9, 0.0], &[0], 9, Some(2)),
            vec![0, 3, 1]
        );
        // Both features: episode 1 is nearest to (3, 1).
        assert_eq!(neighbours(&train, &[3.0, 1.0], &[0, 1], 1, None), vec![1]);
        // Ties go to the lower index.
        assert_eq!(neighbours(&train, &[0.5, 0.0], &[0], 2, None), vec![0, 2]);
    }

    #[test]
    fn choices_take_the_least_summed_loss_over_the_first_k() {
        let row = |l: [f64; 3]| l.iter().map(|&v| (v, false, 1.0)).collect::<Vec<_>>();
        let scores: Scores = vec![
            row([1.0, 5.0, 9.0]),
            row([9.0, 0.0, 9.0]),
            row([9.0, 9.0, 0.0]),
        ];
        // Nearest first: 0, then 1, then 2. K = 1 picks episode 0's best (candidate 0),
        // K = 2 sums (10, 5, 18) -> 1, K = 3 sums (19, 14, 18) -> 1, and K beyond the
        // neighbours uses all of them.
        assert_eq!(
            choices(&scores, &[0, 1, 2], &[1, 2, 3, 9]),
            vec![0, 1, 1, 1]
        );
        // Nearest first 2, then 0: (9, 9, 0) -> 2, then (10, 14, 9) -> 2.
        assert_eq!(choices(&scores, &[2, 0], &[1, 2]), vec![2, 2]);
        // Each neighbour counts once across the ks: (0, 3) then (4, 3) -> 0, 1.
        let two = |l: [f64; 2]| l.iter().map(|&v| (v, false, 1.0)).collect::<Vec<_>>();
        let scores: Scores = vec![two([0.0, 3.0]), two([4.0, 0.0])];
        assert_eq!(choices(&scores, &[0, 1], &[1, 2]), vec![0, 1]);
    }

    #[test]
    fn leave_one_out_never_uses_the_episode_it_scores() {
        // Two clusters of four, far apart; `KS[0] = 3` neighbours stay in the cluster.
        // Episode 0 alone prefers candidate 1 strongly enough that it would pick it with
        // itself among its neighbours (sums 7 against 4 with two others), and pay 0;
        // without itself its three neighbours pick candidate 0 and it pays 5. Its
        // neighbours 1-3 see it and pick candidate 1 (sums 7 against 4), paying 2 each;
        // the other cluster picks candidate 1 and pays 1 each.
        let row = |l: [f64; 2]| l.iter().map(|&v| (v, false, 1.0)).collect::<Vec<_>>();
        let ft: Vec<Vec<f64>> = [0.0, 0.1, 0.2, 0.3, 10.0, 10.1, 10.2, 10.3]
            .iter()
            .map(|&x| vec![x])
            .collect();
        let mut scores: Scores = vec![row([5.0, 0.0])];
        scores.extend((0..3).map(|_| row([1.0, 2.0])));
        scores.extend((0..4).map(|_| row([2.0, 1.0])));
        assert_eq!(KS[0], 3);
        assert_eq!(
            loo(&scores, &ft, &[0])[0],
            (5.0 + 3.0 * 2.0 + 4.0 * 1.0) / 8.0
        );
    }

    #[test]
    fn standardise_maps_both_sets_by_the_training_moments() {
        let (t, r) = standardise(&[vec![1.0, 5.0], vec![3.0, 5.0]], &[vec![5.0, 6.0]]);
        assert_eq!(t, vec![vec![-1.0, 0.0], vec![1.0, 0.0]]);
        // Mean 2, deviation 1; a constant feature keeps deviation 1.
        assert_eq!(r, vec![vec![3.0, 1.0]]);
    }
}
