//! The gain choices (random valid, scaled and clamped), the per-environment optimum and the
//! episode evaluation, on real sampled episodes.

use alphanet::HeadTape;
use eval::OptimumConfig;
use eval::methods::{EpisodeEval, random_poles, run_episode, scaled_poles};
use eval::optimum::{RandomStarts, per_env_optimum};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use trainer::rollout::{Plant, Rollout};
use trainer::sampler::{Episode, Stream, sample_episodes};

fn setup(toml: &str, count: usize) -> (trainer::Config, Plant, Vec<Episode>) {
    let cfg = trainer::Config::from_toml_str(toml).unwrap();
    let plant = Plant::new(&cfg).unwrap();
    let eps = sample_episodes(&cfg, 11, Stream::Test, count).unwrap();
    (cfg, plant, eps)
}

/// The bounds `b_i` of `p` (`m x r`) at the episode's start, sequentially.
fn bounds(plant: &Plant, ep: &Episode, p: &[f64]) -> Vec<f64> {
    let r = plant.order();
    let mut b = Vec::new();
    for (j, e) in ep.envs.iter().enumerate() {
        let eta0 = plant.eta0(e, &ep.x0).unwrap();
        for i in 1..=r {
            b.push(
                ecbf::validity_bound(i, &eta0[..r], &p[j * r..j * r + i - 1], plant.eps()).unwrap(),
            );
        }
    }
    b
}

#[test]
fn random_poles_are_valid_and_within_the_width() {
    for toml in [
        "[system]\norder = 2\n",
        "[system]\norder = 4\n",
        "[system]\norder = 2\n[[env.obstacles]]\ncenter_mean = [-0.35, 0.25]\n[[env.obstacles]]\ncenter_mean = [0.35, -0.25]\n",
    ] {
        let (_, plant, eps) = setup(toml, 20);
        for (i, ep) in eps.iter().enumerate() {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(i as u64);
            let p = random_poles(&plant, ep, 5.0, &mut rng).unwrap();
            assert_eq!(p.len(), ep.envs.len() * plant.order());
            for (pi, bi) in p.iter().zip(bounds(&plant, ep, &p)) {
                assert!(
                    *pi >= bi && *pi < bi + 5.0,
                    "p {pi} outside [{bi}, {bi} + 5)"
                );
            }
            // Same generator state, same draw.
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(i as u64);
            assert_eq!(random_poles(&plant, ep, 5.0, &mut rng).unwrap(), p);
        }
    }
}

#[test]
fn scaled_poles_clamp_to_the_bounds_and_count() {
    let (_, plant, eps) = setup("[system]\norder = 4\n", 5);
    let mut tape = HeadTape::new(4).unwrap();
    let ep = &eps[0];
    let p = [2.0, 3.0, 4.0, 5.0];
    // At rest every bound is eps = 0.1: scale 0.5 keeps all four, scale 0.01 clamps all.
    let (half, k) = scaled_poles(&plant, ep, &p, 0.5, &mut tape).unwrap();
    assert_eq!((half, k), (vec![1.0, 1.5, 2.0, 2.5], 0));
    let (tiny, k) = scaled_poles(&plant, ep, &p, 0.01, &mut tape).unwrap();
    assert_eq!(k, 4);
    for (t, b) in tiny.iter().zip(bounds(&plant, ep, &tiny)) {
        assert_eq!(*t, b);
    }
    // Mixed: only the entries scaled below 0.1 are clamped.
    let (mixed, k) = scaled_poles(&plant, ep, &[0.15, 3.0, 0.1, 5.0], 0.5, &mut tape).unwrap();
    assert_eq!(k, 2);
    assert_eq!(mixed, vec![0.1, 1.5, 0.1, 2.5]);
}

#[test]
fn run_episode_reports_the_hard_qp_test_loss_and_audit() {
    let (cfg, plant, eps) = setup("[system]\norder = 2\n", 3);
    let mut rollout = Rollout::new(&plant, 1).unwrap();
    let ev = run_episode(&plant, &mut rollout, &eps[0], &[3.0, 3.0]).unwrap();
    assert_eq!(ev.slack_cost, 0.0);
    assert_eq!(ev.infeasible_steps, 0);
    assert_eq!(ev.loss, ev.state_cost);
    assert!(ev.min_h >= 0.0, "min h {}", ev.min_h);
    assert!(ev.filter_effort >= 0.0);
    // The state cost of the recorded trajectory, recomputed here.
    let n = cfg.state_dim();
    let goal = cfg.x_goal();
    let sum: f64 = rollout
        .states()
        .chunks_exact(n)
        .map(|x| {
            x.iter()
                .zip(&goal)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
        })
        .sum();
    let w = cfg.dt() / cfg.task().dt_ref;
    assert!((ev.loss - w * sum).abs() <= 1e-9 * ev.loss);
}

#[test]
fn the_optimum_improves_a_poor_start_and_never_loses_to_it() {
    let (cfg, plant, eps) = setup("[system]\norder = 2\n", 6);
    let mut rollout = Rollout::new(&plant, 1).unwrap();
    let settings = OptimumConfig {
        starts: 1,
        iterations: 30,
        step_size: 0.3,
        patience: 0,
        tolerance: 0.0,
    };
    let mut improved = 0;
    for (i, ep) in eps.iter().enumerate() {
        // A deliberately poor "Ours": very conservative poles.
        let poor: EpisodeEval = run_episode(&plant, &mut rollout, ep, &[0.3, 0.3]).unwrap();
        let out = per_env_optimum(
            &plant,
            &mut rollout,
            ep,
            &poor,
            &settings,
            RandomStarts {
                seed: cfg.eval().seed,
                index: i as u64,
                width: cfg.eval().random_width,
            },
        )
        .unwrap();
        assert!(out.eval.loss <= poor.loss);
        assert_eq!(out.improved, out.eval.loss < poor.loss);
        // The reported loss is that of the reported poles.
        let again = run_episode(&plant, &mut rollout, ep, &out.eval.p).unwrap();
        assert_eq!(again.loss, out.eval.loss);
        // Every pole stays valid.
        for (p, b) in out.eval.p.iter().zip(bounds(&plant, ep, &out.eval.p)) {
            assert!(*p >= b);
        }
        improved += usize::from(out.improved);
        assert!(out.eval.min_h >= 0.0);
    }
    assert!(
        improved >= 4,
        "BPTT improved only {improved} of 6 poor starts"
    );
}
