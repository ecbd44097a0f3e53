//! `EcbfQp::solve_in_place` is `EcbfQp::solve` writing into an existing solution: for any
//! problem (both modes, `m = 0..=32` rows, with or without input limits, feasible or not)
//! and any previous content of the buffer (another row count, mode or limits), the result
//! and the error are those of `solve`, bit for bit; in particular its straight-line
//! single-row paths.

use diffqp::{ActiveSet, EcbfQp, EcbfSolution, InputLimits, Mode};
use proptest::collection::vec;
use proptest::prelude::*;

fn mode() -> impl Strategy<Value = Mode> {
    prop_oneof![
        Just(Mode::Hard),
        (-1.0..4.0f64).prop_map(|e| Mode::Slack(10f64.powf(e)))
    ]
}

/// `(d, u_perf, a, b, mode, warm)` with about half the rows violated by `u_perf`.
fn problem() -> impl Strategy<Value = (usize, Vec<f64>, Vec<f64>, Vec<f64>, Mode, u64)> {
    (1..=4usize, prop_oneof![3 => 0..=8usize, 1 => 9..=32usize]).prop_flat_map(|(d, m)| {
        (
            Just(d),
            vec(-2.0..2.0f64, d),
            vec(-3.0..3.0f64, m * d),
            vec(-2.0..2.0f64, m),
            mode(),
            any::<u64>(),
        )
    })
}

/// A warm start from the low 32 bits when bit 63 is set.
fn warm(bits: u64, m: usize) -> Option<ActiveSet> {
    let rows: Vec<usize> = (0..m).filter(|j| bits & (1 << j) != 0).collect();
    (bits >> 63 != 0).then(|| ActiveSet::from_indices(&rows).unwrap())
}

/// Optional limits on `d` inputs: two-sided, one-sided or fixed per coordinate.
fn limits(d: usize, spec: &[(f64, f64, u8)]) -> Option<InputLimits> {
    if spec.is_empty() {
        return None;
    }
    let (lo, hi): (Vec<f64>, Vec<f64>) = spec[..d]
        .iter()
        .map(|&(lo, w, kind)| match kind % 4 {
            0 => (lo, lo + w),
            1 => (lo, f64::INFINITY),
            2 => (f64::NEG_INFINITY, lo + w),
            _ => (lo, lo),
        })
        .unzip();
    Some(InputLimits::new(&lo, &hi).unwrap())
}

fn limit_spec() -> impl Strategy<Value = Vec<(f64, f64, u8)>> {
    prop_oneof![
        Just(Vec::new()),
        vec((-1.5..0.5f64, 0.2..2.5f64, any::<u8>()), 4),
    ]
}

fn solver(d: usize, m_max: usize, spec: &[(f64, f64, u8)]) -> EcbfQp {
    let qp = EcbfQp::new(d, m_max).unwrap();
    match limits(d, spec) {
        Some(l) => qp.with_limits(l).unwrap(),
        None => qp,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn solve_in_place_equals_solve(
        (d, u_perf, a, b, mode, bits) in problem(),
        dirty in (vec(-2.0..2.0f64, 4), vec(-3.0..3.0f64, 128), vec(-2.0..2.0f64, 32), mode()),
        spec in limit_spec(),
        dirty_spec in limit_spec(),
    ) {
        let qp = solver(d, 32, &spec);
        let m = b.len();
        let b: Vec<f64> = (0..m)
            .map(|j| b[j] - (0..d).map(|i| a[j * d + i] * u_perf[i]).sum::<f64>())
            .collect();
        let expected = qp.solve(&u_perf, &a, &b, mode, warm(bits, m));
        // A buffer holding some other solution (another row count, mode and limits), or,
        // if that one is infeasible, a trivial one.
        let other = solver(d, 32, &dirty_spec);
        let md = 1 + (bits >> 40) as usize % 32;
        let mut sol: EcbfSolution = other
            .solve(&dirty.0[..d], &dirty.1[..md * d], &dirty.2[..md], dirty.3, None)
            .or_else(|_| other.solve(&u_perf, &[], &[], Mode::Hard, None))
            .unwrap();
        let got = qp.solve_in_place(&u_perf, &a, &b, mode, warm(bits, m), &mut sol);
        match expected {
            Ok(want) => {
                prop_assert!(got.is_ok(), "{got:?}");
                prop_assert_eq!(sol, want);
            }
            Err(e) => prop_assert_eq!(got.unwrap_err().to_string(), e.to_string()),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// The single-row fast paths (with and without limits), with rows that are inactive,
    /// active, weakly active (`a . u_perf + b = 0`) or degenerate (`a = 0`).
    #[test]
    fn one_row_in_place_equals_solve(
        d in 1..=4usize,
        u_perf in vec(-2.0..2.0f64, 4),
        a in vec(-3.0..3.0f64, 4),
        offset in prop_oneof![Just(0.0), -2.0..2.0f64],
        zero_row in prop::bool::weighted(0.1),
        mode in mode(),
        spec in limit_spec(),
    ) {
        let qp = solver(d, 1, &spec);
        let a: Vec<f64> = if zero_row { vec![0.0; d] } else { a[..d].to_vec() };
        let b = [offset - (0..d).map(|i| a[i] * u_perf[i]).sum::<f64>()];
        let mut sol = qp.solve(&u_perf[..d], &a, &[1.0], Mode::Hard, None)
            .unwrap_or_else(|_| qp.solve(&u_perf[..d], &[], &[], Mode::Hard, None).unwrap());
        let got = qp.solve_in_place(&u_perf[..d], &a, &b, mode, None, &mut sol);
        match qp.solve(&u_perf[..d], &a, &b, mode, None) {
            Ok(want) => {
                prop_assert!(got.is_ok(), "{got:?}");
                prop_assert_eq!(sol, want);
            }
            Err(e) => prop_assert_eq!(got.unwrap_err().to_string(), e.to_string()),
        }
    }
}

#[test]
fn errors_are_those_of_solve() {
    let qp = EcbfQp::new(2, 2).unwrap();
    let mut sol = qp.solve(&[0.0, 0.0], &[], &[], Mode::Hard, None).unwrap();
    for (u_perf, a, b, mode) in [
        (&[0.0][..], &[1.0, 0.0][..], &[0.0][..], Mode::Hard),
        (
            &[0.0, 0.0][..],
            &[1.0, 0.0, 0.0][..],
            &[0.0][..],
            Mode::Hard,
        ),
        (
            &[0.0, f64::NAN][..],
            &[1.0, 0.0][..],
            &[0.0][..],
            Mode::Hard,
        ),
        (
            &[0.0, 0.0][..],
            &[1.0, 0.0][..],
            &[0.0][..],
            Mode::Slack(-1.0),
        ),
        (&[0.0, 0.0][..], &[0.0; 6][..], &[0.0; 3][..], Mode::Hard),
        (
            &[0.0, 0.0][..],
            &[1.0, f64::INFINITY][..],
            &[0.0][..],
            Mode::Slack(1e3),
        ),
        (
            &[0.0, 0.0][..],
            &[1.0, 0.0][..],
            &[f64::NAN][..],
            Mode::Slack(1e3),
        ),
        // One row a = 0 with 0 + b < 0: infeasible without slack.
        (&[0.0, 0.0][..], &[0.0, 0.0][..], &[-1.0][..], Mode::Hard),
        // u_0 >= 1 and u_0 <= -1: infeasible without slack.
        (
            &[0.0, 0.0][..],
            &[1.0, 0.0, -1.0, 0.0][..],
            &[-1.0, -1.0][..],
            Mode::Hard,
        ),
    ] {
        let want = qp.solve(u_perf, a, b, mode, None).unwrap_err();
        let got = qp
            .solve_in_place(u_perf, a, b, mode, None, &mut sol)
            .unwrap_err();
        assert_eq!(got.to_string(), want.to_string());
    }
}
