//! `ecbf_qp` and `ecbf_qp_vjp`: batches of ECBF-QPs through [`diffqp::EcbfQp`].
//!
//! Instance `i` of a batch is the ECBF-QP
//!
//! ```text
//! slack QP (zeta > 0):  min_{u, delta} |u - u_perf|^2 + zeta |delta|^2
//!                       s.t. A[i] u + b[i] + delta >= 0
//! hard QP (zeta None):  min_u |u - u_perf|^2   s.t.  A[i] u + b[i] >= 0
//! ```
//!
//! with `u_perf[i]` (`d`), `A[i]` (`m x d`), `b[i]` (`m`). With multipliers `lam >= 0` of
//! the rows (Lagrangian `|u - u_perf|^2 + zeta |delta|^2 - lam . (A u + b + delta)`) the
//! solution is `u = u_perf + A^T lam / 2`, `delta = lam / (2 zeta)`. A hard QP without a
//! feasible point is flagged and solved as the slack QP with weight `fallback_zeta`
//! instead; the backward then differentiates that slack solution. The backward is the
//! exact KKT adjoint on the active set, for the scalar `sum(u_bar * u)`.

use diffqp::{EcbfQp, EcbfSolution, Mode, QpError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

use crate::args::{self, Input, output, shape_text, value_error};
use crate::batch::{CHUNK, InstanceError, first_error};

/// Slack weight of the fallback of an infeasible hard QP (the training weight).
pub(crate) const FALLBACK_ZETA: f64 = 1e3;

/// Register this module's functions.
pub(crate) fn register(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add("FALLBACK_ZETA", FALLBACK_ZETA)?;
    module.add_function(wrap_pyfunction!(ecbf_qp, module)?)?;
    module.add_function(wrap_pyfunction!(ecbf_qp_vjp, module)?)?;
    Ok(())
}

/// A checked batch: `n` instances with `d` inputs and `m` rows each.
struct Batch<'py> {
    n: usize,
    d: usize,
    m: usize,
    u_perf: Input<'py>,
    a: Input<'py>,
    b: Input<'py>,
    qp: EcbfQp,
}

impl<'py> Batch<'py> {
    fn new(
        u_perf: &Bound<'py, PyAny>,
        a: &Bound<'py, PyAny>,
        b: &Bound<'py, PyAny>,
    ) -> PyResult<Self> {
        let u_perf = Input::new(u_perf, "u_perf", &["B", "d"])?;
        u_perf.expect_nonempty(0, "B", "the batch is empty")?;
        u_perf.expect_nonempty(1, "d", "the input has no components")?;
        let (n, d) = (u_perf.shape()[0], u_perf.shape()[1]);
        let a = Input::new(a, "A", &["B", "m", "d"])?;
        let m = a.shape()[1];
        a.expect_shape(&[n, m, d], &["B", "m", "d"], "from u_perf")?;
        a.expect_nonempty(1, "m", "there are no constraint rows")?;
        let b = Input::new(b, "b", &["B", "m"])?;
        b.expect_shape(&[n, m], &["B", "m"], "from u_perf and A")?;
        let qp = EcbfQp::new(d, m).map_err(|e| {
            value_error(format!(
                "{} has shape {}, which the solver does not support: {e}",
                a.name(),
                shape_text(a.shape())
            ))
        })?;
        Ok(Self {
            n,
            d,
            m,
            u_perf,
            a,
            b,
            qp,
        })
    }
}

/// The data of a batch as plain slices, for the pool (no Python objects).
#[derive(Clone, Copy)]
struct Data<'a> {
    d: usize,
    m: usize,
    u_perf: &'a [f64],
    a: &'a [f64],
    b: &'a [f64],
    qp: &'a EcbfQp,
    zeta: Option<f64>,
    fallback_zeta: f64,
}

impl<'a> Data<'a> {
    fn new(batch: &'a Batch<'_>, zeta: Option<f64>, fallback_zeta: f64) -> PyResult<Self> {
        Ok(Self {
            d: batch.d,
            m: batch.m,
            u_perf: batch.u_perf.values()?,
            a: batch.a.values()?,
            b: batch.b.values()?,
            qp: &batch.qp,
            zeta,
            fallback_zeta,
        })
    }

    /// Solve instance `i`; the flag says whether it is a hard QP solved by the fallback.
    fn solve(&self, i: usize) -> Result<(EcbfSolution, bool), InstanceError> {
        let (d, m) = (self.d, self.m);
        let u_perf = &self.u_perf[i * d..(i + 1) * d];
        let a = &self.a[i * m * d..(i + 1) * m * d];
        let b = &self.b[i * m..(i + 1) * m];
        let solved = match self.zeta {
            Some(zeta) => self
                .qp
                .solve(u_perf, a, b, Mode::Slack(zeta), None)
                .map(|sol| (sol, false)),
            None => match self.qp.solve(u_perf, a, b, Mode::Hard, None) {
                Err(QpError::Infeasible(_)) => self
                    .qp
                    .solve(u_perf, a, b, Mode::Slack(self.fallback_zeta), None)
                    .map(|sol| (sol, true)),
                other => other.map(|sol| (sol, false)),
            },
        };
        solved.map_err(|error| InstanceError { index: i, error })
    }
}

/// Solve a batch of ECBF-QPs.
///
/// `u_perf` (B, d), `A` (B, m, d), `b` (B, m): instance `i` is
/// `min |u - u_perf[i]|^2 + zeta |delta|^2  s.t.  A[i] u + b[i] + delta >= 0` for a positive
/// `zeta`, or the hard QP `min |u - u_perf[i]|^2  s.t.  A[i] u + b[i] >= 0` for
/// `zeta=None`. A hard QP without a feasible point is flagged in `info["infeasible"]` and
/// solved as the slack QP with weight `fallback_zeta` instead.
///
/// Returns `(u, info)`: `u` (B, d) and the dict `info` with `"lam"` (B, m), the multipliers
/// `>= 0` of the rows (`u = u_perf + A^T lam / 2`), `"delta"` (B, m), the slacks
/// (`lam / (2 zeta)`; zero for a feasible hard QP), `"active"` (B, m) bool, the rows in the
/// active set, `"infeasible"` (B,) bool and `"fallback_zeta"`.
///
/// Raises `ValueError` for a wrong dtype or shape, an empty axis, a NaN or infinite entry, a
/// non-positive `zeta`, or a solver failure (the message names the argument or the
/// instance), and `TypeError` for an argument that is not an array or a number.
#[pyfunction]
#[pyo3(
    signature = (u_perf, A, b, zeta = None, *, fallback_zeta = FALLBACK_ZETA),
    text_signature = "(u_perf, A, b, zeta=None, *, fallback_zeta=1000.0)"
)]
#[allow(non_snake_case)]
fn ecbf_qp<'py>(
    py: Python<'py>,
    u_perf: &Bound<'py, PyAny>,
    A: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::zeta)] zeta: Option<f64>,
    #[pyo3(from_py_with = args::fallback_zeta)] fallback_zeta: f64,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    let batch = Batch::new(u_perf, A, b)?;
    let data = Data::new(&batch, zeta, fallback_zeta)?;
    let (n, d, m) = (batch.n, batch.d, batch.m);
    let mut u = vec![0.0; n * d];
    let mut lam = vec![0.0; n * m];
    let mut delta = vec![0.0; n * m];
    let mut active = vec![false; n * m];
    let mut infeasible = vec![false; n];
    let failed = py.detach(|| {
        let chunks = (
            u.par_chunks_mut(CHUNK * d),
            lam.par_chunks_mut(CHUNK * m),
            delta.par_chunks_mut(CHUNK * m),
            active.par_chunks_mut(CHUNK * m),
            infeasible.par_chunks_mut(CHUNK),
        );
        first_error(chunks.into_par_iter().enumerate().map(
            |(c, (u, lam, delta, active, infeasible))| {
                for (k, flag) in infeasible.iter_mut().enumerate() {
                    let (sol, fell_back) = match data.solve(c * CHUNK + k) {
                        Ok(solved) => solved,
                        Err(e) => return Some(e),
                    };
                    *flag = fell_back;
                    u[k * d..(k + 1) * d].copy_from_slice(sol.u());
                    lam[k * m..(k + 1) * m].copy_from_slice(sol.lambda());
                    delta[k * m..(k + 1) * m].copy_from_slice(sol.delta());
                    for (j, act) in active[k * m..(k + 1) * m].iter_mut().enumerate() {
                        *act = sol.active().contains(j);
                    }
                }
                None
            },
        ))
    });
    if let Some(e) = failed {
        return Err(e.into_py("ecbf_qp"));
    }
    let info = PyDict::new(py);
    info.set_item("lam", output(py, lam, &[n, m])?)?;
    info.set_item("delta", output(py, delta, &[n, m])?)?;
    info.set_item("active", output(py, active, &[n, m])?)?;
    info.set_item("infeasible", output(py, infeasible, &[n])?)?;
    info.set_item("fallback_zeta", fallback_zeta)?;
    Ok((output(py, u, &[n, d])?.into_any(), info))
}

/// Vector-Jacobian product of `ecbf_qp`.
///
/// Re-solves the batch as `ecbf_qp(u_perf, A, b, zeta, fallback_zeta=...)` does (the same
/// fallback for infeasible hard QPs) and returns `(du_perf, dA, db)`, shapes (B, d),
/// (B, m, d), (B, m): the exact gradients of `sum(u_bar * u)` with respect to `u_perf`, `A`
/// and `b` (`u_bar` (B, d)), from the KKT adjoint on the active set. Rows outside the
/// active set get zero gradients (also at weakly active rows, where `u` is not
/// differentiable).
///
/// Raises `ValueError`/`TypeError` as `ecbf_qp` does, and for a bad `u_bar`.
#[pyfunction]
#[pyo3(
    signature = (u_perf, A, b, u_bar, zeta = None, *, fallback_zeta = FALLBACK_ZETA),
    text_signature = "(u_perf, A, b, u_bar, zeta=None, *, fallback_zeta=1000.0)"
)]
#[allow(non_snake_case)]
fn ecbf_qp_vjp<'py>(
    py: Python<'py>,
    u_perf: &Bound<'py, PyAny>,
    A: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    u_bar: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::zeta)] zeta: Option<f64>,
    #[pyo3(from_py_with = args::fallback_zeta)] fallback_zeta: f64,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let batch = Batch::new(u_perf, A, b)?;
    let (n, d, m) = (batch.n, batch.d, batch.m);
    let u_bar = Input::new(u_bar, "u_bar", &["B", "d"])?;
    u_bar.expect_shape(&[n, d], &["B", "d"], "from u_perf")?;
    let data = Data::new(&batch, zeta, fallback_zeta)?;
    let u_bar = u_bar.values()?;
    // The scalar is `sum(u_bar * u)` alone: the slacks get no adjoint.
    let delta_bar = vec![0.0; m];
    let mut du_perf = vec![0.0; n * d];
    let mut da = vec![0.0; n * m * d];
    let mut db = vec![0.0; n * m];
    let failed = py.detach(|| {
        let chunks = (
            du_perf.par_chunks_mut(CHUNK * d),
            da.par_chunks_mut(CHUNK * m * d),
            db.par_chunks_mut(CHUNK * m),
        );
        first_error(
            chunks
                .into_par_iter()
                .enumerate()
                .map(|(c, (du_perf, da, db))| {
                    for k in 0..du_perf.len() / d {
                        let i = c * CHUNK + k;
                        let (sol, _) = match data.solve(i) {
                            Ok(solved) => solved,
                            Err(e) => return Some(e),
                        };
                        if let Err(error) = data.qp.backward(
                            &sol,
                            &data.a[i * m * d..(i + 1) * m * d],
                            &u_bar[i * d..(i + 1) * d],
                            &delta_bar,
                            &mut du_perf[k * d..(k + 1) * d],
                            &mut da[k * m * d..(k + 1) * m * d],
                            &mut db[k * m..(k + 1) * m],
                        ) {
                            return Some(InstanceError { index: i, error });
                        }
                    }
                    None
                }),
        )
    });
    if let Some(e) = failed {
        return Err(e.into_py("ecbf_qp_vjp"));
    }
    Ok((
        output(py, du_perf, &[n, d])?.into_any(),
        output(py, da, &[n, m, d])?.into_any(),
        output(py, db, &[n, m])?.into_any(),
    ))
}
