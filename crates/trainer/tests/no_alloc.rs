//! No heap allocation per step: with its buffers allocated, one episode's forward and
//! backward pass allocates nothing, whatever the horizon, for every system and shape,
//! through the typed `Rollout` and through the dyn layer; the alpha-net's poles and their
//! backward allocate nothing either; and a training batch allocates the same for a horizon
//! `T` as for `2 T` (its allocations are per episode, never per step). The counting global
//! allocator of `alloc_count` (a pass-through to the system allocator) measures it.
//!
//! The counter is per thread: a measurement counts the allocations of the thread that runs
//! it, so a thread starting elsewhere in the process (the test harness, a rayon worker
//! spawning) is never counted. A training batch is measured inside a one-thread pool, on its
//! worker, where all of its work runs.

mod common;

use alloc_count::allocations;
use dynamics::{Controller, System};
use trainer::Config;
use trainer::problem::{net_poles, problem};
use trainer::rollout::{Plant, QpKind, Rollout};
use trainer::train::{TrainState, iteration_episodes};

#[global_allocator]
static GLOBAL: alloc_count::Counting = alloc_count::Counting;

fn with_horizon(cfg: &Config, horizon: f64) -> Config {
    cfg.with(|r| {
        r.task.horizon = horizon;
        r.train.envs = 4;
    })
    .unwrap()
}

/// Allocations of four episodes' forward + backward through the typed rollout, after a
/// warm-up episode, and of the same through the dyn layer, and of the net's poles and
/// their backward.
fn episode_allocations<Sys, Ctrl, const N: usize, const M: usize>(
    cfg: &Config,
    plant: &Plant<Sys, Ctrl, N, M>,
    kind: QpKind,
) -> (usize, usize, usize)
where
    Sys: System<N, M> + Clone,
    Ctrl: Controller<N, M>,
{
    let problem = problem(cfg).unwrap();
    let state = TrainState::new(cfg).unwrap();
    let m = cfg.env().obstacles.len();
    let r = cfg.order();
    let episodes = iteration_episodes(cfg, 0).unwrap();
    let mut rollout = Rollout::new(plant).unwrap();
    let mut dynr = problem.rollout().unwrap();
    let mut ws: Vec<_> = (0..m).map(|_| state.net.workspace()).collect();
    let (mut p, mut p_bar, mut x0_bar) = (vec![0.0; m * r], vec![0.0; m * r], vec![0.0; N]);
    let mut grad = vec![0.0; state.net.num_params()];
    // The poles through the problem's own helper equal the ones measured below.
    let mut q = vec![0.0; m * r];
    net_poles(&*problem, &state.net, &episodes[0], &mut ws, &mut q).unwrap();
    let (mut typed, mut dyn_layer, mut net) = (0, 0, 0);
    for (i, ep) in episodes.iter().enumerate() {
        // `Problem::eta0` returns a Vec per obstacle (once per episode), so the bounds'
        // inputs are computed first and the net is measured alone.
        let eta0: Vec<Vec<f64>> = (0..m)
            .map(|j| problem.eta0(j, &ep.envs[j], &ep.x0).unwrap())
            .collect();
        let eps = cfg.ecbf().eps;
        let mut poles = || {
            for j in 0..m {
                let out = &mut p[j * r..(j + 1) * r];
                state
                    .net
                    .poles(&ep.envs[j], &ep.x0, &[], &eta0[j], eps, &mut ws[j], out)
                    .unwrap();
            }
        };
        if i == 0 {
            poles();
        }
        net += allocations(&mut poles);
        if i == 0 {
            assert_eq!(p, q);
        }
        let mut run = || {
            rollout.forward(plant, &ep.envs, &ep.x0, &p, kind).unwrap();
            rollout.backward(plant, &mut p_bar, &mut x0_bar).unwrap();
        };
        if i == 0 {
            run();
        }
        typed += allocations(&mut run);
        let mut run_dyn = || {
            dynr.forward(ep, &p, kind).unwrap();
            dynr.backward(&mut p_bar, &mut x0_bar).unwrap();
        };
        if i == 0 {
            run_dyn();
        }
        dyn_layer += allocations(&mut run_dyn);
        let mut net_backward = || {
            for (j, w) in ws.iter_mut().enumerate() {
                state
                    .net
                    .poles_backward(w, &p_bar[j * r..(j + 1) * r], &mut grad, None)
                    .unwrap();
            }
        };
        net += allocations(&mut net_backward);
    }
    assert!(grad.iter().any(|g| *g != 0.0));
    (typed, dyn_layer, net)
}

/// Allocations of one training batch (net, rollouts, BPTT, net backward, ordered
/// reduction) in the one-thread `pool` (one pool for the whole test: a pool's worker
/// allocates while it shuts down, concurrently with whatever is measured next).
fn batch_allocations(cfg: &Config, kind: QpKind, pool: &rayon::ThreadPool) -> usize {
    let problem = problem(cfg).unwrap();
    let state = TrainState::new(cfg).unwrap();
    let episodes = iteration_episodes(cfg, 0).unwrap();
    pool.install(|| {
        problem
            .batch_loss_grad(&state.net, &episodes, kind)
            .unwrap();
        allocations(|| {
            problem
                .batch_loss_grad(&state.net, &episodes, kind)
                .unwrap();
        })
    })
}

fn check<Sys, Ctrl, const N: usize, const M: usize>(
    name: &str,
    cfg: &Config,
    plant: impl Fn(&Config) -> Plant<Sys, Ctrl, N, M>,
    kind: QpKind,
    pool: &rayon::ThreadPool,
) where
    Sys: System<N, M> + Clone,
    Ctrl: Controller<N, M>,
{
    let (short, long) = (with_horizon(cfg, 4.0), with_horizon(cfg, 8.0));
    for c in [&short, &long] {
        assert_eq!(
            episode_allocations(c, &plant(c), kind),
            (0, 0, 0),
            "{name} {kind:?} horizon {}: (typed rollout, dyn rollout, net) allocations",
            c.task().horizon
        );
    }
    let (a, b) = (
        batch_allocations(&short, kind, pool),
        batch_allocations(&long, kind, pool),
    );
    // Guard: the batch does allocate per episode, so the worker's counter sees it.
    assert!(a > 0, "{name} {kind:?}: no allocation counted in a batch");
    assert_eq!(a, b, "{name} {kind:?}: a training batch allocates per step");
}

#[test]
fn episodes_allocate_nothing_whatever_the_horizon() {
    // Guard: the counter does see allocations in this binary.
    assert!(allocations(|| drop(std::hint::black_box(vec![1u8; 64]))) >= 1);
    let di = common::config("double_integrator.toml");
    let qi = common::config("quadruple_integrator.toml");
    let mo = common::config("multiple_obstacles.toml");
    let moving = common::toml(common::MOVING_DI);
    let di3 = common::toml(common::DI3D_ELLIPSOID);
    let uni = common::toml(common::UNICYCLE);
    let drag = common::toml(common::DRAG);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let pool = &pool;
    for kind in [QpKind::Slack, QpKind::Hard] {
        check(
            "double integrator",
            &di,
            common::plants::chain::<4, 2>,
            kind,
            pool,
        );
        check(
            "quadruple integrator",
            &qi,
            common::plants::chain::<8, 2>,
            kind,
            pool,
        );
        check(
            "two obstacles",
            &mo,
            common::plants::chain::<4, 2>,
            kind,
            pool,
        );
        check(
            "moving starts",
            &moving,
            common::plants::chain::<4, 2>,
            kind,
            pool,
        );
        check(
            "3D ellipsoid",
            &di3,
            common::plants::chain::<6, 3>,
            kind,
            pool,
        );
        check("unicycle", &uni, common::plants::unicycle, kind, pool);
        check("drag", &drag, common::plants::drag::<4, 2>, kind, pool);
    }
}
