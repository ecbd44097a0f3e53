//! Forward + backward of the default alpha-net (the paper's double integrator: input
//! `5 + 4`, hidden `[100, 100]`, output `r = 2`): the MLP body alone (`mlp/fwd_bwd/di`),
//! and the whole net, normalisation and head included (`alphanet/poles_fwd_bwd/di`, with
//! and without input gradients).

use std::hint::black_box;

use alphanet::{AlphaNet, InputLayout, Mlp, MlpConfig, PolesInputBar};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};

fn fwd_bwd(c: &mut Criterion) {
    let net = Mlp::new(9, 2, &MlpConfig::default(), 42).expect("default architecture is valid");
    let mut ws = net.workspace();
    let mut grad = vec![0.0; net.num_params()];
    let input = [0.05, -0.03, 6.2, 5.1, 0.3, -1.0, 0.1, 0.0, 0.0];
    let o_bar = [1.0, -0.5];
    let mut group = c.benchmark_group("mlp");
    group.bench_function(BenchmarkId::new("fwd_bwd", "di"), |b| {
        b.iter(|| {
            net.forward(black_box(&input), &mut ws)
                .expect("finite input");
            net.backward(&mut ws, black_box(&o_bar), &mut grad, None)
                .expect("forward ran");
            black_box(&grad);
        });
    });
    group.finish();
}

fn poles_fwd_bwd(c: &mut Criterion) {
    let net = AlphaNet::new(InputLayout::single_ellipse(4), 2, &MlpConfig::default(), 42)
        .expect("default architecture is valid")
        .with_normalization(
            vec![0.0, 0.0, 6.0, 6.0, 0.0, -1.0, 0.0, 0.0, 0.0],
            vec![5.0, 5.0, 0.5, 0.5, 1.0, 2.5, 2.5, 1.0, 1.0],
        )
        .expect("valid normalisation");
    let mut ws = net.workspace();
    let mut grad = vec![0.0; net.num_params()];
    let e = [0.05, -0.03, 6.2, 5.1, 0.3];
    let x0 = [-1.0, 0.1, 0.0, 0.0];
    let eta0 = [5.2, 0.0];
    let p_bar = [1.0, -0.5];
    let mut p = [0.0; 2];
    let (mut e_bar, mut x0_bar, mut eta0_bar) = ([0.0; 5], [0.0; 4], [0.0; 2]);
    let mut group = c.benchmark_group("alphanet");
    for with_inputs in [false, true] {
        let id = if with_inputs { "di_input_bars" } else { "di" };
        group.bench_function(BenchmarkId::new("poles_fwd_bwd", id), |b| {
            b.iter(|| {
                net.poles(black_box(&e), &x0, &[], &eta0, 0.1, &mut ws, &mut p)
                    .expect("valid start");
                let bars = with_inputs.then_some(PolesInputBar {
                    e_bar: &mut e_bar,
                    x0_bar: &mut x0_bar,
                    context_bar: &mut [],
                    eta0_bar: &mut eta0_bar,
                });
                net.poles_backward(&mut ws, black_box(&p_bar), &mut grad, bars)
                    .expect("forward ran");
                black_box(&grad);
            });
        });
    }
    group.finish();
}

criterion_group!(benches, fwd_bwd, poles_fwd_bwd);
criterion_main!(benches);
