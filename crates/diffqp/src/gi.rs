//! Goldfarb-Idnani dual active-set method for `min 1/2 z^T P z + c^T z` subject to
//! `G z <= h` and `A z = b`, `P` symmetric positive definite.
//!
//! Goldfarb & Idnani (Math. Programming 27, 1983), in the form of quadprog: start from the
//! unconstrained minimiser `z = -P^{-1} c`, repeatedly pick the most violated row (largest
//! `(G_i z - h_i) / |G_i|`, among rows violated by more than `feasibility_tol` times the
//! row's magnitude `|h_i| + sum_j |G_ij| (|z_j| + |zhat_j|)`, `zhat = -P^{-1} c`) and move primal and dual variables so that it becomes active,
//! dropping active rows whose multiplier would turn negative. The working set is always
//! linearly independent. It is represented by `J = L^{-T} Q` and the upper triangular `R`
//! of `L^{-1} N = Q [R; 0]` (`P = L L^T`, `N` the normals of the working rows), updated by
//! one Householder reflection when a row is added and Givens rotations when one is
//! dropped, so every iteration costs `O(n^2)`.
//!
//! Internally a row is written in Goldfarb-Idnani's `n_i^T z >= b_i` form with
//! `n_i = -G_i^T`, `b_i = -h_i` (equalities `A_k z = b_k` keep their sign); the multipliers
//! `u` then satisfy `P z + c = N u`, so inequality multipliers equal the `lambda` of the
//! Lagrangian `1/2 z^T P z + c^T z + lambda^T (G z - h)` and equality multipliers are `-nu`.
//!
//! Infeasibility: when the row `p` to be added is a combination `n_p = sum_j r_j n_j` of
//! working rows with all `r_j <= 0`, the dual step is unbounded, and `p` with the rows of
//! negative `r_j` is a Farkas certificate (any feasible `z` would satisfy
//! `n_p^T z <= sum_j r_j b_j < b_p`). [`solve`] then returns
//! [`QpError::Infeasible`] naming `p` and leaves `in_act[i]` set exactly for the
//! inequality rows of the certificate.
//!
//! The data should be equilibrated (rows and objective of magnitude about 1, see
//! `crate::scaling`): the independence and ratio tests compare squared norms and
//! multipliers of different rows.
//!
//! Warm start: the given rows are first made active (skipping dependent ones), the
//! equality-constrained solution is computed and rows with a negative multiplier are
//! dropped one by one (most negative first). The resulting pair is dual feasible, which is
//! all the dual method needs; it then continues as from a cold start.

use crate::error::{Infeasibility, QpError, Result};
use crate::linalg::{cholesky, dot, lower_inverse, norm, residual, residual_scaled};
use crate::settings::Settings;

/// Relative tolerance (of the row's magnitude, see `crate::linalg::residual`) of the
/// consistency check of linearly dependent equality rows.
const EQ_CONSISTENCY_TOL: f64 = 1e-9;

/// Problem data, all row-major, `P` `n x n`, `G` `m x n`, `A` `n_eq x n`.
pub(crate) struct Problem<'a> {
    pub n: usize,
    pub m: usize,
    pub n_eq: usize,
    pub p: &'a [f64],
    pub c: &'a [f64],
    pub g: &'a [f64],
    pub h: &'a [f64],
    pub a: &'a [f64],
    pub b: &'a [f64],
}

/// Scratch buffers (lengths: `n*n` for `l`, `j`, `r`; `n` for the vectors and `act`; `m`
/// for `norms` (row norms), `in_act`). On return `z` is the solution, `act[..q]` the working rows
/// (ids `< m` are inequality rows, `m + k` equality row `k`) and `u[..q]` their multipliers.
pub(crate) struct Work<'w> {
    pub l: &'w mut [f64],
    /// Column `k` of `J` is `j[k*n..(k+1)*n]`.
    pub j: &'w mut [f64],
    /// Column `k` of `R` is `r[k*n..k*n+k+1]`.
    pub r: &'w mut [f64],
    pub z: &'w mut [f64],
    pub d: &'w mut [f64],
    pub step: &'w mut [f64],
    pub rv: &'w mut [f64],
    pub u: &'w mut [f64],
    pub np: &'w mut [f64],
    pub act: &'w mut [usize],
    pub norms: &'w mut [f64],
    pub in_act: &'w mut [bool],
    /// Out: the unconstrained minimiser `-P^{-1} c` (`n`), the objective's scale in the
    /// relative row tests.
    pub zhat: &'w mut [f64],
}

/// Result of [`solve`].
#[derive(Debug)]
pub(crate) struct Outcome {
    /// Size of the working set.
    pub q: usize,
    /// Number of add/drop steps taken.
    pub iterations: usize,
}

/// `sqrt(a^2 + b^2)` without overflow for the magnitudes that matter.
#[inline]
fn pythag(a: f64, b: f64) -> f64 {
    if a.abs() < 1e150 && b.abs() < 1e150 {
        (a * a + b * b).sqrt()
    } else {
        a.hypot(b)
    }
}

impl Work<'_> {
    /// `np <- n_id` (the row's normal in `>=` form).
    #[inline(always)]
    fn set_normal(&mut self, n: usize, pb: &Problem<'_>, id: usize) {
        if id < pb.m {
            for (o, gi) in self.np[..n].iter_mut().zip(&pb.g[id * n..(id + 1) * n]) {
                *o = -gi;
            }
        } else {
            let k = id - pb.m;
            self.np[..n].copy_from_slice(&pb.a[k * n..(k + 1) * n]);
        }
    }

    /// Right-hand side `b_id` in `>=` form.
    fn rhs(pb: &Problem<'_>, id: usize) -> f64 {
        if id < pb.m {
            -pb.h[id]
        } else {
            pb.b[id - pb.m]
        }
    }

    /// `d <- J^T np`.
    #[inline(always)]
    fn compute_d(&mut self, n: usize) {
        for k in 0..n {
            self.d[k] = dot(&self.j[k * n..(k + 1) * n], &self.np[..n]);
        }
    }

    /// Whether `np` has a component outside the span of the working rows (in the metric of
    /// `P^{-1}`) larger than `tol` times its norm.
    #[inline(always)]
    fn independent(&self, n: usize, q: usize, tol: f64) -> bool {
        let tail = dot(&self.d[q..n], &self.d[q..n]);
        let full = tail + dot(&self.d[..q], &self.d[..q]);
        full > 0.0 && tail > tol * tol * full
    }

    /// `step <- J_2 d_2` (primal direction), `rv <- R^{-1} d_1` (dual direction).
    #[inline(always)]
    fn step_and_dual(&mut self, n: usize, q: usize, dependent: bool) {
        self.step[..n].fill(0.0);
        if !dependent {
            for k in q..n {
                let dk = self.d[k];
                for (s, jk) in self.step[..n].iter_mut().zip(&self.j[k * n..(k + 1) * n]) {
                    *s += jk * dk;
                }
            }
        }
        for i in (0..q).rev() {
            let mut s = self.d[i];
            for k in i + 1..q {
                s -= self.r[k * n + i] * self.rv[k];
            }
            self.rv[i] = s / self.r[i * n + i];
        }
    }

    /// Append row `id` (whose `d = J^T n_id` is current) to the working set: a Householder
    /// reflection `H` maps `d[q..]` to `(alpha, 0, ..., 0)` and `J_2 <- J_2 H`, so that
    /// `J^T n_id = [d_1; alpha; 0]` becomes the new column of `R`.
    #[inline(always)]
    fn add(&mut self, n: usize, q: &mut usize, id: usize, u_new: f64) {
        let q0 = *q;
        let sigma = norm(&self.d[q0..n]);
        let alpha = if self.d[q0] > 0.0 { -sigma } else { sigma };
        if q0 + 1 < n && sigma > 0.0 {
            // v = d[q..] - alpha e_1, stored in place of d[q..].
            self.d[q0] -= alpha;
            let vv: f64 = self.d[q0..n].iter().map(|x| x * x).sum();
            let scale = 2.0 / vv;
            // w = J_2 v; J_2 <- J_2 - scale w v^T.
            self.step[..n].fill(0.0);
            for k in q0..n {
                let vk = self.d[k];
                for (w, jk) in self.step[..n].iter_mut().zip(&self.j[k * n..(k + 1) * n]) {
                    *w += jk * vk;
                }
            }
            for k in q0..n {
                let c = scale * self.d[k];
                for (jk, w) in self.j[k * n..(k + 1) * n].iter_mut().zip(&self.step[..n]) {
                    *jk -= c * w;
                }
            }
            self.d[q0] = alpha;
        }
        self.r[q0 * n..q0 * n + q0 + 1].copy_from_slice(&self.d[..=q0]);
        self.act[q0] = id;
        self.u[q0] = u_new;
        *q += 1;
    }

    /// Remove position `l` from the working set and restore the triangular `R`.
    #[inline(always)]
    fn drop_row(&mut self, n: usize, q: &mut usize, l: usize) {
        for k in l..*q - 1 {
            self.act[k] = self.act[k + 1];
            self.u[k] = self.u[k + 1];
            self.r.copy_within((k + 1) * n..(k + 1) * n + k + 2, k * n);
        }
        for k in l..*q - 1 {
            let (a, b) = (self.r[k * n + k], self.r[k * n + k + 1]);
            self.r[k * n + k + 1] = 0.0;
            if b == 0.0 {
                continue;
            }
            let h = pythag(a, b);
            let inv = 1.0 / h;
            let (c, s) = (a * inv, b * inv);
            self.r[k * n + k] = h;
            for col in k + 1..*q - 1 {
                let (x, y) = (self.r[col * n + k], self.r[col * n + k + 1]);
                self.r[col * n + k] = c * x + s * y;
                self.r[col * n + k + 1] = -s * x + c * y;
            }
            let (left, right) = self.j.split_at_mut((k + 1) * n);
            for (x, y) in left[k * n..].iter_mut().zip(&mut right[..n]) {
                let (xv, yv) = (*x, *y);
                *x = c * xv + s * yv;
                *y = -s * xv + c * yv;
            }
        }
        *q -= 1;
    }

    /// Recompute `z` and `u` of the equality-constrained problem on the working set:
    /// `z = J_1 R^{-T} b_A - J_2 J_2^T c`, `u = R^{-1} (R^{-T} b_A + J_1^T c)`.
    #[inline(always)]
    fn primal_dual(&mut self, n: usize, pb: &Problem<'_>, q: usize) {
        for jj in 0..q {
            let mut s = Self::rhs(pb, self.act[jj]);
            for i in 0..jj {
                s -= self.r[jj * n + i] * self.rv[i];
            }
            self.rv[jj] = s / self.r[jj * n + jj];
        }
        self.z[..n].fill(0.0);
        for k in 0..n {
            let col = &self.j[k * n..(k + 1) * n];
            let coef = if k < q {
                self.rv[k]
            } else {
                -dot(col, &pb.c[..n])
            };
            for (zi, jk) in self.z[..n].iter_mut().zip(col) {
                *zi += jk * coef;
            }
        }
        for jj in 0..q {
            self.rv[jj] += dot(&self.j[jj * n..(jj + 1) * n], &pb.c[..n]);
        }
        for i in (0..q).rev() {
            let mut s = self.rv[i];
            for k in i + 1..q {
                s -= self.r[k * n + i] * self.u[k];
            }
            self.u[i] = s / self.r[i * n + i];
        }
    }
}

/// Solve the QP; `warm` lists inequality rows to start from (any order, duplicates and
/// dependent rows are skipped).
///
/// Up to `n = 12` a size-specialised copy runs: the number of variables is a compile-time
/// constant in the whole active-set loop (Cholesky, the triangular solves, the Householder
/// and Givens updates), so its short loops unroll and lose their bounds checks. The copies
/// run the same floating-point operations in the same order as the general loop, so their
/// results are bitwise equal to it.
pub(crate) fn solve(
    pb: &Problem<'_>,
    w: &mut Work<'_>,
    warm: &[usize],
    settings: &Settings,
) -> Result<Outcome> {
    // A unit test checks every arm against the general loop, up to MAX_FIXED_N + 1.
    match pb.n {
        1 => solve_fixed::<1>(pb, w, warm, settings),
        2 => solve_fixed::<2>(pb, w, warm, settings),
        3 => solve_fixed::<3>(pb, w, warm, settings),
        4 => solve_fixed::<4>(pb, w, warm, settings),
        5 => solve_fixed::<5>(pb, w, warm, settings),
        6 => solve_fixed::<6>(pb, w, warm, settings),
        7 => solve_fixed::<7>(pb, w, warm, settings),
        8 => solve_fixed::<8>(pb, w, warm, settings),
        9 => solve_fixed::<9>(pb, w, warm, settings),
        10 => solve_fixed::<10>(pb, w, warm, settings),
        11 => solve_fixed::<11>(pb, w, warm, settings),
        12 => solve_fixed::<12>(pb, w, warm, settings),
        n => solve_impl(n, pb, w, warm, settings),
    }
}

/// [`solve`] for `pb.n == N`, a constant after inlining.
#[inline(never)]
fn solve_fixed<const N: usize>(
    pb: &Problem<'_>,
    w: &mut Work<'_>,
    warm: &[usize],
    settings: &Settings,
) -> Result<Outcome> {
    debug_assert_eq!(pb.n, N);
    solve_impl(N, pb, w, warm, settings)
}

/// The body of [`solve`] with `n = pb.n` passed in, so that a constant `n` propagates.
#[inline(always)]
fn solve_impl(
    n: usize,
    pb: &Problem<'_>,
    w: &mut Work<'_>,
    warm: &[usize],
    settings: &Settings,
) -> Result<Outcome> {
    let m = pb.m;
    let dep_tol = settings.dependence_tol;
    let cap = settings.iteration_cap(n, m, pb.n_eq);
    cholesky(n, pb.p, w.l)?;
    // Row k of L^{-1} is column k of J = L^{-T}.
    lower_inverse(n, w.l, w.j);
    // zhat = -P^{-1} c = -J (J^T c): two products whose sums are independent of each
    // other, a much shorter dependency chain than two triangular solves. Column k of J is
    // zero below entry k (`d` is scratch here).
    for k in 0..n {
        w.d[k] = dot(&w.j[k * n..=k * n + k], &pb.c[..=k]);
    }
    w.zhat[..n].fill(0.0);
    for k in 0..n {
        let t = w.d[k];
        for (zh, jk) in w.zhat[..=k].iter_mut().zip(&w.j[k * n..=k * n + k]) {
            *zh -= jk * t;
        }
    }
    for i in 0..m {
        w.norms[i] = norm(&pb.g[i * n..(i + 1) * n]);
        w.in_act[i] = false;
    }
    let mut q = 0;
    for k in 0..pb.n_eq {
        w.set_normal(n, pb, m + k);
        w.compute_d(n);
        if w.independent(n, q, dep_tol) {
            w.add(n, &mut q, m + k, 0.0);
        }
    }
    if pb.n_eq > 0 {
        w.primal_dual(n, pb, q);
        for k in 0..pb.n_eq {
            let row = &pb.a[k * n..(k + 1) * n];
            let (res, scale) = residual(row, pb.b[k], &w.z[..n], &w.zhat[..n]);
            if !res.is_finite() || res.abs() > EQ_CONSISTENCY_TOL * scale {
                return Err(QpError::Infeasible(Infeasibility::Equality(k)));
            }
        }
    }
    let q_eq = q;
    for &i in warm {
        if i >= m {
            return Err(QpError::WarmStartIndex { index: i, m });
        }
        if w.in_act[i] {
            continue;
        }
        w.set_normal(n, pb, i);
        w.compute_d(n);
        if w.independent(n, q, dep_tol) {
            w.add(n, &mut q, i, 0.0);
            w.in_act[i] = true;
        }
    }
    w.primal_dual(n, pb, q);
    let mut iterations = 0;
    while q > q_eq {
        let mut worst = None;
        let mut worst_u = 0.0;
        for jj in q_eq..q {
            if w.u[jj] < worst_u {
                worst_u = w.u[jj];
                worst = Some(jj);
            }
        }
        let Some(l) = worst else { break };
        w.in_act[w.act[l]] = false;
        w.drop_row(n, &mut q, l);
        w.primal_dual(n, pb, q);
        iterations += 1;
    }

    loop {
        // Most violated row, by distance to its hyperplane.
        let mut best = None;
        let mut best_score = 0.0;
        for i in 0..m {
            if w.in_act[i] {
                continue;
            }
            let row = &pb.g[i * n..(i + 1) * n];
            let resid = dot(row, &w.z[..n]) - pb.h[i];
            if resid <= 0.0 {
                continue;
            }
            // The magnitude only for rows that are violated at all.
            let (_, mut scale) = residual(row, pb.h[i], &w.z[..n], &w.zhat[..n]);
            let mut test = resid;
            if !scale.is_finite() {
                // The same test on the row's terms scaled by 2^-4 (it is homogeneous).
                (test, scale) = residual_scaled(row, pb.h[i], &w.z[..n], &w.zhat[..n], 0.0625);
            }
            if test > settings.feasibility_tol * scale {
                // Distance to the hyperplane.
                let score = if w.norms[i] > 0.0 {
                    resid / w.norms[i]
                } else {
                    f64::INFINITY
                };
                if score > best_score {
                    best_score = score;
                    best = Some(i);
                }
            }
        }
        let Some(p) = best else { break };
        let mut u_plus = 0.0;
        loop {
            iterations += 1;
            if iterations > cap {
                return Err(QpError::IterationLimit(cap));
            }
            w.set_normal(n, pb, p);
            w.compute_d(n);
            let dependent = !w.independent(n, q, dep_tol);
            w.step_and_dual(n, q, dependent);
            let rv_max = w.rv[..q].iter().fold(0.0_f64, |a, v| a.max(v.abs()));
            let mut t1 = f64::INFINITY;
            let mut l = 0;
            for jj in 0..q {
                if w.act[jj] < m && w.rv[jj] > dep_tol * rv_max {
                    let ratio = w.u[jj].max(0.0) / w.rv[jj];
                    if ratio < t1 {
                        t1 = ratio;
                        l = jj;
                    }
                }
            }
            let t2 = if dependent {
                f64::INFINITY
            } else {
                let resid = dot(&pb.g[p * n..(p + 1) * n], &w.z[..n]) - pb.h[p];
                if !resid.is_finite() {
                    // The violation itself overflows (a feasible problem whose iterate is
                    // near 1e308): no step length can be computed, and calling the problem
                    // infeasible would be wrong.
                    return Err(QpError::Range {
                        name: "G z - h of the violated row",
                        index: p,
                        value: resid,
                    });
                }
                (resid / dot(&w.step[..n], &w.np[..n])).max(0.0)
            };
            if t1 == f64::INFINITY && t2 == f64::INFINITY {
                w.in_act[..m].fill(false);
                w.in_act[p] = true;
                for jj in 0..q {
                    if w.act[jj] < m && w.rv[jj] < -dep_tol * rv_max {
                        w.in_act[w.act[jj]] = true;
                    }
                }
                return Err(QpError::Infeasible(Infeasibility::Inequality(p)));
            }
            let t = t1.min(t2);
            if t2 < f64::INFINITY {
                for (zi, si) in w.z[..n].iter_mut().zip(&w.step[..n]) {
                    *zi += t * si;
                }
            }
            for jj in 0..q {
                w.u[jj] -= t * w.rv[jj];
            }
            u_plus += t;
            if t2 <= t1 {
                w.add(n, &mut q, p, u_plus);
                w.in_act[p] = true;
                break;
            }
            w.u[l] = 0.0;
            w.in_act[w.act[l]] = false;
            w.drop_row(n, &mut q, l);
        }
    }
    w.primal_dual(n, pb, q);
    if !(w.z[..n].iter().all(|v| v.is_finite()) && w.u[..q].iter().all(|v| v.is_finite())) {
        return Err(QpError::Numerical(
            "the active-set solution overflowed (beyond the range of f64: the data are too large, or P too small against q)",
        ));
    }
    Ok(Outcome { q, iterations })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The largest `n` with a size-specialised arm in [`solve`].
    const MAX_FIXED_N: usize = 12;

    /// Owned buffers of one [`Work`].
    struct Buffers {
        f: Vec<Vec<f64>>,
        act: Vec<usize>,
        in_act: Vec<bool>,
    }

    impl Buffers {
        fn new(n: usize, m: usize) -> Self {
            let mut f = vec![vec![0.0; n * n]; 3];
            f.extend((0..7).map(|_| vec![0.0; n]));
            f.push(vec![0.0; m]);
            Self {
                f,
                act: vec![0; n],
                in_act: vec![false; m],
            }
        }

        fn work(&mut self) -> Work<'_> {
            let [l, j, r, z, d, step, rv, u, np, zhat, norms] = &mut self.f[..] else {
                unreachable!("eleven buffers")
            };
            Work {
                l,
                j,
                r,
                z,
                d,
                step,
                rv,
                u,
                np,
                act: &mut self.act,
                norms,
                in_act: &mut self.in_act,
                zhat,
            }
        }
    }

    /// A deterministic pseudo-random number in `[-1, 1)` (splitmix64).
    fn draw(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut x = *state;
        x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        x ^= x >> 31;
        (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    /// Every size-specialised copy runs exactly the operations of the general loop: the
    /// same solution, multipliers, working set and iteration count, bit for bit (or the
    /// same error), on random problems with inequalities, equalities, warm starts and
    /// infeasible ones, for every `n` up to one past [`MAX_FIXED_N`].
    #[test]
    fn size_specialised_copies_equal_the_general_loop_bitwise() {
        let settings = Settings::default();
        let mut state = 7;
        let mut outcomes = [0usize; 3];
        for n in 1..=MAX_FIXED_N + 1 {
            for trial in 0..24 {
                let m = 1 + trial % (2 * n + 1);
                let n_eq = if trial % 3 == 0 { (trial / 3) % n } else { 0 };
                let mut p = vec![0.0; n * n];
                let b: Vec<f64> = (0..n * n).map(|_| draw(&mut state)).collect();
                for i in 0..n {
                    for j in 0..n {
                        p[i * n + j] = (0..n).map(|k| b[i * n + k] * b[j * n + k]).sum();
                    }
                    p[i * n + i] += 0.1;
                }
                let mut v = |len: usize, s: f64| -> Vec<f64> {
                    (0..len).map(|_| s * draw(&mut state)).collect()
                };
                let c = v(n, 3.0);
                let g = v(m * n, 1.0);
                // Mostly feasible (h > 0 at z = 0); every fourth trial may be infeasible.
                let shift = if trial % 4 == 3 { -1.5 } else { 0.2 };
                let h: Vec<f64> = v(m, 1.0).iter().map(|x| x.abs() + shift).collect();
                let a = v(n_eq * n, 1.0);
                let beq = v(n_eq, 0.1);
                let warm: Vec<usize> = (0..m).filter(|i| (i + trial) % 3 == 0).collect();
                let pb = Problem {
                    n,
                    m,
                    n_eq,
                    p: &p,
                    c: &c,
                    g: &g,
                    h: &h,
                    a: &a,
                    b: &beq,
                };
                let warm = if trial % 2 == 0 { &warm[..] } else { &[] };
                let (mut fixed, mut general) = (Buffers::new(n, m), Buffers::new(n, m));
                let got = solve(&pb, &mut fixed.work(), warm, &settings);
                let want = solve_impl(n, &pb, &mut general.work(), warm, &settings);
                let ctx = format!("n {n}, m {m}, n_eq {n_eq}, trial {trial}");
                match (got, want) {
                    (Ok(x), Ok(y)) => {
                        assert_eq!((x.q, x.iterations), (y.q, y.iterations), "{ctx}");
                        let bits = |b: &Buffers, k: usize, len: usize| -> Vec<u64> {
                            b.f[k][..len].iter().map(|v| v.to_bits()).collect()
                        };
                        assert_eq!(bits(&fixed, 3, n), bits(&general, 3, n), "z, {ctx}");
                        assert_eq!(bits(&fixed, 7, x.q), bits(&general, 7, y.q), "u, {ctx}");
                        assert_eq!(fixed.act[..x.q], general.act[..y.q], "{ctx}");
                        outcomes[usize::from(x.q > n_eq)] += 1;
                    }
                    (Err(x), Err(y)) => {
                        assert_eq!(x, y, "{ctx}");
                        assert_eq!(fixed.in_act, general.in_act, "certificate, {ctx}");
                        outcomes[2] += 1;
                    }
                    (x, y) => panic!("{ctx}: {x:?} against {y:?}"),
                }
            }
        }
        // The draw covers unconstrained optima, binding rows and infeasible problems.
        assert!(outcomes.iter().all(|&k| k >= 10), "{outcomes:?}");
    }
}
