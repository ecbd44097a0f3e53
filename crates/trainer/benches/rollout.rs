//! Criterion bench of one training episode through the typed rollout: `Rollout::forward`
//! and `Rollout::backward` of `Rollout<Sys, Ctrl, N, M>` (the monomorphised hot path, not
//! the dyn layer) for one 8 s episode at `dt = 0.02` (400 steps) of the shipped configs,
//! with the freshly initialised alpha-net's poles; ids
//! `rollout/fwd_bwd/{double_integrator,quadruple_integrator,unicycle,double_integrator_3d}`.
//!
//! The episodes are iteration 0's 30 training episodes, taken in turn (one per criterion
//! iteration), so the median is that of a typical episode rather than of one lucky draw.

#[path = "../tests/common/plants.rs"]
mod plants;

use std::hint::black_box;
use std::path::PathBuf;

use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, BenchmarkId, Criterion, criterion_group, criterion_main};
use dynamics::{Controller, System};
use trainer::Config;
use trainer::problem::{net_poles, problem};
use trainer::rollout::{Plant, QpKind, Rollout};
use trainer::sampler::Episode;
use trainer::train::{TrainState, iteration_episodes};

fn config(name: &str) -> Config {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    Config::load(&path).expect("shipped config loads")
}

/// Iteration 0's episodes of `cfg` with the fresh net's poles.
fn cases(cfg: &Config) -> Vec<(Episode, Vec<f64>)> {
    let problem = problem(cfg).expect("problem of a shipped config");
    let state = TrainState::new(cfg).expect("fresh network");
    let m = cfg.env().obstacles.len();
    let mut ws: Vec<_> = (0..m).map(|_| state.net.workspace()).collect();
    iteration_episodes(cfg, 0)
        .expect("episodes of iteration 0")
        .into_iter()
        .map(|ep| {
            let mut p = vec![0.0; m * cfg.order()];
            net_poles(&*problem, &state.net, &ep, &mut ws, &mut p).expect("valid poles");
            (ep, p)
        })
        .collect()
}

fn bench_plant<Sys, Ctrl, const N: usize, const M: usize>(
    group: &mut BenchmarkGroup<'_, WallTime>,
    name: &str,
    cfg: &Config,
    plant: &Plant<Sys, Ctrl, N, M>,
) where
    Sys: System<N, M> + Clone,
    Ctrl: Controller<N, M>,
{
    let cases = cases(cfg);
    let mut rollout = Rollout::new(plant).expect("rollout buffers");
    let mut p_bar = vec![0.0; cases[0].1.len()];
    let mut x0_bar = vec![0.0; N];
    let mut next = 0;
    group.bench_function(BenchmarkId::new("fwd_bwd", name), |b| {
        b.iter(|| {
            let (ep, p) = &cases[next];
            next = (next + 1) % cases.len();
            let out = rollout
                .forward(
                    plant,
                    &ep.envs,
                    black_box(&ep.x0),
                    black_box(p),
                    QpKind::Slack,
                )
                .expect("episode runs");
            rollout
                .backward(plant, &mut p_bar, &mut x0_bar)
                .expect("backward runs");
            black_box((out.loss, &p_bar, &x0_bar));
        });
    });
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("rollout");
    let di = config("double_integrator.toml");
    bench_plant(
        &mut group,
        "double_integrator",
        &di,
        &plants::chain::<4, 2>(&di),
    );
    let qi = config("quadruple_integrator.toml");
    bench_plant(
        &mut group,
        "quadruple_integrator",
        &qi,
        &plants::chain::<8, 2>(&qi),
    );
    let uni = config("unicycle.toml");
    bench_plant(&mut group, "unicycle", &uni, &plants::unicycle(&uni));
    let di3 = config("double_integrator_3d.toml");
    bench_plant(
        &mut group,
        "double_integrator_3d",
        &di3,
        &plants::chain::<6, 3>(&di3),
    );
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
