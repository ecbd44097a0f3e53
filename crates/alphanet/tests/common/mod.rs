//! Test oracles shared by the head and alpha-net tests: the `v_i` family in polynomial
//! form, the validity bounds computed from it, and the ellipse barrier's `eta`.
#![allow(dead_code)] // each test binary uses a different subset

/// Coefficients `c` of `prod_{j < i} (s + p_j)` (`c[k]` multiplies `s^k`, so `c[i] = 1`):
/// `v_i(x_0) = sum_k c[k] eta_k`, `v_i'(x_0) = sum_k c[k] eta_{k+1}`.
pub fn poly(p: &[f64]) -> Vec<f64> {
    let mut c = vec![1.0];
    for &pj in p {
        let mut next = vec![0.0; c.len() + 1];
        for (k, &ck) in c.iter().enumerate() {
            next[k] += pj * ck;
            next[k + 1] += ck;
        }
        c = next;
    }
    c
}

/// `v_i(x_0)` from `eta0` and `p_1..p_i`.
pub fn v(eta0: &[f64], p: &[f64]) -> f64 {
    poly(p).iter().zip(eta0).map(|(c, e)| c * e).sum()
}

/// `v_i'(x_0)` from `eta0` and `p_1..p_i`; needs `eta0[i + 1]`, so only for `i <= r - 2`.
pub fn v_dot(eta0: &[f64], p: &[f64]) -> f64 {
    poly(p).iter().zip(&eta0[1..]).map(|(c, e)| c * e).sum()
}

/// `sum_k |c_k eta_k|`: the magnitude that bounds the rounding error of [`v`].
pub fn v_magnitude(eta0: &[f64], p: &[f64]) -> f64 {
    poly(p).iter().zip(eta0).map(|(c, e)| (c * e).abs()).sum()
}

/// A first-order bound on the rounding error of `b_i` (1-based), relative to the unit
/// roundoff: `b_i - eps = -N / D` with `N = v_{i-1}'`, `D = v_{i-1}` cancelling sums, so
/// `|δb| <~ u (|b| + (sum|N terms| + |N / D| sum|D terms|) / |D|)`.
pub fn bound_error_scale(eta0: &[f64], p: &[f64], i: usize) -> f64 {
    if i == eta0.len() {
        return 1.0;
    }
    let q = &p[..i - 1];
    let d = v(eta0, q);
    let ratio = v_dot(eta0, q) / d;
    1.0 + ratio.abs() + (v_magnitude(&eta0[1..], q) + ratio.abs() * v_magnitude(eta0, q)) / d.abs()
}

/// Oracle bound `b_i` (1-based) and whether its inner `max(., 0)` took the ratio branch.
pub fn bound(eta0: &[f64], p: &[f64], i: usize, eps: f64) -> (f64, f64) {
    let r = eta0.len();
    if i == r {
        return (eps, f64::INFINITY);
    }
    let ratio = -v_dot(eta0, &p[..i - 1]) / v(eta0, &p[..i - 1]);
    (ratio.max(0.0) + eps, ratio)
}

/// `eta = [h, h', ..., h^(r-1)]` of the ellipse barrier along a planar chain of order `r`
/// (Leibniz on the quadratic form: `h^(k) = sum_j C(k, j) w_j^T Q w_{k-j}` with
/// `w_0 = y - c`, `w_j = y^(j)`, minus 1 for `k = 0`).
pub fn eta_ellipse(c: [f64; 2], l: [f64; 2], theta: f64, x0: &[f64], r: usize) -> Vec<f64> {
    let (s, co) = theta.sin_cos();
    // Q = R^T diag(l) R, R = [[c, -s], [s, c]].
    let q = [
        [
            co * co * l[0] + s * s * l[1],
            -co * s * l[0] + s * co * l[1],
        ],
        [
            -co * s * l[0] + s * co * l[1],
            s * s * l[0] + co * co * l[1],
        ],
    ];
    let w = |j: usize| -> [f64; 2] {
        if j == 0 {
            [x0[0] - c[0], x0[1] - c[1]]
        } else {
            [x0[2 * j], x0[2 * j + 1]]
        }
    };
    let quad = |a: [f64; 2], b: [f64; 2]| {
        a[0] * (q[0][0] * b[0] + q[0][1] * b[1]) + a[1] * (q[1][0] * b[0] + q[1][1] * b[1])
    };
    let binom =
        |k: usize, j: usize| -> f64 { (0..j).map(|m| (k - m) as f64 / (m + 1) as f64).product() };
    (0..r)
        .map(|k| {
            let s: f64 = (0..=k).map(|j| binom(k, j) * quad(w(j), w(k - j))).sum();
            if k == 0 { s - 1.0 } else { s }
        })
        .collect()
}
