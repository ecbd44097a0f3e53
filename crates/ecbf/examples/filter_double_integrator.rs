//! Filter an LQR controller on the planar double integrator around an ellipse obstacle, in
//! closed loop, and read the gradients of the filtered input.
//!
//! `cargo run -p ecbf --example filter_double_integrator`

use ecbf::dynamics::{Controller, DoubleIntegrator2D, System, lqr_feedback};
use ecbf::{Ellipse, FilterConfig, SafetyFilter, step_min};

/// Closed-loop steps of 0.02 s: the start is almost on the obstacle's axis, so the robot
/// slides slowly around it before it reaches the goal (about 20 s).
const STEPS: usize = 1000;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let di = DoubleIntegrator2D::new(0.02)?;
    let goal = [1.0, 0.0, 0.0, 0.0];
    let (lqr, _) = lqr_feedback(&di, &goal, &[0.0; 2], &[1.0; 4], &[1.0; 2])?;
    // e = [cx, cy, l1, l2, theta]: semi-axes 1/sqrt(6) and 1/sqrt(4), turned by 0.3 rad.
    let obstacle = Ellipse::new([0.0, 0.05, 6.0, 4.0, 0.3])?;
    let filter = SafetyFilter::new(
        di.clone(),
        vec![obstacle],
        2,
        &[4.0, 4.0],
        FilterConfig::default(),
    )?;
    let mut x = [-1.0, 0.0, 0.0, 0.0];
    filter.check_start(&x)?;
    let mut min_h = f64::INFINITY;
    let mut active_steps = 0;
    for _ in 0..STEPS {
        let u_nom = lqr.control(&x);
        let out = filter.filter(&x, &u_nom)?;
        active_steps += usize::from(!out.active.is_empty());
        // The exact minimum of h over the zero-order-hold step (not just at the samples).
        min_h = min_h.min(step_min(&di, &obstacle, &x, &out.u)?.h_min);
        x = di.step(&x, &out.u);
    }
    let dist = ((x[0] - goal[0]).powi(2) + (x[1] - goal[1]).powi(2)).sqrt();
    println!(
        "after {} s: final state {x:.3?} ({dist:.4} from the goal), min h over continuous time {min_h:.4}, filter active in {active_steps} of {STEPS} steps",
        STEPS as f64 * 0.02
    );
    // Gradients of the first input component of u* with respect to everything.
    let x = [-0.4, 0.05, 1.2, 0.0];
    let out = filter.filter(&x, &lqr.control(&x))?;
    let g = filter.backward(&x, &out, &[1.0, 0.0])?;
    println!(
        "u* = {:.4?}; d u*_x / d u_nom = {:.4?}, / d x = {:.4?}, / d p = {:.4?}, / d e = {:.4?}",
        out.u, g.u_nom, g.x, g.poles, g.params[0]
    );
    assert!(min_h > 0.0);
    Ok(())
}
