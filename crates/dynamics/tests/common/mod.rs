//! Reference computations shared by the integration tests: central finite differences, an
//! independent RK4 on slices, dense matrix helpers and tolerances.
// Each test crate uses a different subset of these helpers; index loops mirror the
// formulas they check.
#![allow(dead_code, clippy::needless_range_loop)]

/// `|a - b| <= tol (1 + |b|)`: an absolute tolerance near zero, relative above one.
pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

/// Panics with both vectors and the first offending index unless they agree to `tol`
/// ([`close`] entrywise).
#[track_caller]
pub fn assert_all_close(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        assert!(
            close(*a, *b, tol),
            "{what}[{i}]: {a} vs {b} (diff {:e})\n got  {got:?}\n want {want:?}",
            a - b
        );
    }
}

/// Panics unless `got` and `want` agree to `tol (1 + max_i |want_i|)` in every entry: the
/// tolerance for linear combinations whose entries may cancel.
#[track_caller]
pub fn assert_close_in_norm(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let scale = 1.0 + want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        assert!(
            (a - b).abs() <= tol * scale,
            "{what}[{i}]: {a} vs {b} (diff {:e}, scale {scale})\n got  {got:?}\n want {want:?}",
            a - b
        );
    }
}

/// Proptest configuration with `cases` cases, a fixed seed (set `PROPTEST_RNG_SEED` to
/// explore others) and failures persisted in `crates/dynamics/<path>` (cargo runs tests
/// from the crate directory; proptest's default source-parallel lookup does not find it
/// from a workspace-relative `file!()`).
pub fn proptest_config(cases: u32, path: &'static str) -> proptest::test_runner::Config {
    use proptest::test_runner::{Config, FileFailurePersistence, RngSeed};
    let base = Config::with_cases(cases);
    let rng_seed = match base.rng_seed {
        RngSeed::Random => RngSeed::Fixed(0x0d1a_3105),
        seed => seed,
    };
    Config {
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(path))),
        rng_seed,
        ..base
    }
}

/// The first index where `got` and `want` disagree beyond `tol`, as a message.
pub fn mismatch(got: &[f64], want: &[f64], tol: f64) -> Option<String> {
    got.iter()
        .zip(want)
        .position(|(a, b)| !close(*a, *b, tol))
        .map(|i| {
            format!(
                "[{i}]: {} vs {}\n got  {got:?}\n want {want:?}",
                got[i], want[i]
            )
        })
}

/// Central finite differences `(f(x + h e_k) - f(x - h e_k)) / 2h` of a scalar function,
/// with the step scaled to the entry (`h (1 + |x_k|)`).
pub fn fd_gradient(f: impl Fn(&[f64]) -> f64, x: &[f64], h: f64) -> Vec<f64> {
    (0..x.len())
        .map(|k| {
            let hk = h * (1.0 + x[k].abs());
            let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
            xp[k] += hk;
            xm[k] -= hk;
            (f(&xp) - f(&xm)) / (2.0 * hk)
        })
        .collect()
}

/// Central finite difference of a scalar function of one variable.
pub fn fd(f: impl Fn(f64) -> f64, x: f64, h: f64) -> f64 {
    (f(x + h) - f(x - h)) / (2.0 * h)
}

/// `sum_i a_i b_i`.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The classical RK4 with `n` equal steps over `[0, t]` for `x' = phi(x)`, written on
/// slices independently of the crate's integrator.
pub fn rk4_reference(phi: impl Fn(&[f64]) -> Vec<f64>, x: &[f64], t: f64, n: usize) -> Vec<f64> {
    let h = t / n as f64;
    let shifted = |x: &[f64], a: f64, k: &[f64]| -> Vec<f64> {
        x.iter().zip(k).map(|(xi, ki)| xi + a * ki).collect()
    };
    let mut x = x.to_vec();
    for _ in 0..n {
        let k1 = phi(&x);
        let k2 = phi(&shifted(&x, 0.5 * h, &k1));
        let k3 = phi(&shifted(&x, 0.5 * h, &k2));
        let k4 = phi(&shifted(&x, h, &k3));
        for i in 0..x.len() {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    x
}

/// `m v` for a row-major `rows x v.len()` matrix.
pub fn mat_vec(m: &[f64], v: &[f64]) -> Vec<f64> {
    let cols = v.len();
    m.chunks(cols).map(|row| dot(row, v)).collect()
}

/// `a b` for row-major `n x k` and `k x m` matrices.
pub fn mat_mul(a: &[f64], b: &[f64], n: usize, k: usize, m: usize) -> Vec<f64> {
    let mut c = vec![0.0; n * m];
    for i in 0..n {
        for l in 0..k {
            for j in 0..m {
                c[i * m + j] += a[i * k + l] * b[l * m + j];
            }
        }
    }
    c
}

/// `exp(M t)` of a row-major `n x n` matrix by scaling and squaring of its Taylor series
/// (30 terms after scaling `||M t||_1` below `1/2`): a general method that does not use the
/// structure of the chain.
pub fn expm(m: &[f64], n: usize, t: f64) -> Vec<f64> {
    let norm = (0..n)
        .map(|j| (0..n).map(|i| (m[i * n + j] * t).abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let mut squarings = 0;
    let mut scale = t;
    while norm * (scale / t) > 0.5 {
        scale *= 0.5;
        squarings += 1;
    }
    let a: Vec<f64> = m.iter().map(|v| v * scale).collect();
    let mut sum = vec![0.0; n * n];
    let mut term = vec![0.0; n * n];
    for i in 0..n {
        sum[i * n + i] = 1.0;
        term[i * n + i] = 1.0;
    }
    for k in 1..30 {
        term = mat_mul(&term, &a, n, n, n);
        for v in &mut term {
            *v /= k as f64;
        }
        for (s, v) in sum.iter_mut().zip(&term) {
            *s += v;
        }
    }
    for _ in 0..squarings {
        sum = mat_mul(&sum, &sum, n, n, n);
    }
    sum
}

/// Deterministic pseudo-random numbers in `[-1, 1)` (splitmix64).
pub fn data(seed: u64, len: usize) -> Vec<f64> {
    let mut s = seed;
    (0..len)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}
