//! Thread-count determinism (rapier's rule, DESIGN 2.7 / issue 4): training in a 1-thread
//! and in a 2-thread rayon pool gives bit-identical networks, optimiser states and logs,
//! because episodes are drawn from per-episode generators and reduced in episode order.

mod common;

use trainer::rollout::{Plant, QpKind};
use trainer::train::{TrainState, batch_loss_grad, iteration_episodes, train};

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

#[test]
fn training_is_bit_identical_for_one_and_two_threads() {
    let cfg = common::config("double_integrator.toml")
        .with(|r| {
            r.train.iterations = 4;
            r.train.envs = 8;
        })
        .unwrap();
    let run = |threads: usize| {
        pool(threads).install(|| train(&cfg, TrainState::new(&cfg).unwrap(), None, |_| {}).unwrap())
    };
    let (one, log_one) = run(1);
    let (two, log_two) = run(2);
    assert_eq!(one.iteration, 4);
    // The model bytes as they would be written to model.json.
    let bytes_one = serde_json::to_string(one.net.mlp()).unwrap();
    let bytes_two = serde_json::to_string(two.net.mlp()).unwrap();
    assert!(
        bytes_one == bytes_two,
        "model.json differs between 1 and 2 threads"
    );
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(one.net.params()), bits(two.net.params()));
    assert_eq!(bits(one.adam.first_moment()), bits(two.adam.first_moment()));
    assert_eq!(
        bits(one.adam.second_moment()),
        bits(two.adam.second_moment())
    );
    assert_eq!(log_one, log_two);
    // Training did move the network (the comparison is not between two untouched nets).
    let fresh = TrainState::new(&cfg).unwrap();
    assert_ne!(bits(fresh.net.params()), bits(one.net.params()));
}

/// The batch gradient itself, on the two-obstacle config (two network evaluations per
/// episode), for 1, 2 and 3 threads.
#[test]
fn batch_gradient_is_bit_identical_across_thread_counts() {
    let cfg = common::config("multiple_obstacles.toml")
        .with(|r| r.train.envs = 7)
        .unwrap();
    let plant = Plant::new(&cfg).unwrap();
    let state = TrainState::new(&cfg).unwrap();
    let episodes = iteration_episodes(&cfg, 2).unwrap();
    let grads: Vec<_> = [1, 2, 3]
        .iter()
        .map(|&t| {
            pool(t)
                .install(|| batch_loss_grad(&plant, &state.net, &episodes, QpKind::Slack).unwrap())
        })
        .collect();
    assert!(grads[0].grad.iter().any(|g| *g != 0.0));
    for g in &grads[1..] {
        assert_eq!(g.episodes, grads[0].episodes);
        let same = g
            .grad
            .iter()
            .zip(&grads[0].grad)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(same, "batch gradient depends on the thread count");
    }
}
