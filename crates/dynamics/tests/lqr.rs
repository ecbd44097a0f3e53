//! Continuous-time LQR: closed-form cases, Riccati residual and Hurwitz closed loop for
//! chains and random systems, the feedback and its adjoint, the typed errors, and
//! `lqr_feedback` (the LQR gain of a system linearised at an equilibrium) on the double
//! integrator, the drag point mass and non-equilibrium references.
// Index loops mirror the matrix entries they check.
#![allow(clippy::needless_range_loop)]

mod common;

use dynamics::{
    Controller, DoubleIntegrator2D, DoubleIntegrator3D, Drag, Error, IntegratorChain,
    PointMassDrag, QuadrupleIntegrator2D, System, Unicycle, lqr, lqr_feedback,
};
use faer::Mat;
use proptest::prelude::*;

/// A row-major `rows x cols` matrix as a faer matrix.
fn mat(rows: usize, cols: usize, row_major: &[f64]) -> Mat<f64> {
    assert_eq!(row_major.len(), rows * cols);
    Mat::from_fn(rows, cols, |i, j| row_major[i * cols + j])
}

/// `A` and `B` of a chain as faer matrices.
fn chain_ab<const N: usize, const D: usize>(chain: &IntegratorChain<N, D>) -> (Mat<f64>, Mat<f64>) {
    (mat(N, N, &chain.a_matrix()), mat(N, D, &chain.b_matrix()))
}

fn residual(a: &Mat<f64>, b: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>, p: &Mat<f64>) -> f64 {
    // Independent recomputation with an explicit R^{-1} (R is diagonal in these tests or 1x1).
    let m = r.nrows();
    let rinv = Mat::from_fn(m, m, |i, j| if i == j { 1.0 / r[(i, i)] } else { 0.0 });
    let s = b * &rinv * b.transpose();
    let res = a.transpose() * p + p * a - p * &s * p + q;
    let mut sum = 0.0;
    for i in 0..res.nrows() {
        for j in 0..res.ncols() {
            sum += res[(i, j)] * res[(i, j)];
        }
    }
    sum.sqrt()
}

fn max_real_eig(m: &Mat<f64>) -> f64 {
    m.eigenvalues()
        .unwrap()
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn double_integrator_gain_is_one_sqrt3_per_axis() {
    let chain = DoubleIntegrator2D::new(0.02).unwrap();
    let (a, b) = chain_ab(&chain);
    let sol = lqr(
        a.as_ref(),
        b.as_ref(),
        Mat::<f64>::identity(4, 4).as_ref(),
        Mat::<f64>::identity(2, 2).as_ref(),
    )
    .unwrap();
    let k = sol.k();
    let s3 = 3f64.sqrt();
    // u_x = -(1 px + sqrt(3) vx), u_y = -(1 py + sqrt(3) vy).
    let expect = [[1.0, 0.0, s3, 0.0], [0.0, 1.0, 0.0, s3]];
    for i in 0..2 {
        for j in 0..4 {
            assert!((k[(i, j)] - expect[i][j]).abs() < 1e-10, "K = {k:?}");
        }
    }
    // P = [[sqrt3, 1], [1, sqrt3]] per axis.
    let p = sol.p();
    assert!((p[(0, 0)] - s3).abs() < 1e-10);
    assert!((p[(0, 2)] - 1.0).abs() < 1e-10);
    assert!((p[(2, 2)] - s3).abs() < 1e-10);
    assert!(p[(0, 1)].abs() < 1e-10);
    assert!(sol.abs_residual() < 1e-9);
    assert!(sol.closed_loop_abscissa() < 0.0);
    // lqr_feedback linearises the chain exactly and gives the same gain.
    let (fb, sol2) = lqr_feedback(&chain, &[0.0; 4], &[0.0; 2], &[1.0; 4], &[1.0; 2]).unwrap();
    for i in 0..2 {
        for j in 0..4 {
            assert!(
                (fb.gain()[i][j] - expect[i][j]).abs() < 1e-10,
                "{:?}",
                fb.gain()
            );
            assert_eq!(fb.gain()[i][j], sol2.k()[(i, j)]);
        }
    }
}

#[test]
fn scalar_riccati_closed_form() {
    // x' = a x + b u, cost q x^2 + r u^2: P = r (a + sqrt(a^2 + b^2 q / r)) / b^2.
    for (a, b, q, r) in [
        (1.0, 1.0, 1.0, 1.0),
        (-2.0, 0.5, 3.0, 0.1),
        (0.3, 2.0, 0.0, 4.0),
    ] {
        let m = |v: f64| Mat::from_fn(1, 1, |_, _| v);
        let sol = lqr(m(a).as_ref(), m(b).as_ref(), m(q).as_ref(), m(r).as_ref()).unwrap();
        let p = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
        assert!(
            (sol.p()[(0, 0)] - p).abs() < 1e-10 * p.abs().max(1.0),
            "{a} {b} {q} {r}"
        );
        assert!((sol.k()[(0, 0)] - b * p / r).abs() < 1e-9 * p.abs().max(1.0));
    }
}

/// Riccati residual (recomputed independently) and a Hurwitz closed loop for the chain of
/// order `N / D` with `Q = I`, `R = I`, designed both from its matrices and through
/// `lqr_feedback`.
fn check_chain<const N: usize, const D: usize>() {
    let chain = IntegratorChain::<N, D>::new(0.02).unwrap();
    let (a, b) = chain_ab(&chain);
    let q = Mat::<f64>::identity(N, N);
    let rr = Mat::<f64>::identity(D, D);
    let sol = lqr(a.as_ref(), b.as_ref(), q.as_ref(), rr.as_ref()).unwrap();
    let (r, d) = (N / D, D);
    let res = residual(&a, &b, &q, &rr, &sol.p().to_owned());
    assert!(res < 1e-9, "r {r} d {d}: residual {res}");
    assert!(sol.abs_residual() < 1e-9);
    let acl = &a - &b * sol.k();
    assert!(max_real_eig(&acl) < 0.0, "r {r} d {d}");
    let (fb, _) = lqr_feedback(&chain, &[0.0; N], &[0.0; D], &[1.0; N], &[1.0; D]).unwrap();
    for i in 0..D {
        for j in 0..N {
            assert!(
                (fb.gain()[i][j] - sol.k()[(i, j)]).abs() < 1e-12,
                "r {r} d {d}"
            );
        }
    }
}

#[test]
fn chains_have_small_residual_and_hurwitz_closed_loop() {
    check_chain::<1, 1>();
    check_chain::<2, 1>();
    check_chain::<3, 1>();
    check_chain::<4, 1>();
    check_chain::<5, 1>();
    check_chain::<6, 1>();
    check_chain::<2, 2>();
    check_chain::<4, 2>();
    check_chain::<6, 2>();
    check_chain::<8, 2>();
    check_chain::<10, 2>();
    check_chain::<12, 2>();
    check_chain::<3, 3>();
    check_chain::<6, 3>();
    check_chain::<9, 3>();
    check_chain::<12, 3>();
    check_chain::<15, 3>();
    check_chain::<18, 3>();
}

#[test]
fn quadruple_integrator_with_weights() {
    let chain = QuadrupleIntegrator2D::new(0.02).unwrap();
    let (a, b) = chain_ab(&chain);
    let q = Mat::from_fn(8, 8, |i, j| if i == j { 1.0 + i as f64 } else { 0.0 });
    let r = Mat::from_fn(2, 2, |i, j| if i == j { 0.5 + i as f64 } else { 0.0 });
    let sol = lqr(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref()).unwrap();
    let res = residual(&a, &b, &q, &r, &sol.p().to_owned());
    assert!(res < 1e-9, "residual {res}");
    let acl = &a - &b * sol.k();
    assert!(max_real_eig(&acl) < 0.0);
    // P is symmetric positive definite.
    let eig = sol.p().self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    assert!(eig[0] > 0.0);
}

proptest! {
    #![proptest_config(common::proptest_config(64, "tests/lqr.proptest-regressions"))]

    /// Random (almost surely controllable) systems with random diagonal weights.
    #[test]
    fn random_systems_solve(
        a in prop::collection::vec(-2.0f64..2.0, 16),
        b in prop::collection::vec(-2.0f64..2.0, 8),
        qd in prop::collection::vec(0.1f64..3.0, 4),
        rd in prop::collection::vec(0.1f64..3.0, 2),
    ) {
        let a = Mat::from_fn(4, 4, |i, j| a[i * 4 + j]);
        let b = Mat::from_fn(4, 2, |i, j| b[i * 2 + j]);
        let q = Mat::from_fn(4, 4, |i, j| if i == j { qd[i] } else { 0.0 });
        let r = Mat::from_fn(2, 2, |i, j| if i == j { rd[i] } else { 0.0 });
        let sol = lqr(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref()).unwrap();
        let p = sol.p().to_owned();
        let res = residual(&a, &b, &q, &r, &p);
        let scale = 1.0 + p.norm_max();
        prop_assert!(res < 1e-9 * scale, "residual {res} scale {scale}");
        let acl = &a - &b * sol.k();
        prop_assert!(max_real_eig(&acl) < 0.0);
    }
}

#[test]
fn feedback_and_its_adjoint() {
    let (_, sol) = lqr_feedback(
        &DoubleIntegrator2D::new(0.02).unwrap(),
        &[0.0; 4],
        &[0.0; 2],
        &[1.0; 4],
        &[1.0; 2],
    )
    .unwrap();
    let s3 = 3f64.sqrt();
    let x = [0.5, -1.0, 0.25, 2.0];
    let goal = [1.0, 0.0, 0.0, 0.0];
    let mut u = [0.0; 2];
    sol.feedback(&x, &goal, &mut u).unwrap();
    assert!((u[0] - (0.5 - s3 * 0.25)).abs() < 1e-10);
    assert!((u[1] - (1.0 - s3 * 2.0)).abs() < 1e-10);
    let mut x_bar = [1.0; 4];
    sol.feedback_vjp(&[2.0, -1.0], &mut x_bar).unwrap();
    let expect = [1.0 - 2.0, 1.0 + 1.0, 1.0 - 2.0 * s3, 1.0 + s3];
    for (a, b) in x_bar.iter().zip(expect) {
        assert!((a - b).abs() < 1e-10);
    }
    assert_eq!(sol.k_row_major().len(), 8);
    assert_eq!(
        sol.feedback(&x, &goal, &mut [0.0; 3]),
        Err(Error::LengthMismatch {
            name: "u",
            expected: 2,
            got: 3
        })
    );
    let err = sol.feedback(&[f64::NAN; 4], &goal, &mut u).unwrap_err();
    assert!(matches!(err, Error::NonFinite { name: "x", .. }));
}

#[test]
fn lqr_errors_are_typed() {
    let m = |v: &[f64], n: usize| Mat::from_fn(n, n, |i, j| v[i * n + j]);
    let a = m(&[0.0, 1.0, 0.0, 0.0], 2);
    let b = Mat::from_fn(2, 1, |i, _| i as f64);
    let q = Mat::<f64>::identity(2, 2);
    let r = m(&[1.0], 1);
    let call = |a: &Mat<f64>, b: &Mat<f64>, q: &Mat<f64>, r: &Mat<f64>| {
        lqr(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref())
    };
    assert!(call(&a, &b, &q, &r).is_ok());

    let err = call(&a, &b, &Mat::<f64>::identity(3, 3), &r).unwrap_err();
    assert_eq!(
        err,
        Error::ShapeMismatch {
            name: "Q",
            rows: 3,
            cols: 3,
            expected_rows: 2,
            expected_cols: 2
        }
    );
    let err = call(&a, &b, &q, &Mat::<f64>::identity(2, 2)).unwrap_err();
    assert!(
        matches!(err, Error::ShapeMismatch { name: "R", .. }),
        "{err}"
    );
    let err = call(&a, &Mat::<f64>::zeros(3, 1), &q, &r).unwrap_err();
    assert!(
        matches!(err, Error::ShapeMismatch { name: "B", .. }),
        "{err}"
    );

    let err = call(&m(&[0.0, f64::NAN, 0.0, 0.0], 2), &b, &q, &r).unwrap_err();
    assert!(
        matches!(
            err,
            Error::NonFinite {
                name: "A",
                index: 1,
                ..
            }
        ),
        "{err}"
    );

    let err = call(&a, &b, &m(&[1.0, 0.5, 0.0, 1.0], 2), &r).unwrap_err();
    assert!(
        matches!(
            err,
            Error::NotSymmetric {
                name: "Q",
                row: 0,
                col: 1,
                ..
            }
        ),
        "{err}"
    );
    let err = call(&a, &b, &m(&[1.0, 0.0, 0.0, -0.5], 2), &r).unwrap_err();
    match err {
        Error::NotPositiveSemidefinite {
            name: "Q",
            min_eigenvalue,
        } => {
            assert!((min_eigenvalue + 0.5).abs() < 1e-12)
        }
        other => panic!("unexpected {other}"),
    }
    for bad_r in [0.0, -1.0] {
        let err = call(&a, &b, &q, &m(&[bad_r], 1)).unwrap_err();
        assert!(
            matches!(err, Error::NotPositiveDefinite { name: "R", .. }),
            "{err}"
        );
    }
    let b2 = Mat::<f64>::identity(2, 2);
    let err = call(&a, &b2, &q, &m(&[1.0, 2.0, 0.0, 1.0], 2)).unwrap_err();
    assert!(
        matches!(err, Error::NotSymmetric { name: "R", .. }),
        "{err}"
    );

    // Not stabilisable: x' = 0 x + 0 u, the Hamiltonian is singular.
    let err = call(&m(&[0.0], 1), &m(&[0.0], 1), &m(&[1.0], 1), &r).unwrap_err();
    assert!(matches!(err, Error::RiccatiNoConvergence { .. }), "{err}");
    // Not stabilisable with an unstable mode: no stabilising solution exists.
    let err = call(&m(&[1.0], 1), &m(&[0.0], 1), &m(&[1.0], 1), &r).unwrap_err();
    assert_eq!(err, Error::NoStabilisingSolution);
}

/// Double integrator per axis with `Q = diag(q_p, q_v)`, `R = r`:
/// `K = [sqrt(q_p / r), sqrt(q_v / r + 2 sqrt(q_p / r))]`.
#[test]
fn lqr_feedback_double_integrator_closed_form() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let goal = [1.0, -2.0, 0.0, 0.0];
    let (k, sol) = lqr_feedback(&di, &goal, &[0.0; 2], &[4.0, 9.0, 1.0, 0.5], &[1.0, 4.0]).unwrap();
    let want = [
        [2.0, 0.0, 5f64.sqrt(), 0.0],
        [0.0, 1.5, 0.0, 3.125f64.sqrt()],
    ];
    for i in 0..2 {
        for j in 0..4 {
            assert!(
                (k.gain()[i][j] - want[i][j]).abs() < 1e-10,
                "{:?}",
                k.gain()
            );
        }
    }
    assert_eq!(k.x_ref(), &goal);
    assert_eq!(k.control(&goal), [0.0, 0.0]);
    // The LinearFeedback and Lqr::feedback agree.
    let x = [0.3, 0.1, -0.5, 2.0];
    let mut u = [0.0; 2];
    sol.feedback(&x, &goal, &mut u).unwrap();
    let v = k.control(&x);
    assert!((u[0] - v[0]).abs() < 1e-14 && (u[1] - v[1]).abs() < 1e-14);
    // Three dimensions, identity weights: [1, sqrt 3] on every axis.
    let (k3, _) = lqr_feedback(
        &DoubleIntegrator3D::new(0.02).unwrap(),
        &[0.0; 6],
        &[0.0; 3],
        &[1.0; 6],
        &[1.0; 3],
    )
    .unwrap();
    for i in 0..3 {
        for j in 0..6 {
            let want = match j {
                j if j == i => 1.0,
                j if j == i + 3 => 3f64.sqrt(),
                _ => 0.0,
            };
            assert!((k3.gain()[i][j] - want).abs() < 1e-10, "{:?}", k3.gain());
        }
    }
}

/// At rest the drag point mass linearises to `p' = v`, `v' = -c_lin v + u` per axis (the
/// smoothed quadratic drag has zero slope there), whose LQR gain with unit weights is
/// `[1, sqrt(c^2 + 3) - c]`; the closed loop of the nonlinear system reaches the goal.
#[test]
fn lqr_feedback_drag_point_mass() {
    let drag = Drag::default();
    let sys = PointMassDrag::<4, 2>::new(drag, 0.02, 2).unwrap();
    let goal = [1.0, -1.0, 0.0, 0.0];
    let (k, sol) = lqr_feedback(&sys, &goal, &[0.0; 2], &[1.0; 4], &[1.0; 2]).unwrap();
    let c = drag.c_lin;
    let kv = (c * c + 3.0).sqrt() - c;
    let want = [[1.0, 0.0, kv, 0.0], [0.0, 1.0, 0.0, kv]];
    for i in 0..2 {
        for j in 0..4 {
            assert!(
                (k.gain()[i][j] - want[i][j]).abs() < 1e-10,
                "{:?}",
                k.gain()
            );
        }
    }
    // Hurwitz: from the solver, and recomputed from a finite-difference linearisation.
    assert!(sol.closed_loop_abscissa() < 0.0);
    let h = 1e-6;
    let a = Mat::from_fn(4, 4, |i, j| {
        let (mut xp, mut xm) = (goal, goal);
        xp[j] += h;
        xm[j] -= h;
        (sys.vector_field(&xp, &[0.0; 2])[i] - sys.vector_field(&xm, &[0.0; 2])[i]) / (2.0 * h)
    });
    let b = Mat::from_fn(4, 2, |i, j| sys.input_matrix(&goal)[i][j]);
    let gain = Mat::from_fn(2, 4, |i, j| k.gain()[i][j]);
    let abscissa = max_real_eig(&(&a - &b * &gain));
    assert!(abscissa < -0.1, "{abscissa}");
    assert!((abscissa - sol.closed_loop_abscissa()).abs() < 1e-6);
    let mut x = [-1.0, 2.0, 3.0, 0.0];
    for _ in 0..1500 {
        x = sys.step(&x, &k.control(&x));
    }
    let err = x
        .iter()
        .zip(&goal)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(err < 1e-3, "{x:?}");
}

#[test]
fn lqr_feedback_rejects_non_equilibria() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let design =
        |x: [f64; 4], u: [f64; 2]| lqr_feedback(&di, &x, &u, &[1.0; 4], &[1.0; 2]).map(|_| ());
    // Moving: p' = v != 0.
    assert_eq!(
        design([0.0, 0.0, 2.0, 0.0], [0.0; 2]),
        Err(Error::NotEquilibrium {
            index: 0,
            value: 2.0
        })
    );
    // Accelerating: v' = u != 0.
    assert_eq!(
        design([0.0; 4], [0.0, 0.5]),
        Err(Error::NotEquilibrium {
            index: 3,
            value: 0.5
        })
    );
    // However small.
    assert_eq!(
        design([0.0, 0.0, 0.0, -1e-12], [0.0; 2]),
        Err(Error::NotEquilibrium {
            index: 1,
            value: -1e-12
        })
    );
    // A drag point mass balancing its drag still moves.
    let sys = PointMassDrag::<2, 1>::new(
        Drag {
            c_lin: 1.0,
            c_quad: 0.0,
            sigma: 0.1,
        },
        0.02,
        1,
    )
    .unwrap();
    assert_eq!(
        lqr_feedback(&sys, &[0.0, 1.5], &[1.5], &[1.0; 2], &[1.0]).map(|_| ()),
        Err(Error::NotEquilibrium {
            index: 0,
            value: 1.5
        })
    );
    // Non-finite references are named.
    assert!(matches!(
        design([0.0, f64::NAN, 0.0, 0.0], [0.0; 2]),
        Err(Error::NonFinite { name: "x_ref", index: 1, value }) if value.is_nan()
    ));
    assert_eq!(
        design([0.0; 4], [f64::INFINITY, 0.0]),
        Err(Error::NonFinite {
            name: "u_ref",
            index: 0,
            value: f64::INFINITY
        })
    );
    assert_eq!(
        design([0.0, 0.0, 2.0, 0.0], [0.0; 2])
            .unwrap_err()
            .to_string(),
        "the LQR reference is not an equilibrium: entry 0 of f(x_ref) + g(x_ref) u_ref is 2"
    );
}

/// The unicycle at rest is an equilibrium, but its linearisation cannot move sideways (an
/// uncontrollable mode at zero, so the Hamiltonian is singular): a typed error, not a panic
/// or a bogus gain.
#[test]
fn lqr_feedback_unicycle_linearisation_is_not_stabilisable() {
    let car = Unicycle::new(0.05, 1).unwrap();
    let err = lqr_feedback(&car, &[0.0; 4], &[0.0; 2], &[1.0; 4], &[1.0; 2]).map(|_| ());
    assert_eq!(
        err,
        Err(Error::RiccatiNoConvergence {
            iterations: 0,
            change: f64::INFINITY
        })
    );
}
