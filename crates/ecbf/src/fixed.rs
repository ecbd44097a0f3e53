//! Fast paths of the ellipse's Lie derivatives for a compile-time order `R`, for hot loops
//! such as the trainer's rollout (DESIGN 4: per-step work is tiny, so loop overhead and
//! scratch initialisation dominate).
//!
//! [`Ellipse::lie_fixed`] evaluates exactly the formulas of [`Barrier::lie`] (module
//! [`crate::Ellipse`]: `h^(k) = sum_j C(k,j) w_j^T Q w_{k-j}`,
//! `L_f^r h = sum_{j=1..r-1} C(r,j) w_j^T Q w_{r-j}`, `L_g L_f^{r-1} h = 2 (y - c)^T Q`)
//! with the same floating-point operations in the same order, so its result is
//! bit-identical; only the loops over the derivative order are unrolled and the
//! `MAX_ORDER`-sized scratch is gone.
//!
//! [`Ellipse::lie_vjp_x_fixed`] is the state part of [`Barrier::lie_vjp`],
//! `x_bar += d<lie_bar, lie(x)>/dx` with `d h^(k) / d w_m = 2 C(k,m) Q w_{k-m}` and
//! `d (L_g L_f^{r-1} h . lg_bar) / d w_0 = 2 Q lg_bar`, again bit-identical to what
//! `lie_vjp` adds to `x_bar`. It skips the environment gradient (the `dQ/de` outer
//! products are most of `lie_vjp`'s work) and the finiteness checks of its inputs: a
//! non-finite input propagates into `x_bar`, which the caller checks once at the end of
//! its sweep.

use crate::barrier::{Barrier, Lie};
use crate::ellipse::BINOM;
use crate::error::{check_finite, check_len};
use crate::{Ellipse, Error, POS_DIM, Result};

type V2 = [f64; 2];

fn dot(a: V2, b: V2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

impl Ellipse {
    fn check_fixed<const R: usize>(&self) -> Result<()> {
        if R == self.order() {
            Ok(())
        } else {
            Err(Error::FixedOrderMismatch {
                fixed: R,
                order: self.order(),
            })
        }
    }

    fn qv_fixed(q: &[[f64; 2]; 2], v: V2) -> V2 {
        [
            q[0][0] * v[0] + q[0][1] * v[1],
            q[1][0] * v[0] + q[1][1] * v[1],
        ]
    }

    /// `Q w_m` for `m < R` (`w_0 = y - c`).
    fn qw_fixed<const R: usize>(&self, x: &[f64]) -> ([V2; R], [V2; R]) {
        let q = self.q();
        let c = self.center();
        let mut w = [[0.0; 2]; R];
        let mut qw = [[0.0; 2]; R];
        for m in 0..R {
            w[m] = [x[2 * m], x[2 * m + 1]];
            if m == 0 {
                w[0][0] -= c[0];
                w[0][1] -= c[1];
            }
            qw[m] = Self::qv_fixed(&q, w[m]);
        }
        (w, qw)
    }

    /// [`Barrier::lie`] for the compile-time order `R` (which must equal
    /// [`Barrier::order`]): bit-identical result, loops unrolled. Allocation-free.
    ///
    /// # Errors
    /// [`Error::FixedOrderMismatch`] unless `R == self.order()`, and those of
    /// [`Barrier::lie`] ([`Error::LengthMismatch`], [`Error::NonFinite`] in `x`).
    ///
    /// # Example
    /// ```
    /// use ecbf::{Barrier, Ellipse};
    /// let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0], 2)?;
    /// let x = [1.0, 0.0, -1.0, 0.0];
    /// assert_eq!(obs.lie_fixed::<2>(&x)?, obs.lie(&x)?);
    /// assert!(obs.lie_fixed::<3>(&x).is_err());
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn lie_fixed<const R: usize>(&self, x: &[f64]) -> Result<Lie> {
        self.check_fixed::<R>()?;
        check_len("x", x, POS_DIM * R)?;
        // Unrolled test first; `check_finite` only to name the offending entry.
        if !x.iter().all(|v| v.is_finite()) {
            check_finite("x", x)?;
        }
        let (w, qw) = self.qw_fixed::<R>(x);
        let mut lie = Lie::zeros(R)?;
        for k in 0..R {
            lie.eta[k] = (0..=k).map(|j| BINOM[k][j] * dot(w[j], qw[k - j])).sum();
        }
        lie.eta[0] -= 1.0 + self.margin();
        lie.lf_r = (1..R).map(|j| BINOM[R][j] * dot(w[j], qw[R - j])).sum();
        lie.lg = [2.0 * qw[0][0], 2.0 * qw[0][1]];
        Ok(lie)
    }

    /// The state part of [`Barrier::lie_vjp`] for the compile-time order `R`: **adds**
    /// `d<lie_bar, lie(x)>/dx` to `x_bar` (length `n = 2 R`), bit-identical to what
    /// `lie_vjp` adds there; no environment gradient, no finiteness checks (see the module
    /// docs). Allocation-free.
    ///
    /// # Errors
    /// [`Error::FixedOrderMismatch`] unless `R == self.order()`,
    /// [`Error::LengthMismatch`] for `x`, `x_bar` or a `lie_bar` of another order.
    ///
    /// # Example
    /// ```
    /// use ecbf::{Barrier, Ellipse, Lie};
    /// let obs = Ellipse::new([0.1, 0.0, 4.0, 6.0, 0.3], 2)?;
    /// let x = [1.0, 0.2, -1.0, 0.5];
    /// let mut bar = Lie::zeros(2)?;
    /// bar.eta[1] = 1.0; // d(h')/dx
    /// let (mut fast, mut full, mut e_bar) = ([0.0; 4], [0.0; 4], [0.0; 5]);
    /// obs.lie_vjp_x_fixed::<2>(&x, &bar, &mut fast)?;
    /// obs.lie_vjp(&x, &bar, &mut full, &mut e_bar)?;
    /// assert_eq!(fast, full);
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn lie_vjp_x_fixed<const R: usize>(
        &self,
        x: &[f64],
        lie_bar: &Lie,
        x_bar: &mut [f64],
    ) -> Result<()> {
        self.check_fixed::<R>()?;
        check_len("x", x, POS_DIM * R)?;
        check_len("x_bar", x_bar, POS_DIM * R)?;
        if lie_bar.order() != R {
            return Err(Error::LengthMismatch {
                name: "lie_bar.eta",
                expected: R,
                got: lie_bar.order(),
            });
        }
        let (_, qw) = self.qw_fixed::<R>(x);
        let q = self.q();
        let lf_bar = lie_bar.lf_r;
        for m in 0..R {
            let mut g = [0.0; 2];
            for k in m..R {
                let s = 2.0 * lie_bar.eta[k] * BINOM[k][m];
                g[0] += s * qw[k - m][0];
                g[1] += s * qw[k - m][1];
            }
            if m >= 1 {
                let s = 2.0 * lf_bar * BINOM[R][m];
                g[0] += s * qw[R - m][0];
                g[1] += s * qw[R - m][1];
            }
            if m == 0 {
                let ql = Self::qv_fixed(&q, lie_bar.lg);
                g[0] += 2.0 * ql[0];
                g[1] += 2.0 * ql[1];
            }
            x_bar[2 * m] += g[0];
            x_bar[2 * m + 1] += g[1];
        }
        Ok(())
    }
}
