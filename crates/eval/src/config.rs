//! The Table I protocol configuration (`configs/table1.toml`): which scenario configs, the
//! overrides applied to all of them, the per-environment optimum's settings, the
//! ablation scales and whether figures are drawn.
//!
//! The file is parsed with `deny_unknown_fields` into [`RawTable1Config`] and validated once
//! into [`Table1Config`], which also holds the three resolved, validated
//! [`trainer::Config`]s. Every error names the field and the value. The defaults, the
//! embedded `configs/table1.toml` and the embedded scenario configs
//! ([`DEFAULT_TABLE1_TOML`], [`embedded_scenario_toml`]) are compiled into the binary, so
//! a reproduction runs on a fresh clone from any directory.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use crate::constant::ConstantConfig;
pub use crate::optimum::OptimumConfig;
use crate::{Error, Result};

/// The embedded `configs/table1.toml`.
pub const DEFAULT_TABLE1_TOML: &str = include_str!("../../../configs/table1.toml");
/// The embedded `configs/double_integrator.toml`.
pub const DOUBLE_INTEGRATOR_TOML: &str = include_str!("../../../configs/double_integrator.toml");
/// The embedded `configs/quadruple_integrator.toml`.
pub const QUADRUPLE_INTEGRATOR_TOML: &str =
    include_str!("../../../configs/quadruple_integrator.toml");
/// The embedded `configs/multiple_obstacles.toml`.
pub const MULTIPLE_OBSTACLES_TOML: &str = include_str!("../../../configs/multiple_obstacles.toml");

/// The three scenarios of Table I, in the table's order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scenario {
    /// Double integrator, one obstacle.
    DoubleIntegrator,
    /// Quadruple integrator, one obstacle.
    QuadrupleIntegrator,
    /// Double integrator, two obstacles, evaluated with the double integrator's net.
    MultipleObstacles,
}

impl Scenario {
    /// All three, in Table I's order.
    pub const ALL: [Scenario; 3] = [
        Scenario::DoubleIntegrator,
        Scenario::QuadrupleIntegrator,
        Scenario::MultipleObstacles,
    ];

    /// The name used in `table1.json` and for file names.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::DoubleIntegrator => "double_integrator",
            Scenario::QuadrupleIntegrator => "quadruple_integrator",
            Scenario::MultipleObstacles => "multiple_obstacles",
        }
    }

    /// The scenario whose trained net this one is evaluated with (itself, except for
    /// multiple obstacles).
    pub fn net_of(self) -> Scenario {
        match self {
            Scenario::MultipleObstacles => Scenario::DoubleIntegrator,
            other => other,
        }
    }

    fn index(self) -> usize {
        match self {
            Scenario::DoubleIntegrator => 0,
            Scenario::QuadrupleIntegrator => 1,
            Scenario::MultipleObstacles => 2,
        }
    }
}

impl std::fmt::Display for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The embedded default config of a scenario (`configs/<name>.toml`).
pub fn embedded_scenario_toml(s: Scenario) -> &'static str {
    match s {
        Scenario::DoubleIntegrator => DOUBLE_INTEGRATOR_TOML,
        Scenario::QuadrupleIntegrator => QUADRUPLE_INTEGRATOR_TOML,
        Scenario::MultipleObstacles => MULTIPLE_OBSTACLES_TOML,
    }
}

/// `[scenarios]`: optional paths of the scenario configs (relative to the table1 file).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioPaths {
    /// Double integrator config; `None`: the embedded one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub double_integrator: Option<PathBuf>,
    /// Quadruple integrator config; `None`: the embedded one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quadruple_integrator: Option<PathBuf>,
    /// Multiple-obstacle config; `None`: the embedded one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub multiple_obstacles: Option<PathBuf>,
}

impl ScenarioPaths {
    fn get(&self, s: Scenario) -> Option<&PathBuf> {
        match s {
            Scenario::DoubleIntegrator => self.double_integrator.as_ref(),
            Scenario::QuadrupleIntegrator => self.quadruple_integrator.as_ref(),
            Scenario::MultipleObstacles => self.multiple_obstacles.as_ref(),
        }
    }
}

/// `[overrides]`: values applied to every scenario config; `None` keeps the scenario's.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Overrides {
    /// `train.iterations`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub train_iterations: Option<usize>,
    /// `train.envs`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub train_envs: Option<usize>,
    /// `train.seed`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub train_seed: Option<u64>,
    /// `eval.experiments`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub experiments: Option<usize>,
    /// `eval.subtasks`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub subtasks: Option<usize>,
    /// `eval.seed`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_seed: Option<u64>,
}

impl Overrides {
    /// Applies the overrides to a scenario config and validates the result.
    pub fn apply(&self, cfg: &trainer::Config) -> trainer::Result<trainer::Config> {
        cfg.with(|raw| {
            if let Some(v) = self.train_iterations {
                raw.train.iterations = v;
            }
            if let Some(v) = self.train_envs {
                raw.train.envs = v;
            }
            if let Some(v) = self.train_seed {
                raw.train.seed = v;
            }
            if let Some(v) = self.experiments {
                raw.eval.experiments = v;
            }
            if let Some(v) = self.subtasks {
                raw.eval.subtasks = v;
            }
            if let Some(v) = self.eval_seed {
                raw.eval.seed = v;
            }
        })
    }
}

/// `[ablations]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AblationConfig {
    /// Factors applied to Ours' learned poles (ablation 2).
    pub scales: Vec<f64>,
}

impl Default for AblationConfig {
    fn default() -> Self {
        Self {
            scales: vec![3.0, 0.5],
        }
    }
}

/// `[curve]`: training curves (held-out loss against iterations) of the trained scenarios.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CurveConfig {
    /// Scenarios to draw (names of the trained ones; empty: none).
    pub scenarios: Vec<Scenario>,
    /// Iterations of the curve's own training run.
    pub iterations: usize,
    /// Evaluate every this many iterations.
    pub every: usize,
    /// Held-out episodes.
    pub validation: usize,
}

impl Default for CurveConfig {
    fn default() -> Self {
        Self {
            scenarios: vec![Scenario::DoubleIntegrator, Scenario::QuadrupleIntegrator],
            iterations: 1000,
            every: 50,
            validation: 60,
        }
    }
}

/// `[figures]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FigureConfig {
    /// Draw `figures/*.svg`.
    pub enabled: bool,
}

impl Default for FigureConfig {
    fn default() -> Self {
        Self { enabled: true }
    }
}

/// `configs/table1.toml` as written; every section may be omitted.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawTable1Config {
    /// `[scenarios]`.
    pub scenarios: ScenarioPaths,
    /// `[overrides]`.
    pub overrides: Overrides,
    /// `[optimum]`: the global per-environment optimum.
    pub optimum: OptimumConfig,
    /// `[constant]`: the best constant poles.
    pub constant: ConstantConfig,
    /// `[curve]`: training curves.
    pub curve: CurveConfig,
    /// `[ablations]`.
    pub ablations: AblationConfig,
    /// `[figures]`.
    pub figures: FigureConfig,
}

/// A validated Table I configuration, with its three resolved scenario configs.
#[derive(Clone, Debug, PartialEq)]
pub struct Table1Config {
    raw: RawTable1Config,
    base_dir: PathBuf,
    scenarios: [trainer::Config; 3],
}

fn invalid(field: &str, value: impl std::fmt::Display, reason: &str) -> Error {
    Error::Config {
        field: field.to_owned(),
        value: value.to_string(),
        reason: reason.to_owned(),
    }
}

/// Checks the `[optimum]` and `[constant]` sections (shared with the benchmark config).
///
/// # Errors
/// [`Error::Config`] naming the field.
pub fn validate_search(o: &OptimumConfig, c: &ConstantConfig) -> Result<()> {
    // Poles, step sizes and learning rates: positive and at most the configs' magnitude
    // bound (beyond it the gains `K_alpha`, products of the poles, leave the range of f64).
    let positive = |field: &str, v: f64| {
        if !(v.is_finite() && v > 0.0) {
            Err(invalid(field, v, "must be finite and positive"))
        } else if v > trainer::config::MAX_MAGNITUDE {
            Err(invalid(
                field,
                v,
                &format!("must be at most {:e}", trainer::config::MAX_MAGNITUDE),
            ))
        } else {
            Ok(())
        }
    };
    let at_most = |field: &str, v: usize, max: usize| {
        if v <= max {
            Ok(())
        } else {
            Err(invalid(field, v, &format!("must be at most {max}")))
        }
    };
    positive("optimum.grid_min", o.grid_min)?;
    positive("optimum.grid_max", o.grid_max)?;
    if o.grid_max < o.grid_min {
        return Err(invalid(
            "optimum.grid_max",
            o.grid_max,
            "must be >= optimum.grid_min",
        ));
    }
    if !(1..=1000).contains(&o.grid_points) {
        return Err(invalid(
            "optimum.grid_points",
            o.grid_points,
            "must be in 1..=1000",
        ));
    }
    if o.ratios.is_empty() || o.ratios.len() > 16 {
        return Err(invalid(
            "optimum.ratios",
            format!("{:?}", o.ratios),
            "needs 1 to 16 entries",
        ));
    }
    for (i, &rho) in o.ratios.iter().enumerate() {
        if !(rho.is_finite() && rho > 0.0 && rho <= 1.0) {
            return Err(invalid(
                &format!("optimum.ratios[{i}]"),
                rho,
                "must be in (0, 1]",
            ));
        }
    }
    at_most("optimum.sweeps", o.sweeps, 100)?;
    if !(1..=1_000_000).contains(&o.max_combinations) {
        return Err(invalid(
            "optimum.max_combinations",
            o.max_combinations,
            "must be in 1..=1000000",
        ));
    }
    at_most("optimum.iterations", o.iterations, 100_000)?;
    at_most("optimum.refine_starts", o.refine_starts, 1000)?;
    positive("optimum.step_size", o.step_size)?;
    if !(o.tolerance.is_finite() && o.tolerance >= 0.0) {
        return Err(invalid(
            "optimum.tolerance",
            o.tolerance,
            "must be finite and non-negative",
        ));
    }
    positive("constant.grid_min", c.grid_min)?;
    positive("constant.grid_max", c.grid_max)?;
    if c.grid_max < c.grid_min {
        return Err(invalid(
            "constant.grid_max",
            c.grid_max,
            "must be >= constant.grid_min",
        ));
    }
    if !(1..=1000).contains(&c.grid_points) {
        return Err(invalid(
            "constant.grid_points",
            c.grid_points,
            "must be in 1..=1000",
        ));
    }
    positive("constant.learning_rate", c.learning_rate)?;
    at_most("constant.selection_batches", c.selection_batches, 1000)?;
    at_most("constant.selection_points", c.selection_points, 1000)?;
    if !(c.selection_margin >= 0.0 && c.selection_margin < 1.0) {
        return Err(invalid(
            "constant.selection_margin",
            c.selection_margin,
            "must be in [0, 1)",
        ));
    }
    Ok(())
}

impl Table1Config {
    /// The embedded defaults (`configs/table1.toml` and the three scenario configs, all
    /// compiled in).
    ///
    /// # Example
    /// ```
    /// let cfg = eval::Table1Config::embedded()?;
    /// assert_eq!(cfg.optimum().grid_points, 8);
    /// let di = cfg.scenario(eval::Scenario::DoubleIntegrator);
    /// assert_eq!((di.order(), di.eval().experiments), (2, 200));
    /// # Ok::<(), eval::Error>(())
    /// ```
    pub fn embedded() -> Result<Self> {
        Self::from_toml_str(DEFAULT_TABLE1_TOML, Path::new("."))
    }

    /// Parses and validates a document; relative scenario paths are resolved against
    /// `base_dir`.
    pub fn from_toml_str(text: &str, base_dir: &Path) -> Result<Self> {
        let raw: RawTable1Config = toml::from_str(text).map_err(|e| Error::Toml {
            path: "table1 config".to_owned(),
            message: e.to_string(),
        })?;
        Self::validate(raw, base_dir)
    }

    /// Reads, parses and validates a file; relative scenario paths are resolved against
    /// the file's directory.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::from_toml_str(&text, base).map_err(|e| match e {
            Error::Toml { message, .. } => Error::Toml {
                path: path.display().to_string(),
                message,
            },
            other => other,
        })
    }

    /// Validates a parsed document (relative scenario paths against `base_dir`).
    pub fn validate(raw: RawTable1Config, base_dir: &Path) -> Result<Self> {
        validate_search(&raw.optimum, &raw.constant)?;
        let cu = &raw.curve;
        if cu.every == 0 || cu.every > cu.iterations.max(1) {
            return Err(invalid(
                "curve.every",
                cu.every,
                "must be in 1..=curve.iterations",
            ));
        }
        if cu.validation == 0 || cu.validation > 10_000 {
            return Err(invalid(
                "curve.validation",
                cu.validation,
                "must be in 1..=10000",
            ));
        }
        if cu.iterations > trainer::config::MAX_ITERATIONS {
            return Err(invalid(
                "curve.iterations",
                cu.iterations,
                "too many iterations",
            ));
        }
        if let Some(s) = cu
            .scenarios
            .iter()
            .find(|s| **s == Scenario::MultipleObstacles)
        {
            return Err(invalid(
                "curve.scenarios",
                s,
                "only trained scenarios have a curve (double_integrator, quadruple_integrator)",
            ));
        }
        for (i, &s) in raw.ablations.scales.iter().enumerate() {
            if !(s.is_finite() && s > 0.0) {
                return Err(invalid(
                    &format!("ablations.scales[{i}]"),
                    s,
                    "must be finite and positive",
                ));
            }
        }
        let ov = &raw.overrides;
        for (field, v) in [
            ("overrides.train_iterations", ov.train_iterations),
            ("overrides.train_envs", ov.train_envs),
            ("overrides.experiments", ov.experiments),
            ("overrides.subtasks", ov.subtasks),
        ] {
            if v == Some(0) {
                return Err(invalid(field, 0, "must be at least 1"));
            }
        }
        let load = |s: Scenario| -> Result<trainer::Config> {
            let base = match raw.scenarios.get(s) {
                None => trainer::Config::from_toml_str(embedded_scenario_toml(s)),
                Some(p) => trainer::Config::load(&base_dir.join(p)),
            }
            .map_err(|source| Error::Scenario {
                scenario: s.name().to_owned(),
                source,
            })?;
            raw.overrides
                .apply(&base)
                .map_err(|source| Error::Scenario {
                    scenario: format!("{} (after [overrides])", s.name()),
                    source,
                })
        };
        let scenarios = [
            load(Scenario::DoubleIntegrator)?,
            load(Scenario::QuadrupleIntegrator)?,
            load(Scenario::MultipleObstacles)?,
        ];
        let (di, mo) = (&scenarios[0], &scenarios[2]);
        if mo.order() != di.order() {
            return Err(invalid(
                "scenarios.multiple_obstacles",
                format!("system.order = {}", mo.order()),
                &format!(
                    "must equal the double integrator's system.order = {} (it reuses that net)",
                    di.order()
                ),
            ));
        }
        Ok(Self {
            raw,
            base_dir: base_dir.to_path_buf(),
            scenarios,
        })
    }

    /// The document as parsed.
    pub fn raw(&self) -> &RawTable1Config {
        &self.raw
    }

    /// The scenario config files the protocol read besides itself, each with the field that
    /// names it (`scenarios.NAME`; embedded scenarios read none). An output directory must
    /// not contain them.
    pub fn input_files(&self) -> Vec<(String, PathBuf)> {
        Scenario::ALL
            .iter()
            .filter_map(|&s| {
                self.raw
                    .scenarios
                    .get(s)
                    .map(|p| (format!("scenarios.{}", s.name()), self.base_dir.join(p)))
            })
            .collect()
    }

    /// The resolved config of a scenario (overrides applied, validated).
    pub fn scenario(&self, s: Scenario) -> &trainer::Config {
        &self.scenarios[s.index()]
    }

    /// The global optimum's settings.
    pub fn optimum(&self) -> &OptimumConfig {
        &self.raw.optimum
    }

    /// The constant baseline's settings.
    pub fn constant(&self) -> &ConstantConfig {
        &self.raw.constant
    }

    /// The training curves' settings.
    pub fn curve(&self) -> &CurveConfig {
        &self.raw.curve
    }

    /// Ablation 2's scales.
    pub fn scales(&self) -> &[f64] {
        &self.raw.ablations.scales
    }

    /// Whether figures are drawn.
    pub fn figures(&self) -> bool {
        self.raw.figures.enabled
    }

    /// The document with every default written out, as TOML.
    pub fn to_toml(&self) -> String {
        // Invariant: the raw config holds only TOML-representable values (no NaN after
        // validation, no non-string map keys).
        toml::to_string_pretty(&self.raw).expect("a validated table1 config serialises")
    }

    /// A copy with `edit` applied to the document, validated again (relative scenario
    /// paths against the same directory as the original).
    ///
    /// # Example
    /// ```
    /// let small = eval::Table1Config::embedded()?.with(|raw| {
    ///     raw.overrides.experiments = Some(8);
    ///     raw.overrides.subtasks = Some(2);
    /// })?;
    /// assert_eq!(small.scenario(eval::Scenario::MultipleObstacles).eval().experiments, 8);
    /// # Ok::<(), eval::Error>(())
    /// ```
    pub fn with(&self, edit: impl FnOnce(&mut RawTable1Config)) -> Result<Self> {
        let mut raw = self.raw.clone();
        edit(&mut raw);
        Self::validate(raw, &self.base_dir)
    }
}
