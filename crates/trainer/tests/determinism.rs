//! Thread-count determinism: training in a 1-thread and in a 2-thread rayon pool gives
//! bit-identical networks, optimiser states and logs, and a batch gradient is the same bits
//! for 1, 2 and 3 threads, for every system, because episodes are drawn from per-episode
//! generators and reduced in episode order. The seed fixes everything; another seed
//! changes it.

mod common;

use trainer::Config;
use trainer::problem::problem;
use trainer::rollout::QpKind;
use trainer::train::{TrainState, iteration_episodes, train};

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

fn assert_same(one: &TrainState, two: &TrainState) {
    assert_eq!(one.iteration, two.iteration);
    // The model bytes as they would be written to model.json.
    let bytes_one = serde_json::to_string(&one.net).unwrap();
    let bytes_two = serde_json::to_string(&two.net).unwrap();
    assert!(
        bytes_one == bytes_two,
        "model.json differs between 1 and 2 threads"
    );
    assert_eq!(
        common::bits(one.net.params()),
        common::bits(two.net.params())
    );
    assert_eq!(
        common::bits(one.adam.first_moment()),
        common::bits(two.adam.first_moment())
    );
    assert_eq!(
        common::bits(one.adam.second_moment()),
        common::bits(two.adam.second_moment())
    );
}

#[test]
fn training_is_bit_identical_for_one_and_two_threads() {
    for cfg in [
        common::config("double_integrator.toml"),
        common::toml(common::UNICYCLE),
        common::toml(common::MOVING_DI),
    ] {
        let cfg = cfg
            .with(|r| {
                r.train.iterations = 3;
                r.train.envs = 8;
                r.task.horizon = 4.0;
            })
            .unwrap();
        let run = |threads: usize| {
            pool(threads)
                .install(|| train(&cfg, TrainState::new(&cfg).unwrap(), None, |_| {}).unwrap())
        };
        let (one, log_one) = run(1);
        let (two, log_two) = run(2);
        assert_eq!(one.iteration, 3);
        assert_same(&one, &two);
        assert_eq!(log_one, log_two);
        // Training did move the network (the comparison is not between two untouched nets).
        let fresh = TrainState::new(&cfg).unwrap();
        assert_ne!(
            common::bits(fresh.net.params()),
            common::bits(one.net.params())
        );
    }
}

/// The batch gradient itself, for 1, 2 and 3 threads: two obstacles (two network
/// evaluations per episode), the 3D double integrator, the drag point mass, in both QP
/// modes.
#[test]
fn batch_gradient_is_bit_identical_across_thread_counts() {
    let short = |c: Config| {
        c.with(|r| {
            r.train.envs = 7;
            r.task.horizon = 4.0;
        })
        .unwrap()
    };
    for cfg in [
        short(common::config("multiple_obstacles.toml")),
        short(common::toml(common::DI3D_ELLIPSOID)),
        short(common::toml(common::DRAG)),
    ] {
        let problem = problem(&cfg).unwrap();
        let state = TrainState::new(&cfg).unwrap();
        let episodes = iteration_episodes(&cfg, 2).unwrap();
        for kind in [QpKind::Slack, QpKind::Hard] {
            let grads: Vec<_> = [1, 2, 3]
                .iter()
                .map(|&t| {
                    pool(t).install(|| {
                        problem
                            .batch_loss_grad(&state.net, &episodes, kind)
                            .unwrap()
                    })
                })
                .collect();
            assert!(grads[0].grad.iter().any(|g| *g != 0.0));
            assert_eq!(grads[0].episodes.len(), 7);
            for g in &grads[1..] {
                assert_eq!(g.episodes, grads[0].episodes);
                assert_eq!(
                    common::bits(&g.grad),
                    common::bits(&grads[0].grad),
                    "batch gradient depends on the thread count"
                );
            }
        }
    }
}

/// The batch gradient is the mean of the episodes' gradients, summed in episode order:
/// a batch of one episode is that episode's gradient, and the batch's per-episode losses
/// are the single-episode losses.
#[test]
fn batch_is_the_mean_of_its_episodes() {
    let cfg = common::config("double_integrator.toml")
        .with(|r| {
            r.train.envs = 3;
            r.task.horizon = 4.0;
        })
        .unwrap();
    let problem = problem(&cfg).unwrap();
    let state = TrainState::new(&cfg).unwrap();
    let episodes = iteration_episodes(&cfg, 0).unwrap();
    let batch = problem
        .batch_loss_grad(&state.net, &episodes, QpKind::Slack)
        .unwrap();
    let mut sum = vec![0.0; state.net.num_params()];
    for (i, ep) in episodes.iter().enumerate() {
        let one = problem
            .batch_loss_grad(&state.net, std::slice::from_ref(ep), QpKind::Slack)
            .unwrap();
        assert_eq!(one.episodes[0], batch.episodes[i]);
        let mut ws: Vec<_> = (0..1).map(|_| state.net.workspace()).collect();
        let mut g = vec![0.0; state.net.num_params()];
        let out = trainer::train::episode_loss_grad(
            &*problem,
            &state.net,
            ep,
            QpKind::Slack,
            &mut ws,
            Some(&mut g),
        )
        .unwrap();
        assert_eq!(out, batch.episodes[i].outcome);
        for (s, (a, b)) in sum.iter_mut().zip(g.iter().zip(&one.grad)) {
            assert!((a - b).abs() <= 1e-12 * (1.0 + a.abs()), "{a} vs {b}");
            *s += a;
        }
    }
    for (s, b) in sum.iter().zip(&batch.grad) {
        assert!(
            (s / 3.0 - b).abs() <= 1e-12 * (1.0 + b.abs()),
            "{} vs {b}",
            s / 3.0
        );
    }
}

#[test]
fn the_seed_fixes_the_run_and_another_seed_changes_it() {
    let cfg = common::config("double_integrator.toml")
        .with(|r| {
            r.train.iterations = 2;
            r.train.envs = 4;
            r.task.horizon = 2.0;
        })
        .unwrap();
    let run = |c: &Config| train(c, TrainState::new(c).unwrap(), None, |_| {}).unwrap();
    let (a, log_a) = run(&cfg);
    let (b, log_b) = run(&cfg);
    assert_same(&a, &b);
    assert_eq!(log_a, log_b);
    let other = cfg.with(|r| r.train.seed = 1).unwrap();
    let (c, log_c) = run(&other);
    assert_ne!(common::bits(a.net.params()), common::bits(c.net.params()));
    assert_ne!(
        log_a[0].loss, log_c[0].loss,
        "another seed draws other episodes"
    );
}
