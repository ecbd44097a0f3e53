//! The rest of the pipeline: one test-time episode (`_simulate`), Algorithm 1 (`_train`)
//! and the evaluation of a trained alpha-net (`_evaluate`), over the `trainer` and `eval`
//! crates exactly as `cargo xtask simulate`, `train` and `eval` run them.
//!
//! An episode integrates `x' = f(x) + g(x) u` under zero-order hold with step `dt`: at
//! sample `t` the performance controller gives `u_perf_t`, the ECBF-QP
//! `min |u - u_perf_t|^2 (+ zeta |delta|^2)  s.t.  L_f^r h_j + L_g L_f^(r-1) h_j u +
//! K_alpha(p_j) eta_j (+ delta_j) >= 0` (with the configured margin on `h` and input
//! limits) gives `u_t`, held until `t + 1`. The continuous-time audit computes the exact
//! minimum of every `h_j` over each hold interval.
//!
//! The Python wrappers in `diffcbf/pipeline.py` turn the audit into
//! `diffcbf.SafetyViolation`; these functions only convert arguments and results. Reports
//! are the `serde` structs the command line writes as JSON, handed over as JSON text.

use std::path::{Path, PathBuf};

use alphanet::AlphaNet;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use trainer::Config;
use trainer::problem::{Problem, net_poles, problem};
use trainer::rollout::QpKind;
use trainer::sampler::Episode;
use trainer::train::{TrainState, train};

use crate::args::output;

/// Register this module's functions.
pub(crate) fn register(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add_function(wrap_pyfunction!(_simulate, module)?)?;
    module.add_function(wrap_pyfunction!(_train, module)?)?;
    module.add_function(wrap_pyfunction!(_evaluate, module)?)?;
    Ok(())
}

fn bad(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn failed(e: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(e.to_string())
}

/// The configuration from a file (`is_path`) or from TOML text.
fn config(source: &str, is_path: bool) -> PyResult<Config> {
    if is_path {
        Config::load(std::path::Path::new(source)).map_err(bad)
    } else {
        Config::from_toml_str(source).map_err(bad)
    }
}

/// `cfg` with `m` obstacles: as the command line, with as many obstacles as the config
/// obstacle `j` keeps its shape, otherwise every obstacle has the first one's shape.
fn with_obstacles(cfg: &Config, m: usize) -> PyResult<Config> {
    if m == cfg.env().obstacles.len() {
        return Ok(cfg.clone());
    }
    cfg.with(|raw| {
        let first = raw.env.obstacles[0].clone();
        raw.env.obstacles = vec![first; m];
    })
    .map_err(|e| bad(format!("env: {m} obstacles: {e}")))
}

/// Refuses an entry of `values` (the argument `name`) beyond the command line's bound
/// `trainer::config::MAX_PARAMETER` (1e12) in absolute value, as `--env`, `--x0` and `--p`
/// are refused: beyond it the filter's squares and products of states, parameters and poles
/// leave the range of f64. Non-finite entries are left to the checks that name them.
fn check_bounded(name: &str, values: &[f64]) -> PyResult<()> {
    let max = trainer::config::MAX_PARAMETER;
    match values.iter().find(|v| v.is_finite() && v.abs() > max) {
        Some(v) => Err(bad(format!(
            "{name}: {v:e} is beyond {max:e} in absolute value (in {values:?})"
        ))),
        None => Ok(()),
    }
}

/// The poles of the episode, `m x r`: from the net, or `p` for every obstacle after the
/// checks of the command line (length `r`, positive, at or above the validity bounds at
/// the start).
fn episode_poles(
    problem: &dyn Problem,
    episode: &Episode,
    poles: Option<Vec<f64>>,
    model: Option<PathBuf>,
) -> PyResult<Vec<f64>> {
    let cfg = problem.config();
    let (r, m) = (cfg.order(), episode.envs.len());
    match (model, poles) {
        (Some(path), None) => {
            let net = AlphaNet::load_json(&path).map_err(bad)?;
            trainer::train::check_net(cfg, &net)
                .map_err(|e| bad(format!("{}: {e}", path.display())))?;
            let mut ws: Vec<_> = (0..m).map(|_| net.workspace()).collect();
            let mut p = vec![0.0; m * r];
            net_poles(problem, &net, episode, &mut ws, &mut p).map_err(failed)?;
            Ok(p)
        }
        (None, Some(p)) => {
            check_bounded("poles", &p)?;
            if p.len() != r {
                return Err(bad(format!(
                    "poles: the system has relative degree r = {r}, got {} pole(s) {p:?}",
                    p.len()
                )));
            }
            if let Some(v) = p.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(bad(format!(
                    "poles: poles must be finite and positive, got {v} in {p:?}"
                )));
            }
            let cap = cfg.pole_cap();
            if let Some(i) = p.iter().position(|v| *v > cap) {
                return Err(bad(format!(
                    "poles: p{} = {} exceeds the pole cap {cap} of this system (ecbf.pole_cap_dt / task.dt: faster poles are unsafe between samples)",
                    i + 1,
                    p[i]
                )));
            }
            for (j, e) in episode.envs.iter().enumerate() {
                let eta0 = problem.eta0(j, e, &episode.x0).map_err(bad)?;
                for i in 1..=r {
                    let b = ecbf::validity_bound(i, &eta0, &p, cfg.ecbf().eps)
                        .map_err(|err| bad(format!("poles for obstacle #{}: {err}", j + 1)))?;
                    if p[i - 1] < b {
                        return Err(bad(format!(
                            "poles: p{i} = {} is below its validity bound b{i} = {b:.6} for obstacle #{} (forward invariance needs p_i >= b_i)",
                            p[i - 1],
                            j + 1
                        )));
                    }
                }
            }
            Ok(p.repeat(m))
        }
        (Some(_), Some(_)) => Err(bad("give either poles or model_path, not both")),
        (None, None) => Err(bad("give poles=[p1, .., pr] or model_path=FILE")),
    }
}

/// One test-time episode, as `cargo xtask simulate` runs it; see `diffcbf.simulate`.
/// Without `envs` and `x0` the episode is test episode `test_episode` of the config (the
/// `eval.experiments` episodes `cargo xtask eval` evaluates).
#[pyfunction]
#[pyo3(signature = (config_source, config_is_path, envs, x0, poles, model, slack, test_episode))]
#[allow(clippy::too_many_arguments)]
fn _simulate<'py>(
    py: Python<'py>,
    config_source: &str,
    config_is_path: bool,
    envs: Option<Vec<Vec<f64>>>,
    x0: Option<Vec<f64>>,
    poles: Option<Vec<f64>>,
    model: Option<PathBuf>,
    slack: bool,
    test_episode: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let cfg = config(config_source, config_is_path)?;
    let (envs, x0) = match (envs, x0) {
        (Some(envs), Some(x0)) => (envs, x0),
        (None, None) => {
            let mut set = eval::protocol::test_set(&cfg).map_err(failed)?;
            let count = set.len();
            if test_episode >= count {
                return Err(bad(format!(
                    "test_episode = {test_episode} is invalid: the config's test set has {count} episodes (eval.experiments)"
                )));
            }
            let e = set.swap_remove(test_episode);
            (e.envs, e.x0)
        }
        _ => {
            return Err(bad(
                "give both env and x0, or neither (a test episode of the config)",
            ));
        }
    };
    if envs.is_empty() {
        return Err(bad("env: give at least one obstacle"));
    }
    for (j, v) in envs.iter().enumerate() {
        check_bounded(&format!("env[{j}]"), v)?;
    }
    check_bounded("x0", &x0)?;
    let cfg = with_obstacles(&cfg, envs.len())?;
    let n = cfg.state_dim();
    let problem = problem(&cfg).map_err(bad)?;
    for (j, v) in envs.iter().enumerate() {
        trainer::sampler::barrier(&cfg, j, v)
            .map_err(|err| bad(format!("env[{j}] = {v:?}: {err}")))?;
    }
    if x0.len() != n {
        return Err(bad(format!(
            "x0: the config's system has n = {n} states, got {} in {x0:?}",
            x0.len()
        )));
    }
    if let Some(v) = x0.iter().find(|v| !v.is_finite()) {
        return Err(bad(format!(
            "x0: entries must be finite, got {v} in {x0:?}"
        )));
    }
    if let Some(why) = trainer::problem::start_refusal(&*problem, &envs, &x0)
        .map_err(|err| bad(format!("x0 = {x0:?}: {err}")))?
    {
        return Err(bad(format!("x0 {why}")));
    }
    let episode = Episode { envs, x0 };
    let p = episode_poles(&*problem, &episode, poles, model)?;
    let kind = if slack { QpKind::Slack } else { QpKind::Hard };
    let (out, audit, tr) = py
        .detach(|| -> trainer::Result<_> {
            let mut rollout = problem.rollout()?;
            let out = rollout.forward(&episode, &p, kind)?;
            let audit = rollout.audit()?;
            Ok((out, audit, rollout.trajectory()))
        })
        .map_err(failed)?;
    let steps = cfg.steps();
    let (mi, m) = (tr.inputs, tr.obstacles);
    let t: Vec<f64> = (0..=steps).map(|k| k as f64 * cfg.dt()).collect();
    let d = PyDict::new(py);
    d.set_item("t", output(py, t, &[steps + 1])?)?;
    d.set_item("x", output(py, tr.states, &[steps + 1, n])?)?;
    d.set_item("u_perf", output(py, tr.u_perf, &[steps, mi])?)?;
    d.set_item("u", output(py, tr.u, &[steps, mi])?)?;
    d.set_item("delta", output(py, tr.delta, &[steps, m])?)?;
    d.set_item("h", output(py, tr.h, &[steps + 1, m])?)?;
    d.set_item("poles", output(py, p, &[m, cfg.order()])?)?;
    d.set_item("loss", out.loss)?;
    d.set_item("state_cost", out.state_cost)?;
    d.set_item("slack_cost", out.slack_cost)?;
    d.set_item("infeasible_steps", out.infeasible_steps)?;
    d.set_item("min_h", audit.min_h)?;
    d.set_item("min_h_step", audit.step)?;
    d.set_item("min_h_time", audit.time)?;
    d.set_item("min_h_obstacle", audit.obstacle)?;
    d.set_item("audit_exact", audit.exact)?;
    d.set_item("violation", audit.min_h < 0.0)?;
    Ok(d)
}

/// Algorithm 1 into `out` (a new run) as `cargo xtask train --config .. --out ..` runs it;
/// returns the JSON text of the per-iteration reports (the lines of `log.jsonl`) and the
/// number of iterations done. See `diffcbf.train`.
#[pyfunction]
#[pyo3(signature = (config_source, config_is_path, out, iterations))]
fn _train(
    py: Python<'_>,
    config_source: &str,
    config_is_path: bool,
    out: PathBuf,
    iterations: Option<usize>,
) -> PyResult<(String, usize)> {
    crate::batch::check_threads()?;
    let cfg = config(config_source, config_is_path)?;
    let cfg = match iterations {
        Some(n) => cfg
            .with(|r| r.train.iterations = n)
            .map_err(|e| bad(format!("iterations: {e}")))?,
        None => cfg,
    };
    let files = trainer::train::RunFiles::in_dir(&out);
    if let Some(existing) = files.all().into_iter().find(|p| p.exists()) {
        return Err(bad(format!(
            "out_dir {} already holds a training run ({} exists): choose a new directory",
            out.display(),
            existing.display()
        )));
    }
    let state = TrainState::new(&cfg).map_err(bad)?;
    let (state, reports) = py
        .detach(|| train(&cfg, state, Some(&out), |_| {}))
        .map_err(|e| match e {
            // Properties of the config (the fields are named), as the CLI's exit 2.
            trainer::Error::Config { .. } | trainer::Error::NoGradient { .. } => bad(e),
            other => failed(other),
        })?;
    let json = serde_json::to_string(&reports).map_err(failed)?;
    Ok((json, state.iteration))
}

/// The evaluation of `cargo xtask eval`, written under `out`; returns the JSON text of the
/// scenario report (`eval.json`) and of the per-episode records (`episodes.json`). See
/// `diffcbf.evaluate`.
#[pyfunction]
#[pyo3(signature = (config_source, config_is_path, model, out, name, check_out, force))]
#[allow(clippy::too_many_arguments)]
fn _evaluate(
    py: Python<'_>,
    config_source: &str,
    config_is_path: bool,
    model: PathBuf,
    out: PathBuf,
    name: &str,
    check_out: bool,
    force: bool,
) -> PyResult<(String, String)> {
    crate::batch::check_threads()?;
    if check_out {
        // As `cargo xtask eval --out`: never into a file or over an input (even forced),
        // and into a directory that holds files only when forced.
        let mut inputs = vec![("model_path", model.as_path())];
        if config_is_path {
            inputs.push(("config", Path::new(config_source)));
        }
        eval::outputs::check_out("out_dir", &out, true, &inputs)
            .and_then(|()| eval::outputs::check_fresh("out_dir", &out, force, "pass force=True"))
            .map_err(bad)?;
    }
    let cfg = config(config_source, config_is_path)?;
    let net = AlphaNet::load_json(&model).map_err(bad)?;
    eval::protocol::check_net(&cfg, &net).map_err(|e| bad(format!("{}: {e}", model.display())))?;
    let table = eval::Table1Config::embedded().map_err(failed)?;
    let (optimum, constant) = (table.optimum().clone(), *table.constant());
    let report = py
        .detach(|| eval::evaluate(name, &cfg, &net, &optimum, &constant, &out, &mut |_| {}))
        .map_err(|e| match e {
            eval::Error::NetMismatch { .. } | eval::Error::Io { .. } => bad(e),
            other => failed(other),
        })?;
    let episodes = std::fs::read_to_string(out.join("episodes.json"))
        .map_err(|e| failed(format!("{}: {e}", out.join("episodes.json").display())))?;
    let json = serde_json::to_string(&report).map_err(failed)?;
    Ok((json, episodes))
}
