//! Throwaway diagnostic.
use alphanet::AlphaNet;
use ecbf::Barrier;
use trainer::rollout::{Plant, Rollout};
use trainer::train::Scratch;
fn main() {
    let cfg = trainer::Config::load(std::path::Path::new("configs/multiple_obstacles.toml")).unwrap();
    let net = AlphaNet::load_json("/tmp/h4_x1/models/double_integrator.json").unwrap();
    let plant = Plant::new(&cfg).unwrap();
    let eps = eval::protocol::test_set(&cfg).unwrap();
    let mut scratch = Scratch::new(&plant, &net, 2).unwrap();
    let mut ro = Rollout::new(&plant, 2).unwrap();
    let mut worst = (f64::INFINITY, 0);
    for (i, ep) in eps.iter().enumerate() {
        let p = eval::methods::ours_poles(&plant, &net, ep, &mut scratch).unwrap();
        let ev = eval::methods::run_episode(&plant, &mut ro, ep, &p).unwrap();
        if ev.min_h < worst.0 { worst = (ev.min_h, i); }
    }
    let i = worst.1;
    let ep = &eps[i];
    let p = eval::methods::ours_poles(&plant, &net, ep, &mut scratch).unwrap();
    let ev = eval::methods::run_episode(&plant, &mut ro, ep, &p).unwrap();
    println!("episode {i} min_h {:.3e} p {:?} envs {:?}", ev.min_h, p, ep.envs);
    let n = 4;
    let truth: Vec<ecbf::Ellipse> = ep.envs.iter().map(|e| ecbf::Ellipse::new(*e, 2).unwrap()).collect();
    let mut rows = vec![];
    for t in 0..plant.steps() {
        let x = &ro.states()[t*n..(t+1)*n];
        let s = &ro.solutions()[t];
        let hs: Vec<f64> = truth.iter().map(|b| b.h_at([x[0], x[1]])).collect();
        let mins: Vec<f64> = truth.iter().map(|b| b.intersample_min(plant.chain(), x, s.u()).unwrap().h_min).collect();
        rows.push((t, hs, mins, s.u().to_vec(), s.lambda().to_vec(), s.active().bits()));
    }
    let tmin = rows.iter().min_by(|a, b| a.2.iter().cloned().fold(f64::INFINITY, f64::min).total_cmp(&b.2.iter().cloned().fold(f64::INFINITY, f64::min))).unwrap().0;
    for r in &rows[tmin.saturating_sub(6)..(tmin+5).min(rows.len())] {
        println!("t {:3} h(x_t) [{:.3e}, {:.3e}] intersample [{:.3e}, {:.3e}] u [{:.3}, {:.3}] lambda [{:.3e}, {:.3e}] active {:02b}", r.0, r.1[0], r.1[1], r.2[0], r.2[1], r.3[0], r.3[1], r.4[0], r.4[1], r.5);
    }
}
