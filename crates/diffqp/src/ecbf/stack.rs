//! Fixed-capacity stack buffers sized for the actual problem.
//!
//! Safe Rust initialises every stack array, so a buffer sized for `M_MAX = 32` rows would
//! zero kilobytes per solve even for two rows. Instead the solvers are generic over their
//! capacity and [`with_rows!`] picks, once per call, the smallest bucket (2, 4, 8, 16 or
//! 32 rows) that holds the problem.

use crate::error::Result;
use crate::gi;
use crate::settings::Settings;

/// Run `$body` with the constant `$cap` bound to the smallest row capacity in
/// `{2, 4, 8, 16, 32}` that is at least `$m` (`$m <= M_MAX = 32`).
macro_rules! with_rows {
    ($m:expr, $cap:ident => $body:expr) => {
        match $m {
            0..=2 => {
                const $cap: usize = 2;
                $body
            }
            3..=4 => {
                const $cap: usize = 4;
                $body
            }
            5..=8 => {
                const $cap: usize = 8;
                $body
            }
            9..=16 => {
                const $cap: usize = 16;
                $body
            }
            _ => {
                const $cap: usize = 32;
                $body
            }
        }
    };
}
pub(crate) use with_rows;

const _: () = assert!(super::M_MAX == 32, "with_rows! covers exactly 1..=32 rows");

/// Goldfarb-Idnani buffers for at most `N` variables and `R` inequality rows. Matrices
/// are used row-major with the problem's own stride `n` in the first `n * n` entries.
pub(crate) struct GiStack<const N: usize, const R: usize> {
    pub p: [[f64; N]; N],
    pub c: [f64; N],
    pub g: [[f64; N]; R],
    pub h: [f64; R],
    l: [[f64; N]; N],
    j: [[f64; N]; N],
    r: [[f64; N]; N],
    pub z: [f64; N],
    d: [f64; N],
    step: [f64; N],
    rv: [f64; N],
    pub u: [f64; N],
    np: [f64; N],
    pub act: [usize; N],
    norms: [f64; R],
    /// After an infeasible solve: the rows of the Farkas certificate (see [`gi`]).
    pub in_act: [bool; R],
    zhat: [f64; N],
}

impl<const N: usize, const R: usize> GiStack<N, R> {
    /// Zeroed buffers (so `p` and `g` need only their non-zero entries set).
    pub fn new() -> Self {
        Self {
            p: [[0.0; N]; N],
            c: [0.0; N],
            g: [[0.0; N]; R],
            h: [0.0; R],
            l: [[0.0; N]; N],
            j: [[0.0; N]; N],
            r: [[0.0; N]; N],
            z: [0.0; N],
            d: [0.0; N],
            step: [0.0; N],
            rv: [0.0; N],
            u: [0.0; N],
            np: [0.0; N],
            act: [0; N],
            norms: [0.0; R],
            in_act: [false; R],
            zhat: [0.0; N],
        }
    }

    /// `P` as a flat buffer (`n x n` row-major in its first `n * n` entries).
    pub fn p_flat(&mut self) -> &mut [f64] {
        self.p.as_flattened_mut()
    }

    /// `G` as a flat buffer (`m x n` row-major in its first `m * n` entries).
    pub fn g_flat(&mut self) -> &mut [f64] {
        self.g.as_flattened_mut()
    }

    /// Run Goldfarb-Idnani on the data in `p, c, g, h` (`n <= N` variables, `m <= R`
    /// rows); returns the working-set size (`act[..q]`, `u[..q]`, `z[..n]` hold the
    /// solution).
    pub fn solve(
        &mut self,
        n: usize,
        m: usize,
        warm: &[usize],
        settings: &Settings,
    ) -> Result<usize> {
        let pb = gi::Problem {
            n,
            m,
            n_eq: 0,
            p: &self.p.as_flattened()[..n * n],
            c: &self.c[..n],
            g: &self.g.as_flattened()[..m * n],
            h: &self.h[..m],
            a: &[],
            b: &[],
        };
        let mut work = gi::Work {
            l: self.l.as_flattened_mut(),
            j: self.j.as_flattened_mut(),
            r: self.r.as_flattened_mut(),
            z: &mut self.z,
            d: &mut self.d,
            step: &mut self.step,
            rv: &mut self.rv,
            u: &mut self.u,
            np: &mut self.np,
            act: &mut self.act,
            norms: &mut self.norms,
            in_act: &mut self.in_act,
            zhat: &mut self.zhat,
        };
        Ok(gi::solve(&pb, &mut work, warm, settings)?.q)
    }
}
