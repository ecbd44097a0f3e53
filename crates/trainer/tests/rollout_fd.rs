//! The rollout's BPTT sweep against central finite differences: `dL/dp` and `dL/dx_0` from
//! `DynRollout::backward` (the dyn layer of `problem(cfg)`, so the runtime dispatch is
//! covered too) for sampled episodes of every system and shape (double and quadruple
//! integrator, the 3D double integrator with an ellipsoid and a sphere, the unicycle with
//! an ellipse, the drag point mass with a circle, two obstacles), random valid poles
//! `p_i = b_i + offset_i` chosen sequentially (offsets often exactly 0: the poles sit on
//! their validity bounds), slack and hard QPs, starts at rest and **moving** (whole-state
//! start boxes over the velocities), on a 2 s horizon; and on an episode where the
//! sampled-data row is the active branch.
//!
//! The loss has kinks (active-set changes, the hard/slack fallback, the switch between the
//! ECBF and the sampled-data offset); a finite difference across one means nothing. A
//! coordinate is checked only where the central differences with steps `h` and `h / 2`
//! agree (a kink within `h` makes them differ); the tests below assert that most
//! coordinates and cases survive this filter and that they exercise the QP.

mod common;

use ecbf::{Lie, RowTape};
use proptest::prelude::*;
use trainer::Config;
use trainer::problem::{DynRollout, problem};
use trainer::rollout::{QpKind, Rollout};
use trainer::sampler::{Episode, Stream, episode_rng, sample_episode};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scenario {
    DoubleIntegrator,
    QuadrupleIntegrator,
    Ellipsoid3d,
    Sphere3d,
    Unicycle,
    Drag,
    TwoObstacles,
}

/// The scenario's config on a 2 s horizon; `moving` widens the start box to the whole
/// state with the velocity towards the obstacle (and, for the unicycle, the heading).
fn config(s: Scenario, moving: bool) -> Config {
    let base = match s {
        Scenario::DoubleIntegrator => common::config("double_integrator.toml"),
        Scenario::QuadrupleIntegrator => common::config("quadruple_integrator.toml"),
        Scenario::Ellipsoid3d => common::toml(common::DI3D_ELLIPSOID),
        Scenario::Sphere3d => common::toml(common::DI3D_SPHERE),
        Scenario::Unicycle => common::toml(common::UNICYCLE),
        Scenario::Drag => common::toml(common::DRAG),
        Scenario::TwoObstacles => common::config("multiple_obstacles.toml"),
    };
    let (n, k) = (base.state_dim(), base.position_dim());
    base.with(|raw| {
        raw.task.horizon = 2.0;
        if moving {
            let (mut lo, mut hi) = (vec![0.0; n], vec![0.0; n]);
            lo[..k].copy_from_slice(&raw.task.start_low);
            hi[..k].copy_from_slice(&raw.task.start_high);
            if s == Scenario::Unicycle {
                (lo[2], hi[2], lo[3], hi[3]) = (-0.3, 0.3, 0.5, 1.2);
            } else {
                (lo[k], hi[k]) = (0.5, 1.5);
                for i in k + 1..2 * k {
                    (lo[i], hi[i]) = (-0.3, 0.3);
                }
            }
            raw.task.start_low = lo;
            raw.task.start_high = hi;
        }
    })
    .unwrap()
}

struct Case {
    cfg: Config,
    episode: Episode,
    p: Vec<f64>,
    kind: QpKind,
}

/// A sampled episode of `cfg` with poles `p_(j,i) = min(b_i + offsets[j r + i - 1], cap)`
/// chosen sequentially from the bounds at its start (`cap`: the config's pole cap, `+inf`
/// on chains); `None` when a bound exceeds the cap (no valid poles exist).
fn case(cfg: Config, seed: u64, hard: bool, offsets: &[f64]) -> Option<Case> {
    let problem = problem(&cfg).unwrap();
    let episode = sample_episode(&cfg, &mut episode_rng(seed, Stream::Other(77), 0)).unwrap();
    let (r, cap) = (cfg.order(), cfg.pole_cap());
    let mut p = vec![0.0; episode.envs.len() * r];
    for (j, e) in episode.envs.iter().enumerate() {
        let eta0 = problem.eta0(j, e, &episode.x0).unwrap();
        let (pj, bj) = ecbf::sequential_poles(&eta0, cfg.ecbf().eps, |i, b| {
            (b + offsets[(j * r + i - 1) % offsets.len()]).min(cap)
        })
        .unwrap();
        if (0..r).any(|i| bj[i] > cap) {
            return None;
        }
        assert!((0..r).all(|i| pj[i] >= bj[i] && pj[i] <= cap));
        p[j * r..(j + 1) * r].copy_from_slice(&pj[..r]);
    }
    let kind = if hard { QpKind::Hard } else { QpKind::Slack };
    Some(Case {
        cfg,
        episode,
        p,
        kind,
    })
}

/// What one check covered.
#[derive(Clone, Copy, Debug, Default)]
struct Coverage {
    /// Steps with a row active (the filter changed `u_perf`).
    active_steps: usize,
    steps: usize,
    /// Coordinates compared with the finite difference.
    checked: usize,
    coordinates: usize,
}

fn loss(rollout: &mut Box<dyn DynRollout>, c: &Case, x0: &[f64], p: &[f64]) -> f64 {
    let ep = Episode {
        envs: c.episode.envs.clone(),
        x0: x0.to_vec(),
    };
    rollout.forward(&ep, p, c.kind).unwrap().loss
}

/// Checks every coordinate of `p` and `x_0` away from kinks (module docs).
fn check(c: &Case) -> Coverage {
    let problem = problem(&c.cfg).unwrap();
    let mut rollout = problem.rollout().unwrap();
    let base = rollout.forward(&c.episode, &c.p, c.kind).unwrap().loss;
    let tr = rollout.trajectory();
    let mut p_bar = vec![f64::NAN; c.p.len()];
    let mut x0_bar = vec![f64::NAN; c.episode.x0.len()];
    rollout.backward(&mut p_bar, &mut x0_bar).unwrap();
    let steps = tr.u.len() / tr.inputs;
    let active_steps = (0..steps)
        .filter(|&t| {
            tr.u[t * tr.inputs..(t + 1) * tr.inputs]
                != tr.u_perf[t * tr.inputs..(t + 1) * tr.inputs]
        })
        .count();
    let analytic: Vec<f64> = p_bar.iter().chain(&x0_bar).copied().collect();
    let mut checked = 0;
    for (k, &g) in analytic.iter().enumerate() {
        let at = |delta: f64, rollout: &mut Box<dyn DynRollout>| {
            let (mut p, mut x0) = (c.p.clone(), c.episode.x0.clone());
            if k < p.len() {
                p[k] += delta;
            } else {
                x0[k - p.len()] += delta;
            }
            loss(rollout, c, &x0, &p)
        };
        let v0 = if k < c.p.len() {
            c.p[k]
        } else {
            c.episode.x0[k - c.p.len()]
        };
        let h = 1e-5 * v0.abs().max(1.0);
        let fd1 = (at(h, &mut rollout) - at(-h, &mut rollout)) / (2.0 * h);
        let fd2 = (at(0.5 * h, &mut rollout) - at(-0.5 * h, &mut rollout)) / h;
        // Relative agreement, plus the rounding of the loss itself (a few hundred
        // operations, each good to an ulp), amplified by 1 / h.
        let rounding = 20.0 * f64::EPSILON * base.abs() / h;
        if (fd1 - fd2).abs() > 1e-6 * fd1.abs().max(fd2.abs()) + rounding {
            continue;
        }
        let what = if k < c.p.len() {
            format!("p[{k}]")
        } else {
            format!("x0[{}]", k - c.p.len())
        };
        // The two estimates' difference is the finite differences' own error estimate:
        // where the loss is large (poles near 500 here) its rounding, not the heuristic
        // above, sets it.
        let noise = 2.0 * (fd1 - fd2).abs();
        assert!(
            (g - fd2).abs() <= 1e-6 * g.abs().max(fd2.abs()) + rounding + noise,
            "{what}: BPTT {g} vs FD {fd2} (h: {fd1}), {active_steps} active steps, {:?}, x0 {:?}, p {:?}",
            c.kind,
            c.episode.x0,
            c.p
        );
        checked += 1;
    }
    Coverage {
        active_steps,
        steps,
        checked,
        coordinates: analytic.len(),
    }
}

fn offsets() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(prop_oneof![Just(0.0), 0.0f64..10.0], 8)
}

/// Offsets that make `p dt` large (`p > 100`, `dt = 0.02`): the sampled-data row binds.
fn large_offsets() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(100.0f64..2000.0, 8)
}

macro_rules! fd_property {
    ($name:ident, $scenario:expr, $cases:expr) => {
        fd_property!($name, $scenario, $cases, offsets());
    };
    ($name:ident, $scenario:expr, $cases:expr, $offsets:expr) => {
        proptest! {
            #![proptest_config(ProptestConfig::with_cases($cases))]
            #[test]
            fn $name(seed in any::<u64>(), hard in any::<bool>(), moving in any::<bool>(), offsets in $offsets) {
                // Non-vacuity is asserted over many cases below, not per case: with poles
                // of 1000 and more a whole case can be too kinked to check.
                let c = case(config($scenario, moving), seed, hard, &offsets);
                prop_assume!(c.is_some(), "a validity bound above the pole cap");
                check(&c.unwrap());
            }
        }
    };
}

fd_property!(
    double_integrator_matches_central_differences,
    Scenario::DoubleIntegrator,
    256
);
fd_property!(
    quadruple_integrator_matches_central_differences,
    Scenario::QuadrupleIntegrator,
    128
);
fd_property!(
    ellipsoid_3d_matches_central_differences,
    Scenario::Ellipsoid3d,
    128
);
fd_property!(
    sphere_3d_matches_central_differences,
    Scenario::Sphere3d,
    128
);
fd_property!(
    unicycle_matches_central_differences,
    Scenario::Unicycle,
    128
);
fd_property!(drag_matches_central_differences, Scenario::Drag, 128);
fd_property!(
    two_obstacles_match_central_differences,
    Scenario::TwoObstacles,
    128
);
fd_property!(
    large_poles_match_central_differences,
    Scenario::DoubleIntegrator,
    128,
    large_offsets()
);
fd_property!(
    large_poles_3d_match_central_differences,
    Scenario::Sphere3d,
    64,
    large_offsets()
);

/// Steps at which a row is active and takes the sampled-data offset (typed double
/// integrator rollout of the same case).
fn sampled_active_steps(c: &Case) -> usize {
    let plant = common::plants::chain::<4, 2>(&c.cfg);
    let mut rollout = Rollout::new(&plant).unwrap();
    rollout
        .forward(&plant, &c.episode.envs, &c.episode.x0, &c.p, c.kind)
        .unwrap();
    let mut count = 0;
    for (t, x) in rollout.states()[..plant.steps()].iter().enumerate() {
        let (mut a, mut b) = ([0.0; 2], [0.0; 1]);
        let mut tapes = [RowTape {
            lie: Lie::zeros(2).unwrap(),
            sampled: None,
            sampled_active: false,
        }];
        rollout
            .filter()
            .rows_into(x, &mut a, &mut b, &mut tapes)
            .unwrap();
        count +=
            usize::from(!rollout.solutions()[t].active().is_empty() && tapes[0].sampled_active);
    }
    count
}

/// The large-pole property is not vacuous: in many of its cases the sampled-data offset
/// is the active branch at some step, and those cases are checked.
#[test]
fn large_poles_exercise_the_sampled_data_branch() {
    let (mut with_sampled, mut checked, mut coordinates) = (0, 0, 0);
    for seed in 0..16u64 {
        let offsets: Vec<f64> = (0..8)
            .map(|i| 100.0 + 150.0 * ((seed + i) % 7) as f64)
            .collect();
        let c = case(
            config(Scenario::DoubleIntegrator, seed % 2 == 0),
            seed,
            seed % 3 == 0,
            &offsets,
        )
        .expect("chains have no pole cap");
        let sampled = sampled_active_steps(&c);
        let cov = check(&c);
        if sampled > 0 {
            with_sampled += 1;
            checked += cov.checked;
            coordinates += cov.coordinates;
        }
    }
    eprintln!(
        "{with_sampled} of 16 cases on the sampled-data branch, {checked} of {coordinates} coordinates checked"
    );
    assert!(
        with_sampled >= 4,
        "only {with_sampled} of 16 large-pole cases take the sampled-data offset"
    );
    assert!(
        checked * 10 >= coordinates * 8,
        "{checked} of {coordinates}"
    );
}

/// The properties above are not vacuous: for every scenario, with slack and hard QPs, at
/// rest and moving, most coordinates are checked (not filtered out as kinks), the
/// gradients flow through the QP adjoint and the row VJPs (steps with an active row), and
/// cases mix active and inactive steps.
#[test]
fn finite_difference_cases_exercise_the_qp() {
    for scenario in [
        Scenario::DoubleIntegrator,
        Scenario::QuadrupleIntegrator,
        Scenario::Ellipsoid3d,
        Scenario::Sphere3d,
        Scenario::Unicycle,
        Scenario::Drag,
        Scenario::TwoObstacles,
    ] {
        let (mut checked, mut coordinates, mut with_active, mut mixed) = (0, 0, 0, 0);
        let cases = 16u64;
        for seed in 0..cases {
            let (hard, moving) = (seed % 2 == 0, seed / 2 % 2 == 0);
            let offsets: Vec<f64> = (0..8).map(|i| ((seed + i) % 4) as f64 * 2.5).collect();
            let c = case(config(scenario, moving), seed, hard, &offsets);
            let cov = check(
                &c.unwrap_or_else(|| panic!("{scenario:?} seed {seed}: a bound above the cap")),
            );
            checked += cov.checked;
            coordinates += cov.coordinates;
            with_active += usize::from(cov.active_steps > 0);
            mixed += usize::from(cov.active_steps > 0 && cov.active_steps < cov.steps);
        }
        eprintln!(
            "{scenario:?}: {checked} of {coordinates} coordinates checked, {with_active} of {cases} cases with an active row, {mixed} mixed"
        );
        assert!(
            checked * 10 >= coordinates * 9,
            "{scenario:?}: only {checked} of {coordinates} coordinates survive the kink filter"
        );
        assert!(
            with_active >= 6,
            "{scenario:?}: only {with_active} of {cases} cases have an active row"
        );
        // With two obstacles a row binds on nearly every step of these 2 s episodes: the
        // mixed cases have one to three inactive steps of 100, and which steps come out
        // with `u` bitwise equal to `u_perf` depends on rounding (3 such cases before the
        // barriers were evaluated in factored form, 1 after).
        let need = if scenario == Scenario::TwoObstacles {
            1
        } else {
            3
        };
        assert!(
            mixed >= need,
            "{scenario:?}: only {mixed} of {cases} cases mix active and inactive steps"
        );
    }
}

/// Moving starts put the poles on validity bounds above `eps`: the bound `b_1 = -h'/h + eps`
/// of an approaching start is what the offsets are added to, so the checks above cover
/// poles far from the at-rest values.
#[test]
fn moving_starts_raise_the_bounds() {
    let cfg = config(Scenario::DoubleIntegrator, true);
    let problem = problem(&cfg).unwrap();
    let mut raised = 0;
    for seed in 0..16 {
        let c = case(cfg.clone(), seed, false, &[0.0]).expect("chains have no pole cap");
        let eta0 = problem.eta0(0, &c.episode.envs[0], &c.episode.x0).unwrap();
        raised += usize::from(eta0[1] < 0.0 && c.p[0] > 1.0);
    }
    assert!(
        raised >= 8,
        "only {raised} of 16 moving starts approach with b_1 > 1"
    );
}

/// An episode where the sampled-data row is the active branch: the double integrator
/// rushes at 2 m/s towards an obstacle with large poles (`p = b + 200`, `p dt = 4`), so the
/// ECBF row would allow an approach the held input cannot stop between samples, and
/// `b = min(b_ecbf, b_s)` takes the sampled-data offset `b_s` at the active steps. BPTT
/// flows through `b_s` there (not through `K_alpha`), and matches central differences.
#[test]
fn sampled_data_branch_matches_central_differences() {
    let cfg = config(Scenario::DoubleIntegrator, false);
    let episode = Episode {
        envs: vec![vec![0.0, 0.0, 6.0, 6.0, 0.0]],
        x0: vec![-1.0, 0.05, 2.0, 0.0],
    };
    let problem = problem(&cfg).unwrap();
    let eta0 = problem.eta0(0, &episode.envs[0], &episode.x0).unwrap();
    let (p, b) = ecbf::sequential_poles(&eta0, cfg.ecbf().eps, |_, b| b + 200.0).unwrap();
    assert!(b[0] > 4.0, "the fast approach raises b_1: {b:?}");
    let p = p[..2].to_vec();
    for kind in [QpKind::Slack, QpKind::Hard] {
        let c = Case {
            cfg: cfg.clone(),
            episode: episode.clone(),
            p: p.clone(),
            kind,
        };
        let sampled_active = sampled_active_steps(&c);
        assert!(
            sampled_active >= 1,
            "{kind:?}: the sampled-data offset is never the active branch"
        );
        let cov = check(&c);
        eprintln!("{kind:?}: {sampled_active} active steps on the sampled-data branch, {cov:?}");
        assert!(cov.checked >= cov.coordinates - 1, "{kind:?}: {cov:?}");
    }
}
