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
//! `theta' = omega` and `v' = a` are constant over a substep of length `h`, so the stages
//! `k2` and `k3` are evaluated at the same heading `theta + delta` (`delta = h omega / 2`)
//! and speed and are equal (`k3 = k2` bit for bit in the generic [`crate::system::rk4`]
//! too), `k4` at `theta + 2 delta`, and the next substep starts at that heading. The sines
//! and cosines of these headings are rotations of those at the step's start by `delta` and
//! `2 delta` (`sin(a + b) = sin a cos b + cos a sin b`, `cos(a + b) = cos a cos b -
//! sin a sin b`), so a step needs the sines and cosines of `theta` and of `delta` (the latter
//! by its Taylor polynomials when `|delta| <= 1/32`) instead of four `sin_cos` per substep;
//! the result is the generic RK4's up to rounding (tested).
//! [`System::step_vjp`] records the stage data in one forward sweep and reuses it in the
//! reverse one (the generic adjoint evaluates them three times per stage).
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

    /// RK4 by hand (module docs): one `sin_cos` per step whatever the substeps.
    #[inline]
    fn step(&self, x: &[f64; 4], u: &[f64; 2]) -> [f64; 4] {
        rk4_hand(x, u, self.dt, self.substeps)
    }

    /// The adjoint of [`step`](System::step): one forward sweep records the stage headings'
    /// sines and cosines and speeds, the reverse sweep applies the stage Jacobians from them.
    /// Above 8 substeps (the stack tape) it is [`crate::system::rk4_step_vjp`] (the adjoint
    /// of the generic RK4, the same map up to rounding).
    #[inline]
    fn step_vjp(&self, x: &[f64; 4], u: &[f64; 2], x_next_bar: &[f64; 4]) -> ([f64; 4], [f64; 2]) {
        let n = self.substeps;
        if n > TAPE_SUBSTEPS {
            return crate::system::rk4_step_vjp(self, x, u, self.dt, n, x_next_bar);
        }
        let h = self.dt / n as f64;
        let turn = Turn::new(h, u[1]);
        let mut tape = [[Stage::default(); 3]; TAPE_SUBSTEPS];
        let mut xs = *x;
        let mut sc = x[2].sin_cos();
        for t in tape.iter_mut().take(n) {
            (xs, *t) = substep(&xs, u, h, sc, &turn);
            sc = (t[2].s, t[2].c);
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

    /// RK4 by hand as [`step`](System::step) with `ceil(substeps * s / dt)` substeps over
    /// `s` (so `s = dt` is the step itself, bit for bit).
    fn state_at(&self, x: &[f64; 4], u: &[f64; 2], s: f64) -> [f64; 4] {
        if s <= 0.0 {
            return *x;
        }
        let k = ((self.substeps as f64) * (s / self.dt)).ceil().max(1.0) as usize;
        rk4_hand(x, u, s, k)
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

/// The rotations by the heading increments of a substep: `delta = h omega / 2` to the
/// points of `k2` and `k3`, `2 delta` to that of `k4` (and the end of the substep).
#[derive(Debug, Clone, Copy)]
struct Turn {
    half: (f64, f64),
    full: (f64, f64),
}

impl Turn {
    #[inline]
    fn new(h: f64, omega: f64) -> Self {
        let (s, c) = small_sin_cos(0.5 * h * omega);
        Self {
            half: (s, c),
            full: (2.0 * s * c, 1.0 - 2.0 * s * s),
        }
    }
}

/// `(sin d, cos d)`: for `|d| <= 1/32` (the heading increment of a substep at any sensible
/// turn rate) by their Taylor polynomials to `d^9` and `d^8`, whose truncation errors
/// (`< 1e-22`) are far below an ulp, so they are within an ulp or two of `f64::sin_cos`
/// (tested) at a fraction of its cost; `f64::sin_cos` otherwise.
#[inline]
pub(crate) fn small_sin_cos(d: f64) -> (f64, f64) {
    if d.abs() > 1.0 / 32.0 {
        return d.sin_cos();
    }
    // Reciprocals of the factorial ratios as constants: multiplications, not seven
    // divisions per call.
    const S: [f64; 4] = [1.0 / 6.0, 1.0 / 20.0, 1.0 / 42.0, 1.0 / 72.0];
    const C: [f64; 4] = [1.0 / 2.0, 1.0 / 12.0, 1.0 / 30.0, 1.0 / 56.0];
    let d2 = d * d;
    let s = d - d * d2 * S[0] * (1.0 - d2 * S[1] * (1.0 - d2 * S[2] * (1.0 - d2 * S[3])));
    let c = 1.0 - d2 * C[0] * (1.0 - d2 * C[1] * (1.0 - d2 * C[2] * (1.0 - d2 * C[3])));
    (s, c)
}

/// `(sin, cos)` of `theta + phi` from those of `theta` and `phi`.
#[inline]
fn rotate((s, c): (f64, f64), (sp, cp): (f64, f64)) -> (f64, f64) {
    (s * cp + c * sp, c * cp - s * sp)
}

/// `(xb, kb_prev) += (1, a) J^T kb` (theta and v entries), `u_bar += g^T kb`.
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

/// One RK4 substep of length `h` from `x` whose heading has the sine and cosine `sc`, and
/// the data of its three distinct stage points (module docs; the last is at the heading the
/// substep ends with).
#[inline]
fn substep(
    x: &[f64; 4],
    u: &[f64; 2],
    h: f64,
    sc: (f64, f64),
    turn: &Turn,
) -> ([f64; 4], [Stage; 3]) {
    let a = u[0];
    let at = |(s, c): (f64, f64), v: f64| Stage { s, c, v };
    let s1 = at(sc, x[3]);
    let s2 = at(rotate(sc, turn.half), x[3] + 0.5 * h * a);
    let s4 = at(rotate(sc, turn.full), x[3] + h * a);
    let (k1, k2, k4) = (s1.field(u), s2.field(u), s4.field(u));
    let mut out = *x;
    for i in 0..4 {
        out[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k2[i] + k4[i]);
    }
    (out, [s1, s2, s4])
}

/// `n` substeps of RK4 over `t` from `x` (module docs).
#[inline]
fn rk4_hand(x: &[f64; 4], u: &[f64; 2], t: f64, n: usize) -> [f64; 4] {
    let h = t / n as f64;
    let turn = Turn::new(h, u[1]);
    let mut x = *x;
    let mut sc = x[2].sin_cos();
    for _ in 0..n {
        let (next, [_, _, s4]) = substep(&x, u, h, sc, &turn);
        x = next;
        sc = (s4.s, s4.c);
    }
    x
}

#[cfg(test)]
mod tests {
    use super::small_sin_cos;

    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    /// Within 2 ulp of `f64::sin_cos` on a fine grid of `[-1/32, 1/32]` and its ends, and
    /// `f64::sin_cos` itself outside.
    #[test]
    fn small_sin_cos_is_within_two_ulp() {
        let n = 200_000;
        for k in -n..=n {
            let d = k as f64 / n as f64 / 32.0;
            let ((s, c), (ws, wc)) = (small_sin_cos(d), d.sin_cos());
            assert!(
                ulps(s, ws) <= 2 || (s - ws).abs() < 1e-300,
                "sin({d}): {s} vs {ws}"
            );
            assert!(ulps(c, wc) <= 2, "cos({d}): {c} vs {wc}");
        }
        for d in [1e-300, 1e-10, -3e-5, 1.0 / 32.0, -1.0 / 32.0] {
            let ((s, c), (ws, wc)) = (small_sin_cos(d), d.sin_cos());
            assert!(
                ulps(s, ws) <= 2 && ulps(c, wc) <= 2,
                "{d}: ({s}, {c}) vs ({ws}, {wc})"
            );
        }
        for d in [0.04, -0.5, 3.0, 100.0] {
            assert_eq!(small_sin_cos(d), d.sin_cos());
        }
    }
}
