//! Power-of-two equilibration of a dense QP, so that the active-set method works on data
//! of magnitude about 1 whatever the magnitudes of the input.
//!
//! The solvers see
//!
//! ```text
//! P' = sigma P,  q' = sigma q,   G'_i = c_i G_i,  h'_i = c_i h_i,   A'_k = e_k A_k,  b'_k = e_k b_k
//! ```
//!
//! with `c_i = 2^-k` bringing `max_j |G_ij|` into `[1, 2)` (a zero row: `|h_i|`), likewise
//! `e_k` for the equality rows, and `sigma` a power of two bringing the geometric mean of
//! the largest and smallest diagonal entry of `P` near 1. The scaled QP has the same
//! minimiser `z`; its multipliers are `lambda'_i = sigma lambda_i / c_i`,
//! `nu'_k = sigma nu_k / e_k`, and the KKT adjoint `(d_z', d_lam')` of the scaled QP gives
//! `d_z = sigma d_z'`, `d_lam_i = c_i d_lam'_i`. Multiplying by a power of two is exact in
//! binary floating point (barring underflow of entries far below their row's largest), so
//! the scaled QP is the same problem, and squared norms of rows no longer overflow at
//! `1e200` or underflow at `1e-200`.

use crate::dense::DenseQp;
use crate::error::{QpError, Result};

/// `floor(log2 x)` of a finite `x > 0`, including subnormals.
fn exponent(x: f64) -> i32 {
    let bits = x.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i32;
    if biased == 0 {
        let mantissa = bits & ((1u64 << 52) - 1);
        -1074 + (63 - mantissa.leading_zeros() as i32)
    } else {
        biased - 1023
    }
}

/// `2^k` for `-1074 <= k <= 1023` (exact, subnormal below `-1022`).
fn pow2(k: i32) -> f64 {
    if k >= -1022 {
        f64::from_bits(((k + 1023) as u64) << 52)
    } else {
        f64::from_bits(1u64 << (k + 1074))
    }
}

/// The power of two `c` with `c * x` in `[1, 2)` for a finite `x > 0` (clamped so that `c`
/// itself is representable: `2^-1023 <= c <= 2^1022`); 1 for `x = 0`.
#[inline]
pub(crate) fn normaliser(x: f64) -> f64 {
    let biased = (x.to_bits() >> 52) as i64;
    if (2..=2045).contains(&biased) {
        // Normal, positive, exponent e = biased - 1023 in [-1021, 1022]: c = 2^-e, whose
        // biased exponent is 2046 - biased (the general path below gives the same bits).
        f64::from_bits(((2046 - biased) as u64) << 52)
    } else if x > 0.0 {
        pow2(-exponent(x).clamp(-1022, 1023))
    } else {
        1.0
    }
}

/// The factor of one row `c z <= rhs`: normalises `max_j |c_j|`, or `|rhs|` for a zero row.
#[inline]
pub(crate) fn row_normaliser(row: &[f64], rhs: f64) -> f64 {
    let big = row.iter().fold(0.0_f64, |s, v| s.max(v.abs()));
    normaliser(if big > 0.0 { big } else { rhs.abs() })
}

/// The objective factor `sigma`: a power of two bringing the geometric mean of the largest
/// and smallest positive diagonal entry of `P` near 1, limited so that neither leaves the
/// normal range. 1 if some diagonal entry is not positive (the Cholesky factorisation
/// reports it).
pub(crate) fn objective_normaliser(n: usize, p: &[f64]) -> f64 {
    let mut lo = f64::INFINITY;
    let mut hi = 0.0_f64;
    for i in 0..n {
        let v = p[i * n + i];
        if v.is_nan() || v <= 0.0 {
            return 1.0;
        }
        lo = lo.min(v);
        hi = hi.max(v);
    }
    let (e_lo, e_hi) = (exponent(lo), exponent(hi));
    let mid = (e_lo + e_hi).div_euclid(2);
    // Keep sigma * hi <= 2^1000 and sigma * lo >= 2^-1000 when the spread allows it.
    let k = (-mid).clamp(-1000 - e_lo, 1000 - e_hi).clamp(-1022, 1022);
    pow2(k)
}

/// Reusable buffers holding the equilibrated copy of a [`DenseQp`].
#[derive(Debug, Clone, Default)]
pub(crate) struct Scaled {
    pub sigma: f64,
    pub p: Vec<f64>,
    pub q: Vec<f64>,
    pub g: Vec<f64>,
    pub h: Vec<f64>,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    /// `c_i` of the inequality rows, then `e_k` of the equality rows.
    pub row_scale: Vec<f64>,
}

/// Copy `rows` (`k x n`) and `rhs` scaled row by row into the sized buffers, recording
/// the factors.
fn scale_rows(
    n: usize,
    rows: &[f64],
    rhs: &[f64],
    out_rows: &mut [f64],
    out_rhs: &mut [f64],
    factors: &mut [f64],
    name: &'static str,
) -> Result<()> {
    if n == 0 {
        // Not reached: a `DenseQp` has at least one variable.
        return Ok(());
    }
    let rows = rows.chunks_exact(n).zip(out_rows.chunks_exact_mut(n));
    for (i, ((&r, (row, out_row)), factor)) in rhs.iter().zip(rows).zip(factors).enumerate() {
        let c = row_normaliser(row, r);
        for (o, v) in out_row.iter_mut().zip(row) {
            *o = v * c;
        }
        let scaled = r * c;
        if !scaled.is_finite() {
            return Err(QpError::Range {
                name,
                index: i,
                value: scaled,
            });
        }
        out_rhs[i] = scaled;
        *factor = c;
    }
    Ok(())
}

/// Resize without shrinking capacity (no allocation once the buffer is large enough).
fn fit(v: &mut Vec<f64>, len: usize) {
    v.resize(len, 0.0);
}

impl Scaled {
    /// Fill the buffers from `qp` (no allocation once they are large enough).
    ///
    /// # Errors
    /// [`QpError::Range`] if a scaled right-hand side or `q` overflows (a row whose
    /// right-hand side is beyond `2^1023` times its largest coefficient, or `q` beyond the
    /// range of `P`).
    pub fn fill(&mut self, qp: &DenseQp<'_>) -> Result<()> {
        let (n, m, n_eq) = (qp.n(), qp.m(), qp.n_eq());
        self.sigma = objective_normaliser(n, qp.p());
        let sigma = self.sigma;
        fit(&mut self.p, n * n);
        for (o, v) in self.p.iter_mut().zip(qp.p()) {
            *o = v * sigma;
        }
        fit(&mut self.q, n);
        for (i, (o, v)) in self.q.iter_mut().zip(qp.q()).enumerate() {
            *o = v * sigma;
            if !o.is_finite() {
                return Err(QpError::Range {
                    name: "sigma q",
                    index: i,
                    value: *o,
                });
            }
        }
        fit(&mut self.g, m * n);
        fit(&mut self.h, m);
        fit(&mut self.a, n_eq * n);
        fit(&mut self.b, n_eq);
        fit(&mut self.row_scale, m + n_eq);
        let (ineq, eq) = self.row_scale.split_at_mut(m);
        scale_rows(
            n,
            qp.g(),
            qp.h(),
            &mut self.g,
            &mut self.h,
            ineq,
            "h / max |G_i|",
        )?;
        scale_rows(
            n,
            qp.a(),
            qp.b(),
            &mut self.a,
            &mut self.b,
            eq,
            "b / max |A_k|",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn powers_of_two_are_exact_over_the_whole_range() {
        for x in [
            1.0,
            1.5,
            3.0,
            1e-300,
            1e300,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            1e-310,
        ] {
            let c = normaliser(x);
            let y = c * x;
            if x >= f64::MIN_POSITIVE {
                assert!((1.0..2.0).contains(&y), "{x}: {y}");
            } else {
                // Subnormals: c is capped at 2^1022, so c x stays below 1.
                assert!(y > 0.0 && y < 1.0, "{x}: {y}");
            }
            assert_eq!(y / c, x, "{x} is recovered exactly");
        }
        assert_eq!(exponent(1.0), 0);
        assert_eq!(exponent(0.75), -1);
        assert_eq!(exponent(5e-324), -1074);
        assert_eq!(pow2(-1074), 5e-324);
        assert_eq!(pow2(1023), 2f64.powi(1023));
        assert_eq!(normaliser(0.0), 1.0);
        assert_eq!(row_normaliser(&[0.0, -3.0], 100.0), 0.5);
        assert_eq!(row_normaliser(&[0.0, 0.0], 100.0), 1.0 / 64.0);
    }

    #[test]
    fn the_normal_fast_path_agrees_with_the_general_one() {
        // Every exponent, the smallest and largest mantissa and one in between.
        for biased in 0..2047u64 {
            for mantissa in [0, 1, 0x8_0000_0000_0000, (1u64 << 52) - 1] {
                let x = f64::from_bits((biased << 52) | mantissa);
                if x == 0.0 {
                    continue;
                }
                let general = pow2(-exponent(x).clamp(-1022, 1023));
                assert_eq!(normaliser(x).to_bits(), general.to_bits(), "{x:e}");
            }
        }
        for x in [0.0, -0.0, -1.0, f64::NAN] {
            assert_eq!(normaliser(x), 1.0, "{x}");
        }
    }

    #[test]
    fn objective_factor_centres_the_diagonal() {
        let one = objective_normaliser(1, &[1e300]) * 1e300;
        assert!((1.0..2.0).contains(&one), "{one}");
        let s = objective_normaliser(2, &[1e-300, 0.0, 0.0, 1e300]);
        assert!([0.5, 1.0, 2.0].contains(&s), "{s}");
        assert_eq!(objective_normaliser(2, &[1.0, 0.0, 0.0, -1.0]), 1.0);
    }
}
