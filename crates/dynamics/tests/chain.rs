//! The integrator chain: exact ZOH step against the dense `Phi`, `Gamma` and against the
//! continuous flow, its adjoint against central finite differences, the intra-step
//! polynomial, and the typed errors.

use dynamics::{ControlAffine, Error, IntegratorChain};
use faer::Mat;
use proptest::prelude::*;

fn chain_and_data() -> impl Strategy<Value = (usize, usize, f64, Vec<f64>, Vec<f64>)> {
    (1usize..=5, 1usize..=3, 0.001f64..0.5).prop_flat_map(|(r, d, dt)| {
        (
            Just(r),
            Just(d),
            Just(dt),
            prop::collection::vec(-2.0f64..2.0, r * d),
            prop::collection::vec(-2.0f64..2.0, d),
        )
    })
}

fn mat_vec(m: &Mat<f64>, v: &[f64]) -> Vec<f64> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)] * v[j]).sum())
        .collect()
}

/// `exp(A dt)` by its Taylor series, exact after `r` terms because `A` is nilpotent.
fn expm_nilpotent(a: &Mat<f64>, dt: f64, r: usize) -> Mat<f64> {
    let n = a.nrows();
    let mut sum = Mat::<f64>::identity(n, n);
    let mut term = Mat::<f64>::identity(n, n);
    for k in 1..=r {
        term = &term * a;
        let scale = dt.powi(k as i32) / (1..=k).product::<usize>() as f64;
        sum = Mat::from_fn(n, n, |i, j| sum[(i, j)] + scale * term[(i, j)]);
    }
    sum
}

#[test]
fn double_integrator_hand_checked() {
    let di = IntegratorChain::new(2, 2, 0.1).unwrap();
    let mut xn = [0.0; 4];
    di.step(&[1.0, -1.0, 0.5, 2.0], &[3.0, -4.0], &mut xn)
        .unwrap();
    let expect = [
        1.0 + 0.05 + 3.0 * 0.005,
        -1.0 + 0.2 - 4.0 * 0.005,
        0.5 + 0.3,
        2.0 - 0.4,
    ];
    for (a, b) in xn.iter().zip(expect) {
        assert!((a - b).abs() < 1e-14, "{xn:?} vs {expect:?}");
    }
    let phi = di.phi();
    assert_eq!(phi[(0, 2)], 0.1);
    assert_eq!(phi[(0, 1)], 0.0);
    assert_eq!(di.gamma()[(3, 1)], 0.1);
    assert!((di.gamma()[(1, 1)] - 0.005).abs() < 1e-17);
}

#[test]
fn dense_phi_is_the_matrix_exponential() {
    for r in 1..=5 {
        for d in 1..=3 {
            let chain = IntegratorChain::new(r, d, 0.3).unwrap();
            let exp = expm_nilpotent(&chain.a(), 0.3, r);
            let phi = chain.phi();
            // Gamma = int_0^dt exp(A s) ds B: the last block column of exp of the
            // augmented chain of order r + 1.
            let aug = IntegratorChain::new(r + 1, d, 0.3).unwrap();
            let aug_phi = aug.phi();
            let gamma = chain.gamma();
            let n = r * d;
            for i in 0..n {
                for j in 0..n {
                    assert!((phi[(i, j)] - exp[(i, j)]).abs() < 1e-15);
                    assert!((phi[(i, j)] - aug_phi[(i, j)]).abs() < 1e-15);
                }
                for j in 0..d {
                    assert!((gamma[(i, j)] - aug_phi[(i, n + j)]).abs() < 1e-15);
                }
            }
        }
    }
}

#[test]
fn control_affine_matches_dense_a_and_b() {
    let chain = IntegratorChain::new(3, 2, 0.1).unwrap();
    let x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    let mut f = [0.0; 6];
    chain.f(&x, &mut f).unwrap();
    assert_eq!(f, [3.0, 4.0, 5.0, 6.0, 0.0, 0.0]);
    assert_eq!(f.to_vec(), mat_vec(&chain.a(), &x));
    let mut g = [0.0; 12];
    chain.g(&x, &mut g).unwrap();
    let b = chain.b();
    for i in 0..6 {
        for j in 0..2 {
            assert_eq!(g[i * 2 + j], b[(i, j)]);
        }
    }
    assert_eq!(ControlAffine::state_dim(&chain), 6);
    assert_eq!(ControlAffine::input_dim(&chain), 2);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn step_matches_dense_phi_gamma((r, d, dt, x, u) in chain_and_data()) {
        let chain = IntegratorChain::new(r, d, dt).unwrap();
        let mut xn = vec![0.0; r * d];
        chain.step(&x, &u, &mut xn).unwrap();
        let px = mat_vec(&chain.phi(), &x);
        let gu = mat_vec(&chain.gamma(), &u);
        for i in 0..r * d {
            prop_assert!((xn[i] - px[i] - gu[i]).abs() < 1e-13);
        }
        let mut xs = vec![0.0; r * d];
        chain.state_at(&x, &u, dt, &mut xs).unwrap();
        for i in 0..r * d {
            prop_assert!((xn[i] - xs[i]).abs() < 1e-13);
        }
    }

    /// `d/ds state_at(x, u, s) = f(x(s)) + g(x(s)) u`: the step is the exact flow.
    #[test]
    fn state_at_solves_the_ode((r, d, dt, x, u) in chain_and_data(), frac in 0.05f64..0.95) {
        let chain = IntegratorChain::new(r, d, dt).unwrap();
        let n = r * d;
        let s = frac * dt;
        let h = 1e-6 * dt.max(1e-3);
        let (mut xp, mut xm, mut x0) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        chain.state_at(&x, &u, s + h, &mut xp).unwrap();
        chain.state_at(&x, &u, s - h, &mut xm).unwrap();
        chain.state_at(&x, &u, s, &mut x0).unwrap();
        let mut f = vec![0.0; n];
        let mut g = vec![0.0; n * d];
        chain.f(&x0, &mut f).unwrap();
        chain.g(&x0, &mut g).unwrap();
        for i in 0..n {
            let rhs = f[i] + (0..d).map(|j| g[i * d + j] * u[j]).sum::<f64>();
            let fd = (xp[i] - xm[i]) / (2.0 * h);
            prop_assert!((fd - rhs).abs() < 1e-6 * (1.0 + rhs.abs()), "i {i}: fd {fd} vs {rhs}");
        }
    }

    /// The step adjoint against central finite differences of `c . step(x, u)`.
    #[test]
    fn step_vjp_matches_finite_differences(
        (r, d, dt, x, u) in chain_and_data(),
        seed in prop::collection::vec(-1.0f64..1.0, 5 * 3 + 3),
    ) {
        let chain = IntegratorChain::new(r, d, dt).unwrap();
        let n = r * d;
        let c = &seed[..n];
        // Start from non-zero buffers: the VJP accumulates.
        let mut x_bar = vec![0.25; n];
        let mut u_bar = vec![-0.5; d];
        chain.step_vjp(c, &mut x_bar, &mut u_bar).unwrap();
        let obj = |x: &[f64], u: &[f64]| {
            let mut xn = vec![0.0; n];
            chain.step(x, u, &mut xn).unwrap();
            xn.iter().zip(c).map(|(a, b)| a * b).sum::<f64>()
        };
        let h = 1e-6;
        for k in 0..n {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[k] += h;
            xm[k] -= h;
            let fd = (obj(&xp, &u) - obj(&xm, &u)) / (2.0 * h);
            prop_assert!((x_bar[k] - 0.25 - fd).abs() < 1e-8, "x[{k}]: {} vs {fd}", x_bar[k] - 0.25);
        }
        for k in 0..d {
            let (mut up, mut um) = (u.clone(), u.clone());
            up[k] += h;
            um[k] -= h;
            let fd = (obj(&x, &up) - obj(&x, &um)) / (2.0 * h);
            prop_assert!((u_bar[k] + 0.5 - fd).abs() < 1e-8, "u[{k}]: {} vs {fd}", u_bar[k] + 0.5);
        }
    }

    /// The intra-step polynomial of `y^(k)` evaluated at `s` equals block `k` of the exact
    /// state at `s` (and `u` for `k = r`).
    #[test]
    fn position_poly_matches_state_at((r, d, dt, x, u) in chain_and_data(), frac in 0.0f64..=1.0) {
        let chain = IntegratorChain::new(r, d, dt).unwrap();
        let n = r * d;
        let s = frac * dt;
        let mut xs = vec![0.0; n];
        chain.state_at(&x, &u, s, &mut xs).unwrap();
        let mut coeffs = vec![0.0; (r + 1) * d];
        for k in 0..=r {
            chain.position_poly(&x, &u, k, &mut coeffs).unwrap();
            for a in 0..d {
                let val: f64 = (0..=r).map(|j| coeffs[j * d + a] * s.powi(j as i32)).sum();
                let expect = if k < r { xs[k * d + a] } else { u[a] };
                prop_assert!((val - expect).abs() < 1e-12, "k {k} a {a}: {val} vs {expect}");
                for j in (r - k + 1)..=r {
                    prop_assert_eq!(coeffs[j * d + a], 0.0);
                }
            }
        }
    }
}

#[test]
fn errors_are_typed() {
    for dt in [0.0, -0.1, f64::NAN, f64::INFINITY] {
        let err = IntegratorChain::new(2, 2, dt).unwrap_err();
        assert!(matches!(err, Error::InvalidDt { .. }), "{err}");
    }
    assert_eq!(IntegratorChain::new(0, 2, 0.1), Err(Error::ZeroOrder));
    assert_eq!(IntegratorChain::new(2, 0, 0.1), Err(Error::ZeroDim));

    let chain = IntegratorChain::new(2, 2, 0.1).unwrap();
    let mut xn = [0.0; 4];
    assert_eq!(
        chain.step(&[0.0; 3], &[0.0; 2], &mut xn),
        Err(Error::LengthMismatch {
            name: "x",
            expected: 4,
            got: 3
        })
    );
    assert_eq!(
        chain.step(&[0.0; 4], &[0.0; 3], &mut xn),
        Err(Error::LengthMismatch {
            name: "u",
            expected: 2,
            got: 3
        })
    );
    assert_eq!(
        chain.step(&[0.0; 4], &[0.0; 2], &mut [0.0; 5]),
        Err(Error::LengthMismatch {
            name: "x_next",
            expected: 4,
            got: 5
        })
    );
    let err = chain
        .step(&[0.0, f64::NAN, 0.0, 0.0], &[0.0; 2], &mut xn)
        .unwrap_err();
    assert!(
        matches!(
            err,
            Error::NonFinite {
                name: "x",
                index: 1,
                ..
            }
        ),
        "{err}"
    );
    assert_eq!(
        chain.step(&[0.0; 4], &[f64::INFINITY, 0.0], &mut xn),
        Err(Error::NonFinite {
            name: "u",
            index: 0,
            value: f64::INFINITY
        })
    );
    let (mut xb, mut ub) = ([0.0; 4], [0.0; 2]);
    assert_eq!(
        chain.step_vjp(&[0.0; 4], &mut xb, &mut [0.0; 1]),
        Err(Error::LengthMismatch {
            name: "u_bar",
            expected: 2,
            got: 1
        })
    );
    let err = chain
        .step_vjp(&[0.0, 0.0, 0.0, f64::NAN], &mut xb, &mut ub)
        .unwrap_err();
    assert!(
        matches!(
            err,
            Error::NonFinite {
                name: "x_next_bar",
                index: 3,
                ..
            }
        ),
        "{err}"
    );
    let mut coeffs = [0.0; 6];
    assert_eq!(
        chain.position_poly(&[0.0; 4], &[0.0; 2], 3, &mut coeffs),
        Err(Error::DerivativeOrder { deriv: 3, order: 2 })
    );
    assert_eq!(
        chain.position_poly(&[0.0; 4], &[0.0; 2], 0, &mut [0.0; 4]),
        Err(Error::LengthMismatch {
            name: "coeffs",
            expected: 6,
            got: 4
        })
    );
    for s in [-1e-3, f64::NAN] {
        let err = chain
            .state_at(&[0.0; 4], &[0.0; 2], s, &mut xn)
            .unwrap_err();
        assert!(matches!(err, Error::InvalidTime { .. }), "{err}");
    }
    assert_eq!(
        chain.f(&[0.0; 4], &mut [0.0; 3]),
        Err(Error::LengthMismatch {
            name: "f_out",
            expected: 4,
            got: 3
        })
    );
    assert_eq!(
        chain.g(&[0.0; 4], &mut [0.0; 4]),
        Err(Error::LengthMismatch {
            name: "g_out",
            expected: 8,
            got: 4
        })
    );
}
