//! Algorithm 1 learns: a few Adam steps lower the mean loss on a fixed held-out batch of
//! episodes (the same episodes before and after, drawn from the test stream, disjoint from
//! the training draws), on the double integrator and with moving starts.

mod common;

use trainer::Config;
use trainer::problem::problem;
use trainer::rollout::QpKind;
use trainer::sampler::{Stream, sample_episodes};
use trainer::train::{TrainState, train};

/// Held-out mean loss before and after `iterations` of training; asserts one report per
/// iteration with finite values.
fn before_after(cfg: &Config) -> (f64, f64) {
    let problem = problem(cfg).unwrap();
    let held_out = sample_episodes(cfg, cfg.eval().seed, Stream::Test, 16).unwrap();
    let mean_loss = |state: &TrainState| {
        let batch = problem
            .batch_loss_grad(&state.net, &held_out, QpKind::Slack)
            .unwrap();
        batch.episodes.iter().map(|e| e.outcome.loss).sum::<f64>() / held_out.len() as f64
    };
    let before_state = TrainState::new(cfg).unwrap();
    let before = mean_loss(&before_state);
    let (after_state, reports) = train(cfg, before_state, None, |_| {}).unwrap();
    let after = mean_loss(&after_state);
    eprintln!(
        "held-out mean loss {before} -> {after}; training losses {:?}",
        reports.iter().map(|r| r.loss).collect::<Vec<_>>()
    );
    assert_eq!(reports.len(), cfg.train().iterations);
    assert_eq!(after_state.iteration, cfg.train().iterations);
    for (k, r) in reports.iter().enumerate() {
        assert_eq!(r.iteration, k);
        assert!(
            r.loss.is_finite() && r.grad_norm.is_finite() && r.grad_norm > 0.0,
            "{r:?}"
        );
        assert!(r.p_min >= cfg.ecbf().eps && r.p_min <= r.p_max, "{r:?}");
        assert!(
            (r.loss - r.state_cost - r.slack_cost).abs() <= 1e-9 * r.loss,
            "{r:?}"
        );
    }
    (before, after)
}

#[test]
fn fifteen_iterations_lower_the_held_out_loss() {
    let cfg = common::config("double_integrator.toml")
        .with(|r| {
            r.train.iterations = 15;
            r.train.envs = 10;
        })
        .unwrap();
    let (before, after) = before_after(&cfg);
    // Observed on the old trainer: about -34 %; a 10 % margin keeps the test meaningful.
    assert!(
        after < 0.9 * before,
        "held-out loss did not decrease by 10 %: {before} -> {after}"
    );
}

#[test]
fn training_with_moving_starts_lowers_the_held_out_loss() {
    let cfg = common::toml(common::MOVING_DI)
        .with(|r| {
            r.train.iterations = 15;
            r.train.envs = 10;
        })
        .unwrap();
    let (before, after) = before_after(&cfg);
    assert!(
        after < before,
        "held-out loss did not decrease: {before} -> {after}"
    );
}
