//! Invalid inputs: wrong lengths, NaN/inf, asymmetric or indefinite `P`, bad parameters.
//! Each is a precise typed error naming the field and the value.

use diffqp::{
    ActiveSet, DenseGrads, DenseQp, DenseSolution, DenseSolver, EcbfQp, Mode, QpError, Settings,
    solve_clarabel,
};

const I2: [f64; 4] = [1.0, 0.0, 0.0, 1.0];

#[test]
fn dense_lengths() {
    assert_eq!(
        DenseQp::new(&[1.0, 0.0, 0.0], &[0.0, 0.0], &[], &[]).unwrap_err(),
        QpError::Dimension {
            name: "P",
            expected: 4,
            got: 3
        }
    );
    assert_eq!(
        DenseQp::new(&I2, &[0.0, 0.0], &[1.0, 0.0, 1.0], &[1.0, 2.0]).unwrap_err(),
        QpError::Dimension {
            name: "G",
            expected: 4,
            got: 3
        }
    );
    assert_eq!(
        DenseQp::new(&I2, &[0.0, 0.0], &[], &[])
            .unwrap()
            .with_equalities(&[1.0], &[1.0])
            .unwrap_err(),
        QpError::Dimension {
            name: "A",
            expected: 2,
            got: 1
        }
    );
    assert!(matches!(
        DenseQp::new(&[], &[], &[], &[]),
        Err(QpError::InvalidParameter { name: "n", .. })
    ));
    let err = DenseQp::new(&[1.0, 0.0, 0.0], &[0.0, 0.0], &[], &[]).unwrap_err();
    assert_eq!(err.to_string(), "P has length 3, expected 4");
}

#[test]
fn dense_non_finite_entries() {
    assert_eq!(
        DenseQp::new(&I2, &[0.0, f64::NAN], &[], &[])
            .unwrap_err()
            .to_string(),
        "q[1] is not finite: NaN"
    );
    assert!(matches!(
        DenseQp::new(&I2, &[0.0, 0.0], &[1.0, f64::INFINITY], &[1.0]),
        Err(QpError::NonFinite {
            name: "G",
            index: 1,
            ..
        })
    ));
    assert!(matches!(
        DenseQp::new(&I2, &[0.0, 0.0], &[1.0, 1.0], &[f64::NEG_INFINITY]),
        Err(QpError::NonFinite {
            name: "h",
            index: 0,
            ..
        })
    ));
    assert!(matches!(
        DenseQp::new(&[1.0, 0.0, f64::NAN, 1.0], &[0.0, 0.0], &[], &[]),
        Err(QpError::NonFinite {
            name: "P",
            index: 2,
            ..
        })
    ));
}

#[test]
fn p_must_be_symmetric_positive_definite() {
    assert_eq!(
        DenseQp::new(&[1.0, 0.5, 0.0, 1.0], &[0.0, 0.0], &[], &[]).unwrap_err(),
        QpError::NotSymmetric {
            row: 0,
            col: 1,
            upper: 0.5,
            lower: 0.0
        }
    );
    let mut solver = DenseSolver::new(Settings::default()).unwrap();
    let mut sol = DenseSolution::new();
    for (p, row) in [
        ([1.0, 2.0, 2.0, 1.0], 1),
        ([0.0, 0.0, 0.0, 1.0], 0),
        ([1.0, 0.0, 0.0, -1.0], 1),
    ] {
        let qp = DenseQp::new(&p, &[0.0, 0.0], &[], &[]).unwrap();
        let err = solver.solve(&qp, None, &mut sol).unwrap_err();
        assert!(
            matches!(err, QpError::NotPositiveDefinite { row: r, .. } if r == row),
            "{err:?}"
        );
        assert!(err.to_string().contains("not positive definite"));
        assert!(matches!(
            solve_clarabel(&qp, &Settings::default()),
            Err(QpError::NotPositiveDefinite { .. })
        ));
    }
}

#[test]
fn settings_and_warm_start_indices() {
    for bad in [
        Settings {
            active_tol: -1.0,
            ..Default::default()
        },
        Settings {
            feasibility_tol: f64::NAN,
            ..Default::default()
        },
        Settings {
            dependence_tol: 1.0,
            ..Default::default()
        },
        Settings {
            max_iter: Some(0),
            ..Default::default()
        },
    ] {
        assert!(matches!(
            DenseSolver::new(bad),
            Err(QpError::InvalidParameter { .. })
        ));
        assert!(matches!(
            EcbfQp::with_settings(2, 1, bad),
            Err(QpError::InvalidParameter { .. })
        ));
    }
    let qp = DenseQp::new(&I2, &[0.0, 0.0], &[1.0, 0.0], &[1.0]).unwrap();
    let mut solver = DenseSolver::new(Settings::default()).unwrap();
    let mut sol = DenseSolution::new();
    assert_eq!(
        solver.solve(&qp, Some(&[0, 1]), &mut sol),
        Err(QpError::WarmStartIndex { index: 1, m: 1 })
    );
    assert_eq!(
        ActiveSet::from_indices(&[32]),
        Err(QpError::WarmStartIndex { index: 32, m: 32 })
    );
}

#[test]
fn dense_backward_lengths() {
    let qp = DenseQp::new(&I2, &[0.0, 0.0], &[1.0, 0.0], &[1.0]).unwrap();
    let other = DenseQp::new(&[1.0], &[0.0], &[], &[]).unwrap();
    let mut solver = DenseSolver::new(Settings::default()).unwrap();
    let mut sol = DenseSolution::new();
    solver.solve(&qp, None, &mut sol).unwrap();
    let mut grads = DenseGrads::new();
    assert_eq!(
        solver.backward(&qp, &sol, &[1.0], &mut grads),
        Err(QpError::Dimension {
            name: "z_bar",
            expected: 2,
            got: 1
        })
    );
    assert_eq!(
        solver.backward(&other, &sol, &[1.0], &mut grads),
        Err(QpError::Dimension {
            name: "solution z",
            expected: 1,
            got: 2
        })
    );
    assert!(matches!(
        solver.backward(&qp, &sol, &[1.0, f64::NAN], &mut grads),
        Err(QpError::NonFinite {
            name: "z_bar",
            index: 1,
            ..
        })
    ));
    assert!(matches!(
        DenseSolution::from_primal_dual(&qp, &[0.0, 0.0], &[-1.0], &[], &Settings::default()),
        Err(QpError::InvalidParameter { name: "lambda", .. })
    ));
    assert_eq!(
        DenseSolution::from_primal_dual(&qp, &[0.0], &[0.0], &[], &Settings::default()),
        Err(QpError::Dimension {
            name: "z",
            expected: 2,
            got: 1
        })
    );
}

#[test]
fn ecbf_construction_and_lengths() {
    assert!(matches!(
        EcbfQp::new(0, 1),
        Err(QpError::InvalidParameter { name: "d", .. })
    ));
    assert!(matches!(
        EcbfQp::new(5, 1),
        Err(QpError::InvalidParameter { name: "d", .. })
    ));
    assert!(matches!(
        EcbfQp::new(2, 33),
        Err(QpError::InvalidParameter { name: "m_max", .. })
    ));
    let qp = EcbfQp::new(2, 2).unwrap();
    assert!(matches!(
        qp.solve(&[0.0; 2], &[0.0; 6], &[0.0; 3], Mode::Hard, None),
        Err(QpError::InvalidParameter { name: "m", .. })
    ));
    assert_eq!(
        qp.solve(&[0.0; 3], &[0.0; 2], &[0.0], Mode::Hard, None),
        Err(QpError::Dimension {
            name: "u_perf",
            expected: 2,
            got: 3
        })
    );
    assert_eq!(
        qp.solve(&[0.0; 2], &[0.0; 3], &[0.0], Mode::Hard, None),
        Err(QpError::Dimension {
            name: "a",
            expected: 2,
            got: 3
        })
    );
    assert!(matches!(
        qp.solve(&[0.0; 2], &[0.0, f64::NAN], &[0.0], Mode::Hard, None),
        Err(QpError::NonFinite {
            name: "a",
            index: 1,
            ..
        })
    ));
    for zeta in [0.0, -1.0, f64::INFINITY, f64::NAN] {
        assert!(matches!(
            qp.solve(&[0.0; 2], &[1.0, 0.0], &[0.0], Mode::Slack(zeta), None),
            Err(QpError::InvalidParameter { name: "zeta", .. })
        ));
    }
}

#[test]
fn ecbf_backward_lengths() {
    let qp = EcbfQp::new(2, 2).unwrap();
    let a = [1.0, 0.0, 0.0, 1.0];
    let sol = qp
        .solve(&[-1.0, -1.0], &a, &[0.0, 0.0], Mode::Slack(1.0), None)
        .unwrap();
    let (mut up, mut ab, mut bb) = ([0.0; 2], [0.0; 4], [0.0; 2]);
    assert_eq!(
        qp.backward(&sol, &a, &[1.0, 0.0], &[], &mut up, &mut ab, &mut bb),
        Err(QpError::Dimension {
            name: "delta_bar",
            expected: 2,
            got: 0
        })
    );
    assert_eq!(
        qp.backward(
            &sol,
            &a[..2],
            &[1.0, 0.0],
            &[0.0; 2],
            &mut up,
            &mut ab,
            &mut bb
        ),
        Err(QpError::Dimension {
            name: "a",
            expected: 4,
            got: 2
        })
    );
    assert_eq!(
        qp.backward(
            &sol,
            &a,
            &[1.0, 0.0],
            &[0.0; 2],
            &mut up,
            &mut ab[..3],
            &mut bb
        ),
        Err(QpError::Dimension {
            name: "a_bar",
            expected: 4,
            got: 3
        })
    );
    assert!(matches!(
        qp.backward(
            &sol,
            &a,
            &[f64::INFINITY, 0.0],
            &[0.0; 2],
            &mut up,
            &mut ab,
            &mut bb
        ),
        Err(QpError::NonFinite { name: "u_bar", .. })
    ));
    let other = EcbfQp::new(3, 2).unwrap();
    assert_eq!(
        other.backward(&sol, &a, &[1.0, 0.0], &[0.0; 2], &mut up, &mut ab, &mut bb),
        Err(QpError::Dimension {
            name: "solution d",
            expected: 3,
            got: 2
        })
    );
}
