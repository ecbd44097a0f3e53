//! Property tests of the structured ECBF-QP path against the generic dense path on the same
//! problem written out (`P = diag(2, 2 zeta)`, `G = -[A I]`, `h = b`, plus the finite input
//! limits as rows), over `m = 0..=32` rows, both modes, with and without input limits
//! (one-sided, two-sided, infinite and fixed `u_min = u_max` coordinates, `u_perf` inside
//! and outside the box): the solutions, multipliers of rows and limits, statuses, active
//! rows and limits, infeasibility verdicts (the named rows alone are infeasible), the
//! gradients including those of the limits, and central finite differences of the
//! backward at strictly complementary points. Warm starts do not change the result.

mod common;

use std::cell::Cell;

use common::{
    backward, complementarity_margin, dot, ecbf_as_dense_limited, max_abs, norm, proptest_config,
    solve,
};
use diffqp::{
    ActiveSet, EcbfGrads, EcbfQp, EcbfSolution, Infeasibility, InputLimits, Mode, QpError, Status,
};
use proptest::collection::vec;
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct Case {
    d: usize,
    u_perf: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    mode: Mode,
    /// `(u_min, u_max)` or none.
    limits: Option<(Vec<f64>, Vec<f64>)>,
    warm: u32,
    u_bar: Vec<f64>,
    delta_bar: Vec<f64>,
    /// Finite-difference direction over (u_perf, a, b, u_min, u_max).
    dir: Vec<f64>,
}

fn mode() -> impl Strategy<Value = Mode> {
    prop_oneof![
        1 => Just(Mode::Hard),
        2 => (-1.0..4.0f64).prop_map(|e| Mode::Slack(10f64.powf(e))),
    ]
}

/// One coordinate's limits: none, one-sided, two-sided or fixed.
fn coordinate_limits() -> impl Strategy<Value = (f64, f64)> {
    prop_oneof![
        1 => Just((f64::NEG_INFINITY, f64::INFINITY)),
        1 => (-1.5..0.5f64).prop_map(|lo| (lo, f64::INFINITY)),
        1 => (-0.5..1.5f64).prop_map(|hi| (f64::NEG_INFINITY, hi)),
        4 => (-1.5..0.5f64, 0.2..2.5f64).prop_map(|(lo, w)| (lo, lo + w)),
        1 => (-1.0..1.0f64).prop_map(|v| (v, v)),
    ]
}

fn case() -> impl Strategy<Value = Case> {
    (1..=4usize, prop_oneof![3 => 0..=8usize, 1 => 9..=32usize])
        .prop_flat_map(|(d, m)| {
            (
                Just(d),
                vec(-2.0..2.0f64, d),
                vec(-3.0..3.0f64, m * d),
                vec(-2.0..2.0f64, m),
                mode(),
                prop::option::weighted(0.6, vec(coordinate_limits(), d)),
                any::<u32>(),
                (
                    vec(-1.0..1.0f64, d),
                    vec(-1.0..1.0f64, m),
                    vec(-1.0..1.0f64, d + m * d + m + 2 * d),
                ),
            )
        })
        .prop_map(
            |(d, u_perf, a, offset, mode, limits, warm, (u_bar, delta_bar, dir))| {
                // b_j = -a_j . u_perf + offset_j: about half the rows are violated by u_perf.
                let b = offset
                    .iter()
                    .enumerate()
                    .map(|(j, o)| o - dot(&a[j * d..(j + 1) * d], &u_perf))
                    .collect();
                let limits = limits.map(|l| l.into_iter().unzip());
                Case {
                    d,
                    u_perf,
                    a,
                    b,
                    mode,
                    limits,
                    warm,
                    u_bar,
                    delta_bar,
                    dir,
                }
            },
        )
}

fn solver(c: &Case, limits: Option<(&[f64], &[f64])>) -> EcbfQp {
    let qp = EcbfQp::new(c.d, 32).unwrap();
    match limits {
        Some((lo, hi)) => qp.with_limits(InputLimits::new(lo, hi).unwrap()).unwrap(),
        None => qp,
    }
}

fn limits_of(c: &Case) -> Option<(&[f64], &[f64])> {
    c.limits.as_ref().map(|(lo, hi)| (&lo[..], &hi[..]))
}

/// Loss `u_bar . u + delta_bar . delta`.
fn loss(c: &Case, sol: &EcbfSolution) -> f64 {
    let slack = match c.mode {
        Mode::Slack(_) => dot(&c.delta_bar, &sol.delta().collect::<Vec<_>>()),
        Mode::Hard => 0.0,
    };
    dot(&c.u_bar, sol.u()) + slack
}

/// Gradients `(u_perf, a, b, u_min, u_max)` of the structured backward.
type Grads = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

fn structured_grads(c: &Case, qp: &EcbfQp, sol: &EcbfSolution) -> Grads {
    let (d, m) = (c.d, c.b.len());
    let (mut up, mut ab, mut bb, mut lo, mut hi) = (
        vec![0.0; d],
        vec![0.0; m * d],
        vec![0.0; m],
        vec![0.0; d],
        vec![0.0; d],
    );
    let delta_bar: &[f64] = match c.mode {
        Mode::Slack(_) => &c.delta_bar,
        Mode::Hard => &[],
    };
    let grads = EcbfGrads {
        u_perf: &mut up,
        a: &mut ab,
        b: &mut bb,
        u_min: &mut lo,
        u_max: &mut hi,
    };
    qp.backward_full(sol, &c.a, &c.u_bar, delta_bar, grads)
        .unwrap();
    (up, ab, bb, lo, hi)
}

#[derive(Default)]
struct Counts {
    cases: Cell<usize>,
    limited: Cell<usize>,
    infeasible: Cell<usize>,
    gradients: Cell<usize>,
    fd: Cell<usize>,
    fd_bounds: Cell<usize>,
    many_rows: Cell<usize>,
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
        let limits = limits_of(&c);
        if limits.is_some() {
            bump(&counts.limited);
        }
        let (dense, limit_rows) = ecbf_as_dense_limited(&c.u_perf, &c.a, &c.b, c.mode, limits);
        let generic = solve(&dense);
        let qp = solver(&c, limits);
        let warm = ActiveSet::from_indices(&(0..m).filter(|j| c.warm & (1 << j) != 0).collect::<Vec<_>>()).unwrap();
        let fast = qp.solve(&c.u_perf, &c.a, &c.b, c.mode, None);
        let fast_warm = qp.solve(&c.u_perf, &c.a, &c.b, c.mode, Some(warm));
        let (generic, fast, fast_warm) = match (generic, fast, fast_warm) {
            (Ok(g), Ok(f), Ok(w)) => (g, f, w),
            (Err(QpError::Infeasible(_)), Err(QpError::Infeasible(named)), Err(QpError::Infeasible(_))) => {
                prop_assert_eq!(c.mode, Mode::Hard);
                bump(&counts.infeasible);
                // The named rows (and the limits only if named) are infeasible on their own.
                let Infeasibility::EcbfRows { rows, limits: with_limits } = named else {
                    prop_assert!(false, "not an ECBF certificate: {named:?}");
                    unreachable!()
                };
                prop_assert!(!rows.is_empty());
                let idx: Vec<usize> = rows.iter().collect();
                prop_assert!(idx.iter().all(|&j| j < m));
                let a_sub: Vec<f64> = idx.iter().flat_map(|&j| c.a[j * d..(j + 1) * d].to_vec()).collect();
                let b_sub: Vec<f64> = idx.iter().map(|&j| c.b[j]).collect();
                let (sub, _) = ecbf_as_dense_limited(
                    &c.u_perf, &a_sub, &b_sub, Mode::Hard, if with_limits { limits } else { None });
                prop_assert!(matches!(solve(&sub), Err(QpError::Infeasible(_))),
                    "the named rows {idx:?} (limits {with_limits}) are feasible on their own");
                return Ok(());
            }
            (g, f, w) => {
                prop_assert!(false, "verdicts differ: generic {:?}, fast {:?}, warm {:?}", g.err(), f.err(), w.err());
                unreachable!()
            }
        };
        if m > 8 {
            bump(&counts.many_rows);
        }
        let scale = 1.0 + max_abs(generic.z()) + max_abs(generic.lambda());
        let mu_of = |s: &EcbfSolution, k: usize| {
            let (i, upper) = limit_rows[k];
            if upper { s.mu_upper()[i] } else { s.mu_lower()[i] }
        };
        for s in [&fast, &fast_warm] {
            for (x, y) in s.u().iter().zip(&generic.z()[..d]) {
                prop_assert!((x - y).abs() < 1e-9 * scale, "u {:?} vs generic {:?}", s.u(), generic.z());
            }
            if let Mode::Slack(_) = c.mode {
                for (x, y) in s.delta().zip(&generic.z()[d..]) {
                    prop_assert!((x - y).abs() < 1e-9 * scale);
                }
            }
            for (x, y) in s.lambda().iter().zip(generic.lambda()) {
                prop_assert!((x - y).abs() < 1e-9 * scale, "lambda {:?} vs generic {:?}", s.lambda(), generic.lambda());
            }
            for k in 0..limit_rows.len() {
                let (x, y) = (mu_of(s, k), generic.lambda()[m + k]);
                prop_assert!((x - y).abs() < 1e-9 * scale, "limit multipliers {:?} {:?} vs generic {:?}",
                    s.mu_lower(), s.mu_upper(), generic.lambda());
            }
        }
        let margin = complementarity_margin(&dense, &generic);
        if margin < 1e-7 {
            return Ok(());
        }
        prop_assert_eq!(fast.status(), generic.status());
        let rows_active: Vec<usize> = generic.active().iter().copied().filter(|&k| k < m).collect();
        prop_assert_eq!(fast.active().iter().collect::<Vec<_>>(), rows_active);
        for (k, &(i, upper)) in limit_rows.iter().enumerate() {
            let want = generic.active().contains(&(m + k));
            let got = if upper { fast.active_bounds().upper(i) } else { fast.active_bounds().lower(i) };
            prop_assert_eq!(got, want, "limit ({}, upper {}) of {:?}", i, upper, fast);
        }
        prop_assert_eq!(fast_warm.active(), fast.active());

        // Backward against the generic backward (z_bar = [u_bar; delta_bar]).
        let mut z_bar = c.u_bar.clone();
        if let Mode::Slack(_) = c.mode {
            z_bar.extend_from_slice(&c.delta_bar);
        }
        let gg = backward(&dense, &generic, &z_bar).unwrap();
        let (up_bar, a_bar, b_bar, lo_bar, hi_bar) = structured_grads(&c, &qp, &fast);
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
        for (k, &(i, upper)) in limit_rows.iter().enumerate() {
            // h = u_max for the upper row, h = -u_min for the lower row.
            let (got, want) = if upper { (hi_bar[i], gg.dh()[m + k]) } else { (lo_bar[i], -gg.dh()[m + k]) };
            prop_assert!((got - want).abs() < 1e-9 * gscale, "limit gradient ({i}, {upper}): {got} vs {want}");
        }

        // Central finite differences at strictly complementary points.
        if fast.status() != Status::Optimal || margin < 1e-4 {
            return Ok(());
        }
        let eps = 1e-6;
        let (v_up, rest) = c.dir.split_at(d);
        let (v_a, rest) = rest.split_at(m * d);
        let (v_b, rest) = rest.split_at(m);
        let (v_lo, v_hi) = rest.split_at(d);
        let shifted = |t: f64| -> Option<(f64, ActiveSet, diffqp::ActiveBounds)> {
            let up: Vec<f64> = c.u_perf.iter().zip(v_up).map(|(x, v)| x + t * v).collect();
            let a: Vec<f64> = c.a.iter().zip(v_a).map(|(x, v)| x + t * v).collect();
            let b: Vec<f64> = c.b.iter().zip(v_b).map(|(x, v)| x + t * v).collect();
            let moved = limits.map(|(lo, hi)| {
                // A fixed coordinate's limits move together (u_min <= u_max stays true).
                let (mut lo2, mut hi2) = (lo.to_vec(), hi.to_vec());
                for i in 0..d {
                    let v_hi_i = if lo[i] == hi[i] { v_lo[i] } else { v_hi[i] };
                    lo2[i] += t * v_lo[i];
                    hi2[i] += t * v_hi_i;
                }
                (lo2, hi2)
            });
            let qp = solver(&c, moved.as_ref().map(|(lo, hi)| (&lo[..], &hi[..])));
            qp.solve(&up, &a, &b, c.mode, None).ok().map(|s| (loss(&c, &s), s.active(), s.active_bounds()))
        };
        let (Some((lp, ap, bp)), Some((lm, am, bm))) = (shifted(eps), shifted(-eps)) else { return Ok(()) };
        if ap != fast.active() || am != fast.active() || bp != fast.active_bounds() || bm != fast.active_bounds() {
            return Ok(());
        }
        let fd = (lp - lm) / (2.0 * eps);
        // The analytic directional derivative; a fixed coordinate's limits move together.
        let mut an = dot(&up_bar, v_up) + dot(&a_bar, v_a) + dot(&b_bar, v_b);
        let mut gsq = dot(&up_bar, &up_bar) + dot(&a_bar, &a_bar) + dot(&b_bar, &b_bar);
        if let Some((lo, hi)) = limits {
            for i in 0..d {
                let v_hi_i = if lo[i] == hi[i] { v_lo[i] } else { v_hi[i] };
                if lo[i].is_finite() {
                    an += lo_bar[i] * v_lo[i];
                }
                if hi[i].is_finite() {
                    an += hi_bar[i] * v_hi_i;
                }
                gsq += lo_bar[i] * lo_bar[i] + hi_bar[i] * hi_bar[i];
            }
            if !fast.active_bounds().is_empty() {
                bump(&counts.fd_bounds);
            }
        }
        let tol = 1e-5 * (gsq.sqrt() * norm(&c.dir)).max(fd.abs()) + 1e-8 * (1.0 + loss(&c, &fast).abs());
        prop_assert!((an - fd).abs() <= tol, "analytic {an}, finite difference {fd}");
        bump(&counts.fd);
    });
    let get = |c: &Cell<usize>| c.get();
    let n = get(&counts.cases);
    let (inf, grads, fd, fd_bounds) = (
        get(&counts.infeasible),
        get(&counts.gradients),
        get(&counts.fd),
        get(&counts.fd_bounds),
    );
    assert!(
        get(&counts.limited) * 3 > n,
        "only {} of {n} cases had limits",
        get(&counts.limited)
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
    assert!(
        fd_bounds * 10 > n,
        "finite differences with active limits ran on only {fd_bounds} of {n} cases"
    );
    assert!(
        get(&counts.many_rows) * 20 > n,
        "only {} of {n} feasible cases had more than 8 rows",
        get(&counts.many_rows)
    );
}
