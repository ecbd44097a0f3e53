//! The reproduction entry points: [`reproduce_table1`] (train what Table I needs, evaluate
//! the three scenarios, write the reports and Figures 1-4), [`reproduce_paper`] (the same,
//! plus both ablations and Figure 5) and [`evaluate`] (one trained net on one config).
//!
//! Files written under `out` (all bit-identical between runs, except the wall times in
//! `table1.md` / `table1.json` and the whole of `timing.json`):
//!
//! | file | content |
//! |---|---|
//! | `table1.json` | [`Table1`], the per-scenario schema (name, experiments, ours, constant, random, optimal, safety, deadlocks, paired) plus extra fields |
//! | `table1.md` | our table beside the paper's, and the safety audit |
//! | `ablations.json`, `ablations.md` | [`AblationReport`] (paper only) |
//! | `config/*.toml` | the resolved table1 config and scenario configs |
//! | `models/<scenario>.json`, `models/<scenario>_train_log.jsonl` | trained nets, per-iteration training reports |
//! | `episodes/<scenario>.json` | every method's result on every test episode |
//! | `figures/fig*.svg` | Figures 1-5 |
//! | `timing.json` | where the wall time went |

use std::path::{Path, PathBuf};

use alphanet::AlphaNet;
use serde::Serialize;
use trainer::train::{IterationReport, TrainState, train};

use crate::ablation::{fixed_obstacle_config, run_ablations};
use crate::config::{OptimumConfig, Scenario, Table1Config};
use crate::constant::{ConstantConfig, ConstantOutcome, train_constant};
use crate::paper_figures::{Compare, comparison_figure, figure_paths, figure1, figure5};
use crate::progress::{Progress, Reporter, StageKind, Timing};
use crate::protocol::{ScenarioEval, evaluate_scenario};
use crate::report::{AblationReport, ScenarioReport, Table1};
use crate::{Result, io_err};

/// What a reproduction produced.
#[derive(Clone, Debug, PartialEq)]
pub struct Reproduction {
    /// Table I (as written to `table1.json`).
    pub table1: Table1,
    /// The ablations (`reproduce_paper` only).
    pub ablations: Option<AblationReport>,
    /// Where the time went.
    pub timing: Timing,
    /// Every file written, in the order written.
    pub files: Vec<PathBuf>,
}

struct Writer {
    files: Vec<PathBuf>,
}

impl Writer {
    fn bytes(&mut self, path: PathBuf, bytes: &[u8]) -> Result<()> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        }
        std::fs::write(&path, bytes).map_err(|e| io_err(&path, e))?;
        self.files.push(path);
        Ok(())
    }

    fn json<T: Serialize + ?Sized>(&mut self, path: PathBuf, value: &T) -> Result<()> {
        let mut text = serde_json::to_string_pretty(value).map_err(|e| io_err(&path, e))?;
        text.push('\n');
        self.bytes(path, text.as_bytes())
    }

    fn net(&mut self, path: PathBuf, net: &AlphaNet) -> Result<()> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        }
        net.save_json(&path)?;
        self.files.push(path);
        Ok(())
    }

    fn log(&mut self, path: PathBuf, log: &[IterationReport]) -> Result<()> {
        let mut text = String::new();
        for r in log {
            text.push_str(&serde_json::to_string(r).map_err(|e| io_err(&path, e))?);
            text.push('\n');
        }
        self.bytes(path, text.as_bytes())
    }
}

/// A trained net and its per-iteration reports, and the constant baseline trained on the
/// same distribution.
struct Trained {
    net: AlphaNet,
    log: Vec<IterationReport>,
    constant: ConstantOutcome,
}

impl Trained {
    fn final_loss(&self) -> Option<f64> {
        self.log.last().map(|r| r.loss)
    }
}

fn train_net(
    label: &str,
    cfg: &trainer::Config,
    constant: &ConstantConfig,
    rep: &mut Reporter<'_>,
) -> Result<Trained> {
    rep.start(
        StageKind::Train,
        format!("train {label}"),
        cfg.train().iterations,
    );
    let (state, log) = train(cfg, TrainState::new(cfg)?, None, |r| {
        rep.tick(1, Some(format!("loss {:.3}", r.loss)));
    })?;
    rep.finish();
    rep.start(StageKind::Constant, format!("constant {label}"), 1);
    let problem = trainer::problem::problem(cfg)?;
    let constant = train_constant(&*problem, constant)?;
    rep.tick(1, None);
    rep.finish();
    Ok(Trained {
        net: state.net,
        log,
        constant,
    })
}

/// Reproduces Table I: trains the double and quadruple integrator nets (Algorithm 1),
/// evaluates Ours, Random and the per-environment optimum on the three scenarios' test
/// sets with the safety audit, and writes the reports, the resolved configs, the models
/// and Figures 1-4 under `out` (see the module docs).
pub fn reproduce_table1(
    cfg: &Table1Config,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<Reproduction> {
    run(cfg, out, false, progress)
}

/// [`reproduce_table1`] plus both ablations (`ablations.json`, `ablations.md`) and
/// Figure 5.
pub fn reproduce_paper(
    cfg: &Table1Config,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<Reproduction> {
    run(cfg, out, true, progress)
}

fn run(
    cfg: &Table1Config,
    out: &Path,
    paper: bool,
    progress: &mut dyn FnMut(Progress),
) -> Result<Reproduction> {
    let mut rep = Reporter::new(progress);
    let mut w = Writer { files: Vec::new() };
    std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
    let (di_cfg, qi_cfg, mo_cfg) = (
        cfg.scenario(Scenario::DoubleIntegrator),
        cfg.scenario(Scenario::QuadrupleIntegrator),
        cfg.scenario(Scenario::MultipleObstacles),
    );

    let di_net = train_net(
        Scenario::DoubleIntegrator.name(),
        di_cfg,
        cfg.constant(),
        &mut rep,
    )?;
    let qi_net = train_net(
        Scenario::QuadrupleIntegrator.name(),
        qi_cfg,
        cfg.constant(),
        &mut rep,
    )?;
    let opt = cfg.optimum();
    let mut di = evaluate_scenario(
        Scenario::DoubleIntegrator.name(),
        di_cfg,
        &di_net.net,
        &di_net.constant.c,
        opt,
        di_net.final_loss(),
        &mut rep,
    )?;
    let mut qi = evaluate_scenario(
        Scenario::QuadrupleIntegrator.name(),
        qi_cfg,
        &qi_net.net,
        &qi_net.constant.c,
        opt,
        qi_net.final_loss(),
        &mut rep,
    )?;
    let mo = evaluate_scenario(
        Scenario::MultipleObstacles.name(),
        mo_cfg,
        &di_net.net,
        &di_net.constant.c,
        opt,
        di_net.final_loss(),
        &mut rep,
    )?;
    di.report.constant_selection = di_net.constant.selection.clone();
    qi.report.constant_selection = qi_net.constant.selection.clone();
    // Multiple obstacles reuses the double integrator's constant: its selection is listed
    // once, under the double integrator.

    let mut curves = Vec::new();
    for &s in &cfg.curve().scenarios {
        let (scfg, trained) = match s {
            Scenario::QuadrupleIntegrator => (qi_cfg, &qi_net),
            _ => (di_cfg, &di_net),
        };
        let c = cfg.curve();
        let validation = crate::curve::validation_set(scfg, c.validation)?;
        let (_, curve) = crate::curve::training_curve(
            s.name(),
            scfg,
            c.iterations,
            c.every,
            &validation,
            &trained.constant.c,
            opt,
            &mut rep,
        )?;
        curves.push(curve);
    }

    let mut ablation = None;
    let fixed_cfg = if paper {
        let fixed_cfg = fixed_obstacle_config(qi_cfg)?;
        let fixed = train_net(
            "quadruple_integrator fixed obstacle",
            &fixed_cfg,
            cfg.constant(),
            &mut rep,
        )?;
        let (report, runs) = run_ablations(
            qi_cfg,
            &qi,
            &fixed.net,
            fixed.final_loss(),
            cfg.scales(),
            &mut rep,
        )?;
        ablation = Some((report, runs, fixed));
        Some(fixed_cfg)
    } else {
        None
    };

    if cfg.figures() {
        let paths = figure_paths(&out.join("figures"));
        rep.start(
            StageKind::Figures,
            "figures",
            if ablation.is_some() { 5 } else { 4 },
        );
        figure1(&paths[0], di_cfg, &di)?;
        rep.tick(1, None);
        comparison_figure(
            &paths[1],
            "Fig. 2: double integrator, Ours vs the global per-environment optimum",
            di_cfg,
            &di,
            Compare::OursVsOptimal,
        )?;
        rep.tick(1, None);
        comparison_figure(
            &paths[2],
            "Fig. 3: quadruple integrator, Ours vs the global per-environment optimum",
            qi_cfg,
            &qi,
            Compare::OursVsOptimal,
        )?;
        rep.tick(1, None);
        comparison_figure(
            &paths[3],
            "Fig. 4: two obstacles (the double integrator's net per obstacle), Ours vs random valid gains",
            mo_cfg,
            &mo,
            Compare::OursVsRandom,
        )?;
        rep.tick(1, None);
        if let Some((_, runs, _)) = &ablation {
            figure5(&paths[4], qi_cfg, &qi, runs)?;
            rep.tick(1, None);
        }
        w.files.extend(
            paths
                .into_iter()
                .take(if ablation.is_some() { 5 } else { 4 }),
        );
        for c in &curves {
            let path = out
                .join("figures")
                .join(format!("training_curve_{}.svg", c.name));
            crate::curve::curve_figure(
                &path,
                &format!(
                    "{}: held-out loss while training (Algorithm 1)",
                    crate::report::title(&c.name)
                ),
                c,
            )?;
            w.files.push(path);
        }
    }

    rep.start(StageKind::Reports, "reports", 0);
    let conf = out.join("config");
    w.bytes(conf.join("table1.toml"), cfg.to_toml().as_bytes())?;
    for s in Scenario::ALL {
        w.bytes(
            conf.join(format!("{}.toml", s.name())),
            cfg.scenario(s).to_toml().as_bytes(),
        )?;
    }
    let models = out.join("models");
    for (s, t) in [
        (Scenario::DoubleIntegrator, &di_net),
        (Scenario::QuadrupleIntegrator, &qi_net),
    ] {
        w.net(models.join(format!("{}.json", s.name())), &t.net)?;
        w.log(models.join(format!("{}_train_log.jsonl", s.name())), &t.log)?;
        w.json(
            models.join(format!("{}_constant.json", s.name())),
            &t.constant,
        )?;
    }
    for ev in [&di, &qi, &mo] {
        w.json(
            out.join("episodes")
                .join(format!("{}.json", ev.report.name)),
            &ev.records,
        )?;
    }
    if let (Some((report, _, fixed)), Some(fixed_cfg)) = (&ablation, &fixed_cfg) {
        w.bytes(
            conf.join("quadruple_integrator_fixed_obstacle.toml"),
            fixed_cfg.to_toml().as_bytes(),
        )?;
        w.net(
            models.join("quadruple_integrator_fixed_obstacle.json"),
            &fixed.net,
        )?;
        w.log(
            models.join("quadruple_integrator_fixed_obstacle_train_log.jsonl"),
            &fixed.log,
        )?;
        w.json(out.join("ablations.json"), report)?;
        w.bytes(out.join("ablations.md"), report.markdown().as_bytes())?;
    }
    if !curves.is_empty() {
        w.json(out.join("curves.json"), &curves)?;
    }
    let timing = rep.into_timing();
    let table1 = Table1 {
        scenarios: vec![di.report, qi.report, mo.report],
        wall_seconds: timing.wall_seconds,
    };
    w.json(out.join("table1.json"), &table1)?;
    w.bytes(out.join("table1.md"), table1.markdown().as_bytes())?;
    w.json(out.join("timing.json"), &timing)?;
    Ok(Reproduction {
        table1,
        ablations: ablation.map(|(r, _, _)| r),
        timing,
        files: w.files,
    })
}

/// Evaluates a trained `net` on the test set of `cfg` (Ours, Random, the per-environment
/// optimum with `optimum`, the safety audit), and writes `eval.json` (the
/// [`ScenarioReport`]), `eval.md`, `episodes.json`, `config.toml` and
/// `figures/ours_vs_optimum.svg` under `out`. `name` labels the report.
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    name: &str,
    cfg: &trainer::Config,
    net: &AlphaNet,
    optimum: &OptimumConfig,
    constant: &ConstantConfig,
    out: &Path,
    progress: &mut dyn FnMut(Progress),
) -> Result<ScenarioReport> {
    let mut rep = Reporter::new(progress);
    let mut w = Writer { files: Vec::new() };
    std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
    rep.start(StageKind::Constant, format!("constant {name}"), 1);
    let problem = trainer::problem::problem(cfg)?;
    let c = train_constant(&*problem, constant)?;
    rep.tick(1, None);
    rep.finish();
    let mut ev: ScenarioEval = evaluate_scenario(name, cfg, net, &c.c, optimum, None, &mut rep)?;
    ev.report.constant_selection = c.selection.clone();
    rep.start(StageKind::Figures, "figures", 1);
    comparison_figure(
        &out.join("figures").join("ours_vs_optimum.svg"),
        &format!("{name}: Ours vs the global per-environment optimum"),
        cfg,
        &ev,
        Compare::OursVsOptimal,
    )?;
    rep.tick(1, None);
    rep.start(StageKind::Reports, "reports", 0);
    w.bytes(out.join("config.toml"), cfg.to_toml().as_bytes())?;
    w.json(out.join("episodes.json"), &ev.records)?;
    w.json(out.join("eval.json"), &ev.report)?;
    w.json(out.join("constant.json"), &c)?;
    let timing = rep.into_timing();
    let table = Table1 {
        scenarios: vec![ev.report.clone()],
        wall_seconds: timing.wall_seconds,
    };
    w.bytes(out.join("eval.md"), table.markdown().as_bytes())?;
    Ok(ev.report)
}
