use std::time::Instant;
use trainer::rollout::{Plant, QpKind, Rollout};
use trainer::sampler::{sample_episodes, Stream};
use trainer::train::{train, TrainState};
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let cfg = trainer::Config::load(std::path::Path::new(&path)).unwrap();
    let plant = Plant::new(&cfg).unwrap();
    let eps = sample_episodes(&cfg, 5, Stream::Test, 200).unwrap();
    let m = eps[0].envs.len();
    let mut ro = Rollout::new(&plant, m).unwrap();
    let r = cfg.order();
    let p = vec![2.0; m * r];
    let mut pb = vec![0.0; m*r]; let mut xb = vec![0.0; cfg.state_dim()];
    let t = Instant::now();
    let mut s = 0.0;
    for e in &eps { s += ro.forward(&plant, &e.envs, &e.x0, &p, QpKind::Hard).map(|o| o.loss).unwrap_or(f64::NAN); }
    let tf = t.elapsed().as_secs_f64();
    let t = Instant::now();
    for e in &eps { ro.forward(&plant, &e.envs, &e.x0, &p, QpKind::Hard).unwrap(); ro.backward(&plant, &mut pb, &mut xb).unwrap(); }
    let tfb = t.elapsed().as_secs_f64();
    let t = Instant::now();
    for e in &eps { ro.forward(&plant, &e.envs, &e.x0, &p, QpKind::Hard).unwrap(); ro.min_h_continuous(&plant).unwrap(); }
    let ta = t.elapsed().as_secs_f64() - tf;
    println!("fwd {:.1} us/ep, fwd+bwd {:.1} us/ep, audit {:.1} us/ep, mean {}", tf/200.0*1e6, tfb/200.0*1e6, ta/200.0*1e6, s/200.0);
    let t = Instant::now();
    let st = TrainState::new(&cfg).unwrap();
    let (_st, reps) = train(&cfg, st, None, |r| eprintln!("{} {:.3} {:.3} p {:.2}..{:.2} g {:.3e}", r.iteration, r.loss, r.slack_cost, r.p_min, r.p_max, r.grad_norm)).unwrap();
    println!("train {:.2} s, last {:.3}", t.elapsed().as_secs_f64(), reps.last().unwrap().loss);
}
