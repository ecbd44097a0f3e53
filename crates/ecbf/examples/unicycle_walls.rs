//! The dynamically extended unicycle (`x = [px, py, theta, v]`, `u = [a, omega]`, `theta`
//! counter-clockwise from the +x axis) in a corridor of two walls with two ellipses in it,
//! with actuator limits `|a| <= 2`, `|omega| <= 3`: the ECBF-QP keeps every barrier and
//! the box, and the audit samples `h` inside every held step.
//!
//! `cargo run -p ecbf --example unicycle_walls`

use ecbf::dynamics::{Controller, System, Unicycle, UnicycleGains, UnicycleGoal};
use ecbf::{Barrier, Ellipse, FilterConfig, HalfPlane, SafetyFilter, Shape, step_min};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dt = 0.02;
    let car = Unicycle::new(dt, 2)?;
    let goal = [1.5, 0.0];
    let law = UnicycleGoal::new(goal, UnicycleGains::default())?;
    let obstacles = vec![
        // Walls `[nx, ny, offset]`, safe where n . p >= offset |n|: y >= -0.6 and y <= 0.6.
        Shape::HalfPlane(HalfPlane::new(&[0.0, 1.0, -0.6])?),
        Shape::HalfPlane(HalfPlane::new(&[0.0, -1.0, -0.6])?),
        // Ellipses `[cx, cy, l1, l2, theta]`, l_i = 1 / semi-axis^2, theta counter-clockwise.
        Shape::Ellipse(Ellipse::from_slice(&[-0.4, -0.1, 25.0, 16.0, 0.3])?),
        Shape::Ellipse(Ellipse::from_slice(&[0.6, 0.3, 36.0, 25.0, -0.3])?),
    ];
    // Poles small against 1 / dt: the unicycle has no sampled-data row, so the filter caps
    // them (FilterConfig::pole_cap) and the audit below checks between the samples.
    let config = FilterConfig {
        pole_cap: 0.5 / dt,
        ..FilterConfig::default()
    };
    let filter = SafetyFilter::new(car, obstacles.clone(), 2, &[4.0; 8], config)?
        .with_limits([-2.0, -3.0], [2.0, 3.0])?;
    let mut x = [-1.5, 0.1, 0.0, 0.0];
    filter.check_start(&x)?;
    let (mut min_h, mut active_steps, mut saturated_steps, mut infeasible_steps) =
        (f64::INFINITY, 0, 0, 0);
    for _ in 0..800 {
        let out = filter.filter(&x, &law.control(&x))?;
        assert!(out.u[0].abs() <= 2.0 && out.u[1].abs() <= 3.0);
        active_steps += usize::from(!out.active.is_empty());
        saturated_steps += usize::from(!out.saturated.is_empty());
        infeasible_steps += usize::from(out.infeasible);
        for b in &obstacles {
            min_h = min_h.min(step_min(&car, b, &x, &out.u)?.h_min);
        }
        x = car.step(&x, &out.u);
    }
    let dist = ((x[0] - goal[0]).powi(2) + (x[1] - goal[1]).powi(2)).sqrt();
    println!("distance to the goal {dist:.4}, min h between samples {min_h:.4}");
    println!(
        "steps with an active barrier row {active_steps}, at an actuator limit {saturated_steps}, infeasible {infeasible_steps}"
    );
    println!(
        "h of each barrier at the end: {:?}",
        obstacles.iter().map(|b| b.h(&x)).collect::<Vec<f64>>()
    );
    assert!(min_h > 0.0, "the audit found h < 0");
    assert!(dist < 0.05, "the unicycle did not reach the goal");
    Ok(())
}
