//! How good is the global per-environment optimum? Compares, on a sample of test episodes,
//! the search Table I uses (a grid of equal poles per obstacle, then local refinement) with
//! an independent, much larger search: a dense log-spaced grid over every pole of every
//! obstacle separately (`DENSE^(r m)` rollouts), whose best points are then refined the
//! same way.
//!
//! `cargo run --release -p eval --example search_vs_grid -- [SCENARIO] [EPISODES] [DENSE]`
//! with SCENARIO `double_integrator` (default) or `multiple_obstacles`.

use eval::OptimumConfig;
use eval::methods::run_episode;
use eval::optimum::{Incumbent, global_optimum};
use trainer::problem::problem;
use trainer::sampler::{Stream, sample_episodes};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let scenario = args.get(1).map_or("double_integrator", String::as_str);
    let episodes: usize = args.get(2).map_or(Ok(10), |s| s.parse())?;
    let dense: usize = args.get(3).map_or(Ok(14), |s| s.parse())?;
    let toml = match scenario {
        "multiple_obstacles" => eval::config::MULTIPLE_OBSTACLES_TOML,
        _ => eval::config::DOUBLE_INTEGRATOR_TOML,
    };
    let cfg = trainer::Config::from_toml_str(toml)?;
    let problem = problem(&cfg)?;
    let problem = &*problem;
    let eps = sample_episodes(&cfg, cfg.eval().seed, Stream::Test, episodes)?;
    let settings = eval::Table1Config::embedded()?.optimum().clone();
    let grid = eval::optimum::log_grid(settings.grid_min, settings.grid_max, dense);
    let r = cfg.order();
    let mut rollout = problem.rollout()?;
    let mut worse = Vec::new();
    println!("episode  table1-search (rollouts)  dense-grid+refine (rollouts)  gap");
    for (i, ep) in eps.iter().enumerate() {
        let m = ep.envs.len();
        let ours = global_optimum(problem, &mut *rollout, ep, &[], &settings)?;
        // The dense grid over every pole separately.
        let dims = r * m;
        let total = dense.pow(dims as u32);
        let mut best: Vec<(f64, Vec<f64>)> = Vec::new();
        let mut tape = alphanet::HeadTape::new(r)?;
        for idx in 0..total {
            let mut rest = idx;
            let o: Vec<f64> = (0..dims)
                .map(|_| {
                    let k = rest % dense;
                    rest /= dense;
                    grid[k]
                })
                .collect();
            let (p, _) = eval::methods::clamp_to_bounds(problem, ep, &o, &mut tape)?;
            let loss = run_episode(problem, &mut *rollout, ep, &p)?.loss;
            best.push((loss, p));
            best.sort_by(|a, b| a.0.total_cmp(&b.0));
            best.truncate(3);
        }
        let mut incumbents = Vec::new();
        let evals: Vec<_> = best
            .iter()
            .map(|(_, p)| run_episode(problem, &mut *rollout, ep, p))
            .collect::<Result<_, _>>()?;
        for e in &evals {
            incumbents.push(Incumbent {
                name: "dense",
                eval: e,
            });
        }
        let refine = OptimumConfig {
            grid_points: 1,
            ratios: vec![1.0],
            refine_starts: 0,
            iterations: 60,
            patience: 10,
            ..settings.clone()
        };
        let dense_best = global_optimum(problem, &mut *rollout, ep, &incumbents, &refine)?;
        let gap = 100.0 * (ours.eval.loss - dense_best.eval.loss) / dense_best.eval.loss;
        worse.push(gap);
        println!(
            "{i:>7}  {:>12.4} ({:>5})  {:>12.4} ({:>8})  {gap:+.3} %   {:.2?} vs {:.2?}",
            ours.eval.loss,
            ours.evaluations,
            dense_best.eval.loss,
            total + dense_best.evaluations,
            ours.eval.p,
            dense_best.eval.p
        );
    }
    let mean = worse.iter().sum::<f64>() / worse.len().max(1) as f64;
    let max = worse.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    println!(
        "{scenario}: mean gap {mean:+.3} %, largest {max:+.3} % (positive: the Table I search is worse)"
    );
    Ok(())
}
