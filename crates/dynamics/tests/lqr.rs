//! Continuous-time LQR: closed-form cases, Riccati residual and Hurwitz closed loop for
//! chains and random systems, the feedback and its adjoint, and the typed errors.

use dynamics::{Error, IntegratorChain, lqr};
use faer::Mat;
use proptest::prelude::*;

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
    let chain = IntegratorChain::new(2, 2, 0.02).unwrap();
    let sol = chain.lqr_identity().unwrap();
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

#[test]
fn chains_have_small_residual_and_hurwitz_closed_loop() {
    for r in 1..=6 {
        for d in 1..=3 {
            let chain = IntegratorChain::new(r, d, 0.02).unwrap();
            let sol = chain.lqr_identity().unwrap();
            let (a, b) = (chain.a(), chain.b());
            let n = r * d;
            let q = Mat::<f64>::identity(n, n);
            let rr = Mat::<f64>::identity(d, d);
            let p = sol.p().to_owned();
            let res = residual(&a, &b, &q, &rr, &p);
            assert!(res < 1e-9, "r {r} d {d}: residual {res}");
            assert!(sol.abs_residual() < 1e-9);
            let k = sol.k().to_owned();
            let acl = &a - &b * &k;
            assert!(max_real_eig(&acl) < 0.0, "r {r} d {d}");
        }
    }
}

#[test]
fn quadruple_integrator_with_weights() {
    let chain = IntegratorChain::new(4, 2, 0.02).unwrap();
    let q = Mat::from_fn(8, 8, |i, j| if i == j { 1.0 + i as f64 } else { 0.0 });
    let r = Mat::from_fn(2, 2, |i, j| if i == j { 0.5 + i as f64 } else { 0.0 });
    let sol = chain.lqr(q.as_ref(), r.as_ref()).unwrap();
    let res = residual(&chain.a(), &chain.b(), &q, &r, &sol.p().to_owned());
    assert!(res < 1e-9, "residual {res}");
    let acl = &chain.a() - &chain.b() * sol.k();
    assert!(max_real_eig(&acl) < 0.0);
    // P is symmetric positive definite.
    let eig = sol.p().self_adjoint_eigenvalues(faer::Side::Lower).unwrap();
    assert!(eig[0] > 0.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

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
    let chain = IntegratorChain::new(2, 2, 0.02).unwrap();
    let sol = chain.lqr_identity().unwrap();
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
