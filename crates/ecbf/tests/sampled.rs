//! The sampled-data safety row and its guarantee: for any input accepted by the row,
//! `h(y(s)) >= KAPPA (s / dt) h(y_0) > 0` inside the step (so `h >= KAPPA h(y_0)` at its
//! end):
//! (a) its closed forms (`r = 1`: `(1 - KAPPA) h / dt`; `r = 2`: `-g^2 / (2 h)` with
//! `g = g1 - KAPPA h / dt` when the stopping time is inside the step, else `psi(dt)`) and
//! `b_s = min psi` against dense sampling of `psi` for `r = 1..4`;
//! (b) a property test over random chain states (orders 1..4, dimensions 2 and 3, fast
//! approaches), random convex barriers (tiny, rotated and off-centre ellipses, circles,
//! half-planes, polygons, ellipsoids, spheres, half-spaces), random `dt` in `[1e-3, 10]`
//! and inputs on or inside the row: the exact minimum over the step of
//! `h(y(s)) - KAPPA (s / dt) h(y_0)` is never negative;
//! (c) closed loops in which the ECBF row alone (large valid poles, a tiny obstacle)
//! enters the obstacle between samples, and with the sampled-data row does not.
// Finite-difference loops index several parallel buffers by the same coordinate.
#![allow(clippy::needless_range_loop)]

mod common;

use common::{arr, dot, polygon_vertices, rel_close};
use dynamics::{DoubleIntegrator2D, IntegratorChain, QuadrupleIntegrator2D, System, Unicycle};
use ecbf::sampled::{KAPPA, SampledRow, applies, sampled_row};
use ecbf::{
    Barrier, Circle, ConvexPolygon, Ellipse, Ellipsoid, FilterConfig, HalfPlane, HalfSpace,
    RowOptions, SafetyFilter, Shape, Sphere, lie, polynomial_min, row_with_gains, step_min,
};
use proptest::prelude::*;

/// `psi(s) = r! P(s) / s^r` with
/// `P(s) = h (1 - KAPPA s / dt) + sum_{j=1..r-1} g_j s^j / j!`.
fn psi(r: usize, h: f64, g: &[f64], dt: f64, s: f64) -> f64 {
    let mut p = h * (1.0 - KAPPA * s / dt);
    let mut fact = 1.0;
    for j in 1..r {
        fact *= j as f64;
        p += g[j - 1] * s.powi(j as i32) / fact;
    }
    fact *= r as f64;
    fact * p / s.powi(r as i32)
}

#[test]
fn order_one_is_h_over_dt() {
    for dt in [1e-3, 0.02, 0.3, 10.0] {
        let c = IntegratorChain::<2, 2>::new(dt).unwrap();
        let s = sampled_row(&c, &[5.0, 7.0], 2.0, &[1.0, -3.0]).unwrap();
        let b = (1.0 - KAPPA) * 2.0 / dt;
        assert!(
            rel_close(s.b, b, 1e-15) && s.s_min == dt && s.dt == dt,
            "{s:?} vs {b}"
        );
    }
    assert_eq!(KAPPA, 0.01);
}

/// `(b_s, s*)` of the double integrator: with `g = g1 - KAPPA h / dt`, `-g^2 / (2 h)` at
/// `s* = -2 h / g` when that is inside the step, else `psi(dt) = 2 (h + g dt) / dt^2`.
fn order_two(h: f64, g1: f64, dt: f64) -> (f64, f64) {
    let g = g1 - KAPPA * h / dt;
    if g < 0.0 && -2.0 * h / g < dt {
        (-g * g / (2.0 * h), -2.0 * h / g)
    } else {
        (2.0 * (h + g * dt) / (dt * dt), dt)
    }
}

#[test]
fn order_two_closed_forms() {
    // h = 1, g1 = grad . y' = -4 (grad = (2, 7), y' = (-2, 0)).
    let x = [0.0, 0.0, -2.0, 0.0];
    let grad = [2.0, 7.0];
    let row = |dt: f64, x: &[f64; 4], h: f64| {
        sampled_row(&DoubleIntegrator2D::new(dt).unwrap(), x, h, &grad).unwrap()
    };
    // dt = 1: g = -4.01, the stopping time 2 / 4.01 is inside the step: b = -4.01^2 / 2.
    let s = row(1.0, &x, 1.0);
    assert!(
        rel_close(s.b, -4.01 * 4.01 / 2.0, 1e-15) && rel_close(s.s_min, 2.0 / 4.01, 1e-15),
        "{s:?}"
    );
    // dt = 0.2 (g = -4.05, stopping time 0.49 > dt): psi(dt) = 2 (1 - 0.81) / 0.04 = 9.5.
    let s = row(0.2, &x, 1.0);
    assert!(rel_close(s.b, 9.5, 1e-13) && s.s_min == 0.2, "{s:?}");
    // Moving away (g1 = 6, dt = 0.5): psi(dt) = 2 (1 + (6 - 0.02) 0.5) / 0.25 = 31.92.
    let s = row(0.5, &[0.0, 0.0, 3.0, 0.0], 1.0);
    assert!(rel_close(s.b, 31.92, 1e-14) && s.s_min == 0.5, "{s:?}");
    // At rest: 2 h (1 - KAPPA) / dt^2.
    let s = row(0.5, &[0.0; 4], 3.0);
    assert!(
        rel_close(s.b, 2.0 * 3.0 * 0.99 / 0.25, 1e-15) && s.s_min == 0.5,
        "{s:?}"
    );
    for (h, g1, dt) in [
        (1.0, -4.0, 1.0),
        (1.0, -4.0, 0.2),
        (1.0, 6.0, 0.5),
        (3.0, 0.0, 0.5),
    ] {
        let (b, s_min) = order_two(h, g1, dt);
        let s = row(dt, &[0.0, 0.0, g1 / 2.0, 0.0], h);
        assert!(
            rel_close(s.b, b, 1e-13) && rel_close(s.s_min, s_min, 1e-14),
            "{s:?} vs {b} at {s_min}"
        );
    }
    // On or inside the obstacle nothing is guaranteed: no row.
    for h in [0.0, -0.5, f64::NAN] {
        assert_eq!(
            sampled_row(&DoubleIntegrator2D::new(1.0).unwrap(), &x, h, &grad),
            None
        );
    }
    // Not a chain: no row.
    let car = Unicycle::new(0.1, 1).unwrap();
    assert_eq!(sampled_row(&car, &[0.0; 4], 1.0, &[1.0, 0.0]), None);
    let c = Circle::new(&[0.0, 0.0, 1.0]).unwrap();
    assert!(!applies(&car, &c));
    assert!(applies(&DoubleIntegrator2D::new(0.1).unwrap(), &c));
    let sq = ConvexPolygon::new(&[0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0], 10.0).unwrap();
    assert!(applies(&DoubleIntegrator2D::new(0.1).unwrap(), &sq));
    // The envelope partials at the minimiser: db/dh = r! (1 - KAPPA s / dt) / s^r,
    // db/dg_j = r! s^(j - r) / j!.
    let s = SampledRow {
        b: 0.0,
        s_min: 0.5,
        dt: 2.0,
    };
    let (dh, dg) = s.partials(3);
    assert!(
        rel_close(dh, 6.0 * (1.0 - 0.0025) / 0.125, 1e-15)
            && dg[1] == 6.0 / 0.25
            && dg[2] == 3.0 / 0.5,
        "{dh} {dg:?}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn order_two_formula(h in 1e-3f64..10.0, g1 in -10.0f64..10.0, log_dt in -3.0f64..1.0) {
        let dt = 10f64.powf(log_dt);
        let di = DoubleIntegrator2D::new(dt).unwrap();
        let s = sampled_row(&di, &[0.0, 0.0, g1, 0.0], h, &[1.0, 0.0]).unwrap();
        let (b, s_min) = order_two(h, g1, dt);
        prop_assert!(rel_close(s.b, b, 1e-12), "{s:?} vs {b}");
        prop_assert!(rel_close(s.s_min, s_min, 1e-12), "{s:?} vs {s_min}");
    }

    /// `b_s` is the global minimum of `psi` over `(0, dt]` (dense grid; orders 1..4 by the
    /// closed forms, 5..8 = `MAX_ORDER` by root isolation) and is attained at `s_min`.
    #[test]
    fn b_s_is_the_minimum_of_psi(
        r in 1usize..=ecbf::MAX_ORDER,
        h in 1e-3f64..5.0,
        g in prop::collection::vec(-20.0f64..20.0, ecbf::MAX_ORDER - 1),
        log_dt in -3.0f64..1.0,
    ) {
        let dt = 10f64.powf(log_dt);
        let s = match r {
            1 => row_r::<2>(h, &g, dt),
            2 => row_r::<4>(h, &g, dt),
            3 => row_r::<6>(h, &g, dt),
            4 => row_r::<8>(h, &g, dt),
            5 => row_r::<10>(h, &g, dt),
            6 => row_r::<12>(h, &g, dt),
            7 => row_r::<14>(h, &g, dt),
            _ => row_r::<16>(h, &g, dt),
        };
        prop_assert!(s.s_min > 0.0 && s.s_min <= dt);
        let at = psi(r, h, &g, dt, s.s_min);
        prop_assert!(rel_close(s.b, at, 1e-12), "b {} vs psi(s_min) {at}", s.b);
        let n = 20_000;
        let mut grid_min = f64::INFINITY;
        for i in 1..=n {
            let t = dt * i as f64 / n as f64;
            let v = psi(r, h, &g, dt, t);
            // Scale of the terms of psi = r! P / s^r at t.
            let terms = (1..r).fold(h, |acc, j| acc + g[j - 1].abs() * t.powi(j as i32));
            let fact = (1..=r).product::<usize>() as f64;
            let scale = fact * terms / t.powi(r as i32);
            prop_assert!(v >= s.b - 1e-11 * (1.0 + scale), "psi({t}) = {v} < b_s {}", s.b);
            grid_min = grid_min.min(v);
        }
        prop_assert!(grid_min >= s.b - 1e-11 * (1.0 + s.b.abs()));
    }
}

/// The sampled row of the 1D-position chain of order `N / 2` with `g_j = g[j-1]` (the
/// gradient `(1, 0)` reads the first coordinate of each block).
fn row_r<const N: usize>(h: f64, g: &[f64], dt: f64) -> SampledRow {
    let c = IntegratorChain::<N, 2>::new(dt).unwrap();
    let mut x = [0.0; N];
    for j in 1..N / 2 {
        x[2 * j] = g[j - 1];
    }
    sampled_row(&c, &x, h, &[1.0, 0.0]).unwrap()
}

/// `min_{s in [0, dt]} h(y(s)) - slope s` over one step: exact for quadrics (the
/// polynomial `h(y(s))` of degree `2 r` built here from the quadric and minimised by
/// `polynomial_min`), otherwise dense sampling of the exact intra-step state refined by
/// golden-section search.
fn min_over_step<const N: usize, const D: usize>(
    chain: &IntegratorChain<N, D>,
    bar: &Shape,
    x: &[f64; N],
    u: &[f64; D],
    slope: f64,
) -> f64 {
    let r = N / D;
    let dt = chain.dt();
    if let Some(q) = Barrier::<N>::quadric(bar) {
        // z(s) = y(s) - c = sum_j z_j s^j with z_j = y^(j) / j! (y^(r) = u).
        let mut z = vec![[0.0; D]; r + 1];
        let mut fact = 1.0;
        for j in 0..=r {
            if j > 0 {
                fact *= j as f64;
            }
            for a in 0..D {
                let w = if j < r { x[j * D + a] } else { u[a] };
                z[j][a] = w / fact - if j == 0 { q.c[a] } else { 0.0 };
            }
        }
        let mut c = vec![0.0; 2 * r + 1];
        for j in 0..=r {
            for l in 0..=r {
                for a in 0..D {
                    for b in 0..D {
                        c[j + l] += z[j][a] * q.q[a][b] * z[l][b];
                    }
                }
            }
            for a in 0..D {
                c[j] += q.g[a] * z[j][a];
            }
        }
        c[0] += q.k;
        c[1] -= slope;
        // The exact audit agrees on h itself.
        if slope == 0.0 {
            let m = step_min(chain, bar, x, u).unwrap();
            assert!(m.exact);
        }
        return polynomial_min(&c, dt).unwrap().h_min;
    }
    let h = |s: f64| bar.h(&chain.state_at(x, u, s)) - slope * s;
    let n = 4000;
    let (mut best, mut at) = (h(0.0), 0usize);
    for i in 1..=n {
        let v = h(dt * i as f64 / n as f64);
        if v < best {
            best = v;
            at = i;
        }
    }
    let (mut lo, mut hi) = (
        dt * at.saturating_sub(1) as f64 / n as f64,
        dt * (at + 1).min(n) as f64 / n as f64,
    );
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..80 {
        let (a, b) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
        if h(a) < h(b) {
            hi = b;
        } else {
            lo = a;
        }
        best = best.min(h(a)).min(h(b));
    }
    best
}

/// A random convex barrier of dimension `d` and a point inside it (for the ray that places
/// the start).
fn barrier(d: usize, kind: usize, raw: &[f64]) -> (Shape, Vec<f64>) {
    let c2 = [raw[0] - 0.5, raw[1] - 0.5];
    let c3 = [raw[0] - 0.5, raw[1] - 0.5, raw[2] - 0.5];
    // Weights 10^[-0.5, 6]: semi-axes from 1.8 m down to 1 mm.
    let l = |v: f64| 10f64.powf(-0.5 + 6.5 * v);
    let radius = |v: f64| 10f64.powf(-3.0 + 3.3 * v);
    let angle = (raw[5] - 0.5) * std::f64::consts::TAU;
    if d == 2 {
        match kind % 4 {
            0 => (
                Shape::Ellipse(Ellipse::new([c2[0], c2[1], l(raw[3]), l(raw[4]), angle]).unwrap()),
                c2.to_vec(),
            ),
            1 => (
                Shape::Circle(Circle::new(&[c2[0], c2[1], radius(raw[3])]).unwrap()),
                c2.to_vec(),
            ),
            2 => {
                let len = 0.1 + 3.0 * raw[3];
                let n = [len * angle.cos(), len * angle.sin()];
                let off = 2.0 * raw[4] - 1.0;
                // A point with h = -1: n_hat (offset - 1).
                let inside = vec![angle.cos() * (off - 1.0), angle.sin() * (off - 1.0)];
                (
                    Shape::HalfPlane(HalfPlane::new(&[n[0], n[1], off]).unwrap()),
                    inside,
                )
            }
            _ => {
                let size = radius(raw[3]);
                let gaps: Vec<f64> = raw[6..6 + 3 + (kind / 4) % 6]
                    .iter()
                    .map(|g| 0.3 + g)
                    .collect();
                let v = polygon_vertices(c2, size, size * (0.3 + raw[4]), angle, raw[2], &gaps);
                let kappa = 10f64.powf(0.5 + 2.5 * raw[12]);
                (
                    Shape::Polygon(ConvexPolygon::new(&v, kappa).unwrap()),
                    c2.to_vec(),
                )
            }
        }
    } else {
        match kind % 3 {
            0 => (
                Shape::Ellipsoid(
                    Ellipsoid::new(&[c3[0], c3[1], c3[2], l(raw[3]), l(raw[4]), l(raw[12])])
                        .unwrap(),
                ),
                c3.to_vec(),
            ),
            1 => (
                Shape::Sphere(Sphere::new(&[c3[0], c3[1], c3[2], radius(raw[3])]).unwrap()),
                c3.to_vec(),
            ),
            _ => {
                let n = [raw[6] - 0.5, raw[7] - 0.5, raw[8] - 0.5 + 0.3];
                let nn = dot(&n, &n).sqrt();
                let off = 2.0 * raw[4] - 1.0;
                let inside = n.iter().map(|v| v / nn * (off - 1.0)).collect();
                (
                    Shape::HalfSpace(HalfSpace::<3>::new(&[n[0], n[1], n[2], off]).unwrap()),
                    inside,
                )
            }
        }
    }
}

/// `grad h` in the position by central differences (only to aim the approach).
fn grad<const N: usize, const D: usize>(bar: &Shape, x: &[f64; N]) -> [f64; D] {
    std::array::from_fn(|a| {
        let d = 1e-7 * (1.0 + x[a].abs());
        let (mut xp, mut xm) = (*x, *x);
        xp[a] += d;
        xm[a] -= d;
        (bar.h(&xp) - bar.h(&xm)) / (2.0 * d)
    })
}

#[derive(Debug, Clone)]
struct Case {
    kind: usize,
    raw: Vec<f64>,
    dir: Vec<f64>,
    log_gap: f64,
    speed: f64,
    noise: Vec<f64>,
    higher: Vec<f64>,
    log_dt: f64,
    u_kind: usize,
    u_raw: Vec<f64>,
    margin: f64,
}

fn case() -> impl Strategy<Value = Case> {
    (
        0usize..24,
        prop::collection::vec(0.0f64..1.0, 16),
        prop::collection::vec(-1.0f64..1.0, 3),
        -6.0f64..0.5,
        0.0f64..3.0,
        prop::collection::vec(-1.0f64..1.0, 3),
        prop::collection::vec(-2.0f64..2.0, 9),
        -3.0f64..1.0,
        0usize..4,
        prop::collection::vec(-1.0f64..1.0, 4),
        prop_oneof![Just(0.0), 1e-4f64..0.05],
    )
        .prop_map(
            |(kind, raw, dir, log_gap, speed, noise, higher, log_dt, u_kind, u_raw, margin)| Case {
                kind,
                raw,
                dir,
                log_gap,
                speed,
                noise,
                higher,
                log_dt,
                u_kind,
                u_raw,
                margin,
            },
        )
}

/// One step of the guarantee: place the start outside the barrier along a ray, aim the
/// velocity at the barrier, take an input on or inside the row `a . u + b_s >= 0` and
/// check `h(y(s)) >= KAPPA (s / dt) h(y_0)` over the step. The filter's margin is random:
/// the row must not depend on it.
fn guarantee<const N: usize, const D: usize>(c: &Case) -> Result<(), TestCaseError> {
    let r = N / D;
    let (bar, inside) = barrier(D, c.kind, &c.raw);
    let mut dir: [f64; D] = arr(&c.dir);
    if let Shape::HalfPlane(_) | Shape::HalfSpace(_) = bar {
        // Leave the half-space through its boundary: along the normal, tilted.
        let mut probe = [0.0; N];
        probe[..D].copy_from_slice(&inside);
        let n = grad::<N, D>(&bar, &probe);
        for a in 0..D {
            dir[a] = 2.0 * n[a] + 0.5 * dir[a];
        }
    }
    let norm = dot(&dir, &dir).sqrt();
    prop_assume!(norm > 1e-3);
    let dir = dir.map(|v| v / norm);
    let at = |t: f64| -> [f64; N] {
        let mut x = [0.0; N];
        for a in 0..D {
            x[a] = inside[a] + t * dir[a];
        }
        x
    };
    prop_assume!(bar.h(&at(0.0)) < 0.0);
    // The boundary along the ray by doubling and bisection.
    let mut hi = 1e-3;
    while bar.h(&at(hi)) <= 0.0 {
        hi *= 2.0;
        prop_assume!(hi < 1e6);
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if bar.h(&at(mid)) <= 0.0 {
            lo = mid
        } else {
            hi = mid
        }
    }
    let size = hi.max(1e-3);
    let mut x = at(hi + size * 10f64.powf(c.log_gap));
    let h0 = bar.h(&x);
    prop_assume!(h0 > 0.0);
    if r >= 2 {
        let g = grad::<N, D>(&bar, &x);
        let gn = dot(&g, &g).sqrt();
        for a in 0..D {
            x[D + a] = -c.speed * g[a] / gn + 0.3 * c.speed * c.noise[a];
        }
        for j in 2..r {
            for a in 0..D {
                x[j * D + a] = c.higher[(j - 2) * D + a];
            }
        }
    }
    let dt = 10f64.powf(c.log_dt);
    let chain = IntegratorChain::<N, D>::new(dt).unwrap();
    let opts = RowOptions {
        margin: c.margin,
        sampled_data: true,
    };
    let k = vec![1.0; r];
    let (row, tape) = row_with_gains(&chain, &bar, &x, &k, &opts).unwrap();
    let s = tape
        .sampled
        .expect("h(x0) > 0 on a chain: the sampled row is formed");
    // The row is built on the true h: the filter's margin does not change it (up to the
    // rounding of h recovered as (h - margin) + margin, see
    // `sampled_row_survives_a_margin_larger_than_h`).
    let (_, tape0) = row_with_gains(
        &chain,
        &bar,
        &x,
        &k,
        &RowOptions {
            margin: 0.0,
            sampled_data: true,
        },
    )
    .unwrap();
    let s0 = tape0.sampled.unwrap();
    prop_assert!(
        (s.b - s0.b).abs() <= 1e-9 * (1.0 + s0.b.abs()),
        "{s:?} vs {s0:?}"
    );
    let a = row.a;
    let aa = dot(&a, &a);
    prop_assume!(aa > 0.0);
    let boundary = |b: f64| -> [f64; D] { a.map(|ai| -b * ai / aa) };
    let u: [f64; D] = match c.u_kind {
        // On the boundary of the sampled row: the hardest input.
        0 => boundary(s.b),
        // A random input projected onto the row.
        1 => {
            let scale = 1.0 + s.b.abs() / aa.sqrt();
            let ur: [f64; D] = std::array::from_fn(|i| scale * c.u_raw[i]);
            let slack = dot(&a, &ur) + s.b;
            if slack >= 0.0 {
                ur
            } else {
                std::array::from_fn(|i| ur[i] - slack * a[i] / aa)
            }
        }
        // On the boundary of the merged row (ECBF and sampled, the filter's row).
        2 => boundary(row.b),
        // Along the boundary of the sampled row, with a large tangential part.
        _ => {
            let ub = boundary(s.b);
            let t: [f64; D] =
                std::array::from_fn(|i| c.u_raw[i] * (1.0 + s.b.abs() / aa.sqrt()) * 10.0);
            let along = dot(&t, &a) / aa;
            std::array::from_fn(|i| ub[i] + t[i] - along * a[i])
        }
    };
    prop_assert!(
        dot(&a, &u) + s.b >= -1e-9 * (1.0 + s.b.abs()),
        "u violates the row"
    );
    // h(y(s)) >= KAPPA (s / dt) h(y_0) on the whole step, exactly.
    let slope = KAPPA * h0 / dt;
    let m = min_over_step(&chain, &bar, &x, &u, slope);
    // Size of the terms of h along the step: rounding in h(s) is relative to these.
    let mut disp = 0.0;
    let mut fact = 1.0;
    for j in 1..=r {
        fact *= j as f64;
        let w: Vec<f64> = if j < r {
            x[j * D..(j + 1) * D].to_vec()
        } else {
            u.to_vec()
        };
        disp += dot(&w, &w).sqrt() * dt.powi(j as i32) / fact;
    }
    let curvature = match Barrier::<N>::quadric(&bar) {
        Some(q) => (0..D)
            .map(|i| (0..D).map(|j| q.q[i][j].abs()).sum::<f64>())
            .fold(0.0, f64::max),
        None => match &bar {
            Shape::Polygon(p) => p.kappa(),
            _ => 0.0,
        },
    };
    let scale = 1.0 + h0 + aa.sqrt() * disp + curvature * disp * disp;
    prop_assert!(
        m >= -1e-12 * scale,
        "{bar:?} r {r} dt {dt} x {x:?} u {u:?}: min of h - KAPPA (s / dt) h0 over the step \
         {m} < 0 (h0 {h0}, b_s {}, s* {}, scale {scale})",
        s.b,
        s.s_min
    );
    // Hence h > 0 over the step and h >= KAPPA h0 at its end.
    let h_end = bar.h(&chain.step(&x, &u));
    prop_assert!(
        h_end >= KAPPA * h0 - 1e-12 * scale,
        "h at the end {h_end} < KAPPA h0 = {}",
        KAPPA * h0
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 3000,
        max_global_rejects: 100_000,
        ..ProptestConfig::default()
    })]

    #[test]
    fn h_stays_above_the_per_step_floor(r in 1usize..=4, d in 2usize..=3, c in case()) {
        match (r, d) {
            (1, 2) => guarantee::<2, 2>(&c)?,
            (2, 2) => guarantee::<4, 2>(&c)?,
            (3, 2) => guarantee::<6, 2>(&c)?,
            (4, 2) => guarantee::<8, 2>(&c)?,
            (1, 3) => guarantee::<3, 3>(&c)?,
            (2, 3) => guarantee::<6, 3>(&c)?,
            (3, 3) => guarantee::<9, 3>(&c)?,
            _ => guarantee::<12, 3>(&c)?,
        }
    }
}

/// Closed loop of `steps` steps of the filter (hard QP) from `x0` under `u_nom(x)`;
/// returns `(min h at the samples, min h over continuous time, steps with an active row)`.
fn closed_loop<Sys, const N: usize, const M: usize>(
    filter: &SafetyFilter<Sys, Shape, N, M>,
    x0: [f64; N],
    u_nom: impl Fn(&[f64; N]) -> [f64; M],
    steps: usize,
) -> (f64, f64, usize)
where
    Sys: System<N, M>,
{
    let sys = filter.system();
    let bar = &filter.barriers()[0];
    let mut x = x0;
    let (mut h_samples, mut h_cont, mut active) = (bar.h(&x), f64::INFINITY, 0);
    for _ in 0..steps {
        let out = filter.filter(&x, &u_nom(&x)).unwrap();
        assert!(!out.infeasible);
        active += usize::from(!out.active.is_empty());
        h_cont = h_cont.min(step_min(sys, bar, &x, &out.u).unwrap().h_min);
        x = sys.step(&x, &out.u);
        h_samples = h_samples.min(bar.h(&x));
    }
    (h_samples, h_cont, active)
}

fn config(sampled_data: bool) -> FilterConfig {
    FilterConfig {
        rows: RowOptions {
            margin: 0.0,
            sampled_data,
        },
        ..FilterConfig::default()
    }
}

/// A 1 cm obstacle passed at 2 m/s, 5 mm off its centre line, coasting (`u_nom = 0`), with
/// large valid poles: the ECBF row holds at every sample (so `u = 0` throughout) while the
/// robot crosses the obstacle between two samples; with the sampled-data row it brakes and
/// never enters.
#[test]
fn tiny_obstacle_is_crossed_between_samples_without_the_row() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let obstacle = Shape::Circle(Circle::new(&[0.0, 0.0, 0.01]).unwrap());
    let x0 = [-1.02, 0.005, 2.0, 0.0];
    let poles = [500.0, 500.0];
    let coast = |_: &[f64; 4]| [0.0, 0.0];
    let ecbf_only =
        SafetyFilter::new(di.clone(), vec![obstacle], 2, &poles, config(false)).unwrap();
    ecbf_only.check_start(&x0).unwrap();
    let (h_samples, h_cont, active) = closed_loop(&ecbf_only, x0, coast, 60);
    assert_eq!(active, 0, "the ECBF row never binds");
    // Every sample is outside (the nearest ones at x = -0.02 and 0.02, h = 3.25), yet the
    // straight line through x = 0 has h = 0.25 - 1 = -0.75 between them.
    assert!(h_samples > 3.0, "{h_samples}");
    assert!((h_cont + 0.75).abs() < 1e-9, "{h_cont}");
    let with_row = SafetyFilter::new(di, vec![obstacle], 2, &poles, config(true)).unwrap();
    with_row.check_start(&x0).unwrap();
    let (h_samples, h_cont, active) = closed_loop(&with_row, x0, coast, 60);
    assert!(active > 0);
    assert!(h_cont > 0.0, "{h_cont}");
    assert!(h_samples >= h_cont);
}

/// `p = (500, 500)` (valid: the bounds at the start are `eps`) on the double integrator
/// with `dt = 0.02` (`dt p = 10`), an LQR-like pull through a 0.5 m obstacle: the ECBF row
/// alone lets the robot into the obstacle; with the sampled-data row `h >= 0` holds over
/// continuous time.
#[test]
fn large_poles_enter_the_obstacle_without_the_row() {
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let obstacle = Shape::Circle(Circle::new(&[0.0, 0.0, 0.5]).unwrap());
    let x0 = [-1.5, 0.05, 0.0, 0.0];
    let poles = [500.0, 500.0];
    let pull = |x: &[f64; 4]| {
        [
            -4.0 * (x[0] - 1.5) - 3.0 * x[2],
            -4.0 * (x[1] - 0.05) - 3.0 * x[3],
        ]
    };
    let ecbf_only =
        SafetyFilter::new(di.clone(), vec![obstacle], 2, &poles, config(false)).unwrap();
    ecbf_only.check_start(&x0).unwrap();
    let (_, h_cont, active) = closed_loop(&ecbf_only, x0, pull, 400);
    assert!(active > 0);
    assert!(
        h_cont < 0.0,
        "the ECBF row alone should dip below zero: {h_cont}"
    );
    let with_row = SafetyFilter::new(di, vec![obstacle], 2, &poles, config(true)).unwrap();
    let (h_samples, h_cont, active) = closed_loop(&with_row, x0, pull, 400);
    assert!(active > 0);
    assert!(h_cont > 0.0, "{h_cont}");
    assert!(h_samples > 0.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Closed loops of the filter with the sampled-data row on the double and quadruple
    /// integrators: random obstacles (down to 1 cm), random poles up to 1000, random `dt`,
    /// a pull through the obstacle: `h >= 0` over continuous time at every step.
    #[test]
    fn closed_loop_never_enters(
        qi in any::<bool>(),
        size in -2.0f64..-0.3,
        offset in -0.3f64..0.3,
        log_p in prop::collection::vec(0.0f64..3.0, 4),
        log_dt in -2.0f64..-0.7,
    ) {
        let radius = 10f64.powf(size);
        let obstacle = Shape::Circle(Circle::new(&[0.0, offset * radius, radius]).unwrap());
        let dt = 10f64.powf(log_dt);
        let p: Vec<f64> = log_p.iter().map(|v| 10f64.powf(*v)).collect();
        if qi {
            let sys = QuadrupleIntegrator2D::new(dt).unwrap();
            let f = SafetyFilter::new(sys, vec![obstacle], 4, &p, config(true)).unwrap();
            let x0 = [-1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
            // (s + 2)^4 = s^4 + 8 s^3 + 24 s^2 + 32 s + 16 towards (1.5, 0).
            let k = [16.0, 32.0, 24.0, 8.0];
            let pull = |x: &[f64; 8]| {
                let goal = [1.5, 0.0];
                std::array::from_fn(|a| {
                    -(k[0] * (x[a] - goal[a]) + k[1] * x[2 + a] + k[2] * x[4 + a] + k[3] * x[6 + a])
                })
            };
            let (_, h_cont, _) = closed_loop(&f, x0, pull, (4.0 / dt) as usize);
            prop_assert!(h_cont > 0.0, "{h_cont}");
        } else {
            let sys = DoubleIntegrator2D::new(dt).unwrap();
            let f = SafetyFilter::new(sys, vec![obstacle], 2, &p[..2], config(true)).unwrap();
            let x0 = [-1.5, 0.0, 0.0, 0.0];
            let pull = |x: &[f64; 4]| [-4.0 * (x[0] - 1.5) - 4.0 * x[2], -4.0 * x[1] - 4.0 * x[3]];
            let (_, h_cont, _) = closed_loop(&f, x0, pull, (4.0 / dt) as usize);
            prop_assert!(h_cont > 0.0, "{h_cont}");
        }
    }
}

#[test]
fn lie_of_the_chain_gives_the_gradient_used_by_the_row() {
    // On a chain L_g L_f^(r-1) h is grad h(y_0): the sampled row's a.
    let qi = QuadrupleIntegrator2D::new(0.1).unwrap();
    let e = Ellipse::new([0.1, -0.2, 5.0, 2.0, 0.4]).unwrap();
    let x = [1.0, 0.5, -1.0, 0.2, 0.3, 0.1, -0.2, 0.4];
    let l = lie(&qi, &e, &x, 4, 0.0).unwrap();
    let q = e.q();
    let w = [x[0] - 0.1, x[1] + 0.2];
    let g = [
        2.0 * (q[0][0] * w[0] + q[0][1] * w[1]),
        2.0 * (q[1][0] * w[0] + q[1][1] * w[1]),
    ];
    assert!((l.lg[0] - g[0]).abs() < 1e-14 && (l.lg[1] - g[1]).abs() < 1e-14);
}

#[test]
fn sampled_row_survives_a_margin_larger_than_h() {
    // The wall x >= 0 (h = x) on the double integrator, moving in at 1 m/s.
    let di = DoubleIntegrator2D::new(0.02).unwrap();
    let wall = HalfPlane::new(&[1.0, 0.0, 0.0]).unwrap();
    for h in [1e-18, 1e-19] {
        let x = [h, 0.0, -1.0, 0.0];
        let with = |margin: f64| {
            let opts = RowOptions {
                margin,
                sampled_data: true,
            };
            let (_, tape) = row_with_gains(&di, &wall, &x, &[1.0, 2.0], &opts).unwrap();
            tape.sampled
        };
        assert!(with(0.0).is_some());
        assert_eq!(with(0.01), with(0.0), "h = {h}");
    }
}
