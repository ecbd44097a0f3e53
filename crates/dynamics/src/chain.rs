//! The chain of integrators of order `r` in `d` spatial dimensions and its exact
//! zero-order-hold discretisation (the paper's double and quadruple integrators are `d = 2`,
//! `r = 2` and `r = 4`; `d = 3` gives the spatial ones).
//!
//! State in block order `x = [y, y', ..., y^(r-1)]`, each block `d` long, input `u = y^(r)`:
//! `x' = A x + B u`, `A` shifts the blocks up, `B = [0; ...; 0; I_d]`. The type is
//! `IntegratorChain<N, D>` with `N = r d` states and `D = d` inputs, so the order is
//! `r = N / D`.
//!
//! With the input held over a step of length `dt` the flow is exact:
//! `x_{t+1} = Phi x_t + Gamma u_t`, `Phi = exp(A dt)` with block `(i, j) = dt^(j-i)/(j-i)! I`
//! for `j >= i`, and `Gamma` block `i = dt^(r-i)/(r-i)! I`. Inside the step the position is
//! the polynomial `y(s) = sum_{k=0}^{r-1} y^(k) s^k/k! + u s^r/r!`, `s in [0, dt]`.
//!
//! [`System::step`] and [`System::step_vjp`] use this block/scalar structure directly
//! (`O(r^2 d)` flops, no allocation, loops unrolled for the compile-time `N` and `D`).

use crate::ad::Scalar;
use crate::system::{MAX_POSITION_DIM, PositionKinematics, System};
use crate::{Error, MAX_ORDER, Result};

/// A chain of integrators with `N = r d` states and `D = d` inputs, discretised with a
/// zero-order hold of period `dt`.
#[derive(Debug, Clone, PartialEq)]
pub struct IntegratorChain<const N: usize, const D: usize> {
    dt: f64,
    /// `coef[k] = dt^k / k!` for `k = 0..=r`: the scalar entries of `Phi` and `Gamma`.
    coef: [f64; MAX_ORDER + 1],
}

/// The planar double integrator, `x = [px, py, vx, vy]`.
pub type DoubleIntegrator2D = IntegratorChain<4, 2>;
/// The spatial double integrator, `x = [px, py, pz, vx, vy, vz]`.
pub type DoubleIntegrator3D = IntegratorChain<6, 3>;
/// The planar quadruple integrator, `x = [y, y', y'', y''']`, `y in R^2`.
pub type QuadrupleIntegrator2D = IntegratorChain<8, 2>;

impl<const N: usize, const D: usize> IntegratorChain<N, D> {
    /// The chain with `N` states and `D` inputs (order `N / D`) and ZOH period `dt`.
    ///
    /// # Errors
    /// [`Error::ChainShape`] unless `D >= 1`, `N` is a positive multiple of `D` and the
    /// order is at most [`MAX_ORDER`]; [`Error::InvalidDt`] for `dt <= 0` or a
    /// non-finite `dt`.
    ///
    /// # Example
    /// ```
    /// use dynamics::{DoubleIntegrator2D, System};
    /// let di = DoubleIntegrator2D::new(0.1)?;
    /// let x_next = di.step(&[0.0, 0.0, 1.0, 0.0], &[2.0, 0.0]);
    /// // px = v dt + u dt^2 / 2
    /// assert!((x_next[0] - (0.1 + 2.0 * 0.01 / 2.0)).abs() < 1e-15);
    /// assert!((x_next[2] - (1.0 + 2.0 * 0.1)).abs() < 1e-15);
    /// # Ok::<(), dynamics::Error>(())
    /// ```
    pub fn new(dt: f64) -> Result<Self> {
        if D == 0 || N == 0 || !N.is_multiple_of(D) || N / D > MAX_ORDER {
            return Err(Error::ChainShape {
                states: N,
                inputs: D,
                max_order: MAX_ORDER,
            });
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::InvalidDt { dt });
        }
        let mut coef = [0.0; MAX_ORDER + 1];
        let mut c = 1.0;
        for (k, ck) in coef.iter_mut().enumerate() {
            *ck = c;
            c *= dt / (k + 1) as f64;
        }
        Ok(Self { dt, coef })
    }

    /// Order `r = N / D` (the input is the `r`-th derivative of the position).
    #[inline]
    pub const fn order(&self) -> usize {
        N / D
    }

    /// Spatial dimension `d = D`.
    #[inline]
    pub const fn dim(&self) -> usize {
        D
    }

    /// `dt^k / k!` for `k = 0..=r` (the scalar entries of `Phi` and `Gamma`).
    #[inline]
    pub fn coefficients(&self) -> &[f64] {
        &self.coef[..=N / D]
    }

    /// Monomial coefficients of the `deriv`-th derivative of the position inside one step
    /// under the held input: `y^(deriv)(s) = sum_j coeffs[j] s^j` with
    /// `coeffs[j] = w_{deriv + j} / j!` (`w_k = y^(k)` from `x` for `k < r`, `w_r = u`);
    /// entries above degree `r - deriv` are zero.
    ///
    /// # Errors
    /// [`Error::DerivativeOrder`] for `deriv > r`.
    pub fn position_poly(
        &self,
        x: &[f64; N],
        u: &[f64; D],
        deriv: usize,
    ) -> Result<[[f64; D]; MAX_ORDER + 1]> {
        let r = N / D;
        if deriv > r {
            return Err(Error::DerivativeOrder { deriv, order: r });
        }
        let mut coeffs = [[0.0; D]; MAX_ORDER + 1];
        let mut inv_fact = 1.0;
        for (j, cj) in coeffs.iter_mut().enumerate().take(r - deriv + 1) {
            let k = deriv + j;
            for (a, c) in cj.iter_mut().enumerate() {
                let w = if k < r { x[k * D + a] } else { u[a] };
                *c = w * inv_fact;
            }
            inv_fact /= (j + 1) as f64;
        }
        Ok(coeffs)
    }

    /// The continuous-time drift matrix `A` (`N x N`, row-major; shifts the blocks up).
    pub fn a_matrix(&self) -> Vec<f64> {
        let mut a = vec![0.0; N * N];
        for row in 0..N - D {
            a[row * N + row + D] = 1.0;
        }
        a
    }

    /// The continuous-time input matrix `B = [0; ...; 0; I_d]` (`N x D`, row-major).
    pub fn b_matrix(&self) -> Vec<f64> {
        let mut b = vec![0.0; N * D];
        for col in 0..D {
            b[(N - D + col) * D + col] = 1.0;
        }
        b
    }

    /// The transition matrix `Phi = exp(A dt)` (`N x N`, row-major).
    pub fn phi_matrix(&self) -> Vec<f64> {
        let mut phi = vec![0.0; N * N];
        for row in 0..N {
            let (i, a) = (row / D, row % D);
            for j in i..N / D {
                phi[row * N + j * D + a] = self.coef[j - i];
            }
        }
        phi
    }

    /// The input matrix of the step, `Gamma` (`N x D`, row-major).
    pub fn gamma_matrix(&self) -> Vec<f64> {
        let r = N / D;
        let mut gamma = vec![0.0; N * D];
        for row in 0..N {
            let (i, a) = (row / D, row % D);
            gamma[row * D + a] = self.coef[r - i];
        }
        gamma
    }
}

impl<const N: usize, const D: usize> System<N, D> for IntegratorChain<N, D> {
    /// `f(x) = A x`: block `i` of the output is block `i + 1` of `x`, the last block is zero.
    #[inline]
    fn drift<S: Scalar>(&self, x: &[S; N]) -> [S; N] {
        std::array::from_fn(|i| if i + D < N { x[i + D] } else { S::zero() })
    }

    /// `g(x) = B`.
    #[inline]
    fn input_matrix<S: Scalar>(&self, _x: &[S; N]) -> [[S; D]; N] {
        std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                if i + D >= N && i - (N - D) == j {
                    S::one()
                } else {
                    S::zero()
                }
            })
        })
    }

    #[inline]
    fn dt(&self) -> f64 {
        self.dt
    }

    #[inline]
    fn position_dim(&self) -> usize {
        D
    }

    #[inline]
    fn chain_order(&self) -> Option<usize> {
        Some(N / D)
    }

    /// Order 2 only (`x = [y, y']`): `p' = y'`, `p'' = u` (`a_0 = 0`, `B = I`).
    #[inline]
    fn position_kinematics<S: Scalar>(&self, x: &[S; N]) -> Option<PositionKinematics<S, D>> {
        if D > MAX_POSITION_DIM || N != 2 * D {
            return None;
        }
        let o = S::zero();
        Some(PositionKinematics {
            velocity: std::array::from_fn(|i| if i < D { x[D + i] } else { o }),
            drift: [o; MAX_POSITION_DIM],
            input: std::array::from_fn(|i| {
                std::array::from_fn(|j| if i == j { S::one() } else { o })
            }),
        })
    }

    /// The exact step `Phi x + Gamma u`.
    #[inline]
    fn step(&self, x: &[f64; N], u: &[f64; D]) -> [f64; N] {
        let r = N / D;
        let c = &self.coef;
        let mut out = [0.0; N];
        for i in 0..r {
            for a in 0..D {
                let mut acc = c[r - i] * u[a];
                for j in i..r {
                    acc += c[j - i] * x[j * D + a];
                }
                out[i * D + a] = acc;
            }
        }
        out
    }

    /// `(Phi^T x_next_bar, Gamma^T x_next_bar)`; the step is linear, so `x` and `u` are not
    /// read.
    #[inline]
    fn step_vjp(
        &self,
        _x: &[f64; N],
        _u: &[f64; D],
        x_next_bar: &[f64; N],
    ) -> ([f64; N], [f64; D]) {
        let r = N / D;
        let c = &self.coef;
        let mut x_bar = [0.0; N];
        let mut u_bar = [0.0; D];
        for a in 0..D {
            // Sums start at -0.0, the additive identity (`0.0 + x` is not `x` for
            // `x = -0.0`, so a `0.0` start costs an add).
            let mut ub = -0.0;
            for i in 0..r {
                ub += c[r - i] * x_next_bar[i * D + a];
            }
            u_bar[a] = ub;
            for j in 0..r {
                let mut acc = -0.0;
                for i in 0..=j {
                    acc += c[j - i] * x_next_bar[i * D + a];
                }
                x_bar[j * D + a] = acc;
            }
        }
        (x_bar, u_bar)
    }

    /// The exact state `s` into the step (`s <= 0` returns `x`).
    fn state_at(&self, x: &[f64; N], u: &[f64; D], s: f64) -> [f64; N] {
        let r = N / D;
        let s = s.max(0.0);
        let mut out = [0.0; N];
        for i in 0..r {
            for a in 0..D {
                let mut c = 1.0;
                let mut acc = 0.0;
                for j in i..r {
                    acc += c * x[j * D + a];
                    c *= s / (j - i + 1) as f64;
                }
                out[i * D + a] = acc + c * u[a];
            }
        }
        out
    }
}
