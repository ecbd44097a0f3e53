//! Forward + backward of the default alpha-net body (DESIGN 2.4): input `5 + 4` (double
//! integrator), hidden `[100, 100]`, output `r = 2`.

use std::hint::black_box;

use alphanet::{Mlp, MlpConfig};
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

criterion_group!(benches, fwd_bwd);
criterion_main!(benches);
