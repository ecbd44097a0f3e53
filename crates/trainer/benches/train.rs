//! Criterion bench of one iteration of Algorithm 1 (`train_iteration`) on the shipped
//! double-integrator config: sample 30 episodes, the alpha-net's poles, 30 rollouts forward
//! and backward (the monomorphised rollout behind `problem(cfg)`), the network backward,
//! the ordered reduction and one Adam step, all on **one core** (inside a 1-thread rayon
//! pool); id `train/iteration/double_integrator`.
//!
//! Every measured iteration starts from a clone of the same fresh state (the clone is not
//! timed), so all of them do the same work.

use std::path::PathBuf;

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use trainer::Config;
use trainer::problem::problem;
use trainer::train::{TrainState, train_iteration};

fn bench(c: &mut Criterion) {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/double_integrator.toml");
    let cfg = Config::load(&path).expect("shipped config loads");
    assert_eq!(cfg.train().envs, 30, "the paper's batch of 30 environments");
    let problem = problem(&cfg).expect("problem of the shipped config");
    let state = TrainState::new(&cfg).expect("fresh network");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a 1-thread pool");
    let mut group = c.benchmark_group("train");
    group.sample_size(30);
    group.bench_function(BenchmarkId::new("iteration", "double_integrator"), |b| {
        pool.install(|| {
            b.iter_batched(
                || state.clone(),
                |mut s| {
                    let rep = train_iteration(&*problem, &mut s).expect("iteration runs");
                    (s, rep)
                },
                BatchSize::SmallInput,
            );
        });
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
