//! No heap allocation per step (DESIGN 4, issue 4): with its buffers allocated, one
//! episode's forward and backward pass allocates nothing, whatever the horizon. A counting
//! global allocator (below: the only `unsafe` in the workspace, a pass-through to the
//! system allocator that counts calls) measures the allocations of horizons `T` and `2 T`.
//!
//! This binary holds a single test: the counter is process-wide, and concurrently running
//! tests would be counted too.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use trainer::rollout::{Plant, QpKind, Rollout};
use trainer::train::{Scratch, TrainState, episode_loss_grad, iteration_episodes, net_poles};

/// Counts allocations and reallocations, then forwards to [`System`].
struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every method forwards its arguments unchanged to `System`, which upholds the
// `GlobalAlloc` contract; the only addition is a relaxed atomic increment.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded contract of `GlobalAlloc::alloc`.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded contract of `GlobalAlloc::alloc_zeroed`.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded contract of `GlobalAlloc::realloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded contract of `GlobalAlloc::dealloc`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations (including reallocations) of `f`.
fn allocations(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    f();
    ALLOCATIONS.load(Ordering::SeqCst) - before
}

/// Allocations of one rollout forward + backward, and of one full training episode (net
/// forward, rollout, BPTT, net backward), after a warm-up episode, for the horizon
/// `horizon` of the config `name`.
fn episode_allocations(name: &str, horizon: f64, kind: QpKind) -> (usize, usize) {
    let cfg = common::config(name)
        .with(|r| r.task.horizon = horizon)
        .unwrap();
    let plant = Plant::new(&cfg).unwrap();
    let state = TrainState::new(&cfg).unwrap();
    let m = cfg.env().obstacles.len();
    let episodes = iteration_episodes(&cfg, 0).unwrap();
    let mut scratch = Scratch::new(&plant, &state.net, m).unwrap();
    let mut rollout = Rollout::new(&plant, m).unwrap();
    let (mut p_bar, mut x0_bar) = (vec![0.0; m * plant.order()], vec![0.0; plant.state_dim()]);
    let mut grad = vec![0.0; state.net.num_params()];
    let mut rollout_allocs = 0;
    let mut episode_allocs = 0;
    for (i, ep) in episodes.iter().take(4).enumerate() {
        net_poles(&plant, &state.net, ep, &mut scratch).unwrap();
        let p = scratch.poles().to_vec();
        let mut run = || {
            rollout.forward(&plant, &ep.envs, &ep.x0, &p, kind).unwrap();
            rollout.backward(&plant, &mut p_bar, &mut x0_bar).unwrap();
        };
        if i == 0 {
            run();
        }
        rollout_allocs += allocations(run);
        let mut train_episode = || {
            episode_loss_grad(&plant, &state.net, ep, kind, &mut scratch, Some(&mut grad)).unwrap();
        };
        if i == 0 {
            train_episode();
        }
        episode_allocs += allocations(train_episode);
    }
    assert!(grad.iter().any(|g| *g != 0.0));
    (rollout_allocs, episode_allocs)
}

#[test]
fn episodes_allocate_nothing_whatever_the_horizon() {
    // Guard: the counter does see allocations in this binary.
    assert!(allocations(|| drop(std::hint::black_box(vec![1u8; 64]))) >= 1);
    for (name, kind) in [
        ("double_integrator.toml", QpKind::Slack),
        ("quadruple_integrator.toml", QpKind::Slack),
        ("multiple_obstacles.toml", QpKind::Hard),
        ("multiple_obstacles.toml", QpKind::Slack),
    ] {
        let short = episode_allocations(name, 4.0, kind);
        let long = episode_allocations(name, 8.0, kind);
        assert_eq!(
            short, long,
            "{name} {kind:?}: allocations grow with the horizon"
        );
        assert_eq!(
            short,
            (0, 0),
            "{name} {kind:?}: (rollout, training episode) allocations"
        );
    }
}
