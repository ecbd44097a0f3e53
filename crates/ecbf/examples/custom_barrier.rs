//! A user-defined barrier through the `Barrier` trait: a corridor `|y| <= w` for the planar
//! double integrator, written once over a generic scalar. Its Lie derivatives, their
//! gradients and the filter come from forward-mode AD; nothing else is needed.
//!
//! `cargo run -p ecbf --example custom_barrier`

use ecbf::dynamics::{DoubleIntegrator2D, Scalar, System};
use ecbf::{Barrier, FilterConfig, SafetyFilter, lie};

/// Stay inside the corridor `|y| <= w` (`y = x[1]`): `h = w^2 - y^2`, parameter `w`.
struct Corridor {
    w: [f64; 1],
}

impl Barrier<4> for Corridor {
    fn params(&self) -> &[f64] {
        &self.w
    }

    fn h_param<S: Scalar>(&self, x: &[S; 4], theta: &[S]) -> S {
        theta[0] * theta[0] - x[1] * x[1]
    }

    fn position_dim(&self) -> Option<usize> {
        Some(2)
    }

    fn name(&self) -> &'static str {
        "corridor"
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let di = DoubleIntegrator2D::new(0.02)?;
    let corridor = Corridor { w: [0.3] };
    // At y = 0.2 drifting up at 0.5 m/s: h = 0.05, h' = -2 y y' = -0.2,
    // L_f^2 h = -2 y'^2 = -0.5, L_g L_f h = [0, -2 y] = [0, -0.4].
    let l = lie(&di, &corridor, &[0.0, 0.2, 1.0, 0.5], 2, 0.0)?;
    println!(
        "eta = {:.4?}, L_f^2 h = {:.4}, L_g L_f h = {:.4?}",
        l.eta(),
        l.lf_r,
        l.lg
    );
    let filter = SafetyFilter::new(
        di.clone(),
        vec![corridor],
        2,
        &[5.0, 5.0],
        FilterConfig::default(),
    )?;
    // A nominal control that pushes out of the corridor: the filter bends it back.
    let mut x = [0.0, 0.0, 1.0, 0.0];
    let mut max_y: f64 = 0.0;
    for _ in 0..300 {
        let out = filter.filter(&x, &[0.0, 2.0])?;
        x = di.step(&x, &out.u);
        max_y = max_y.max(x[1].abs());
    }
    println!("largest |y| {max_y:.4} (corridor half-width 0.3)");
    assert!(max_y <= 0.3);
    Ok(())
}
