//! Experiment configuration: a TOML file (`configs/*.toml`) parsed with
//! `deny_unknown_fields` into [`RawConfig`], then validated once into [`Config`], a type
//! that cannot hold an invalid value. Every error names the field and the value.
//!
//! The defaults are those of DESIGN section 3 (goal `(1, 0)`, start box
//! `[-1.2, -0.8] x [-0.2, 0.2]`, `dt = 0.02`, horizon 8 s, `zeta = 1e3`,
//! `lambda_delta = 1e2`, `eps = 0.1`, 100 iterations x 30 environments, Adam 1e-3).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// The system: a planar chain of integrators of order `order` (DESIGN 2.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemConfig {
    /// Order `r` of the chain (2: double integrator, 4: quadruple integrator).
    pub order: usize,
}

/// The task: goal, start distribution, time grid and cost weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskConfig {
    /// Goal position; higher derivatives of the goal are zero.
    pub goal: [f64; 2],
    /// Lower corner of the uniform start box for the position (higher derivatives zero).
    pub start_low: [f64; 2],
    /// Upper corner of the uniform start box.
    pub start_high: [f64; 2],
    /// Control period and integration step `dt` in seconds.
    pub dt: f64,
    /// Episode length in seconds; the episode has `round(horizon / dt)` steps.
    pub horizon: f64,
    /// Reference step of the loss normalisation `dt / dt_ref` (DESIGN 2.7).
    pub dt_ref: f64,
    /// Diagonal of the LQR state weight `Q_lqr` (a single value is broadcast).
    pub q_lqr: Vec<f64>,
    /// Diagonal of the LQR input weight `R_lqr` (a single value is broadcast).
    pub r_lqr: Vec<f64>,
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            goal: [1.0, 0.0],
            start_low: [-1.2, -0.2],
            start_high: [-0.8, 0.2],
            dt: 0.02,
            horizon: 8.0,
            dt_ref: 0.1,
            q_lqr: vec![1.0],
            r_lqr: vec![1.0],
        }
    }
}

/// The distribution `P_e` of one ellipse obstacle (DESIGN 3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObstacleConfig {
    /// Mean of the centre.
    pub center_mean: [f64; 2],
    /// Standard deviation of each centre coordinate.
    pub center_std: f64,
    /// Mean of `l1` and `l2` (`l_i = 1 / a_i^2` for semi-axes `a_i`).
    pub l_mean: f64,
    /// Standard deviation of `l1` and `l2`.
    pub l_std: f64,
    /// Lower truncation of `l1`, `l2`.
    pub l_min: f64,
    /// Upper truncation of `l1`, `l2`.
    pub l_max: f64,
    /// Mean of the orientation `theta` (radians).
    pub theta_mean: f64,
    /// Standard deviation of `theta`.
    pub theta_std: f64,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        Self {
            center_mean: [0.0, 0.0],
            center_std: 0.15,
            l_mean: 6.0,
            l_std: 1.5,
            l_min: 3.0,
            l_max: 12.0,
            theta_mean: 0.0,
            theta_std: std::f64::consts::FRAC_PI_4,
        }
    }
}

/// The environment sampler: obstacles and the rejection rule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// One distribution per obstacle (at least one).
    pub obstacles: Vec<ObstacleConfig>,
    /// Reject draws where `h` at the start or at the goal is below this value.
    pub min_h_start_goal: f64,
    /// Give up (with an error) after this many rejected draws in a row.
    pub max_rejections: usize,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            obstacles: vec![ObstacleConfig::default()],
            min_h_start_goal: 0.1,
            max_rejections: 10_000,
        }
    }
}

/// ECBF and QP parameters (DESIGN 2.3, 2.5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EcbfConfig {
    /// Margin `eps` of the validity bounds `b_i`.
    pub eps: f64,
    /// Margin on `h` for sampled-data safety: the filter enforces the ECBF condition on
    /// `h - h_margin`, so that the held input cannot dip `h` below zero between samples.
    pub h_margin: f64,
    /// Slack weight `zeta` of the training QP.
    pub zeta: f64,
    /// Weight `lambda_delta` of the slack penalty in the loss.
    pub lambda_delta: f64,
}

impl Default for EcbfConfig {
    fn default() -> Self {
        Self {
            eps: 0.1,
            h_margin: 1e-3,
            zeta: 1e3,
            lambda_delta: 1e2,
        }
    }
}

/// The alpha-net architecture and initialisation (DESIGN 2.4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// Hidden layer sizes.
    pub hidden: Vec<usize>,
    /// Weights and biases are initialised uniform in `(0, init_scale)`.
    pub init_scale: f64,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            hidden: vec![100, 100],
            init_scale: 0.04,
        }
    }
}

/// Algorithm 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Number of Adam steps.
    pub iterations: usize,
    /// Environments sampled per iteration.
    pub envs: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Seed of the network initialisation and of the training samples.
    pub seed: u64,
    /// Write a checkpoint every this many iterations (and at the end).
    pub checkpoint_every: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            iterations: 100,
            envs: 30,
            learning_rate: 1e-3,
            seed: 0,
            checkpoint_every: 10,
        }
    }
}

/// Evaluation protocol (DESIGN 2.8).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Number of test experiments.
    pub experiments: usize,
    /// Number of subtasks the experiments are split into.
    pub subtasks: usize,
    /// Seed of the test samples; must differ from the training seed.
    pub seed: u64,
    /// Random valid baseline: `p_i ~ U[b_i, b_i + random_width]`.
    pub random_width: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            experiments: 200,
            subtasks: 4,
            seed: 1_000_003,
            random_width: 5.0,
        }
    }
}

/// The file as written: every section but `[system]` may be omitted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    /// `[system]`.
    pub system: SystemConfig,
    /// `[task]`.
    #[serde(default)]
    pub task: TaskConfig,
    /// `[env]`.
    #[serde(default)]
    pub env: EnvConfig,
    /// `[ecbf]`.
    #[serde(default)]
    pub ecbf: EcbfConfig,
    /// `[net]`.
    #[serde(default)]
    pub net: NetConfig,
    /// `[train]`.
    #[serde(default)]
    pub train: TrainConfig,
    /// `[eval]`.
    #[serde(default)]
    pub eval: EvalConfig,
}

/// A validated configuration. Construct it with [`Config::from_toml_str`],
/// [`Config::load`] or [`Config::validate`]; its fields cannot be changed afterwards
/// without validating again ([`Config::with`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    raw: RawConfig,
    steps: usize,
    q_lqr: Vec<f64>,
    r_lqr: Vec<f64>,
}

/// Largest chain order accepted (the ECBF crate's stack buffers are sized for it).
pub const MAX_ORDER: usize = 8;

fn invalid(field: &str, value: impl std::fmt::Display, why: &str) -> Error {
    Error::Config {
        field: field.to_owned(),
        value: value.to_string(),
        reason: why.to_owned(),
    }
}

fn finite(field: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(invalid(field, v, "must be finite"))
    }
}

fn positive(field: &str, v: f64) -> Result<f64> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(invalid(field, v, "must be positive"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<f64> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(invalid(field, v, "must be non-negative"))
    }
}

fn diag(field: &str, v: &[f64], len: usize, allow_zero: bool) -> Result<Vec<f64>> {
    let out = match v.len() {
        1 => vec![v[0]; len],
        l if l == len => v.to_vec(),
        l => {
            return Err(invalid(
                field,
                format!("{v:?}"),
                &format!("needs 1 or {len} entries, got {l}"),
            ));
        }
    };
    for (i, &x) in out.iter().enumerate() {
        let name = format!("{field}[{i}]");
        if allow_zero {
            non_negative(&name, x)?;
        } else {
            positive(&name, x)?;
        }
    }
    Ok(out)
}

impl Config {
    /// Parses and validates a TOML document.
    ///
    /// # Example
    /// ```
    /// let cfg = trainer::Config::from_toml_str("[system]\norder = 2\n").unwrap();
    /// assert_eq!(cfg.order(), 2);
    /// assert_eq!(cfg.steps(), 400);
    /// ```
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| Error::Toml(e.to_string()))?;
        Self::validate(raw)
    }

    /// Reads, parses and validates a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            Error::Toml(m) => Error::Toml(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// Validates a parsed file.
    pub fn validate(raw: RawConfig) -> Result<Self> {
        let r = raw.system.order;
        if r == 0 || r > MAX_ORDER {
            return Err(invalid(
                "system.order",
                r,
                &format!("must be in 1..={MAX_ORDER}"),
            ));
        }
        let t = &raw.task;
        for (i, v) in t.goal.iter().enumerate() {
            finite(&format!("task.goal[{i}]"), *v)?;
        }
        for i in 0..2 {
            finite(&format!("task.start_low[{i}]"), t.start_low[i])?;
            finite(&format!("task.start_high[{i}]"), t.start_high[i])?;
            if t.start_low[i] > t.start_high[i] {
                return Err(invalid(
                    &format!("task.start_high[{i}]"),
                    t.start_high[i],
                    &format!("must be >= task.start_low[{i}] = {}", t.start_low[i]),
                ));
            }
        }
        positive("task.dt", t.dt)?;
        positive("task.horizon", t.horizon)?;
        positive("task.dt_ref", t.dt_ref)?;
        let steps_f = (t.horizon / t.dt).round();
        if !(1.0..=1e7).contains(&steps_f) {
            return Err(invalid(
                "task.horizon",
                t.horizon,
                &format!("gives {steps_f} steps of dt = {}; need 1..=1e7", t.dt),
            ));
        }
        let n = 2 * r;
        let q_lqr = diag("task.q_lqr", &t.q_lqr, n, true)?;
        let r_lqr = diag("task.r_lqr", &t.r_lqr, 2, false)?;

        let e = &raw.env;
        if e.obstacles.is_empty() {
            return Err(invalid(
                "env.obstacles",
                "[]",
                "needs at least one obstacle",
            ));
        }
        for (j, o) in e.obstacles.iter().enumerate() {
            let f = |s: &str| format!("env.obstacles[{j}].{s}");
            finite(&f("center_mean[0]"), o.center_mean[0])?;
            finite(&f("center_mean[1]"), o.center_mean[1])?;
            non_negative(&f("center_std"), o.center_std)?;
            finite(&f("l_mean"), o.l_mean)?;
            non_negative(&f("l_std"), o.l_std)?;
            positive(&f("l_min"), o.l_min)?;
            positive(&f("l_max"), o.l_max)?;
            if o.l_min > o.l_max {
                return Err(invalid(
                    &f("l_max"),
                    o.l_max,
                    &format!("must be >= l_min = {}", o.l_min),
                ));
            }
            finite(&f("theta_mean"), o.theta_mean)?;
            non_negative(&f("theta_std"), o.theta_std)?;
        }
        non_negative("env.min_h_start_goal", e.min_h_start_goal)?;
        if e.max_rejections == 0 {
            return Err(invalid("env.max_rejections", 0, "must be at least 1"));
        }

        let c = &raw.ecbf;
        positive("ecbf.eps", c.eps)?;
        non_negative("ecbf.h_margin", c.h_margin)?;
        if c.h_margin >= e.min_h_start_goal && e.min_h_start_goal > 0.0 {
            return Err(invalid(
                "ecbf.h_margin",
                c.h_margin,
                &format!(
                    "must be below env.min_h_start_goal = {} (the start must be strictly safe)",
                    e.min_h_start_goal
                ),
            ));
        }
        positive("ecbf.zeta", c.zeta)?;
        non_negative("ecbf.lambda_delta", c.lambda_delta)?;

        let net = &raw.net;
        if let Some(i) = net.hidden.iter().position(|&h| h == 0) {
            return Err(invalid(
                &format!("net.hidden[{i}]"),
                0,
                "must be at least 1",
            ));
        }
        positive("net.init_scale", net.init_scale)?;

        let tr = &raw.train;
        if tr.envs == 0 {
            return Err(invalid("train.envs", 0, "must be at least 1"));
        }
        positive("train.learning_rate", tr.learning_rate)?;
        if tr.checkpoint_every == 0 {
            return Err(invalid("train.checkpoint_every", 0, "must be at least 1"));
        }

        let ev = &raw.eval;
        if ev.subtasks == 0 {
            return Err(invalid("eval.subtasks", 0, "must be at least 1"));
        }
        if ev.experiments == 0 || !ev.experiments.is_multiple_of(ev.subtasks) {
            return Err(invalid(
                "eval.experiments",
                ev.experiments,
                &format!(
                    "must be a positive multiple of eval.subtasks = {}",
                    ev.subtasks
                ),
            ));
        }
        if ev.seed == tr.seed {
            return Err(invalid(
                "eval.seed",
                ev.seed,
                "must differ from train.seed (test episodes must be disjoint from training)",
            ));
        }
        non_negative("eval.random_width", ev.random_width)?;

        Ok(Self {
            steps: steps_f as usize,
            q_lqr,
            r_lqr,
            raw,
        })
    }

    /// Applies `edit` to a copy of the raw configuration and validates the result (used for
    /// command-line overrides such as `--iterations`).
    pub fn with(&self, edit: impl FnOnce(&mut RawConfig)) -> Result<Self> {
        let mut raw = self.raw.clone();
        edit(&mut raw);
        Self::validate(raw)
    }

    /// The configuration as parsed (read-only).
    pub fn raw(&self) -> &RawConfig {
        &self.raw
    }

    /// The resolved configuration as TOML, every default written out.
    pub fn to_toml(&self) -> String {
        // Invariant: RawConfig holds only TOML-representable values (no maps with
        // non-string keys, no NaN after validation).
        toml::to_string_pretty(&self.raw).expect("a validated config serialises")
    }

    /// Chain order `r`.
    pub fn order(&self) -> usize {
        self.raw.system.order
    }
    /// State dimension `n = 2 r`.
    pub fn state_dim(&self) -> usize {
        2 * self.raw.system.order
    }
    /// Number of control steps per episode.
    pub fn steps(&self) -> usize {
        self.steps
    }
    /// Control period.
    pub fn dt(&self) -> f64 {
        self.raw.task.dt
    }
    /// Diagonal of `Q_lqr`, length `n`.
    pub fn q_lqr(&self) -> &[f64] {
        &self.q_lqr
    }
    /// Diagonal of `R_lqr`, length 2.
    pub fn r_lqr(&self) -> &[f64] {
        &self.r_lqr
    }
    /// The task section.
    pub fn task(&self) -> &TaskConfig {
        &self.raw.task
    }
    /// The environment section.
    pub fn env(&self) -> &EnvConfig {
        &self.raw.env
    }
    /// The ECBF section.
    pub fn ecbf(&self) -> &EcbfConfig {
        &self.raw.ecbf
    }
    /// The network section.
    pub fn net(&self) -> &NetConfig {
        &self.raw.net
    }
    /// The training section.
    pub fn train(&self) -> &TrainConfig {
        &self.raw.train
    }
    /// The evaluation section.
    pub fn eval(&self) -> &EvalConfig {
        &self.raw.eval
    }
    /// The goal state `x_goal` (position from the config, higher derivatives zero).
    pub fn x_goal(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.state_dim()];
        x[..2].copy_from_slice(&self.raw.task.goal);
        x
    }
}
