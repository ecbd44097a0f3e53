//! The ellipse barrier of DESIGN 2.2 and its Lie derivatives along the chain.
//!
//! `h(y) = (y - c)^T Q (y - c) - 1 - margin`, `Q = R(theta)^T diag(l1, l2) R(theta)`,
//! `R(theta) = [[cos theta, -sin theta], [sin theta, cos theta]]`, from the environment
//! vector `e = [c_x, c_y, l1, l2, theta]` (`l_i = 1 / a_i^2` for the semi-axes `a_i`;
//! `margin = 0` unless set with [`Ellipse::with_margin`]).
//!
//! Leibniz on the quadratic form, `w_0 = y - c`, `w_j = y^(j)`:
//! `h^(k) = sum_{j=0..k} C(k,j) w_j^T Q w_{k-j}` (minus `1 + margin` for `k = 0`),
//! `L_g L_f^{r-1} h = 2 (y - c)^T Q`, `L_f^r h = sum_{j=1..r-1} C(r,j) w_j^T Q w_{r-j}`.
//!
//! Derivatives: `d h^(k) / d w_m = 2 C(k,m) Q w_{k-m}` (`m <= k`), `dh/dc = -dh/dw_0`,
//! `d h^(k) / dQ = sum_j C(k,j) w_j w_{k-j}^T`; with the rows `r_1 = (cos, -sin)`,
//! `r_2 = (sin, cos)` of `R`, `Q = l1 r_1 r_1^T + l2 r_2 r_2^T`, so
//! `dQ/dl_i = r_i r_i^T` and `dQ/dtheta = (l2 - l1)(r_1 r_2^T + r_2 r_1^T)`.
//!
//! Inside a ZOH step the position is a polynomial of degree `r` in `s`, so `h(s)` is a
//! polynomial of degree `2r` whose exact minimum over `[0, dt]` is found by
//! [`crate::polynomial_min`].

use dynamics::IntegratorChain;

use crate::barrier::{Barrier, Lie, StepMin};
use crate::error::{check_finite, check_len, check_order};
use crate::intersample::polynomial_min;
use crate::{Error, MAX_ORDER, POS_DIM, Result};

/// Binomial coefficients `C(n, k)` for `n, k <= MAX_ORDER`.
pub(crate) const BINOM: [[f64; MAX_ORDER + 1]; MAX_ORDER + 1] = {
    let mut t = [[0.0; MAX_ORDER + 1]; MAX_ORDER + 1];
    let mut n = 0;
    while n <= MAX_ORDER {
        t[n][0] = 1.0;
        let mut k = 1;
        while k <= n {
            t[n][k] = t[n - 1][k - 1] + if k < n { t[n - 1][k] } else { 0.0 };
            k += 1;
        }
        n += 1;
    }
    t
};

/// Names of the entries of `e`, for error messages.
const PARAM_NAMES: [&str; 5] = ["cx", "cy", "l1", "l2", "theta"];

type V2 = [f64; 2];

fn dot(a: V2, b: V2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// A validated ellipse obstacle with its barrier `h` of relative degree `r`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipse {
    e: [f64; 5],
    order: usize,
    margin: f64,
    /// `Q` row-major.
    q: [[f64; 2]; 2],
    /// `(cos theta, sin theta)`.
    cs: V2,
}

impl Ellipse {
    /// The ellipse obstacle `e = [c_x, c_y, l1, l2, theta]` as a barrier of relative degree
    /// `order` (`r`, the order of the chain it is used with).
    ///
    /// # Errors
    /// [`Error::NonFiniteParameter`], [`Error::NonPositiveAxis`] (`l1`, `l2`),
    /// [`Error::InvalidOrder`] unless `1 <= order <= MAX_ORDER`.
    ///
    /// # Example
    /// ```
    /// use ecbf::{Barrier, Ellipse};
    /// // Circle of radius 0.5 at the origin, double integrator.
    /// let obs = Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0], 2)?;
    /// // At y = (1, 0) moving with y' = (-1, 0): h = 4 - 1 = 3, h' = 2 w0^T Q w1 = -8.
    /// let lie = obs.lie(&[1.0, 0.0, -1.0, 0.0])?;
    /// assert_eq!(lie.eta(), &[3.0, -8.0]);
    /// assert_eq!(lie.lf_r, 8.0); // 2 y'^T Q y'
    /// assert_eq!(lie.lg, [8.0, 0.0]); // 2 (y - c)^T Q
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn new(e: [f64; 5], order: usize) -> Result<Self> {
        for (index, &value) in e.iter().enumerate() {
            if !value.is_finite() {
                return Err(Error::NonFiniteParameter {
                    index,
                    name: PARAM_NAMES[index],
                    value,
                });
            }
        }
        for (name, value) in [("l1", e[2]), ("l2", e[3])] {
            if value <= 0.0 {
                return Err(Error::NonPositiveAxis { name, value });
            }
        }
        check_order(order)?;
        let (s, c) = e[4].sin_cos();
        let (l1, l2) = (e[2], e[3]);
        let q12 = (l2 - l1) * s * c;
        let q = [
            [l1 * c * c + l2 * s * s, q12],
            [q12, l1 * s * s + l2 * c * c],
        ];
        Ok(Self {
            e,
            order,
            margin: 0.0,
            q,
            cs: [c, s],
        })
    }

    /// [`Ellipse::new`] from a slice of length 5.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] unless `e.len() == 5`, then those of [`Ellipse::new`].
    ///
    /// # Example
    /// ```
    /// let obs = ecbf::Ellipse::from_slice(&[0.1, -0.2, 6.0, 4.0, 0.5], 4)?;
    /// assert_eq!(obs.center(), [0.1, -0.2]);
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn from_slice(e: &[f64], order: usize) -> Result<Self> {
        check_len("e", e, 5)?;
        Self::new([e[0], e[1], e[2], e[3], e[4]], order)
    }

    /// The same obstacle with the barrier `h - margin` (a safety margin for sampled-data
    /// effects, DESIGN 3). All methods, including the intersample minimum, then refer to
    /// `h - margin`; the environment gradient is unchanged.
    ///
    /// # Errors
    /// [`Error::InvalidMargin`] for a negative or non-finite margin.
    ///
    /// # Example
    /// ```
    /// let obs = ecbf::Ellipse::new([0.0, 0.0, 4.0, 4.0, 0.0], 2)?.with_margin(1e-3)?;
    /// assert!((obs.h_at([1.0, 0.0]) - (3.0 - 1e-3)).abs() < 1e-15);
    /// # Ok::<(), ecbf::Error>(())
    /// ```
    pub fn with_margin(self, margin: f64) -> Result<Self> {
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(Error::InvalidMargin { margin });
        }
        Ok(Self { margin, ..self })
    }

    /// The environment vector `e = [c_x, c_y, l1, l2, theta]`.
    pub fn e(&self) -> [f64; 5] {
        self.e
    }

    /// The centre `c`.
    pub fn center(&self) -> [f64; 2] {
        [self.e[0], self.e[1]]
    }

    /// `Q = R(theta)^T diag(l1, l2) R(theta)`, row-major.
    pub fn q(&self) -> [[f64; 2]; 2] {
        self.q
    }

    /// The margin subtracted from `h`.
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// `h(y) = (y - c)^T Q (y - c) - 1 - margin` at the position `y`.
    pub fn h_at(&self, y: [f64; 2]) -> f64 {
        let w = [y[0] - self.e[0], y[1] - self.e[1]];
        dot(w, self.qv(w)) - 1.0 - self.margin
    }

    fn qv(&self, v: V2) -> V2 {
        [
            self.q[0][0] * v[0] + self.q[0][1] * v[1],
            self.q[1][0] * v[0] + self.q[1][1] * v[1],
        ]
    }

    /// `w_m` (with `w_0 = y - c`) and `Q w_m` for `m < r`.
    fn blocks(&self, x: &[f64]) -> ([V2; MAX_ORDER], [V2; MAX_ORDER]) {
        let mut w = [[0.0; 2]; MAX_ORDER];
        let mut qw = [[0.0; 2]; MAX_ORDER];
        for m in 0..self.order {
            w[m] = [x[2 * m], x[2 * m + 1]];
            if m == 0 {
                w[0][0] -= self.e[0];
                w[0][1] -= self.e[1];
            }
            qw[m] = self.qv(w[m]);
        }
        (w, qw)
    }
}

impl Barrier for Ellipse {
    fn order(&self) -> usize {
        self.order
    }

    fn num_params(&self) -> usize {
        5
    }

    fn lie(&self, x: &[f64]) -> Result<Lie> {
        let r = self.order;
        check_len("x", x, POS_DIM * r)?;
        check_finite("x", x)?;
        let (w, qw) = self.blocks(x);
        let mut lie = Lie::zeros(r)?;
        for k in 0..r {
            lie.eta[k] = (0..=k).map(|j| BINOM[k][j] * dot(w[j], qw[k - j])).sum();
        }
        lie.eta[0] -= 1.0 + self.margin;
        lie.lf_r = (1..r).map(|j| BINOM[r][j] * dot(w[j], qw[r - j])).sum();
        lie.lg = [2.0 * qw[0][0], 2.0 * qw[0][1]];
        Ok(lie)
    }

    fn lie_vjp(
        &self,
        x: &[f64],
        lie_bar: &Lie,
        x_bar: &mut [f64],
        e_bar: &mut [f64],
    ) -> Result<()> {
        let r = self.order;
        check_len("x", x, POS_DIM * r)?;
        check_len("x_bar", x_bar, POS_DIM * r)?;
        check_len("e_bar", e_bar, 5)?;
        if lie_bar.order() != r {
            return Err(Error::LengthMismatch {
                name: "lie_bar.eta",
                expected: r,
                got: lie_bar.order(),
            });
        }
        check_finite("x", x)?;
        check_finite("lie_bar.eta", lie_bar.eta())?;
        check_finite("lie_bar.lf_r", &[lie_bar.lf_r])?;
        check_finite("lie_bar.lg", &lie_bar.lg)?;
        let (w, qw) = self.blocks(x);
        let eta_bar = lie_bar.eta();
        let lf_bar = lie_bar.lf_r;
        let lg_bar = lie_bar.lg;

        // Gradient with respect to the blocks w_m.
        for m in 0..r {
            let mut g = [0.0; 2];
            for (k, &eb) in eta_bar.iter().enumerate().skip(m) {
                let s = 2.0 * eb * BINOM[k][m];
                g[0] += s * qw[k - m][0];
                g[1] += s * qw[k - m][1];
            }
            if m >= 1 {
                let s = 2.0 * lf_bar * BINOM[r][m];
                g[0] += s * qw[r - m][0];
                g[1] += s * qw[r - m][1];
            }
            if m == 0 {
                let ql = self.qv(lg_bar);
                g[0] += 2.0 * ql[0];
                g[1] += 2.0 * ql[1];
            }
            x_bar[2 * m] += g[0];
            x_bar[2 * m + 1] += g[1];
            if m == 0 {
                e_bar[0] -= g[0];
                e_bar[1] -= g[1];
            }
        }

        // Gradient with respect to Q (not symmetrised: dQ below is symmetric).
        let mut q_bar = [[0.0; 2]; 2];
        let mut add_outer = |s: f64, a: V2, b: V2| {
            for i in 0..2 {
                for j in 0..2 {
                    q_bar[i][j] += s * a[i] * b[j];
                }
            }
        };
        for (k, &eb) in eta_bar.iter().enumerate() {
            for j in 0..=k {
                add_outer(eb * BINOM[k][j], w[j], w[k - j]);
            }
        }
        for j in 1..r {
            add_outer(lf_bar * BINOM[r][j], w[j], w[r - j]);
        }
        add_outer(2.0, lg_bar, w[0]);

        let [c, s] = self.cs;
        let r1 = [c, -s];
        let r2 = [s, c];
        let quad = |a: V2, b: V2| {
            a[0] * (q_bar[0][0] * b[0] + q_bar[0][1] * b[1])
                + a[1] * (q_bar[1][0] * b[0] + q_bar[1][1] * b[1])
        };
        e_bar[2] += quad(r1, r1);
        e_bar[3] += quad(r2, r2);
        e_bar[4] += (self.e[3] - self.e[2]) * (quad(r1, r2) + quad(r2, r1));
        Ok(())
    }

    fn intersample_min(&self, chain: &IntegratorChain, x: &[f64], u: &[f64]) -> Result<StepMin> {
        let r = self.order;
        if chain.order() != r {
            return Err(Error::OrderMismatch {
                barrier: r,
                chain: chain.order(),
            });
        }
        if chain.dim() != POS_DIM {
            return Err(Error::DimMismatch {
                expected: POS_DIM,
                got: chain.dim(),
            });
        }
        let mut coeffs = [0.0; POS_DIM * (MAX_ORDER + 1)];
        chain.position_poly(x, u, 0, &mut coeffs[..POS_DIM * (r + 1)])?;
        // z(s) = y(s) - c = sum_j z_j s^j.
        let mut z = [[0.0; 2]; MAX_ORDER + 1];
        for (j, zj) in z.iter_mut().enumerate().take(r + 1) {
            *zj = [coeffs[2 * j], coeffs[2 * j + 1]];
        }
        z[0][0] -= self.e[0];
        z[0][1] -= self.e[1];
        let mut qz = [[0.0; 2]; MAX_ORDER + 1];
        for j in 0..=r {
            qz[j] = self.qv(z[j]);
        }
        // h(s) = z(s)^T Q z(s) - 1 - margin, degree 2r.
        let mut hc = [0.0; 2 * MAX_ORDER + 1];
        for j in 0..=r {
            for l in 0..=r {
                hc[j + l] += dot(z[j], qz[l]);
            }
        }
        hc[0] -= 1.0 + self.margin;
        polynomial_min(&hc[..=2 * r], chain.dt())
    }
}
