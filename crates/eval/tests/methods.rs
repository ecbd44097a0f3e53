//! The gain choices (random valid, scaled and clamped, constant), the global per-environment
//! optimum and the episode evaluation, on real sampled episodes.

use alphanet::HeadTape;
use eval::OptimumConfig;
use eval::methods::{EpisodeEval, constant_poles, random_poles, run_episode, scaled_poles};
use eval::optimum::{Incumbent, global_optimum};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use trainer::problem::{Problem, problem};
use trainer::sampler::{Episode, Stream, sample_episodes};

fn setup(toml: &str, count: usize) -> (std::sync::Arc<dyn Problem>, Vec<Episode>) {
    let cfg = trainer::Config::from_toml_str(toml).unwrap();
    let eps = sample_episodes(&cfg, 11, Stream::Test, count).unwrap();
    (problem(&cfg).unwrap(), eps)
}

/// The bounds `b_i` of `p` (`m x r`) at the episode's start, sequentially.
fn bounds(problem: &dyn Problem, ep: &Episode, p: &[f64]) -> Vec<f64> {
    let cfg = problem.config();
    let r = cfg.order();
    let mut b = Vec::new();
    for (j, e) in ep.envs.iter().enumerate() {
        let eta0 = problem.eta0(j, e, &ep.x0).unwrap();
        for i in 1..=r {
            b.push(
                ecbf::validity_bound(i, &eta0, &p[j * r..j * r + i - 1], cfg.ecbf().eps).unwrap(),
            );
        }
    }
    b
}

const TWO: &str = "[system]\norder = 2\n[[env.obstacles]]\ncenter_mean = [-0.35, 0.25]\n[[env.obstacles]]\ncenter_mean = [0.35, -0.25]\n";
const MOVING: &str = "[system]\norder = 2\n[task]\nstart_low = [-1.2, -0.2, 0.5, -0.5]\nstart_high = [-0.8, 0.2, 2.0, 0.5]\n";

#[test]
fn random_poles_are_valid_and_within_the_width() {
    for toml in [
        "[system]\norder = 2\n",
        "[system]\norder = 4\n",
        TWO,
        MOVING,
    ] {
        let (problem, eps) = setup(toml, 20);
        let r = problem.config().order();
        for (i, ep) in eps.iter().enumerate() {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(i as u64);
            let p = random_poles(&*problem, ep, 5.0, &mut rng).unwrap();
            assert_eq!(p.len(), ep.envs.len() * r);
            for (pi, bi) in p.iter().zip(bounds(&*problem, ep, &p)) {
                assert!(
                    *pi >= bi && *pi < bi + 5.0,
                    "p {pi} outside [{bi}, {bi} + 5)"
                );
            }
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(i as u64);
            assert_eq!(random_poles(&*problem, ep, 5.0, &mut rng).unwrap(), p);
        }
    }
}

#[test]
fn moving_starts_make_the_bounds_bind() {
    let (problem, eps) = setup(MOVING, 20);
    let bound_above_eps = eps
        .iter()
        .filter(|ep| bounds(&*problem, ep, &[10.0, 10.0])[0] > 0.1 + 1e-9)
        .count();
    assert!(
        bound_above_eps >= 5,
        "only {bound_above_eps} of 20 moving starts have b_1 > eps"
    );
}

#[test]
fn scaled_and_constant_poles_clamp_to_the_bounds_and_count() {
    let (problem, eps) = setup("[system]\norder = 4\n", 5);
    let mut tape = HeadTape::new(4).unwrap();
    let ep = &eps[0];
    let p = [2.0, 3.0, 4.0, 5.0];
    // At rest every bound is eps = 0.1: scale 0.5 keeps all four, scale 0.01 clamps all.
    let (half, k) = scaled_poles(&*problem, ep, &p, 0.5, &mut tape).unwrap();
    assert_eq!((half, k), (vec![1.0, 1.5, 2.0, 2.5], 0));
    let (tiny, k) = scaled_poles(&*problem, ep, &p, 0.01, &mut tape).unwrap();
    assert_eq!(k, 4);
    for (t, b) in tiny.iter().zip(bounds(&*problem, ep, &tiny)) {
        assert_eq!(*t, b);
    }
    let (mixed, k) = scaled_poles(&*problem, ep, &[0.15, 3.0, 0.1, 5.0], 0.5, &mut tape).unwrap();
    assert_eq!(k, 2);
    assert_eq!(mixed, vec![0.1, 1.5, 0.1, 2.5]);
    assert_eq!(
        constant_poles(&*problem, ep, &[0.05, 7.0, 1.0, 2.0], &mut tape).unwrap(),
        vec![0.1, 7.0, 1.0, 2.0]
    );
    let (two, eps2) = setup(TWO, 2);
    assert_eq!(
        constant_poles(&*two, &eps2[0], &[3.0, 4.0], &mut HeadTape::new(2).unwrap()).unwrap(),
        vec![3.0, 4.0, 3.0, 4.0]
    );
}

#[test]
fn run_episode_reports_the_hard_qp_test_loss_and_audit() {
    let (problem, eps) = setup("[system]\norder = 2\n", 3);
    let cfg = problem.config();
    let mut rollout = problem.rollout().unwrap();
    let ev = run_episode(&*problem, &mut *rollout, &eps[0], &[3.0, 3.0]).unwrap();
    assert_eq!(ev.slack_cost, 0.0);
    assert_eq!(ev.infeasible_steps, 0);
    assert_eq!(ev.loss, ev.state_cost);
    assert!(ev.min_h >= 0.0, "min h {}", ev.min_h);
    assert!(ev.filter_effort >= 0.0);
    let tr = rollout.trajectory();
    let goal = cfg.x_goal();
    let sum: f64 = tr
        .states
        .chunks_exact(tr.n)
        .map(|x| {
            x.iter()
                .zip(&goal)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
        })
        .sum();
    let w = cfg.dt() / cfg.task().dt_ref;
    assert!((ev.loss - w * sum).abs() <= 1e-9 * ev.loss);
    let last = &tr.states[tr.states.len() - tr.n..];
    let d = ((last[0] - 1.0).powi(2) + last[1].powi(2)).sqrt();
    assert_eq!(ev.final_distance, d);
    assert_eq!(ev.deadlocked(), d > 0.5);
}

#[test]
fn the_optimum_improves_a_poor_start_and_never_loses_to_its_incumbents() {
    for toml in ["[system]\norder = 2\n", TWO] {
        let (problem, eps) = setup(toml, 6);
        let m = eps[0].envs.len();
        let mut rollout = problem.rollout().unwrap();
        let settings = OptimumConfig {
            grid_points: 6,
            refine_starts: 1,
            iterations: 20,
            patience: 0,
            ..OptimumConfig::default()
        };
        let mut improved = 0;
        for ep in &eps {
            let poor: EpisodeEval =
                run_episode(&*problem, &mut *rollout, ep, &vec![0.3; 2 * m]).unwrap();
            let other: EpisodeEval =
                run_episode(&*problem, &mut *rollout, ep, &vec![40.0; 2 * m]).unwrap();
            let inc = [
                Incumbent {
                    name: "ours",
                    eval: &poor,
                },
                Incumbent {
                    name: "constant",
                    eval: &other,
                },
            ];
            let out = global_optimum(&*problem, &mut *rollout, ep, &inc, &settings).unwrap();
            assert!(out.eval.loss <= poor.loss.min(other.loss));
            let grid = if m == 1 { 6 } else { 36 };
            assert!(out.evaluations >= grid, "{} rollouts", out.evaluations);
            let again = run_episode(&*problem, &mut *rollout, ep, &out.eval.p).unwrap();
            assert_eq!(again.loss, out.eval.loss);
            for (p, b) in out.eval.p.iter().zip(bounds(&*problem, ep, &out.eval.p)) {
                assert!(*p >= b);
            }
            improved += usize::from(out.eval.loss < poor.loss.min(other.loss));
            assert!(out.eval.min_h >= 0.0);
        }
        assert!(
            improved >= 4,
            "the search improved only {improved} of 6 episodes"
        );
    }
}
