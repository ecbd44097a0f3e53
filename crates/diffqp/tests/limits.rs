//! Input limits `u_min <= u <= u_max` in the ECBF-QP: hand-computed closed forms (one row
//! with one limit binding, a coordinate that crosses both of its limits along the
//! multiplier path, `u_min = u_max`, infinite limits), gradients against the hand
//! derivation and one-sided differences, agreement with the dense path and with clarabel
//! on the same QP written out, and the validation of the limits.

mod common;

use common::{dot, ecbf_as_dense_limited, max_abs, one_sided, proptest_config, solve};
use diffqp::{
    EcbfGrads, EcbfQp, EcbfSolution, InputLimits, Mode, QpError, Settings, Status, solve_clarabel,
};
use proptest::collection::vec;
use proptest::prelude::*;

const INF: f64 = f64::INFINITY;

fn limited(d: usize, m: usize, lo: &[f64], hi: &[f64]) -> EcbfQp {
    EcbfQp::new(d, m)
        .unwrap()
        .with_limits(InputLimits::new(lo, hi).unwrap())
        .unwrap()
}

/// `(u_perf_bar, a_bar, b_bar, u_min_bar, u_max_bar)`.
type Grads = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

/// The gradients of `l = u_bar . u + delta_bar . delta`.
fn grads(qp: &EcbfQp, sol: &EcbfSolution, a: &[f64], u_bar: &[f64], delta_bar: &[f64]) -> Grads {
    let (d, m) = (sol.d(), sol.m());
    let (mut up, mut ab, mut bb, mut lo, mut hi) = (
        vec![0.0; d],
        vec![0.0; m * d],
        vec![0.0; m],
        vec![0.0; d],
        vec![0.0; d],
    );
    let g = EcbfGrads {
        u_perf: &mut up,
        a: &mut ab,
        b: &mut bb,
        u_min: &mut lo,
        u_max: &mut hi,
    };
    qp.backward_full(sol, a, u_bar, delta_bar, g).unwrap();
    (up, ab, bb, lo, hi)
}

#[test]
fn one_row_with_one_limit_binding() {
    // u_0 + u_1 >= 3 from u_perf = 0 with u_0 <= 1: without the limit u = (1.5, 1.5); with
    // it u_0 = 1, u_1 = 2 = lambda / 2, so lambda = 4 and mu_upper_0 = lambda - 2 u_0 = 2.
    let qp = limited(2, 1, &[-INF, -INF], &[1.0, INF]);
    let (u_perf, a, b) = ([0.0, 0.0], [1.0, 1.0], [-3.0]);
    let sol = qp.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap();
    assert_eq!(sol.u(), &[1.0, 2.0]);
    assert_eq!(sol.lambda(), &[4.0]);
    assert_eq!(
        (sol.mu_upper(), sol.mu_lower()),
        (&[2.0, 0.0][..], &[0.0, 0.0][..])
    );
    assert_eq!(sol.status(), Status::Optimal);
    assert!(sol.active().contains(0) && sol.active_bounds().upper(0));
    assert_eq!(sol.active_bounds().len(), 1);
    // l = u_1 = (-b - a_0 u_max_0) / a_1: dl/db = -1, dl/du_max_0 = -1,
    // dl/da = (-u_0, -u_1) / a_1 = (-1, -2), nothing through u_perf.
    let (up, ab, bb, lo, hi) = grads(&qp, &sol, &a, &[0.0, 1.0], &[]);
    assert_eq!(
        (up, ab, bb, lo, hi),
        (
            vec![0.0, 0.0],
            vec![-1.0, -2.0],
            vec![-1.0],
            vec![0.0, 0.0],
            vec![-1.0, 0.0]
        )
    );
    // Slack mode, zeta = 3: 1 + lambda / 2 + lambda / 6 = 3, lambda = 3, u_1 = 1.5,
    // delta = 0.5, mu_upper_0 = lambda - 2 = 1.
    let sol = qp.solve(&u_perf, &a, &b, Mode::Slack(3.0), None).unwrap();
    for (got, want) in [
        (sol.u()[0], 1.0),
        (sol.u()[1], 1.5),
        (sol.lambda()[0], 3.0),
        (sol.delta().next().unwrap(), 0.5),
        (sol.mu_upper()[0], 1.0),
    ] {
        assert!((got - want).abs() < 1e-15, "{sol:?}");
    }
    // l = u_1: with u_0 fixed, u_1 = (3 - 1) * 3 / 4 on this piece, so dl/db = -3/4 and
    // dl/du_max_0 = -3/4.
    let (_, _, bb, _, hi) = grads(&qp, &sol, &a, &[0.0, 1.0], &[0.0]);
    assert!(
        (bb[0] + 0.75).abs() < 1e-15 && (hi[0] + 0.75).abs() < 1e-15,
        "{bb:?} {hi:?}"
    );
}

/// A solution reused across solvers (a tape slot): solved with binding limits, then in
/// place by a solver without limits, it equals a fresh solve and reports no limits.
#[test]
fn a_solution_reused_without_limits_forgets_them() {
    let boxed = limited(2, 1, &[-INF, -INF], &[1.0, INF]);
    let (u_perf, a, b) = ([0.0, 0.0], [1.0, 1.0], [-3.0]);
    let mut sol = boxed
        .solve(&u_perf, &a, &b, Mode::Slack(3.0), None)
        .unwrap();
    assert_eq!(sol.mu_upper()[0], 1.0);
    let free = EcbfQp::new(2, 1).unwrap();
    free.solve_in_place(&u_perf, &a, &b, Mode::Slack(3.0), None, &mut sol)
        .unwrap();
    let fresh = free.solve(&u_perf, &a, &b, Mode::Slack(3.0), None).unwrap();
    assert_eq!(sol, fresh);
    assert!(!sol.has_limits());
    assert_eq!(
        (sol.mu_lower(), sol.mu_upper()),
        (&[0.0; 2][..], &[0.0; 2][..])
    );
    assert_eq!(sol.active_bounds().len(), 0);
    // zeta = 3 without the limit: u = (lambda / 2) (1, 1), delta = lambda / 6 and
    // u_0 + u_1 + delta = 3, so lambda = 18 / 7 and delta = 3 / 7.
    let (lambda, delta) = (sol.lambda()[0], sol.delta().collect::<Vec<_>>());
    assert!((lambda - 18.0 / 7.0).abs() < 1e-15, "{sol:?}");
    assert_eq!(delta, [lambda * (0.5 / 3.0)]);
    assert!((delta[0] - 3.0 / 7.0).abs() < 1e-15);
    // And back: solved again with the limits, the same slot equals a fresh boxed solve.
    boxed
        .solve_in_place(&u_perf, &a, &b, Mode::Hard, None, &mut sol)
        .unwrap();
    assert_eq!(sol, boxed.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap());
    assert_eq!((sol.mode(), sol.mu_upper()), (Mode::Hard, &[2.0, 0.0][..]));
    assert_eq!(sol.delta().collect::<Vec<_>>(), [0.0]);
}

#[test]
fn a_coordinate_crosses_both_of_its_limits() {
    // u_perf = (-3, -3), u_0 in [-1, 1], u_0 + u_1 >= 2.5. Along lambda, u_0 is clipped at
    // u_min until lambda = 4, free until 8, clipped at u_max after; g(8) = -0.5 < 0, so the
    // root is on the last piece: 1 + (-3 + lambda / 2) = 2.5, lambda = 9, u = (1, 1.5),
    // mu_upper_0 = lambda + 2 (u_perf_0 - 1) = 1.
    let qp = limited(2, 1, &[-1.0, -INF], &[1.0, INF]);
    let (u_perf, a, b) = ([-3.0, -3.0], [1.0, 1.0], [-2.5]);
    let sol = qp.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap();
    assert_eq!(sol.u(), &[1.0, 1.5]);
    assert_eq!(sol.lambda(), &[9.0]);
    assert_eq!(
        (sol.mu_upper(), sol.mu_lower()),
        (&[1.0, 0.0][..], &[0.0, 0.0][..])
    );
    assert!(sol.active_bounds().upper(0) && !sol.active_bounds().lower(0));
    // Without the row, u_perf is clipped at u_min: mu_lower_0 = 2 (u_min - u_perf) = 4.
    let sol = qp.solve(&u_perf, &a, &[10.0], Mode::Hard, None).unwrap();
    assert_eq!(sol.u(), &[-1.0, -3.0]);
    assert_eq!(
        (sol.lambda(), sol.mu_lower()),
        (&[0.0][..], &[4.0, 0.0][..])
    );
    assert!(sol.active_bounds().lower(0) && sol.active().is_empty());
    // l = u_0 + u_1: dl/du_min_0 = 1, dl/du_perf = (0, 1).
    let (up, _, _, lo, hi) = grads(&qp, &sol, &a, &[1.0, 1.0], &[]);
    assert_eq!(
        (up, lo, hi),
        (vec![0.0, 1.0], vec![1.0, 0.0], vec![0.0, 0.0])
    );
}

#[test]
fn equal_limits_fix_a_coordinate() {
    // u_0 = 0.5 fixed, u_0 + u_1 >= 2 from u_perf = 0: u_1 = 1.5 = lambda / 2, lambda = 3.
    // Stationarity: mu_upper_0 - mu_lower_0 = lambda + 2 (u_perf_0 - 0.5) = 2, so the upper
    // side carries mu = 2 and the lower side is weakly active: status Degenerate.
    let qp = limited(2, 1, &[0.5, -INF], &[0.5, INF]);
    let (u_perf, a, b) = ([0.0, 0.0], [1.0, 1.0], [-2.0]);
    let sol = qp.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap();
    assert_eq!(sol.u(), &[0.5, 1.5]);
    assert_eq!(sol.lambda(), &[3.0]);
    assert_eq!(
        (sol.mu_upper(), sol.mu_lower()),
        (&[2.0, 0.0][..], &[0.0, 0.0][..])
    );
    assert_eq!(sol.status(), Status::Degenerate);
    assert!(sol.active_bounds().upper(0) && !sol.active_bounds().lower(0));
    // l = u_1 = 2 - u_0: only the side with the multiplier gets the gradient (the weakly
    // active side is treated as inactive); moving both limits together by t gives
    // du_1/dt = -1 = u_min_bar + u_max_bar.
    let (_, _, bb, lo, hi) = grads(&qp, &sol, &a, &[0.0, 1.0], &[]);
    assert_eq!((bb, lo, hi), (vec![-1.0], vec![0.0, 0.0], vec![-1.0, 0.0]));
    let u1 = |t: f64| {
        let qp = limited(2, 1, &[0.5 + t, -INF], &[0.5 + t, INF]);
        qp.solve(&u_perf, &a, &b, Mode::Hard, None).unwrap().u()[1]
    };
    let (right, left) = one_sided(u1, 1e-6);
    assert!((right + 1.0).abs() < 1e-8 && (left + 1.0).abs() < 1e-8);
    // The same in the dense form: one of the two opposite rows carries the multiplier.
    let (dense, rows) = ecbf_as_dense_limited(
        &u_perf,
        &a,
        &b,
        Mode::Hard,
        Some((&[0.5, -INF], &[0.5, INF])),
    );
    assert_eq!(rows, vec![(0, true), (0, false)]);
    let generic = solve(&dense).unwrap();
    assert_eq!(generic.status(), Status::Degenerate);
    assert!((generic.lambda()[1] - 2.0).abs() < 1e-14 && generic.lambda()[2] == 0.0);
}

#[test]
fn infinite_limits_change_nothing() {
    let free = EcbfQp::new(2, 3).unwrap();
    let inf = limited(2, 3, &[-INF, -INF], &[INF, INF]);
    let (u_perf, a, b) = (
        [0.3, -0.4],
        [1.0, 0.5, -0.2, 1.0, 0.7, -1.0],
        [-1.0, 0.2, -0.3],
    );
    for mode in [Mode::Hard, Mode::Slack(10.0)] {
        for m in [1, 3] {
            let s = free
                .solve(&u_perf, &a[..2 * m], &b[..m], mode, None)
                .unwrap();
            let t = inf
                .solve(&u_perf, &a[..2 * m], &b[..m], mode, None)
                .unwrap();
            assert_eq!(
                (s.u(), s.lambda(), s.delta().collect::<Vec<_>>()),
                (t.u(), t.lambda(), t.delta().collect::<Vec<_>>())
            );
            assert_eq!((s.active(), s.status()), (t.active(), t.status()));
            assert!(t.active_bounds().is_empty() && t.has_limits() && !s.has_limits());
            let db = vec![0.3; m];
            let g1 = grads(&free, &s, &a[..2 * m], &[1.0, -1.0], &db);
            let g2 = grads(&inf, &t, &a[..2 * m], &[1.0, -1.0], &db);
            assert_eq!(g1, g2);
        }
    }
    // One-sided: u_0 >= 0 only, no rows: u = clip(u_perf), mu_lower_0 = 2.
    let qp = limited(2, 0, &[0.0, -INF], &[INF, INF]);
    let sol = qp.solve(&[-1.0, 2.0], &[], &[], Mode::Hard, None).unwrap();
    assert_eq!(
        (sol.u(), sol.mu_lower()),
        (&[0.0, 2.0][..], &[2.0, 0.0][..])
    );
    let (up, _, _, lo, _) = grads(&qp, &sol, &[], &[1.0, 1.0], &[]);
    assert_eq!((up, lo), (vec![0.0, 1.0], vec![1.0, 0.0]));
}

#[test]
fn limits_are_validated() {
    assert_eq!(
        InputLimits::new(&[0.0, 1.0], &[1.0, 0.5]),
        Err(QpError::InvalidLimits {
            index: 1,
            u_min: 1.0,
            u_max: 0.5
        })
    );
    for (lo, hi) in [(f64::NAN, 1.0), (0.0, f64::NAN), (INF, INF), (-INF, -INF)] {
        assert!(matches!(
            InputLimits::new(&[lo], &[hi]),
            Err(QpError::InvalidLimits { index: 0, .. })
        ));
    }
    assert_eq!(
        InputLimits::new(&[0.0], &[1.0, 2.0]),
        Err(QpError::Dimension {
            name: "u_max",
            expected: 1,
            got: 2
        })
    );
    assert!(matches!(
        InputLimits::new(&[], &[]),
        Err(QpError::InvalidParameter { name: "d", .. })
    ));
    let err = EcbfQp::new(2, 1)
        .unwrap()
        .with_limits(InputLimits::new(&[0.0; 3], &[1.0; 3]).unwrap())
        .unwrap_err();
    assert_eq!(
        err,
        QpError::Dimension {
            name: "limits",
            expected: 2,
            got: 3
        }
    );
    assert_eq!(err.to_string(), "limits has length 3, expected 2");
    assert_eq!(
        InputLimits::new(&[2.0], &[1.0]).unwrap_err().to_string(),
        "input limits at index 0 are invalid: u_min = 2, u_max = 1 (need u_min <= u_max, u_min < inf, u_max > -inf, no NaN)"
    );
    let lim = InputLimits::new(&[-1.0, 0.0], &[1.0, INF]).unwrap();
    assert_eq!(
        (lim.u_min(), lim.u_max(), lim.d()),
        (&[-1.0, 0.0][..], &[1.0, INF][..], 2)
    );
    let qp = EcbfQp::new(2, 1).unwrap().with_limits(lim).unwrap();
    assert_eq!(qp.limits(), Some(&lim));
    assert_eq!(EcbfQp::new(2, 1).unwrap().limits(), None);
}

/// Random instances with limits: the structured solution against clarabel's interior
/// point on the same QP written out (objective to `1e-7`, `u` to `1e-6`, which is about
/// clarabel's accuracy).
#[test]
fn clarabel_agrees_with_limits() {
    let limits = prop_oneof![
        1 => Just((f64::NEG_INFINITY, f64::INFINITY)),
        4 => (-1.5..0.5f64, 0.2..2.5f64).prop_map(|(lo, w)| (lo, lo + w)),
        1 => (-1.0..1.0f64).prop_map(|v| (v, v)),
    ];
    let case = (1..=4usize, 0..=8usize).prop_flat_map(move |(d, m)| {
        (
            Just(d),
            vec(-2.0..2.0f64, d),
            vec(-3.0..3.0f64, m * d),
            vec(-2.0..2.0f64, m),
            vec(limits.clone(), d),
            prop::bool::ANY,
        )
    });
    proptest!(proptest_config(300, "proptest-regressions/limits_clarabel.txt"),
        |((d, u_perf, a, offset, lims, hard) in case)| {
        let m = offset.len();
        let b: Vec<f64> = (0..m).map(|j| offset[j] - dot(&a[j * d..(j + 1) * d], &u_perf)).collect();
        let (lo, hi): (Vec<f64>, Vec<f64>) = lims.into_iter().unzip();
        let mode = if hard { Mode::Hard } else { Mode::Slack(10.0) };
        let qp = limited(d, m, &lo, &hi);
        let (dense, _) = ecbf_as_dense_limited(&u_perf, &a, &b, mode, Some((&lo, &hi)));
        let cl = solve_clarabel(&dense.view(), &Settings::default());
        match qp.solve(&u_perf, &a, &b, mode, None) {
            Ok(sol) => {
                let cl = cl.unwrap();
                let mut z = sol.u().to_vec();
                if !hard {
                    z.extend(sol.delta());
                }
                let (obj, obj_cl) = (dense.view().objective(&z), dense.view().objective(cl.z()));
                prop_assert!((obj - obj_cl).abs() < 1e-7 * (1.0 + obj.abs()), "{obj} vs clarabel {obj_cl}");
                let scale = 1.0 + max_abs(&z);
                for (x, y) in sol.u().iter().zip(cl.z()) {
                    prop_assert!((x - y).abs() < 1e-6 * scale, "u {:?} vs clarabel {:?}", sol.u(), cl.z());
                }
            }
            Err(QpError::Infeasible(_)) => {
                prop_assert!(hard);
                prop_assert!(matches!(cl, Err(QpError::Infeasible(_))), "clarabel {cl:?}");
            }
            Err(e) => prop_assert!(false, "{e}"),
        }
    });
}
