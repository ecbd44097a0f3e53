//! Small dense kernels on preallocated row-major buffers: Cholesky `P = L L^T`, triangular
//! solves and the inverse of a triangular factor.
//!
//! These replace faer's high-level calls in the per-step path (about 0.25 us of fixed
//! overhead per faer call, more than a whole ECBF-QP here).

use crate::error::{QpError, Result};

/// Ill-conditioning threshold of [`cholesky`] on the relative pivot `s_i / P_ii`.
pub(crate) const PD_TOL: f64 = 1e-12;

/// Rounding-error bound factor of a Cholesky pivot: the computed `s_i` differs from the
/// exact one by at most about `i eps P_ii` (the subtracted squares sum to at most `P_ii`),
/// so `s_i <= SINGULAR_ULPS n eps P_ii` cannot be told apart from zero.
const SINGULAR_ULPS: f64 = 8.0;

/// Dot product of two equally long slices.
#[inline]
pub(crate) fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

/// `(row . z - rhs, magnitude)` of one constraint row, with the row's magnitude
/// `|rhs| + sum_j |row_j| (|z_j| + |zhat_j|)`: its own terms at `z` and at the
/// unconstrained minimiser `zhat = -P^{-1} q` (the objective's scale), so that a row
/// through the origin at a solution near the origin is measured against the size of the
/// computation that produced `z`, not against the rounding noise of `z` itself.
#[inline]
pub(crate) fn residual(row: &[f64], rhs: f64, z: &[f64], zhat: &[f64]) -> (f64, f64) {
    let mut rz = 0.0;
    let mut magnitude = rhs.abs();
    for ((r, zj), hj) in row.iter().zip(z).zip(zhat) {
        rz += r * zj;
        magnitude += r.abs() * (zj.abs() + hj.abs());
    }
    (rz - rhs, magnitude)
}

/// [`residual`] of the row with `z`, `zhat` and `rhs` scaled by the power of two `s`
/// (exactly, away from subnormals): for a row whose magnitude overflows, a smaller `s`
/// gives the same tests (they are homogeneous in the row's terms) within range.
#[cold]
pub(crate) fn residual_scaled(
    row: &[f64],
    rhs: f64,
    z: &[f64],
    zhat: &[f64],
    s: f64,
) -> (f64, f64) {
    let mut rz = 0.0;
    let mut magnitude = (s * rhs).abs();
    for ((r, zj), hj) in row.iter().zip(z).zip(zhat) {
        rz += r * (s * zj);
        magnitude += r.abs() * ((s * zj).abs() + (s * hj).abs());
    }
    (rz - s * rhs, magnitude)
}

/// Euclidean norm.
#[inline]
pub(crate) fn norm(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}

/// Lower Cholesky factor `L` (row-major `n x n`, upper part zeroed) of the symmetric matrix
/// `p` (only its lower triangle is read).
///
/// The pivot test is that of the Jacobi-scaled matrix `D P D` (`D = diag(P)^{-1/2}`, unit
/// diagonal), whose pivots are `s_i / P_ii`: it is invariant under any positive diagonal
/// scaling of `P`, so `diag(1, 1e13)` is fine. A relative pivot within rounding of zero
/// (or below) means "not positive definite to working precision"
/// ([`QpError::NotPositiveDefinite`]); a positive one at most [`PD_TOL`] means positive
/// definite but too ill-conditioned ([`QpError::IllConditioned`]).
#[inline(always)]
pub(crate) fn cholesky(n: usize, p: &[f64], l: &mut [f64]) -> Result<()> {
    if n == 0 {
        return Ok(());
    }
    let singular = SINGULAR_ULPS * n as f64 * f64::EPSILON;
    // The reciprocal of pivot j is parked in the (otherwise zero) last entry of row j of
    // the upper triangle while later rows need it, so each column costs one division;
    // those entries are zeroed at the end.
    let last = n - 1;
    for i in 0..n {
        for j in 0..=i {
            let s = p[i * n + j] - dot(&l[i * n..i * n + j], &l[j * n..j * n + j]);
            if i == j {
                let diag = p[i * n + i];
                if !(s.is_finite() && diag > 0.0 && s > singular * diag) {
                    return Err(QpError::NotPositiveDefinite { row: i, pivot: s });
                }
                if s <= PD_TOL * diag {
                    return Err(QpError::IllConditioned {
                        row: i,
                        ratio: s / diag,
                    });
                }
                let d = s.sqrt();
                l[i * n + i] = d;
                l[i * n + i + 1..(i + 1) * n].fill(0.0);
                if i < last {
                    l[i * n + last] = 1.0 / d;
                }
            } else {
                l[i * n + j] = s * l[j * n + last];
            }
        }
    }
    for j in 0..last {
        l[j * n + last] = 0.0;
    }
    Ok(())
}

/// Solve `L y = x` in place (`L` lower triangular, row-major).
#[inline]
pub(crate) fn solve_lower(n: usize, l: &[f64], x: &mut [f64]) {
    for i in 0..n {
        let s = x[i] - dot(&l[i * n..i * n + i], &x[..i]);
        x[i] = s / l[i * n + i];
    }
}

/// Solve `L^T y = x` in place (`L` lower triangular, row-major).
#[inline]
pub(crate) fn solve_lower_t(n: usize, l: &[f64], x: &mut [f64]) {
    for i in (0..n).rev() {
        let xi = x[i] / l[i * n + i];
        x[i] = xi;
        for (k, xk) in x[..i].iter_mut().enumerate() {
            *xk -= l[i * n + k] * xi;
        }
    }
}

/// `L^{-1}` (row-major lower triangular, upper part zeroed) of the lower factor `l`.
#[inline(always)]
pub(crate) fn lower_inverse(n: usize, l: &[f64], inv: &mut [f64]) {
    inv[..n * n].fill(0.0);
    for i in 0..n {
        inv[i * n + i] = 1.0 / l[i * n + i];
    }
    for j in 0..n {
        for i in j + 1..n {
            let mut s = 0.0;
            for k in j..i {
                s += l[i * n + k] * inv[k * n + j];
            }
            inv[i * n + j] = -s * inv[i * n + i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_a_hand_checked_system() {
        // P = [[4, 2], [2, 3]] = L L^T with L = [[2, 0], [1, sqrt 2]].
        let p = [4.0, 2.0, 2.0, 3.0];
        let mut l = [0.0; 4];
        cholesky(2, &p, &mut l).unwrap();
        assert_eq!(l[0], 2.0);
        assert_eq!(l[2], 1.0);
        assert!((l[3] - 2f64.sqrt()).abs() < 1e-15);
        // P x = [2, 5]  ->  x = [-0.5, 2].
        let mut x = [2.0, 5.0];
        solve_lower(2, &l, &mut x);
        solve_lower_t(2, &l, &mut x);
        assert!((x[0] + 0.5).abs() < 1e-15 && (x[1] - 2.0).abs() < 1e-15);
        let mut inv = [0.0; 4];
        lower_inverse(2, &l, &mut inv);
        assert!((inv[0] - 0.5).abs() < 1e-15);
        assert!((inv[2] + 0.5 / 2f64.sqrt()).abs() < 1e-15);
        assert!((inv[3] - 1.0 / 2f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn cholesky_rejects_indefinite_and_singular_matrices() {
        let mut l = [0.0; 4];
        assert!(matches!(
            cholesky(2, &[1.0, 2.0, 2.0, 1.0], &mut l),
            Err(QpError::NotPositiveDefinite { row: 1, .. })
        ));
        assert!(matches!(
            cholesky(2, &[1.0, 0.0, 0.0, 0.0], &mut l),
            Err(QpError::NotPositiveDefinite { row: 1, .. })
        ));
        assert!(matches!(
            cholesky(1, &[f64::NAN], &mut l),
            Err(QpError::NotPositiveDefinite { row: 0, .. })
        ));
        // Singular to working precision: the exact pivot is 0.
        assert!(matches!(
            cholesky(2, &[1.0, 1.0, 1.0, 1.0], &mut l),
            Err(QpError::NotPositiveDefinite { row: 1, .. })
        ));
    }

    #[test]
    fn cholesky_tells_ill_conditioning_from_indefiniteness() {
        let mut l = [0.0; 4];
        // Badly scaled but perfectly conditioned after Jacobi scaling.
        cholesky(2, &[1.0, 0.0, 0.0, 1e13], &mut l).unwrap();
        assert_eq!(l[3], 1e13f64.sqrt());
        cholesky(2, &[1e-300, 0.0, 0.0, 1e300], &mut l).unwrap();
        // Positive definite with relative pivot 1e-13 / (1 + 1e-13): ill-conditioned.
        match cholesky(2, &[1.0, 1.0, 1.0, 1.0 + 1e-13], &mut l) {
            Err(QpError::IllConditioned { row: 1, ratio }) => {
                assert!((ratio - 1e-13).abs() < 1e-15, "{ratio}");
            }
            other => panic!("{other:?}"),
        }
        // Relative pivot 1e-11: accepted.
        cholesky(2, &[1.0, 1.0, 1.0, 1.0 + 1e-11], &mut l).unwrap();
    }
}
