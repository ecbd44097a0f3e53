//! Criterion benchmarks of the QP layer:
//! `ecbf_qp/fwd_bwd/{m1,m2,m8,m32}` (slack ECBF-QP, `d = 2`, warm-started from the
//! previous step's active set as along a rollout; `solve` returning the solution),
//! `ecbf_qp/fwd_bwd_in_place/{m1,..}` (the same with `solve_in_place` into one reused
//! solution, as a rollout's tape solves), `ecbf_qp/fwd_bwd/{m1,m2,m8}_box` (the
//! same with input limits on both inputs, backward including the limit gradients; `m1_box`
//! has the row and one limit active), `dense_qp/fwd_bwd/{n3_m3,n9_m11}` (generic path,
//! cold start) and `clarabel/fwd/{n3_m3,n9_m11}` (clarabel forward only, including its
//! setup, on the same problems). The self dev-dependency of the crate turns on its
//! `clarabel` feature for the benches.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use diffqp::{
    DenseGrads, DenseQp, DenseSolution, DenseSolver, EcbfGrads, EcbfQp, InputLimits, Mode,
    Settings, solve_clarabel,
};

/// Deterministic pseudo-random numbers in `[-1, 1)` (splitmix64), so the data need no RNG
/// dependency.
fn data(seed: u64, len: usize) -> Vec<f64> {
    let mut s = seed;
    (0..len)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}

/// Rows of an ECBF-QP in which the performance input violates every other row.
fn ecbf_rows(m: usize) -> (Vec<f64>, Vec<f64>) {
    let a: Vec<f64> = data(7 + m as u64, 2 * m).iter().map(|v| 3.0 * v).collect();
    let b = (0..m)
        .map(|j| {
            if j % 2 == 0 {
                -1.0 - 0.1 * j as f64
            } else {
                2.0
            }
        })
        .collect();
    (a, b)
}

fn bench_ecbf(c: &mut Criterion) {
    let mut group = c.benchmark_group("ecbf_qp");
    let u_perf = [0.8, -0.3];
    for m in [1usize, 2, 8, 32] {
        let (a, b) = ecbf_rows(m);
        let qp = EcbfQp::new(2, m).expect("valid dimensions");
        let warm = qp
            .solve(&u_perf, &a, &b, Mode::Slack(1e3), None)
            .expect("slack QPs are always feasible")
            .active();
        let mut up_bar = [0.0; 2];
        let mut a_bar = vec![0.0; 2 * m];
        let mut b_bar = vec![0.0; m];
        let delta_bar = vec![0.1; m];
        // The same into one reused solution, as a rollout's tape solves (no copy of the
        // returned solution, whose row storage holds M_MAX rows).
        let mut sol = qp
            .solve(&u_perf, &a, &b, Mode::Slack(1e3), None)
            .expect("slack QPs are always feasible");
        group.bench_with_input(
            BenchmarkId::new("fwd_bwd_in_place", format!("m{m}")),
            &m,
            |bch, _| {
                bch.iter(|| {
                    qp.solve_in_place(
                        black_box(&u_perf),
                        black_box(&a),
                        black_box(&b),
                        Mode::Slack(1e3),
                        Some(warm),
                        &mut sol,
                    )
                    .expect("feasible");
                    qp.backward(
                        &sol,
                        &a,
                        black_box(&[1.0, -0.5]),
                        &delta_bar,
                        &mut up_bar,
                        &mut a_bar,
                        &mut b_bar,
                    )
                    .expect("valid lengths");
                    black_box(&b_bar);
                });
            },
        );
        group.bench_with_input(
            BenchmarkId::new("fwd_bwd", format!("m{m}")),
            &m,
            |bch, _| {
                bch.iter(|| {
                    let sol = qp
                        .solve(
                            black_box(&u_perf),
                            black_box(&a),
                            black_box(&b),
                            Mode::Slack(1e3),
                            Some(warm),
                        )
                        .expect("feasible");
                    qp.backward(
                        &sol,
                        &a,
                        black_box(&[1.0, -0.5]),
                        &delta_bar,
                        &mut up_bar,
                        &mut a_bar,
                        &mut b_bar,
                    )
                    .expect("valid lengths");
                    black_box(&b_bar);
                });
            },
        );
    }
    // Limits u_0 in [-1, 1], u_1 in [-2, 2]. With one row a = (1, 0.5), b = -1.6 the
    // unlimited solution has u_0 = 1.56: u_0 stops at its upper limit, the row stays active.
    let limits = InputLimits::new(&[-1.0, -2.0], &[1.0, 2.0]).expect("valid limits");
    for m in [1usize, 2, 8] {
        let (a, b) = if m == 1 {
            (vec![1.0, 0.5], vec![-1.6])
        } else {
            ecbf_rows(m)
        };
        let qp = EcbfQp::new(2, m)
            .and_then(|qp| qp.with_limits(limits))
            .expect("valid dimensions");
        let sol = qp
            .solve(&u_perf, &a, &b, Mode::Slack(1e3), None)
            .expect("slack QPs are always feasible");
        if m == 1 {
            assert!(sol.active().contains(0) && sol.active_bounds().upper(0));
            assert_eq!(sol.active_bounds().len(), 1);
        }
        let warm = sol.active();
        let (mut up_bar, mut lo_bar, mut hi_bar) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        let mut a_bar = vec![0.0; 2 * m];
        let mut b_bar = vec![0.0; m];
        let delta_bar = vec![0.1; m];
        group.bench_with_input(
            BenchmarkId::new("fwd_bwd", format!("m{m}_box")),
            &m,
            |bch, _| {
                bch.iter(|| {
                    let sol = qp
                        .solve(
                            black_box(&u_perf),
                            black_box(&a),
                            black_box(&b),
                            Mode::Slack(1e3),
                            Some(warm),
                        )
                        .expect("feasible");
                    let grads = EcbfGrads {
                        u_perf: &mut up_bar,
                        a: &mut a_bar,
                        b: &mut b_bar,
                        u_min: &mut lo_bar,
                        u_max: &mut hi_bar,
                    };
                    qp.backward_full(&sol, &a, black_box(&[1.0, -0.5]), &delta_bar, grads)
                        .expect("valid lengths");
                    black_box(&hi_bar);
                });
            },
        );
    }
    group.finish();
}

/// A dense QP built from its KKT conditions: `z*` given, the even rows active at `z*`
/// with multipliers in `[0.5, 1]`, the odd rows inactive (slack in `[0.5, 1.5]`).
fn dense_problem(n: usize, m: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let bm = data(11 + n as u64, n * n);
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            p[i * n + j] = (0..n).map(|k| bm[i * n + k] * bm[j * n + k]).sum::<f64>();
        }
        p[i * n + i] += 1.0;
    }
    let z_star = data(13 + n as u64, n);
    let g = data(17 + m as u64, m * n);
    let v = data(19 + m as u64, m);
    let mut h = vec![0.0; m];
    let mut lambda = vec![0.0; m];
    for j in 0..m {
        let gz: f64 = (0..n).map(|i| g[j * n + i] * z_star[i]).sum();
        if j % 2 == 0 {
            lambda[j] = 0.75 + 0.25 * v[j];
            h[j] = gz;
        } else {
            h[j] = gz + 1.0 + 0.5 * v[j];
        }
    }
    let q = (0..n)
        .map(|i| {
            -(0..n).map(|k| p[i * n + k] * z_star[k]).sum::<f64>()
                - (0..m).map(|j| g[j * n + i] * lambda[j]).sum::<f64>()
        })
        .collect();
    (p, q, g, h)
}

fn bench_dense(c: &mut Criterion) {
    let mut group = c.benchmark_group("dense_qp");
    for (n, m) in [(3usize, 3usize), (9, 11)] {
        let (p, q, g, h) = dense_problem(n, m);
        let qp = DenseQp::new(&p, &q, &g, &h).expect("valid data");
        let mut solver = DenseSolver::new(Settings::default()).expect("default settings");
        let mut sol = DenseSolution::new();
        let mut grads = DenseGrads::new();
        let z_bar = data(23, n);
        group.bench_with_input(
            BenchmarkId::new("fwd_bwd", format!("n{n}_m{m}")),
            &n,
            |bch, _| {
                bch.iter(|| {
                    solver
                        .solve(black_box(&qp), None, &mut sol)
                        .expect("feasible");
                    solver
                        .backward(&qp, &sol, black_box(&z_bar), &mut grads)
                        .expect("valid lengths");
                    black_box(grads.dh());
                });
            },
        );
    }
    group.finish();
}

fn bench_clarabel(c: &mut Criterion) {
    let mut group = c.benchmark_group("clarabel");
    for (n, m) in [(3usize, 3usize), (9, 11)] {
        let (p, q, g, h) = dense_problem(n, m);
        let qp = DenseQp::new(&p, &q, &g, &h).expect("valid data");
        let settings = Settings::default();
        group.bench_with_input(
            BenchmarkId::new("fwd", format!("n{n}_m{m}")),
            &n,
            |bch, _| {
                bch.iter(|| {
                    black_box(solve_clarabel(black_box(&qp), &settings).expect("feasible"))
                });
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench_ecbf, bench_dense, bench_clarabel);
criterion_main!(benches);
