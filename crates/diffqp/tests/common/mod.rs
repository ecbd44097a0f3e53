//! Fixture builders and checks shared by the integration tests.
// Each test crate uses a different subset of these helpers; index loops mirror the
// formulas they check.
#![allow(dead_code, clippy::needless_range_loop)]

use diffqp::{DenseGrads, DenseQp, DenseSolution, DenseSolver, Mode, Result, Settings};

/// An owned dense QP (row-major), viewed as a [`DenseQp`] on demand.
#[derive(Debug, Clone, PartialEq)]
pub struct Qp {
    pub n: usize,
    pub p: Vec<f64>,
    pub q: Vec<f64>,
    pub g: Vec<f64>,
    pub h: Vec<f64>,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
}

impl Qp {
    pub fn new(p: &[f64], q: &[f64], g: &[f64], h: &[f64]) -> Self {
        Self {
            n: q.len(),
            p: p.to_vec(),
            q: q.to_vec(),
            g: g.to_vec(),
            h: h.to_vec(),
            a: Vec::new(),
            b: Vec::new(),
        }
    }

    pub fn with_eq(mut self, a: &[f64], b: &[f64]) -> Self {
        self.a = a.to_vec();
        self.b = b.to_vec();
        self
    }

    pub fn m(&self) -> usize {
        self.h.len()
    }

    pub fn view(&self) -> DenseQp<'_> {
        DenseQp::new(&self.p, &self.q, &self.g, &self.h)
            .and_then(|qp| qp.with_equalities(&self.a, &self.b))
            .expect("fixture data are valid")
    }

    /// The same QP with its data replaced by `f` (for finite differences).
    pub fn map(&self, f: impl FnOnce(&mut Qp)) -> Qp {
        let mut out = self.clone();
        f(&mut out);
        out
    }
}

pub fn solve(qp: &Qp) -> Result<DenseSolution> {
    solve_warm(qp, None)
}

pub fn solve_warm(qp: &Qp, warm: Option<&[usize]>) -> Result<DenseSolution> {
    let mut solver = DenseSolver::new(Settings::default())?;
    let mut sol = DenseSolution::new();
    solver.solve(&qp.view(), warm, &mut sol)?;
    Ok(sol)
}

pub fn backward(qp: &Qp, sol: &DenseSolution, z_bar: &[f64]) -> Result<DenseGrads> {
    let mut solver = DenseSolver::new(Settings::default())?;
    let mut grads = DenseGrads::new();
    solver.backward(&qp.view(), sol, z_bar, &mut grads)?;
    Ok(grads)
}

pub fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

pub fn norm(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}

pub fn max_abs(x: &[f64]) -> f64 {
    x.iter().fold(0.0_f64, |a, v| a.max(v.abs()))
}

/// Largest scale-aware KKT violation of `(z, lambda, nu)`: stationarity, primal
/// feasibility (inequalities and equalities), dual feasibility, complementarity; each
/// divided by `1 +` the sum of the magnitudes of the terms it is made of.
pub fn kkt_violation(qp: &Qp, z: &[f64], lambda: &[f64], nu: &[f64]) -> f64 {
    let (n, m, k) = (qp.n, qp.m(), qp.b.len());
    let mut worst = 0.0_f64;
    for i in 0..n {
        let mut s = qp.q[i];
        let mut scale = 1.0 + qp.q[i].abs();
        for j in 0..n {
            s += qp.p[i * n + j] * z[j];
            scale += (qp.p[i * n + j] * z[j]).abs();
        }
        for r in 0..m {
            s += qp.g[r * n + i] * lambda[r];
            scale += (qp.g[r * n + i] * lambda[r]).abs();
        }
        for r in 0..k {
            s += qp.a[r * n + i] * nu[r];
            scale += (qp.a[r * n + i] * nu[r]).abs();
        }
        worst = worst.max(s.abs() / scale);
    }
    for r in 0..m {
        let row = &qp.g[r * n..(r + 1) * n];
        let resid = dot(row, z) - qp.h[r];
        let scale =
            1.0 + qp.h[r].abs() + row.iter().zip(z).map(|(g, z)| (g * z).abs()).sum::<f64>();
        worst = worst.max(resid.max(0.0) / scale);
        worst = worst.max((-lambda[r]).max(0.0) / (1.0 + max_abs(lambda)));
        worst = worst.max((lambda[r] * resid).abs() / (scale * (1.0 + lambda[r])));
    }
    for r in 0..k {
        let row = &qp.a[r * n..(r + 1) * n];
        let resid = dot(row, z) - qp.b[r];
        let scale =
            1.0 + qp.b[r].abs() + row.iter().zip(z).map(|(a, z)| (a * z).abs()).sum::<f64>();
        worst = worst.max(resid.abs() / scale);
    }
    worst
}

/// `P^{-1} x` by a plain Cholesky factorisation (test-side, independent of the crate).
pub fn p_solve(qp: &Qp, x: &[f64]) -> Vec<f64> {
    let n = qp.n;
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s = qp.p[i * n + j] - (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum::<f64>();
            l[i * n + j] = if i == j { s.sqrt() } else { s / l[j * n + j] };
        }
    }
    let mut y = x.to_vec();
    for i in 0..n {
        y[i] = (y[i] - (0..i).map(|k| l[i * n + k] * y[k]).sum::<f64>()) / l[i * n + i];
    }
    for i in (0..n).rev() {
        y[i] = (y[i] - (i + 1..n).map(|k| l[k * n + i] * y[k]).sum::<f64>()) / l[i * n + i];
    }
    y
}

/// The unconstrained minimiser `zhat = -P^{-1} q`.
pub fn zhat(qp: &Qp) -> Vec<f64> {
    let minus_q: Vec<f64> = qp.q.iter().map(|v| -v).collect();
    p_solve(qp, &minus_q)
}

/// Row `r`'s magnitude `|h_r| + sum_j |G_rj| (|z_j| + |zhat_j|)` (see `Settings::active_tol`).
pub fn row_magnitude(qp: &Qp, r: usize, z: &[f64], zhat: &[f64]) -> f64 {
    let n = qp.n;
    qp.h[r].abs()
        + (0..n)
            .map(|j| qp.g[r * n + j].abs() * (z[j].abs() + zhat[j].abs()))
            .sum::<f64>()
}

/// Smallest distance of a row from the degenerate tie of the combined test,
/// `|lambda_r M_rr + (G z - h)_r| / rho_r` with `M_rr = G_r P^{-1} G_r^T` (small:
/// near-degenerate, unsafe for finite differences or for comparing active sets).
pub fn complementarity_margin(qp: &Qp, sol: &DenseSolution) -> f64 {
    let n = qp.n;
    let zh = zhat(qp);
    (0..qp.m())
        .map(|r| {
            let row = &qp.g[r * n..(r + 1) * n];
            let resid = dot(row, sol.z()) - qp.h[r];
            let pull = if sol.lambda()[r] > 0.0 {
                sol.lambda()[r] * dot(row, &p_solve(qp, row))
            } else {
                0.0
            };
            let rho = row_magnitude(qp, r, sol.z(), &zh) + pull;
            if rho > 0.0 {
                (pull + resid).abs() / rho
            } else {
                0.0
            }
        })
        .fold(f64::INFINITY, f64::min)
}

/// The ECBF-QP written in the generic form: `z = [u; delta]`, `P = diag(2, 2 zeta)`,
/// `q = [-2 u_perf; 0]`, `G = -[A I]`, `h = b` (hard mode: `z = u`, `G = -A`).
pub fn ecbf_as_dense(u_perf: &[f64], a: &[f64], b: &[f64], mode: Mode) -> Qp {
    ecbf_as_dense_limited(u_perf, a, b, mode, None).0
}

/// [`ecbf_as_dense`] with the finite input limits as rows after the ECBF rows
/// (`u_i <= u_max_i`, then `-u_i <= -u_min_i`, coordinate by coordinate); also returns
/// `(coordinate, is upper)` of each limit row.
pub fn ecbf_as_dense_limited(
    u_perf: &[f64],
    a: &[f64],
    b: &[f64],
    mode: Mode,
    limits: Option<(&[f64], &[f64])>,
) -> (Qp, Vec<(usize, bool)>) {
    let d = u_perf.len();
    let m = b.len();
    let (nz, zeta) = match mode {
        Mode::Slack(zeta) => (d + m, Some(zeta)),
        Mode::Hard => (d, None),
    };
    let mut p = vec![0.0; nz * nz];
    let mut q = vec![0.0; nz];
    for i in 0..d {
        p[i * nz + i] = 2.0;
        q[i] = -2.0 * u_perf[i];
    }
    let mut g = vec![0.0; m * nz];
    let mut h = b.to_vec();
    for j in 0..m {
        for i in 0..d {
            g[j * nz + i] = -a[j * d + i];
        }
        if let Some(zeta) = zeta {
            p[(d + j) * nz + d + j] = 2.0 * zeta;
            g[j * nz + d + j] = -1.0;
        }
    }
    let mut rows = Vec::new();
    if let Some((lo, hi)) = limits {
        for i in 0..d {
            for (upper, value) in [(true, hi[i]), (false, lo[i])] {
                if value.is_finite() {
                    let sign = if upper { 1.0 } else { -1.0 };
                    let mut row = vec![0.0; nz];
                    row[i] = sign;
                    g.extend_from_slice(&row);
                    h.push(sign * value);
                    rows.push((i, upper));
                }
            }
        }
    }
    (Qp::new(&p, &q, &g, &h), rows)
}

/// One-sided second-order differences `(f(0), f'(0+), f'(0-))` of `f` with step `t`:
/// `(-3 f(0) + 4 f(t) - f(2t)) / (2t)` and its mirror.
pub fn one_sided(f: impl Fn(f64) -> f64, t: f64) -> (f64, f64) {
    let f0 = f(0.0);
    let right = (-3.0 * f0 + 4.0 * f(t) - f(2.0 * t)) / (2.0 * t);
    let left = (3.0 * f0 - 4.0 * f(-t) + f(-2.0 * t)) / (2.0 * t);
    (right, left)
}

/// Loss `z_bar . z*(qp)` (`None` if the perturbed QP fails).
pub fn loss(qp: &Qp, z_bar: &[f64]) -> Option<f64> {
    solve(qp).ok().map(|s| dot(z_bar, s.z()))
}

/// Proptest configuration with `cases` cases whose failures are persisted in
/// `crates/diffqp/<path>` (cargo runs tests from the crate directory; proptest's default
/// source-parallel lookup does not find it from a workspace-relative `file!()`). The seed
/// is fixed so that CI runs are reproducible; set `PROPTEST_RNG_SEED` to explore others.
pub fn proptest_config(cases: u32, path: &'static str) -> proptest::test_runner::Config {
    use proptest::test_runner::{Config, FileFailurePersistence, RngSeed};
    let base = Config::with_cases(cases);
    let rng_seed = match base.rng_seed {
        RngSeed::Random => RngSeed::Fixed(0x00d1_ff9e),
        seed => seed,
    };
    Config {
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(path))),
        rng_seed,
        ..base
    }
}
