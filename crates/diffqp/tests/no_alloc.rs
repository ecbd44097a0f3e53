//! Hot paths allocate nothing: `EcbfQp::solve`, `solve_in_place`, `backward` and
//! `backward_full` for every row count bucket (`m` up to 32), both modes, with and without
//! input limits, feasible and infeasible; `DenseSolver::solve` and `backward` once its
//! buffers have grown to the problem's size. A counting global allocator (below: a
//! pass-through to the system allocator that counts calls) measures it.
//!
//! This binary holds a single test: the counter is process-wide, and concurrently running
//! tests would be counted too.

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicUsize, Ordering};

use diffqp::{
    DenseGrads, DenseQp, DenseSolution, DenseSolver, EcbfGrads, EcbfQp, InputLimits, Mode, QpError,
    Settings,
};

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

/// Deterministic numbers in `[-1, 1)` (a linear congruential generator).
fn data(seed: u64, len: usize) -> Vec<f64> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..len)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}

#[test]
fn hot_paths_do_not_allocate() {
    let d = 2;
    let u_perf = [0.8, -0.3];
    let limits = InputLimits::new(&[-1.0, -0.5], &[0.6, f64::INFINITY]).unwrap();
    let mut checked = 0;
    for m in [0usize, 1, 2, 3, 5, 8, 9, 17, 32] {
        let a: Vec<f64> = data(m as u64, m * d).iter().map(|v| 3.0 * v).collect();
        let b: Vec<f64> = (0..m)
            .map(|j| if j % 2 == 0 { -1.0 } else { 2.0 })
            .collect();
        // Row 0 and a copy pulling the other way: infeasible without slack.
        let mut a_bad = a.clone();
        let mut b_bad = b.clone();
        if m >= 2 {
            (a_bad[0], a_bad[1], b_bad[0]) = (1.0, 0.0, -2.0);
            (a_bad[2], a_bad[3], b_bad[1]) = (-1.0, 0.0, -2.0);
        }
        let (mut up_bar, mut a_bar, mut b_bar) = (vec![0.0; d], vec![0.0; m * d], vec![0.0; m]);
        let (mut lo_bar, mut hi_bar) = (vec![0.0; d], vec![0.0; d]);
        let delta_bar = vec![0.1; m];
        for qp in [
            EcbfQp::new(d, m).unwrap(),
            EcbfQp::new(d, m).unwrap().with_limits(limits).unwrap(),
        ] {
            let mut tape = qp.solve(&u_perf, &[], &[], Mode::Hard, None).unwrap();
            for mode in [Mode::Slack(1e3), Mode::Hard] {
                let count = allocations(|| {
                    let Ok(sol) = qp.solve(&u_perf, &a, &b, mode, None) else {
                        return;
                    };
                    let warm = Some(sol.active());
                    qp.solve_in_place(&u_perf, &a, &b, mode, warm, &mut tape)
                        .unwrap();
                    qp.backward(
                        &tape,
                        &a,
                        &[1.0, -0.5],
                        &delta_bar,
                        &mut up_bar,
                        &mut a_bar,
                        &mut b_bar,
                    )
                    .unwrap();
                    let grads = EcbfGrads {
                        u_perf: &mut up_bar,
                        a: &mut a_bar,
                        b: &mut b_bar,
                        u_min: &mut lo_bar,
                        u_max: &mut hi_bar,
                    };
                    qp.backward_full(&tape, &a, &[1.0, -0.5], &delta_bar, grads)
                        .unwrap();
                    black_box(&tape);
                });
                assert_eq!(count, 0, "m = {m}, {mode:?}, limits {:?}", qp.limits());
                checked += 1;
            }
            if m >= 2 {
                let count = allocations(|| {
                    let err = qp.solve(&u_perf, &a_bad, &b_bad, Mode::Hard, None);
                    assert!(matches!(black_box(err), Err(QpError::Infeasible(_))));
                });
                assert_eq!(count, 0, "infeasible, m = {m}");
            }
        }
    }
    assert_eq!(checked, 36);

    // The dense solver: buffers grow on the first call of a size, then stay.
    let (n, m) = (9, 11);
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        p[i * n + i] = 1.0 + i as f64;
    }
    let q = data(7, n);
    let g = data(8, m * n);
    let h: Vec<f64> = data(9, m).iter().map(|v| v - 0.5).collect();
    let qp = DenseQp::new(&p, &q, &g, &h).unwrap();
    let mut solver = DenseSolver::new(Settings::default()).unwrap();
    // A second solver differentiates the first one's solution from scratch (its own
    // factorisation does not apply).
    let mut other = DenseSolver::new(Settings::default()).unwrap();
    let mut sol = DenseSolution::new();
    let mut grads = DenseGrads::new();
    let z_bar = data(10, n);
    let warm = [0usize, 1];
    let mut run = || {
        solver.solve(&qp, None, &mut sol).unwrap();
        solver.backward(&qp, &sol, &z_bar, &mut grads).unwrap();
        other.backward(&qp, &sol, &z_bar, &mut grads).unwrap();
        solver.solve(&qp, Some(&warm), &mut sol).unwrap();
        black_box(sol.active().len())
    };
    assert!(run() > 0, "the dense fixture has active rows");
    assert_eq!(
        allocations(|| {
            run();
        }),
        0,
        "dense solve + backward"
    );
}
