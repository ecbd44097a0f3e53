//! Criterion benchmarks of the system hot paths: the unicycle's hand-written
//! vector-Jacobian product against the generic AD one
//! (`system/vector_field_vjp/unicycle_{hand,ad}`), the RK4 step adjoint of the unicycle
//! with one substep (`system/step_vjp/unicycle_rk4_s1`), and the exact step of the planar
//! double integrator and its adjoint (`system/step/double_integrator`,
//! `system/step_vjp/double_integrator`).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use dynamics::system::vector_field_vjp_ad;
use dynamics::{DoubleIntegrator2D, System, Unicycle};

fn bench_system(c: &mut Criterion) {
    let mut group = c.benchmark_group("system");
    let car = Unicycle::new(0.05, 1).expect("valid unicycle");
    let (x, u, w) = ([0.3, -1.2, 0.7, 1.4], [0.5, -0.8], [0.9, -0.4, 0.2, 1.1]);
    group.bench_function("vector_field_vjp/unicycle_hand", |b| {
        b.iter(|| car.vector_field_vjp(black_box(&x), black_box(&u), black_box(&w)))
    });
    group.bench_function("vector_field_vjp/unicycle_ad", |b| {
        b.iter(|| vector_field_vjp_ad(&car, black_box(&x), black_box(&u), black_box(&w)))
    });
    group.bench_function("step_vjp/unicycle_rk4_s1", |b| {
        b.iter(|| car.step_vjp(black_box(&x), black_box(&u), black_box(&w)))
    });
    let di = DoubleIntegrator2D::new(0.02).expect("valid double integrator");
    group.bench_function("step/double_integrator", |b| {
        b.iter(|| di.step(black_box(&x), black_box(&u)))
    });
    group.bench_function("step_vjp/double_integrator", |b| {
        b.iter(|| di.step_vjp(black_box(&x), black_box(&u), black_box(&w)))
    });
    group.finish();
}

criterion_group!(benches, bench_system);
criterion_main!(benches);
