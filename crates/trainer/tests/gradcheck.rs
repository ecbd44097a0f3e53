//! BPTT gradients of the whole pipeline (alpha-net, bounded head, rollout, QP adjoint,
//! system adjoint) against central finite differences along random directions in
//! parameter space, with `trainer::gradcheck::gradcheck`: the paper's three scenarios, the
//! new systems and shapes, and moving starts, where the validity bounds bind in the head
//! (`p_i = b_i`), so the gradient also flows through the bounds to the earlier poles.

mod common;

use trainer::Config;
use trainer::gradcheck::{GradcheckOptions, gradcheck};
use trainer::problem::problem;
use trainer::rollout::QpKind;
use trainer::sampler::{Stream, sample_episodes};
use trainer::train::TrainState;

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
        // Relative agreement to 1e-5, with a floor for the rounding of the finite
        // difference itself, which dominates the relative error of a direction whose
        // derivative is small: measured on the moving starts, the difference to BPTT is
        // 2e-8 at the default step 1e-5, 2e-7 at 1e-6 and 3e-9 at 1e-4 (it scales as
        // 1 / step: rounding, not a gradient error).
        let error = (d.analytic - d.finite_difference).abs();
        assert!(
            error <= 1e-5 * d.analytic.abs().max(d.finite_difference.abs()) + 5e-8,
            "{name} {kind:?}: {d:?}"
        );
        let rel = error / d.analytic.abs().max(d.finite_difference.abs()).max(1e-8);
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

/// Poles of the gradcheck's episodes that sit exactly on their validity bound
/// (`max(o_i, b_i) = b_i`), out of all poles.
fn binding_bounds(c: &Config) -> (usize, usize) {
    let problem = problem(c).unwrap();
    let state = TrainState::new(c).unwrap();
    let opts = GradcheckOptions::default();
    let (mut binding, mut total) = (0, 0);
    for ep in sample_episodes(c, opts.seed, Stream::Other(1), opts.episodes).unwrap() {
        let p = common::poles(&*problem, &state.net, &ep);
        let r = c.order();
        for (j, e) in ep.envs.iter().enumerate() {
            let eta0 = problem.eta0(j, e, &ep.x0).unwrap();
            let pj = &p[j * r..(j + 1) * r];
            for i in 1..=r {
                let b = ecbf::validity_bound(i, &eta0, &pj[..i - 1], c.ecbf().eps).unwrap();
                assert!(pj[i - 1] >= b);
                binding += usize::from(pj[i - 1] == b);
                total += 1;
            }
        }
    }
    (binding, total)
}

/// Moving starts (a whole-state start box over the velocities): the approach raises
/// `b_1 = -h'/h + eps` above the fresh net's output, so the head returns the bound, and
/// the gradient through it (to the earlier poles) is checked too. At rest every bound
/// is `eps` and never binds.
#[test]
fn moving_starts_bind_the_bounds_and_match() {
    let rest = common::config("double_integrator.toml");
    let (binding, total) = binding_bounds(&rest);
    assert_eq!(
        (binding, total),
        (0, 8),
        "at rest the bounds should not bind"
    );
    for text in [
        common::MOVING_DI.to_owned(),
        "[system]\norder = 3\n[task]\nstart_low = [-1.2, -0.2, 0.5, -0.5, 0.0, 0.0]\nstart_high = [-0.8, 0.2, 1.5, 0.5, 0.0, 0.0]\n".to_owned(),
    ] {
        let moving = common::toml(&text);
        let (binding, total) = binding_bounds(&moving);
        eprintln!("{binding} of {total} poles on their bound");
        assert!(binding >= 2, "only {binding} of {total} poles on their bound");
        for kind in [QpKind::Slack, QpKind::Hard] {
            check("moving starts", &moving, kind);
        }
    }
}
