//! Criterion benches of the ECBF hot path.
//!
//! * `constraint_row/{fwd,vjp}/r{2,4}`: the row and its state/pole VJP on the double
//!   (`r = 2`) and quadruple (`r = 4`) integrator with an ellipse (closed-form Lie
//!   derivatives, sampled-data row on, as in the filter).
//! * `lie/{fwd,vjp}/di_{closed,generic}`: the Lie derivatives and their state VJP on the
//!   same double-integrator inputs by the closed form and by the generic Taylor-mode path
//!   (their ratio is what the closed form saves).
//! * `lie/{fwd,vjp}/unicycle_ellipse`: the generic path on the unicycle.
//! * `safety_filter/fwd_bwd/{di_m1,unicycle_m4}`: one filter step forward and backward
//!   through the allocation-free methods (`rows_into`, `solve_into`, `backward_step`), with
//!   the rows active; `m4` has two ellipses and two half-planes.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use dynamics::{DoubleIntegrator2D, QuadrupleIntegrator2D, System, Unicycle};
use ecbf::diffqp::{EcbfQp, Mode};
use ecbf::{
    ConstraintRow, Ellipse, FilterConfig, HalfPlane, Lie, RowOptions, RowTape, SafetyFilter, Shape,
    constraint_row, constraint_row_vjp, lie, lie_generic, lie_vjp_x, lie_vjp_x_generic,
};

fn ellipse() -> Ellipse {
    Ellipse::new([0.05, -0.1, 6.0, 4.5, 0.3]).expect("valid ellipse")
}

fn rows(c: &mut Criterion) {
    let mut group = c.benchmark_group("constraint_row");
    let opts = RowOptions::default();
    let obs = ellipse();
    let row_bar = ConstraintRow {
        a: [0.3, -0.7],
        b: 1.1,
    };
    let di = DoubleIntegrator2D::new(0.02).expect("valid dt");
    let x2: [f64; 4] = std::array::from_fn(|i| -0.9 + 0.13 * i as f64);
    let p2 = [1.5, 2.5];
    group.bench_function(BenchmarkId::new("fwd", "r2"), |b| {
        b.iter(|| {
            constraint_row(
                black_box(&di),
                black_box(&obs),
                black_box(&x2),
                black_box(&p2),
                &opts,
            )
        })
    });
    let (mut x_bar, mut p_bar) = ([0.0; 4], [0.0; 2]);
    group.bench_function(BenchmarkId::new("vjp", "r2"), |b| {
        b.iter(|| {
            constraint_row_vjp(
                black_box(&di),
                black_box(&obs),
                black_box(&x2),
                black_box(&p2),
                &opts,
                black_box(&row_bar),
                &mut x_bar,
                &mut p_bar,
                None,
            )
        })
    });
    let qi = QuadrupleIntegrator2D::new(0.02).expect("valid dt");
    let x4: [f64; 8] = std::array::from_fn(|i| -0.9 + 0.13 * i as f64);
    let p4 = [1.5, 2.5, 3.5, 4.5];
    group.bench_function(BenchmarkId::new("fwd", "r4"), |b| {
        b.iter(|| {
            constraint_row(
                black_box(&qi),
                black_box(&obs),
                black_box(&x4),
                black_box(&p4),
                &opts,
            )
        })
    });
    let (mut x_bar, mut p_bar) = ([0.0; 8], [0.0; 4]);
    group.bench_function(BenchmarkId::new("vjp", "r4"), |b| {
        b.iter(|| {
            constraint_row_vjp(
                black_box(&qi),
                black_box(&obs),
                black_box(&x4),
                black_box(&p4),
                &opts,
                black_box(&row_bar),
                &mut x_bar,
                &mut p_bar,
                None,
            )
        })
    });
    group.finish();
}

fn lies(c: &mut Criterion) {
    let mut group = c.benchmark_group("lie");
    let obs = ellipse();
    let di = DoubleIntegrator2D::new(0.02).expect("valid dt");
    let x: [f64; 4] = std::array::from_fn(|i| -0.9 + 0.13 * i as f64);
    let mut bar = Lie::<2>::zeros(2).expect("valid order");
    bar.eta[..2].copy_from_slice(&[0.4, -0.2]);
    bar.lf_r = 1.1;
    bar.lg = [0.3, -0.7];
    group.bench_function(BenchmarkId::new("fwd", "di_closed"), |b| {
        b.iter(|| lie(black_box(&di), black_box(&obs), black_box(&x), 2, 0.0))
    });
    group.bench_function(BenchmarkId::new("fwd", "di_generic"), |b| {
        b.iter(|| lie_generic(black_box(&di), black_box(&obs), black_box(&x), 2, 0.0))
    });
    group.bench_function(BenchmarkId::new("vjp", "di_closed"), |b| {
        b.iter(|| {
            lie_vjp_x(
                black_box(&di),
                black_box(&obs),
                black_box(&x),
                black_box(&bar),
            )
        })
    });
    group.bench_function(BenchmarkId::new("vjp", "di_generic"), |b| {
        b.iter(|| {
            lie_vjp_x_generic(
                black_box(&di),
                black_box(&obs),
                black_box(&x),
                black_box(&bar),
            )
        })
    });
    let car = Unicycle::new(0.02, 1).expect("valid unicycle");
    let xu = [-0.9, 0.2, 0.4, 1.2];
    group.bench_function(BenchmarkId::new("fwd", "unicycle_ellipse"), |b| {
        b.iter(|| lie(black_box(&car), black_box(&obs), black_box(&xu), 2, 0.0))
    });
    group.bench_function(BenchmarkId::new("vjp", "unicycle_ellipse"), |b| {
        b.iter(|| {
            lie_vjp_x(
                black_box(&car),
                black_box(&obs),
                black_box(&xu),
                black_box(&bar),
            )
        })
    });
    group.finish();
}

/// Buffers of one filter step, allocated once.
struct Step<const N: usize, const M: usize> {
    a: Vec<f64>,
    b: Vec<f64>,
    tapes: Vec<RowTape<M>>,
    sol: ecbf::diffqp::EcbfSolution,
    a_bar: Vec<f64>,
    b_bar: Vec<f64>,
    delta_bar: Vec<f64>,
    k_bar: Vec<f64>,
}

impl<const N: usize, const M: usize> Step<N, M> {
    fn new(m: usize, r: usize) -> Self {
        let blank = RowTape {
            lie: Lie::zeros(r).expect("valid order"),
            sampled: None,
            sampled_active: false,
        };
        let qp = EcbfQp::new(M, m).expect("valid QP size");
        Self {
            a: vec![0.0; m * M],
            b: vec![0.0; m],
            tapes: vec![blank; m],
            sol: qp
                .solve(&[0.0; M], &[], &[], Mode::Hard, None)
                .expect("empty QP"),
            a_bar: vec![0.0; m * M],
            b_bar: vec![0.0; m],
            delta_bar: vec![0.0; m],
            k_bar: vec![0.0; m * r],
        }
    }

    /// Forward and backward of one step; returns the number of active rows.
    fn run<Sys: System<N, M>>(
        &mut self,
        f: &SafetyFilter<Sys, Shape, N, M>,
        x: &[f64; N],
        u_nom: &[f64; M],
        u_bar: &[f64; M],
    ) -> usize {
        f.rows_into(x, &mut self.a, &mut self.b, &mut self.tapes)
            .expect("rows");
        f.solve_into(u_nom, &self.a, &self.b, None, &mut self.sol)
            .expect("solve");
        let (mut x_bar, mut u_nom_bar) = ([0.0; N], [0.0; M]);
        f.backward_step(
            x,
            &self.a,
            &self.tapes,
            &self.sol,
            u_bar,
            &self.delta_bar,
            (&mut self.a_bar, &mut self.b_bar),
            &mut x_bar,
            &mut u_nom_bar,
            &mut self.k_bar,
        )
        .expect("backward");
        black_box((x_bar, u_nom_bar));
        self.sol.active().len()
    }
}

fn filters(c: &mut Criterion) {
    let mut group = c.benchmark_group("safety_filter");
    let di = DoubleIntegrator2D::new(0.02).expect("valid dt");
    let f = SafetyFilter::new(
        di,
        vec![Shape::Ellipse(ellipse())],
        2,
        &[2.0, 3.0],
        FilterConfig::default(),
    )
    .expect("valid filter");
    let (x, u_nom, u_bar) = ([-0.9, 0.05, 1.5, 0.0], [3.0, 0.5], [1.0, -0.5]);
    let mut step = Step::<4, 2>::new(1, 2);
    assert_eq!(
        step.run(&f, &x, &u_nom, &u_bar),
        1,
        "the bench needs an active row"
    );
    group.bench_function(BenchmarkId::new("fwd_bwd", "di_m1"), |b| {
        b.iter(|| step.run(&f, black_box(&x), black_box(&u_nom), black_box(&u_bar)))
    });
    let car = Unicycle::new(0.02, 1).expect("valid unicycle");
    let wall = |n: [f64; 2], off: f64| {
        Shape::HalfPlane(HalfPlane::new(&[n[0], n[1], off]).expect("valid wall"))
    };
    let bars = vec![
        Shape::Ellipse(ellipse()),
        Shape::Ellipse(Ellipse::new([-0.3, 0.5, 8.0, 5.0, -0.4]).expect("valid ellipse")),
        wall([0.0, 1.0], -0.6),
        wall([0.0, -1.0], -0.6),
    ];
    let poles = [2.0, 3.0, 2.5, 3.5, 1.5, 2.0, 1.5, 2.0];
    let f = SafetyFilter::new(car, bars.clone(), 2, &poles, FilterConfig::default())
        .expect("valid filter");
    let (x, u_nom, u_bar) = ([-0.75, 0.05, 0.3, 1.4], [2.0, 1.5], [1.0, -0.5]);
    let mut step = Step::<4, 2>::new(4, 2);
    assert!(
        step.run(&f, &x, &u_nom, &u_bar) >= 1,
        "the bench needs an active row"
    );
    group.bench_function(BenchmarkId::new("fwd_bwd", "unicycle_m4"), |b| {
        b.iter(|| step.run(&f, black_box(&x), black_box(&u_nom), black_box(&u_bar)))
    });
    // The same with actuator limits |a| <= 1, |omega| <= 1 that bind at this command.
    let boxed = SafetyFilter::new(car, bars, 2, &poles, FilterConfig::default())
        .and_then(|f| f.with_limits([-1.0, -1.0], [1.0, 1.0]))
        .expect("valid filter");
    let mut step = Step::<4, 2>::new(4, 2);
    step.run(&boxed, &x, &u_nom, &u_bar);
    assert!(
        !step.sol.active_bounds().is_empty(),
        "the bench needs a binding limit"
    );
    group.bench_function(BenchmarkId::new("fwd_bwd", "unicycle_m4_box"), |b| {
        b.iter(|| step.run(&boxed, black_box(&x), black_box(&u_nom), black_box(&u_bar)))
    });
    group.finish();
}

criterion_group!(benches, rows, lies, filters);
criterion_main!(benches);
