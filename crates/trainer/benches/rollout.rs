//! Criterion bench of one training episode through the rollout: [`Rollout::forward`] and
//! [`Rollout::backward`] for one 8 s episode at `dt = 0.02` (400 steps) of the shipped
//! configs, with the freshly initialised alpha-net's poles; ids
//! `rollout/fwd_bwd/{double_integrator,quadruple_integrator}`.
//!
//! The episodes are iteration 0's 30 training episodes, taken in turn (one per criterion
//! iteration), so the median is that of a typical episode rather than of one lucky draw.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use trainer::Config;
use trainer::rollout::{Plant, QpKind, Rollout};
use trainer::train::{Scratch, TrainState, iteration_episodes, net_poles};

fn config(name: &str) -> Config {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    Config::load(&path).expect("shipped config loads")
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("rollout");
    for name in ["double_integrator", "quadruple_integrator"] {
        let cfg = config(&format!("{name}.toml"));
        let plant = Plant::new(&cfg).expect("plant of a shipped config");
        let state = TrainState::new(&cfg).expect("fresh network");
        let episodes = iteration_episodes(&cfg, 0).expect("episodes of iteration 0");
        let m = cfg.env().obstacles.len();
        let mut scratch = Scratch::new(&plant, &state.net, m).expect("scratch");
        let cases: Vec<_> = episodes
            .iter()
            .map(|ep| {
                net_poles(&plant, &state.net, ep, &mut scratch).expect("valid poles");
                (ep.clone(), scratch.poles().to_vec())
            })
            .collect();
        let mut rollout = Rollout::new(&plant, m).expect("rollout buffers");
        let r = plant.order();
        let mut p_bar = vec![0.0; m * r];
        let mut x0_bar = vec![0.0; plant.state_dim()];
        let mut next = 0;
        group.bench_function(BenchmarkId::new("fwd_bwd", name), |b| {
            b.iter(|| {
                let (ep, p) = &cases[next];
                next = (next + 1) % cases.len();
                let out = rollout
                    .forward(
                        &plant,
                        &ep.envs,
                        black_box(&ep.x0),
                        black_box(p),
                        QpKind::Slack,
                    )
                    .expect("episode runs");
                rollout
                    .backward(&plant, &mut p_bar, &mut x0_bar)
                    .expect("backward runs");
                black_box((out.loss, &p_bar, &x0_bar));
            });
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
