//! Garbage input never panics: NaN, infinities, huge and tiny magnitudes, zero rows,
//! wrong lengths. Every call returns either a typed error or finite values.

mod common;

use common::proptest_config;
use diffqp::{
    ActiveSet, DenseGrads, DenseQp, DenseSolution, DenseSolver, EcbfGrads, EcbfQp, InputLimits,
    Mode, Settings, solve_clarabel,
};
use proptest::collection::vec;
use proptest::prelude::*;

/// Finite but hostile values.
fn garbage() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -10.0..10.0f64,
        2 => Just(0.0),
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(1e150),
        1 => Just(1e-300),
        1 => Just(f64::MIN_POSITIVE / 4.0),
        1 => prop::num::f64::NORMAL,
    ]
}

fn non_finite() -> impl Strategy<Value = f64> {
    prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]
}

/// `len` hostile values, one of them replaced by NaN or an infinity in a fifth of the
/// cases.
fn values(len: usize) -> impl Strategy<Value = Vec<f64>> {
    (
        vec(garbage(), len),
        prop::option::weighted(0.2, (any::<prop::sample::Index>(), non_finite())),
    )
        .prop_map(|(mut v, poison)| {
            if let (Some((i, x)), false) = (poison, v.is_empty()) {
                let k = i.index(v.len());
                v[k] = x;
            }
            v
        })
}

/// Either garbage everywhere or a positive definite `B B^T + s I` with a wild scale.
fn matrix(n: usize) -> impl Strategy<Value = Vec<f64>> {
    prop_oneof![
        values(n * n),
        (
            vec(-1.0..1.0f64, n * n),
            prop_oneof![Just(1.0), Just(1e150), Just(1e-150), Just(1e300)]
        )
            .prop_map(move |(b, s)| {
                let mut p = vec![0.0; n * n];
                for i in 0..n {
                    for j in 0..n {
                        p[i * n + j] = s * (0..n).map(|k| b[i * n + k] * b[j * n + k]).sum::<f64>();
                    }
                    p[i * n + i] += s;
                }
                p
            }),
    ]
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Length `len`, or occasionally one off.
fn length(len: usize) -> impl Strategy<Value = usize> {
    prop_oneof![8 => Just(len), 1 => Just(len + 1), 1 => Just(len.saturating_sub(1))]
}

proptest! {
    #![proptest_config(proptest_config(1000, "proptest-regressions/garbage.txt"))]

    #[test]
    fn dense_garbage_never_panics(
        (n, p, q, g, h, zero_rows, z_bar, warm) in (1..=6usize, 0..=6usize).prop_flat_map(|(n, m)| (
            Just(n),
            matrix(n),
            length(n).prop_flat_map(values),
            length(m * n).prop_flat_map(values),
            values(m),
            vec(any::<bool>(), m),
            length(n).prop_flat_map(values),
            vec(0..8usize, 0..4),
        ))
    ) {
        let mut g = g;
        for (i, zero) in zero_rows.iter().enumerate() {
            if *zero && (i + 1) * n <= g.len() {
                g[i * n..(i + 1) * n].fill(0.0);
            }
        }
        let Ok(qp) = DenseQp::new(&p, &q, &g, &h) else { return Ok(()) };
        prop_assert!(all_finite(&p) && all_finite(&q) && all_finite(&g) && all_finite(&h));
        let mut solver = DenseSolver::new(Settings::default()).unwrap();
        let mut sol = DenseSolution::new();
        let mut grads = DenseGrads::new();
        for warm_start in [None, Some(&warm[..])] {
            if solver.solve(&qp, warm_start, &mut sol).is_ok() {
                prop_assert!(all_finite(sol.z()) && all_finite(sol.lambda()));
                prop_assert!(sol.lambda().iter().all(|&l| l >= 0.0));
                if solver.backward(&qp, &sol, &z_bar, &mut grads).is_ok() {
                    for part in [grads.dp(), grads.dq(), grads.dg(), grads.dh()] {
                        prop_assert!(all_finite(part));
                    }
                }
            }
        }
        if let Ok(cl) = solve_clarabel(&qp, &Settings::default()) {
            prop_assert!(all_finite(cl.z()) && all_finite(cl.lambda()));
        }
    }

    #[test]
    fn ecbf_garbage_never_panics(
        (d, m_max, u_perf, a, b, zeta, hard, warm, u_bar, delta_bar, lims) in (
            prop_oneof![9 => 1..=4usize, 1 => Just(0usize), 1 => Just(5usize)],
            prop_oneof![3 => 0..=8usize, 1 => 9..=32usize],
            prop_oneof![9 => Just(0usize), 1 => 1..=2usize],
        ).prop_flat_map(|(d, m, extra)| (
            Just(d),
            Just(if extra == 0 { m } else { m.saturating_sub(extra) }),
            length(d).prop_flat_map(values),
            length(m * d).prop_flat_map(values),
            values(m),
            prop_oneof![4 => garbage(), 1 => non_finite()],
            any::<bool>(),
            any::<u32>(),
            length(d).prop_flat_map(values),
            length(m).prop_flat_map(values),
            prop::option::of((length(d).prop_flat_map(values), length(d).prop_flat_map(values))),
        ))
    ) {
        let Ok(mut qp) = EcbfQp::new(d, m_max) else { return Ok(()) };
        if let Some((lo, hi)) = &lims {
            // Garbage limits must be refused with an error, valid ones accepted.
            let (lo, hi): (Vec<f64>, Vec<f64>) = lo.iter().zip(hi).map(|(x, y)| (x.min(*y), x.max(*y))).unzip();
            match InputLimits::new(&lo, &hi).and_then(|l| qp.clone().with_limits(l)) {
                Ok(limited) => qp = limited,
                Err(e) => prop_assert!(!e.to_string().is_empty()),
            }
        }
        let mode = if hard { Mode::Hard } else { Mode::Slack(zeta.abs()) };
        let warm = ActiveSet::from_indices(&(0..32).filter(|j| warm & (1 << j) != 0).collect::<Vec<_>>()).unwrap();
        let Ok(sol) = qp.solve(&u_perf, &a, &b, mode, Some(warm)) else { return Ok(()) };
        prop_assert!(all_finite(sol.u()) && sol.delta().all(f64::is_finite) && all_finite(sol.lambda()));
        prop_assert!(all_finite(sol.mu_lower()) && all_finite(sol.mu_upper()));
        if let Some(l) = qp.limits() {
            for i in 0..d {
                prop_assert!(l.u_min()[i] <= sol.u()[i] && sol.u()[i] <= l.u_max()[i], "{sol:?} outside {l:?}");
            }
        }
        let m = b.len();
        let (mut up_bar, mut a_bar, mut b_bar) = (vec![0.0; d], vec![0.0; m * d], vec![0.0; m]);
        let (mut lo_bar, mut hi_bar) = (vec![0.0; d], vec![0.0; d]);
        let grads = EcbfGrads { u_perf: &mut up_bar, a: &mut a_bar, b: &mut b_bar, u_min: &mut lo_bar, u_max: &mut hi_bar };
        if qp.backward_full(&sol, &a, &u_bar, &delta_bar, grads).is_ok() {
            prop_assert!(all_finite(&up_bar) && all_finite(&a_bar) && all_finite(&b_bar));
            prop_assert!(all_finite(&lo_bar) && all_finite(&hi_bar));
        }
    }
}

/// A one-row value `a . u_perf + b` that overflows to `-inf` from finite data (the row
/// wants a multiplier) is an error naming it, never `u = u_perf` with `lambda = 0`; ten
/// times smaller data is solved exactly.
#[test]
fn an_overflowing_row_value_is_an_error_not_u_perf() {
    for mode in [Mode::Hard, Mode::Slack(1e3)] {
        let qp = EcbfQp::new(2, 1).unwrap();
        let err = qp
            .solve(&[-1e308, 0.0], &[1.0, 0.0], &[-1e308], mode, None)
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "a . u_perf + b[0] is out of the range of f64 after scaling: -inf"
        );
        let sol = qp
            .solve(&[-1e307, 0.0], &[1.0, 0.0], &[-1e307], mode, None)
            .unwrap();
        if mode == Mode::Hard {
            // The row a . u + b >= 0 binds: u_0 = -b = 1e307.
            assert_eq!(sol.u(), &[1e307, 0.0]);
        } else {
            assert!(sol.u()[0] > -1e307 && sol.lambda()[0] > 0.0, "{sol:?}");
        }
    }
}
