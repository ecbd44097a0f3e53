//! Performance controllers: `LinearFeedback` and its hand-written adjoint against the AD
//! default and central finite differences, `UnicycleGoal` values, adjoint and closed loop,
//! and the exact constructor errors.

mod common;

use common::{assert_all_close, dot, fd_gradient};
use dynamics::ad::Scalar;
use dynamics::{Controller, Error, LinearFeedback, System, Unicycle, UnicycleGains, UnicycleGoal};
use proptest::prelude::*;

/// A controller that only implements `control`, so `control_vjp` is the AD default.
struct AdOnly<C>(C);

impl<C: Controller<N, M>, const N: usize, const M: usize> Controller<N, M> for AdOnly<C> {
    fn control<S: Scalar>(&self, x: &[S; N]) -> [S; M] {
        self.0.control(x)
    }
}

fn fd_vjp<C: Controller<N, M>, const N: usize, const M: usize>(
    k: &C,
    x: &[f64; N],
    u_bar: &[f64; M],
) -> Vec<f64> {
    fd_gradient(
        |xs| {
            dot(
                &k.control(&std::array::from_fn::<f64, N, _>(|i| xs[i])),
                u_bar,
            )
        },
        x,
        1e-6,
    )
}

#[test]
fn linear_feedback_by_hand() {
    let k = LinearFeedback::new(
        [[1.0, 2.0, 0.0], [0.0, -1.0, 3.0]],
        [1.0, 0.0, -1.0],
        [0.5, -0.5],
    )
    .unwrap();
    // x - x_ref = [1, 2, 2].
    let x = [2.0, 2.0, 1.0];
    assert_eq!(k.control(&x), [0.5 - 5.0, -0.5 - 4.0]);
    assert_eq!(k.control(&[1.0, 0.0, -1.0]), [0.5, -0.5]);
    // -K^T u_bar.
    assert_eq!(k.control_vjp(&x, &[1.0, 2.0]), [-1.0, 0.0, -6.0]);
    assert_eq!(AdOnly(k).control_vjp(&x, &[1.0, 2.0]), [-1.0, 0.0, -6.0]);
    assert_eq!(k.gain(), &[[1.0, 2.0, 0.0], [0.0, -1.0, 3.0]]);
    assert_eq!(k.x_ref(), &[1.0, 0.0, -1.0]);
}

proptest! {
    #![proptest_config(common::proptest_config(256, "tests/controller.proptest-regressions"))]

    /// The override `-K^T u_bar` equals the AD default and central differences.
    #[test]
    fn linear_feedback_vjp_override_equals_ad_and_fd(
        gain in prop::array::uniform2(prop::array::uniform4(-5.0f64..5.0)),
        x_ref in prop::array::uniform4(-2.0f64..2.0),
        u_ref in prop::array::uniform2(-2.0f64..2.0),
        x in prop::array::uniform4(-10.0f64..10.0),
        u_bar in prop::array::uniform2(-2.0f64..2.0),
    ) {
        let k = LinearFeedback::new(gain, x_ref, u_ref).unwrap();
        let hand = k.control_vjp(&x, &u_bar);
        let ad = AdOnly(k).control_vjp(&x, &u_bar);
        assert_all_close(&hand, &ad, 1e-15, "hand vs AD");
        assert_all_close(&hand, &fd_vjp(&k, &x, &u_bar), 1e-8, "hand vs fd");
        // And the forward pass against the formula.
        for (i, row) in gain.iter().enumerate() {
            let want = u_ref[i] - (0..4).map(|j| row[j] * (x[j] - x_ref[j])).sum::<f64>();
            prop_assert!(common::close(k.control(&x)[i], want, 1e-14));
        }
    }

    #[test]
    fn unicycle_goal_vjp_matches_fd(
        x in (-3.0f64..3.0, -3.0f64..3.0, -7.0f64..7.0, -2.0f64..2.0),
        goal in prop::array::uniform2(-3.0f64..3.0),
        gains in (
            0.2f64..3.0,
            0.2f64..3.0,
            0.2f64..5.0,
            0.3f64..3.0,
            prop_oneof![0.01f64..0.1, 0.1f64..1.0],
        ),
        u_bar in prop::array::uniform2(-2.0f64..2.0),
    ) {
        let x = [x.0, x.1, x.2, x.3];
        let (k_v, k_a, k_omega, v_max, rho) = gains;
        let gains = UnicycleGains { k_v, k_a, k_omega, v_max, rho };
        let k = UnicycleGoal::new(goal, gains).unwrap();
        let got = k.control_vjp(&x, &u_bar);
        if let Some(msg) = common::mismatch(&got, &fd_vjp(&k, &x, &u_bar), 1e-6) {
            return Err(TestCaseError::fail(format!("control_vjp vs fd {msg}")));
        }
        // The hand-written adjoint against the AD default, to rounding.
        let ad = AdOnly(k).control_vjp(&x, &u_bar);
        let scale = ad.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
        for i in 0..4 {
            prop_assert!(
                (got[i] - ad[i]).abs() <= 1e-13 * scale,
                "x_bar[{}]: hand {} vs AD {}", i, got[i], ad[i]
            );
        }
    }

    /// Far from the goal along the heading (`tanh` saturated) and at it (`z = 0`) the hand
    /// adjoint still agrees with the AD default.
    #[test]
    fn unicycle_goal_vjp_at_saturation_and_at_the_goal(
        dist in prop_oneof![Just(0.0), 1e-9f64..1e-3, 10.0f64..60.0],
        th in -7.0f64..7.0,
        v in -2.0f64..2.0,
        u_bar in prop::array::uniform2(-2.0f64..2.0),
    ) {
        let k = UnicycleGoal::new([1.0, -0.5], UnicycleGains::default()).unwrap();
        let x = [1.0 - dist * th.cos(), -0.5 - dist * th.sin(), th, v];
        let got = k.control_vjp(&x, &u_bar);
        let ad = AdOnly(k).control_vjp(&x, &u_bar);
        let scale = ad.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
        for i in 0..4 {
            prop_assert!(
                (got[i] - ad[i]).abs() <= 1e-13 * scale,
                "x_bar[{}]: hand {} vs AD {}", i, got[i], ad[i]
            );
        }
    }
}

#[test]
fn unicycle_goal_values() {
    let gains = UnicycleGains::default();
    let UnicycleGains {
        k_v,
        k_a,
        k_omega,
        v_max,
        rho,
    } = gains;
    let k = UnicycleGoal::new([2.0, 0.0], gains).unwrap();
    assert_eq!(k.goal(), [2.0, 0.0]);
    // At the goal: brake, no turn.
    assert_eq!(k.control(&[2.0, 0.0, 0.7, 1.2]), [-k_a * 1.2, 0.0]);
    // Facing the goal at rest: accelerate towards v_max tanh(k_v d / v_max), no turn.
    let want_a = k_a * v_max * (k_v * 2.0 / v_max).tanh();
    let u = k.control(&[0.0, 0.0, 0.0, 0.0]);
    assert!(common::close(u[0], want_a, 1e-15) && u[1] == 0.0, "{u:?}");
    // Goal behind: back up.
    let u = k.control(&[4.0, 0.0, 0.0, 0.0]);
    assert!(common::close(u[0], -want_a, 1e-15) && u[1] == 0.0, "{u:?}");
    // Goal to the left: turn left (omega > 0) at k_omega |e| / sqrt(|e|^2 + rho^2).
    let u = k.control(&[2.0, -1.0, 0.0, 0.5]);
    assert!(common::close(u[0], -k_a * 0.5, 1e-15), "{u:?}");
    assert!(
        common::close(u[1], k_omega / (1.0 + rho * rho).sqrt(), 1e-15),
        "{u:?}"
    );
    // ... and right when it is on the right.
    let u = k.control(&[2.0, 1.0, 0.0, 0.5]);
    assert!(
        common::close(u[1], -k_omega / (1.0 + rho * rho).sqrt(), 1e-15),
        "{u:?}"
    );
}

#[test]
fn unicycle_goal_drives_the_unicycle_to_its_goal() {
    let car = Unicycle::new(0.05, 2).unwrap();
    let cases = [
        ([0.0, 0.0, 0.0, 0.0], [2.0, 1.0]),
        ([0.0, 0.0, std::f64::consts::PI, 0.0], [2.0, 1.0]),
        ([0.0, 0.0, 0.0, 0.0], [0.0, 2.0]),
        ([0.0, 0.0, 0.0, 0.0], [-2.0, 0.0]),
        ([1.0, -1.0, 1.0, 1.5], [-2.0, 0.0]),
        ([5.0, 5.0, -2.0, -1.0], [0.0, 0.0]),
    ];
    for (start, goal) in cases {
        let k = UnicycleGoal::new(goal, UnicycleGains::default()).unwrap();
        let mut x = start;
        for _ in 0..600 {
            x = car.step(&x, &k.control(&x));
        }
        let dist = (x[0] - goal[0]).hypot(x[1] - goal[1]);
        assert!(
            dist < 1e-2,
            "from {start:?} to {goal:?}: final distance {dist}, state {x:?}"
        );
        assert!(x[3].abs() < 1e-2, "from {start:?}: final speed {}", x[3]);
    }
}

#[test]
fn constructor_errors_are_exact() {
    let ok = LinearFeedback::<2, 2>::new([[1.0, 0.0], [0.0, 1.0]], [0.0; 2], [0.0; 2]);
    assert!(ok.is_ok());
    // The index of a gain entry is its row-major position.
    assert_eq!(
        LinearFeedback::<2, 2>::new([[1.0, 0.0], [f64::INFINITY, 1.0]], [0.0; 2], [0.0; 2]),
        Err(Error::NonFinite {
            name: "gain",
            index: 2,
            value: f64::INFINITY
        })
    );
    assert_eq!(
        LinearFeedback::<3, 1>::new([[1.0, 0.0, 0.0]], [0.0, 0.0, f64::NEG_INFINITY], [0.0]),
        Err(Error::NonFinite {
            name: "x_ref",
            index: 2,
            value: f64::NEG_INFINITY
        })
    );
    assert!(matches!(
        LinearFeedback::<1, 2>::new([[1.0], [1.0]], [0.0], [0.0, f64::NAN]),
        Err(Error::NonFinite { name: "u_ref", index: 1, value }) if value.is_nan()
    ));

    let base = UnicycleGains::default();
    assert_eq!(
        UnicycleGoal::new([0.0, f64::INFINITY], base),
        Err(Error::NonFinite {
            name: "goal",
            index: 1,
            value: f64::INFINITY
        })
    );
    let reason = "unicycle controller gains must be finite and positive";
    type Set = fn(&mut UnicycleGains, f64);
    let fields: [(&str, Set); 5] = [
        ("k_v", |g, v| g.k_v = v),
        ("k_a", |g, v| g.k_a = v),
        ("k_omega", |g, v| g.k_omega = v),
        ("v_max", |g, v| g.v_max = v),
        ("rho", |g, v| g.rho = v),
    ];
    for (name, set) in fields {
        for value in [0.0, -1.0, f64::INFINITY] {
            let mut gains = base;
            set(&mut gains, value);
            assert_eq!(
                UnicycleGoal::new([1.0, 0.0], gains),
                Err(Error::InvalidParameter {
                    name,
                    value,
                    reason
                })
            );
        }
        let mut gains = base;
        set(&mut gains, f64::NAN);
        assert!(matches!(
            UnicycleGoal::new([1.0, 0.0], gains),
            Err(Error::InvalidParameter { name: n, value, .. }) if n == name && value.is_nan()
        ));
    }
    let mut gains = base;
    gains.rho = -0.5;
    assert_eq!(
        UnicycleGoal::new([1.0, 0.0], gains)
            .unwrap_err()
            .to_string(),
        "rho = -0.5: unicycle controller gains must be finite and positive"
    );
}
