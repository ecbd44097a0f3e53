//! Hot paths allocate nothing: `EcbfQp::solve`, `solve_in_place`, `backward` and
//! `backward_full` for every row count bucket (`m` up to 32), both modes, with and without
//! input limits, feasible and infeasible; `DenseSolver::solve` and `backward` once its
//! buffers have grown to the problem's size. The counting global allocator of `alloc_count`
//! (a pass-through to the system allocator, counting per thread) measures it.

use std::hint::black_box;

use alloc_count::allocations;
use diffqp::{
    DenseGrads, DenseQp, DenseSolution, DenseSolver, EcbfGrads, EcbfQp, InputLimits, Mode, QpError,
    Settings,
};

#[global_allocator]
static GLOBAL: alloc_count::Counting = alloc_count::Counting;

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
