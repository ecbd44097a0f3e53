//! Typed plants of a validated configuration, built exactly as `trainer::problem::problem`
//! builds them (same system, same LQR design, same settings), so that tests and benches can
//! drive the monomorphised `Rollout<Sys, Ctrl, N, M>` directly, and a test can check that
//! the typed and the dyn paths agree bit for bit.
#![allow(dead_code)]

use dynamics::{
    Drag, IntegratorChain, LinearFeedback, PointMassDrag, System, Unicycle, UnicycleGains,
    UnicycleGoal, lqr_feedback,
};
use trainer::Config;
use trainer::rollout::{Plant, PlantSettings};

/// The settings `trainer::problem` derives from `cfg` (its own function, so they cannot
/// drift apart).
pub fn settings<const N: usize>(cfg: &Config) -> PlantSettings<N> {
    trainer::problem::plant_settings::<N>(cfg)
        .expect("the caller's N is the config's state dimension")
}

/// The continuous-time LQR of `sys` at the configured goal with the configured weights.
pub fn lqr<Sys: System<N, M>, const N: usize, const M: usize>(
    cfg: &Config,
    sys: &Sys,
) -> LinearFeedback<N, M> {
    let mut x_goal = [0.0; N];
    x_goal.copy_from_slice(&cfg.x_goal());
    let mut q = [0.0; N];
    q.copy_from_slice(cfg.q_lqr());
    let mut r = [0.0; M];
    r.copy_from_slice(cfg.r_lqr());
    lqr_feedback(sys, &x_goal, &[0.0; M], &q, &r)
        .expect("LQR of the config")
        .0
}

/// The plant of an integrator-chain config (`N = order * D`).
pub fn chain<const N: usize, const D: usize>(
    cfg: &Config,
) -> Plant<IntegratorChain<N, D>, LinearFeedback<N, D>, N, D> {
    assert_eq!(
        (cfg.state_dim(), cfg.input_dim()),
        (N, D),
        "chain type of the config"
    );
    let sys = IntegratorChain::<N, D>::new(cfg.dt()).expect("chain of the config");
    let k = lqr(cfg, &sys);
    Plant::new(sys, k, settings::<N>(cfg))
}

/// The plant of a `kind = "unicycle"` config.
pub fn unicycle(cfg: &Config) -> Plant<Unicycle, UnicycleGoal, 4, 2> {
    let c = cfg.controller_config();
    let gains = UnicycleGains {
        k_v: c.k_v,
        k_a: c.k_a,
        k_omega: c.k_omega,
        v_max: c.v_max,
        rho: c.rho,
    };
    let goal = [cfg.task().goal[0], cfg.task().goal[1]];
    let ctrl = UnicycleGoal::new(goal, gains).expect("unicycle law of the config");
    let sys = Unicycle::new(cfg.dt(), cfg.raw().system.substeps).expect("unicycle of the config");
    Plant::new(sys, ctrl, settings::<4>(cfg))
}

/// The plant of a `kind = "drag"` config (`N = 2 D`).
pub fn drag<const N: usize, const D: usize>(
    cfg: &Config,
) -> Plant<PointMassDrag<N, D>, LinearFeedback<N, D>, N, D> {
    let d = cfg.raw().system.drag;
    let drag = Drag {
        c_lin: d.c_lin,
        c_quad: d.c_quad,
        sigma: d.sigma,
    };
    let sys = PointMassDrag::<N, D>::new(drag, cfg.dt(), cfg.raw().system.substeps)
        .expect("drag point mass of the config");
    let k = lqr(cfg, &sys);
    Plant::new(sys, k, settings::<N>(cfg))
}
