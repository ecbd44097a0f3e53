//! Property tests of the structured ECBF-QP path: its solutions, statuses, infeasibility
//! verdicts and gradients equal the generic dense path's on the same problem written as
//! `P = diag(2, 2 zeta)`, `G = -[A I]`, `h = b`; warm starts do not change the result; and
//! the backward matches central finite differences at strictly complementary points.

mod common;

use std::cell::Cell;

use common::{
    backward, complementarity_margin, dot, ecbf_as_dense, max_abs, norm, proptest_config, solve,
};
use diffqp::{ActiveSet, EcbfQp, EcbfSolution, Mode, QpError, Status};
use proptest::collection::vec;
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct Case {
    d: usize,
    u_perf: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    mode: Mode,
    warm: u16,
    u_bar: Vec<f64>,
    delta_bar: Vec<f64>,
    /// Finite-difference direction over (u_perf, a, b).
    dir: Vec<f64>,
}

fn mode() -> impl Strategy<Value = Mode> {
    prop_oneof![
        1 => Just(Mode::Hard),
        2 => (-1.0..4.0f64).prop_map(|e| Mode::Slack(10f64.powf(e))),
    ]
}

fn case() -> impl Strategy<Value = Case> {
    (1..=4usize, 0..=8usize)
        .prop_flat_map(|(d, m)| {
            (
                Just(d),
                vec(-2.0..2.0f64, d),
                vec(-3.0..3.0f64, m * d),
                vec(-2.0..2.0f64, m),
                mode(),
                any::<u16>(),
                (
                    vec(-1.0..1.0f64, d),
                    vec(-1.0..1.0f64, m),
                    vec(-1.0..1.0f64, d + m * d + m),
                ),
            )
        })
        .prop_map(
            |(d, u_perf, a, offset, mode, warm, (u_bar, delta_bar, dir))| {
                // b_j = -a_j . u_perf + offset_j: about half the rows are violated by u_perf.
                let b = offset
                    .iter()
                    .enumerate()
                    .map(|(j, o)| o - dot(&a[j * d..(j + 1) * d], &u_perf))
                    .collect();
                Case {
                    d,
                    u_perf,
                    a,
                    b,
                    mode,
                    warm,
                    u_bar,
                    delta_bar,
                    dir,
                }
            },
        )
}

fn solve_ecbf(
    c: &Case,
    u_perf: &[f64],
    a: &[f64],
    b: &[f64],
    warm: Option<ActiveSet>,
) -> Result<EcbfSolution, QpError> {
    EcbfQp::new(c.d, 8)
        .unwrap()
        .solve(u_perf, a, b, c.mode, warm)
}

/// Loss `u_bar . u + delta_bar . delta`.
fn loss(c: &Case, sol: &EcbfSolution) -> f64 {
    let slack = match c.mode {
        Mode::Slack(_) => dot(&c.delta_bar, sol.delta()),
        Mode::Hard => 0.0,
    };
    dot(&c.u_bar, sol.u()) + slack
}

#[derive(Default)]
struct Counts {
    cases: Cell<usize>,
    infeasible: Cell<usize>,
    gradients: Cell<usize>,
    fd: Cell<usize>,
}

fn bump(c: &Cell<usize>) {
    c.set(c.get() + 1);
}

#[test]
fn structured_path_equals_generic_path() {
    let counts = Counts::default();
    proptest!(proptest_config(1000, "proptest-regressions/ecbf_vs_dense.txt"), |(c in case())| {
        bump(&counts.cases);
        let (d, m) = (c.d, c.b.len());
        let dense = ecbf_as_dense(&c.u_perf, &c.a, &c.b, c.mode);
        let generic = solve(&dense);
        let warm = ActiveSet::from_indices(&(0..m).filter(|j| c.warm & (1 << j) != 0).collect::<Vec<_>>()).unwrap();
        let fast = solve_ecbf(&c, &c.u_perf, &c.a, &c.b, None);
        let fast_warm = solve_ecbf(&c, &c.u_perf, &c.a, &c.b, Some(warm));
        let (generic, fast, fast_warm) = match (generic, fast, fast_warm) {
            (Ok(g), Ok(f), Ok(w)) => (g, f, w),
            (Err(QpError::Infeasible(_)), Err(QpError::Infeasible(_)), Err(QpError::Infeasible(_))) => {
                prop_assert_eq!(c.mode, Mode::Hard);
                bump(&counts.infeasible);
                return Ok(());
            }
            (g, f, w) => {
                prop_assert!(false, "verdicts differ: generic {:?}, fast {:?}, warm {:?}", g.err(), f.err(), w.err());
                unreachable!()
            }
        };
        let scale = 1.0 + max_abs(generic.z()) + max_abs(generic.lambda());
        for s in [&fast, &fast_warm] {
            for (x, y) in s.u().iter().zip(&generic.z()[..d]) {
                prop_assert!((x - y).abs() < 1e-9 * scale, "u {:?} vs generic {:?}", s.u(), generic.z());
            }
            if let Mode::Slack(_) = c.mode {
                for (x, y) in s.delta().iter().zip(&generic.z()[d..]) {
                    prop_assert!((x - y).abs() < 1e-9 * scale);
                }
            }
            for (x, y) in s.lambda().iter().zip(generic.lambda()) {
                prop_assert!((x - y).abs() < 1e-9 * scale, "lambda {:?} vs generic {:?}", s.lambda(), generic.lambda());
            }
        }
        let margin = complementarity_margin(&dense, &generic);
        if margin < 1e-7 {
            return Ok(());
        }
        prop_assert_eq!(fast.status(), generic.status());
        prop_assert_eq!(fast.active().iter().collect::<Vec<_>>(), generic.active().to_vec());
        prop_assert_eq!(fast_warm.active(), fast.active());

        // Backward against the generic backward (z_bar = [u_bar; delta_bar]).
        let mut z_bar = c.u_bar.clone();
        if let Mode::Slack(_) = c.mode {
            z_bar.extend_from_slice(&c.delta_bar);
        }
        let gg = backward(&dense, &generic, &z_bar).unwrap();
        let qp = EcbfQp::new(d, 8).unwrap();
        let (mut up_bar, mut a_bar, mut b_bar) = (vec![0.0; d], vec![0.0; m * d], vec![0.0; m]);
        let delta_bar: &[f64] = match c.mode { Mode::Slack(_) => &c.delta_bar, Mode::Hard => &[] };
        qp.backward(&fast, &c.a, &c.u_bar, delta_bar, &mut up_bar, &mut a_bar, &mut b_bar).unwrap();
        bump(&counts.gradients);
        let nz = dense.n;
        let gscale = 1.0 + max_abs(gg.dq()) + max_abs(gg.dh()) + max_abs(gg.dg());
        for i in 0..d {
            prop_assert!((up_bar[i] + 2.0 * gg.dq()[i]).abs() < 1e-9 * gscale, "u_perf_bar {:?} vs {:?}", up_bar, gg.dq());
        }
        for j in 0..m {
            prop_assert!((b_bar[j] - gg.dh()[j]).abs() < 1e-9 * gscale, "b_bar {:?} vs {:?}", b_bar, gg.dh());
            for i in 0..d {
                prop_assert!((a_bar[j * d + i] + gg.dg()[j * nz + i]).abs() < 1e-9 * gscale);
            }
        }

        // Central finite differences at strictly complementary points.
        if fast.status() != Status::Optimal || margin < 1e-4 {
            return Ok(());
        }
        let eps = 1e-6;
        let (v_up, rest) = c.dir.split_at(d);
        let (v_a, v_b) = rest.split_at(m * d);
        let shifted = |t: f64| -> Option<(f64, ActiveSet)> {
            let up: Vec<f64> = c.u_perf.iter().zip(v_up).map(|(x, v)| x + t * v).collect();
            let a: Vec<f64> = c.a.iter().zip(v_a).map(|(x, v)| x + t * v).collect();
            let b: Vec<f64> = c.b.iter().zip(v_b).map(|(x, v)| x + t * v).collect();
            solve_ecbf(&c, &up, &a, &b, None).ok().map(|s| (loss(&c, &s), s.active()))
        };
        let (Some((lp, ap)), Some((lm, am))) = (shifted(eps), shifted(-eps)) else { return Ok(()) };
        if ap != fast.active() || am != fast.active() {
            return Ok(());
        }
        let fd = (lp - lm) / (2.0 * eps);
        let an = dot(&up_bar, v_up) + dot(&a_bar, v_a) + dot(&b_bar, v_b);
        let gnorm = (dot(&up_bar, &up_bar) + dot(&a_bar, &a_bar) + dot(&b_bar, &b_bar)).sqrt();
        let tol = 1e-5 * (gnorm * norm(&c.dir)).max(fd.abs()) + 1e-8 * (1.0 + loss(&c, &fast).abs());
        prop_assert!((an - fd).abs() <= tol, "analytic {an}, finite difference {fd}");
        bump(&counts.fd);
    });
    let (n, inf, grads, fd) = (
        counts.cases.get(),
        counts.infeasible.get(),
        counts.gradients.get(),
        counts.fd.get(),
    );
    assert!(
        inf * 20 > n,
        "only {inf} of {n} cases exercised hard-mode infeasibility"
    );
    assert!(
        grads * 2 > n,
        "gradients compared on only {grads} of {n} cases"
    );
    assert!(
        fd * 3 > n,
        "finite differences ran on only {fd} of {n} cases"
    );
}
