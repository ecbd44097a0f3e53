//! The benchmark beyond the paper: scenarios chosen so that environment- and
//! state-dependent gains should matter (moving starts, actuator limits, several obstacles,
//! a wide range of obstacles, a nonlinear system), each with Ours, the best constant poles,
//! random valid poles and the global per-environment optimum, the safety audit, deadlocks
//! and paired statistics (the protocol of [`crate::protocol`]).
//!
//! The protocol file (`configs/benchmark.toml`, embedded) lists the scenarios by their
//! config files (`configs/benchmark/*.toml`, embedded too) and the search settings. For
//! every scenario the alpha-net is trained by Algorithm 1 with the scenario's `[train]` and
//! `[net]` sections, the constant with the same budget; a scenario may also name a
//! `reference` config whose net is trained and then applied to this scenario's test set
//! (e.g. the paper's one-obstacle net per obstacle against a net that sees the others),
//! and the protocol's `[imitation]` section (off unless `episodes > 0`) adds the imitation
//! of the optimum ([`crate::imitation`]) to every scenario. These other methods are rows of
//! `variants`; a continuous-time violation by any row, theirs included, is reported by
//! [`Benchmark::has_violation`] and [`Benchmark::violation_report`].
//!
//! Files under `out`: `benchmark.json` ([`Benchmark`]), `benchmark.md`,
//! `episodes/<scenario>.json`, `models/<scenario>.json`, `config/*.toml` and
//! `figures/benchmark_<scenario>.svg` (Ours against the constant on the two episodes where
//! the filter acts most).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use trainer::train::{TrainState, train};

use crate::constant::{ConstantConfig, train_constant};
use crate::imitation::{ImitationConfig, imitation_poles, label};
use crate::methods::{EpisodeEval, ours_poles, run_episode};
use crate::optimum::OptimumConfig;
use crate::paper_figures::{Compare, comparison_figure};
use crate::progress::{Progress, Reporter, StageKind, Timing};
use crate::protocol::{evaluate_scenario, par_map_chunked, safety_of};
use crate::report::{Paired, Safety, ScenarioReport, Stat, title};
use crate::{Error, Result, io_err};

/// A method's row against Ours on the test set.
fn variant(
    name: String,
    key: &str,
    cfg: &trainer::Config,
    records: &[crate::protocol::EpisodeRecord],
    evals: &[EpisodeEval],
) -> VariantResult {
    let losses: Vec<f64> = evals.iter().map(|e| e.loss).collect();
    let ours: Vec<f64> = records.iter().map(|r| r.ours.loss).collect();
    VariantResult {
        name,
        loss: Stat::of_subtasks(&losses, cfg.eval().subtasks),
        paired: Paired::of(key, &ours, &losses),
        safety: safety_of(&evals.iter().collect::<Vec<_>>()),
        deadlocks: evals.iter().filter(|e| e.deadlocked()).count(),
        lowest: Lowest::of(evals),
    }
}

/// The embedded `configs/benchmark.toml`.
pub const DEFAULT_BENCHMARK_TOML: &str = include_str!("../../../configs/benchmark.toml");

/// The embedded scenario configs, by their path relative to `configs/`.
pub const EMBEDDED_SCENARIOS: [(&str, &str); 6] = [
    (
        "benchmark/moving_starts.toml",
        include_str!("../../../configs/benchmark/moving_starts.toml"),
    ),
    (
        "benchmark/limits.toml",
        include_str!("../../../configs/benchmark/limits.toml"),
    ),
    (
        "benchmark/two_obstacles.toml",
        include_str!("../../../configs/benchmark/two_obstacles.toml"),
    ),
    (
        "benchmark/one_obstacle.toml",
        include_str!("../../../configs/benchmark/one_obstacle.toml"),
    ),
    (
        "benchmark/wide_obstacles.toml",
        include_str!("../../../configs/benchmark/wide_obstacles.toml"),
    ),
    (
        "benchmark/unicycle.toml",
        include_str!("../../../configs/benchmark/unicycle.toml"),
    ),
];

/// One scenario of the protocol file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioEntry {
    /// Its name in the reports and in the output files (`config/NAME.toml`, ...): 1 to 64
    /// characters of `A-Z`, `a-z`, `0-9`, `_` and `-`, not starting with `-`.
    pub name: String,
    /// Its config file (relative to the protocol file; embedded ones by their name).
    pub config: PathBuf,
    /// A config whose net is also trained and applied to this scenario's test set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<PathBuf>,
    /// What the scenario is meant to show (printed in the report).
    #[serde(default)]
    pub purpose: String,
}

/// `configs/benchmark.toml` as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBenchmarkConfig {
    /// The scenarios, in the table's order.
    pub scenarios: Vec<ScenarioEntry>,
    /// `[optimum]`.
    #[serde(default)]
    pub optimum: OptimumConfig,
    /// `[constant]`.
    #[serde(default)]
    pub constant: ConstantConfig,
    /// `[imitation]`: the imitation of the optimum (off by default).
    #[serde(default)]
    pub imitation: ImitationConfig,
    /// Draw figures.
    #[serde(default = "yes")]
    pub figures: bool,
}

fn yes() -> bool {
    true
}

/// A validated benchmark protocol with its resolved scenario configs.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchmarkConfig {
    raw: RawBenchmarkConfig,
    scenarios: Vec<(trainer::Config, Option<trainer::Config>)>,
    /// The directory of the scenario paths (`None`: the embedded configs).
    base: Option<PathBuf>,
}

fn load_scenario(base: Option<&Path>, path: &Path, what: &str) -> Result<trainer::Config> {
    let err = |source| Error::Scenario {
        scenario: what.to_owned(),
        source,
    };
    match base {
        None => {
            let name = path.to_string_lossy().replace('\\', "/");
            let text = EMBEDDED_SCENARIOS
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, t)| *t)
                .ok_or_else(|| Error::Config {
                    field: "scenarios.config".to_owned(),
                    value: name.clone(),
                    reason: "not an embedded scenario config (give --config FILE to use files)"
                        .to_owned(),
                })?;
            trainer::Config::from_toml_str(text).map_err(err)
        }
        Some(dir) => trainer::Config::load(&dir.join(path)).map_err(err),
    }
}

impl BenchmarkConfig {
    /// The embedded protocol.
    ///
    /// # Errors
    /// Those of [`BenchmarkConfig::validate`].
    pub fn embedded() -> Result<Self> {
        let raw: RawBenchmarkConfig =
            toml::from_str(DEFAULT_BENCHMARK_TOML).map_err(|e| Error::Toml {
                path: "embedded benchmark config".to_owned(),
                message: e.to_string(),
            })?;
        Self::validate(raw, None)
    }

    /// Reads a protocol file; scenario paths are relative to its directory.
    ///
    /// # Errors
    /// [`Error::Io`], [`Error::Toml`], and those of [`BenchmarkConfig::validate`].
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
        let raw: RawBenchmarkConfig = toml::from_str(&text).map_err(|e| Error::Toml {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::validate(raw, Some(path.parent().unwrap_or(Path::new("."))))
    }

    /// Validates a parsed protocol (`base`: the directory of scenario paths, `None` for
    /// the embedded configs).
    ///
    /// # Errors
    /// [`Error::Config`] for an empty or duplicated scenario list, [`Error::Scenario`] for
    /// a scenario config that fails validation, and the search settings' errors.
    pub fn validate(raw: RawBenchmarkConfig, base: Option<&Path>) -> Result<Self> {
        crate::config::validate_search(&raw.optimum, &raw.constant)?;
        raw.imitation.validate()?;
        if raw.scenarios.is_empty() {
            return Err(Error::Config {
                field: "scenarios".to_owned(),
                value: "[]".to_owned(),
                reason: "needs at least one scenario".to_owned(),
            });
        }
        let mut scenarios = Vec::with_capacity(raw.scenarios.len());
        for (i, s) in raw.scenarios.iter().enumerate() {
            // Names become file names (config/NAME.toml, episodes/NAME.json, ...).
            let safe = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
            if s.name.is_empty()
                || s.name.len() > 64
                || !s.name.chars().all(safe)
                || s.name.starts_with('-')
            {
                return Err(Error::Config {
                    field: format!("scenarios[{i}].name"),
                    value: s.name.clone(),
                    reason: "must be 1 to 64 characters of A-Z, a-z, 0-9, '_' and '-', not starting with '-' (it names the output files)".to_owned(),
                });
            }
            if raw.scenarios[..i].iter().any(|o| o.name == s.name) {
                return Err(Error::Config {
                    field: format!("scenarios[{i}].name"),
                    value: s.name.clone(),
                    reason: "scenario names must be unique".to_owned(),
                });
            }
            let cfg = load_scenario(base, &s.config, &s.name)?;
            let reference = match &s.reference {
                Some(p) => Some(load_scenario(base, p, &format!("{} (reference)", s.name))?),
                None => None,
            };
            scenarios.push((cfg, reference));
        }
        Ok(Self {
            raw,
            scenarios,
            base: base.map(Path::to_path_buf),
        })
    }

    /// The files the protocol read besides itself: every scenario's config and reference
    /// config, each with the field that names it (none for the embedded protocol). An
    /// output directory must not contain them.
    pub fn input_files(&self) -> Vec<(String, PathBuf)> {
        let Some(base) = &self.base else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for (i, s) in self.raw.scenarios.iter().enumerate() {
            out.push((format!("scenarios[{i}].config"), base.join(&s.config)));
            if let Some(r) = &s.reference {
                out.push((format!("scenarios[{i}].reference"), base.join(r)));
            }
        }
        out
    }

    /// The document as parsed.
    pub fn raw(&self) -> &RawBenchmarkConfig {
        &self.raw
    }
}

/// A method besides the four (e.g. a reference net) on a scenario's test set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VariantResult {
    /// Its name.
    pub name: String,
    /// Test loss.
    pub loss: Stat,
    /// Ours against it, paired.
    pub paired: Paired,
    /// Its audit.
    pub safety: Safety,
    /// Its deadlocks.
    pub deadlocks: usize,
    /// Where its continuous-time minimum of `h` is.
    pub lowest: Lowest,
}

/// Where a method's lowest `h` over a test set is (its value is `safety.min_h`): the
/// episode (index in the test set, as in `episodes/<scenario>.json`), the step, the time
/// since the episode start and the obstacle (0-based).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Lowest {
    /// The test episode.
    pub episode: usize,
    /// The step.
    pub step: usize,
    /// The time since the episode start.
    pub time: f64,
    /// The obstacle, as an index from 0 (messages print it from 1, as `obstacle #k`, like
    /// every command-line message).
    pub obstacle: usize,
}

impl Lowest {
    /// The episode with the lowest `h` (the first on ties); zeros for no episode.
    pub fn of(evals: &[EpisodeEval]) -> Self {
        evals
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.min_h.total_cmp(&b.1.min_h))
            .map_or_else(Self::default, |(episode, e)| Self {
                episode,
                step: e.min_h_step,
                time: e.min_h_time,
                obstacle: e.min_h_obstacle,
            })
    }
}

/// One scenario's row: the report and the extras.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchmarkScenario {
    /// The shared report fields (`name`, `experiments`, `ours`, `constant`, `random`,
    /// `optimal`, `safety`, `deadlocks`, `paired`, ...).
    #[serde(flatten)]
    pub report: ScenarioReport,
    /// What the scenario is meant to show.
    pub purpose: String,
    /// Other methods on the same test set.
    pub variants: Vec<VariantResult>,
    /// Training iterations of Ours.
    pub train_iterations: usize,
}

/// `benchmark.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Benchmark {
    /// One entry per scenario.
    pub scenarios: Vec<BenchmarkScenario>,
}

impl Benchmark {
    /// One line per row with a continuous-time violation: the scenario, the method (the
    /// four methods of a scenario as one row), the count and the smallest `h`.
    pub fn violation_report(&self) -> Vec<String> {
        let mut out = Vec::new();
        for s in &self.scenarios {
            let r = &s.report;
            if r.safety.violations > 0 {
                out.push(format!(
                    "{}: violations in {} episodes of Ours, the constant, random or the optimum; min h = {:.3e} (episodes/{}.json says where)",
                    r.name, r.safety.violations, r.safety.min_h, r.name
                ));
            }
            for v in s.variants.iter().filter(|v| v.safety.violations > 0) {
                let w = &v.lowest;
                out.push(format!(
                    "{}: {}: violations in {} of {} episodes; the lowest, h = {:.3e}, in test episode {} (index in episodes/{}.json), step {}, t = {:.2} s, obstacle #{}",
                    r.name,
                    v.name,
                    v.safety.violations,
                    v.paired.n,
                    v.safety.min_h,
                    w.episode,
                    r.name,
                    w.step,
                    w.time,
                    w.obstacle + 1
                ));
            }
        }
        out
    }

    /// Whether any scenario has a continuous-time violation, by any method (the other
    /// methods' rows included).
    pub fn has_violation(&self) -> bool {
        self.scenarios.iter().any(|s| {
            s.report.safety.violations > 0 || s.variants.iter().any(|v| v.safety.violations > 0)
        })
    }

    /// The table as Markdown (no wall time).
    pub fn markdown_body(&self) -> String {
        let mut out = String::new();
        out.push_str("| Scenario | Random | Best constant | Ours | Global optimum | Ours vs constant (paired) | Ours vs optimum | violations | deadlocks (Ours / constant / random / optimum) | infeasible steps (Ours) |\n");
        out.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
        let pm = |s: &Stat| format!("{:.3} ± {:.3}", s.mean, s.std);
        for s in &self.scenarios {
            let r = &s.report;
            let vs_c = r.paired_with("constant").map_or("-".to_owned(), |p| {
                format!(
                    "{:+.2} % ({:+.3} ± {:.3}, wins {}/{})",
                    p.percent, p.mean_diff, p.std_err, p.wins, p.n
                )
            });
            let d = &r.deadlocks;
            out.push_str(&format!(
                "| {} | {} | {} | **{}** | {} | {} | {:+.2} % | {} | {} / {} / {} / {} | {} |\n",
                title(&r.name),
                pm(&r.random),
                pm(&r.constant),
                pm(&r.ours),
                pm(&r.optimal),
                vs_c,
                r.ours_vs(&r.optimal),
                r.safety.violations,
                d.ours,
                d.constant,
                d.random,
                d.optimal,
                r.safety_by_method.ours.infeasible_steps,
            ));
        }
        let variants: Vec<_> = self
            .scenarios
            .iter()
            .flat_map(|s| s.variants.iter().map(move |v| (s, v)))
            .collect();
        if !variants.is_empty() {
            out.push_str("\nOther methods on the same test sets (Ours - method, paired):\n\n");
            out.push_str("| Scenario | method | loss | Ours - method | Ours wins | deadlocks | violations (min h) | infeasible steps |\n|---|---|---|---|---|---|---|---|\n");
            for (s, v) in variants {
                out.push_str(&format!(
                    "| {} | {} | {} | {:+.3} ± {:.3} ({:+.2} %) | {}/{} | {} | {} ({:.3e}) | {} |\n",
                    title(&s.report.name),
                    v.name,
                    pm(&v.loss),
                    v.paired.mean_diff,
                    v.paired.std_err,
                    v.paired.percent,
                    v.paired.wins,
                    v.paired.n,
                    v.deadlocks,
                    v.safety.violations,
                    v.safety.min_h,
                    v.safety.infeasible_steps
                ));
            }
        }
        out.push_str(&crate::report::headroom_markdown(
            self.scenarios.iter().map(|s| &s.report),
        ));
        out.push_str(&crate::report::selection_markdown(
            self.scenarios.iter().map(|s| &s.report),
        ));
        out.push_str("\nWhat each scenario is for:\n\n");
        for s in &self.scenarios {
            out.push_str(&format!("- **{}**: {}\n", title(&s.report.name), s.purpose));
        }
        out
    }
}

/// What a benchmark run produced.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchmarkRun {
    /// `benchmark.json`.
    pub benchmark: Benchmark,
    /// Where the time went.
    pub timing: Timing,
    /// Files written.
    pub files: Vec<PathBuf>,
}

fn write(path: PathBuf, bytes: &[u8], files: &mut Vec<PathBuf>) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    }
    std::fs::write(&path, bytes).map_err(|e| io_err(&path, e))?;
    files.push(path);
    Ok(())
}

fn json<T: Serialize>(value: &T, path: &Path) -> Result<Vec<u8>> {
    let mut text = serde_json::to_string_pretty(value).map_err(|e| io_err(path, e))?;
    text.push('\n');
    Ok(text.into_bytes())
}

fn train_net(
    label: &str,
    cfg: &trainer::Config,
    rep: &mut Reporter<'_>,
) -> Result<alphanet::AlphaNet> {
    rep.start(
        StageKind::Train,
        format!("train {label}"),
        cfg.train().iterations,
    );
    let (state, _) = train(cfg, TrainState::new(cfg)?, None, |r| {
        rep.tick(1, Some(format!("loss {:.3}", r.loss)))
    })?;
    rep.finish();
    Ok(state.net)
}

/// Runs the benchmark (module docs) and writes its files under `out`.
///
/// # Errors
/// Those of training, the evaluation and the files.
pub fn run_benchmark(
    cfg: &BenchmarkConfig,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<BenchmarkRun> {
    let mut rep = Reporter::new(progress);
    let mut files = Vec::new();
    std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
    let mut rows = Vec::new();
    for (entry, (scfg, reference)) in cfg.raw.scenarios.iter().zip(&cfg.scenarios) {
        let name = entry.name.as_str();
        let net = train_net(name, scfg, &mut rep)?;
        rep.start(StageKind::Constant, format!("constant {name}"), 1);
        let problem = trainer::problem::problem(scfg)?;
        let constant = train_constant(&*problem, &cfg.raw.constant)?;
        rep.tick(1, None);
        rep.finish();
        let ev = evaluate_scenario(
            name,
            scfg,
            &net,
            &constant.c,
            &cfg.raw.optimum,
            None,
            &mut rep,
        )?;
        let mut variants = Vec::new();
        if let Some(rcfg) = reference {
            let label = format!("{name} reference");
            let rnet = train_net(&label, rcfg, &mut rep)?;
            let problem = &*problem;
            rep.start(
                StageKind::Evaluate,
                format!("evaluate {label}"),
                ev.episodes.len(),
            );
            let m = ev.episodes.first().map_or(1, |e| e.envs.len());
            let evals: Vec<EpisodeEval> = par_map_chunked(
                &ev.episodes,
                &mut rep,
                || {
                    Ok((
                        (0..m).map(|_| rnet.workspace()).collect::<Vec<_>>(),
                        problem.rollout()?,
                    ))
                },
                |(ws, rollout), _, ep| {
                    let p = ours_poles(problem, &rnet, ep, ws)?;
                    run_episode(problem, &mut **rollout, ep, &p)
                },
            )?;
            rep.finish();
            variants.push(variant(
                format!(
                    "reference net ({})",
                    entry
                        .reference
                        .as_ref()
                        .map_or(String::new(), |p| p.display().to_string())
                ),
                "reference",
                scfg,
                &ev.records,
                &evals,
            ));
        }
        let imit = &cfg.raw.imitation;
        if imit.episodes > 0 {
            let problem = &*problem;
            let labelled = label(name, problem, &constant.c, &cfg.raw.optimum, imit, &mut rep)?;
            rep.start(
                StageKind::Evaluate,
                format!("evaluate {name} imitation"),
                ev.episodes.len(),
            );
            let evals: Vec<EpisodeEval> = par_map_chunked(
                &ev.episodes,
                &mut rep,
                || Ok((problem.rollout()?, alphanet::HeadTape::new(scfg.order())?)),
                |(rollout, tape), _, ep| {
                    let p = imitation_poles(problem, &labelled, imit, ep, tape)?;
                    run_episode(problem, &mut **rollout, ep, &p)
                },
            )?;
            rep.finish();
            variants.push(variant(
                imit.label(),
                "imitation",
                scfg,
                &ev.records,
                &evals,
            ));
        }
        if cfg.raw.figures {
            rep.start(StageKind::Figures, format!("figures {name}"), 1);
            let path = out.join("figures").join(format!("benchmark_{name}.svg"));
            comparison_figure(
                &path,
                &format!("{}: Ours vs the best constant poles", title(name)),
                scfg,
                &ev,
                Compare::OursVsConstant,
            )?;
            files.push(path);
            rep.tick(1, None);
            rep.finish();
        }
        let models = out.join("models");
        std::fs::create_dir_all(&models).map_err(|e| io_err(&models, e))?;
        let model = models.join(format!("{name}.json"));
        net.save_json(&model)?;
        files.push(model);
        let ep_path = out.join("episodes").join(format!("{name}.json"));
        write(ep_path.clone(), &json(&ev.records, &ep_path)?, &mut files)?;
        write(
            out.join("config").join(format!("{name}.toml")),
            scfg.to_toml().as_bytes(),
            &mut files,
        )?;
        if let Some(rcfg) = reference {
            write(
                out.join("config").join(format!("{name}.reference.toml")),
                rcfg.to_toml().as_bytes(),
                &mut files,
            )?;
        }
        let mut report = ev.report;
        report.constant_selection = constant.selection.clone();
        rows.push(BenchmarkScenario {
            report,
            purpose: entry.purpose.clone(),
            variants,
            train_iterations: scfg.train().iterations,
        });
    }
    rep.start(StageKind::Reports, "reports", 0);
    let timing = rep.into_timing();
    let benchmark = Benchmark { scenarios: rows };
    let bpath = out.join("benchmark.json");
    write(bpath.clone(), &json(&benchmark, &bpath)?, &mut files)?;
    // The protocol as run, pointing at the resolved scenario configs written above, so
    // that `--config OUT/benchmark.toml` reruns exactly this benchmark.
    let mut protocol = cfg.raw.clone();
    for s in &mut protocol.scenarios {
        s.config = PathBuf::from(format!("config/{}.toml", s.name));
        if s.reference.is_some() {
            s.reference = Some(PathBuf::from(format!("config/{}.reference.toml", s.name)));
        }
    }
    let ppath = out.join("benchmark.toml");
    let text = toml::to_string_pretty(&protocol).map_err(|e| io_err(&ppath, e))?;
    write(
        ppath,
        format!("# The benchmark protocol as run: cargo xtask benchmark --config this file reruns it\n# (the same numbers; a reference net's label names its config file, config/NAME.reference.toml).\n{text}").as_bytes(),
        &mut files,
    )?;
    write(
        out.join("benchmark.md"),
        format!(
            "{}\nWall time: {:.1} s\n",
            benchmark.markdown_body(),
            timing.wall_seconds
        )
        .as_bytes(),
        &mut files,
    )?;
    Ok(BenchmarkRun {
        benchmark,
        timing,
        files,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(min_h: f64, step: usize) -> EpisodeEval {
        EpisodeEval {
            loss: 1.0,
            state_cost: 1.0,
            slack_cost: 0.0,
            infeasible_steps: 0,
            min_h,
            min_h_step: step,
            min_h_time: 0.02 * step as f64,
            min_h_obstacle: step % 2,
            filter_effort: 0.0,
            final_distance: 0.0,
            p: vec![1.0, 1.0],
        }
    }

    #[test]
    fn the_lowest_h_is_located_and_ties_go_to_the_first() {
        let evals = [eval(0.5, 3), eval(-0.2, 7), eval(0.1, 2), eval(-0.2, 9)];
        assert_eq!(
            Lowest::of(&evals),
            Lowest {
                episode: 1,
                step: 7,
                time: 0.02 * 7.0,
                obstacle: 1,
            }
        );
        assert_eq!(Lowest::of(&evals[2..3]).episode, 0);
        assert_eq!(Lowest::of(&[]), Lowest::default());
    }
}
