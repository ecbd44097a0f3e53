//! End-to-end tests of `cargo xtask train`, `simulate` and `gradcheck`: the built binary on
//! the shipped configs, good and bad flags.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn config(name: &str) -> PathBuf {
    root().join("configs").join(name)
}

fn tmp(name: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&p);
    let _ = std::fs::remove_file(&p);
    p
}

fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .output()
        .expect("the xtask binary runs")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn assert_bad(o: &Output, needle: &str) {
    assert_eq!(o.status.code(), Some(2), "stderr: {}", stderr(o));
    assert!(
        stderr(o).contains(needle),
        "stderr `{}` lacks `{needle}`",
        stderr(o)
    );
    assert!(
        o.stdout.is_empty(),
        "stdout: {}",
        String::from_utf8_lossy(&o.stdout)
    );
}

#[test]
fn train_writes_its_files_and_resume_continues_identically() {
    let di = config("double_integrator.toml");
    let full = tmp("train-full");
    let o = xtask(&[
        "train",
        "--config",
        s(&di),
        "--iterations",
        "4",
        "--envs",
        "3",
        "--out",
        s(&full),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["model.json", "checkpoint.json", "log.jsonl", "config.toml"] {
        assert!(full.join(f).is_file(), "missing {f}");
    }
    let log = std::fs::read_to_string(full.join("log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 4);
    let resolved = std::fs::read_to_string(full.join("config.toml")).unwrap();
    assert!(
        resolved.contains("iterations = 4") && resolved.contains("envs = 3"),
        "{resolved}"
    );

    let half = tmp("train-half");
    let o = xtask(&[
        "train",
        "--config",
        s(&di),
        "--iterations",
        "2",
        "--envs",
        "3",
        "--out",
        s(&half),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = xtask(&["train", "--resume", s(&half), "--iterations", "4"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let a = std::fs::read(full.join("model.json")).unwrap();
    let b = std::fs::read(half.join("model.json")).unwrap();
    assert!(a == b, "resumed model differs from the uninterrupted one");
    let log = std::fs::read_to_string(half.join("log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 4, "{log}");
}

#[test]
fn train_rejects_bad_input() {
    let out = tmp("train-bad");
    assert_bad(&xtask(&["train", "--out", s(&out)]), "--config");
    let missing = root().join("configs/nope.toml");
    assert_bad(
        &xtask(&["train", "--config", s(&missing), "--out", s(&out)]),
        "nope.toml",
    );
    let di = config("double_integrator.toml");
    assert_bad(
        &xtask(&["train", "--config", s(&di), "--envs", "0", "--out", s(&out)]),
        "train.envs",
    );
    assert_bad(
        &xtask(&[
            "train",
            "--config",
            s(&di),
            "--iterations",
            "-3",
            "--out",
            s(&out),
        ]),
        "-3",
    );
    assert_bad(
        &xtask(&["train", "--resume", s(&tmp("no-run"))]),
        "config.toml",
    );
}

#[test]
fn simulate_writes_the_documented_csv() {
    let out = tmp("sim.csv");
    let o = xtask(&[
        "simulate",
        "--config",
        s(&config("double_integrator.toml")),
        "--p",
        "2.0,3.0",
        "--env",
        "0,0,6,6,0.3",
        "--env",
        "0.3,-0.5,8,5,-0.2",
        "--x0",
        "-1.0,0.05,0,0",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        "t,x0,x1,x2,x3,u_perf0,u_perf1,u0,u1,delta0,delta1,h0,h1"
    );
    assert_eq!(lines.len(), 1 + 401, "T = 8 s / 0.02 s gives 401 samples");
    let first: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(first.len(), 13);
    assert_eq!(first[0].parse::<f64>().unwrap(), 0.0);
    assert_eq!(first[1].parse::<f64>().unwrap(), -1.0);
    let last: Vec<&str> = lines[401].split(',').collect();
    assert_eq!(last.len(), 13);
    assert!((last[0].parse::<f64>().unwrap() - 8.0).abs() < 1e-9);
    assert!(last[5..11].iter().all(|f| f.is_empty()), "{last:?}");
    // Hard QP: safe at every sample, zero slack.
    for l in &lines[1..] {
        let f: Vec<&str> = l.split(',').collect();
        assert!(
            f[11].parse::<f64>().unwrap() > 0.0 && f[12].parse::<f64>().unwrap() > 0.0,
            "{l}"
        );
        if !f[9].is_empty() {
            assert_eq!(f[9].parse::<f64>().unwrap(), 0.0);
        }
    }
}

#[test]
fn simulate_rejects_bad_input() {
    let di = config("double_integrator.toml");
    let out = tmp("sim-bad.csv");
    let base = ["simulate", "--config", s(&di), "--out", s(&out)];
    let run = |extra: &[&str]| {
        let mut a: Vec<&str> = base.to_vec();
        a.extend_from_slice(extra);
        xtask(&a)
    };
    let env = ["--env", "0,0,6,6,0"];
    let x0 = ["--x0", "-1,0,0,0"];
    assert_bad(&run(&[&env[..], &x0[..]].concat()), "--model");
    assert_bad(
        &run(&[&["--p", "1,2,3"], &env[..], &x0[..]].concat()),
        "order r = 2",
    );
    assert_bad(
        &run(&[&["--p", "0.01,1"], &env[..], &x0[..]].concat()),
        "validity bound",
    );
    assert_bad(
        &run(&[&["--p", "1,x"], &env[..], &x0[..]].concat()),
        "`x` is not a number",
    );
    assert_bad(
        &run(&[&["--p", "1,2", "--env", "0,0,6,6"], &x0[..]].concat()),
        "5 numbers",
    );
    assert_bad(
        &run(&[&["--p", "1,2", "--env", "0,0,-6,6,0"], &x0[..]].concat()),
        "l1",
    );
    assert_bad(
        &run(&[&["--p", "1,2"], &env[..], &["--x0", "-1,0"]].concat()),
        "n = 4",
    );
    assert_bad(
        &run(&[&["--p", "1,2"], &env[..], &["--x0", "0.1,0,0,0"]].concat()),
        "inside",
    );
    assert_bad(
        &run(&[&["--p", "1,2"], &env[..], &["--x0", "-1,0,nan,0"]].concat()),
        "not finite",
    );
    assert_bad(
        &run(&[&["--model", "/nonexistent/model.json"], &env[..], &x0[..]].concat()),
        "/nonexistent/model.json",
    );
}

#[test]
fn gradcheck_passes_and_reports() {
    let o = xtask(&[
        "gradcheck",
        "--config",
        s(&config("double_integrator.toml")),
        "--episodes",
        "2",
        "--directions",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("max relative error"), "{out}");
    // An impossible tolerance makes it fail with a non-zero exit.
    let o = xtask(&[
        "gradcheck",
        "--config",
        s(&config("double_integrator.toml")),
        "--episodes",
        "1",
        "--directions",
        "1",
        "--tolerance",
        "0",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_bad(
        &xtask(&[
            "gradcheck",
            "--config",
            s(&config("double_integrator.toml")),
            "--episodes",
            "0",
        ]),
        "--episodes",
    );
}

#[test]
fn reproduce_table1_small_run_writes_reports_and_eval_reads_a_model() {
    let dir = tmp("repro-small");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("table1.toml");
    std::fs::write(
        &cfg,
        "[overrides]\ntrain_iterations = 2\ntrain_envs = 3\nexperiments = 4\nsubtasks = 2\n\
         [optimum]\nstarts = 1\niterations = 2\n[figures]\nenabled = false\n",
    )
    .unwrap();
    let out = dir.join("out");
    let o = xtask(&["reproduce-table1", "--config", s(&cfg), "--out", s(&out)]);
    // A tiny run may fail an acceptance check (exit 1), never a usage error; files exist.
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("Double Integrator"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table1.json")).unwrap()).unwrap();
    let names: Vec<&str> = json["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .map(|sc| sc["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "double_integrator",
            "quadruple_integrator",
            "multiple_obstacles"
        ]
    );
    for sc in json["scenarios"].as_array().unwrap() {
        assert_eq!(sc["experiments"], 4);
        for k in ["ours", "random", "optimal"] {
            assert!(sc[k]["mean"].as_f64().unwrap().is_finite(), "{k}");
            assert!(sc[k]["std"].as_f64().unwrap() >= 0.0, "{k}");
        }
        assert_eq!(sc["safety"]["violations"], 0);
    }
    assert!(json["wall_seconds"].as_f64().unwrap() > 0.0);
    assert!(out.join("table1.md").is_file());

    // `eval` with a trained model.
    let run = dir.join("run");
    let di = config("double_integrator.toml");
    let o = xtask(&[
        "train",
        "--config",
        s(&di),
        "--iterations",
        "1",
        "--envs",
        "2",
        "--out",
        s(&run),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let small = dir.join("di_small.toml");
    let text = std::fs::read_to_string(&di)
        .unwrap()
        .replace("experiments = 200", "experiments = 4")
        .replace("subtasks = 4", "subtasks = 2");
    std::fs::write(&small, text).unwrap();
    let eval_out = dir.join("eval");
    let model = run.join("model.json");
    let o = xtask(&[
        "eval",
        "--config",
        s(&small),
        "--model",
        s(&model),
        "--out",
        s(&eval_out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // A model for the wrong system is rejected with exit 2.
    let qi = config("quadruple_integrator.toml");
    assert_bad(
        &xtask(&[
            "eval",
            "--config",
            s(&qi),
            "--model",
            s(&model),
            "--out",
            s(&eval_out),
        ]),
        "",
    );
    assert_bad(
        &xtask(&[
            "reproduce-table1",
            "--config",
            s(&dir.join("missing.toml")),
            "--out",
            s(&out),
        ]),
        "missing.toml",
    );
}
