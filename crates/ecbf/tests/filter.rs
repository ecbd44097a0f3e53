//! The `SafetyFilter`: hand-checked outputs (one row active, inactive, two rows), the hard
//! QP's infeasible fallback, the degenerate row `a = 0`, the start-state checks and every
//! constructor error with its values, `set_poles` / `set_barrier`, the backward against
//! central finite differences (nominal control, state, poles, every barrier's parameters;
//! unicycle and double integrator with an ellipse and a half-plane), and the hot-path
//! methods against the convenience ones.
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{Rebuild, arr, close};
use dynamics::{DoubleIntegrator2D, DoubleIntegrator3D, System, Unicycle};
use ecbf::diffqp::{EcbfQp, Mode, QpError};
use ecbf::{
    Barrier, Circle, ConstraintRow, Ellipse, Error, FilterConfig, FilterMode, HalfPlane, Lie,
    MARGIN_FLOOR, MAX_ORDER, RowOptions, RowTape, SafetyFilter, Shape, Sphere, k_alpha_vjp,
    row_with_gains,
};
use proptest::prelude::*;

const OFF: RowOptions = RowOptions {
    margin: 0.0,
    sampled_data: false,
};

fn hard(rows: RowOptions) -> FilterConfig {
    FilterConfig {
        rows,
        ..FilterConfig::default()
    }
}

fn circle() -> Shape {
    Shape::Circle(Circle::new(&[0.0, 0.0, 0.5]).unwrap())
}

fn wall(n: [f64; 2], offset: f64) -> Shape {
    Shape::HalfPlane(HalfPlane::new(&[n[0], n[1], offset]).unwrap())
}

#[test]
fn one_row_active_and_inactive() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let f = SafetyFilter::new(di, vec![circle()], 2, &[1.0, 2.0], hard(OFF)).unwrap();
    // Row at y = (1, 0), y' = (-1, 0): a = (8, 0), b = -10.
    let x = [1.0, 0.0, -1.0, 0.0];
    let out = f.filter(&x, &[0.5, 3.0]).unwrap();
    assert_eq!(
        out.rows,
        vec![ConstraintRow {
            a: [8.0, 0.0],
            b: -10.0
        }]
    );
    // a . u_nom + b = -6: u* = u_nom + 6 / 64 a = (1.25, 3), lambda = 12 / 64.
    assert_eq!(out.u, [1.25, 3.0]);
    assert_eq!(out.lambda, vec![0.1875]);
    assert_eq!(out.active, vec![0]);
    assert_eq!(out.delta, vec![0.0]);
    assert!(!out.infeasible);
    // a . u_nom + b = 6 >= 0: inactive, u* = u_nom.
    let out = f.filter(&x, &[2.0, -7.0]).unwrap();
    assert_eq!(out.u, [2.0, -7.0]);
    assert_eq!(
        (out.lambda, out.active, out.infeasible),
        (vec![0.0], vec![], false)
    );
    // The gradient of u* = u_nom + max(0, -(a u_nom + b)) a / |a|^2 in u_nom: the
    // projection I - a a^T / |a|^2 when active, I when not.
    let out = f.filter(&x, &[0.5, 3.0]).unwrap();
    let g = f.backward(&x, &out, &[1.0, 0.0]).unwrap();
    assert_eq!(g.u_nom, [0.0, 0.0]);
    let g = f.backward(&x, &out, &[0.0, 1.0]).unwrap();
    assert_eq!(g.u_nom, [0.0, 1.0]);
    // d u*_0 / d b = -1 / a_0 = -1/8, so d u*_0 / dp through b: db/dp1 = p2 h + h' = -2,
    // db/dp2 = p1 h + h' = -5.
    let g = f.backward(&x, &out, &[1.0, 0.0]).unwrap();
    assert!(
        (g.poles[0] - 0.25).abs() < 1e-15 && (g.poles[1] - 0.625).abs() < 1e-15,
        "{:?}",
        g.poles
    );
    let inactive = f.filter(&x, &[2.0, -7.0]).unwrap();
    let g = f.backward(&x, &inactive, &[0.3, -0.4]).unwrap();
    assert_eq!(
        (g.u_nom, g.x, g.poles, g.params),
        ([0.3, -0.4], [0.0; 4], vec![0.0; 2], vec![vec![0.0; 3]])
    );
}

#[test]
fn two_rows_active_in_a_corner() {
    // Walls x >= -1 and y >= -1, the robot at (-0.5, -0.5) moving at (-1, -1):
    // h = 0.5, h' = -1, L_f^2 h = 0 for both; p = (1, 2), k = (2, 3): b = 1 - 3 = -2,
    // a = (1, 0) and (0, 1). u_nom = 0 violates both: u* = (2, 2), lambda = (4, 4).
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let walls = vec![wall([1.0, 0.0], -1.0), wall([0.0, 1.0], -1.0)];
    let f = SafetyFilter::new(di, walls, 2, &[1.0, 2.0, 1.0, 2.0], hard(OFF)).unwrap();
    let x = [-0.5, -0.5, -1.0, -1.0];
    let out = f.filter(&x, &[0.0, 0.0]).unwrap();
    assert_eq!(
        out.rows,
        vec![
            ConstraintRow {
                a: [1.0, 0.0],
                b: -2.0
            },
            ConstraintRow {
                a: [0.0, 1.0],
                b: -2.0
            }
        ]
    );
    assert!(
        (out.u[0] - 2.0).abs() < 1e-14 && (out.u[1] - 2.0).abs() < 1e-14,
        "{:?}",
        out.u
    );
    assert!(
        (out.lambda[0] - 4.0).abs() < 1e-13 && (out.lambda[1] - 4.0).abs() < 1e-13,
        "{:?}",
        out.lambda
    );
    assert_eq!((out.active, out.infeasible), (vec![0, 1], false));
    // One wall violated, the other slack: only the first row is active.
    let out = f.filter(&x, &[0.0, 5.0]).unwrap();
    assert!(
        (out.u[0] - 2.0).abs() < 1e-14 && (out.u[1] - 5.0).abs() < 1e-14,
        "{:?}",
        out.u
    );
    assert_eq!(out.active, vec![0]);
    // With both active, u* is pinned by the rows: no gradient in u_nom.
    let both = f.filter(&x, &[0.0, 0.0]).unwrap();
    let g = f.backward(&x, &both, &[1.0, 1.0]).unwrap();
    assert!(g.u_nom.iter().all(|v| v.abs() < 1e-14), "{:?}", g.u_nom);
    // u*_0 = -b_1 = -(k0 (x + 1) + k1 vx): du*_0/dx = -k0 = -2, du*_0/dvx = -k1 = -3.
    let g = f.backward(&x, &both, &[1.0, 0.0]).unwrap();
    assert!(
        (g.x[0] + 2.0).abs() < 1e-13 && (g.x[2] + 3.0).abs() < 1e-13 && g.x[1].abs() < 1e-13,
        "{:?}",
        g.x
    );
    // d u*_0 / d offset_1 = k0 (h = x - offset): +2; the second wall's parameters do not
    // move u*_0.
    assert!((g.params[0][2] - 2.0).abs() < 1e-12, "{:?}", g.params);
    assert!(
        g.params[1].iter().all(|v| v.abs() < 1e-13),
        "{:?}",
        g.params
    );
}

/// Walls `x >= -1` and `x <= 1`, the robot 5 cm from the first at 10 m/s towards it: the
/// first wall's row needs `u_x >= 1500`, the second's allows `u_x <= 2.0195`.
fn opposing_walls(mode: FilterMode) -> (SafetyFilter<DoubleIntegrator2D, Shape, 4, 2>, [f64; 4]) {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let walls = vec![wall([1.0, 0.0], -1.0), wall([-1.0, 0.0], -1.0)];
    let config = FilterConfig {
        mode,
        rows: OFF,
        eps: 0.1,
        pole_cap: f64::INFINITY,
    };
    let f = SafetyFilter::new(di, walls, 2, &[300.0, 300.0, 0.1, 0.1], config).unwrap();
    (f, [-0.95, 0.0, -10.0, 0.0])
}

#[test]
fn opposing_walls_are_infeasible_and_fall_back_to_the_slack_qp() {
    let (f, x) = opposing_walls(FilterMode::Hard { fallback_zeta: 1e3 });
    f.check_start(&x).unwrap();
    let out = f.filter(&x, &[0.0, 0.5]).unwrap();
    let (b1, b2) = (out.rows[0].b, out.rows[1].b);
    assert!(
        (b1 + 1500.0).abs() < 1e-9 && (b2 - 2.0195).abs() < 1e-12,
        "{:?}",
        out.rows
    );
    assert!(out.infeasible);
    assert_eq!(out.active, vec![0, 1]);
    // min (u_x - 0)^2 + zeta (d1^2 + d2^2) with d1 = -(u_x + b1), d2 = u_x - b2:
    // u_x = zeta (b2 - b1) / (1 + 2 zeta); u_y = u_nom_y.
    let zeta = 1e3;
    let ux = zeta * (b2 - b1) / (1.0 + 2.0 * zeta);
    assert!((out.u[0] - ux).abs() < 1e-9 * ux, "{} vs {ux}", out.u[0]);
    assert_eq!(out.u[1], 0.5);
    let (d1, d2) = (-(ux + b1), ux - b2);
    assert!(d1 > 700.0 && d2 > 700.0);
    assert!(
        (out.delta[0] - d1).abs() < 1e-9 * d1 && (out.delta[1] - d2).abs() < 1e-9 * d2,
        "{:?}",
        out.delta
    );
    // The slack mode solves the same QP and does not call it infeasible.
    let (fs, _) = opposing_walls(FilterMode::Slack { zeta: 1e3 });
    let outs = fs.filter(&x, &[0.0, 0.5]).unwrap();
    assert!(!outs.infeasible);
    assert!((outs.u[0] - out.u[0]).abs() < 1e-9 * ux);
    // The backward of the fallback is finite and matches finite differences in u_nom_x:
    // du_x/du_nom_x = 1 / (1 + 2 zeta).
    let g = f.backward(&x, &out, &[1.0, 0.0]).unwrap();
    assert!(
        (g.u_nom[0] - 1.0 / (1.0 + 2.0 * zeta)).abs() < 1e-12,
        "{:?}",
        g.u_nom
    );
    assert!(g.x.iter().chain(&g.poles).all(|v| v.is_finite()));
}

#[test]
fn degenerate_row_with_no_input_dependence() {
    // Unicycle at rest inside the unit circle with the heading tangent to the level set:
    // a = L_g L_f h = 0 exactly, b = k0 h = 2 * (-0.75) < 0. The hard QP is infeasible; the
    // fallback keeps u = u_nom and puts the violation in the slack. No NaN anywhere.
    let car = Unicycle::new(0.05, 1).unwrap();
    let c = Shape::Circle(Circle::new(&[0.0, 0.0, 1.0]).unwrap());
    let f = SafetyFilter::new(car, vec![c], 2, &[1.0, 2.0], FilterConfig::default()).unwrap();
    let x = [0.0, 0.5, 0.0, 0.0];
    let out = f.filter(&x, &[0.3, -0.2]).unwrap();
    assert_eq!(
        out.rows,
        vec![ConstraintRow {
            a: [0.0, 0.0],
            b: -1.5
        }]
    );
    assert!(out.infeasible);
    assert_eq!(out.u, [0.3, -0.2]);
    assert!((out.delta[0] - 1.5).abs() < 1e-12, "{:?}", out.delta);
    let g = f.backward(&x, &out, &[1.0, 1.0]).unwrap();
    assert!(
        g.u_nom
            .iter()
            .chain(&g.x)
            .chain(&g.poles)
            .chain(&g.params[0])
            .all(|v| v.is_finite()),
        "{g:?}"
    );
    // Outside (h = 3) the same geometry gives a satisfied row: u = u_nom.
    let out = f.filter(&[0.0, 2.0, 0.0, 0.0], &[0.3, -0.2]).unwrap();
    assert_eq!(
        out.rows,
        vec![ConstraintRow {
            a: [0.0, 0.0],
            b: 6.0
        }]
    );
    assert_eq!((out.u, out.infeasible), ([0.3, -0.2], false));
}

#[test]
fn check_start_errors_with_values() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    // The default config has the sampled-data row and margin 0, so the margin is the floor
    // of a circle (rounding scale 2).
    let floor = 2.0 * MARGIN_FLOOR;
    let inside = |r: Result<(), Error>, want: f64| match r {
        Err(Error::StartInsideObstacle { h }) => {
            assert!((h - want).abs() <= 1e-16, "{h} vs {want}")
        }
        other => panic!("{other:?}"),
    };
    // y = (0.25, 0) inside the circle of radius 0.5: h = 4 / 16 - 1 = -0.75.
    let f = SafetyFilter::new(
        di.clone(),
        vec![circle()],
        2,
        &[6.0, 3.0],
        FilterConfig::default(),
    )
    .unwrap();
    inside(f.check_start(&[0.25, 0.0, 0.0, 0.0]), -0.75 - floor);
    // On the boundary: inside the floor band.
    inside(f.check_start(&[0.5, 0.0, 1.0, 0.0]), -floor);
    // Outside h but inside the margin band: h - margin = 1.25 - 2 (unit circle at 1.5).
    let unit = Shape::Circle(Circle::new(&[0.0, 0.0, 1.0]).unwrap());
    let cfg = FilterConfig {
        rows: RowOptions {
            margin: 2.0,
            sampled_data: true,
        },
        ..FilterConfig::default()
    };
    let fm = SafetyFilter::new(di.clone(), vec![unit], 2, &[6.0, 3.0], cfg).unwrap();
    assert_eq!(
        fm.check_start(&[1.5, 0.0, 0.0, 0.0]),
        Err(Error::StartInsideObstacle { h: -0.75 })
    );
    // y = (-1, 0) at 2 m/s towards the circle: h = 3, h' = -16, b_1 = 16 / (3 - floor) + eps.
    let x = [-1.0, 0.0, 2.0, 0.0];
    let f = SafetyFilter::new(
        di.clone(),
        vec![circle()],
        2,
        &[5.0, 3.0],
        FilterConfig::default(),
    )
    .unwrap();
    let b1 = match f.check_start(&x) {
        Err(Error::PoleBelowBound {
            barrier: 0,
            index: 1,
            pole: 5.0,
            bound,
        }) => bound,
        other => panic!("{other:?}"),
    };
    assert!((b1 - (16.0 / (3.0 - floor) + 0.1)).abs() < 1e-14, "{b1}");
    assert!(
        b1 - (16.0 / 3.0 + 0.1) > 3e-10,
        "the floor is in the bound: {b1}"
    );
    assert_eq!(
        f.check_start(&x).unwrap_err().to_string(),
        format!(
            "barrier 0: pole p1 = 5 is below its validity bound b1 = {b1} at the start state \
             (forward invariance needs p_i >= b_i)"
        )
    );
    // The second barrier's second pole below b_2 = eps.
    let two = vec![circle(), wall([0.0, 1.0], -1.0)];
    let f = SafetyFilter::new(
        di.clone(),
        two,
        2,
        &[6.0, 3.0, 1.0, 0.05],
        FilterConfig::default(),
    )
    .unwrap();
    assert_eq!(
        f.check_start(&x),
        Err(Error::PoleBelowBound {
            barrier: 1,
            index: 2,
            pole: 0.05,
            bound: 0.1
        })
    );
    let f = SafetyFilter::new(
        di,
        vec![circle(), wall([0.0, 1.0], -1.0)],
        2,
        &[6.0, 3.0, 1.0, 0.1],
        FilterConfig::default(),
    )
    .unwrap();
    assert_eq!(f.check_start(&x), Ok(()));
}

#[test]
fn constructor_errors_with_values() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let new = |bars: Vec<Shape>, r: usize, poles: &[f64], cfg: FilterConfig| {
        SafetyFilter::new(di.clone(), bars, r, poles, cfg).map(|_| ())
    };
    let cfg = FilterConfig::default();
    for (i, bad) in [(0, 0.0), (1, -1.0), (1, f64::INFINITY)] {
        let mut p = [1.0, 2.0];
        p[i] = bad;
        assert_eq!(
            new(vec![circle()], 2, &p, cfg),
            Err(Error::InvalidPoles {
                index: i,
                value: bad
            })
        );
    }
    assert!(matches!(
        new(vec![circle()], 2, &[f64::NAN, 1.0], cfg),
        Err(Error::InvalidPoles { index: 0, value }) if value.is_nan()
    ));
    assert_eq!(
        new(vec![circle()], 2, &[1.0, 2.0], cfg).and(new(
            vec![circle(), circle()],
            2,
            &[1.0, 2.0, 3.0, -4.0],
            cfg
        )),
        Err(Error::InvalidPoles {
            index: 3,
            value: -4.0
        })
    );
    assert_eq!(
        new(vec![circle()], 2, &[1.0, 2.0, 3.0], cfg),
        Err(Error::LengthMismatch {
            name: "poles",
            expected: 2,
            got: 3
        })
    );
    let max = ecbf::diffqp::M_MAX;
    assert_eq!(
        new(vec![circle(); max + 1], 2, &vec![1.0; 2 * (max + 1)], cfg),
        Err(Error::TooManyBarriers { got: max + 1, max })
    );
    assert!(new(vec![circle(); max], 2, &vec![1.0; 2 * max], cfg).is_ok());
    assert_eq!(
        new(vec![circle()], 3, &[1.0; 3], cfg),
        Err(Error::OrderMismatch {
            barrier: 3,
            chain: 2
        })
    );
    for r in [0, MAX_ORDER + 1] {
        assert_eq!(
            new(vec![circle()], r, &[], cfg),
            Err(Error::InvalidOrder { r, max: MAX_ORDER })
        );
    }
    let sphere = Shape::Sphere(Sphere::new(&[0.0, 0.0, 0.0, 1.0]).unwrap());
    assert_eq!(
        new(vec![circle(), sphere], 2, &[1.0; 4], cfg),
        Err(Error::DimMismatch {
            barrier: 3,
            system: 2
        })
    );
    let di3 = DoubleIntegrator3D::new(0.02).unwrap();
    assert_eq!(
        SafetyFilter::new(di3, vec![circle()], 2, &[1.0; 2], cfg).map(|_| ()),
        Err(Error::DimMismatch {
            barrier: 2,
            system: 3
        })
    );
    for margin in [-1e-3, f64::INFINITY] {
        let c = FilterConfig {
            rows: RowOptions {
                margin,
                sampled_data: true,
            },
            ..cfg
        };
        assert_eq!(
            new(vec![circle()], 2, &[1.0; 2], c),
            Err(Error::InvalidMargin { margin })
        );
    }
    for eps in [0.0, -0.1, f64::INFINITY] {
        assert_eq!(
            new(vec![circle()], 2, &[1.0; 2], FilterConfig { eps, ..cfg }),
            Err(Error::InvalidEps { eps })
        );
    }
    for mode in [
        FilterMode::Hard { fallback_zeta: 0.0 },
        FilterMode::Slack { zeta: -1.0 },
    ] {
        let value = match mode {
            FilterMode::Hard { fallback_zeta } => fallback_zeta,
            FilterMode::Slack { zeta } => zeta,
        };
        assert_eq!(
            new(vec![circle()], 2, &[1.0; 2], FilterConfig { mode, ..cfg }),
            Err(Error::Qp(QpError::InvalidParameter {
                name: "zeta",
                value,
                reason: "the slack weight must be finite and positive"
            }))
        );
    }
    // A non-chain system accepts any order whose Lie derivatives exist.
    let car = Unicycle::new(0.02, 1).unwrap();
    assert!(SafetyFilter::new(car, vec![circle()], 2, &[1.0; 2], cfg).is_ok());
}

#[test]
fn set_poles_and_set_barrier() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let bars = vec![circle(), wall([0.0, 1.0], -1.0)];
    let mut f = SafetyFilter::new(
        di.clone(),
        bars.clone(),
        2,
        &[1.0, 2.0, 3.0, 4.0],
        hard(OFF),
    )
    .unwrap();
    assert_eq!((f.len(), f.is_empty(), f.order()), (2, false, 2));
    assert_eq!(f.gains(), &[2.0, 3.0, 12.0, 7.0]);
    // A rejected update leaves the filter unchanged.
    assert_eq!(
        f.set_poles(&[1.0, 2.0, 0.0, 4.0]),
        Err(Error::InvalidPoles {
            index: 2,
            value: 0.0
        })
    );
    assert_eq!(
        f.set_poles(&[1.0, 2.0]),
        Err(Error::LengthMismatch {
            name: "poles",
            expected: 4,
            got: 2
        })
    );
    assert_eq!(
        (f.poles(), f.gains()),
        (&[1.0, 2.0, 3.0, 4.0][..], &[2.0, 3.0, 12.0, 7.0][..])
    );
    f.set_poles(&[5.0, 6.0, 7.0, 8.0]).unwrap();
    assert_eq!(
        (f.poles(), f.gains()),
        (&[5.0, 6.0, 7.0, 8.0][..], &[30.0, 11.0, 56.0, 15.0][..])
    );
    let x = [1.0, -0.3, -1.0, 0.5];
    let fresh = SafetyFilter::new(
        di.clone(),
        bars.clone(),
        2,
        &[5.0, 6.0, 7.0, 8.0],
        hard(OFF),
    )
    .unwrap();
    assert_eq!(
        f.filter(&x, &[0.2, -3.0]).unwrap(),
        fresh.filter(&x, &[0.2, -3.0]).unwrap()
    );
    // Replacing a barrier.
    let e = Shape::Ellipse(Ellipse::new([0.1, 0.0, 6.0, 3.0, 0.2]).unwrap());
    f.set_barrier(0, e).unwrap();
    assert_eq!(f.barriers()[0], e);
    let fresh =
        SafetyFilter::new(di, vec![e, bars[1]], 2, &[5.0, 6.0, 7.0, 8.0], hard(OFF)).unwrap();
    assert_eq!(
        f.filter(&x, &[0.2, -3.0]).unwrap(),
        fresh.filter(&x, &[0.2, -3.0]).unwrap()
    );
    assert_eq!(
        f.set_barrier(2, circle()),
        Err(Error::LengthMismatch {
            name: "barrier index",
            expected: 2,
            got: 2
        })
    );
    let sphere = Shape::Sphere(Sphere::new(&[0.0, 0.0, 0.0, 1.0]).unwrap());
    assert_eq!(
        f.set_barrier(1, sphere),
        Err(Error::DimMismatch {
            barrier: 3,
            system: 2
        })
    );
    assert_eq!(f.barriers()[1], bars[1]);
}

/// Which pieces of the piecewise-smooth map `(u_nom, x, p, theta) -> u*` are in use: the
/// active rows, the hard QP's feasibility, and per row whether the sampled-data offset is
/// the smaller one.
type Piece = (Vec<usize>, bool, Vec<bool>);

/// `u_bar . u* + delta_bar . delta*` of the filter rebuilt from flat inputs, and its piece.
#[allow(clippy::too_many_arguments)]
fn evaluate<Sys: System<N, 2> + Clone, const N: usize>(
    sys: &Sys,
    bars: &[Shape],
    cfg: FilterConfig,
    x: &[f64; N],
    u_nom: &[f64; 2],
    poles: &[f64],
    u_bar: &[f64; 2],
    delta_bar: &[f64; 2],
) -> (f64, Piece) {
    let f = SafetyFilter::new(sys.clone(), bars.to_vec(), 2, poles, cfg).unwrap();
    let out = f.filter(x, u_nom).unwrap();
    let rows = bars
        .iter()
        .enumerate()
        .map(|(j, b)| {
            let (_, tape) =
                row_with_gains(sys, b, x, &f.gains()[2 * j..2 * j + 2], &cfg.rows).unwrap();
            tape.sampled_active
        })
        .collect();
    let value = out.u[0] * u_bar[0]
        + out.u[1] * u_bar[1]
        + out.delta[0] * delta_bar[0]
        + out.delta[1] * delta_bar[1];
    (value, (out.active, out.infeasible, rows))
}

/// Central difference (5 points) of a piecewise-smooth function along coordinate `k`, or
/// `None` if a stencil point lies on another piece than the centre.
fn fd_same_piece<F: FnMut(&[f64]) -> (f64, Piece)>(mut f: F, x: &[f64], k: usize) -> Option<f64> {
    let centre = f(x).1;
    let mut same = true;
    let d = common::fd(
        |v| {
            let (value, piece) = f(v);
            same &= piece == centre;
            value
        },
        x,
        k,
    );
    same.then_some(d)
}

/// The backward against central differences in `u_nom`, `x`, the poles and each barrier's
/// parameters (cases whose stencil crosses an active-set change or the sampled-data kink
/// are rejected). With `delta_bar` non-zero (slack mode) it checks `backward_step`'s slack
/// cotangent too. `theta_checked(j, k)` selects the parameters to difference.
#[allow(clippy::too_many_arguments)]
fn check_backward<Sys: System<N, 2> + Clone, const N: usize>(
    sys: &Sys,
    bars: &[Shape],
    cfg: FilterConfig,
    x: &[f64; N],
    u_nom: &[f64; 2],
    poles: &[f64],
    u_bar: &[f64; 2],
    delta_bar: &[f64; 2],
    theta_checked: fn(usize, usize) -> bool,
) -> Result<(), TestCaseError> {
    // The sampled-data offset varies like 1 / h: keep the difference stencil well away
    // from the boundary.
    let clearance = if cfg.rows.sampled_data { 0.05 } else { 1e-3 };
    for b in bars {
        prop_assume!(b.h(x) > clearance);
    }
    let f = SafetyFilter::new(sys.clone(), bars.to_vec(), 2, poles, cfg).unwrap();
    let out = f.filter(x, u_nom).unwrap();
    let scale = 1.0 + out.u[0].abs() + out.u[1].abs();
    // The gradients: backward() for u_bar alone, backward_step() with the slack cotangent.
    let g = f.backward(x, &out, u_bar).unwrap();
    let (mut a, mut b) = ([0.0; 4], [0.0; 2]);
    let blank = RowTape {
        lie: Lie::zeros(2).unwrap(),
        sampled: None,
        sampled_active: false,
    };
    let mut tapes = [blank; 2];
    f.rows_into(x, &mut a, &mut b, &mut tapes).unwrap();
    let qp = EcbfQp::new(2, 2).unwrap();
    let mut sol = qp.solve(u_nom, &[], &[], Mode::Hard, None).unwrap();
    f.solve_into(u_nom, &a, &b, None, &mut sol).unwrap();
    let (mut a_bar, mut b_bar) = ([0.0; 4], [0.0; 2]);
    let (mut x_bar, mut u_nom_bar, mut k_bar) = ([0.0; N], [0.0; 2], [0.0; 4]);
    f.backward_step(
        x,
        &a,
        &tapes,
        &sol,
        u_bar,
        delta_bar,
        (&mut a_bar, &mut b_bar),
        &mut x_bar,
        &mut u_nom_bar,
        &mut k_bar,
    )
    .unwrap();
    let mut p_bar = [0.0; 4];
    for j in 0..2 {
        k_alpha_vjp(
            &poles[2 * j..2 * j + 2],
            &k_bar[2 * j..2 * j + 2],
            &mut p_bar[2 * j..2 * j + 2],
        )
        .unwrap();
    }
    let with_slack = delta_bar.iter().any(|v| *v != 0.0);
    let (gu, gx, gp) = if with_slack {
        (u_nom_bar, x_bar, p_bar.to_vec())
    } else {
        (g.u_nom, g.x, g.poles.clone())
    };
    let tol = 1e-6 * scale;
    let ev =
        |x: &[f64; N], u: &[f64; 2], p: &[f64]| evaluate(sys, bars, cfg, x, u, p, u_bar, delta_bar);
    for k in 0..2 {
        let d = fd_same_piece(|v| ev(x, &arr(v), poles), u_nom, k);
        prop_assume!(d.is_some());
        let d = d.unwrap();
        prop_assert!(
            close(gu[k], d, tol),
            "u_nom[{k}]: {} vs {d} ({out:?})",
            gu[k]
        );
    }
    for k in 0..N {
        let d = fd_same_piece(|v| ev(&arr(v), u_nom, poles), x, k);
        prop_assume!(d.is_some());
        let d = d.unwrap();
        prop_assert!(close(gx[k], d, tol), "x[{k}]: {} vs {d} ({out:?})", gx[k]);
    }
    for k in 0..poles.len() {
        let d = fd_same_piece(|v| ev(x, u_nom, v), poles, k);
        prop_assume!(d.is_some());
        let d = d.unwrap();
        prop_assert!(
            close(gp[k], d, tol),
            "poles[{k}]: {} vs {d} ({out:?})",
            gp[k]
        );
    }
    if with_slack {
        return Ok(());
    }
    for (j, bj) in bars.iter().enumerate() {
        let theta = Barrier::<N>::params(bj).to_vec();
        for k in (0..theta.len()).filter(|&k| theta_checked(j, k)) {
            let d = fd_same_piece(
                |th| {
                    let mut rebuilt = bars.to_vec();
                    rebuilt[j] = Rebuild::<N>::rebuild(bj, th);
                    evaluate(sys, &rebuilt, cfg, x, u_nom, poles, u_bar, delta_bar)
                },
                &theta,
                k,
            );
            prop_assume!(d.is_some());
            let d = d.unwrap();
            prop_assert!(
                close(g.params[j][k], d, tol),
                "barrier {j} theta[{k}]: {} vs {d} ({out:?})",
                g.params[j][k]
            );
        }
    }
    Ok(())
}

/// A nominal control that violates the rows in `which` (0: none, random; 1, 2: that row;
/// 3: both), so that the backward has active rows to go through.
fn aimed_u_nom<Sys: System<N, 2> + Clone, const N: usize>(
    sys: &Sys,
    bars: &[Shape],
    cfg: FilterConfig,
    x: &[f64; N],
    poles: &[f64],
    raw: [f64; 2],
    which: usize,
) -> [f64; 2] {
    let f = SafetyFilter::new(sys.clone(), bars.to_vec(), 2, poles, cfg).unwrap();
    let rows = f.filter(x, &[0.0; 2]).unwrap().rows;
    let push = |j: usize, u: [f64; 2], depth: f64| -> [f64; 2] {
        let (a, b) = (rows[j].a, rows[j].b);
        let aa = a[0] * a[0] + a[1] * a[1];
        if aa == 0.0 {
            return u;
        }
        // Move u along a until a . u + b = -depth |a|.
        let t = (-(depth * aa.sqrt()) - b - a[0] * u[0] - a[1] * u[1]) / aa;
        [u[0] + t * a[0], u[1] + t * a[1]]
    };
    match which {
        0 => raw,
        1 | 2 => push(which - 1, raw, 0.5 + raw[0].abs()),
        _ => {
            let u = push(0, raw, 0.5 + raw[0].abs());
            push(1, u, 0.5 + raw[1].abs())
        }
    }
}

fn ellipse_and_wall() -> impl Strategy<Value = Vec<Shape>> {
    (
        (
            -0.5f64..0.5,
            -0.5f64..0.5,
            3.0f64..12.0,
            3.0f64..12.0,
            -3.2f64..3.2,
        ),
        (-3.2f64..3.2, 0.5f64..2.0, -2.0f64..-0.5),
    )
        .prop_map(|(e, (phi, len, off))| {
            vec![
                Shape::Ellipse(Ellipse::new([e.0, e.1, e.2, e.3, e.4]).unwrap()),
                wall([len * phi.cos(), len * phi.sin()], off),
            ]
        })
}

fn filter_config() -> impl Strategy<Value = FilterConfig> {
    (
        any::<bool>(),
        any::<bool>(),
        prop_oneof![Just(0.0), 0.001f64..0.02],
        10.0f64..1e3,
    )
        .prop_map(|(slack, sampled_data, margin, zeta)| FilterConfig {
            mode: if slack {
                FilterMode::Slack { zeta }
            } else {
                FilterMode::Hard {
                    fallback_zeta: zeta,
                }
            },
            rows: RowOptions {
                margin,
                sampled_data,
            },
            eps: 0.1,
            pole_cap: f64::INFINITY,
        })
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 160,
        max_global_rejects: 20_000,
        ..ProptestConfig::default()
    })]

    #[test]
    fn backward_matches_finite_differences_double_integrator(
        bars in ellipse_and_wall(),
        cfg in filter_config(),
        y in prop::array::uniform2(-1.5f64..1.5),
        v in prop::array::uniform2(-2.0f64..2.0),
        raw in prop::array::uniform2(-8.0f64..8.0),
        which in 0usize..4,
        log_p in prop::collection::vec(-0.3f64..2.5, 4),
        log_dt in -2.0f64..0.0,
        u_bar in prop::array::uniform2(-1.0f64..1.0),
    ) {
        let di = DoubleIntegrator2D::new(10f64.powf(log_dt)).unwrap();
        let poles: Vec<f64> = log_p.iter().map(|v| 10f64.powf(*v)).collect();
        let x = [y[0], y[1], v[0], v[1]];
        let u_nom = aimed_u_nom(&di, &bars, cfg, &x, &poles, raw, which);
        check_backward(&di, &bars, cfg, &x, &u_nom, &poles, &u_bar, &[0.0; 2], |_, _| true)?;
    }

    #[test]
    fn backward_matches_finite_differences_unicycle(
        bars in ellipse_and_wall(),
        cfg in filter_config(),
        y in prop::array::uniform2(-1.5f64..1.5),
        th in -3.2f64..3.2,
        speed in -2.0f64..2.0,
        raw in prop::array::uniform2(-8.0f64..8.0),
        which in 0usize..4,
        poles in prop::collection::vec(0.5f64..10.0, 4),
        u_bar in prop::array::uniform2(-1.0f64..1.0),
    ) {
        let car = Unicycle::new(0.05, 2).unwrap();
        let x = [y[0], y[1], th, speed];
        let u_nom = aimed_u_nom(&car, &bars, cfg, &x, &poles, raw, which);
        check_backward(&car, &bars, cfg, &x, &u_nom, &poles, &u_bar, &[0.0; 2], |_, _| true)?;
    }

    /// Slack mode: `backward_step` with a slack cotangent against differences of
    /// `u_bar . u* + delta_bar . delta*`.
    #[test]
    fn backward_step_slack_cotangent(
        bars in ellipse_and_wall(),
        cfg in filter_config(),
        y in prop::array::uniform2(-1.5f64..1.5),
        v in prop::array::uniform2(-2.0f64..2.0),
        raw in prop::array::uniform2(-8.0f64..8.0),
        which in 0usize..4,
        poles in prop::collection::vec(0.5f64..10.0, 4),
        u_bar in prop::array::uniform2(-1.0f64..1.0),
        delta_bar in prop::array::uniform2(-1.0f64..1.0),
    ) {
        let zeta = match cfg.mode {
            FilterMode::Slack { zeta } | FilterMode::Hard { fallback_zeta: zeta } => zeta,
        };
        let cfg = FilterConfig { mode: FilterMode::Slack { zeta }, ..cfg };
        let di = DoubleIntegrator2D::new(0.05).unwrap();
        let x = [y[0], y[1], v[0], v[1]];
        let u_nom = aimed_u_nom(&di, &bars, cfg, &x, &poles, raw, which);
        check_backward(&di, &bars, cfg, &x, &u_nom, &poles, &u_bar, &delta_bar, |_, _| true)?;
    }

    /// The hard QP's infeasible fallback: parallel opposing walls 2 m apart (any
    /// orientation), the robot fast towards one of them with large poles on it.
    #[test]
    fn backward_of_the_infeasible_fallback(
        phi in -3.2f64..3.2,
        gap in 0.005f64..0.05,
        speed in 5.0f64..15.0,
        drift in -1.0f64..1.0,
        along in -1.0f64..1.0,
        p_near in prop::collection::vec(200.0f64..400.0, 2),
        p_far in prop::collection::vec(0.1f64..0.5, 2),
        raw in prop::array::uniform2(-3.0f64..3.0),
        u_bar in prop::array::uniform2(-1.0f64..1.0),
        zeta in 10.0f64..1e3,
    ) {
        let di = DoubleIntegrator2D::new(0.02).unwrap();
        let n = [phi.cos(), phi.sin()];
        let t = [-n[1], n[0]];
        let bars = vec![wall(n, -1.0), wall([-n[0], -n[1]], -1.0)];
        let mode = FilterMode::Hard { fallback_zeta: zeta };
        let cfg = FilterConfig { mode, rows: OFF, eps: 0.1, pole_cap: f64::INFINITY };
        let poles = [p_near[0], p_near[1], p_far[0], p_far[1]];
        // Position gap inside the first wall's safe side, velocity into that wall.
        let d = -1.0 + gap;
        let x = [
            d * n[0] + along * t[0],
            d * n[1] + along * t[1],
            -speed * n[0] + drift * t[0],
            -speed * n[1] + drift * t[1],
        ];
        let f = SafetyFilter::new(di.clone(), bars.clone(), 2, &poles, cfg).unwrap();
        prop_assume!(f.filter(&x, &raw).unwrap().infeasible);
        // Tilting one wall's normal makes the QP feasible (a huge tangential input): only
        // the offsets keep the piece.
        check_backward(&di, &bars, cfg, &x, &raw, &poles, &u_bar, &[0.0; 2], |_, k| k == 2)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(160))]

    /// `rows_into`, `solve_into` (cold and warm) and `backward_step` give exactly the
    /// numbers of `filter` and `backward`, and `backward_step` adds into its outputs.
    #[test]
    fn hot_path_equals_convenience_methods(
        bars in ellipse_and_wall(),
        cfg in filter_config(),
        y in prop::array::uniform2(-1.5f64..1.5),
        v in prop::array::uniform2(-2.0f64..2.0),
        raw in prop::array::uniform2(-8.0f64..8.0),
        which in 0usize..4,
        poles in prop::collection::vec(0.5f64..10.0, 4),
        u_bar in prop::array::uniform2(-1.0f64..1.0),
    ) {
        let di = DoubleIntegrator2D::new(0.05).unwrap();
        let x = [y[0], y[1], v[0], v[1]];
        let u_nom = aimed_u_nom(&di, &bars, cfg, &x, &poles, raw, which);
        let f = SafetyFilter::new(di.clone(), bars.clone(), 2, &poles, cfg).unwrap();
        let out = f.filter(&x, &u_nom).unwrap();
        let grads = f.backward(&x, &out, &u_bar).unwrap();
        let (mut a, mut b) = ([0.0; 4], [0.0; 2]);
        let blank = RowTape { lie: Lie::zeros(2).unwrap(), sampled: None, sampled_active: false };
        let mut tapes = [blank; 2];
        f.rows_into(&x, &mut a, &mut b, &mut tapes).unwrap();
        for j in 0..2 {
            prop_assert_eq!(out.rows[j], ConstraintRow { a: [a[2 * j], a[2 * j + 1]], b: b[j] });
        }
        let qp = EcbfQp::new(2, 2).unwrap();
        let mut sol = qp.solve(&u_nom, &[], &[], Mode::Hard, None).unwrap();
        let infeasible = f.solve_into(&u_nom, &a, &b, None, &mut sol).unwrap();
        prop_assert_eq!(infeasible, out.infeasible);
        prop_assert_eq!(sol.u(), &out.u[..]);
        prop_assert_eq!(sol.lambda(), &out.lambda[..]);
        prop_assert_eq!(sol.delta().collect::<Vec<_>>(), out.delta.clone());
        prop_assert_eq!(sol.active().iter().collect::<Vec<_>>(), out.active.clone());
        let mut warm = sol;
        f.solve_into(&u_nom, &a, &b, Some(sol.active()), &mut warm).unwrap();
        for i in 0..2 {
            prop_assert!((warm.u()[i] - sol.u()[i]).abs() < 1e-12 * (1.0 + sol.u()[i].abs()));
        }
        let (mut a_bar, mut b_bar) = ([0.0; 4], [0.0; 2]);
        let (mut x_bar, mut u_nom_bar, mut k_bar) = ([0.0; 4], [0.0; 2], [0.0; 4]);
        let scratch = (&mut a_bar[..], &mut b_bar[..]);
        let (xb, ub, kb) = (&mut x_bar, &mut u_nom_bar, &mut k_bar);
        f.backward_step(&x, &a, &tapes, &sol, &u_bar, &[0.0; 2], scratch, xb, ub, kb).unwrap();
        prop_assert_eq!(x_bar, grads.x);
        prop_assert_eq!(u_nom_bar, grads.u_nom);
        let mut p_bar = [0.0; 4];
        for j in 0..2 {
            let s = 2 * j..2 * j + 2;
            k_alpha_vjp(&poles[s.clone()], &k_bar[s.clone()], &mut p_bar[s]).unwrap();
        }
        prop_assert_eq!(&p_bar[..], &grads.poles[..]);
        // backward_step adds into x_bar and k_bar.
        let (mut x2, mut k2) = ([1.0; 4], [1.0; 4]);
        let scratch = (&mut a_bar[..], &mut b_bar[..]);
        let (xb, ub, kb) = (&mut x2, &mut u_nom_bar, &mut k2);
        f.backward_step(&x, &a, &tapes, &sol, &u_bar, &[0.0; 2], scratch, xb, ub, kb).unwrap();
        for i in 0..4 {
            let (dx, dk) = (x2[i] - (1.0 + x_bar[i]), k2[i] - (1.0 + k_bar[i]));
            prop_assert!(dx.abs() <= 1e-14 * (1.0 + x_bar[i].abs()), "x_bar[{i}] {dx}");
            prop_assert!(dk.abs() <= 1e-14 * (1.0 + k_bar[i].abs()), "k_bar[{i}] {dk}");
        }
    }
}

#[test]
fn hot_path_buffer_errors() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let f = SafetyFilter::new(
        di,
        vec![circle(), circle()],
        2,
        &[1.0; 4],
        FilterConfig::default(),
    )
    .unwrap();
    let blank = RowTape {
        lie: Lie::<2>::zeros(2).unwrap(),
        sampled: None,
        sampled_active: false,
    };
    let mut tapes = [blank; 2];
    assert_eq!(
        f.rows_into(
            &[1.0, 0.0, 0.0, 0.0],
            &mut [0.0; 4],
            &mut [0.0; 3],
            &mut tapes
        ),
        Err(Error::LengthMismatch {
            name: "b",
            expected: 2,
            got: 3
        })
    );
    assert!(
        f.rows_into(
            &[1.0, 0.0, 0.0, 0.0],
            &mut [0.0; 3],
            &mut [0.0; 2],
            &mut tapes
        )
        .is_err()
    );
    assert!(
        f.rows_into(
            &[1.0, 0.0, 0.0, 0.0],
            &mut [0.0; 4],
            &mut [0.0; 2],
            &mut tapes[..1]
        )
        .is_err()
    );
    assert!(matches!(
        f.filter(&[f64::NAN, 0.0, 0.0, 0.0], &[0.0; 2]),
        Err(Error::NonFinite {
            name: "x",
            index: 0,
            ..
        })
    ));
    // A non-finite nominal control is the QP's error.
    assert!(matches!(
        f.filter(&[1.0, 0.0, 0.0, 0.0], &[f64::NAN, 0.0]),
        Err(Error::Qp(_))
    ));
}

#[test]
fn rows_into_names_the_wrong_buffer() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let f = SafetyFilter::new(
        di,
        vec![circle(), circle()],
        2,
        &[1.0; 4],
        FilterConfig::default(),
    )
    .unwrap();
    let blank = RowTape {
        lie: Lie::<2>::zeros(2).unwrap(),
        sampled: None,
        sampled_active: false,
    };
    let mut tapes = [blank; 2];
    let x = [1.0, 0.0, 0.0, 0.0];
    for err in [
        f.rows_into(&x, &mut [0.0; 3], &mut [0.0; 2], &mut tapes),
        f.rows_into(&x, &mut [0.0; 4], &mut [0.0; 2], &mut tapes[..1]),
    ] {
        match err {
            Err(Error::LengthMismatch { expected, got, .. }) => assert_ne!(expected, got),
            other => panic!("{other:?}"),
        }
    }
}
