//! The integrator chain for orders `r = 1..=4` in `d = 1..=3` dimensions: the exact step
//! against the dense `Phi`, `Gamma` and against the matrix exponential of `A`, the state
//! inside a step against the step, against RK4 and against the ODE, the adjoint against
//! central finite differences, the intra-step polynomial, the continuous-time matrices
//! and the typed constructor errors.

mod common;

use common::{assert_all_close, assert_close_in_norm, close, expm, mat_vec};
use dynamics::{
    DoubleIntegrator2D, DoubleIntegrator3D, Error, IntegratorChain, MAX_ORDER,
    QuadrupleIntegrator2D, System,
};
use proptest::prelude::*;

/// Calls `$check::<N, D>(args)` for every chain of order `r = 1..=4` in `d = 1..=3`.
macro_rules! for_each_chain {
    ($check:ident($($arg:expr),*)) => {{
        $check::<1, 1>($($arg),*);
        $check::<2, 1>($($arg),*);
        $check::<3, 1>($($arg),*);
        $check::<4, 1>($($arg),*);
        $check::<2, 2>($($arg),*);
        $check::<4, 2>($($arg),*);
        $check::<6, 2>($($arg),*);
        $check::<8, 2>($($arg),*);
        $check::<3, 3>($($arg),*);
        $check::<6, 3>($($arg),*);
        $check::<9, 3>($($arg),*);
        $check::<12, 3>($($arg),*);
    }};
}

fn chain<const N: usize, const D: usize>(dt: f64) -> IntegratorChain<N, D> {
    IntegratorChain::new(dt).expect("every tested shape and dt is valid")
}

fn head<const K: usize>(v: &[f64]) -> [f64; K] {
    std::array::from_fn(|i| v[i])
}

/// `exp(M dt)` of `M = [[A, B], [0, 0]]` is `[[Phi, Gamma], [0, I]]` (Van Loan), so both
/// discrete matrices follow from a general matrix exponential.
fn check_against_expm<const N: usize, const D: usize>(dt: f64) {
    let c = chain::<N, D>(dt);
    let (a, b) = (c.a_matrix(), c.b_matrix());
    let n = N + D;
    let mut m = vec![0.0; n * n];
    for i in 0..N {
        m[i * n..i * n + N].copy_from_slice(&a[i * N..(i + 1) * N]);
        m[i * n + N..(i + 1) * n].copy_from_slice(&b[i * D..(i + 1) * D]);
    }
    let e = expm(&m, n, dt);
    let phi: Vec<f64> = (0..N).flat_map(|i| e[i * n..i * n + N].to_vec()).collect();
    let gamma: Vec<f64> = (0..N)
        .flat_map(|i| e[i * n + N..(i + 1) * n].to_vec())
        .collect();
    let what = format!("N {N} D {D} dt {dt}");
    assert_all_close(&c.phi_matrix(), &phi, 1e-13, &format!("Phi, {what}"));
    assert_all_close(&c.gamma_matrix(), &gamma, 1e-13, &format!("Gamma, {what}"));
    // `exp(A dt)` alone agrees too.
    assert_all_close(
        &c.phi_matrix(),
        &expm(&a, N, dt),
        1e-13,
        &format!("exp(A dt), {what}"),
    );
}

fn check_step<const N: usize, const D: usize>(dt: f64, x: &[f64], u: &[f64]) {
    let c = chain::<N, D>(dt);
    let (x, u) = (head::<N>(x), head::<D>(u));
    let next = c.step(&x, &u);
    let dense: Vec<f64> = mat_vec(&c.phi_matrix(), &x)
        .iter()
        .zip(mat_vec(&c.gamma_matrix(), &u))
        .map(|(p, g)| p + g)
        .collect();
    let what = format!("N {N} D {D} dt {dt}");
    assert_close_in_norm(
        &next,
        &dense,
        1e-15,
        &format!("step vs Phi x + Gamma u, {what}"),
    );
    assert_close_in_norm(
        &c.state_at(&x, &u, dt),
        &next,
        1e-15,
        &format!("state_at(dt), {what}"),
    );
}

/// The state inside the step: equal to RK4 with many substeps on the chain's vector field,
/// and its time derivative (central differences in `s`) is the vector field.
fn check_state_at<const N: usize, const D: usize>(dt: f64, x: &[f64], u: &[f64], frac: f64) {
    let c = chain::<N, D>(dt);
    let (x, u) = (head::<N>(x), head::<D>(u));
    let what = format!("N {N} D {D} dt {dt} frac {frac}");
    let s = frac * dt;
    let phi = |y: &[f64]| c.vector_field(&head::<N>(y), &u).to_vec();
    let reference = common::rk4_reference(phi, &x, s, 200);
    assert_close_in_norm(
        &c.state_at(&x, &u, s),
        &reference,
        1e-13,
        &format!("state_at vs RK4, {what}"),
    );
    assert_eq!(c.state_at(&x, &u, 0.0), x);
    assert_eq!(c.state_at(&x, &u, -0.5 * dt), x);
    let h = 1e-4 * dt;
    let s = s.max(2.0 * h);
    let (xp, xm) = (c.state_at(&x, &u, s + h), c.state_at(&x, &u, s - h));
    let rhs = c.vector_field(&c.state_at(&x, &u, s), &u);
    let fd: Vec<f64> = (0..N).map(|i| (xp[i] - xm[i]) / (2.0 * h)).collect();
    assert_close_in_norm(&fd, &rhs, 1e-6, &format!("d/ds state_at, {what}"));
}

fn check_step_vjp<const N: usize, const D: usize>(dt: f64, x: &[f64], u: &[f64], w: &[f64]) {
    let c = chain::<N, D>(dt);
    let (x, u, w) = (head::<N>(x), head::<D>(u), head::<N>(w));
    let (x_bar, u_bar) = c.step_vjp(&x, &u, &w);
    let what = format!("N {N} D {D} dt {dt}");
    let obj = |xs: &[f64], us: &[f64]| common::dot(&c.step(&head::<N>(xs), &head::<D>(us)), &w);
    // The step is linear: a large difference step is exact up to rounding, which it keeps
    // small next to the entries of size 100.
    let fd_x = common::fd_gradient(|xs| obj(xs, &u), &x, 1e-2);
    let fd_u = common::fd_gradient(|us| obj(&x, us), &u, 1e-2);
    assert_close_in_norm(&x_bar, &fd_x, 1e-9, &format!("x_bar vs fd, {what}"));
    assert_close_in_norm(&u_bar, &fd_u, 1e-9, &format!("u_bar vs fd, {what}"));
    // And exactly the transposes of the dense matrices.
    let transpose = |m: &[f64], rows: usize, cols: usize| -> Vec<f64> {
        (0..cols * rows)
            .map(|k| m[(k % rows) * cols + k / rows])
            .collect()
    };
    let phi_t = transpose(&c.phi_matrix(), N, N);
    let gamma_t = transpose(&c.gamma_matrix(), N, D);
    assert_close_in_norm(
        &x_bar,
        &mat_vec(&phi_t, &w),
        1e-15,
        &format!("Phi^T w, {what}"),
    );
    assert_close_in_norm(
        &u_bar,
        &mat_vec(&gamma_t, &w),
        1e-15,
        &format!("Gamma^T w, {what}"),
    );
}

/// `sum_j coeffs[j] s^j` of derivative `k` is block `k` of `state_at(s)` (and `u` for
/// `k = r`); coefficients above degree `r - k` are zero; `k > r` is an error.
fn check_position_poly<const N: usize, const D: usize>(dt: f64, x: &[f64], u: &[f64], frac: f64) {
    let c = chain::<N, D>(dt);
    let (x, u) = (head::<N>(x), head::<D>(u));
    let r = N / D;
    let s = frac * dt;
    let xs = c.state_at(&x, &u, s);
    for k in 0..=r {
        let coeffs = c.position_poly(&x, &u, k).expect("k <= r");
        for a in 0..D {
            let val: f64 = (0..=r).map(|j| coeffs[j][a] * s.powi(j as i32)).sum();
            let want = if k < r { xs[k * D + a] } else { u[a] };
            assert!(
                close(val, want, 1e-13),
                "N {N} D {D} k {k} a {a}: {val} vs {want}"
            );
            for (j, cj) in coeffs.iter().enumerate().skip(r - k + 1) {
                assert_eq!(cj[a], 0.0, "N {N} D {D} k {k}: coefficient {j} must vanish");
            }
        }
    }
    assert_eq!(
        c.position_poly(&x, &u, r + 1),
        Err(Error::DerivativeOrder {
            deriv: r + 1,
            order: r
        })
    );
}

/// `f(x) = A x`, `g(x) = B` exactly, and the shape accessors.
fn check_matrices<const N: usize, const D: usize>(dt: f64, x: &[f64], u: &[f64]) {
    let c = chain::<N, D>(dt);
    let (x, u) = (head::<N>(x), head::<D>(u));
    let r = N / D;
    assert_eq!(c.drift(&x).to_vec(), mat_vec(&c.a_matrix(), &x));
    let g: Vec<f64> = c.input_matrix(&x).iter().flatten().copied().collect();
    assert_eq!(g, c.b_matrix());
    let b_u = mat_vec(&c.b_matrix(), &u);
    let want: Vec<f64> = mat_vec(&c.a_matrix(), &x)
        .iter()
        .zip(&b_u)
        .map(|(p, q)| p + q)
        .collect();
    assert_eq!(c.vector_field(&x, &u).to_vec(), want);
    assert_eq!(
        (c.order(), c.dim(), c.chain_order(), c.position_dim()),
        (r, D, Some(r), D)
    );
    assert_eq!(c.dt(), dt);
    let want: Vec<f64> = (0..=r)
        .map(|k| dt.powi(k as i32) / (1..=k).product::<usize>() as f64)
        .collect();
    assert_all_close(c.coefficients(), &want, 1e-15, "dt^k / k!");
}

fn dt_strategy() -> impl Strategy<Value = f64> {
    prop_oneof![1e-3f64..0.5, 0.5f64..3.0]
}

fn vec_strategy(len: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(prop_oneof![4 => -2.0f64..2.0, 1 => -100.0f64..100.0], len)
}

proptest! {
    #![proptest_config(common::proptest_config(128, "tests/chain.proptest-regressions"))]

    #[test]
    fn step_matches_dense_phi_gamma(
        dt in dt_strategy(),
        x in vec_strategy(12),
        u in vec_strategy(3),
    ) {
        for_each_chain!(check_step(dt, &x, &u));
    }

    #[test]
    fn state_at_matches_rk4_and_solves_the_ode(
        dt in dt_strategy(),
        x in vec_strategy(12),
        u in vec_strategy(3),
        frac in 0.0f64..=1.0,
    ) {
        for_each_chain!(check_state_at(dt, &x, &u, frac));
    }

    #[test]
    fn step_vjp_matches_finite_differences(
        dt in dt_strategy(),
        x in vec_strategy(12),
        u in vec_strategy(3),
        w in vec_strategy(12),
    ) {
        for_each_chain!(check_step_vjp(dt, &x, &u, &w));
    }

    #[test]
    fn position_poly_matches_state_at(
        dt in dt_strategy(),
        x in vec_strategy(12),
        u in vec_strategy(3),
        frac in 0.0f64..=1.0,
    ) {
        for_each_chain!(check_position_poly(dt, &x, &u, frac));
    }

    #[test]
    fn drift_and_input_matrix_are_a_and_b(
        dt in dt_strategy(),
        x in vec_strategy(12),
        u in vec_strategy(3),
    ) {
        for_each_chain!(check_matrices(dt, &x, &u));
    }
}

#[test]
fn phi_and_gamma_are_the_matrix_exponential() {
    for dt in [1e-3, 0.02, 0.3, 1.0, 2.5] {
        for_each_chain!(check_against_expm(dt));
    }
}

#[test]
fn double_integrator_by_hand() {
    let di = DoubleIntegrator2D::new(0.1).unwrap();
    let next = di.step(&[1.0, -1.0, 0.5, 2.0], &[3.0, -4.0]);
    let want = [
        1.0 + 0.05 + 3.0 * 0.005,
        -1.0 + 0.2 - 4.0 * 0.005,
        0.5 + 0.3,
        2.0 - 0.4,
    ];
    assert_all_close(&next, &want, 1e-15, "step");
    assert_eq!(
        di.phi_matrix(),
        [
            1.0, 0.0, 0.1, 0.0, //
            0.0, 1.0, 0.0, 0.1, //
            0.0, 0.0, 1.0, 0.0, //
            0.0, 0.0, 0.0, 1.0,
        ]
    );
    assert_all_close(
        &di.gamma_matrix(),
        &[0.005, 0.0, 0.0, 0.005, 0.1, 0.0, 0.0, 0.1],
        1e-17,
        "Gamma",
    );
    assert_eq!(
        di.a_matrix(),
        [
            0.0, 0.0, 1.0, 0.0, //
            0.0, 0.0, 0.0, 1.0, //
            0.0, 0.0, 0.0, 0.0, //
            0.0, 0.0, 0.0, 0.0,
        ]
    );
    assert_eq!(di.b_matrix(), [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
    // Half-way through the step: p = p0 + v s + u s^2 / 2 with s = 0.05.
    let mid = di.state_at(&[1.0, -1.0, 0.5, 2.0], &[3.0, -4.0], 0.05);
    let want = [
        1.0 + 0.025 + 3.0 * 0.00125,
        -1.0 + 0.1 - 4.0 * 0.00125,
        0.65,
        1.8,
    ];
    assert_all_close(&mid, &want, 1e-15, "state_at(dt / 2)");
    let (x_bar, u_bar) = di.step_vjp(&[0.0; 4], &[0.0; 2], &[1.0, 0.0, 0.0, 2.0]);
    assert_all_close(&x_bar, &[1.0, 0.0, 0.1, 2.0], 1e-16, "x_bar");
    assert_all_close(&u_bar, &[0.005, 0.2], 1e-16, "u_bar");
    let poly = di
        .position_poly(&[1.0, -1.0, 0.5, 2.0], &[3.0, -4.0], 0)
        .unwrap();
    assert_eq!(&poly[..3], &[[1.0, -1.0], [0.5, 2.0], [1.5, -2.0]]);
    assert!(poly[3..].iter().all(|c| *c == [0.0, 0.0]));
}

#[test]
fn named_shapes() {
    let d3 = DoubleIntegrator3D::new(0.1).unwrap();
    assert_eq!((d3.order(), d3.dim()), (2, 3));
    let q2 = QuadrupleIntegrator2D::new(0.1).unwrap();
    assert_eq!((q2.order(), q2.dim()), (4, 2));
    // The largest supported order.
    let top = IntegratorChain::<MAX_ORDER, 1>::new(0.1).unwrap();
    assert_eq!(top.order(), MAX_ORDER);
    assert_eq!(top.coefficients().len(), MAX_ORDER + 1);
}

#[test]
fn constructor_errors_are_exact() {
    let shape = |states, inputs| Error::ChainShape {
        states,
        inputs,
        max_order: MAX_ORDER,
    };
    assert_eq!(IntegratorChain::<3, 2>::new(0.1), Err(shape(3, 2)));
    assert_eq!(IntegratorChain::<1, 2>::new(0.1), Err(shape(1, 2)));
    assert_eq!(IntegratorChain::<0, 2>::new(0.1), Err(shape(0, 2)));
    assert_eq!(IntegratorChain::<2, 0>::new(0.1), Err(shape(2, 0)));
    assert_eq!(IntegratorChain::<0, 0>::new(0.1), Err(shape(0, 0)));
    assert_eq!(IntegratorChain::<9, 1>::new(0.1), Err(shape(9, 1)));
    assert_eq!(IntegratorChain::<18, 2>::new(0.1), Err(shape(18, 2)));
    // The shape is checked before dt.
    assert_eq!(IntegratorChain::<3, 2>::new(f64::NAN), Err(shape(3, 2)));
    for dt in [0.0, -0.0, -0.1, f64::INFINITY, f64::NEG_INFINITY] {
        assert_eq!(DoubleIntegrator2D::new(dt), Err(Error::InvalidDt { dt }));
    }
    match DoubleIntegrator2D::new(f64::NAN) {
        Err(Error::InvalidDt { dt }) => assert!(dt.is_nan()),
        other => panic!("expected InvalidDt, got {other:?}"),
    }
    // The messages name the field and the value.
    assert_eq!(
        DoubleIntegrator2D::new(-0.1).unwrap_err().to_string(),
        "time step dt must be positive and finite, got -0.1"
    );
    let msg = IntegratorChain::<3, 2>::new(0.1).unwrap_err().to_string();
    assert!(
        msg.contains("3 states and 2 inputs") && msg.contains("r <= 8"),
        "{msg}"
    );
    let di = DoubleIntegrator2D::new(0.1).unwrap();
    assert_eq!(
        di.position_poly(&[0.0; 4], &[0.0; 2], 3)
            .unwrap_err()
            .to_string(),
        "derivative order 3 exceeds the chain order r = 2"
    );
}
