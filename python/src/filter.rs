//! `SafetyFilter`: [`ecbf::SafetyFilter`] for a built-in system, any shipped barrier shapes,
//! their poles and optional input limits.
//!
//! For `x' = f(x) + g(x) u` and barriers `h_j` of relative degree `r` with poles `p_j`
//! (`K_alpha(p_j)` places `-p_j1..-p_jr`), the filter solves
//!
//! ```text
//! hard:   min_u |u - u_perf|^2  s.t.  a_j . u + b_j >= 0,  u_min <= u <= u_max
//! slack:  min_{u,delta} |u - u_perf|^2 + zeta |delta|^2  s.t.  a_j . u + b_j + delta_j >= 0,
//!         u_min <= u <= u_max
//! ```
//!
//! with `a_j = L_g L_f^(r-1) h_j` and `b_j = L_f^r h_j + K_alpha(p_j) eta_j` of the barrier
//! `h_j - margin` (`eta_j = [h_j - margin, h_j', ..]`), the sampled-data condition merged in
//! on integrator chains with convex barriers. A hard step without a feasible point is
//! solved with slack weight `fallback_zeta` and reported. The backward gives the gradients
//! of `u_bar . u*` with respect to `u_perf`, `x`, the poles, the barriers' parameters and
//! the limits.
//!
//! The systems are the ones configs build: integrator chains of order `r` in `dim`
//! dimensions (the table of the `chains!` macro) and the unicycle; each is a monomorphised
//! [`ecbf::SafetyFilter`] behind the object-safe [`DynFilter`].

use ecbf::dynamics::{IntegratorChain, System, Unicycle};
use ecbf::{FilterConfig, FilterMode, RowOptions, SafetyFilter, Shape, ShapeKind};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::args::output;

/// Register this module's class.
pub(crate) fn register(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add_class::<PySafetyFilter>()
}

fn bad(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// What one filter step returned, with plain vectors.
struct Step {
    u: Vec<f64>,
    lambda: Vec<f64>,
    delta: Vec<f64>,
    active: Vec<usize>,
    infeasible: bool,
    saturated: Vec<usize>,
    a: Vec<f64>,
    b: Vec<f64>,
}

/// The gradients of `u_bar . u*`.
struct Grads {
    u_perf: Vec<f64>,
    x: Vec<f64>,
    poles: Vec<f64>,
    params: Vec<Vec<f64>>,
    u_min: Vec<f64>,
    u_max: Vec<f64>,
}

/// A [`SafetyFilter`] of some system, with slices in and vectors out.
trait DynFilter: Send + Sync {
    fn n(&self) -> usize;
    fn inputs(&self) -> usize;
    fn step(&self, x: &[f64], u_perf: &[f64]) -> ecbf::Result<Step>;
    fn grads(&self, x: &[f64], u_perf: &[f64], u_bar: &[f64]) -> ecbf::Result<Grads>;
    fn check_start(&self, x: &[f64]) -> ecbf::Result<()>;
}

fn array<const K: usize>(name: &'static str, v: &[f64]) -> ecbf::Result<[f64; K]> {
    <[f64; K]>::try_from(v).map_err(|_| ecbf::Error::LengthMismatch {
        name,
        expected: K,
        got: v.len(),
    })
}

impl<Sys: System<N, M>, const N: usize, const M: usize> DynFilter
    for SafetyFilter<Sys, Shape, N, M>
{
    fn n(&self) -> usize {
        N
    }

    fn inputs(&self) -> usize {
        M
    }

    fn step(&self, x: &[f64], u_perf: &[f64]) -> ecbf::Result<Step> {
        let out = self.filter(&array("x", x)?, &array("u_perf", u_perf)?)?;
        Ok(Step {
            u: out.u.to_vec(),
            a: out.rows.iter().flat_map(|r| r.a).collect(),
            b: out.rows.iter().map(|r| r.b).collect(),
            lambda: out.lambda,
            delta: out.delta,
            active: out.active,
            infeasible: out.infeasible,
            saturated: out.saturated,
        })
    }

    fn grads(&self, x: &[f64], u_perf: &[f64], u_bar: &[f64]) -> ecbf::Result<Grads> {
        let x = array("x", x)?;
        let out = self.filter(&x, &array("u_perf", u_perf)?)?;
        let g = self.backward(&x, &out, &array("u_bar", u_bar)?)?;
        Ok(Grads {
            u_perf: g.u_nom.to_vec(),
            x: g.x.to_vec(),
            poles: g.poles,
            params: g.params,
            u_min: g.u_min.to_vec(),
            u_max: g.u_max.to_vec(),
        })
    }

    fn check_start(&self, x: &[f64]) -> ecbf::Result<()> {
        SafetyFilter::check_start(self, &array("x", x)?)
    }
}

/// The settings a filter is built from, as given in Python.
struct Spec {
    order: usize,
    shapes: Vec<Shape>,
    poles: Vec<f64>,
    limits: Option<(Vec<f64>, Vec<f64>)>,
    config: FilterConfig,
}

fn build<Sys: System<N, M> + 'static, const N: usize, const M: usize>(
    sys: Sys,
    spec: Spec,
) -> ecbf::Result<Box<dyn DynFilter>> {
    let f = SafetyFilter::new(sys, spec.shapes, spec.order, &spec.poles, spec.config)?;
    match spec.limits {
        None => Ok(Box::new(f)),
        Some((lo, hi)) => Ok(Box::new(
            f.with_limits(array("u_min", &lo)?, array("u_max", &hi)?)?,
        )),
    }
}

/// The integrator chains of order `r` in `d` dimensions that configs build (`n = r d`).
macro_rules! chains {
    ($dt:expr, $spec:expr, $order:expr, $dim:expr; $(($r:literal, $d:literal, $n:literal)),* $(,)?) => {
        match ($order, $dim) {
            $(($r, $d) => build::<_, $n, $d>(IntegratorChain::<$n, $d>::new($dt).map_err(bad)?, $spec).map_err(bad),)*
            (r, d) => Err(bad(format!("order = {r}, dim = {d}: no integrator chain of order {r} in {d} dimensions is built in"))),
        }
    };
}

/// SafetyFilter(shapes, params, poles, *, system="integrator", order=2, dim=2, dt=0.02,
/// substeps=1, u_min=None, u_max=None, zeta=None, fallback_zeta=1000.0, h_margin=0.0,
/// sampled_data=True, eps=0.1, pole_cap=None)
///
/// The ECBF safety filter of one system and a set of barriers. For `x' = f(x) + g(x) u`
/// and barriers `h_j` of relative degree `r`, barrier `j`'s row at a state `x` is
/// `a_j = L_g L_f^(r-1) h_j`, `b_j = L_f^r h_j + K_alpha(p_j) eta_j` (`eta_j` the
/// derivatives of `h_j - h_margin`, `K_alpha(p_j)` placing the poles `-p_j1..-p_jr`), with
/// the sampled-data condition merged in on integrator chains (`sampled_data=True`; there
/// the margin is at least `1e-10` times the barrier's rounding scale, `2e-10` for a circle).
/// `filter(x, u_perf)` solves the hard ECBF-QP `min |u - u_perf|^2` s.t. `a_j u + b_j >= 0`
/// within the limits (the slack QP for a positive `zeta`).
///
/// - `system`: `"integrator"` (a chain of order `order` in `dim` dimensions, states
///   `[position, velocity, ...]`, `dim` inputs; the default is the planar double
///   integrator, `x = (px, py, vx, vy)`) or `"unicycle"` (`x = (px, py, heading, speed)`,
///   inputs (acceleration, turn rate), `r = 2`, `substeps` RK4 steps per `dt`). `order`
///   and `dim` other than 2 are refused for the unicycle, `substeps` other than 1 for the
///   chains (their zero-order-hold map is exact).
/// - `shapes`: one name per barrier (a list) or one for all (a list of one, or a `str`):
///   `"ellipse"` (`[cx, cy, l1, l2, theta]`,
///   `l = 1 / semi-axis^2`), `"circle"` (`[cx, cy, R]`), `"ellipsoid"`, `"sphere"`,
///   `"half_plane"`, `"half_space"`, `"polygon"`; `params`: one vector per barrier.
/// - `poles`: one row of `r` poles per barrier or one row for all (finite, positive, at
///   most `pole_cap`; `None`: `0.5 / dt` for the unicycle, which has no sampled-data
///   guarantee, no cap for integrator chains).
/// - `.filter(x, u_perf) -> (u, info)`, `.backward(x, u_perf, u_bar) -> dict` (gradients
///   of `u_bar . u` in `u_perf`, `x`, `poles`, `params`, `u_min`, `u_max`),
///   `.check_start(x)` (`ValueError` unless `x` is strictly safe and every pole is at or
///   above its validity bound), and `.n`, `.inputs`, `.barriers`, `.order`.
///
/// Bad arguments raise `ValueError` naming them.
#[pyclass(name = "SafetyFilter", module = "diffcbf", frozen)]
struct PySafetyFilter {
    inner: Box<dyn DynFilter>,
    m: usize,
    r: usize,
    params: Vec<usize>,
}

fn check_len(name: &str, v: &[f64], expected: usize, what: &str) -> PyResult<()> {
    if v.len() == expected {
        Ok(())
    } else {
        Err(bad(format!(
            "{name} has {} entries, expected {expected} ({what})",
            v.len()
        )))
    }
}

#[pymethods]
impl PySafetyFilter {
    #[new]
    #[pyo3(signature = (shapes, params, poles, *, system = "integrator", order = 2, dim = 2, dt = 0.02, substeps = 1, u_min = None, u_max = None, zeta = None, fallback_zeta = 1000.0, h_margin = 0.0, sampled_data = true, eps = 0.1, pole_cap = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        shapes: &Bound<'_, PyAny>,
        params: Vec<Vec<f64>>,
        poles: Vec<Vec<f64>>,
        system: &str,
        order: usize,
        dim: usize,
        dt: f64,
        substeps: usize,
        u_min: Option<Vec<f64>>,
        u_max: Option<Vec<f64>>,
        zeta: Option<f64>,
        fallback_zeta: f64,
        h_margin: f64,
        sampled_data: bool,
        eps: f64,
        pole_cap: Option<f64>,
    ) -> PyResult<Self> {
        // One name for all barriers may be a plain `str` (which pyo3 would refuse to read
        // as a list of names).
        let shapes: Vec<String> = match shapes.cast::<PyString>() {
            Ok(name) => vec![name.to_str()?.to_owned()],
            Err(_) => shapes.extract().map_err(|_| {
                bad(format!(
                    "shapes = {}: give a shape name (str) or a list of names, one per barrier",
                    shapes.repr().map_or_else(|_| "?".into(), |r| r.to_string())
                ))
            })?,
        };
        // The unicycle has relative degree 2 and 2 inputs; the integrator chains are
        // discretised exactly, with no sub-steps. A value given for the other system is
        // refused rather than ignored.
        match system {
            "unicycle" if order != 2 => {
                return Err(bad(format!(
                    "order = {order} does not apply to system = \"unicycle\" (its barriers have relative degree 2)"
                )));
            }
            "unicycle" if dim != 2 => {
                return Err(bad(format!(
                    "dim = {dim} does not apply to system = \"unicycle\" (it moves in the plane)"
                )));
            }
            "integrator" if substeps != 1 => {
                return Err(bad(format!(
                    "substeps = {substeps} does not apply to system = \"integrator\" (its zero-order-hold map is exact; substeps are the unicycle's RK4 steps)"
                )));
            }
            _ => {}
        }
        // Without the sampled-data guarantee (the unicycle) poles are capped at 0.5 / dt by
        // default, as the config's `ecbf.pole_cap_dt` caps them; chains need no cap.
        let pole_cap = match (pole_cap, system) {
            (Some(cap), _) => cap,
            (None, "unicycle") if dt.is_finite() && dt > 0.0 => {
                trainer::config::EcbfConfig::default().pole_cap_dt / dt
            }
            (None, _) => f64::INFINITY,
        };
        if pole_cap.is_nan() || pole_cap <= 0.0 {
            return Err(bad(format!(
                "pole_cap = {pole_cap} is invalid: a positive number (1/s), or inf for no cap"
            )));
        }
        if !(fallback_zeta.is_finite() && fallback_zeta > 0.0) {
            return Err(bad(format!(
                "fallback_zeta = {fallback_zeta} is invalid: the slack weight of the infeasibility fallback must be finite and positive"
            )));
        }
        let m = params.len();
        if m == 0 {
            return Err(bad(
                "params: give one parameter vector per barrier (got none)",
            ));
        }
        if shapes.len() != m && shapes.len() != 1 {
            return Err(bad(format!(
                "shapes has {} names for {m} barriers: give one name per barrier or one for all",
                shapes.len()
            )));
        }
        let mut built = Vec::with_capacity(m);
        for (j, theta) in params.iter().enumerate() {
            let name = &shapes[if shapes.len() == 1 { 0 } else { j }];
            let kind = ShapeKind::parse(name).map_err(|e| bad(format!("shapes[{j}]: {e}")))?;
            built.push(
                Shape::new(kind, theta)
                    .map_err(|e| bad(format!("params[{j}] = {theta:?} ({name}): {e}")))?,
            );
        }
        let r = match system {
            "unicycle" => 2,
            _ => order,
        };
        if poles.len() != m && poles.len() != 1 {
            return Err(bad(format!(
                "poles has {} rows for {m} barriers: give one row of r = {r} poles per barrier or one for all",
                poles.len()
            )));
        }
        let mut flat = Vec::with_capacity(m * r);
        for j in 0..m {
            let row = &poles[if poles.len() == 1 { 0 } else { j }];
            check_len(&format!("poles[{j}]"), row, r, "the relative degree r")?;
            flat.extend_from_slice(row);
        }
        let mode = match zeta {
            Some(zeta) => FilterMode::Slack { zeta },
            None => FilterMode::Hard { fallback_zeta },
        };
        let inputs = match system {
            "unicycle" => 2,
            _ => dim,
        };
        let limits = match (u_min, u_max) {
            (None, None) => None,
            (lo, hi) => {
                let lo = lo.unwrap_or_else(|| vec![f64::NEG_INFINITY; inputs]);
                let hi = hi.unwrap_or_else(|| vec![f64::INFINITY; inputs]);
                check_len("u_min", &lo, inputs, "one per input")?;
                check_len("u_max", &hi, inputs, "one per input")?;
                Some((lo, hi))
            }
        };
        let spec = Spec {
            order: r,
            shapes: built,
            poles: flat,
            limits,
            config: FilterConfig {
                mode,
                rows: RowOptions {
                    margin: h_margin,
                    sampled_data,
                },
                eps,
                pole_cap,
            },
        };
        let params_len = params.iter().map(Vec::len).collect();
        let inner = match system {
            "integrator" => chains!(dt, spec, order, dim;
                (1, 1, 1), (2, 1, 2), (3, 1, 3), (4, 1, 4),
                (1, 2, 2), (2, 2, 4), (3, 2, 6), (4, 2, 8), (5, 2, 10), (6, 2, 12), (7, 2, 14), (8, 2, 16),
                (1, 3, 3), (2, 3, 6), (3, 3, 9), (4, 3, 12),
            )?,
            "unicycle" => {
                build::<_, 4, 2>(Unicycle::new(dt, substeps).map_err(bad)?, spec).map_err(bad)?
            }
            other => {
                return Err(bad(format!(
                    "system = {other:?}: the built-in systems are \"integrator\" and \"unicycle\""
                )));
            }
        };
        Ok(Self {
            inner,
            m,
            r,
            params: params_len,
        })
    }

    /// Filter `u_perf` at the state `x`: returns `(u, info)`.
    fn filter<'py>(
        &self,
        py: Python<'py>,
        x: Vec<f64>,
        u_perf: Vec<f64>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        let s = self.inner.step(&x, &u_perf).map_err(bad)?;
        let (m, mi) = (self.m, self.inner.inputs());
        let info = PyDict::new(py);
        info.set_item("lam", output(py, s.lambda, &[m])?)?;
        info.set_item("delta", output(py, s.delta, &[m])?)?;
        let flags = |set: &[usize], len: usize| (0..len).map(|j| set.contains(&j)).collect();
        info.set_item("active", output::<bool>(py, flags(&s.active, m), &[m])?)?;
        info.set_item(
            "saturated",
            output::<bool>(py, flags(&s.saturated, mi), &[mi])?,
        )?;
        info.set_item("infeasible", s.infeasible)?;
        info.set_item("A", output(py, s.a, &[m, mi])?)?;
        info.set_item("b", output(py, s.b, &[m])?)?;
        Ok((output(py, s.u, &[mi])?.into_any(), info))
    }

    /// Gradients of `u_bar . u*` of `filter(x, u_perf)`.
    fn backward<'py>(
        &self,
        py: Python<'py>,
        x: Vec<f64>,
        u_perf: Vec<f64>,
        u_bar: Vec<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let g = self.inner.grads(&x, &u_perf, &u_bar).map_err(bad)?;
        let (n, mi) = (self.inner.n(), self.inner.inputs());
        let d = PyDict::new(py);
        d.set_item("u_perf", output(py, g.u_perf, &[mi])?)?;
        d.set_item("x", output(py, g.x, &[n])?)?;
        d.set_item("poles", output(py, g.poles, &[self.m, self.r])?)?;
        let params = g
            .params
            .into_iter()
            .zip(&self.params)
            .map(|(p, &len)| output(py, p, &[len]))
            .collect::<PyResult<Vec<_>>>()?;
        d.set_item("params", params)?;
        d.set_item("u_min", output(py, g.u_min, &[mi])?)?;
        d.set_item("u_max", output(py, g.u_max, &[mi])?)?;
        Ok(d)
    }

    /// Raise `ValueError` unless `x` is strictly inside every safe set and every pole is at
    /// or above its validity bound at `x` (the condition of forward invariance).
    fn check_start(&self, x: Vec<f64>) -> PyResult<()> {
        self.inner.check_start(&x).map_err(bad)
    }

    /// State dimension `n`.
    #[getter]
    fn n(&self) -> usize {
        self.inner.n()
    }

    /// Input dimension.
    #[getter]
    fn inputs(&self) -> usize {
        self.inner.inputs()
    }

    /// Number of barriers `m`.
    #[getter]
    fn barriers(&self) -> usize {
        self.m
    }

    /// Relative degree `r`.
    #[getter]
    fn order(&self) -> usize {
        self.r
    }
}
