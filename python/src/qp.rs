//! `ecbf_qp` and `ecbf_qp_vjp`: batches of ECBF-QPs through [`diffqp::EcbfQp`].
//!
//! Instance `i` of a batch is the ECBF-QP
//!
//! ```text
//! slack QP (zeta > 0):  min_{u, delta} |u - u_perf|^2 + zeta |delta|^2
//!                       s.t. A[i] u + b[i] + delta >= 0
//! hard QP (zeta None):  min_u |u - u_perf|^2   s.t.  A[i] u + b[i] >= 0
//! both, optionally:     u_min[i] <= u <= u_max[i]   (hard, never softened)
//! ```
//!
//! with `u_perf[i]` (`d`), `A[i]` (`m x d`), `b[i]` (`m`). With multipliers `lam >= 0` of
//! the rows and `mu_lower, mu_upper >= 0` of the limits (Lagrangian
//! `|u - u_perf|^2 + zeta |delta|^2 - lam . (A u + b + delta) - mu_lower . (u - u_min)
//! - mu_upper . (u_max - u)`) the solution is
//! `u = u_perf + (A^T lam + mu_lower - mu_upper) / 2`, `delta = lam / (2 zeta)`. A hard QP
//! without a feasible point is flagged and solved as the slack QP with weight
//! `fallback_zeta` instead; the backward then differentiates that slack solution. The
//! backward is the exact KKT adjoint on the active set, for the scalar `sum(u_bar * u)`.
//!
//! A row whose value at `u_perf`, `A[i, j] . u_perf[i] + b[i, j]`, cannot be formed in
//! `f64` (`sum_k |A[i, j, k] u_perf[i, k]| + |b[i, j]|` overflows) is refused with a
//! `ValueError`: the solver's closed form would otherwise see an infinite residual.

use diffqp::{EcbfGrads, EcbfQp, EcbfSolution, Mode, QpError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use rayon::prelude::*;

use crate::args::{self, Input, output, shape_text, value_error};
use crate::batch::{CHUNK, InstanceError, first_error};
use crate::limits::{Given, Limits};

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
    limits: Limits,
}

impl<'py> Batch<'py> {
    fn new(
        u_perf: &Bound<'py, PyAny>,
        a: &Bound<'py, PyAny>,
        b: &Bound<'py, PyAny>,
        u_min: Option<&Bound<'py, PyAny>>,
        u_max: Option<&Bound<'py, PyAny>>,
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
        let limits = Limits::new(u_min, u_max, n, d)?;
        Ok(Self {
            n,
            d,
            m,
            u_perf,
            a,
            b,
            qp,
            limits,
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
    limits: &'a Limits,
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
            limits: &batch.limits,
            zeta,
            fallback_zeta,
        })
    }

    /// The solver of instance `i`: the batch's, with the instance's limits if any.
    fn qp(&self, i: usize) -> Result<EcbfQp, InstanceError> {
        match self.limits.of(i) {
            None => Ok(self.qp.clone()),
            Some(lim) => self
                .qp
                .clone()
                .with_limits(*lim)
                .map_err(|e| InstanceError::new(i, e)),
        }
    }

    /// Solve instance `i` with `qp`; the flag says whether it is a hard QP solved by the
    /// fallback.
    fn solve(&self, qp: &EcbfQp, i: usize) -> Result<(EcbfSolution, bool), InstanceError> {
        let (d, m) = (self.d, self.m);
        let u_perf = &self.u_perf[i * d..(i + 1) * d];
        let a = &self.a[i * m * d..(i + 1) * m * d];
        let b = &self.b[i * m..(i + 1) * m];
        for j in 0..m {
            let row = &a[j * d..(j + 1) * d];
            let size: f64 = row.iter().zip(u_perf).map(|(x, y)| (x * y).abs()).sum();
            if !(size + b[j].abs()).is_finite() {
                return Err(InstanceError::new(
                    i,
                    format!(
                        "row {j}: A[{i}, {j}] . u_perf[{i}] + b[{i}, {j}] overflows f64 (|b| = {:e}, sum_k |A u_perf| = {size:e}); rescale the row",
                        b[j].abs()
                    ),
                ));
            }
        }
        let solved = match self.zeta {
            Some(zeta) => qp
                .solve(u_perf, a, b, Mode::Slack(zeta), None)
                .map(|sol| (sol, false)),
            None => match qp.solve(u_perf, a, b, Mode::Hard, None) {
                Err(QpError::Infeasible(_)) => qp
                    .solve(u_perf, a, b, Mode::Slack(self.fallback_zeta), None)
                    .map(|sol| (sol, true)),
                other => other.map(|sol| (sol, false)),
            },
        };
        solved.map_err(|error| InstanceError::new(i, error))
    }
}

/// Solve a batch of ECBF-QPs.
///
/// `u_perf` (B, d), `A` (B, m, d), `b` (B, m): instance `i` is
/// `min |u - u_perf[i]|^2 + zeta |delta|^2  s.t.  A[i] u + b[i] + delta >= 0` for a positive
/// `zeta`, or the hard QP `min |u - u_perf[i]|^2  s.t.  A[i] u + b[i] >= 0` for
/// `zeta=None`, within the box limits `u_min <= u <= u_max` if given ((d,) or (B, d) each,
/// `-inf`/`+inf` for a missing side; always hard). A hard QP without a feasible point is
/// flagged in `info["infeasible"]` and solved as the slack QP with weight `fallback_zeta`
/// instead.
///
/// Returns `(u, info)`: `u` (B, d) and the dict `info` with `"lam"` (B, m), the multipliers
/// `>= 0` of the rows, `"delta"` (B, m), the slacks (`lam / (2 zeta)`; zero for a feasible
/// hard QP), `"active"` (B, m) bool, the rows in the active set, `"mu_lower"`,
/// `"mu_upper"` (B, d), the multipliers of the limits
/// (`u = u_perf + (A^T lam + mu_lower - mu_upper) / 2`; zero without limits),
/// `"active_lower"`, `"active_upper"` (B, d) bool, the active limits, `"infeasible"` (B,)
/// bool and `"fallback_zeta"`.
///
/// Raises `ValueError` for a wrong dtype or shape, an empty axis, a NaN or infinite entry
/// (limits: NaN, `u_min = +inf`, `u_max = -inf`, `u_min > u_max`), a non-positive `zeta`, a
/// row whose value overflows, or a solver failure (the message names the argument or the
/// instance), and `TypeError` for an argument that is not an array or a number.
#[pyfunction]
#[pyo3(
    signature = (u_perf, A, b, zeta = None, *, fallback_zeta = FALLBACK_ZETA, u_min = None, u_max = None),
    text_signature = "(u_perf, A, b, zeta=None, *, fallback_zeta=1000.0, u_min=None, u_max=None)"
)]
#[allow(non_snake_case, clippy::too_many_arguments)]
fn ecbf_qp<'py>(
    py: Python<'py>,
    u_perf: &Bound<'py, PyAny>,
    A: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::zeta)] zeta: Option<f64>,
    #[pyo3(from_py_with = args::fallback_zeta)] fallback_zeta: f64,
    u_min: Option<&Bound<'py, PyAny>>,
    u_max: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    crate::batch::check_threads()?;
    let batch = Batch::new(u_perf, A, b, u_min, u_max)?;
    let data = Data::new(&batch, zeta, fallback_zeta)?;
    let (n, d, m) = (batch.n, batch.d, batch.m);
    let mut u = vec![0.0; n * d];
    let mut lam = vec![0.0; n * m];
    let mut delta = vec![0.0; n * m];
    let mut active = vec![false; n * m];
    let mut mu = vec![[0.0; 2]; n * d];
    let mut at_bound = vec![[false; 2]; n * d];
    let mut infeasible = vec![false; n];
    let failed = py.detach(|| {
        let chunks = (
            (u.par_chunks_mut(CHUNK * d), lam.par_chunks_mut(CHUNK * m)),
            (
                delta.par_chunks_mut(CHUNK * m),
                active.par_chunks_mut(CHUNK * m),
            ),
            (
                mu.par_chunks_mut(CHUNK * d),
                at_bound.par_chunks_mut(CHUNK * d),
            ),
            infeasible.par_chunks_mut(CHUNK),
        );
        first_error(chunks.into_par_iter().enumerate().map(
            |(c, ((u, lam), (delta, active), (mu, at_bound), infeasible))| {
                for (k, flag) in infeasible.iter_mut().enumerate() {
                    let i = c * CHUNK + k;
                    let solved = data.qp(i).and_then(|qp| data.solve(&qp, i));
                    let (sol, fell_back) = match solved {
                        Ok(solved) => solved,
                        Err(e) => return Some(e),
                    };
                    *flag = fell_back;
                    u[k * d..(k + 1) * d].copy_from_slice(sol.u());
                    lam[k * m..(k + 1) * m].copy_from_slice(sol.lambda());
                    for (o, v) in delta[k * m..(k + 1) * m].iter_mut().zip(sol.delta()) {
                        *o = v;
                    }
                    for (j, act) in active[k * m..(k + 1) * m].iter_mut().enumerate() {
                        *act = sol.active().contains(j);
                    }
                    let bounds = sol.active_bounds();
                    for q in 0..d {
                        mu[k * d + q] = [sol.mu_lower()[q], sol.mu_upper()[q]];
                        at_bound[k * d + q] = [bounds.lower(q), bounds.upper(q)];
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
    let side = |s: usize| mu.iter().map(|x| x[s]).collect::<Vec<f64>>();
    info.set_item("mu_lower", output(py, side(0), &[n, d])?)?;
    info.set_item("mu_upper", output(py, side(1), &[n, d])?)?;
    let side = |s: usize| at_bound.iter().map(|x| x[s]).collect::<Vec<bool>>();
    info.set_item("active_lower", output(py, side(0), &[n, d])?)?;
    info.set_item("active_upper", output(py, side(1), &[n, d])?)?;
    info.set_item("infeasible", output(py, infeasible, &[n])?)?;
    info.set_item("fallback_zeta", fallback_zeta)?;
    Ok((output(py, u, &[n, d])?.into_any(), info))
}

/// Vector-Jacobian product of `ecbf_qp`.
///
/// Re-solves the batch as `ecbf_qp(u_perf, A, b, zeta, fallback_zeta=..., u_min=...,
/// u_max=...)` does (the same fallback for infeasible hard QPs) and returns the exact
/// gradients of `sum(u_bar * u)` (`u_bar` (B, d)), from the KKT adjoint on the active set:
/// `(du_perf, dA, db)`, shapes (B, d), (B, m, d), (B, m), without limits, and
/// `(du_perf, dA, db, du_min, du_max)` when `u_min` or `u_max` is given, where each limit's
/// gradient has the shape of its argument (a (d,) limit shared by the batch gets the sum
/// over the instances) and is `None` for a side that was not given. Rows and limits
/// outside the active set get zero gradients (also when weakly active, where `u` is not
/// differentiable).
///
/// Raises `ValueError`/`TypeError` as `ecbf_qp` does, and for a bad `u_bar`.
#[pyfunction]
#[pyo3(
    signature = (u_perf, A, b, u_bar, zeta = None, *, fallback_zeta = FALLBACK_ZETA, u_min = None, u_max = None),
    text_signature = "(u_perf, A, b, u_bar, zeta=None, *, fallback_zeta=1000.0, u_min=None, u_max=None)"
)]
#[allow(non_snake_case, clippy::too_many_arguments)]
fn ecbf_qp_vjp<'py>(
    py: Python<'py>,
    u_perf: &Bound<'py, PyAny>,
    A: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    u_bar: &Bound<'py, PyAny>,
    #[pyo3(from_py_with = args::zeta)] zeta: Option<f64>,
    #[pyo3(from_py_with = args::fallback_zeta)] fallback_zeta: f64,
    u_min: Option<&Bound<'py, PyAny>>,
    u_max: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyTuple>> {
    crate::batch::check_threads()?;
    let batch = Batch::new(u_perf, A, b, u_min, u_max)?;
    let (n, d, m) = (batch.n, batch.d, batch.m);
    let u_bar = Input::new(u_bar, "u_bar", &["B", "d"])?;
    u_bar.expect_shape(&[n, d], &["B", "d"], "from u_perf")?;
    let data = Data::new(&batch, zeta, fallback_zeta)?;
    let u_bar = u_bar.values()?;
    let with_limits = batch.limits.any();
    // The scalar is `sum(u_bar * u)` alone: the slacks get no adjoint.
    let delta_bar = vec![0.0; m];
    let mut du_perf = vec![0.0; n * d];
    let mut da = vec![0.0; n * m * d];
    let mut db = vec![0.0; n * m];
    // Filled only with limits (the backward without them is the one the reference uses);
    // allocated always so that every instance has its chunk.
    let mut du_min = vec![0.0; n * d];
    let mut du_max = vec![0.0; n * d];
    let failed =
        py.detach(|| {
            let chunks = (
                du_perf.par_chunks_mut(CHUNK * d),
                da.par_chunks_mut(CHUNK * m * d),
                db.par_chunks_mut(CHUNK * m),
                (
                    du_min.par_chunks_mut(CHUNK * d),
                    du_max.par_chunks_mut(CHUNK * d),
                ),
            );
            first_error(chunks.into_par_iter().enumerate().map(
                |(c, (du_perf, da, db, (lo, hi)))| {
                    for k in 0..du_perf.len() / d {
                        let i = c * CHUNK + k;
                        let solved = data.qp(i).and_then(|qp| Ok((data.solve(&qp, i)?, qp)));
                        let ((sol, _), qp) = match solved {
                            Ok(solved) => solved,
                            Err(e) => return Some(e),
                        };
                        let a = &data.a[i * m * d..(i + 1) * m * d];
                        let ub = &u_bar[i * d..(i + 1) * d];
                        let (up, ab, bb) = (
                            &mut du_perf[k * d..(k + 1) * d],
                            &mut da[k * m * d..(k + 1) * m * d],
                            &mut db[k * m..(k + 1) * m],
                        );
                        let done = if with_limits {
                            let grads = EcbfGrads {
                                u_perf: up,
                                a: ab,
                                b: bb,
                                u_min: &mut lo[k * d..(k + 1) * d],
                                u_max: &mut hi[k * d..(k + 1) * d],
                            };
                            qp.backward_full(&sol, a, ub, &delta_bar, grads)
                        } else {
                            qp.backward(&sol, a, ub, &delta_bar, up, ab, bb)
                        };
                        if let Err(error) = done {
                            return Some(InstanceError::new(i, error));
                        }
                    }
                    None
                },
            ))
        });
    if let Some(e) = failed {
        return Err(e.into_py("ecbf_qp_vjp"));
    }
    let mut out = vec![
        output(py, du_perf, &[n, d])?.into_any(),
        output(py, da, &[n, m, d])?.into_any(),
        output(py, db, &[n, m])?.into_any(),
    ];
    if with_limits {
        let (given_min, given_max) = batch.limits.given;
        out.push(limit_gradient(py, du_min, given_min, n, d)?);
        out.push(limit_gradient(py, du_max, given_max, n, d)?);
    }
    PyTuple::new(py, out)
}

/// The gradient of one limit argument in that argument's shape: (B, d) per instance, (d,)
/// summed over the instances in order (so independent of the thread count), `None` for a
/// side that was not given.
fn limit_gradient<'py>(
    py: Python<'py>,
    per_instance: Vec<f64>,
    given: Given,
    n: usize,
    d: usize,
) -> PyResult<Bound<'py, PyAny>> {
    match given {
        Given::Absent => Ok(py.None().into_bound(py)),
        Given::PerInstance => Ok(output(py, per_instance, &[n, d])?.into_any()),
        Given::Shared => {
            let mut sum = vec![0.0; d];
            for row in per_instance.chunks(d) {
                for (s, g) in sum.iter_mut().zip(row) {
                    *s += g;
                }
            }
            Ok(output(py, sum, &[d])?.into_any())
        }
    }
}
