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
