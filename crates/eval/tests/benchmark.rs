//! Scaled-down runs of `eval::run_benchmark` from protocol files in a temporary directory:
//! the files and the `benchmark.json` schema, the optimum never worse than Ours or the
//! constant, bit-identical reruns whatever the thread count, and the protocol's
//! validation errors.

use std::path::{Path, PathBuf};

use eval::{BenchmarkConfig, run_benchmark};
use serde_json::Value;

struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("eval-bench-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// An embedded scenario config cut down to a few iterations and experiments.
fn tiny(name: &str) -> String {
    let text = eval::benchmark::EMBEDDED_SCENARIOS
        .iter()
        .find(|(n, _)| *n == name)
        .unwrap()
        .1;
    text.replace("iterations = 400", "iterations = 2")
        .replace("iterations = 100", "iterations = 2")
        .replace("envs = 30", "envs = 3")
        .replace("experiments = 200", "experiments = 4")
        .replace("subtasks = 4", "subtasks = 2")
}

const SEARCH: &str = "[optimum]\ngrid_points = 3\nrefine_starts = 1\niterations = 3\nmax_combinations = 4\n[constant]\ngrid_points = 3\nselection_batches = 2\nselection_points = 3\n[imitation]\nepisodes = 3\nneighbours = 1\n";

const IMITATION: &str = "imitation of the optimum (smallest poles of the 1 nearest of 3 optimum-labelled training episodes)";

/// A protocol with the limits scenario and the two-obstacle one with its reference.
fn protocol(dir: &Path, figures: bool) -> PathBuf {
    std::fs::create_dir_all(dir.join("benchmark")).unwrap();
    for name in [
        "benchmark/limits.toml",
        "benchmark/two_obstacles.toml",
        "benchmark/one_obstacle.toml",
    ] {
        std::fs::write(dir.join(name), tiny(name)).unwrap();
    }
    let path = dir.join("protocol.toml");
    std::fs::write(
        &path,
        format!(
            "figures = {figures}\n{SEARCH}\
             [[scenarios]]\nname = \"limits\"\nconfig = \"benchmark/limits.toml\"\npurpose = \"box\"\n\
             [[scenarios]]\nname = \"two\"\nconfig = \"benchmark/two_obstacles.toml\"\n\
             reference = \"benchmark/one_obstacle.toml\"\npurpose = \"context\"\n"
        ),
    )
    .unwrap();
    path
}

fn files_under(root: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(root).unwrap().display().to_string());
            }
        }
    }
    out.sort();
    out
}

#[test]
fn a_run_writes_the_schema_and_is_bit_identical_whatever_the_thread_count() {
    let dir = TempDir::new("run");
    let cfg = BenchmarkConfig::load(&protocol(&dir.0, true)).unwrap();
    let out = dir.0.join("out");
    let run = run_benchmark(&cfg, &out, &mut |_| {}).unwrap();
    assert_eq!(
        files_under(&out),
        [
            "benchmark.json",
            "benchmark.md",
            "benchmark.toml",
            "config/limits.toml",
            "config/two.reference.toml",
            "config/two.toml",
            "episodes/limits.json",
            "episodes/two.json",
            "figures/benchmark_limits.svg",
            "figures/benchmark_two.svg",
            "models/limits.json",
            "models/two.json",
        ]
    );
    assert_eq!(run.files.len(), 12);
    let v: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("benchmark.json")).unwrap())
            .unwrap();
    let scenarios = v["scenarios"].as_array().unwrap();
    assert_eq!(scenarios.len(), 2);
    for (s, name) in scenarios.iter().zip(["limits", "two"]) {
        assert_eq!(s["name"], name);
        assert_eq!(s["experiments"], 4);
        assert_eq!(s["train_iterations"], 2);
        for m in ["ours", "constant", "random", "optimal"] {
            assert!(s[m]["mean"].as_f64().unwrap().is_finite(), "{name} {m}");
            assert!(s[m]["std"].as_f64().unwrap() >= 0.0, "{name} {m}");
            assert!(s["deadlocks"][m].as_u64().unwrap() <= 4, "{name} {m}");
        }
        let opt = s["optimal"]["mean"].as_f64().unwrap();
        assert!(opt <= s["ours"]["mean"].as_f64().unwrap(), "{name}");
        assert!(opt <= s["constant"]["mean"].as_f64().unwrap(), "{name}");
        assert_eq!(s["safety"]["violations"], 0, "{name}");
        assert!(s["safety"]["min_h"].as_f64().unwrap() >= 0.0, "{name}");
        // The constant's selection: 2 batches of 3 episodes; a chosen grid value is the
        // poles, else the poles are Adam's end point, which does not beat it by the margin.
        let sel = &s["constant_selection"];
        assert_eq!(sel["episodes"], 6, "{name}");
        let (adam, grid) = (
            sel["adam_loss"].as_f64().unwrap(),
            sel["grid_loss"].as_f64().unwrap(),
        );
        let chose = sel["chose_grid"].as_bool().unwrap();
        assert_eq!(chose, grid < 0.99 * adam, "{name}: {sel}");
        if chose {
            let v = sel["grid_value"].as_f64().unwrap();
            for p in s["constant_poles"].as_array().unwrap() {
                assert_eq!(p.as_f64().unwrap(), v, "{name}");
            }
        }
    }
    assert_eq!(scenarios[0]["purpose"], "box");
    let variants = scenarios[0]["variants"].as_array().unwrap();
    assert_eq!(variants.len(), 1);
    assert_eq!(variants[0]["name"], IMITATION);
    let variants = scenarios[1]["variants"].as_array().unwrap();
    assert_eq!(variants.len(), 2);
    assert_eq!(
        variants[0]["name"],
        "reference net (benchmark/one_obstacle.toml)"
    );
    assert_eq!(variants[1]["name"], IMITATION);
    for v in variants {
        assert_eq!(v["paired"]["n"], 4);
        assert!(v["lowest"]["episode"].as_u64().unwrap() < 4);
        assert!(v["loss"]["mean"].as_f64().unwrap().is_finite());
    }
    assert!(!run.benchmark.has_violation());
    // A violation by another method's row counts too (exit 3 in `xtask benchmark`).
    let mut hit = v.clone();
    hit["scenarios"][0]["variants"][0]["safety"]["violations"] = 1.into();
    let hit: eval::Benchmark = serde_json::from_value(hit).unwrap();
    assert!(hit.has_violation());
    let w = &hit.scenarios[0].variants[0].lowest;
    assert_eq!(
        hit.violation_report(),
        [format!(
            "limits: {IMITATION}: violations in 1 of 4 episodes; the lowest, h = {:.3e}, in test episode {} (index in episodes/limits.json), step {}, t = {:.2} s, obstacle #1",
            hit.scenarios[0].variants[0].safety.min_h, w.episode, w.step, w.time
        )]
    );
    assert!(run.benchmark.violation_report().is_empty());
    let mut hit = v.clone();
    hit["scenarios"][1]["safety"]["violations"] = 1.into();
    let hit: eval::Benchmark = serde_json::from_value(hit).unwrap();
    assert!(hit.has_violation());
    let line = &hit.violation_report()[0];
    assert!(
        line.starts_with(
            "two: violations in 1 episodes of Ours, the constant, random or the optimum; min h = "
        ) && line.ends_with(" (episodes/two.json says where)"),
        "{line}"
    );
    // The headroom is the optimum's gain over the constant, split over the episodes.
    for sc in &run.benchmark.scenarios {
        let r = &sc.report;
        let h = &r.headroom;
        let want = r.constant.mean - r.optimal.mean;
        assert!((h.gain - want).abs() <= 1e-9 * (1.0 + want.abs()), "{h:?}");
        let parts = [
            h.deadlock_escapes,
            h.optimum_infeasible,
            h.constant_infeasible,
            h.other,
        ];
        assert_eq!(parts.iter().map(|p| p.episodes).sum::<usize>(), 4);
        let sum: f64 = parts.iter().map(|p| p.gain).sum();
        assert!((sum - h.gain).abs() <= 1e-9 * (1.0 + want.abs()), "{h:?}");
    }
    let md = std::fs::read_to_string(out.join("benchmark.md")).unwrap();
    assert!(
        md.contains("\n| Scenario | optimum's gain | deadlocks the optimum escapes |"),
        "{md}"
    );
    assert!(
        md.starts_with("| Scenario | Random | Best constant | Ours |"),
        "{md}"
    );
    assert!(
        md.contains("| two | reference net (benchmark/one_obstacle.toml) |"),
        "{md}"
    );
    assert!(md.contains(&format!("| two | {IMITATION} |")), "{md}");
    assert!(md.contains(&format!("| limits | {IMITATION} |")), "{md}");
    assert!(md.contains("- **limits**: box\n"), "{md}");
    assert!(
        md.contains("\nThe best constant: Adam's end point against a grid of equal poles on the first training batches:\n\n- **limits**: "),
        "{md}"
    );
    assert!(
        md.contains("(mean slack-QP loss on 6 training episodes: Adam's end point "),
        "{md}"
    );

    // Rerun on one thread, without figures: the same benchmark.json, byte for byte.
    let cfg = BenchmarkConfig::load(&protocol(&dir.0, false)).unwrap();
    let again = dir.0.join("again");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    pool.install(|| run_benchmark(&cfg, &again, &mut |_| {}))
        .unwrap();
    assert_eq!(
        std::fs::read(out.join("benchmark.json")).unwrap(),
        std::fs::read(again.join("benchmark.json")).unwrap()
    );
    assert!(!again.join("figures").exists());

    // The written protocol reruns the same benchmark from the resolved configs: the same
    // JSON but for the reference net's label, which names its config file.
    let written = BenchmarkConfig::load(&out.join("benchmark.toml")).unwrap();
    assert_eq!(
        written.raw().scenarios[1].config,
        Path::new("config/two.toml")
    );
    assert_eq!(written.raw().constant, cfg.raw().constant);
    let rerun = dir.0.join("rerun");
    run_benchmark(&written, &rerun, &mut |_| {}).unwrap();
    let relabelled = std::fs::read_to_string(rerun.join("benchmark.json"))
        .unwrap()
        .replace(
            "reference net (config/two.reference.toml)",
            "reference net (benchmark/one_obstacle.toml)",
        );
    assert_eq!(
        std::fs::read_to_string(out.join("benchmark.json")).unwrap(),
        relabelled
    );
}

#[test]
fn scenario_names_are_file_names() {
    let dir = TempDir::new("names");
    std::fs::create_dir_all(dir.0.join("benchmark")).unwrap();
    std::fs::write(
        dir.0.join("benchmark/limits.toml"),
        tiny("benchmark/limits.toml"),
    )
    .unwrap();
    for bad in ["", "../up", "/abs", "a.b", "a b", "-x", &"x".repeat(65)] {
        let path = dir.0.join("protocol.toml");
        std::fs::write(
            &path,
            format!("[[scenarios]]\nname = \"{bad}\"\nconfig = \"benchmark/limits.toml\"\n"),
        )
        .unwrap();
        match BenchmarkConfig::load(&path) {
            Err(eval::Error::Config { field, value, .. }) => {
                assert_eq!((field.as_str(), value.as_str()), ("scenarios[0].name", bad));
            }
            other => panic!("{bad:?}: expected a config error, got {other:?}"),
        }
    }
    let path = dir.0.join("protocol.toml");
    std::fs::write(
        &path,
        "[[scenarios]]\nname = \"Ok_name-2\"\nconfig = \"benchmark/limits.toml\"\n",
    )
    .unwrap();
    BenchmarkConfig::load(&path).unwrap();
}

#[test]
fn the_embedded_protocol_lists_five_scenarios() {
    let cfg = BenchmarkConfig::embedded().unwrap();
    let names: Vec<_> = cfg
        .raw()
        .scenarios
        .iter()
        .map(|s| s.name.as_str())
        .collect();
    assert_eq!(
        names,
        [
            "moving_starts",
            "limits",
            "two_obstacles",
            "wide_obstacles",
            "unicycle"
        ]
    );
    assert_eq!(cfg.raw().optimum.max_combinations, 400);
}

fn refused(text: &str, extra: &[(&str, &str)]) -> String {
    let dir = TempDir::new(&format!("bad-{}", text.len()));
    for (name, body) in extra {
        std::fs::write(dir.0.join(name), body).unwrap();
    }
    let path = dir.0.join("p.toml");
    std::fs::write(&path, text).unwrap();
    BenchmarkConfig::load(&path).unwrap_err().to_string()
}

#[test]
fn bad_protocols_are_clear_errors() {
    assert_eq!(
        refused("scenarios = []\n", &[]),
        "protocol config field `scenarios` = []: needs at least one scenario"
    );
    let one = "[[scenarios]]\nname = \"a\"\nconfig = \"a.toml\"\n";
    let cfg = [("a.toml", "[system]\norder = 2\n")];
    assert_eq!(
        refused(&format!("{one}{one}"), &cfg),
        "protocol config field `scenarios[1].name` = a: scenario names must be unique"
    );
    let msg = refused(one, &[]);
    assert!(msg.starts_with("scenario a: "), "{msg}");
    assert!(msg.contains("a.toml"), "{msg}");
    let msg = refused(
        "[[scenarios]]\nname = \"a\"\nconfig = \"a.toml\"\n",
        &[("a.toml", "[system]\norder = 0\n")],
    );
    assert!(msg.starts_with("scenario a: "), "{msg}");
    assert!(msg.contains("system.order"), "{msg}");
    let msg = refused(
        "[[scenarios]]\nname = \"a\"\nconfig = \"a.toml\"\nsize = 3\n",
        &cfg,
    );
    assert!(msg.contains("unknown field `size`"), "{msg}");
    let msg = refused(&format!("[optimum]\ngrid_points = 0\n{one}"), &cfg);
    assert!(msg.contains("optimum.grid_points"), "{msg}");
    assert_eq!(
        refused(
            &format!("[imitation]\nepisodes = 2\nneighbours = 3\n{one}"),
            &cfg
        ),
        "protocol config field `imitation.neighbours` = 3: must be in 1..=imitation.episodes (2)"
    );
    let msg = refused(&format!("[imitation]\nvote = \"mean\"\n{one}"), &cfg);
    assert!(msg.contains("unknown variant `mean`"), "{msg}");
    let msg = refused(&format!("[imitation]\nepisode = 2\n{one}"), &cfg);
    assert!(msg.contains("unknown field `episode`"), "{msg}");
}
