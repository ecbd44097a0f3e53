//! The dynamically extended unicycle: state `x = [px, py, theta, v]`, input `u = [a, omega]`,
//!
//! ```text
//! px' = v cos(theta),   py' = v sin(theta),   theta' = omega,   v' = a,
//! ```
//!
//! i.e. `f(x) = [v cos theta, v sin theta, 0, 0]`, `g = [[0, 0], [0, 0], [0, 1], [1, 0]]`.
//! `theta` is the heading measured counter-clockwise from the `+x` axis (a positive `omega`
//! turns left), `v` the signed forward speed (negative drives backwards). The position is
//! `(px, py)`, with `p' = v e`, `p'' = a e + v omega e_perp` (`e = (cos theta, sin theta)`,
//! `e_perp = (-sin theta, cos theta)`; [`System::position_kinematics`]). A barrier on the
//! position has relative degree 2 (`a` and `omega` enter `h''`), except where
//! `L_g L_f h = grad h . [e, v e_perp]` vanishes (at rest with the heading tangent to the
//! level set of `h`).
//!
//! The held input is integrated with RK4 with a configurable number of substeps, by hand:
//! `theta' = omega` and `v' = a` are constant over a substep, so the stages `k2` and `k3`
//! are evaluated at the same heading and speed and are equal (`k3 = k2` bit for bit in the
//! generic [`crate::system::rk4`] too), and a substep needs three `sin_cos`, not four.
//! [`System::step`] repeats the generic RK4's arithmetic (the same numbers);
//! [`System::step_vjp`] records the stage headings' sines, cosines and speeds in one forward
//! sweep and reuses them in the reverse one (the generic adjoint evaluates them three times
//! per stage), with the same numbers as [`crate::system::rk4_step_vjp`] (tested).
//! [`System::vector_field_vjp`] is the hand-written Jacobian (tested against the generic AD
//! one; the `vector_field_vjp` benches of this crate measure both).

use crate::ad::Scalar;
use crate::system::{MAX_SUBSTEPS, PositionKinematics, System};
use crate::{Error, Result};

/// The dynamically extended unicycle (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unicycle {
    dt: f64,
    substeps: usize,
}

impl Unicycle {
    /// A unicycle sampled every `dt`, the held input integrated by `substeps` RK4 substeps.
    ///
    /// # Errors
    /// [`Error::InvalidDt`], [`Error::InvalidSubsteps`] unless `1 <= substeps <= 64`.
    ///
    /// # Example
    /// ```
    /// use dynamics::{System, Unicycle};
    /// let car = Unicycle::new(0.1, 2)?;
    /// // Driving straight along +x at 1 m/s without input.
    /// let x = car.step(&[0.0, 0.0, 0.0, 1.0], &[0.0, 0.0]);
    /// assert!((x[0] - 0.1).abs() < 1e-15 && x[1] == 0.0);
    /// # Ok::<(), dynamics::Error>(())
    /// ```
    pub fn new(dt: f64, substeps: usize) -> Result<Self> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::InvalidDt { dt });
        }
        if !(1..=MAX_SUBSTEPS).contains(&substeps) {
            return Err(Error::InvalidSubsteps {
                substeps,
                max: MAX_SUBSTEPS,
            });
        }
        Ok(Self { dt, substeps })
    }
}

impl System<4, 2> for Unicycle {
    #[inline]
    fn drift<S: Scalar>(&self, x: &[S; 4]) -> [S; 4] {
        let (s, c) = x[2].sin_cos();
        [x[3] * c, x[3] * s, S::zero(), S::zero()]
    }

    #[inline]
    fn input_matrix<S: Scalar>(&self, _x: &[S; 4]) -> [[S; 2]; 4] {
        let (o, l) = (S::zero(), S::one());
        [[o, o], [o, o], [o, l], [l, o]]
    }

    #[inline]
    fn dt(&self) -> f64 {
        self.dt
    }

    #[inline]
    fn position_dim(&self) -> usize {
        2
    }

    #[inline]
    fn substeps(&self) -> usize {
        self.substeps
    }

    /// `p' = v e`, `p'' = a e + v omega e_perp` with `e = (cos theta, sin theta)`,
    /// `e_perp = (-sin theta, cos theta)`: `a_0 = 0`, `B = [e, v e_perp]`.
    #[inline]
    fn position_kinematics<S: Scalar>(&self, x: &[S; 4]) -> Option<PositionKinematics<S, 2>> {
        let (s, c) = x[2].sin_cos();
        let v = x[3];
        let o = S::zero();
        Some(PositionKinematics {
            velocity: [v * c, v * s, o],
            drift: [o; 3],
            input: [[c, -(v * s)], [s, v * c], [o, o]],
        })
    }

    /// RK4 as [`crate::system::rk4`], with the same arithmetic (module docs), three
    /// `sin_cos` per substep instead of four.
    #[inline]
    fn step(&self, x: &[f64; 4], u: &[f64; 2]) -> [f64; 4] {
        let h = self.dt / self.substeps as f64;
        let mut x = *x;
        for _ in 0..self.substeps {
            x = substep(&x, u, h).0;
        }
        x
    }

    /// The adjoint of [`step`](System::step) (the same numbers as
    /// [`crate::system::rk4_step_vjp`]): one forward sweep records the stage headings' sines
    /// and cosines and speeds, the reverse sweep applies the stage Jacobians from them.
    /// Above 8 substeps (the stack tape) it is [`crate::system::rk4_step_vjp`] itself.
    #[inline]
    fn step_vjp(&self, x: &[f64; 4], u: &[f64; 2], x_next_bar: &[f64; 4]) -> ([f64; 4], [f64; 2]) {
        let n = self.substeps;
        if n > TAPE_SUBSTEPS {
            return crate::system::rk4_step_vjp(self, x, u, self.dt, n, x_next_bar);
        }
        let h = self.dt / n as f64;
        let mut tape = [[Stage::default(); 3]; TAPE_SUBSTEPS];
        let mut xs = *x;
        for t in tape.iter_mut().take(n) {
            (xs, *t) = substep(&xs, u, h);
        }
        let mut x_bar = *x_next_bar;
        let mut u_bar = [0.0; 2];
        for [s1, s2, s4] in tape[..n].iter().rev() {
            // x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4): the stage cotangents.
            let kb4 = x_bar.map(|v| v * (h / 6.0));
            let mut kb3 = x_bar.map(|v| v * (h / 3.0));
            let mut kb2 = kb3;
            let mut kb1 = kb4;
            let mut xb = x_bar;
            // k4 = phi(x + h k3), k3 = phi(x + h/2 k2), k2 = phi(x + h/2 k1), k1 = phi(x):
            // the Jacobian reads heading and speed only (k3's point shares k2's).
            let xa = s4.vjp(&kb4);
            add_stage(&mut xb, &mut kb3, h, &xa, &kb4, &mut u_bar);
            let xa = s2.vjp(&kb3);
            add_stage(&mut xb, &mut kb2, 0.5 * h, &xa, &kb3, &mut u_bar);
            let xa = s2.vjp(&kb2);
            add_stage(&mut xb, &mut kb1, 0.5 * h, &xa, &kb2, &mut u_bar);
            let xa = s1.vjp(&kb1);
            xb[2] += xa[0];
            xb[3] += xa[1];
            u_bar[0] += kb1[3];
            u_bar[1] += kb1[2];
            x_bar = xb;
        }
        (x_bar, u_bar)
    }

    /// `J_x^T w` with the only non-zero Jacobian entries `d(v cos)/d theta = -v sin`,
    /// `d(v cos)/dv = cos`, `d(v sin)/d theta = v cos`, `d(v sin)/dv = sin`;
    /// `g^T w = [w_3, w_2]`.
    #[inline]
    fn vector_field_vjp(&self, x: &[f64; 4], _u: &[f64; 2], w: &[f64; 4]) -> ([f64; 4], [f64; 2]) {
        let (s, c) = x[2].sin_cos();
        let v = x[3];
        (
            [0.0, 0.0, v * (c * w[1] - s * w[0]), c * w[0] + s * w[1]],
            [w[3], w[2]],
        )
    }
}

/// Most substeps whose stages [`Unicycle`]'s `step_vjp` records on the stack; more take the
/// generic [`crate::system::rk4_step_vjp`].
const TAPE_SUBSTEPS: usize = 8;

/// What the Jacobian of the field needs at one stage point: `sin theta`, `cos theta`, `v`.
#[derive(Debug, Clone, Copy, Default)]
struct Stage {
    s: f64,
    c: f64,
    v: f64,
}

impl Stage {
    #[inline]
    fn at(theta: f64, v: f64) -> Self {
        let (s, c) = theta.sin_cos();
        Self { s, c, v }
    }

    /// `phi` at the stage point (the field does not depend on the position).
    #[inline]
    fn field(&self, u: &[f64; 2]) -> [f64; 4] {
        [self.v * self.c, self.v * self.s, u[1], u[0]]
    }

    /// The `theta` and `v` entries of `J_x^T w` (the position entries are zero).
    #[inline]
    fn vjp(&self, w: &[f64; 4]) -> [f64; 2] {
        [
            self.v * (self.c * w[1] - self.s * w[0]),
            self.c * w[0] + self.s * w[1],
        ]
    }
}

/// `xb += J^T kb`, `kb_prev += a J^T kb` (theta and v entries), `u_bar += g^T kb`.
#[inline]
fn add_stage(
    xb: &mut [f64; 4],
    kb_prev: &mut [f64; 4],
    a: f64,
    xa: &[f64; 2],
    kb: &[f64; 4],
    u_bar: &mut [f64; 2],
) {
    xb[2] += xa[0];
    xb[3] += xa[1];
    kb_prev[2] += a * xa[0];
    kb_prev[3] += a * xa[1];
    u_bar[0] += kb[3];
    u_bar[1] += kb[2];
}

/// One RK4 substep of length `h` and the stage data of its three distinct stage points:
/// `theta' = omega` and `v' = a` are constant, so `k3`'s point has `k2`'s heading and
/// speed and `k3 = k2` (bit for bit in the generic [`crate::system::rk4`], whose arithmetic
/// this repeats).
#[inline]
fn substep(x: &[f64; 4], u: &[f64; 2], h: f64) -> ([f64; 4], [Stage; 3]) {
    let (omega, a) = (u[1], u[0]);
    let s1 = Stage::at(x[2], x[3]);
    let s2 = Stage::at(x[2] + 0.5 * h * omega, x[3] + 0.5 * h * a);
    let s4 = Stage::at(x[2] + h * omega, x[3] + h * a);
    let (k1, k2, k4) = (s1.field(u), s2.field(u), s4.field(u));
    let mut out = *x;
    for i in 0..4 {
        out[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k2[i] + k4[i]);
    }
    (out, [s1, s2, s4])
}
