//! Scaled-down end-to-end runs of the whole pipeline (training, Ours, Random, the
//! per-environment optimum, the safety audit, both ablations, figures and reports) into a
//! temporary directory: the files and the `table1.json` schema, the optimum
//! never worse than Ours, bit-identical reruns, independence from the thread count, and
//! the progress events.

use std::path::{Path, PathBuf};

use eval::{Progress, Reproduction, StageKind, Table1Config};
use serde_json::Value;

/// A few iterations and experiments, 2 subtasks.
fn small_config() -> Table1Config {
    Table1Config::embedded()
        .unwrap()
        .with(|raw| {
            raw.overrides.train_iterations = Some(3);
            raw.overrides.train_envs = Some(4);
            raw.overrides.experiments = Some(6);
            raw.overrides.subtasks = Some(2);
            raw.optimum.grid_points = 3;
            raw.optimum.refine_starts = 1;
            raw.optimum.iterations = 4;
            raw.constant.grid_points = 3;
            raw.constant.selection_batches = 2;
            raw.constant.selection_points = 3;
        })
        .unwrap()
}

struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("eval-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn run_paper(cfg: &Table1Config, out: &Path) -> (Reproduction, Vec<Progress>) {
    let mut events = Vec::new();
    let rep = eval::reproduce_paper(cfg, out, &mut |p| events.push(p)).unwrap();
    (rep, events)
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn without_wall_time(mut v: Value) -> Value {
    v.as_object_mut().unwrap().remove("wall_seconds");
    v
}

/// Every file of a run except the ones that carry wall times, as (relative path, bytes).
fn deterministic_files(rep: &Reproduction, out: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files: Vec<(PathBuf, Vec<u8>)> = rep
        .files
        .iter()
        .filter(|p| {
            !p.ends_with("timing.json") && !p.ends_with("table1.json") && !p.ends_with("table1.md")
        })
        .map(|p| {
            (
                p.strip_prefix(out).unwrap().to_path_buf(),
                std::fs::read(p).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

#[test]
fn end_to_end_reproduction_is_complete_and_deterministic() {
    let cfg = small_config();
    let a = TempDir::new("a");
    let (rep, events) = run_paper(&cfg, &a.0);

    for f in [
        "table1.json",
        "table1.md",
        "ablations.json",
        "ablations.md",
        "timing.json",
        "config/table1.toml",
        "config/double_integrator.toml",
        "config/quadruple_integrator.toml",
        "config/multiple_obstacles.toml",
        "config/quadruple_integrator_fixed_obstacle.toml",
        "models/double_integrator.json",
        "models/quadruple_integrator.json",
        "models/quadruple_integrator_fixed_obstacle.json",
        "models/double_integrator_train_log.jsonl",
        "episodes/multiple_obstacles.json",
        "figures/fig1_motivating_example.svg",
        "figures/fig2_double_integrator.svg",
        "figures/fig3_quadruple_integrator.svg",
        "figures/fig4_multiple_obstacles.svg",
        "figures/fig5_ablations.svg",
    ] {
        assert!(a.0.join(f).is_file(), "missing {f}");
    }
    let svg = std::fs::read_to_string(a.0.join("figures/fig2_double_integrator.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("position x") && svg.contains("time [s]"));
    assert!(svg.contains("Ours, p = ") && svg.contains("global optimum, p = "));

    // The schema.
    let t = json(&a.0.join("table1.json"));
    assert!(t["wall_seconds"].as_f64().unwrap() > 0.0);
    let names: Vec<&str> = t["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "double_integrator",
            "quadruple_integrator",
            "multiple_obstacles"
        ]
    );
    for s in t["scenarios"].as_array().unwrap() {
        assert_eq!(s["experiments"], 6);
        for col in ["ours", "constant", "random", "optimal"] {
            assert!(s[col]["mean"].as_f64().unwrap() > 0.0, "{col}");
            assert!(s[col]["std"].as_f64().unwrap() >= 0.0, "{col}");
            assert!(
                s["deadlocks"][col].as_u64().unwrap() <= 6,
                "deadlocks.{col}"
            );
        }
        // Known outcome of these small runs: no violation and no infeasible step; the
        // smallest h over continuous time is positive (the sampled-data row keeps h > 0,
        // not the filter margin, when large grid poles approach fast).
        assert_eq!(s["safety"]["violations"].as_u64(), Some(0));
        assert_eq!(s["safety"]["infeasible_steps"].as_u64(), Some(0));
        assert!(
            s["safety"]["min_h"].as_f64().unwrap() > 0.0,
            "{}",
            s["safety"]["min_h"]
        );
        let baselines: Vec<&str> = s["paired"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["baseline"].as_str().unwrap())
            .collect();
        assert_eq!(baselines, ["random", "constant", "optimal"]);
        // The constant's selection: 2 batches of 4 episodes for the two trained constants;
        // multiple obstacles reuses the double integrator's and lists none.
        let sel = &s["constant_selection"];
        if s["name"] == "multiple_obstacles" {
            assert!(sel.is_null(), "{sel}");
        } else {
            assert_eq!(sel["episodes"], 8, "{sel}");
            let (adam, grid) = (
                sel["adam_loss"].as_f64().unwrap(),
                sel["grid_loss"].as_f64().unwrap(),
            );
            assert_eq!(sel["chose_grid"].as_bool().unwrap(), grid < 0.99 * adam);
        }
    }
    let md = std::fs::read_to_string(a.0.join("table1.md")).unwrap();
    assert!(md.contains("\nThe best constant: Adam's end point against a grid of equal poles on the first training batches:\n\n- **Double Integrator**: "), "{md}");
    assert!(md.contains("- **Quadruple Integrator**: "), "{md}");
    assert!(!md.contains("- **Multiple Obstacles**: "), "{md}");

    // The optimum is never worse than Ours, per episode and per column.
    for sc in &rep.table1.scenarios {
        assert!(sc.optimal.mean <= sc.ours.mean, "{}", sc.name);
        let eps = json(&a.0.join(format!("episodes/{}.json", sc.name)));
        for e in eps.as_array().unwrap() {
            let (o, opt) = (
                e["ours"]["loss"].as_f64().unwrap(),
                e["optimal"]["loss"].as_f64().unwrap(),
            );
            assert!(opt <= o, "{}: optimum {opt} above Ours {o}", sc.name);
        }
    }
    let abl = rep.ablations.as_ref().unwrap();
    assert_eq!(abl.scaled.len(), 2);
    assert_eq!(abl.scaled[0].scale, Some(3.0));

    // Progress: every stage starts and finishes, and counts up to its total.
    let mut open: Option<(String, usize)> = None;
    let mut last_done = 0;
    let mut finished = Vec::new();
    for e in &events {
        match e {
            Progress::Start { label, total, .. } => {
                assert!(open.is_none(), "{label} started inside another stage");
                open = Some((label.clone(), *total));
                last_done = 0;
            }
            Progress::Advance { done, .. } => {
                assert!(*done > last_done);
                last_done = *done;
            }
            Progress::Finish { label, kind, .. } => {
                let (l, total) = open.take().unwrap();
                assert_eq!(&l, label);
                if *kind != StageKind::Reports {
                    assert_eq!(last_done, total, "{label}");
                }
                finished.push(*kind);
            }
            _ => {}
        }
    }
    for kind in [
        StageKind::Train,
        StageKind::Constant,
        StageKind::Evaluate,
        StageKind::Optimum,
        StageKind::Ablation,
        StageKind::Figures,
    ] {
        assert!(finished.contains(&kind), "{kind:?}");
    }
    assert_eq!(rep.timing.stages.len(), finished.len());

    // A second run is bit-identical apart from the wall times.
    let b = TempDir::new("b");
    let (rep_b, _) = run_paper(&cfg, &b.0);
    assert_eq!(
        without_wall_time(json(&a.0.join("table1.json"))),
        without_wall_time(json(&b.0.join("table1.json")))
    );
    assert_eq!(
        std::fs::read_to_string(a.0.join("table1.json"))
            .unwrap()
            .lines()
            .filter(|l| !l.contains("wall_seconds"))
            .collect::<Vec<_>>(),
        std::fs::read_to_string(b.0.join("table1.json"))
            .unwrap()
            .lines()
            .filter(|l| !l.contains("wall_seconds"))
            .collect::<Vec<_>>()
    );
    assert_eq!(rep.table1.markdown_body(), rep_b.table1.markdown_body());
    assert_eq!(
        deterministic_files(&rep, &a.0),
        deterministic_files(&rep_b, &b.0)
    );
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let cfg = small_config()
        .with(|raw| raw.figures.enabled = false)
        .unwrap();
    let many = TempDir::new("threads-default");
    let one = TempDir::new("threads-1");
    let mut sink = |_: Progress| {};
    let a = eval::reproduce_table1(&cfg, &many.0, &mut sink).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b = pool.install(|| {
        let mut sink = |_: Progress| {};
        eval::reproduce_table1(&cfg, &one.0, &mut sink).unwrap()
    });
    assert_eq!(a.table1.scenarios, b.table1.scenarios);
    assert_eq!(
        deterministic_files(&a, &many.0),
        deterministic_files(&b, &one.0)
    );
}

#[test]
fn evaluate_writes_its_report_for_a_trained_net() {
    let cfg = small_config();
    let di = cfg.scenario(eval::Scenario::DoubleIntegrator).clone();
    let (state, _) = trainer::train::train(
        &di,
        trainer::train::TrainState::new(&di).unwrap(),
        None,
        |_| {},
    )
    .unwrap();
    let out = TempDir::new("evaluate");
    let mut sink = |_: Progress| {};
    let report = eval::evaluate(
        "di",
        &di,
        &state.net,
        cfg.optimum(),
        cfg.constant(),
        &out.0,
        &mut sink,
    )
    .unwrap();
    assert_eq!((report.name.as_str(), report.experiments), ("di", 6));
    assert!(report.optimal.mean <= report.ours.mean);
    for f in [
        "eval.json",
        "eval.md",
        "episodes.json",
        "constant.json",
        "config.toml",
        "figures/ours_vs_optimum.svg",
    ] {
        assert!(out.0.join(f).is_file(), "missing {f}");
    }
    let back: eval::ScenarioReport =
        serde_json::from_str(&std::fs::read_to_string(out.0.join("eval.json")).unwrap()).unwrap();
    assert_eq!(back, report);

    // A quadruple-integrator net cannot run the double integrator's config.
    let qi = cfg.scenario(eval::Scenario::QuadrupleIntegrator);
    let qi_net = trainer::train::TrainState::new(qi).unwrap().net;
    let err = eval::evaluate(
        "di",
        &di,
        &qi_net,
        cfg.optimum(),
        cfg.constant(),
        &out.0,
        &mut sink,
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            eval::Error::NetMismatch { ref net, ref config }
                if net.starts_with("inputs (obstacle 5, state 8, context 0), order 4")
                    && config.starts_with("inputs (obstacle 5, state 4, context 0), order 2")
        ),
        "{err}"
    );
}
