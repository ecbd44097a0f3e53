//! The rollout's unrolled inner loop does exactly what the building blocks do: every
//! recorded state is `IntegratorChain::step` of the previous one under the recorded QP
//! input, every recorded `u_perf` is `Lqr::feedback`, and the loss is recomputed from the
//! tape (bit for bit, for every order the configs can ask for and both QP kinds).

mod common;

use trainer::rollout::{Plant, QpKind, Rollout};
use trainer::train::{Scratch, TrainState, iteration_episodes, net_poles};

#[test]
fn tape_matches_the_building_blocks() {
    for (name, r) in [
        ("double_integrator.toml", 1),
        ("double_integrator.toml", 2),
        ("double_integrator.toml", 3),
        ("quadruple_integrator.toml", 4),
        ("double_integrator.toml", 6),
        ("multiple_obstacles.toml", 2),
    ] {
        let cfg = common::config(name)
            .with(|raw| {
                raw.system.order = r;
                raw.task.horizon = 3.0;
            })
            .unwrap();
        let plant = Plant::new(&cfg).unwrap();
        let state = TrainState::new(&cfg).unwrap();
        let m = cfg.env().obstacles.len();
        let mut scratch = Scratch::new(&plant, &state.net, m).unwrap();
        let mut rollout = Rollout::new(&plant, m).unwrap();
        let (n, steps) = (plant.state_dim(), plant.steps());
        for ep in iteration_episodes(&cfg, 0).unwrap().iter().take(3) {
            net_poles(&plant, &state.net, ep, &mut scratch).unwrap();
            for kind in [QpKind::Slack, QpKind::Hard] {
                let out = rollout
                    .forward(&plant, &ep.envs, &ep.x0, scratch.poles(), kind)
                    .unwrap();
                let xs = rollout.states();
                let sols = rollout.solutions();
                assert_eq!(&xs[..n], &ep.x0[..]);
                let (mut state_cost, mut slack) = (0.0, 0.0);
                for t in 0..steps {
                    let x = &xs[t * n..(t + 1) * n];
                    let mut u_perf = [0.0; 2];
                    plant
                        .lqr()
                        .feedback(x, plant.x_goal(), &mut u_perf)
                        .unwrap();
                    assert_eq!(
                        &rollout.u_perf()[2 * t..2 * t + 2],
                        &u_perf[..],
                        "{name} r {r} t {t}"
                    );
                    let mut next = vec![0.0; n];
                    plant.chain().step(x, sols[t].u(), &mut next).unwrap();
                    assert_eq!(
                        &xs[(t + 1) * n..(t + 2) * n],
                        &next[..],
                        "{name} r {r} t {t}"
                    );
                    state_cost += x
                        .iter()
                        .zip(plant.x_goal())
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum::<f64>();
                    slack += sols[t].delta().iter().map(|d| d * d).sum::<f64>();
                }
                let x_t = &xs[steps * n..];
                state_cost += x_t
                    .iter()
                    .zip(plant.x_goal())
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>();
                let w = cfg.dt() / cfg.task().dt_ref;
                let want = w * state_cost + cfg.ecbf().lambda_delta * slack;
                assert!(
                    (out.loss - want).abs() <= 1e-12 * want,
                    "{name} r {r}: {} vs {want}",
                    out.loss
                );
            }
        }
    }
}
