//! The samplers of `P_e` and `P_0`: seeded, independent of the order episodes are drawn in
//! and of each other across streams, every draw satisfies the rejection rule and the
//! truncation and builds a valid barrier, and an unsatisfiable distribution gives up with
//! the exact error instead of hanging.

mod common;

use std::collections::HashSet;

use ecbf::{Barrier, Shape, ShapeKind};
use proptest::prelude::*;
use trainer::sampler::{Stream, barrier, episode_rng, h_at, sample_episode, sample_episodes};
use trainer::{Config, Error};

#[test]
fn same_seed_same_episodes_and_order_independent() {
    let c = common::config("multiple_obstacles.toml");
    let a = sample_episodes(&c, 5, Stream::Train(3), 20).unwrap();
    let b = sample_episodes(&c, 5, Stream::Train(3), 20).unwrap();
    assert_eq!(a, b);
    // Drawing episode 17 alone gives the same episode as drawing it 18th in a batch.
    let alone = sample_episode(&c, &mut episode_rng(5, Stream::Train(3), 17)).unwrap();
    assert_eq!(alone, a[17]);
    // A longer batch starts with the shorter one.
    let longer = sample_episodes(&c, 5, Stream::Train(3), 25).unwrap();
    assert_eq!(longer[..20], a[..]);
    let other_seed = sample_episodes(&c, 6, Stream::Train(3), 20).unwrap();
    let other_stream = sample_episodes(&c, 5, Stream::Test, 20).unwrap();
    assert_ne!(a, other_seed);
    assert_ne!(a, other_stream);
}

/// Distinct `(seed, stream, index)` triples never share a generator: over a grid of
/// training iterations, test and other streams, seeds and indices, no two first draws
/// coincide (not even for swapped iteration and index, or the same number in two stream
/// kinds), and consecutive episodes of one stream are not shifted copies of another's.
#[test]
fn streams_are_independent() {
    let mut seen = HashSet::new();
    let mut count = 0;
    for seed in [0u64, 1, 2] {
        let mut streams: Vec<Stream> = (0..6).map(Stream::Train).collect();
        streams.extend((0..6).map(Stream::Other));
        streams.push(Stream::Test);
        for stream in streams {
            for index in 0..6u64 {
                let mut rng = episode_rng(seed, stream, index);
                let draw: [u64; 2] = [
                    rand::RngExt::random(&mut rng),
                    rand::RngExt::random(&mut rng),
                ];
                assert!(
                    seen.insert(draw),
                    "{seed} {stream:?} {index} repeats a generator"
                );
                count += 1;
            }
        }
    }
    assert_eq!(count, 3 * 13 * 6);
    // Episode i + 1 of iteration k is not episode i of iteration k + 1 (no shift).
    let c = common::config("double_integrator.toml");
    let k0 = sample_episodes(&c, 0, Stream::Train(0), 8).unwrap();
    let k1 = sample_episodes(&c, 0, Stream::Train(1), 8).unwrap();
    let other = sample_episodes(&c, 0, Stream::Other(0), 8).unwrap();
    for (i, a) in k0.iter().enumerate() {
        for j in 0..8 {
            assert_ne!(*a, k1[j], "train 0 #{i} = train 1 #{j}");
            assert_ne!(*a, other[j], "train 0 #{i} = other 0 #{j}");
        }
    }
}

#[test]
fn draws_respect_the_distribution_on_average() {
    let c = common::config("double_integrator.toml");
    let eps = sample_episodes(&c, 1, Stream::Test, 2000).unwrap();
    let mean_cx = eps.iter().map(|e| e.envs[0][0]).sum::<f64>() / 2000.0;
    let mean_l1 = eps.iter().map(|e| e.envs[0][2]).sum::<f64>() / 2000.0;
    let mean_y0 = eps.iter().map(|e| e.x0[0]).sum::<f64>() / 2000.0;
    // Centre N(0, 0.15^2): the mean of 2000 draws is within 5 standard errors (0.017).
    assert!(mean_cx.abs() < 0.02, "mean cx {mean_cx}");
    // l ~ N(6, 1.5^2) truncated to [3, 12] (nearly symmetric): mean near 6.
    assert!((mean_l1 - 6.0).abs() < 0.2, "mean l1 {mean_l1}");
    assert!((mean_y0 + 1.0).abs() < 0.02, "mean start x {mean_y0}");
    // Moving starts: the velocity entries are uniform over their box too.
    let m = common::toml(common::MOVING_DI);
    let eps = sample_episodes(&m, 1, Stream::Test, 2000).unwrap();
    let mean_vx = eps.iter().map(|e| e.x0[2]).sum::<f64>() / 2000.0;
    let mean_vy = eps.iter().map(|e| e.x0[3]).sum::<f64>() / 2000.0;
    // U[0.5, 1.5] and U[-0.5, 0.5] (std 0.29; 5 standard errors 0.032), shifted only
    // slightly by the rejection of starts too close to the obstacle.
    assert!((mean_vx - 1.0).abs() < 0.035, "mean vx {mean_vx}");
    assert!(mean_vy.abs() < 0.035, "mean vy {mean_vy}");
}

/// Checks one draw of `c`: lengths, the start box of the whole state, a valid barrier of
/// the configured kind per obstacle, and `h >= min_h_start_goal` at the start and the goal.
fn admissible(c: &Config, seed: u64, index: u64) -> Result<(), TestCaseError> {
    let ep = sample_episode(c, &mut episode_rng(seed, Stream::Test, index)).unwrap();
    let k = c.position_dim();
    prop_assert_eq!(ep.x0.len(), c.state_dim());
    for (i, x) in ep.x0.iter().enumerate() {
        prop_assert!(
            c.start_low()[i] <= *x && *x <= c.start_high()[i],
            "x0[{}] = {}",
            i,
            x
        );
    }
    prop_assert_eq!(ep.envs.len(), c.env().obstacles.len());
    for (j, e) in ep.envs.iter().enumerate() {
        prop_assert_eq!(e.len(), c.env_dim());
        let b = barrier(c, j, e).unwrap();
        prop_assert_eq!(b.kind(), c.shapes()[j]);
        let min_h = c.env().min_h_start_goal;
        prop_assert!(h_at(c, j, e, &ep.x0[..k]) >= min_h);
        prop_assert!(h_at(c, j, e, &c.task().goal) >= min_h);
        let o = &c.env().obstacles[j];
        match c.shapes()[j] {
            ShapeKind::Ellipse => {
                prop_assert!(
                    (o.l_min..=o.l_max).contains(&e[2]) && (o.l_min..=o.l_max).contains(&e[3])
                );
            }
            ShapeKind::Ellipsoid => {
                prop_assert!(e[3..].iter().all(|l| (o.l_min..=o.l_max).contains(l)));
            }
            ShapeKind::Circle | ShapeKind::Sphere => {
                prop_assert!((o.radius_min..=o.radius_max).contains(&e[k]));
            }
            _ => {}
        }
    }
    Ok(())
}

/// An obstacle whose distribution often covers the goal: the rejection rule at the goal
/// (not only at the start) decides which draws are kept.
const NEAR_GOAL: &str = "[system]\norder = 2\n[[env.obstacles]]\nshape = \"circle\"\ncenter_mean = [1.0, 0.3]\ncenter_std = 0.2\n";

/// The goal rule matters for [`NEAR_GOAL`]: the kept draws crowd the threshold at the
/// goal (the smallest `h` there is just above `min_h_start_goal`), while the same centres
/// unconditioned would cover the goal in many draws.
#[test]
fn draws_near_the_goal_are_rejected() {
    let c = common::toml(NEAR_GOAL);
    let eps = sample_episodes(&c, 9, Stream::Test, 400).unwrap();
    let goal = &c.task().goal;
    let min = eps
        .iter()
        .map(|e| h_at(&c, 0, &e.envs[0], goal))
        .fold(f64::INFINITY, f64::min);
    assert!((0.1..0.3).contains(&min), "smallest h at the goal {min}");
    // Unconditioned: |c - goal| < r for a large share of c ~ N((1, 0.3), 0.2^2 I), r ~ 0.4.
    let mut rng = episode_rng(9, Stream::Other(5), 0);
    let covered = (0..1000)
        .filter(|_| {
            let dx: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut rng);
            let dy: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, &mut rng);
            (0.2 * dx).hypot(0.3 + 0.2 * dy) < 0.4
        })
        .count();
    assert!(
        covered > 300,
        "only {covered} of 1000 centres cover the goal"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]
    #[test]
    fn every_draw_is_admissible(seed in any::<u64>(), index in any::<u64>(), which in 0usize..7) {
        let c = match which {
            0 => common::config("multiple_obstacles.toml"),
            6 => common::toml(NEAR_GOAL),
            1 => common::config("quadruple_integrator.toml"),
            2 => common::toml(common::MOVING_DI),
            3 => common::toml(common::DI3D_ELLIPSOID),
            4 => common::toml(common::DI3D_SPHERE),
            _ => common::toml(common::UNICYCLE),
        };
        admissible(&c, seed, index)?;
    }
}

/// Circles, walls and polygons are drawn as configured: the radius inside its truncation,
/// the wall's normal as given with the offset from its distribution, the polygon as the
/// configured vertices shifted by the sampled centre; each builds a valid [`Shape`] that
/// is safe at the start and the goal.
#[test]
fn circle_half_plane_and_polygon_draws_are_valid_shapes() {
    let square = [-0.2, -0.3, 0.2, -0.3, 0.2, 0.3, -0.2, 0.3];
    let text = "[system]\norder = 2\n\
         [[env.obstacles]]\nshape = \"circle\"\nradius_mean = 0.3\nradius_std = 0.1\nradius_min = 0.25\nradius_max = 0.35\n\
         [[env.obstacles]]\nshape = \"half_plane\"\nnormal = [0.0, 2.0]\noffset_mean = -0.6\noffset_std = 0.05\n\
         [[env.obstacles]]\nshape = \"circle\"\ncenter_mean = [0.0, 0.6]\ncenter_std = 0.0\nradius_std = 0.0\n";
    let c = common::toml(text);
    let eps = sample_episodes(&c, 3, Stream::Test, 300).unwrap();
    let (mut offsets, mut radii) = (Vec::new(), Vec::new());
    for ep in &eps {
        let r = ep.envs[0][2];
        assert!((0.25..=0.35).contains(&r), "radius {r}");
        radii.push(r);
        assert_eq!(ep.envs[1][..2], [0.0, 2.0], "the wall's normal is fixed");
        offsets.push(ep.envs[1][2]);
        assert_eq!(
            ep.envs[2],
            [0.0, 0.6, 0.4],
            "a degenerate distribution draws its mean"
        );
        for (j, e) in ep.envs.iter().enumerate() {
            let b = barrier(&c, j, e).unwrap();
            assert_eq!(b, Shape::new(c.shapes()[j], e).unwrap());
            assert!(h_at(&c, j, e, &ep.x0[..2]) >= 0.1 && h_at(&c, j, e, &c.task().goal) >= 0.1);
        }
        // The wall is `n . y / |n| - offset`.
        let y = [ep.x0[0], ep.x0[1], 0.0, 0.0];
        let wall = Barrier::<4>::h(&barrier(&c, 1, &ep.envs[1]).unwrap(), &y);
        assert!((wall - (ep.x0[1] - ep.envs[1][2])).abs() < 1e-15);
    }
    let mean = offsets.iter().sum::<f64>() / offsets.len() as f64;
    assert!((mean + 0.6).abs() < 0.01, "offset mean {mean}");
    assert!(radii.iter().any(|&r| r != radii[0]), "radii are drawn");

    let poly = common::toml(&format!(
        "[system]\norder = 2\n[[env.obstacles]]\nshape = \"polygon\"\nvertices = {square:?}\n"
    ));
    assert_eq!(poly.env_dim(), 8);
    for ep in sample_episodes(&poly, 4, Stream::Test, 200).unwrap() {
        let e = &ep.envs[0];
        let (dx, dy) = (e[0] - square[0], e[1] - square[1]);
        for i in 0..4 {
            assert!((e[2 * i] - square[2 * i] - dx).abs() < 1e-15, "{e:?}");
            assert!(
                (e[2 * i + 1] - square[2 * i + 1] - dy).abs() < 1e-15,
                "{e:?}"
            );
        }
        let b = barrier(&poly, 0, e).unwrap();
        assert_eq!(b.kind(), ShapeKind::Polygon);
        // The centre of the shifted square is inside the polygon, the start outside.
        let inside = Barrier::<4>::h(&b, &[dx, dy, 0.0, 0.0]);
        assert!(inside < 0.0, "h at the centre {inside}");
        assert!(h_at(&poly, 0, e, &ep.x0[..2]) >= 0.1);
    }
}

/// An obstacle that covers every start is rejected `max_rejections` times in a row, then
/// the sampler gives up with exactly this error (no hang).
#[test]
fn rejection_gives_up_with_the_exact_error() {
    let c = common::toml(
        "[system]\norder = 2\n[env]\nmax_rejections = 50\n[[env.obstacles]]\nshape = \"circle\"\ncenter_mean = [-1.0, 0.0]\ncenter_std = 0.0\nradius_mean = 1.0\nradius_std = 0.0\nradius_min = 1.0\nradius_max = 1.0\n",
    );
    let err = sample_episode(&c, &mut episode_rng(0, Stream::Test, 0)).unwrap_err();
    match &err {
        Error::Config {
            field,
            value,
            reason,
        } => {
            assert_eq!(field, "env.min_h_start_goal");
            assert_eq!(value, "0.1");
            assert_eq!(
                reason,
                "50 environment draws in a row put the start or the goal within it of an obstacle"
            );
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        err.to_string(),
        "config field `env.min_h_start_goal` = 0.1: 50 environment draws in a row put the start or the goal within it of an obstacle"
    );
    let err = sample_episodes(&c, 0, Stream::Train(0), 3).unwrap_err();
    assert!(matches!(err, Error::Config { .. }), "{err:?}");
    // A truncation that rejects every draw names its own field.
    let c = common::toml(
        "[system]\norder = 2\n[env]\nmax_rejections = 20\n[[env.obstacles]]\nl_mean = 100.0\nl_std = 0.001\n",
    );
    let err = sample_episode(&c, &mut episode_rng(0, Stream::Test, 0)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "config field `env.obstacles[0].l_mean` = 100: N(100, 0.001^2) truncated to [3, 12] rejected 20 draws in a row"
    );
    let c = common::toml(
        "[system]\norder = 2\n[env]\nmax_rejections = 20\n[[env.obstacles]]\nshape = \"circle\"\nradius_mean = 5.0\nradius_std = 0.001\n",
    );
    let err = sample_episode(&c, &mut episode_rng(0, Stream::Test, 0)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "config field `env.obstacles[0].radius_mean` = 5: N(5, 0.001^2) truncated to [0.2, 0.6] rejected 20 draws in a row"
    );
}

/// `h_at` reads the barrier of the configured kind and refuses invalid parameters with
/// `-inf` (so such a draw is rejected), and `barrier` names an obstacle out of range.
#[test]
fn h_at_and_barrier_of_bad_parameters() {
    let c = common::config("double_integrator.toml");
    assert_eq!(h_at(&c, 0, &[0.0, 0.0, 4.0, 4.0, 0.0], &[1.0, 0.0]), 3.0);
    assert_eq!(
        h_at(&c, 0, &[0.0, 0.0, -4.0, 4.0, 0.0], &[1.0, 0.0]),
        f64::NEG_INFINITY
    );
    assert_eq!(
        h_at(&c, 0, &[0.0, 0.0, 4.0], &[1.0, 0.0]),
        f64::NEG_INFINITY
    );
    assert_eq!(
        h_at(&c, 1, &[0.0, 0.0, 4.0, 4.0, 0.0], &[1.0, 0.0]),
        f64::NEG_INFINITY
    );
    let err = barrier(&c, 1, &[0.0, 0.0, 4.0, 4.0, 0.0]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "shape mismatch: obstacle 1 of a config with 1 obstacles"
    );
}

/// Systems without the sampled-data row cap the poles at `pole_cap_dt / dt`; a start whose
/// validity bound `b_1 = -h'/h + eps` exceeds the cap admits no valid poles, so the net's
/// head refuses it and the whole training batch (or evaluation) fails. With moving starts
/// (about 1 in 5000 draws here: close to the obstacle and fast) the sampler must reject
/// such starts like those too close to an obstacle.
#[test]
fn every_draw_admits_poles_under_the_cap() {
    for text in [
        format!(
            "{}start_low = [-1.2, -0.2, -0.3, 0.5]\nstart_high = [-0.8, 0.2, 0.3, 1.2]\n",
            common::UNICYCLE
        ),
        "[system]\nkind = \"drag\"\n[task]\nstart_low = [-1.2, -0.2, 0.5, -0.3]\nstart_high = [-0.8, 0.2, 1.5, 0.3]\n".to_owned(),
    ] {
        let c = common::toml(&text);
        let problem = trainer::problem::problem(&c).unwrap();
        let cap = c.pole_cap();
        assert!(cap.is_finite());
        for (i, ep) in sample_episodes(&c, 0, Stream::Test, 5000).unwrap().iter().enumerate() {
            let eta0 = problem.eta0(0, &ep.envs[0], &ep.x0).unwrap();
            let (_, b) = ecbf::sequential_poles(&eta0, c.ecbf().eps, |_, b| b).unwrap();
            assert!(b[0] <= cap && b[1] <= cap, "{:?} episode {i}: bounds {:?} above the cap {cap}: {ep:?}", c.system(), &b[..2]);
        }
    }
}
