//! Criterion benches of the ECBF constraint row and its VJP for the double (`r = 2`) and
//! quadruple (`r = 4`) integrator; ids `constraint_row/{fwd,vjp}/r{2,4}`.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use ecbf::{ConstraintRow, Ellipse, constraint_row, constraint_row_vjp};

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("constraint_row");
    for r in [2usize, 4] {
        let obs = Ellipse::new([0.05, -0.1, 6.0, 4.5, 0.3], r).expect("valid ellipse");
        let x: Vec<f64> = (0..2 * r).map(|i| -0.9 + 0.13 * i as f64).collect();
        let p: Vec<f64> = (0..r).map(|i| 1.5 + i as f64).collect();
        let id = format!("r{r}");
        group.bench_function(BenchmarkId::new("fwd", &id), |bch| {
            bch.iter(|| constraint_row(black_box(&obs), black_box(&x), black_box(&p)))
        });
        let row_bar = ConstraintRow {
            a: [0.3, -0.7],
            b: 1.1,
        };
        let mut x_bar = vec![0.0; 2 * r];
        let mut p_bar = vec![0.0; r];
        let mut e_bar = [0.0; 5];
        group.bench_function(BenchmarkId::new("vjp", &id), |bch| {
            bch.iter(|| {
                constraint_row_vjp(
                    black_box(&obs),
                    black_box(&x),
                    black_box(&p),
                    black_box(&row_bar),
                    &mut x_bar,
                    &mut p_bar,
                    &mut e_bar,
                )
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
