//! `EcbfQp::solve_in_place` is `EcbfQp::solve` writing into an existing solution: for any
//! problem (both modes, `m = 0..8` rows, feasible or not) and any previous content of the
//! buffer, the result and the error are those of `solve`, bit for bit; in particular its
//! straight-line single-row path.

use diffqp::{ActiveSet, EcbfQp, EcbfSolution, Mode};
use proptest::collection::vec;
use proptest::prelude::*;

fn mode() -> impl Strategy<Value = Mode> {
    prop_oneof![
        Just(Mode::Hard),
        (-1.0..4.0f64).prop_map(|e| Mode::Slack(10f64.powf(e)))
    ]
}

/// `(d, u_perf, a, b, mode, warm)` with about half the rows violated by `u_perf`.
fn problem() -> impl Strategy<Value = (usize, Vec<f64>, Vec<f64>, Vec<f64>, Mode, u16)> {
    (1..=4usize, 0..=8usize).prop_flat_map(|(d, m)| {
        (
            Just(d),
            vec(-2.0..2.0f64, d),
            vec(-3.0..3.0f64, m * d),
            vec(-2.0..2.0f64, m),
            mode(),
            any::<u16>(),
        )
    })
}

fn warm(bits: u16, m: usize) -> Option<ActiveSet> {
    let rows: Vec<usize> = (0..m).filter(|j| bits & (1 << j) != 0).collect();
    (bits & 0x8000 != 0).then(|| ActiveSet::from_indices(&rows).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn solve_in_place_equals_solve(
        (d, u_perf, a, b, mode, bits) in problem(),
        dirty in (vec(-2.0..2.0f64, 4), vec(-3.0..3.0f64, 32), vec(-2.0..2.0f64, 8), mode()),
    ) {
        let qp = EcbfQp::new(d, 8).unwrap();
        let m = b.len();
        let b: Vec<f64> = (0..m)
            .map(|j| b[j] - (0..d).map(|i| a[j * d + i] * u_perf[i]).sum::<f64>())
            .collect();
        let expected = qp.solve(&u_perf, &a, &b, mode, warm(bits, m));
        // A buffer holding some other solution (another row count and mode), or, if that
        // one is infeasible, a trivial one.
        let md = 1 + bits as usize % 8;
        let mut sol: EcbfSolution = qp
            .solve(&dirty.0[..d], &dirty.1[..md * d], &dirty.2[..md], dirty.3, None)
            .or_else(|_| qp.solve(&u_perf, &[], &[], Mode::Hard, None))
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

    /// The single-row fast path, with rows that are inactive, active, weakly active
    /// (`a . u_perf + b = 0`) or degenerate (`a = 0`).
    #[test]
    fn one_row_in_place_equals_solve(
        d in 1..=4usize,
        u_perf in vec(-2.0..2.0f64, 4),
        a in vec(-3.0..3.0f64, 4),
        offset in prop_oneof![Just(0.0), -2.0..2.0f64],
        zero_row in prop::bool::weighted(0.1),
        mode in mode(),
    ) {
        let qp = EcbfQp::new(d, 1).unwrap();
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
