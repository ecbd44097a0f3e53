//! Algorithm 1 learns (issue 4): a few Adam steps on the double integrator lower the mean
//! loss on a fixed held-out batch of episodes (the same episodes before and after, drawn
//! from the test stream, disjoint from the training draws).

mod common;

use trainer::rollout::{Plant, QpKind};
use trainer::sampler::{Stream, sample_episodes};
use trainer::train::{TrainState, batch_loss_grad, train};

#[test]
fn fifteen_iterations_lower_the_held_out_loss() {
    let cfg = common::config("double_integrator.toml")
        .with(|r| {
            r.train.iterations = 15;
            r.train.envs = 10;
        })
        .unwrap();
    let plant = Plant::new(&cfg).unwrap();
    let held_out = sample_episodes(&cfg, cfg.eval().seed, Stream::Test, 16).unwrap();
    let mean_loss = |state: &TrainState| {
        let batch = batch_loss_grad(&plant, &state.net, &held_out, QpKind::Slack).unwrap();
        batch.episodes.iter().map(|e| e.outcome.loss).sum::<f64>() / held_out.len() as f64
    };
    let before_state = TrainState::new(&cfg).unwrap();
    let before = mean_loss(&before_state);
    let (after_state, reports) = train(&cfg, before_state, None, |_| {}).unwrap();
    let after = mean_loss(&after_state);
    eprintln!(
        "held-out mean loss {before} -> {after}; training losses {:?}",
        reports.iter().map(|r| r.loss).collect::<Vec<_>>()
    );
    assert_eq!(reports.len(), 15);
    // Observed: about -34 %; a 10 % margin keeps the test meaningful and robust.
    assert!(
        after < 0.9 * before,
        "held-out loss did not decrease by 10 %: {before} -> {after}"
    );
}
