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

/// Gradient-norm clipping: inactive when every batch gradient is below the threshold (the
/// run is bit-identical to an unclipped one), active below the smallest norm (a different
/// run, with the same pre-clip norm reported at iteration 0).
#[test]
fn clip_norm_clips_only_above_the_threshold() {
    let base = common::config("double_integrator.toml")
        .with(|r| {
            r.train.iterations = 4;
            r.train.envs = 4;
        })
        .unwrap();
    let run = |cfg: &Config| train(cfg, TrainState::new(cfg).unwrap(), None, |_| {}).unwrap();
    let (plain, reports) = run(&base);
    let largest = reports.iter().map(|r| r.grad_norm).fold(0.0, f64::max);
    let smallest = reports
        .iter()
        .map(|r| r.grad_norm)
        .fold(f64::INFINITY, f64::min);
    let loose = base
        .clone()
        .with(|r| r.train.clip_norm = Some(2.0 * largest))
        .unwrap();
    let (same, same_reports) = run(&loose);
    assert_eq!(same.net.params(), plain.net.params());
    assert_eq!(same_reports, reports);
    let tight = base
        .with(|r| r.train.clip_norm = Some(0.1 * smallest))
        .unwrap();
    let (clipped, clipped_reports) = run(&tight);
    assert_ne!(clipped.net.params(), plain.net.params());
    assert_eq!(clipped_reports[0], reports[0]);
    assert_ne!(clipped_reports[3].loss, reports[3].loss);
}

#[test]
fn clipped_scales_to_the_threshold_exactly() {
    use trainer::train::clipped;
    assert_eq!(clipped(vec![6.0, -8.0], 10.0, Some(5.0)), [3.0, -4.0]);
    assert_eq!(clipped(vec![3.0, -4.0], 5.0, Some(5.0)), [3.0, -4.0]);
    assert_eq!(clipped(vec![3.0, -4.0], 5.0, Some(10.0)), [3.0, -4.0]);
    assert_eq!(clipped(vec![3.0, -4.0], 5.0, None), [3.0, -4.0]);
}

/// A fresh net whose every output sits below its validity bound (here: the eight-unit net
/// of seed 0, whose outputs are all below `eps = 0.1` at rest starts) gets an exactly zero
/// gradient through the head `p = max(o, b)`; training refuses it at iteration 0, naming
/// the settings that start elsewhere, instead of returning the net unchanged. The same
/// settings with a wider net train.
#[test]
fn a_fresh_net_without_a_gradient_is_refused() {
    let dead = common::config("double_integrator.toml")
        .with(|r| {
            r.net.hidden = vec![8];
            r.train.iterations = 3;
            r.train.envs = 4;
        })
        .unwrap();
    let err = train(&dead, TrainState::new(&dead).unwrap(), None, |_| {}).unwrap_err();
    assert!(
        matches!(err, trainer::Error::NoGradient { p_min, p_max } if p_min == 0.1 && p_max == 0.1),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.starts_with("iteration 0: the batch gradient is exactly zero (poles in [0.1, 0.1])"),
        "{msg}"
    );
    for field in ["net.hidden", "net.init_scale", "train.seed"] {
        assert!(msg.contains(field), "{msg}");
    }
    let wide = dead.with(|r| r.net.hidden = vec![32]).unwrap();
    let (_, reports) = train(&wide, TrainState::new(&wide).unwrap(), None, |_| {}).unwrap();
    assert!(reports[0].grad_norm > 0.0, "{:?}", reports[0]);
}
