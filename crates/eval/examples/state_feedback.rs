//! Do poles that change along the trajectory beat one constant pole vector? A diagnostic
//! for single-obstacle scenarios of the planar double integrator (with or without input
//! limits), such as `configs/benchmark/limits.toml`.
//!
//! The alpha-net picks one pole vector per obstacle and episode. Here the poles are a
//! function of the current state instead, recomputed at every step `t` from the barrier's
//! `eta(x_t) = (h - margin, h')`:
//!
//! ```text
//! p_1 = max(v(eta), b_1(eta)),   p_2 = max(v(eta), b_2(eta, p_1))
//! ```
//!
//! with `b_i` the validity bounds at `x_t` (margin `eps`), so that the ECBF cascade starts
//! valid at every step, and one of three rule families `v`:
//!
//! * **constant**: the benchmark's constant baseline, `p = (c, c)` clamped to the bounds
//!   at the start only and then held (the reference);
//! * **braking envelope** `v = clamp(c / sqrt(h), lo, hi)`: with a deceleration budget
//!   `A` along `grad h`, a stop within `h` needs `|h'| <= sqrt(2 A h)`, an effective pole
//!   `|h'| / h <= sqrt(2 A / h)`: small poles far away, large ones close to the boundary;
//! * **time to contact** `v = clamp(c max(0, -h') / h, lo, hi)`: large poles when contact
//!   is imminent, small ones otherwise.
//!
//! Safety does not depend on the rule: on an integrator chain the sampled-data row keeps
//! the exact continuous-time `h >= 0` between samples for any positive poles whenever the
//! hard QP is feasible (the infeasible steps are counted and cost their slack, as in the
//! benchmark). Every family's parameters (the constant: a 24-value log grid in
//! `[0.5, 200]`; the others: grids of `c`, `lo` and `hi`) are chosen by the mean loss on
//! `TRAIN` training episodes (a stream of their own); the test set (the config's
//! evaluation episodes) only scores them, with the paired difference to the best constant
//! (mean +- standard error, wins out of the test episodes).
//!
//! The simulation is the safety filter of the `ecbf` crate (hard QP with the slack
//! fallback, the config's margin, sampled-data row and limits) in closed loop with the
//! config's LQR, with the benchmark's test loss. Before anything is selected, a constant
//! run of the first test episodes is checked against the benchmark's own rollout; they
//! must agree to 1e-12 relative (they differ only in the order of the loss's sums).
//!
//! `cargo run --release -p eval --example state_feedback -- CONFIG [TRAIN]` (default 300
//! training episodes; about 10 s on two cores after the build). `-h` prints the usage;
//! bad arguments and unsupported configs exit 2 with a message.

#[path = "common/cli.rs"]
mod cli;

use cli::{BoxError, count};

use alphanet::HeadTape;
use ecbf::dynamics::{Controller, DoubleIntegrator2D, System, lqr_feedback};
use ecbf::{
    Ellipse, FilterConfig, FilterMode, RowOptions, SafetyFilter, ShapeKind, validity_bound,
};
use eval::methods::{clamp_to_bounds, run_episode};
use eval::optimum::log_grid;
use eval::protocol::test_set;
use rayon::prelude::*;
use trainer::config::SystemSpec;
use trainer::problem::Problem;
use trainer::sampler::{Episode, Stream, sample_episodes};

const USAGE: &str = "usage: state_feedback CONFIG [TRAIN]";

/// Stream key of this diagnostic's training episodes (`Stream::Other`).
const STREAM: u64 = 0x7374_6662;

/// A rule for the poles at the current state.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Rule {
    Constant(f64),
    Braking { c: f64, lo: f64, hi: f64 },
    Contact { c: f64, lo: f64, hi: f64 },
}

impl Rule {
    /// `v(eta)` for `eta = (h - margin, h')`.
    fn value(self, eta: &[f64]) -> f64 {
        let h = eta[0].max(1e-12);
        match self {
            Rule::Constant(c) => c,
            Rule::Braking { c, lo, hi } => (c / h.sqrt()).clamp(lo, hi),
            Rule::Contact { c, lo, hi } => (c * (-eta[1]).max(0.0) / h).clamp(lo, hi),
        }
    }
}

/// Test loss and infeasible steps of one episode.
#[derive(Clone, Copy)]
struct Score {
    loss: f64,
    infeasible: usize,
}

/// The closed loop of one episode with the poles of `rule` recomputed at every step.
fn simulate(problem: &dyn Problem, ep: &Episode, rule: Rule) -> Result<Score, BoxError> {
    let cfg = problem.config();
    let dt = cfg.dt();
    let di = DoubleIntegrator2D::new(dt)?;
    let g = &cfg.task().goal;
    let goal = [g[0], g[1], 0.0, 0.0];
    let q: [f64; 4] = cfg.q_lqr().try_into()?;
    let r: [f64; 2] = cfg.r_lqr().try_into()?;
    let (lqr, _) = lqr_feedback(&di, &goal, &[0.0; 2], &q, &r)?;
    let e: [f64; 5] = ep.envs[0].as_slice().try_into()?;
    let ec = cfg.ecbf();
    let fc = FilterConfig {
        mode: FilterMode::Hard {
            fallback_zeta: ec.zeta,
        },
        rows: RowOptions {
            margin: ec.h_margin,
            sampled_data: ec.sampled_data,
        },
        eps: ec.eps,
        pole_cap: cfg.pole_cap(),
    };
    let obstacle = Ellipse::new(e)?;
    let mut filter = SafetyFilter::new(di.clone(), vec![obstacle], 2, &[1.0; 2], fc)?;
    if let Some((lo, hi)) = cfg.limits() {
        filter = filter.with_limits(lo.try_into()?, hi.try_into()?)?;
    }
    let w = cfg.loss_weights();
    let cost = |x: &[f64; 4]| -> f64 { (0..4).map(|i| w[i] * (x[i] - goal[i]).powi(2)).sum() };
    let mut x: [f64; 4] = ep.x0.as_slice().try_into()?;
    let fixed = match rule {
        Rule::Constant(c) => {
            let mut tape = HeadTape::new(2)?;
            let (p, _) = clamp_to_bounds(problem, ep, &[c, c], &mut tape)?;
            filter.set_poles(&p)?;
            true
        }
        _ => {
            filter.set_poles(&[1.0, 1.0])?;
            false
        }
    };
    let (mut state_cost, mut slack, mut infeasible) = (0.0, 0.0, 0);
    for _ in 0..cfg.steps() {
        state_cost += cost(&x);
        // Inside the margin band (`h - margin <= 0`, after an infeasible step) no bound is
        // defined: the last poles stay.
        let lie = ecbf::lie(&di, &obstacle, &x, 2, ec.h_margin)?;
        let eta = &lie.eta[..2];
        if !fixed && eta[0] > 0.0 {
            let v = rule.value(eta);
            let p1 = v.max(validity_bound(1, eta, &[], ec.eps)?).min(fc.pole_cap);
            let p2 = v
                .max(validity_bound(2, eta, &[p1], ec.eps)?)
                .min(fc.pole_cap);
            filter.set_poles(&[p1, p2])?;
        }
        let out = filter.filter(&x, &lqr.control(&x))?;
        infeasible += usize::from(out.infeasible);
        slack += out.delta.iter().map(|d| d * d).sum::<f64>();
        x = di.step(&x, &out.u);
    }
    state_cost += cost(&x);
    Ok(Score {
        loss: dt / cfg.task().dt_ref * state_cost + ec.lambda_delta * slack,
        infeasible,
    })
}

/// Every episode's score under `rule` (in parallel, in episode order).
fn scores(problem: &dyn Problem, eps: &[Episode], rule: Rule) -> Result<Vec<Score>, BoxError> {
    eps.par_iter()
        .map(|ep| simulate(problem, ep, rule))
        .collect()
}

fn mean(s: &[Score]) -> f64 {
    s.iter().map(|s| s.loss).sum::<f64>() / s.len() as f64
}

/// The rule of `family` with the lowest mean training loss, and that loss.
fn select(
    problem: &dyn Problem,
    train: &[Episode],
    family: &[Rule],
) -> Result<(Rule, f64), BoxError> {
    let mut best = (family[0], f64::INFINITY);
    for &rule in family {
        let l = mean(&scores(problem, train, rule)?);
        if l < best.1 {
            best = (rule, l);
        }
    }
    Ok(best)
}

fn main() {
    cli::exit_on_error(run);
}

fn run() -> Result<(), BoxError> {
    let Some((path, args)) = cli::config_args(std::env::args().collect(), USAGE, 2)? else {
        return Ok(());
    };
    let n_train = count(&args, 2, "TRAIN", 300)?;
    if !(1..=100_000).contains(&n_train) {
        return Err(format!("TRAIN must be in 1..=100000, got {n_train}").into());
    }
    let cfg = trainer::Config::load(&path)?;
    let planar_di = cfg.system() == SystemSpec::Integrator { order: 2, dim: 2 };
    if !planar_di || cfg.shapes() != [ShapeKind::Ellipse].as_slice() {
        return Err(format!(
            "{}: this diagnostic needs the planar double integrator (order = 2, 2D) with one ellipse obstacle",
            path.display()
        )
        .into());
    }
    let problem = trainer::problem::problem(&cfg)?;
    let problem = &*problem;
    let train = sample_episodes(&cfg, cfg.train().seed, Stream::Other(STREAM), n_train)?;
    let test = test_set(&cfg)?;

    // This simulator against the benchmark's rollout, at a constant.
    let mut tape = HeadTape::new(2)?;
    let mut rollout = problem.rollout()?;
    for (k, ep) in test.iter().take(5).enumerate() {
        let (p, _) = clamp_to_bounds(problem, ep, &[8.0, 8.0], &mut tape)?;
        let reference = run_episode(problem, &mut *rollout, ep, &p)?.loss;
        let mine = simulate(problem, ep, Rule::Constant(8.0))?.loss;
        if (reference - mine).abs() > 1e-12 * reference.abs() {
            return Err(format!(
                "test episode {k}: this simulator gives {mine} where the rollout gives {reference}"
            )
            .into());
        }
    }

    let constants: Vec<Rule> = log_grid(0.5, 200.0, 24)
        .into_iter()
        .map(Rule::Constant)
        .collect();
    let (mut braking, mut contact) = (Vec::new(), Vec::new());
    for lo in [1.0, 3.0, 5.0, 8.0] {
        for hi in [10.0, 20.0, 50.0, 200.0] {
            for c in [0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 32.0] {
                braking.push(Rule::Braking { c, lo, hi });
            }
            for c in [0.5, 1.0, 2.0, 4.0, 8.0, 16.0] {
                contact.push(Rule::Contact { c, lo, hi });
            }
        }
    }
    println!(
        "{}: {n_train} training episodes, {} test episodes",
        path.display(),
        test.len()
    );
    let (constant, constant_train) = select(problem, &train, &constants)?;
    let reference = scores(problem, &test, constant)?;
    let report = |name: &str, rule: Rule, train_loss: f64, s: &[Score]| {
        let n = s.len() as f64;
        let d: Vec<f64> = s
            .iter()
            .zip(&reference)
            .map(|(a, b)| a.loss - b.loss)
            .collect();
        let md = d.iter().sum::<f64>() / n;
        let se = (d.iter().map(|x| (x - md).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt()
            / n.sqrt();
        println!(
            "  {name:<16} {rule:?}\n  {:<16} train {train_loss:.4}, test {:.4} ({:+.2} %, paired {md:+.3} +- {se:.3}, lower in {} of {}), infeasible steps {}",
            "",
            mean(s),
            100.0 * (mean(s) / mean(&reference) - 1.0),
            d.iter().filter(|x| **x < 0.0).count(),
            s.len(),
            s.iter().map(|s| s.infeasible).sum::<usize>(),
        );
    };
    println!(
        "  {:<16} {constant:?}\n  {:<16} train {constant_train:.4}, test {:.4} (the reference), infeasible steps {}",
        "constant",
        "",
        mean(&reference),
        reference.iter().map(|s| s.infeasible).sum::<usize>(),
    );
    for (name, family) in [
        ("braking envelope", &braking),
        ("time to contact", &contact),
    ] {
        let (rule, train_loss) = select(problem, &train, family)?;
        report(name, rule, train_loss, &scores(problem, &test, rule)?);
    }
    Ok(())
}
