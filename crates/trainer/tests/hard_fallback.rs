//! Test-time (hard) QP with two obstacles (DESIGN 2.5): when the two ECBF rows cannot both
//! hold, the step falls back to the slack QP, is counted in `infeasible_steps`, and the
//! episode neither fails nor returns non-finite values.

mod common;

use diffqp::Mode;
use trainer::rollout::{Plant, QpKind, Rollout};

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
    let plant = Plant::new(&cfg).unwrap();
    let envs = [[0.35, 0.0, 16.0, 16.0, 0.0], [-0.35, 0.0, 16.0, 16.0, 0.0]];
    let x0 = [0.0, 0.0, 2.0, 0.0];
    let mut p = Vec::new();
    for e in &envs {
        let eta0 = plant.eta0(e, &x0).unwrap();
        let (pj, _) = ecbf::sequential_poles(&eta0[..2], plant.eps(), |_, b| b).unwrap();
        p.extend_from_slice(&pj[..2]);
    }
    let mut rollout = Rollout::new(&plant, 2).unwrap();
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
    assert!(
        sols[0].delta().iter().any(|&d| d > 0.0),
        "step 0: {:?}",
        sols[0]
    );
    assert!(out.slack_cost > 0.0 && out.loss.is_finite());
    assert!(rollout.states().iter().all(|v| v.is_finite()));
    // The backward runs through the mixed hard / slack tape.
    let (mut p_bar, mut x0_bar) = ([0.0; 4], [0.0; 4]);
    rollout.backward(&plant, &mut p_bar, &mut x0_bar).unwrap();
    assert!(p_bar.iter().chain(&x0_bar).all(|v| v.is_finite()));
    // Training mode (slack everywhere) never counts infeasible steps.
    let slack = rollout
        .forward(&plant, &envs, &x0, &p, QpKind::Slack)
        .unwrap();
    assert_eq!(slack.infeasible_steps, 0);
}

/// A single obstacle with valid poles never needs the fallback (the theorem of DESIGN 2.3:
/// one ECBF row with `a != 0` is always feasible).
#[test]
fn one_obstacle_needs_no_fallback() {
    let cfg = common::config("double_integrator.toml");
    let plant = Plant::new(&cfg).unwrap();
    let episodes = trainer::train::iteration_episodes(&cfg, 0).unwrap();
    let mut rollout = Rollout::new(&plant, 1).unwrap();
    for ep in &episodes {
        let eta0 = plant.eta0(&ep.envs[0], &ep.x0).unwrap();
        let (p, _) = ecbf::sequential_poles(&eta0[..2], plant.eps(), |_, b| b).unwrap();
        let out = rollout
            .forward(&plant, &ep.envs, &ep.x0, &p[..2], QpKind::Hard)
            .unwrap();
        assert_eq!(out.infeasible_steps, 0, "{ep:?}");
    }
}
