//! Test-time (hard) QP with two obstacles: when the two ECBF rows cannot both hold, the
//! step falls back to the slack QP, is counted in `infeasible_steps`, and the episode
//! neither fails nor returns non-finite values; with one obstacle and valid poles the
//! fallback is never needed.

mod common;

use diffqp::Mode;
use trainer::Config;
use trainer::problem::problem;
use trainer::rollout::{QpKind, Rollout};
use trainer::sampler::Episode;
use trainer::train::{TrainState, iteration_episodes};

/// The robot sits in the 0.2-wide gap between two discs of radius 0.25 centred at
/// `(-0.35, 0)` and `(0.35, 0)` and rushes towards the right one at speed 2. The rows of the
/// two barriers have opposite directions `a_A = -a_B` (the position lies on the segment
/// between the centres), so the hard QP is feasible only if `b_A / |a_A| + b_B / |a_B| >= 0`.
/// With each obstacle's poles at its own validity bounds, the right obstacle's large
/// `k_1 h'` term (approaching fast) outweighs everything else: the rows pinch.
#[test]
fn pinched_between_two_obstacles_falls_back_and_counts() {
    let cfg = common::config("multiple_obstacles.toml")
        .with(|r| r.task.horizon = 1.0)
        .unwrap();
    let plant = common::plants::chain::<4, 2>(&cfg);
    let envs = vec![
        vec![0.35, 0.0, 16.0, 16.0, 0.0],
        vec![-0.35, 0.0, 16.0, 16.0, 0.0],
    ];
    let x0 = [0.0, 0.0, 2.0, 0.0];
    let mut p = Vec::new();
    for (j, e) in envs.iter().enumerate() {
        let eta0 = plant.eta0(j, e, &x0).unwrap();
        let (pj, _) = ecbf::sequential_poles(eta0.eta(), plant.eps(), |_, b| b).unwrap();
        p.extend_from_slice(&pj[..2]);
    }
    let mut rollout = Rollout::new(&plant).unwrap();
    let out = rollout
        .forward(&plant, &envs, &x0, &p, QpKind::Hard)
        .unwrap();
    eprintln!("{out:?}, poles {p:?}");
    assert!(
        out.infeasible_steps > 0,
        "the pinch did not make the hard QP infeasible: {out:?}"
    );
    // The fallback steps are exactly the ones solved in slack mode, with a positive slack.
    let sols = rollout.solutions();
    let slack_steps = sols
        .iter()
        .filter(|s| matches!(s.mode(), Mode::Slack(_)))
        .count();
    assert_eq!(slack_steps, out.infeasible_steps);
    assert!(sols[0].delta().any(|d| d > 0.0), "step 0: {:?}", sols[0]);
    assert!(matches!(sols[0].mode(), Mode::Slack(z) if z == cfg.ecbf().zeta));
    assert!(out.slack_cost > 0.0 && out.loss.is_finite());
    assert!(rollout.states().iter().flatten().all(|v| v.is_finite()));
    // The backward runs through the mixed hard / slack tape.
    let (mut p_bar, mut x0_bar) = ([0.0; 4], [0.0; 4]);
    rollout.backward(&plant, &mut p_bar, &mut x0_bar).unwrap();
    assert!(p_bar.iter().chain(&x0_bar).all(|v| v.is_finite()));
    // The dyn layer counts the same.
    let problem = problem(&cfg).unwrap();
    let mut dynr = problem.rollout().unwrap();
    let ep = Episode {
        envs: envs.clone(),
        x0: x0.to_vec(),
    };
    assert_eq!(dynr.forward(&ep, &p, QpKind::Hard).unwrap(), out);
    // Training mode (slack everywhere) never counts infeasible steps.
    let slack = rollout
        .forward(&plant, &envs, &x0, &p, QpKind::Slack)
        .unwrap();
    assert_eq!(slack.infeasible_steps, 0);
    assert!(
        rollout
            .solutions()
            .iter()
            .all(|s| matches!(s.mode(), Mode::Slack(_)))
    );
}

/// Counts hard-QP fallbacks over the first training episodes of `cfg` with poles on their
/// bounds (the most aggressive valid choice) and with the fresh net's poles.
fn fallbacks(cfg: &Config) -> usize {
    let problem = problem(cfg).unwrap();
    let state = TrainState::new(cfg).unwrap();
    let mut rollout = problem.rollout().unwrap();
    let r = cfg.order();
    let mut infeasible = 0;
    for ep in iteration_episodes(cfg, 0).unwrap().iter().take(10) {
        let eta0 = problem.eta0(0, &ep.envs[0], &ep.x0).unwrap();
        let (p, _) = ecbf::sequential_poles(&eta0, cfg.ecbf().eps, |_, b| b).unwrap();
        for p in [p[..r].to_vec(), common::poles(&*problem, &state.net, ep)] {
            let out = rollout.forward(ep, &p, QpKind::Hard).unwrap();
            assert_eq!(out.slack_cost, 0.0, "{ep:?}");
            infeasible += out.infeasible_steps;
        }
    }
    infeasible
}

/// A single obstacle with valid poles never needs the fallback (one ECBF row with
/// `a != 0` is always feasible), for every system.
#[test]
fn one_obstacle_needs_no_fallback() {
    let short = |c: Config| c.with(|r| r.task.horizon = 4.0).unwrap();
    for cfg in [
        short(common::config("double_integrator.toml")),
        short(common::config("quadruple_integrator.toml")),
        short(common::toml(common::MOVING_DI)),
        short(common::toml(common::DI3D_SPHERE)),
        short(common::toml(common::UNICYCLE)),
        short(common::toml(common::DRAG)),
    ] {
        assert_eq!(fallbacks(&cfg), 0, "{:?}", cfg.system());
    }
}
