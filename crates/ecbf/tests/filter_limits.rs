//! The `SafetyFilter` with input limits: hand-checked outputs (clipping far from the
//! obstacle, a row and a limit active together, braking beyond the limit falls back to the
//! slack QP and says so), limits never exceeded (property), the backward (hot path and
//! convenience, with the limits' gradients) against central finite differences, and the
//! limit errors.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{arr, close};
use dynamics::DoubleIntegrator2D;
use ecbf::diffqp::{EcbfQp, Mode, QpError};
use ecbf::{
    Circle, Error, FilterConfig, FilterMode, Lie, RowOptions, RowTape, SafetyFilter, Shape,
};
use proptest::prelude::*;

type Filter = SafetyFilter<DoubleIntegrator2D, Shape, 4, 2>;

fn circle(cx: f64, cy: f64, r: f64) -> Shape {
    Shape::Circle(Circle::new(&[cx, cy, r]).unwrap())
}

fn filter(
    poles: &[f64],
    bars: Vec<Shape>,
    lo: [f64; 2],
    hi: [f64; 2],
    cfg: FilterConfig,
) -> Filter {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    SafetyFilter::new(di, bars, 2, poles, cfg)
        .unwrap()
        .with_limits(lo, hi)
        .unwrap()
}

const PLAIN: RowOptions = RowOptions {
    margin: 0.0,
    sampled_data: false,
};

fn plain() -> FilterConfig {
    FilterConfig {
        rows: PLAIN,
        ..FilterConfig::default()
    }
}

#[test]
fn clips_far_from_the_obstacle() {
    let f = filter(
        &[6.0, 3.0],
        vec![circle(0.0, 0.0, 0.5)],
        [-1.0, -2.0],
        [1.0, 2.0],
        plain(),
    );
    let out = f.filter(&[-5.0, 0.0, 0.0, 0.0], &[3.0, -3.0]).unwrap();
    assert_eq!(out.u, [1.0, -2.0]);
    assert_eq!(out.saturated, vec![0, 1]);
    assert!(out.active.is_empty() && !out.infeasible);
    // The gradient of u_bar . u* goes to the limits, not to u_nom.
    let g = f
        .backward(&[-5.0, 0.0, 0.0, 0.0], &out, &[0.5, 0.25])
        .unwrap();
    assert_eq!(g.u_nom, [0.0, 0.0]);
    assert_eq!(g.u_max, [0.5, 0.0]);
    assert_eq!(g.u_min, [0.0, 0.25]);
    assert_eq!(g.x, [0.0; 4]);
    assert_eq!(g.poles, vec![0.0, 0.0]);
    // Within the limits nothing changes and the gradient passes through.
    let out = f.filter(&[-5.0, 0.0, 0.0, 0.0], &[0.5, -1.5]).unwrap();
    assert_eq!(out.u, [0.5, -1.5]);
    assert!(out.saturated.is_empty());
    let g = f
        .backward(&[-5.0, 0.0, 0.0, 0.0], &out, &[0.5, 0.25])
        .unwrap();
    assert_eq!(g.u_nom, [0.5, 0.25]);
    assert_eq!((g.u_min, g.u_max), ([0.0; 2], [0.0; 2]));
}

#[test]
fn row_and_limit_active_together() {
    // At (-1, 0) moving right at 1 m/s with p = (2, 2), the circle's barrier
    // h = |p - c|^2 / r^2 - 1 = 3, h' = 2 x vx / r^2 = -8, h'' = (2 vx^2 + 2 x ux) / r^2
    // = 8 - 8 ux; the row h'' + (p1 + p2) h' + p1 p2 h = 8 - 8 ux - 32 + 12 >= 0 gives
    // ux <= -1.5. The nominal pushes right, and up beyond the limit in y.
    let f = filter(
        &[2.0, 2.0],
        vec![circle(0.0, 0.0, 0.5)],
        [-10.0, -0.5],
        [10.0, 0.5],
        plain(),
    );
    let x = [-1.0, 0.0, 1.0, 0.0];
    let out = f.filter(&x, &[1.0, 3.0]).unwrap();
    let row = &out.rows[0];
    assert!(
        close(row.a[0], -8.0, 1e-12) && close(row.a[1], 0.0, 1e-12),
        "{row:?}"
    );
    assert!(close(row.b, -12.0, 1e-12), "{row:?}");
    assert!(close(out.u[0], -1.5, 1e-12), "{:?}", out.u);
    assert_eq!(out.u[1], 0.5);
    assert_eq!(out.active, vec![0]);
    assert_eq!(out.saturated, vec![1]);
    assert!(!out.infeasible);
}

#[test]
fn braking_beyond_the_limit_falls_back_and_says_so() {
    // Same state, |u_x| <= 1: the row needs u_x <= -1.5, the hard QP is infeasible.
    let f = filter(
        &[2.0, 2.0],
        vec![circle(0.0, 0.0, 0.5)],
        [-1.0, -1.0],
        [1.0, 1.0],
        plain(),
    );
    let x = [-1.0, 0.0, 1.0, 0.0];
    let out = f.filter(&x, &[1.0, 0.0]).unwrap();
    assert!(out.infeasible);
    assert_eq!(out.u[0], -1.0, "the limit is never softened: {:?}", out.u);
    assert!(out.delta[0] > 0.0);
    // The slack QP as the only mode: feasible by construction, the same answer.
    let mut g = f.clone();
    g.set_mode(FilterMode::Slack { zeta: 1e3 }).unwrap();
    let s = g.filter(&x, &[1.0, 0.0]).unwrap();
    assert!(!s.infeasible);
    assert_eq!(s.u, out.u);
    // Smaller poles ask for less braking: p = (1, 1) gives 8 - 8 ux - 16 + 3 >= 0, i.e.
    // u_x <= -0.625, within the limit.
    let mut f = f;
    f.set_poles(&[1.0, 1.0]).unwrap();
    let out = f.filter(&x, &[1.0, 0.0]).unwrap();
    assert!(!out.infeasible);
    assert!(close(out.u[0], -0.625, 1e-12), "{:?}", out.u);
}

#[test]
fn limit_errors_name_the_values() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let f = SafetyFilter::new(di, vec![circle(0.0, 0.0, 0.5)], 2, &[2.0, 2.0], plain()).unwrap();
    let err = f.clone().with_limits([1.0, 0.0], [0.0, 1.0]).unwrap_err();
    assert!(
        matches!(err, Error::Qp(QpError::InvalidLimits { index: 0, u_min, u_max }) if u_min == 1.0 && u_max == 0.0),
        "{err:?}"
    );
    let err = f
        .clone()
        .with_limits([0.0, f64::NAN], [1.0, 1.0])
        .unwrap_err();
    assert!(
        matches!(err, Error::Qp(QpError::InvalidLimits { index: 1, .. })),
        "{err:?}"
    );
    assert!(err.to_string().contains("NaN"), "{err}");
    // One-sided and fixed limits are accepted.
    let g = f
        .clone()
        .with_limits([f64::NEG_INFINITY, 0.25], [0.0, 0.25])
        .unwrap();
    assert_eq!(g.limits().unwrap().0, &[f64::NEG_INFINITY, 0.25]);
    let out = g.filter(&[-5.0, 0.0, 0.0, 0.0], &[3.0, -3.0]).unwrap();
    assert_eq!(out.u, [0.0, 0.25]);
    assert!(f.limits().is_none());
}

/// `u_bar . u*` and the piece (active rows, saturated coordinates, infeasibility).
type Piece = (Vec<usize>, Vec<usize>, bool);

#[allow(clippy::too_many_arguments)]
fn evaluate(
    bars: &[Shape],
    cfg: FilterConfig,
    x: &[f64; 4],
    u_nom: &[f64; 2],
    poles: &[f64],
    lo: [f64; 2],
    hi: [f64; 2],
    u_bar: &[f64; 2],
) -> (f64, Piece) {
    let f = filter(poles, bars.to_vec(), lo, hi, cfg);
    let out = f.filter(x, u_nom).unwrap();
    (
        out.u[0] * u_bar[0] + out.u[1] * u_bar[1],
        (out.active, out.saturated, out.infeasible),
    )
}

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

fn config() -> impl Strategy<Value = FilterConfig> {
    (prop::bool::ANY, prop::bool::ANY).prop_map(|(sampled, slack)| FilterConfig {
        rows: RowOptions {
            margin: 0.0,
            sampled_data: sampled,
        },
        mode: if slack {
            FilterMode::Slack { zeta: 50.0 }
        } else {
            FilterMode::Hard {
                fallback_zeta: 50.0,
            }
        },
        ..FilterConfig::default()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// The output never leaves the box, whatever the rows ask for.
    #[test]
    fn never_beyond_the_limits(
        x in prop::array::uniform4(-3.0..3.0f64),
        u_nom in prop::array::uniform2(-20.0..20.0f64),
        poles in prop::collection::vec(0.2..30.0f64, 4),
        lim in prop::array::uniform2(0.05..5.0f64),
        cfg in config(),
    ) {
        let bars = vec![circle(0.0, 0.0, 0.5), circle(1.5, 0.5, 0.4)];
        for b in &bars {
            prop_assume!(ecbf::Barrier::<4>::h(b, &x) > 1e-3);
        }
        let f = filter(&poles, bars, [-lim[0], -lim[1]], lim, cfg);
        let out = f.filter(&x, &u_nom).unwrap();
        for i in 0..2 {
            prop_assert!(out.u[i].abs() <= lim[i], "u[{i}] = {} beyond {}", out.u[i], lim[i]);
        }
    }

    /// The backward with limits against central differences in u_nom, x, the poles and
    /// the limits; backward_step (the hot path) gives the same u_nom, x and pole gradients.
    #[test]
    fn backward_with_limits_matches_finite_differences(
        pos in prop::array::uniform2(-2.5..-0.8f64),
        vel in prop::array::uniform2(-1.0..3.0f64),
        u_nom in prop::array::uniform2(-6.0..6.0f64),
        poles in prop::collection::vec(0.5..8.0f64, 4),
        lim in prop::array::uniform2(0.3..4.0f64),
        u_bar in prop::array::uniform2(-1.0..1.0f64),
        cfg in config(),
    ) {
        let bars = vec![circle(0.0, 0.0, 0.5), circle(-0.5, 1.2, 0.4)];
        let x = [pos[0], pos[1], vel[0], vel[1]];
        for b in &bars {
            prop_assume!(ecbf::Barrier::<4>::h(b, &x) > 0.05);
        }
        let (lo, hi) = ([-lim[0], -lim[1]], lim);
        let f = filter(&poles, bars.clone(), lo, hi, cfg);
        let out = f.filter(&x, &u_nom).unwrap();
        let g = f.backward(&x, &out, &u_bar).unwrap();
        let tol = 1e-6 * (1.0 + out.u[0].abs() + out.u[1].abs());
        let ev = |x: &[f64; 4], u: &[f64; 2], p: &[f64], lo: [f64; 2], hi: [f64; 2]| {
            evaluate(&bars, cfg, x, u, p, lo, hi, &u_bar)
        };
        for k in 0..2 {
            let d = fd_same_piece(|v| ev(&x, &arr(v), &poles, lo, hi), &u_nom, k);
            prop_assume!(d.is_some());
            prop_assert!(close(g.u_nom[k], d.unwrap(), tol), "u_nom[{k}] {} vs {:?} {out:?}", g.u_nom[k], d);
            let d = fd_same_piece(|v| ev(&x, &u_nom, &poles, arr(v), hi), &lo, k);
            prop_assume!(d.is_some());
            prop_assert!(close(g.u_min[k], d.unwrap(), tol), "u_min[{k}] {} vs {:?} {out:?}", g.u_min[k], d);
            let d = fd_same_piece(|v| ev(&x, &u_nom, &poles, lo, arr(v)), &hi, k);
            prop_assume!(d.is_some());
            prop_assert!(close(g.u_max[k], d.unwrap(), tol), "u_max[{k}] {} vs {:?} {out:?}", g.u_max[k], d);
        }
        for k in 0..4 {
            let d = fd_same_piece(|v| ev(&arr(v), &u_nom, &poles, lo, hi), &x, k);
            prop_assume!(d.is_some());
            prop_assert!(close(g.x[k], d.unwrap(), tol), "x[{k}] {} vs {:?} {out:?}", g.x[k], d);
            let d = fd_same_piece(|v| ev(&x, &u_nom, v, lo, hi), &poles, k);
            prop_assume!(d.is_some());
            prop_assert!(close(g.poles[k], d.unwrap(), tol), "poles[{k}] {} vs {:?} {out:?}", g.poles[k], d);
        }
        // The hot path.
        let (mut a, mut b) = ([0.0; 4], [0.0; 2]);
        let blank = RowTape { lie: Lie::zeros(2).unwrap(), sampled: None, sampled_active: false };
        let mut tapes = [blank; 2];
        f.rows_into(&x, &mut a, &mut b, &mut tapes).unwrap();
        let (mut a_bar, mut b_bar) = ([0.0; 4], [0.0; 2]);
        let (mut x_bar, mut u_nom_bar, mut k_bar) = ([0.0; 4], [0.0; 2], [0.0; 4]);
        let mut qp_sol = EcbfQp::new(2, 2).unwrap().solve(&u_nom, &[], &[], Mode::Hard, None).unwrap();
        let infeasible = f.solve_into(&u_nom, &a, &b, None, &mut qp_sol).unwrap();
        prop_assert_eq!(infeasible, out.infeasible);
        f.backward_step(&x, &a, &tapes, &qp_sol, &u_bar, &[], (&mut a_bar, &mut b_bar), &mut x_bar, &mut u_nom_bar, &mut k_bar).unwrap();
        prop_assert_eq!(u_nom_bar, g.u_nom);
        for k in 0..4 {
            prop_assert!(close(x_bar[k], g.x[k], 1e-12 * (1.0 + g.x[k].abs())), "x_bar[{k}]");
        }
    }
}
