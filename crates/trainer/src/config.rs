//! Experiment configuration: a TOML file (`configs/*.toml`) parsed with
//! `deny_unknown_fields` into [`RawConfig`], then validated once into [`Config`], a type
//! that cannot hold an invalid value. Every error names the field and the value.
//!
//! Sections (every one but `[system]` may be omitted; the defaults are the paper
//! reproduction's: the planar double integrator, goal `(1, 0)`, start box
//! `[-1.2, -0.8] x [-0.2, 0.2]`, `dt = 0.02`, horizon 8 s, one ellipse, `zeta = 1e3`,
//! `lambda_delta = 1e2`, `eps = 0.1`, 100 iterations x 30 environments, Adam 1e-3):
//!
//! * `[system]`: `kind = "integrator"` (a chain of `order` integrators in `dim` dimensions,
//!   exact zero-order hold), `"unicycle"` (`[px, py, theta, v]`, input `[a, omega]`) or
//!   `"drag"` (a point mass with drag in `dim` dimensions); `substeps` (RK4 substeps of the
//!   nonlinear systems); optional input limits `u_min`, `u_max`.
//! * `[controller]`: the performance controller (`"lqr"` for the integrator and drag
//!   systems, `"unicycle"` for the unicycle, with its gains).
//! * `[task]`: goal position, start box (of the position, or of the whole state), time grid,
//!   LQR weights, loss weights.
//! * `[env]`: the obstacle distributions (one table per obstacle; `shape` picks the barrier).
//! * `[ecbf]`, `[net]`, `[train]`, `[eval]`.
//!
//! Sizes are bounded (documented constants below) so that no file can make the programs
//! allocate without limit or loop forever. Magnitudes are bounded too, so that no accepted
//! value overflows the filter's arithmetic later (squares of positions, products of gains):
//! positions, velocities, lengths, angles, margins and controller gains are at most
//! [`MAX_MAGNITUDE`] in absolute value, the ellipse weights `l` are in
//! `[MIN_WEIGHT, MAX_PARAMETER]`, and weights and scales (LQR and loss weights, `zeta`,
//! `lambda_delta`, `dt_ref`, the drag's `sigma`) are 0 where allowed or in
//! `[MIN_WEIGHT, MAX_WEIGHT]`.

use std::path::Path;

use ecbf::ShapeKind;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Largest chain order accepted.
pub const MAX_ORDER: usize = 8;
/// Largest number of control steps per episode.
pub const MAX_STEPS: usize = 1_000_000;
/// Largest number of obstacles per episode.
pub const MAX_OBSTACLES: usize = diffqp::M_MAX;
/// Largest `steps x obstacles` (the tape of one rollout).
pub const MAX_TAPE: usize = 4_000_000;
/// Largest `train.iterations`.
pub const MAX_ITERATIONS: usize = 10_000_000;
/// Largest `train.envs`.
pub const MAX_ENVS: usize = 100_000;
/// Largest `eval.experiments`.
pub const MAX_EXPERIMENTS: usize = 1_000_000;
/// Largest `env.max_rejections`.
pub const MAX_REJECTIONS: usize = 1_000_000;
/// Largest absolute value of a position, velocity, length, angle, margin or gain.
pub const MAX_MAGNITUDE: f64 = 1e6;
/// Largest ellipse or ellipsoid weight `l = 1 / a^2` (semi-axes down to 1e-6), and the
/// bound on every number of a command-line list (`--env`, `--x0`, `--p`).
pub const MAX_PARAMETER: f64 = 1e12;
/// Smallest positive weight or scale.
pub const MIN_WEIGHT: f64 = 1e-9;
/// Largest weight or scale.
pub const MAX_WEIGHT: f64 = 1e9;
/// Largest `net.init_scale`.
pub const MAX_INIT_SCALE: f64 = 1e3;
/// Shortest half-plane normal.
pub const MIN_NORMAL: f64 = 1e-6;

/// Which system.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SystemKind {
    /// A chain of integrators (`order`, `dim`), stepped exactly.
    #[default]
    Integrator,
    /// The dynamically extended unicycle.
    Unicycle,
    /// A point mass with drag in `dim` dimensions.
    Drag,
}

/// Drag coefficients of the `"drag"` system.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DragConfig {
    /// Linear coefficient `c_lin` (1/s).
    pub c_lin: f64,
    /// Quadratic coefficient `c_quad` (1/m).
    pub c_quad: f64,
    /// Smoothing speed `sigma` (m/s).
    pub sigma: f64,
}

impl Default for DragConfig {
    fn default() -> Self {
        let d = dynamics::Drag::default();
        Self {
            c_lin: d.c_lin,
            c_quad: d.c_quad,
            sigma: d.sigma,
        }
    }
}

/// `[system]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemConfig {
    /// The system kind.
    #[serde(default)]
    pub kind: SystemKind,
    /// Order `r` of an integrator chain (2: double, 4: quadruple integrator).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub order: Option<usize>,
    /// Spatial dimension of the integrator chain or the drag point mass (2 or 3).
    #[serde(default = "default_dim")]
    pub dim: usize,
    /// RK4 substeps per control period (nonlinear systems).
    #[serde(default = "default_substeps")]
    pub substeps: usize,
    /// Lower input limits (length = input dimension; `-inf` allowed); with `u_max`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u_min: Option<Vec<f64>>,
    /// Upper input limits.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u_max: Option<Vec<f64>>,
    /// Drag coefficients (`kind = "drag"`).
    #[serde(default)]
    pub drag: DragConfig,
}

fn default_dim() -> usize {
    2
}

fn default_substeps() -> usize {
    1
}

/// Which performance controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Continuous-time LQR of the linearisation at the goal.
    Lqr,
    /// The unicycle's go-to-goal law.
    Unicycle,
}

/// `[controller]`: the kind (default: LQR, or the go-to-goal law for the unicycle) and the
/// unicycle law's gains.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// The kind; omitted: the system's default.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kind: Option<ControllerKind>,
    /// Unicycle: speed gain `k_v` (1/s).
    pub k_v: f64,
    /// Unicycle: speed tracking gain `k_a` (1/s).
    pub k_a: f64,
    /// Unicycle: heading gain `k_omega` (1/s).
    pub k_omega: f64,
    /// Unicycle: speed limit of the desired speed (m/s).
    pub v_max: f64,
    /// Unicycle: smoothing distance of the heading law (m).
    pub rho: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        let g = dynamics::UnicycleGains::default();
        Self {
            kind: None,
            k_v: g.k_v,
            k_a: g.k_a,
            k_omega: g.k_omega,
            v_max: g.v_max,
            rho: g.rho,
        }
    }
}

/// `[task]`: goal, start distribution, time grid and cost weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskConfig {
    /// Goal position (length = position dimension); the rest of the goal state is zero.
    pub goal: Vec<f64>,
    /// Lower corner of the uniform start box: of the position (the rest of the state
    /// starts at zero), or of the whole state (length = state dimension).
    pub start_low: Vec<f64>,
    /// Upper corner of the start box (same length as `start_low`).
    pub start_high: Vec<f64>,
    /// Control period `dt` in seconds.
    pub dt: f64,
    /// Episode length in seconds, a whole number of steps of `dt` (to a relative `1e-9`);
    /// the episode has `round(horizon / dt)` steps.
    pub horizon: f64,
    /// Reference step of the loss normalisation `dt / dt_ref`.
    pub dt_ref: f64,
    /// Diagonal of the LQR state weight (one value is broadcast).
    pub q_lqr: Vec<f64>,
    /// Diagonal of the LQR input weight (one value is broadcast).
    pub r_lqr: Vec<f64>,
    /// Diagonal weights `w` of the loss `sum_i w_i (x_i - x_goal,i)^2` (one value is
    /// broadcast; e.g. zero on a unicycle's heading).
    pub loss_weights: Vec<f64>,
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            goal: vec![1.0, 0.0],
            start_low: vec![-1.2, -0.2],
            start_high: vec![-0.8, 0.2],
            dt: 0.02,
            horizon: 8.0,
            dt_ref: 0.1,
            q_lqr: vec![1.0],
            r_lqr: vec![1.0],
            loss_weights: vec![1.0],
        }
    }
}

/// The distribution of one obstacle. Which fields are read depends on `shape`:
///
/// | shape | parameters drawn |
/// |---|---|
/// | `ellipse` | centre `~ N(center_mean, center_std^2 I)`, `l1, l2 ~ N(l_mean, l_std^2)` truncated to `[l_min, l_max]`, `theta ~ N(theta_mean, theta_std^2)` |
/// | `ellipsoid` | centre, `l1, l2, l3` as above |
/// | `circle`, `sphere` | centre, radius `~ N(radius_mean, radius_std^2)` truncated to `[radius_min, radius_max]` |
/// | `half_plane`, `half_space` | normal `normal` (fixed), offset `~ N(offset_mean, offset_std^2)` |
/// | `polygon` | `vertices` (relative to the centre, counter-clockwise) shifted by the centre |
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObstacleConfig {
    /// Barrier shape (`ellipse`, `ellipsoid`, `circle`, `sphere`, `half_plane`,
    /// `half_space`, `polygon`).
    pub shape: String,
    /// Mean of the centre (length = position dimension).
    pub center_mean: Vec<f64>,
    /// Standard deviation of each centre coordinate.
    pub center_std: f64,
    /// Mean of the weights `l_i = 1 / a_i^2` (ellipse, ellipsoid).
    pub l_mean: f64,
    /// Standard deviation of the weights.
    pub l_std: f64,
    /// Lower truncation of the weights.
    pub l_min: f64,
    /// Upper truncation of the weights.
    pub l_max: f64,
    /// Mean of the orientation `theta` (ellipse, radians).
    pub theta_mean: f64,
    /// Standard deviation of `theta`.
    pub theta_std: f64,
    /// Mean radius (circle, sphere).
    pub radius_mean: f64,
    /// Standard deviation of the radius.
    pub radius_std: f64,
    /// Lower truncation of the radius.
    pub radius_min: f64,
    /// Upper truncation of the radius.
    pub radius_max: f64,
    /// Normal of a wall (half-plane, half-space), pointing to the safe side.
    pub normal: Vec<f64>,
    /// Mean of the wall offset (safe side `n . y >= offset |n|`).
    pub offset_mean: f64,
    /// Standard deviation of the offset.
    pub offset_std: f64,
    /// Polygon vertices `[x0, y0, x1, y1, ...]` relative to the centre.
    pub vertices: Vec<f64>,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        Self {
            shape: "ellipse".to_owned(),
            center_mean: vec![0.0, 0.0],
            center_std: 0.15,
            l_mean: 6.0,
            l_std: 1.5,
            l_min: 3.0,
            l_max: 12.0,
            theta_mean: 0.0,
            theta_std: std::f64::consts::FRAC_PI_4,
            radius_mean: 0.4,
            radius_std: 0.05,
            radius_min: 0.2,
            radius_max: 0.6,
            normal: vec![0.0, 1.0],
            offset_mean: -0.5,
            offset_std: 0.0,
            vertices: Vec::new(),
        }
    }
}

/// `[env]`: the obstacles and the rejection rule.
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

/// `[ecbf]`: ECBF and QP parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EcbfConfig {
    /// Margin `eps` of the validity bounds `b_i = max(-v_(i-1)'/v_(i-1), 0) + eps` (default
    /// 0.1, positive): every pole is at least `eps`. A pole clamped to a bound whose first
    /// term is active leaves `v_i(0) = eps v_(i-1)(0)`, so a small `eps` makes the next
    /// bound large: on chains of order 3 and more with moving starts the clamped poles can
    /// then cascade (measured on the quadruple integrator with start speeds up to 0.3 m/s:
    /// poles up to 1e5 with `eps = 0.1`, 1e3 with 0.5, at most 42.2 with 2).
    pub eps: f64,
    /// The filter enforces the ECBF condition on `h - h_margin`.
    pub h_margin: f64,
    /// Merge the sampled-data row (integrator chains with convex barriers): `h >= 0`
    /// between samples for any poles.
    pub sampled_data: bool,
    /// Upper cap of `p dt` for the poles of systems without the sampled-data guarantee
    /// (every system but the integrator chains): there a zero-order-hold filter with fast
    /// poles can leave the safe set between samples. Enforced by the alpha-net's head, the
    /// baselines and the filter.
    pub pole_cap_dt: f64,
    /// Slack weight `zeta` of the training QP (and of the test-time fallback).
    pub zeta: f64,
    /// Weight `lambda_delta` of the slack penalty in the loss.
    pub lambda_delta: f64,
}

impl Default for EcbfConfig {
    fn default() -> Self {
        Self {
            eps: 0.1,
            h_margin: 1e-3,
            sampled_data: true,
            pole_cap_dt: 0.5,
            zeta: 1e3,
            lambda_delta: 1e2,
        }
    }
}

/// What the alpha-net sees of the other obstacles when it picks one obstacle's poles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ContextKind {
    /// Nothing (the paper: the same one-obstacle net per obstacle).
    #[default]
    None,
    /// The mean of the other obstacles' parameter vectors (zeros with one obstacle): a
    /// permutation-invariant summary, so the poles of each obstacle may depend on the others.
    MeanOthers,
}

/// `[net]`: the alpha-net architecture, input and initialisation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// Hidden layer sizes.
    pub hidden: Vec<usize>,
    /// Weights and biases are initialised uniform in `(0, init_scale)`.
    pub init_scale: f64,
    /// The context input.
    pub context: ContextKind,
    /// Normalise every input entry by the mean and standard deviation over the training
    /// distribution (estimated from `NORMALIZATION_SAMPLES` draws at initialisation and
    /// stored in the model).
    pub normalize: bool,
}

impl Default for NetConfig {
    fn default() -> Self {
        Self {
            hidden: vec![100, 100],
            init_scale: 0.04,
            context: ContextKind::None,
            normalize: false,
        }
    }
}

/// `[train]`: Algorithm 1.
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
    /// Gradient-norm clipping: a batch gradient `g` (the batch mean of `dL/dtheta` over all
    /// the net's parameters) with Euclidean norm `|g| > clip_norm` is scaled to norm
    /// `clip_norm` before the Adam step (none by default, as in the paper; finite and
    /// positive). The `grad_norm` of the training log is `|g|` before clipping, which tells
    /// the scale; a value far below the typical norm clips every batch and slows training
    /// to a crawl (Adam's step is scale-invariant only at its start). A batch
    /// whose episodes include a start that the current poles cannot save (an infeasible
    /// QP under actuator limits) has a gradient orders of magnitude larger than the others;
    /// unclipped, it inflates Adam's second moment and pushes the poles far from where
    /// the typical batch wants them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip_norm: Option<f64>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            iterations: 100,
            envs: 30,
            learning_rate: 1e-3,
            seed: 0,
            checkpoint_every: 10,
            clip_norm: None,
        }
    }
}

/// `[eval]`: the evaluation protocol.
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
    /// `[controller]`.
    #[serde(default)]
    pub controller: ControllerConfig,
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

/// The validated system: what [`crate::problem`] builds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SystemSpec {
    /// A chain of `order` integrators in `dim` dimensions.
    Integrator {
        /// Order `r`.
        order: usize,
        /// Dimension `d`.
        dim: usize,
    },
    /// The unicycle.
    Unicycle,
    /// A point mass with drag in `dim` dimensions.
    Drag {
        /// Dimension `d`.
        dim: usize,
    },
}

impl SystemSpec {
    /// State dimension `n`.
    pub fn state_dim(self) -> usize {
        match self {
            SystemSpec::Integrator { order, dim } => order * dim,
            SystemSpec::Unicycle => 4,
            SystemSpec::Drag { dim } => 2 * dim,
        }
    }
    /// Input dimension.
    pub fn input_dim(self) -> usize {
        match self {
            SystemSpec::Integrator { dim, .. } | SystemSpec::Drag { dim } => dim,
            SystemSpec::Unicycle => 2,
        }
    }
    /// Position dimension (the leading state entries).
    pub fn position_dim(self) -> usize {
        match self {
            SystemSpec::Integrator { dim, .. } | SystemSpec::Drag { dim } => dim,
            SystemSpec::Unicycle => 2,
        }
    }
    /// Relative degree of a barrier on the position.
    pub fn order(self) -> usize {
        match self {
            SystemSpec::Integrator { order, .. } => order,
            SystemSpec::Unicycle | SystemSpec::Drag { .. } => 2,
        }
    }
}

/// A validated configuration. Construct it with [`Config::from_toml_str`],
/// [`Config::load`] or [`Config::validate`]; its fields cannot be changed afterwards
/// without validating again ([`Config::with`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    raw: RawConfig,
    spec: SystemSpec,
    controller: ControllerKind,
    steps: usize,
    q_lqr: Vec<f64>,
    r_lqr: Vec<f64>,
    loss_weights: Vec<f64>,
    start_low: Vec<f64>,
    start_high: Vec<f64>,
    shapes: Vec<ShapeKind>,
    limits: Option<(Vec<f64>, Vec<f64>)>,
}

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

/// `v` for a message: scientific notation when plain digits would be long (`1e308`, not
/// 309 digits).
fn num(v: f64) -> String {
    if v != 0.0 && !(1e-5..1e7).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

/// Finite with `|v| <= max`.
fn bounded(field: &str, v: f64, max: f64) -> Result<f64> {
    finite(field, v)?;
    if v.abs() <= max {
        Ok(v)
    } else {
        Err(invalid(
            field,
            num(v),
            &format!("must be at most {max:e} in absolute value"),
        ))
    }
}

/// Finite with `|v| <= MAX_MAGNITUDE`.
fn magnitude(field: &str, v: f64) -> Result<f64> {
    bounded(field, v, MAX_MAGNITUDE)
}

fn magnitude_all(field: &str, v: &[f64]) -> Result<()> {
    for (i, &x) in v.iter().enumerate() {
        magnitude(&format!("{field}[{i}]"), x)?;
    }
    Ok(())
}

/// In `[lo, hi]`.
fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<f64> {
    finite(field, v)?;
    if (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(invalid(
            field,
            num(v),
            &format!("must be in [{lo:e}, {hi:e}]"),
        ))
    }
}

/// In `[MIN_WEIGHT, MAX_WEIGHT]`, or 0 when `allow_zero`.
fn weight(field: &str, v: f64, allow_zero: bool) -> Result<f64> {
    finite(field, v)?;
    if (allow_zero && v == 0.0) || (MIN_WEIGHT..=MAX_WEIGHT).contains(&v) {
        Ok(v)
    } else {
        let range = format!("[{MIN_WEIGHT:e}, {MAX_WEIGHT:e}]");
        Err(invalid(
            field,
            num(v),
            &if allow_zero {
                format!("must be 0 or in {range}")
            } else {
                format!("must be in {range}")
            },
        ))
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

fn at_most(field: &str, v: usize, max: usize) -> Result<()> {
    if v <= max {
        Ok(())
    } else {
        Err(invalid(field, v, &format!("must be at most {max}")))
    }
}

fn exact_len(field: &str, v: &[f64], len: usize) -> Result<()> {
    if v.len() == len {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("{v:?}"),
            &format!("needs exactly {len} entries, got {}", v.len()),
        ))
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
        weight(&format!("{field}[{i}]"), x, allow_zero)?;
    }
    Ok(out)
}

fn system_spec(s: &SystemConfig) -> Result<SystemSpec> {
    match s.kind {
        SystemKind::Integrator => {
            let Some(order) = s.order else {
                return Err(invalid(
                    "system.order",
                    "missing",
                    "an integrator chain needs its order",
                ));
            };
            if !(1..=MAX_ORDER).contains(&order) {
                return Err(invalid(
                    "system.order",
                    order,
                    &format!("must be in 1..={MAX_ORDER}"),
                ));
            }
            let max_order = if s.dim == 2 { MAX_ORDER } else { 4 };
            // Every obstacle shape is planar or spatial, so a chain on a line has nothing
            // to avoid.
            if !(2..=3).contains(&s.dim) {
                return Err(invalid(
                    "system.dim",
                    s.dim,
                    "integrator chains support dim 2 or 3 (no obstacle shape is 1-dimensional)",
                ));
            }
            if order > max_order {
                return Err(invalid(
                    "system.order",
                    order,
                    &format!(
                        "chains in {} dimensions support orders 1..={max_order}",
                        s.dim
                    ),
                ));
            }
            Ok(SystemSpec::Integrator { order, dim: s.dim })
        }
        SystemKind::Unicycle => {
            if let Some(order) = s.order {
                return Err(invalid(
                    "system.order",
                    order,
                    "the unicycle has no order to set",
                ));
            }
            if s.dim != 2 {
                return Err(invalid(
                    "system.dim",
                    s.dim,
                    "the unicycle is planar (dim = 2)",
                ));
            }
            Ok(SystemSpec::Unicycle)
        }
        SystemKind::Drag => {
            if let Some(order) = s.order {
                return Err(invalid(
                    "system.order",
                    order,
                    "the drag point mass has no order to set",
                ));
            }
            if !(2..=3).contains(&s.dim) {
                return Err(invalid(
                    "system.dim",
                    s.dim,
                    "the drag point mass supports dim 2 or 3",
                ));
            }
            Ok(SystemSpec::Drag { dim: s.dim })
        }
    }
}

fn check_obstacle(j: usize, o: &ObstacleConfig, pos_dim: usize) -> Result<ShapeKind> {
    let f = |s: &str| format!("env.obstacles[{j}].{s}");
    let kind =
        ShapeKind::parse(&o.shape).map_err(|e| invalid(&f("shape"), &o.shape, &e.to_string()))?;
    if kind.dim() != pos_dim {
        return Err(invalid(
            &f("shape"),
            &o.shape,
            &format!(
                "a {}-dimensional shape on a system whose position has {pos_dim} entries",
                kind.dim()
            ),
        ));
    }
    exact_len(&f("center_mean"), &o.center_mean, pos_dim)?;
    magnitude_all(&f("center_mean"), &o.center_mean)?;
    non_negative(&f("center_std"), o.center_std)?;
    magnitude(&f("center_std"), o.center_std)?;
    match kind {
        ShapeKind::Ellipse | ShapeKind::Ellipsoid => {
            // The weights `l = 1 / a^2`: semi-axes from 1e-6 (l = MAX_PARAMETER, the bound
            // of `--env` values too) to about 3e4 (l = MIN_WEIGHT).
            bounded(&f("l_mean"), o.l_mean, MAX_PARAMETER)?;
            non_negative(&f("l_std"), o.l_std)?;
            bounded(&f("l_std"), o.l_std, MAX_PARAMETER)?;
            in_range(&f("l_min"), o.l_min, MIN_WEIGHT, MAX_PARAMETER)?;
            in_range(&f("l_max"), o.l_max, MIN_WEIGHT, MAX_PARAMETER)?;
            if o.l_min > o.l_max {
                return Err(invalid(
                    &f("l_max"),
                    o.l_max,
                    &format!("must be >= l_min = {}", o.l_min),
                ));
            }
            magnitude(&f("theta_mean"), o.theta_mean)?;
            non_negative(&f("theta_std"), o.theta_std)?;
            magnitude(&f("theta_std"), o.theta_std)?;
        }
        ShapeKind::Circle | ShapeKind::Sphere => {
            magnitude(&f("radius_mean"), o.radius_mean)?;
            non_negative(&f("radius_std"), o.radius_std)?;
            magnitude(&f("radius_std"), o.radius_std)?;
            positive(&f("radius_min"), o.radius_min)?;
            magnitude(&f("radius_max"), o.radius_max)?;
            if o.radius_min > o.radius_max {
                return Err(invalid(
                    &f("radius_max"),
                    o.radius_max,
                    &format!("must be >= radius_min = {}", o.radius_min),
                ));
            }
        }
        ShapeKind::HalfPlane | ShapeKind::HalfSpace => {
            exact_len(&f("normal"), &o.normal, pos_dim)?;
            magnitude_all(&f("normal"), &o.normal)?;
            let norm = o.normal.iter().map(|v| v * v).sum::<f64>().sqrt();
            if norm < MIN_NORMAL {
                return Err(invalid(
                    &f("normal"),
                    format!("{:?}", o.normal),
                    &format!("its length must be at least {MIN_NORMAL:e}"),
                ));
            }
            magnitude(&f("offset_mean"), o.offset_mean)?;
            non_negative(&f("offset_std"), o.offset_std)?;
            magnitude(&f("offset_std"), o.offset_std)?;
        }
        ShapeKind::Polygon => {
            magnitude_all(&f("vertices"), &o.vertices)?;
            ecbf::ConvexPolygon::new(&o.vertices, ecbf::DEFAULT_KAPPA).map_err(|e| {
                invalid(&f("vertices"), format!("{:?}", o.vertices), &e.to_string())
            })?;
        }
        _ => {
            return Err(invalid(
                &f("shape"),
                &o.shape,
                "this shape cannot be sampled",
            ));
        }
    }
    Ok(kind)
}

impl Config {
    /// Parses and validates a TOML document.
    ///
    /// # Errors
    /// [`Error::Toml`] for a malformed document or an unknown key, [`Error::Config`] for an
    /// invalid value (naming the field).
    ///
    /// # Example
    /// ```
    /// let cfg = trainer::Config::from_toml_str("[system]\norder = 2\n")?;
    /// assert_eq!((cfg.order(), cfg.state_dim(), cfg.steps()), (2, 4, 400));
    /// # Ok::<(), trainer::Error>(())
    /// ```
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| Error::Toml(e.to_string()))?;
        Self::validate(raw)
    }

    /// Reads, parses and validates a TOML file.
    ///
    /// # Errors
    /// [`Error::Io`], and those of [`Config::from_toml_str`] (with the path).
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
    ///
    /// # Errors
    /// [`Error::Config`] naming the first invalid field.
    pub fn validate(raw: RawConfig) -> Result<Self> {
        let spec = system_spec(&raw.system)?;
        let (n, m, k) = (spec.state_dim(), spec.input_dim(), spec.position_dim());
        let s = &raw.system;
        if !(1..=dynamics::MAX_SUBSTEPS).contains(&s.substeps) {
            return Err(invalid(
                "system.substeps",
                s.substeps,
                &format!("must be in 1..={}", dynamics::MAX_SUBSTEPS),
            ));
        }
        let limits = match (&s.u_min, &s.u_max) {
            (None, None) => None,
            (Some(_), None) => return Err(invalid("system.u_max", "missing", "u_min needs u_max")),
            (None, Some(_)) => return Err(invalid("system.u_min", "missing", "u_max needs u_min")),
            (Some(lo), Some(hi)) => {
                exact_len("system.u_min", lo, m)?;
                exact_len("system.u_max", hi, m)?;
                for i in 0..m {
                    let numbers = "limits must be numbers, u_min < +inf, u_max > -inf";
                    if lo[i].is_nan() || lo[i] == f64::INFINITY {
                        return Err(invalid(&format!("system.u_min[{i}]"), lo[i], numbers));
                    }
                    if hi[i].is_nan() || hi[i] == f64::NEG_INFINITY {
                        return Err(invalid(&format!("system.u_max[{i}]"), hi[i], numbers));
                    }
                    for (name, v) in [("u_min", lo[i]), ("u_max", hi[i])] {
                        if v.is_finite() {
                            magnitude(&format!("system.{name}[{i}]"), v)?;
                        }
                    }
                    if lo[i] > hi[i] {
                        return Err(invalid(
                            &format!("system.u_max[{i}]"),
                            hi[i],
                            &format!("must be >= system.u_min[{i}] = {}", lo[i]),
                        ));
                    }
                }
                Some((lo.clone(), hi.clone()))
            }
        };
        let d = &raw.system.drag;
        if spec == (SystemSpec::Drag { dim: s.dim }) {
            non_negative("system.drag.c_lin", d.c_lin)?;
            magnitude("system.drag.c_lin", d.c_lin)?;
            non_negative("system.drag.c_quad", d.c_quad)?;
            magnitude("system.drag.c_quad", d.c_quad)?;
            weight("system.drag.sigma", d.sigma, false)?;
        }
        let controller = match (raw.controller.kind, spec) {
            (None, SystemSpec::Unicycle)
            | (Some(ControllerKind::Unicycle), SystemSpec::Unicycle) => ControllerKind::Unicycle,
            (None, _)
            | (
                Some(ControllerKind::Lqr),
                SystemSpec::Integrator { .. } | SystemSpec::Drag { .. },
            ) => ControllerKind::Lqr,
            (Some(kind), _) => {
                return Err(invalid(
                    "controller.kind",
                    format!("{kind:?}").to_lowercase(),
                    "lqr needs a linearisable system (integrator, drag); unicycle only drives the unicycle",
                ));
            }
        };
        if controller == ControllerKind::Unicycle {
            let c = &raw.controller;
            for (name, v) in [
                ("k_v", c.k_v),
                ("k_a", c.k_a),
                ("k_omega", c.k_omega),
                ("v_max", c.v_max),
                ("rho", c.rho),
            ] {
                positive(&format!("controller.{name}"), v)?;
                magnitude(&format!("controller.{name}"), v)?;
            }
        }

        let t = &raw.task;
        exact_len("task.goal", &t.goal, k)?;
        magnitude_all("task.goal", &t.goal)?;
        let box_len = t.start_low.len();
        if box_len != k && box_len != n {
            return Err(invalid(
                "task.start_low",
                format!("{:?}", t.start_low),
                &format!("needs {k} (position) or {n} (whole state) entries, got {box_len}"),
            ));
        }
        exact_len("task.start_high", &t.start_high, box_len)?;
        for i in 0..box_len {
            magnitude(&format!("task.start_low[{i}]"), t.start_low[i])?;
            magnitude(&format!("task.start_high[{i}]"), t.start_high[i])?;
            if t.start_low[i] > t.start_high[i] {
                return Err(invalid(
                    &format!("task.start_high[{i}]"),
                    t.start_high[i],
                    &format!("must be >= task.start_low[{i}] = {}", t.start_low[i]),
                ));
            }
        }
        let mut start_low = vec![0.0; n];
        let mut start_high = vec![0.0; n];
        start_low[..box_len].copy_from_slice(&t.start_low);
        start_high[..box_len].copy_from_slice(&t.start_high);
        positive("task.dt", t.dt)?;
        positive("task.horizon", t.horizon)?;
        weight("task.dt_ref", t.dt_ref, false)?;
        let steps_f = (t.horizon / t.dt).round();
        if !(1.0..=MAX_STEPS as f64).contains(&steps_f) {
            return Err(invalid(
                "task.horizon",
                t.horizon,
                &format!(
                    "gives {steps_f} steps of dt = {}; need 1..={MAX_STEPS}",
                    t.dt
                ),
            ));
        }
        // A horizon that is not a whole number of steps would be silently rounded
        // (`dt = 10` over 8 s ran one 10 s step).
        if (steps_f * t.dt - t.horizon).abs() > 1e-9 * t.horizon {
            return Err(invalid(
                "task.horizon",
                t.horizon,
                &format!(
                    "is not a whole number of steps of dt = {}: horizon / dt = {}; make it a \
                     multiple of dt",
                    t.dt,
                    t.horizon / t.dt
                ),
            ));
        }
        let steps = steps_f as usize;
        let q_lqr = diag("task.q_lqr", &t.q_lqr, n, true)?;
        if q_lqr.iter().all(|&q| q == 0.0) {
            return Err(invalid(
                "task.q_lqr",
                format!("{:?}", t.q_lqr),
                "needs a positive entry (with Q = 0 the LQR has no stabilising solution)",
            ));
        }
        let r_lqr = diag("task.r_lqr", &t.r_lqr, m, false)?;
        let loss_weights = diag("task.loss_weights", &t.loss_weights, n, true)?;

        let e = &raw.env;
        if e.obstacles.is_empty() {
            return Err(invalid(
                "env.obstacles",
                "[]",
                "needs at least one obstacle",
            ));
        }
        at_most("env.obstacles", e.obstacles.len(), MAX_OBSTACLES)?;
        if steps * e.obstacles.len() > MAX_TAPE {
            return Err(invalid(
                "task.horizon",
                t.horizon,
                &format!(
                    "{steps} steps x {} obstacles exceed the tape limit {MAX_TAPE}",
                    e.obstacles.len()
                ),
            ));
        }
        let mut shapes = Vec::with_capacity(e.obstacles.len());
        for (j, o) in e.obstacles.iter().enumerate() {
            shapes.push(check_obstacle(j, o, k)?);
        }
        if let Some(i) = (1..shapes.len()).find(|&i| {
            param_len(shapes[i], &e.obstacles[i]) != param_len(shapes[0], &e.obstacles[0])
        }) {
            return Err(invalid(
                &format!("env.obstacles[{i}].shape"),
                &e.obstacles[i].shape,
                "one alpha-net serves every obstacle, so all obstacles need parameter vectors of the same length",
            ));
        }
        non_negative("env.min_h_start_goal", e.min_h_start_goal)?;
        if e.max_rejections == 0 {
            return Err(invalid("env.max_rejections", 0, "must be at least 1"));
        }
        at_most("env.max_rejections", e.max_rejections, MAX_REJECTIONS)?;

        let c = &raw.ecbf;
        positive("ecbf.eps", c.eps)?;
        magnitude("ecbf.eps", c.eps)?;
        non_negative("ecbf.h_margin", c.h_margin)?;
        magnitude("ecbf.h_margin", c.h_margin)?;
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
        weight("ecbf.zeta", c.zeta, false)?;
        positive("ecbf.pole_cap_dt", c.pole_cap_dt)?;
        magnitude("ecbf.pole_cap_dt", c.pole_cap_dt)?;
        if !matches!(spec, SystemSpec::Integrator { .. }) && c.pole_cap_dt / t.dt <= c.eps {
            return Err(invalid(
                "ecbf.pole_cap_dt",
                num(c.pole_cap_dt),
                &format!(
                    "caps the poles at pole_cap_dt / dt = {}, not above the validity margin ecbf.eps = {}: no pole vector would be admissible",
                    num(c.pole_cap_dt / t.dt),
                    num(c.eps)
                ),
            ));
        }
        weight("ecbf.lambda_delta", c.lambda_delta, true)?;

        let net = &raw.net;
        if let Some(i) = net.hidden.iter().position(|&h| h == 0) {
            return Err(invalid(
                &format!("net.hidden[{i}]"),
                0,
                "must be at least 1",
            ));
        }
        at_most("net.hidden", net.hidden.len(), alphanet::MAX_LAYERS)?;
        for (i, &h) in net.hidden.iter().enumerate() {
            at_most(&format!("net.hidden[{i}]"), h, alphanet::MAX_LAYER_SIZE)?;
        }
        positive("net.init_scale", net.init_scale)?;
        if net.init_scale > MAX_INIT_SCALE {
            return Err(invalid(
                "net.init_scale",
                num(net.init_scale),
                &format!("must be at most {MAX_INIT_SCALE:e}"),
            ));
        }

        let tr = &raw.train;
        if tr.envs == 0 {
            return Err(invalid("train.envs", 0, "must be at least 1"));
        }
        at_most("train.envs", tr.envs, MAX_ENVS)?;
        at_most("train.iterations", tr.iterations, MAX_ITERATIONS)?;
        positive("train.learning_rate", tr.learning_rate)?;
        if let Some(c) = tr.clip_norm {
            positive("train.clip_norm", c)?;
        }
        if tr.checkpoint_every == 0 {
            return Err(invalid("train.checkpoint_every", 0, "must be at least 1"));
        }

        let ev = &raw.eval;
        if ev.subtasks == 0 {
            return Err(invalid("eval.subtasks", 0, "must be at least 1"));
        }
        at_most("eval.experiments", ev.experiments, MAX_EXPERIMENTS)?;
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
        magnitude("eval.random_width", ev.random_width)?;

        Ok(Self {
            raw,
            spec,
            controller,
            steps,
            q_lqr,
            r_lqr,
            loss_weights,
            start_low,
            start_high,
            shapes,
            limits,
        })
    }

    /// Applies `edit` to a copy of the raw configuration and validates the result (used for
    /// command-line overrides such as `--iterations`).
    ///
    /// # Errors
    /// Those of [`Config::validate`].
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
        // non-string keys, no NaN after validation; infinite limits are written as inf).
        toml::to_string_pretty(&self.raw).expect("a validated config serialises")
    }

    /// The system.
    pub fn system(&self) -> SystemSpec {
        self.spec
    }
    /// The performance controller.
    pub fn controller(&self) -> ControllerKind {
        self.controller
    }
    /// Relative degree `r` of the barriers (the chain order for chains).
    pub fn order(&self) -> usize {
        self.spec.order()
    }
    /// State dimension `n`.
    pub fn state_dim(&self) -> usize {
        self.spec.state_dim()
    }
    /// Input dimension.
    pub fn input_dim(&self) -> usize {
        self.spec.input_dim()
    }
    /// Position dimension.
    pub fn position_dim(&self) -> usize {
        self.spec.position_dim()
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
    /// Diagonal of `R_lqr`, length `m`.
    pub fn r_lqr(&self) -> &[f64] {
        &self.r_lqr
    }
    /// Loss weights, length `n`.
    pub fn loss_weights(&self) -> &[f64] {
        &self.loss_weights
    }
    /// Lower corner of the start box of the whole state.
    pub fn start_low(&self) -> &[f64] {
        &self.start_low
    }
    /// Upper corner of the start box of the whole state.
    pub fn start_high(&self) -> &[f64] {
        &self.start_high
    }
    /// The shape of every obstacle.
    pub fn shapes(&self) -> &[ShapeKind] {
        &self.shapes
    }
    /// Input limits `(u_min, u_max)`, if any.
    pub fn limits(&self) -> Option<(&[f64], &[f64])> {
        self.limits
            .as_ref()
            .map(|(a, b)| (a.as_slice(), b.as_slice()))
    }
    /// The task section.
    pub fn task(&self) -> &TaskConfig {
        &self.raw.task
    }
    /// The controller section.
    pub fn controller_config(&self) -> &ControllerConfig {
        &self.raw.controller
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
    /// The goal state `x_goal` (position from the config, the rest zero).
    pub fn x_goal(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.state_dim()];
        x[..self.position_dim()].copy_from_slice(&self.raw.task.goal);
        x
    }
    /// The upper cap of the poles: `ecbf.pole_cap_dt / dt` for systems without the
    /// sampled-data guarantee, `+inf` for integrator chains.
    pub fn pole_cap(&self) -> f64 {
        match self.spec {
            SystemSpec::Integrator { .. } => f64::INFINITY,
            _ => self.raw.ecbf.pole_cap_dt / self.raw.task.dt,
        }
    }

    /// Length of every obstacle's parameter vector (the alpha-net's `env_dim`).
    pub fn env_dim(&self) -> usize {
        param_len(self.shapes[0], &self.raw.env.obstacles[0])
    }
}

/// Number of parameters of a sampled obstacle of `kind`.
fn param_len(kind: ShapeKind, o: &ObstacleConfig) -> usize {
    match kind {
        ShapeKind::Ellipse => 5,
        ShapeKind::Ellipsoid => 6,
        ShapeKind::Circle | ShapeKind::HalfPlane => 3,
        ShapeKind::Sphere | ShapeKind::HalfSpace => 4,
        ShapeKind::Polygon => o.vertices.len(),
        _ => 0,
    }
}
