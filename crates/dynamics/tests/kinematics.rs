//! `System::position_kinematics` against the vector field it summarises: `p' = v(x)` is the
//! position block of `f(x) + g(x) u` for every `u`, and `p'' = a_0(x) + B(x) u` is
//! `(dv/dx) (f(x) + g(x) u)` (the Jacobian by duals); hand-checked unicycle values; `None`
//! for chains of another order than 2.

use dynamics::ad::jacobian;
use dynamics::{
    DoubleIntegrator2D, DoubleIntegrator3D, Drag, MAX_POSITION_DIM, PointMassDrag,
    QuadrupleIntegrator2D, System, Unicycle,
};
use proptest::prelude::*;

fn check<Sys: System<N, M>, const N: usize, const M: usize>(
    sys: &Sys,
    x: &[f64; N],
    u: &[f64; M],
) -> Result<(), TestCaseError> {
    let d = sys.position_dim();
    let kin = sys.position_kinematics(x).expect("relative degree 2");
    let phi = sys.vector_field(x, u);
    let (_, jac) = jacobian(x, |xd| {
        let k = sys.position_kinematics(xd).expect("relative degree 2");
        k.velocity
    });
    for i in 0..MAX_POSITION_DIM {
        let (v, a0) = (kin.velocity[i], kin.drift[i]);
        if i >= d {
            prop_assert!(v == 0.0 && a0 == 0.0 && kin.input[i].iter().all(|b| *b == 0.0));
            continue;
        }
        prop_assert!(
            (v - phi[i]).abs() <= 1e-14 * (1.0 + v.abs()),
            "p'[{i}] {v} vs {}",
            phi[i]
        );
        let mut acc = a0;
        for (b, uj) in kin.input[i].iter().zip(u) {
            acc += b * uj;
        }
        let want: f64 = (0..N).map(|k| jac[i][k] * phi[k]).sum();
        prop_assert!(
            (acc - want).abs() <= 1e-13 * (1.0 + want.abs()),
            "p''[{i}] {acc} vs {want}"
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn kinematics_agree_with_the_vector_field(
        x in prop::array::uniform4(-3.0f64..3.0),
        theta in -20.0f64..20.0,
        v in prop_oneof![Just(0.0), -2.0f64..2.0],
        u in prop::array::uniform3(-2.0f64..2.0),
    ) {
        let car = Unicycle::new(0.05, 2).unwrap();
        check(&car, &[x[0], x[1], theta, v], &[u[0], u[1]])?;
        let drag = PointMassDrag::<4, 2>::new(Drag::default(), 0.05, 2).unwrap();
        check(&drag, &x, &[u[0], u[1]])?;
        let drag3 = PointMassDrag::<6, 3>::new(Drag::default(), 0.05, 1).unwrap();
        check(&drag3, &[x[0], x[1], x[2], x[3], v, theta], &u)?;
        check(&DoubleIntegrator2D::new(0.05).unwrap(), &x, &[u[0], u[1]])?;
        let di3 = DoubleIntegrator3D::new(0.05).unwrap();
        check(&di3, &[x[0], x[1], x[2], x[3], v, theta], &u)?;
    }
}

#[test]
fn unicycle_kinematics_by_hand() {
    // Heading +y (theta = pi/2) at v = 2: p' = (0, 2) up to the rounding of cos(pi/2),
    // B = [e, v e_perp] = [[0, -2], [1, 0]].
    let car = Unicycle::new(0.05, 1).unwrap();
    let th = std::f64::consts::FRAC_PI_2;
    let k = car.position_kinematics(&[1.0, -1.0, th, 2.0]).unwrap();
    let (s, c) = th.sin_cos();
    assert_eq!(k.velocity, [2.0 * c, 2.0 * s, 0.0]);
    assert_eq!(k.drift, [0.0; 3]);
    assert_eq!(k.input, [[c, -2.0], [1.0, 2.0 * c], [0.0, 0.0]]);
}

#[test]
fn only_order_two_chains_have_position_kinematics() {
    let q = QuadrupleIntegrator2D::new(0.05).unwrap();
    assert!(q.position_kinematics(&[0.0; 8]).is_none());
    let di = DoubleIntegrator2D::new(0.05).unwrap();
    let k = di.position_kinematics(&[1.0, 2.0, 3.0, 4.0]).unwrap();
    assert_eq!(k.velocity, [3.0, 4.0, 0.0]);
    assert_eq!(k.input, [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]);
}
