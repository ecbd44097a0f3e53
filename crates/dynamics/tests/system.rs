//! The generic defaults of `System`: RK4 against the exact solution of a linear system
//! (fourth-order convergence) and exact on low-order chains, the RK4 adjoint against
//! central finite differences for the unicycle and the drag point mass, the AD
//! vector-Jacobian product against the unicycle's hand-written one, the default state
//! inside a step, and `check_state`.

mod common;

use common::{assert_all_close, close, dot, fd_gradient};
use dynamics::ad::Scalar;
use dynamics::system::{rk4, rk4_step_vjp, vector_field_vjp_ad};
use dynamics::{
    Drag, Error, IntegratorChain, MAX_SUBSTEPS, PointMassDrag, System, Unicycle, check_state,
};
use proptest::prelude::*;

/// `x' = A x + B u` with `A = -a I + w J` (a decaying rotation), `B = [0; 1]`: the flow is
/// `x(t) = x_eq + e^(-a t) R(w t) (x_0 - x_eq)` with `x_eq = u / (a^2 + w^2) [-w, a]`.
struct Spiral {
    a: f64,
    w: f64,
    dt: f64,
    substeps: usize,
}

impl Spiral {
    fn exact(&self, x: &[f64; 2], u: f64, t: f64) -> [f64; 2] {
        let k = u / (self.a * self.a + self.w * self.w);
        let eq = [-self.w * k, self.a * k];
        let (s, c) = (self.w * t).sin_cos();
        let decay = (-self.a * t).exp();
        let d = [x[0] - eq[0], x[1] - eq[1]];
        [
            eq[0] + decay * (c * d[0] - s * d[1]),
            eq[1] + decay * (s * d[0] + c * d[1]),
        ]
    }
}

impl System<2, 1> for Spiral {
    fn drift<S: Scalar>(&self, x: &[S; 2]) -> [S; 2] {
        [
            -(x[0] * self.a) - x[1] * self.w,
            x[0] * self.w - x[1] * self.a,
        ]
    }
    fn input_matrix<S: Scalar>(&self, _x: &[S; 2]) -> [[S; 1]; 2] {
        [[S::zero()], [S::one()]]
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn position_dim(&self) -> usize {
        1
    }
    fn substeps(&self) -> usize {
        self.substeps
    }
}

/// The unicycle without its hand-written `vector_field_vjp`, RK4 step, adjoint and
/// `state_at`: every one of them the generic default.
struct AdUnicycle(Unicycle);

impl System<4, 2> for AdUnicycle {
    fn drift<S: Scalar>(&self, x: &[S; 4]) -> [S; 4] {
        self.0.drift(x)
    }
    fn input_matrix<S: Scalar>(&self, x: &[S; 4]) -> [[S; 2]; 4] {
        self.0.input_matrix(x)
    }
    fn dt(&self) -> f64 {
        self.0.dt()
    }
    fn position_dim(&self) -> usize {
        self.0.position_dim()
    }
    fn substeps(&self) -> usize {
        self.0.substeps()
    }
}

#[test]
fn defaults_of_a_user_system() {
    let sys = Spiral {
        a: 0.3,
        w: 2.0,
        dt: 0.1,
        substeps: 3,
    };
    let (x, u) = ([1.0, -0.5], [0.7]);
    // f(x) + g(x) u by hand.
    assert_eq!(sys.vector_field(&x, &u), [-0.3 + 1.0, 2.0 + 0.15 + 0.7]);
    assert_eq!(sys.step(&x, &u), rk4(&sys, &x, &u, 0.1, 3));
    assert_eq!(sys.chain_order(), None);
    // Three substeps of h = dt / 3: the error is about 3 (h |lambda|)^5 / 5! = 4e-8.
    assert_all_close(
        &sys.step(&x, &u),
        &sys.exact(&x, 0.7, 0.1),
        1e-7,
        "step vs exact",
    );
}

/// Halving the RK4 step divides the global error by `2^4`.
#[test]
fn rk4_converges_with_order_four() {
    let sys = Spiral {
        a: 0.3,
        w: 2.0,
        dt: 1.0,
        substeps: 1,
    };
    let (x, u, t) = ([1.0, -0.5], 0.7, 2.0);
    let exact = sys.exact(&x, u, t);
    let err = |n: usize| {
        let y = rk4(&sys, &x, &[u], t, n);
        ((y[0] - exact[0]).powi(2) + (y[1] - exact[1]).powi(2)).sqrt()
    };
    let errors: Vec<f64> = [8, 16, 32, 64, 128].map(err).to_vec();
    for pair in errors.windows(2) {
        let ratio = pair[0] / pair[1];
        assert!(
            (15.0..17.0).contains(&ratio),
            "error ratio {ratio}, errors {errors:?}"
        );
    }
    assert!(errors[4] < 5e-8, "{errors:?}");
}

/// RK4 reproduces `exp(A h)` and `int exp(A s) ds B` through the fourth power of `A`, so it
/// is exact on chains of order `r <= 4` and misses exactly `u h^5 / 5!` in the position of
/// a fifth-order chain.
#[test]
fn rk4_is_exact_on_low_order_chains() {
    fn check<const N: usize, const D: usize>(x: &[f64], u: &[f64]) {
        let c = IntegratorChain::<N, D>::new(0.7).unwrap();
        let x: [f64; N] = std::array::from_fn(|i| x[i]);
        let u: [f64; D] = std::array::from_fn(|i| u[i]);
        assert_all_close(
            &rk4(&c, &x, &u, 0.7, 1),
            &c.step(&x, &u),
            1e-15,
            &format!("N {N} D {D}"),
        );
    }
    let x = common::data(1, 12);
    let u = common::data(2, 3);
    check::<1, 1>(&x, &u);
    check::<4, 1>(&x, &u);
    check::<4, 2>(&x, &u);
    check::<8, 2>(&x, &u);
    check::<12, 3>(&x, &u);
    let c = IntegratorChain::<5, 1>::new(0.7).unwrap();
    let x5 = [0.0; 5];
    let gap = c.step(&x5, &[1.0])[0] - rk4(&c, &x5, &[1.0], 0.7, 1)[0];
    assert!(close(gap, 0.7f64.powi(5) / 120.0, 1e-12), "gap {gap}");
}

fn unicycle_state() -> impl Strategy<Value = [f64; 4]> {
    (
        -5.0f64..5.0,
        -5.0f64..5.0,
        -7.0f64..7.0,
        prop_oneof![3 => -3.0f64..3.0, 1 => Just(0.0)],
    )
        .prop_map(|(px, py, th, v)| [px, py, th, v])
}

/// A drag model and a state `[p, v]` in `D` dimensions (velocities include rest, where the
/// smoothing of `|v|` is what matters, and high speeds).
fn drag_case<const D: usize>() -> impl Strategy<Value = (Drag, Vec<f64>)> {
    (
        0.0f64..1.0,
        0.0f64..2.0,
        prop_oneof![1e-3f64..0.05, 0.05f64..2.0],
        prop::collection::vec(-3.0f64..3.0, D),
        prop_oneof![
            2 => prop::collection::vec(-3.0f64..3.0, D),
            1 => Just(vec![0.0; D]),
            1 => prop::collection::vec(-1e-3f64..1e-3, D),
            1 => prop::collection::vec(-8.0f64..8.0, D),
        ],
    )
        .prop_map(|(c_lin, c_quad, sigma, p, v)| {
            let drag = Drag {
                c_lin,
                c_quad,
                sigma,
            };
            (drag, p.into_iter().chain(v).collect())
        })
}

/// `step_vjp` (the default RK4 adjoint for nonlinear systems) against central differences
/// of `w . step(x, u)`.
fn check_step_vjp<Sys: System<N, M>, const N: usize, const M: usize>(
    sys: &Sys,
    x: &[f64; N],
    u: &[f64; M],
    w: &[f64; N],
    what: &str,
) -> Result<(), TestCaseError> {
    let (x_bar, u_bar) = sys.step_vjp(x, u, w);
    let obj = |xs: &[f64], us: &[f64]| {
        let xs: [f64; N] = std::array::from_fn(|i| xs[i]);
        let us: [f64; M] = std::array::from_fn(|i| us[i]);
        dot(&sys.step(&xs, &us), w)
    };
    let fd_x = fd_gradient(|xs| obj(xs, u), x, 1e-6);
    let fd_u = fd_gradient(|us| obj(x, us), u, 1e-6);
    if let Some(msg) = common::mismatch(&x_bar, &fd_x, 1e-7) {
        return Err(TestCaseError::fail(format!("{what}: x_bar vs fd {msg}")));
    }
    if let Some(msg) = common::mismatch(&u_bar, &fd_u, 1e-7) {
        return Err(TestCaseError::fail(format!("{what}: u_bar vs fd {msg}")));
    }
    Ok(())
}

proptest! {
    #![proptest_config(common::proptest_config(256, "tests/system.proptest-regressions"))]

    #[test]
    fn unicycle_step_vjp_matches_fd(
        x in unicycle_state(),
        u in prop::array::uniform2(-3.0f64..3.0),
        w in prop::array::uniform4(-1.0f64..1.0),
        dt in 0.01f64..0.3,
        substeps in 1usize..=4,
    ) {
        let car = Unicycle::new(dt, substeps).unwrap();
        check_step_vjp(&car, &x, &u, &w, "unicycle")?;
        // The hand-written and the AD stage adjoints give the same step adjoint.
        let (xb, ub) = car.step_vjp(&x, &u, &w);
        let (xa, ua) = AdUnicycle(car).step_vjp(&x, &u, &w);
        assert_all_close(&xb, &xa, 1e-14, "x_bar hand vs AD");
        assert_all_close(&ub, &ua, 1e-14, "u_bar hand vs AD");
        // `rk4_step_vjp` over another horizon is the adjoint of `rk4` over it.
        let (xb, ub) = rk4_step_vjp(&car, &x, &u, 0.5 * dt, substeps + 1, &w);
        let obj = |xs: &[f64], us: &[f64]| {
            let (xs, us) = ([xs[0], xs[1], xs[2], xs[3]], [us[0], us[1]]);
            let y = rk4(&car, &xs, &us, 0.5 * dt, substeps + 1);
            dot(&y, &w)
        };
        assert_all_close(&xb, &fd_gradient(|xs| obj(xs, &u), &x, 1e-6), 1e-7, "rk4_step_vjp x_bar");
        assert_all_close(&ub, &fd_gradient(|us| obj(&x, us), &u, 1e-6), 1e-7, "rk4_step_vjp u_bar");
    }

    #[test]
    fn drag_step_vjp_matches_fd_2d(
        (drag, x) in drag_case::<2>(),
        u in prop::array::uniform2(-3.0f64..3.0),
        w in prop::array::uniform4(-1.0f64..1.0),
        dt in 0.01f64..0.2,
        substeps in 1usize..=4,
    ) {
        let sys = PointMassDrag::<4, 2>::new(drag, dt, substeps).unwrap();
        check_step_vjp(&sys, &[x[0], x[1], x[2], x[3]], &u, &w, "drag 2D")?;
    }

    #[test]
    fn drag_step_vjp_matches_fd_3d(
        (drag, x) in drag_case::<3>(),
        u in prop::array::uniform3(-3.0f64..3.0),
        w in prop::array::uniform6(-1.0f64..1.0),
        dt in 0.01f64..0.2,
        substeps in 1usize..=4,
    ) {
        let sys = PointMassDrag::<6, 3>::new(drag, dt, substeps).unwrap();
        check_step_vjp(&sys, &std::array::from_fn(|i| x[i]), &u, &w, "drag 3D")?;
    }

    /// The unicycle's hand-written `J^T w` equals the AD default to rounding, and both equal
    /// central differences of `w . (f + g u)`.
    #[test]
    fn unicycle_vector_field_vjp_hand_equals_ad(
        x in unicycle_state(),
        u in prop::array::uniform2(-3.0f64..3.0),
        w in prop::array::uniform4(-2.0f64..2.0),
    ) {
        let car = Unicycle::new(0.1, 1).unwrap();
        let (xh, uh) = car.vector_field_vjp(&x, &u, &w);
        let (xa, ua) = vector_field_vjp_ad(&car, &x, &u, &w);
        assert_all_close(&xh, &xa, 1e-15, "x_bar");
        assert_all_close(&uh, &ua, 1e-15, "u_bar");
        let obj = |xs: &[f64], us: &[f64]| {
            dot(&car.vector_field(&[xs[0], xs[1], xs[2], xs[3]], &[us[0], us[1]]), &w)
        };
        assert_all_close(&xh, &fd_gradient(|xs| obj(xs, &u), &x, 1e-6), 1e-8, "x_bar vs fd");
        assert_all_close(&uh, &fd_gradient(|us| obj(&x, us), &u, 1e-6), 1e-8, "u_bar vs fd");
    }

    #[test]
    fn drag_vector_field_vjp_matches_fd(
        (drag, x) in drag_case::<2>(),
        u in prop::array::uniform2(-3.0f64..3.0),
        w in prop::array::uniform4(-2.0f64..2.0),
    ) {
        let sys = PointMassDrag::<4, 2>::new(drag, 0.1, 1).unwrap();
        let x = [x[0], x[1], x[2], x[3]];
        let (xb, ub) = sys.vector_field_vjp(&x, &u, &w);
        let obj = |xs: &[f64], us: &[f64]| {
            dot(&sys.vector_field(&[xs[0], xs[1], xs[2], xs[3]], &[us[0], us[1]]), &w)
        };
        assert_all_close(&xb, &fd_gradient(|xs| obj(xs, &u), &x, 1e-6), 1e-7, "x_bar vs fd");
        assert_all_close(&ub, &fd_gradient(|us| obj(&x, us), &u, 1e-6), 1e-7, "u_bar vs fd");
    }

    /// The unicycle's hand-written RK4 step and adjoint give the generic `rk4` and
    /// `rk4_step_vjp`'s numbers up to rounding (the same arithmetic with `k3 = k2`, the
    /// stage headings' sines and cosines by rotation), also above the stack tape's 8
    /// substeps, and the adjoint matches central differences there too.
    #[test]
    fn unicycle_hand_rk4_equals_the_generic_one(
        x in unicycle_state(),
        u in prop_oneof![3 => prop::array::uniform2(-3.0f64..3.0), 1 => Just([0.0, 0.0])],
        w in prop::array::uniform4(-1.0f64..1.0),
        dt in 0.01f64..0.3,
        substeps in prop_oneof![1usize..=10, Just(MAX_SUBSTEPS)],
    ) {
        let car = Unicycle::new(dt, substeps).unwrap();
        assert_all_close(&car.step(&x, &u), &rk4(&car, &x, &u, dt, substeps), 1e-14, "step");
        let (xb, ub) = car.step_vjp(&x, &u, &w);
        let (xg, ug) = rk4_step_vjp(&car, &x, &u, dt, substeps, &w);
        assert_all_close(&xb, &xg, 1e-14, "step_vjp x_bar");
        assert_all_close(&ub, &ug, 1e-14, "step_vjp u_bar");
        check_step_vjp(&car, &x, &u, &w, "unicycle")?;
    }

    /// The default `state_at`: `s = dt` is the step itself (bit for bit, whatever the
    /// rounding of `substeps * dt`), `s <= 0` the start, and inside the step it is as
    /// accurate as the step.
    #[test]
    fn default_state_at(
        x in unicycle_state(),
        u in prop::array::uniform2(-3.0f64..3.0),
        dt in prop_oneof![Just(0.1), Just(0.05), Just(0.02), 0.01f64..0.3],
        substeps in prop_oneof![1usize..=8, Just(MAX_SUBSTEPS)],
        frac in 0.0f64..=1.0,
    ) {
        let car = AdUnicycle(Unicycle::new(dt, substeps).unwrap());
        prop_assert_eq!(car.state_at(&x, &u, dt), car.step(&x, &u));
        prop_assert_eq!(car.state_at(&x, &u, 0.0), x);
        prop_assert_eq!(car.state_at(&x, &u, -dt), x);
        // The unicycle's own (hand RK4): the same properties, and the default's numbers.
        let hand = &car.0;
        prop_assert_eq!(hand.state_at(&x, &u, dt), hand.step(&x, &u));
        prop_assert_eq!(hand.state_at(&x, &u, 0.0), x);
        prop_assert_eq!(hand.state_at(&x, &u, -dt), x);
        let s = frac * dt;
        assert_all_close(&hand.state_at(&x, &u, s), &car.state_at(&x, &u, s), 1e-14, "hand vs default");
        let s = frac * dt;
        let phi = |y: &[f64]| car.vector_field(&[y[0], y[1], y[2], y[3]], &u).to_vec();
        let reference = common::rk4_reference(phi, &x, s, 1000);
        // The substeps inside are at most `h = dt / substeps` long: the global RK4 error is
        // `O(s h^4)`, with a constant below 1 for these speeds and turn rates.
        let h = dt / substeps as f64;
        let tol = s * h.powi(4) + 1e-13;
        assert_all_close(&car.state_at(&x, &u, s), &reference, tol, "state_at vs fine RK4");
    }
}

#[test]
fn default_state_at_reuses_the_substeps_of_the_step() {
    // 3 * 0.1 / 0.1 rounds to 3.0000000000000004: the step must still take 3 substeps.
    let car = AdUnicycle(Unicycle::new(0.1, 3).unwrap());
    let (x, u) = ([0.0, 0.0, 0.3, 2.0], [1.0, 2.0]);
    assert_eq!(car.state_at(&x, &u, 0.1), car.step(&x, &u));
    assert_eq!(car.state_at(&x, &u, 0.1), rk4(&car, &x, &u, 0.1, 3));
    // Half-way: ceil(3 / 2) = 2 substeps of length 0.025.
    assert_eq!(car.state_at(&x, &u, 0.05), rk4(&car, &x, &u, 0.05, 2));
    // The unicycle's own `state_at` counts its substeps the same way.
    let hand = &car.0;
    assert_eq!(hand.state_at(&x, &u, 0.1), hand.step(&x, &u));
    let want = rk4(hand, &x, &u, 0.05, 2);
    assert_all_close(&hand.state_at(&x, &u, 0.05), &want, 1e-15, "2 substeps");
    let three = rk4(hand, &x, &u, 0.05, 3);
    assert!(
        (hand.state_at(&x, &u, 0.05)[0] - three[0]).abs() > 1e-12,
        "not 3 substeps"
    );
}

#[test]
fn check_state_errors_are_exact() {
    assert_eq!(check_state::<2>("x0", &[1.0, 2.0]), Ok([1.0, 2.0]));
    assert_eq!(
        check_state::<2>("x0", &[1.0]),
        Err(Error::LengthMismatch {
            name: "x0",
            expected: 2,
            got: 1
        })
    );
    assert_eq!(
        check_state::<3>("x0", &[1.0, 2.0, f64::INFINITY]),
        Err(Error::NonFinite {
            name: "x0",
            index: 2,
            value: f64::INFINITY
        })
    );
    match check_state::<2>("start", &[f64::NAN, 0.0]) {
        Err(Error::NonFinite {
            name: "start",
            index: 0,
            value,
        }) => assert!(value.is_nan()),
        other => panic!("expected NonFinite, got {other:?}"),
    }
    assert_eq!(
        check_state::<2>("x0", &[1.0, f64::NEG_INFINITY])
            .unwrap_err()
            .to_string(),
        "x0[1] must be finite, got -inf"
    );
}
