//! The rollout does exactly what its building blocks do: every recorded state is
//! `System::step` of the previous one under the recorded QP input (and, on chains, the
//! exact zero-order hold `Phi x + Gamma u`), every recorded `u_perf` is the controller's,
//! the loss is recomputed from the tape bit for bit, the typed `Rollout` and the dyn layer
//! of `problem(cfg)` agree bit for bit, the continuous-time audit is exact on chains with
//! quadric barriers, and the unicycle drives to its goal when no obstacle is in the way.

mod common;

use dynamics::{Controller, IntegratorChain, System};
use ecbf::{Barrier, RowTape};
use trainer::Config;
use trainer::problem::problem;
use trainer::rollout::{Plant, QpKind, Rollout};
use trainer::sampler::Episode;
use trainer::train::{TrainState, iteration_episodes};

/// The first `count` training episodes of `cfg` with the fresh alpha-net's poles.
fn cases(cfg: &Config, count: usize) -> Vec<(Episode, Vec<f64>)> {
    let problem = problem(cfg).unwrap();
    let state = TrainState::new(cfg).unwrap();
    iteration_episodes(cfg, 0)
        .unwrap()
        .into_iter()
        .take(count)
        .map(|ep| {
            let p = common::poles(&*problem, &state.net, &ep);
            (ep, p)
        })
        .collect()
}

/// States, inputs and loss of the tape against the system, the controller and the loss
/// formula; returns the number of steps with an active row.
fn check_tape<Sys, Ctrl, const N: usize, const M: usize>(
    plant: &Plant<Sys, Ctrl, N, M>,
    cfg: &Config,
    what: &str,
) -> usize
where
    Sys: System<N, M> + Clone,
    Ctrl: Controller<N, M>,
{
    let mut rollout = Rollout::new(plant).unwrap();
    let steps = plant.steps();
    let (w, goal) = (cfg.loss_weights(), cfg.x_goal());
    let mut active_steps = 0;
    for (ep, p) in cases(cfg, 3) {
        for kind in [QpKind::Slack, QpKind::Hard] {
            let out = rollout.forward(plant, &ep.envs, &ep.x0, &p, kind).unwrap();
            let xs = rollout.states();
            let sols = rollout.solutions();
            assert_eq!(
                (xs.len(), sols.len(), rollout.u_perf().len()),
                (steps + 1, steps, steps)
            );
            assert_eq!(xs[0][..], ep.x0[..], "{what}");
            let (mut state_cost, mut slack) = (0.0, 0.0);
            let mut add_state = |x: &[f64; N]| {
                for k in 0..N {
                    let d = x[k] - goal[k];
                    state_cost += d * d * w[k];
                }
            };
            for t in 0..steps {
                let x = &xs[t];
                add_state(x);
                assert_eq!(
                    rollout.u_perf()[t],
                    plant.controller.control(x),
                    "{what} t {t}"
                );
                let mut u = [0.0; M];
                u.copy_from_slice(sols[t].u());
                assert_eq!(xs[t + 1], plant.system.step(x, &u), "{what} t {t}");
                for d in sols[t].delta() {
                    slack += d * d;
                }
                if kind == QpKind::Hard && out.infeasible_steps == 0 {
                    assert!(
                        sols[t].delta().all(|d| d == 0.0),
                        "{what} t {t}: hard QP with slack"
                    );
                }
                active_steps += usize::from(!sols[t].active().is_empty());
            }
            add_state(&xs[steps]);
            let want_state = cfg.dt() / cfg.task().dt_ref * state_cost;
            let want_slack = cfg.ecbf().lambda_delta * slack;
            assert_eq!(out.state_cost, want_state, "{what}");
            assert_eq!(out.slack_cost, want_slack, "{what}");
            assert_eq!(out.loss, want_state + want_slack, "{what}");
            if kind == QpKind::Slack {
                assert_eq!(out.infeasible_steps, 0, "{what}");
            }
        }
    }
    active_steps
}

/// The chain's step is the exact zero-order hold `x+ = Phi x + Gamma u`.
fn check_zoh<const N: usize, const D: usize>(cfg: &Config) {
    let plant = common::plants::chain::<N, D>(cfg);
    let sys = IntegratorChain::<N, D>::new(cfg.dt()).unwrap();
    let (phi, gamma) = (sys.phi_matrix(), sys.gamma_matrix());
    let mut rollout = Rollout::new(&plant).unwrap();
    let (ep, p) = cases(cfg, 1).remove(0);
    rollout
        .forward(&plant, &ep.envs, &ep.x0, &p, QpKind::Slack)
        .unwrap();
    for (t, pair) in rollout.states().windows(2).enumerate() {
        let u = rollout.solutions()[t].u();
        for i in 0..N {
            let want: f64 = (0..N).map(|j| phi[i * N + j] * pair[0][j]).sum::<f64>()
                + (0..D).map(|a| gamma[i * D + a] * u[a]).sum::<f64>();
            assert!(
                (pair[1][i] - want).abs() <= 1e-13 * (1.0 + want.abs()),
                "t {t} x[{i}]: {} vs {want}",
                pair[1][i]
            );
        }
    }
}

#[test]
fn tape_matches_the_building_blocks() {
    let order = |r: usize| {
        common::config("double_integrator.toml")
            .with(|raw| {
                raw.system.order = Some(r);
                raw.task.horizon = 3.0;
            })
            .unwrap()
    };
    let short = |cfg: Config| cfg.with(|raw| raw.task.horizon = 3.0).unwrap();
    let mut active = 0;
    active += check_tape(
        &common::plants::chain::<2, 2>(&order(1)),
        &order(1),
        "r = 1",
    );
    active += check_tape(
        &common::plants::chain::<4, 2>(&order(2)),
        &order(2),
        "r = 2",
    );
    active += check_tape(
        &common::plants::chain::<6, 2>(&order(3)),
        &order(3),
        "r = 3",
    );
    active += check_tape(
        &common::plants::chain::<8, 2>(&order(4)),
        &order(4),
        "r = 4",
    );
    active += check_tape(
        &common::plants::chain::<12, 2>(&order(6)),
        &order(6),
        "r = 6",
    );
    let mo = short(common::config("multiple_obstacles.toml"));
    active += check_tape(&common::plants::chain::<4, 2>(&mo), &mo, "two obstacles");
    let di3 = short(common::toml(common::DI3D_ELLIPSOID));
    active += check_tape(&common::plants::chain::<6, 3>(&di3), &di3, "3D ellipsoid");
    let qi3 = short(common::toml(
        &common::DI3D_SPHERE.replace("order = 2", "order = 4"),
    ));
    active += check_tape(
        &common::plants::chain::<12, 3>(&qi3),
        &qi3,
        "3D quadruple, sphere",
    );
    let uni = short(common::toml(common::UNICYCLE));
    active += check_tape(&common::plants::unicycle(&uni), &uni, "unicycle");
    let drag = short(common::toml(common::DRAG));
    active += check_tape(&common::plants::drag::<4, 2>(&drag), &drag, "drag");
    assert!(active > 0, "no step of any case had an active row");

    check_zoh::<4, 2>(&order(2));
    check_zoh::<8, 2>(&order(4));
    check_zoh::<6, 3>(&di3);
}

/// Loss, trajectory and gradients of the typed rollout, for comparison with the dyn layer.
fn typed<Sys, Ctrl, const N: usize, const M: usize>(
    plant: &Plant<Sys, Ctrl, N, M>,
    ep: &Episode,
    p: &[f64],
    kind: QpKind,
) -> (f64, Vec<f64>, Vec<f64>, Vec<f64>)
where
    Sys: System<N, M> + Clone,
    Ctrl: Controller<N, M>,
{
    let mut rollout = Rollout::new(plant).unwrap();
    let out = rollout.forward(plant, &ep.envs, &ep.x0, p, kind).unwrap();
    let (mut p_bar, mut x0_bar) = (vec![0.0; p.len()], vec![0.0; N]);
    rollout.backward(plant, &mut p_bar, &mut x0_bar).unwrap();
    let states = rollout.states().iter().flatten().copied().collect();
    (out.loss, p_bar, x0_bar, states)
}

fn check_typed_vs_dyn<Sys, Ctrl, const N: usize, const M: usize>(
    plant: &Plant<Sys, Ctrl, N, M>,
    cfg: &Config,
) where
    Sys: System<N, M> + Clone,
    Ctrl: Controller<N, M>,
{
    let problem = problem(cfg).unwrap();
    let mut dynr = problem.rollout().unwrap();
    for (ep, p) in cases(cfg, 2) {
        for kind in [QpKind::Slack, QpKind::Hard] {
            let (loss, p_bar, x0_bar, states) = typed(plant, &ep, &p, kind);
            let out = dynr.forward(&ep, &p, kind).unwrap();
            let (mut pb, mut xb) = (vec![0.0; p.len()], vec![0.0; N]);
            dynr.backward(&mut pb, &mut xb).unwrap();
            assert_eq!(out.loss.to_bits(), loss.to_bits());
            assert_eq!(common::bits(&pb), common::bits(&p_bar));
            assert_eq!(common::bits(&xb), common::bits(&x0_bar));
            assert_eq!(dynr.trajectory().states, states);
            assert_eq!(dynr.final_state(), states[states.len() - N..]);
        }
    }
}

/// The benches drive the typed `Rollout` built by `tests/common/plants.rs`: it is the same
/// computation as the dyn layer of `problem(cfg)`, bit for bit.
#[test]
fn typed_plants_agree_with_the_dyn_layer() {
    let short = |cfg: Config| cfg.with(|raw| raw.task.horizon = 2.0).unwrap();
    let di = short(common::config("double_integrator.toml"));
    check_typed_vs_dyn(&common::plants::chain::<4, 2>(&di), &di);
    let qi = short(common::config("quadruple_integrator.toml"));
    check_typed_vs_dyn(&common::plants::chain::<8, 2>(&qi), &qi);
    let mo = short(common::config("multiple_obstacles.toml"));
    check_typed_vs_dyn(&common::plants::chain::<4, 2>(&mo), &mo);
    let di3 = short(common::toml(common::DI3D_ELLIPSOID));
    check_typed_vs_dyn(&common::plants::chain::<6, 3>(&di3), &di3);
    let uni = short(common::toml(common::UNICYCLE));
    check_typed_vs_dyn(&common::plants::unicycle(&uni), &uni);
    let drag = short(common::toml(common::DRAG));
    check_typed_vs_dyn(&common::plants::drag::<4, 2>(&drag), &drag);
}

/// The minimum of `f` on `[lo, hi]` (unimodal there) by golden-section search.
fn golden_min(f: impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..200 {
        let (a, b) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if f(a) < f(b) {
            hi = b;
        } else {
            lo = a;
        }
    }
    f(0.5 * (lo + hi))
}

/// The audit's minimum against a dense grid of `System::state_at` refined by golden-section
/// search: exact (to rounding) on chains with quadric barriers, where `Audit::exact` says
/// so. Returns whether the minimum lies strictly inside a step.
fn check_audit<Sys, Ctrl, const N: usize, const M: usize>(
    plant: &Plant<Sys, Ctrl, N, M>,
    ep: &Episode,
    p: &[f64],
) -> bool
where
    Sys: System<N, M> + Clone,
    Ctrl: Controller<N, M>,
{
    let mut rollout = Rollout::new(plant).unwrap();
    rollout
        .forward(plant, &ep.envs, &ep.x0, p, QpKind::Hard)
        .unwrap();
    let audit = rollout.audit(plant).unwrap();
    assert!(audit.exact, "{audit:?}");
    let dt = plant.system.dt();
    let grid = 400;
    let mut best = (f64::INFINITY, 0, 0, 0.0);
    for (j, bar) in rollout.filter().barriers().iter().enumerate() {
        for t in 0..plant.steps() {
            let x = rollout.states()[t];
            let mut u = [0.0; M];
            u.copy_from_slice(rollout.solutions()[t].u());
            let h = |s: f64| Barrier::<N>::h(bar, &plant.system.state_at(&x, &u, s));
            for k in 0..=grid {
                let s = dt * k as f64 / grid as f64;
                let v = h(s);
                if v < best.0 {
                    best = (v, j, t, s);
                }
            }
        }
    }
    let (grid_min, j, t, s) = best;
    let x = rollout.states()[t];
    let mut u = [0.0; M];
    u.copy_from_slice(rollout.solutions()[t].u());
    let bar = &rollout.filter().barriers()[j];
    let h = |s: f64| Barrier::<N>::h(bar, &plant.system.state_at(&x, &u, s));
    let step = dt / grid as f64;
    let refined = golden_min(h, (s - step).max(0.0), (s + step).min(dt)).min(grid_min);
    assert!(
        (audit.min_h - refined).abs() <= 1e-12 * (1.0 + refined.abs()),
        "audit {} vs refined {refined} (grid {grid_min}) at obstacle {j} step {t}: {audit:?}",
        audit.min_h
    );
    assert_eq!((audit.obstacle, audit.step), (j, t), "{audit:?}");
    assert!(
        audit.time >= t as f64 * dt && audit.time <= (t + 1) as f64 * dt + 1e-12,
        "{audit:?}"
    );
    let inside = audit.time - t as f64 * dt;
    inside > 1e-9 && inside < dt - 1e-9
}

/// On chains with ellipses, ellipsoids and spheres the audit is exact; with the
/// sampled-data row off and large poles the robot approaches fast, so the minimum is also
/// found strictly inside a step, where a sampled audit would miss it.
#[test]
fn audit_min_h_is_exact_on_chains() {
    let fast = |text: &str| {
        common::toml(text)
            .with(|raw| {
                raw.ecbf.sampled_data = false;
                raw.ecbf.h_margin = 0.0;
                raw.task.horizon = 2.0;
            })
            .unwrap()
    };
    let mut interior = 0;
    let di = fast(common::MOVING_DI);
    let di3 = fast(common::DI3D_SPHERE);
    let qi = fast(
        "[system]\norder = 4\n[task]\nstart_low = [-1.2, -0.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]\nstart_high = [-0.8, 0.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n",
    );
    let ell3 = fast(common::DI3D_ELLIPSOID);
    for (ep, p) in cases(&di, 4) {
        let big: Vec<f64> = p.iter().map(|v| v * 20.0).collect();
        interior += usize::from(check_audit(&common::plants::chain::<4, 2>(&di), &ep, &big));
    }
    for (ep, p) in cases(&di3, 2) {
        interior += usize::from(check_audit(&common::plants::chain::<6, 3>(&di3), &ep, &p));
    }
    for (ep, p) in cases(&ell3, 2) {
        interior += usize::from(check_audit(&common::plants::chain::<6, 3>(&ell3), &ep, &p));
    }
    for (ep, p) in cases(&qi, 2) {
        interior += usize::from(check_audit(&common::plants::chain::<8, 2>(&qi), &ep, &p));
    }
    assert!(interior > 0, "no audited minimum lies inside a step");
}

/// Polygons (not quadrics) and the RK4 systems get the sampled estimate, and say so.
#[test]
fn audit_is_marked_inexact_off_chains_and_quadrics() {
    let poly = common::toml(
        "[system]\norder = 2\n[task]\nhorizon = 2.0\n[[env.obstacles]]\nshape = \"polygon\"\nvertices = [-0.2, -0.2, 0.2, -0.2, 0.2, 0.2, -0.2, 0.2]\n",
    );
    let uni = common::toml(common::UNICYCLE)
        .with(|r| r.task.horizon = 2.0)
        .unwrap();
    let drag = common::toml(common::DRAG)
        .with(|r| r.task.horizon = 2.0)
        .unwrap();
    for cfg in [&poly, &uni, &drag] {
        let problem = problem(cfg).unwrap();
        let mut rollout = problem.rollout().unwrap();
        let (ep, p) = cases(cfg, 1).remove(0);
        rollout.forward(&ep, &p, QpKind::Hard).unwrap();
        let audit = rollout.audit().unwrap();
        assert!(!audit.exact, "{audit:?}");
        // The estimate does not lie above the sampled values (up to the difference between
        // the audit's finer sub-stepping and the plant's RK4 step).
        let tr = rollout.trajectory();
        let sampled_min = tr.h.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(
            audit.min_h <= sampled_min + 1e-9,
            "{} > {sampled_min}",
            audit.min_h
        );
    }
}

/// With the only obstacle far away the filter never acts (`u = u_perf` at every step) and
/// the go-to-goal law brings the unicycle to rest at its goal.
#[test]
fn unicycle_reaches_its_goal_without_obstacles() {
    let cfg = common::toml(&format!(
        "{}horizon = 15.0\n[[env.obstacles]]\nshape = \"circle\"\ncenter_mean = [0.0, 50.0]\ncenter_std = 0.0\n",
        common::UNICYCLE
    ));
    let plant = common::plants::unicycle(&cfg);
    let mut rollout = Rollout::new(&plant).unwrap();
    let problem = problem(&cfg).unwrap();
    let state = TrainState::new(&cfg).unwrap();
    for ep in iteration_episodes(&cfg, 0).unwrap().iter().take(5) {
        let p = common::poles(&*problem, &state.net, ep);
        let out = rollout
            .forward(&plant, &ep.envs, &ep.x0, &p, QpKind::Hard)
            .unwrap();
        assert_eq!(out.infeasible_steps, 0);
        assert_eq!(out.slack_cost, 0.0);
        for (t, (s, up)) in rollout.solutions().iter().zip(rollout.u_perf()).enumerate() {
            assert!(s.active().is_empty(), "t {t}");
            assert_eq!(s.u(), up, "t {t}: the filter changed the input");
        }
        let x = rollout.states()[plant.steps()];
        let dist = ((x[0] - 1.0).powi(2) + x[1].powi(2)).sqrt();
        assert!(dist < 1e-2, "final state {x:?} from {:?}", ep.x0);
        assert!(x[3].abs() < 1e-2, "final speed {}", x[3]);
        // The loss is that of the plain closed loop x+ = F(x, k(x)).
        let mut xs = [0.0; 4];
        xs.copy_from_slice(&ep.x0);
        for t in 0..plant.steps() {
            assert_eq!(rollout.states()[t], xs, "t {t}");
            xs = plant.system.step(&xs, &plant.controller.control(&xs));
        }
    }
}

/// The recorded rows hold at the solution of every feasible hard step (the filter's
/// guarantee as the rollout applies it), with the tapes the filter computes.
#[test]
fn hard_steps_satisfy_their_rows() {
    let cfg = common::toml(common::MOVING_DI)
        .with(|r| r.task.horizon = 3.0)
        .unwrap();
    let plant = common::plants::chain::<4, 2>(&cfg);
    let mut rollout = Rollout::new(&plant).unwrap();
    let mut checked = 0;
    for (ep, p) in cases(&cfg, 6) {
        let out = rollout
            .forward(&plant, &ep.envs, &ep.x0, &p, QpKind::Hard)
            .unwrap();
        assert_eq!(out.infeasible_steps, 0);
        for (t, x) in rollout.states()[..plant.steps()].iter().enumerate() {
            let (mut a, mut b) = ([0.0; 2], [0.0; 1]);
            let mut tapes = [RowTape {
                lie: ecbf::Lie::zeros(2).unwrap(),
                sampled: None,
                sampled_active: false,
            }];
            rollout
                .filter()
                .rows_into(x, &mut a, &mut b, &mut tapes)
                .unwrap();
            let u = rollout.solutions()[t].u();
            let slack = a[0] * u[0] + a[1] * u[1] + b[0];
            assert!(
                slack >= -1e-9 * (1.0 + b[0].abs()),
                "t {t}: row {a:?} . {u:?} + {} = {slack}",
                b[0]
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 6 * plant.steps());
}

/// `[system] u_min, u_max` are validated by the config and documented as hard input
/// limits (never softened by the slack): every applied input must lie inside them.
#[test]
fn input_limits_bound_every_applied_input() {
    let cfg = common::toml(
        "[system]\norder = 2\nu_min = [-0.5, -0.25]\nu_max = [0.5, 0.25]\n[task]\nhorizon = 2.0\n",
    );
    let problem = problem(&cfg).unwrap();
    let mut rollout = problem.rollout().unwrap();
    for (ep, p) in cases(&cfg, 4) {
        for kind in [QpKind::Slack, QpKind::Hard] {
            rollout.forward(&ep, &p, kind).unwrap();
            let tr = rollout.trajectory();
            for (i, u) in tr.u.iter().enumerate() {
                let (lo, hi) = if i % 2 == 0 {
                    (-0.5, 0.5)
                } else {
                    (-0.25, 0.25)
                };
                assert!(
                    (lo..=hi).contains(u),
                    "{kind:?} step {}: u[{}] = {u} outside [{lo}, {hi}]",
                    i / 2,
                    i % 2
                );
            }
        }
    }
}
