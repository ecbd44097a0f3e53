//! The spatial double integrator among spheres and an ellipsoid: the same filter in 3D.
//!
//! `cargo run -p ecbf --example sphere_3d`

use ecbf::dynamics::{Controller, DoubleIntegrator3D, System, lqr_feedback};
use ecbf::{Barrier, Ellipsoid, FilterConfig, SafetyFilter, Shape, Sphere, step_min};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let di = DoubleIntegrator3D::new(0.02)?;
    let goal = [1.5, 0.0, 0.0, 0.0, 0.0, 0.0];
    let (lqr, _) = lqr_feedback(&di, &goal, &[0.0; 3], &[1.0; 6], &[1.0; 3])?;
    let obstacles = vec![
        Shape::Sphere(Sphere::new(&[0.0, 0.05, 0.0, 0.35])?),
        Shape::Sphere(Sphere::new(&[0.8, -0.3, 0.1, 0.25])?),
        // [cx, cy, cz, l1, l2, l3], l_i = 1 / semi-axis^2.
        Shape::Ellipsoid(Ellipsoid::new(&[-0.6, 0.4, 0.0, 25.0, 4.0, 4.0])?),
    ];
    let filter = SafetyFilter::new(
        di.clone(),
        obstacles.clone(),
        2,
        &[3.0; 6],
        FilterConfig::default(),
    )?;
    let mut x = [-1.5, 0.0, 0.02, 0.0, 0.0, 0.0];
    filter.check_start(&x)?;
    let mut min_h = f64::INFINITY;
    for _ in 0..600 {
        let out = filter.filter(&x, &lqr.control(&x))?;
        for b in &obstacles {
            min_h = min_h.min(step_min(&di, b, &x, &out.u)?.h_min);
        }
        x = di.step(&x, &out.u);
    }
    let dist = ((x[0] - 1.5).powi(2) + x[1].powi(2) + x[2].powi(2)).sqrt();
    println!("distance to the goal {dist:.4}, min h over continuous time {min_h:.4}");
    println!(
        "h of each obstacle at the end: {:?}",
        obstacles.iter().map(|b| b.h(&x)).collect::<Vec<f64>>()
    );
    assert!(min_h > 0.0);
    Ok(())
}
