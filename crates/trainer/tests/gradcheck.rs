//! BPTT gradients of the whole pipeline (alpha-net, bounded head, rollout, QP adjoint,
//! system adjoint) against central finite differences along random directions in
//! parameter space, with `trainer::gradcheck::gradcheck`: the paper's three scenarios, the
//! new systems and shapes, and moving starts, where the validity bounds bind in the head
//! (`p_i = b_i`), so the gradient also flows through the bounds to the earlier poles.

mod common;

use trainer::gradcheck::{GradcheckOptions, agrees, gradcheck};
use trainer::problem::problem;
use trainer::rollout::QpKind;
use trainer::sampler::{Stream, sample_episodes};
use trainer::train::TrainState;
use trainer::{Config, Error};

fn check(name: &str, c: &Config, kind: QpKind) {
    let state = TrainState::new(c).unwrap();
    let opts = GradcheckOptions {
        kind,
        ..GradcheckOptions::default()
    };
    let res = gradcheck(c, &state, &opts).unwrap();
    assert_eq!(res.len(), opts.episodes * opts.directions);
    for d in &res {
        eprintln!("{name} {kind:?}: {d:?}");
        // The module's acceptance test with the defaults (rtol 1e-5, atol 5e-8).
        let error = (d.analytic - d.finite_difference).abs();
        let scale = d.analytic.abs().max(d.finite_difference.abs());
        assert!(d.passed, "{name} {kind:?}: {d:?}");
        assert!(error <= 1e-5 * scale + 5e-8, "{name} {kind:?}: {d:?}");
        let rel = error / scale.max(1e-8);
        assert!(
            (d.relative_error - rel).abs() <= 1e-12,
            "the reported relative error: {d:?}"
        );
    }
    assert!(
        res.iter().any(|d| d.analytic.abs() > 1e-3),
        "all gradients vanish: {res:?}"
    );
}

#[test]
fn double_integrator_slack() {
    check(
        "double integrator",
        &common::config("double_integrator.toml"),
        QpKind::Slack,
    );
}

#[test]
fn quadruple_integrator_slack() {
    check(
        "quadruple integrator",
        &common::config("quadruple_integrator.toml"),
        QpKind::Slack,
    );
}

#[test]
fn multiple_obstacles_hard() {
    check(
        "two obstacles",
        &common::config("multiple_obstacles.toml"),
        QpKind::Hard,
    );
}

#[test]
fn double_integrator_3d_ellipsoid_slack() {
    check(
        "3D ellipsoid",
        &common::toml(common::DI3D_ELLIPSOID),
        QpKind::Slack,
    );
}

#[test]
fn unicycle_slack() {
    check("unicycle", &common::toml(common::UNICYCLE), QpKind::Slack);
}

#[test]
fn drag_hard() {
    check("drag", &common::toml(common::DRAG), QpKind::Hard);
}

/// Over the gradcheck's episodes: the poles that sit exactly on their validity bound
/// (`max(o_i, b_i) = b_i`), those of them whose bound depends on a free earlier pole
/// (`i >= 2` with `p_1..p_(i-1)` not all on their bounds, so `dL/dp_i` reaches the
/// network through `db_i/dp_j`), and all poles.
fn binding_bounds(c: &Config) -> (usize, usize, usize) {
    let problem = problem(c).unwrap();
    let state = TrainState::new(c).unwrap();
    let opts = GradcheckOptions::default();
    let (mut binding, mut through, mut total) = (0, 0, 0);
    for ep in sample_episodes(c, opts.seed, Stream::Other(1), opts.episodes).unwrap() {
        let p = common::poles(&*problem, &state.net, &ep);
        let r = c.order();
        for (j, e) in ep.envs.iter().enumerate() {
            let eta0 = problem.eta0(j, e, &ep.x0).unwrap();
            let pj = &p[j * r..(j + 1) * r];
            let mut free_before = false;
            for i in 1..=r {
                let b = ecbf::validity_bound(i, &eta0, &pj[..i - 1], c.ecbf().eps).unwrap();
                assert!(pj[i - 1] >= b);
                let on_bound = pj[i - 1] == b;
                binding += usize::from(on_bound);
                through += usize::from(on_bound && free_before && i < r);
                free_before |= !on_bound;
                total += 1;
            }
        }
    }
    (binding, through, total)
}

/// Moving starts (whole-state start boxes): with an approach velocity the bound
/// `b_1 = -h'/h + eps` exceeds the fresh net's output, so the head returns the bound and
/// no gradient may reach `o_1`; with an approach acceleration on the triple integrator
/// (`h' = 0`, `h'' < 0`) `b_2 = -v_1'/v_1 + eps = -h''/(p_1 h) + eps` binds while `p_1`
/// is the network's, so `dL/dp_2` reaches the network through `db_2/dp_1`. At rest every
/// bound is `eps` and none binds.
#[test]
fn moving_starts_bind_the_bounds_and_match() {
    let rest = common::config("double_integrator.toml");
    assert_eq!(
        binding_bounds(&rest),
        (0, 0, 8),
        "at rest the bounds should not bind"
    );
    let moving = common::toml(common::MOVING_DI);
    let (binding, _, total) = binding_bounds(&moving);
    assert!(
        binding >= 2,
        "only {binding} of {total} poles on their bound"
    );
    let accelerating = common::toml(
        "[system]\norder = 3\n[task]\nstart_low = [-1.2, -0.2, 0.0, 0.0, 1.0, -0.5]\nstart_high = [-0.8, 0.2, 0.0, 0.0, 3.0, 0.5]\n",
    );
    let (binding, through, total) = binding_bounds(&accelerating);
    eprintln!("{binding} of {total} poles on their bound, {through} through a free pole");
    assert!(
        through >= 2,
        "only {through} of {total} bounds bind on a free earlier pole"
    );
    for cfg in [&moving, &accelerating] {
        for kind in [QpKind::Slack, QpKind::Hard] {
            check("moving starts", cfg, kind);
        }
    }
}

/// The acceptance test `|a - f| <= atol + rtol * max(|a|, |f|)`: the absolute floor
/// accepts a derivative of about 1e-12 in both forms, which relative error alone refuses,
/// and does not hide an error above it.
#[test]
fn acceptance_has_an_absolute_floor() {
    let d = GradcheckOptions::default();
    assert_eq!((d.rtol, d.atol), (1e-5, 5e-8));
    assert!(agrees(1e-12, 3e-12, d.rtol, d.atol));
    assert!(agrees(-2e-12, 1e-12, d.rtol, d.atol));
    assert!(!agrees(1e-12, 3e-12, d.rtol, 0.0));
    // At the floor exactly (scale 5e-8 adds 5e-13 of relative slack), and just past it.
    assert!(agrees(0.0, 5e-8, d.rtol, d.atol));
    assert!(!agrees(0.0, 5.1e-8, d.rtol, d.atol));
    // Relative: 1 + 1e-5 against 1 passes, 1 + 1e-4 does not.
    assert!(agrees(1.0, 1.0 + 1e-5, d.rtol, d.atol));
    assert!(!agrees(1.0, 1.0 + 1e-4, d.rtol, d.atol));
    assert!(!agrees(f64::NAN, 0.0, d.rtol, d.atol));
    assert!(!agrees(0.0, f64::NAN, d.rtol, d.atol));
}

#[test]
fn tolerances_are_validated() {
    let c = common::config("double_integrator.toml");
    let state = TrainState::new(&c).unwrap();
    for (rtol, atol, field, value) in [
        (-1.0, 5e-8, "gradcheck.rtol", "-1"),
        (f64::NAN, 5e-8, "gradcheck.rtol", "NaN"),
        (1e-5, f64::INFINITY, "gradcheck.atol", "inf"),
        (1e-5, -1e-9, "gradcheck.atol", "-0.000000001"),
    ] {
        let opts = GradcheckOptions {
            rtol,
            atol,
            ..GradcheckOptions::default()
        };
        match gradcheck(&c, &state, &opts) {
            Err(e @ Error::Config { .. }) => assert_eq!(
                e.to_string(),
                format!("config field `{field}` = {value}: must be finite and non-negative")
            ),
            other => panic!("rtol {rtol}, atol {atol}: {other:?}"),
        }
    }
}
