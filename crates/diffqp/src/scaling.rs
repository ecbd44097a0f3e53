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
//! the largest and smallest diagonal entry of `P` near 1. Data that is already of ordinary
//! magnitude is left as it is: a row whose magnitude is in `[2^-BAND, 2^BAND)` keeps
//! `c_i = 1`, and `sigma = 1` when that geometric mean is in the same band ([`BAND`] = 4).
//! When every factor is 1 the solver reads the caller's data without copying it. The scaled QP has the same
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
pub(crate) fn normaliser(x: f64) -> f64 {
    if x > 0.0 {
        pow2(-exponent(x).clamp(-1022, 1023))
    } else {
        1.0
    }
}

/// The factor of one row `c z <= rhs`: normalises `max_j |c_j|`, or `|rhs|` for a zero row.
pub(crate) fn row_normaliser(row: &[f64], rhs: f64) -> f64 {
    let big = row.iter().fold(0.0_f64, |s, v| s.max(v.abs()));
    normaliser(if big > 0.0 { big } else { rhs.abs() })
}

/// Half-width, in binary orders of magnitude, of the band of magnitudes `[2^-BAND, 2^BAND)`
/// that the dense solver's equilibration leaves unscaled.
pub(crate) const BAND: i32 = 4;

/// The dense solver's factor for a row of magnitude `x >= 0`: 1 inside the band (and for
/// `x = 0`), [`normaliser`] outside it.
pub(crate) fn banded_normaliser(x: f64) -> f64 {
    if x > 0.0 && !(-BAND..BAND).contains(&exponent(x)) {
        normaliser(x)
    } else {
        1.0
    }
}

/// The objective factor `sigma`: a power of two bringing the geometric mean of the largest
/// and smallest positive diagonal entry of `P` near 1, limited so that neither leaves the
/// normal range; 1 when that mean is already in the band. 1 if some diagonal entry is not
/// positive (the Cholesky factorisation reports it).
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
    if (-BAND..BAND).contains(&mid) {
        return 1.0;
    }
    // Keep sigma * hi <= 2^1000 and sigma * lo >= 2^-1000 when the spread allows it.
    let k = (-mid).clamp(-1000 - e_lo, 1000 - e_hi).clamp(-1022, 1022);
    pow2(k)
}

/// Reusable buffers holding the equilibrated copy of a [`DenseQp`] (empty when every factor
/// is 1: [`Scaled::data`] then returns the caller's data).
#[derive(Debug, Clone, Default)]
pub(crate) struct Scaled {
    pub sigma: f64,
    /// Every factor is 1 and nothing was copied.
    pub identity: bool,
    p: Vec<f64>,
    q: Vec<f64>,
    g: Vec<f64>,
    h: Vec<f64>,
    a: Vec<f64>,
    b: Vec<f64>,
    /// `c_i` of the inequality rows, then `e_k` of the equality rows.
    pub row_scale: Vec<f64>,
}

/// The equilibrated QP data, borrowed from [`Scaled`] or, without scaling, from the QP.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Data<'s> {
    pub p: &'s [f64],
    pub q: &'s [f64],
    pub g: &'s [f64],
    pub h: &'s [f64],
    pub a: &'s [f64],
    pub b: &'s [f64],
}

/// The factors of the rows `rows` (`k x n`) with right-hand sides `rhs` into `factors`;
/// whether every factor is 1.
fn row_factors(n: usize, rows: &[f64], rhs: &[f64], factors: &mut [f64]) -> bool {
    let mut identity = true;
    for (i, (&r, f)) in rhs.iter().zip(factors.iter_mut()).enumerate() {
        // The data is finite (checked by `DenseQp`), so a plain comparison is `max`.
        let mut big = 0.0_f64;
        for v in &rows[i * n..(i + 1) * n] {
            let a = v.abs();
            if a > big {
                big = a;
            }
        }
        let c = banded_normaliser(if big > 0.0 { big } else { r.abs() });
        identity &= c == 1.0;
        *f = c;
    }
    identity
}

/// Copy `rows` (`k x n`) and `rhs` scaled by `factors` into the sized buffers.
fn scale_rows(
    n: usize,
    rows: &[f64],
    rhs: &[f64],
    factors: &[f64],
    out_rows: &mut [f64],
    out_rhs: &mut [f64],
    name: &'static str,
) -> Result<()> {
    for (i, (&r, &c)) in rhs.iter().zip(factors).enumerate() {
        let row = &rows[i * n..(i + 1) * n];
        for (o, v) in out_rows[i * n..(i + 1) * n].iter_mut().zip(row) {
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
    }
    Ok(())
}

/// Resize without shrinking capacity (no allocation once the buffer is large enough).
fn fit(v: &mut Vec<f64>, len: usize) {
    v.resize(len, 0.0);
}

impl Scaled {
    /// Compute the factors for `qp` and, unless every one is 1, fill the buffers with the
    /// scaled copy (no allocation once they are large enough).
    ///
    /// # Errors
    /// [`QpError::Range`] if a scaled right-hand side or `q` overflows (a row whose
    /// right-hand side is beyond `2^1023` times its largest coefficient, or `q` beyond the
    /// range of `P`).
    pub fn fill(&mut self, qp: &DenseQp<'_>) -> Result<()> {
        let (n, m, n_eq) = (qp.n(), qp.m(), qp.n_eq());
        self.sigma = objective_normaliser(n, qp.p());
        let sigma = self.sigma;
        fit(&mut self.row_scale, m + n_eq);
        let (ineq, eq) = self.row_scale.split_at_mut(m);
        let rows_identity = row_factors(n, qp.g(), qp.h(), ineq);
        let eq_identity = row_factors(n, qp.a(), qp.b(), eq);
        self.identity = sigma == 1.0 && rows_identity && eq_identity;
        if self.identity {
            return Ok(());
        }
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
        let (ineq, eq) = self.row_scale.split_at(m);
        scale_rows(
            n,
            qp.g(),
            qp.h(),
            ineq,
            &mut self.g,
            &mut self.h,
            "h / max |G_i|",
        )?;
        scale_rows(
            n,
            qp.a(),
            qp.b(),
            eq,
            &mut self.a,
            &mut self.b,
            "b / max |A_k|",
        )?;
        Ok(())
    }

    /// The equilibrated data of `qp`, which must be the QP of the last [`Scaled::fill`].
    pub fn data<'s>(&'s self, qp: &'s DenseQp<'_>) -> Data<'s> {
        if self.identity {
            Data {
                p: qp.p(),
                q: qp.q(),
                g: qp.g(),
                h: qp.h(),
                a: qp.a(),
                b: qp.b(),
            }
        } else {
            Data {
                p: &self.p,
                q: &self.q,
                g: &self.g,
                h: &self.h,
                a: &self.a,
                b: &self.b,
            }
        }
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
    fn the_band_is_left_unscaled() {
        assert_eq!(banded_normaliser(0.75), 1.0);
        assert_eq!(banded_normaliser(1.0 / 16.0), 1.0);
        assert_eq!(banded_normaliser(15.99), 1.0);
        assert_eq!(banded_normaliser(16.0), 1.0 / 16.0);
        assert_eq!(banded_normaliser(1.0 / 17.0), 32.0);
        assert_eq!(banded_normaliser(0.0), 1.0);
        assert_eq!(banded_normaliser(1e300), normaliser(1e300));
        // The objective: geometric mean of the diagonal's extremes in the band.
        assert_eq!(objective_normaliser(2, &[0.1, 0.0, 0.0, 10.0]), 1.0);
        assert_eq!(objective_normaliser(1, &[15.0]), 1.0);
        assert_eq!(objective_normaliser(1, &[16.0]), 1.0 / 16.0);
        assert_eq!(objective_normaliser(1, &[1.0 / 17.0]), 32.0);
    }

    #[test]
    fn data_in_the_band_is_read_in_place_and_other_data_is_scaled() {
        let (p, q) = ([2.0, 0.5, 0.5, 3.0], [1.0, -1.0]);
        let (g, h) = ([0.5, -0.25, 4.0, 1.0], [1.0, 2.0]);
        let qp = DenseQp::new(&p, &q, &g, &h).unwrap();
        let mut s = Scaled::default();
        s.fill(&qp).unwrap();
        assert!(s.identity);
        assert_eq!((s.sigma, s.row_scale.as_slice()), (1.0, &[1.0, 1.0][..]));
        let d = s.data(&qp);
        assert!(std::ptr::eq(d.g, qp.g()) && std::ptr::eq(d.p, qp.p()));
        assert!(s.g.is_empty(), "nothing copied");
        // One row far outside the band: every buffer is a scaled copy.
        let g2 = [0.5, -0.25, 4e10, 1e10];
        let h2 = [1.0, 2e10];
        let qp2 = DenseQp::new(&p, &q, &g2, &h2).unwrap();
        s.fill(&qp2).unwrap();
        assert!(!s.identity);
        let c = normaliser(4e10);
        assert_eq!(s.row_scale, [1.0, c]);
        let d = s.data(&qp2);
        assert_eq!(d.g, [0.5, -0.25, 4e10 * c, 1e10 * c]);
        assert_eq!(d.h, [1.0, 2e10 * c]);
        assert_eq!((d.p, d.q), (&p[..], &q[..]));
        // And back: the same solver's buffers are not read for data in the band.
        s.fill(&qp).unwrap();
        assert!(s.identity && std::ptr::eq(s.data(&qp).h, qp.h()));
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
