//! Inputs are never lost and out-of-range values are bad input: the scenario files a
//! protocol names are inputs of `reproduce-table1`, `benchmark` and `optimize-poles` (an
//! `--out` holding one is refused even with `--force`); `train --out` may not be a file;
//! numbers of command-line lists beyond the documented bound (1e12) are refused by flag; a model whose
//! poles overflow is refused (exit 2) before `eval` or `simulate` run anything; so is a
//! `RAYON_NUM_THREADS` that is not a thread count or above 1024.

mod common;

use std::path::Path;

use common::*;

fn write(path: &Path, text: &str) {
    std::fs::create_dir_all(path.parent().expect("a parent")).expect("writable");
    std::fs::write(path, text).expect("writable");
}

#[test]
fn protocols_may_not_name_a_scenario_file_inside_out() {
    let dir = tmp("inputs-protocol-scenarios");
    let out = dir.join("out");
    let scenario = out.join("config").join("double_integrator.toml");
    edited_config("double_integrator.toml", &scenario, &[]);
    let original = std::fs::read(&scenario).expect("written");

    // reproduce-table1 (and reproduce-paper, which shares the check) writes
    // out/config/double_integrator.toml: the user's file would be replaced.
    let table1 = dir.join("table1.toml");
    write(
        &table1,
        "[scenarios]\ndouble_integrator = \"out/config/double_integrator.toml\"\n",
    );
    let expected = format!(
        "--out {} contains the input scenarios.double_integrator {}, which the run could overwrite",
        out.display(),
        dir.join("out/config/double_integrator.toml").display()
    );
    for command in ["reproduce-table1", "reproduce-paper"] {
        let o = xtask(&[command, "--config", s(&table1), "--out", s(&out), "--force"]);
        assert_bad(&o, &[&expected]);
    }

    // benchmark: a scenario's config and its reference config.
    let bench = dir.join("bench.toml");
    for (key, field) in [("config", "config"), ("reference", "reference")] {
        let text = if key == "config" {
            "[[scenarios]]\nname = \"one\"\nconfig = \"out/config/double_integrator.toml\"\n"
                .to_owned()
        } else {
            format!(
                "[[scenarios]]\nname = \"one\"\nconfig = \"{}\"\nreference = \"out/config/double_integrator.toml\"\n",
                config("double_integrator.toml").display()
            )
        };
        write(&bench, &text);
        let o = xtask(&[
            "benchmark",
            "--config",
            s(&bench),
            "--out",
            s(&out),
            "--force",
        ]);
        assert_bad(
            &o,
            &[&format!(
                "--out {} contains the input scenarios[0].{field} {}",
                out.display(),
                dir.join("out/config/double_integrator.toml").display()
            )],
        );
    }

    // optimize-poles --out equal to a scenario file of its protocol.
    let o = xtask(&[
        "optimize-poles",
        "--config",
        s(&config("double_integrator.toml")),
        "--env",
        "0,0,6,6,0",
        "--x0",
        "-1,0,0,0",
        "--protocol",
        s(&table1),
        "--out",
        s(&scenario),
        "--force",
    ]);
    assert_bad(
        &o,
        &[&format!(
            "--out {} would overwrite the input scenarios.double_integrator",
            scenario.display()
        )],
    );

    assert_eq!(std::fs::read(&scenario).expect("still there"), original);
    let mut left: Vec<_> = walk(&out);
    left.sort();
    assert_eq!(
        left,
        std::slice::from_ref(&scenario),
        "nothing else was written"
    );
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).expect("readable") {
        let p = e.expect("entry").path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn train_out_may_not_be_a_file() {
    let file = tmp("inputs-train-out-file");
    std::fs::write(&file, "keep me").expect("writable");
    let o = xtask(&[
        "train",
        "--config",
        s(&config("double_integrator.toml")),
        "--iterations",
        "1",
        "--out",
        s(&file),
    ]);
    assert_bad(
        &o,
        &[&format!(
            "--out {} is an existing file, not a run directory (choose another path)",
            file.display()
        )],
    );
    assert_eq!(std::fs::read_to_string(&file).expect("kept"), "keep me");
}

#[test]
fn flag_values_beyond_the_magnitude_bound_are_refused_by_flag() {
    let out = tmp("inputs-huge-flags.csv");
    let sim = |env: &str, x0: &str, p: &str| {
        xtask(&[
            "simulate",
            "--config",
            s(&config("double_integrator.toml")),
            "--env",
            env,
            "--x0",
            x0,
            "--p",
            p,
            "--out",
            s(&out),
        ])
    };
    assert_bad(
        &sim("0,0,6,6,1e300", "-1,0,0,0", "4,4"),
        &["--env #1: `1e300` is beyond 1e12 in absolute value (in `0,0,6,6,1e300`)"],
    );
    assert_bad(
        &sim("0,0,6,6,0", "-1,1e13,0,0", "4,4"),
        &["--x0: `1e13` is beyond 1e12 in absolute value (in `-1,1e13,0,0`)"],
    );
    assert_bad(
        &sim("0,0,6,6,0", "-1,0,0,0", "2.187e297,2.532e297"),
        &["--p: `2.187e297` is beyond 1e12 in absolute value"],
    );
    // At the bound: accepted (poles 1e12 on an ordinary obstacle; the sampled-data row
    // keeps the episode safe between samples).
    let o = sim("0,0,6,6,0", "-1,0,0,0", "1e12,1e12");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(out.exists(), "the accepted run wrote its CSV");
}

#[test]
fn a_model_whose_poles_overflow_is_bad_input_for_eval_and_simulate() {
    let dir = tmp("inputs-overflowing-model");
    let model = train_small_model(&dir.join("run"));
    let mut net = alphanet::AlphaNet::load_json(&model).expect("a trained model");
    // Every weight 0 and the output biases 1e200 (the flat layout ends with them): the
    // poles are 1e200, finite, their product (the gain k_2) is not.
    let n = net.params().len();
    let r = net.order();
    for (i, v) in net.params_mut().iter_mut().enumerate() {
        *v = if i >= n - r { 1e200 } else { 0.0 };
    }
    let bad = dir.join("bad.json");
    net.save_json(&bad).expect("writable");
    let small = dir.join("small.toml");
    edited_config(
        "double_integrator.toml",
        &small,
        &[("experiments = 200", "experiments = 4")],
    );
    let o = xtask(&[
        "eval",
        "--config",
        s(&small),
        "--model",
        s(&bad),
        "--out",
        s(&dir.join("eval")),
    ]);
    assert_bad(
        &o,
        &[
            &format!("error: test episode 0: --model {}: ", bad.display()),
            "give ECBF gains beyond the range of f64",
        ],
    );
    assert!(!dir.join("eval").exists(), "nothing written");
    let o = xtask(&[
        "simulate",
        "--config",
        s(&config("double_integrator.toml")),
        "--env",
        "0,0,6,6,0",
        "--x0",
        "-1,0,0,0",
        "--model",
        s(&bad),
        "--out",
        s(&dir.join("sim.csv")),
    ]);
    assert_bad(
        &o,
        &[
            &format!("--model {}: ", bad.display()),
            "beyond the range of f64",
        ],
    );
}

#[test]
fn a_run_whose_log_lost_iterations_is_not_resumed() {
    let dir = tmp("inputs-truncated-log");
    let cfg = dir.join("small.toml");
    edited_config(
        "double_integrator.toml",
        &cfg,
        &[
            ("iterations = 100", "iterations = 3"),
            ("envs = 30", "envs = 3"),
            ("checkpoint_every = 10", "checkpoint_every = 1"),
        ],
    );
    let run = dir.join("run");
    assert_ok(&xtask(&["train", "--config", s(&cfg), "--out", s(&run)]));
    let log = run.join("log.jsonl");
    let full = std::fs::read_to_string(&log).expect("a log");
    let lines: Vec<&str> = full.lines().collect();
    assert_eq!(lines.len(), 3);
    let resume = || xtask(&["train", "--resume", s(&run), "--iterations", "5"]);
    // The middle iteration's line removed: refused, and nothing in the run changes.
    for (broken, needle) in [
        (
            format!("{}\n{}\n", lines[0], lines[2]),
            "line 2 holds iteration 2 where iteration 1 was expected: the log was truncated or edited (the checkpoint is at iteration 3; start the run again with --force)",
        ),
        (
            format!("{}\n", lines[0]),
            "the log ends at iteration 1, the checkpoint is at iteration 3: the log was truncated (start the run again with --force)",
        ),
        (
            format!("{}\nnot json\n{}\n{}\n", lines[0], lines[1], lines[2]),
            "line 2 is not an iteration report",
        ),
    ] {
        std::fs::write(&log, &broken).expect("writable");
        let before = snapshot(&run);
        assert_bad(&resume(), &[&format!("error: {}: {needle}", log.display())]);
        assert!(before == snapshot(&run), "the run is untouched");
    }
    // A missing log.
    std::fs::remove_file(&log).expect("removable");
    assert_bad(
        &resume(),
        &[
            &format!("error: {}: ", log.display()),
            "the log of iterations 0..3 is lost",
        ],
    );
    // The whole log plus an incomplete last line (a killed write): resumed.
    std::fs::write(&log, format!("{full}{{\"iteration\": 3, \"lo")).expect("writable");
    assert_ok(&resume());
    let after = std::fs::read_to_string(&log).expect("a log");
    assert_eq!(after.lines().count(), 5);
    assert!(after.starts_with(&full), "the first three lines are kept");
}

#[test]
fn a_sampler_that_gives_up_is_bad_input() {
    let dir = tmp("inputs-sampler-gives-up");
    let cfg = dir.join("c.toml");
    write(
        &cfg,
        "[system]\norder = 2\n[env]\nmin_h_start_goal = 100000.0\nmax_rejections = 10\n[train]\niterations = 1\nenvs = 2\n",
    );
    let o = xtask(&["train", "--config", s(&cfg), "--out", s(&dir.join("run"))]);
    assert_bad(
        &o,
        &[
            "error: config field `env.min_h_start_goal` = 100000: 10 environment draws in a row put the start or the goal within it of an obstacle",
        ],
    );
}

#[cfg(unix)]
#[test]
fn an_output_that_is_not_a_regular_file_is_not_replaced() {
    let fifo = tmp("inputs-fifo");
    let status = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo runs");
    assert!(status.success());
    let o = xtask(&[
        "simulate",
        "--config",
        s(&config("double_integrator.toml")),
        "--env",
        "0,0,6,6,0",
        "--x0",
        "-1,0,0,0",
        "--p",
        "4,4",
        "--out",
        s(&fifo),
        "--force",
    ]);
    assert_bad(
        &o,
        &[&format!(
            "--out {} is not a regular file (a device, pipe or socket is not replaced)",
            fifo.display()
        )],
    );
    use std::os::unix::fs::FileTypeExt;
    assert!(
        std::fs::metadata(&fifo)
            .expect("still there")
            .file_type()
            .is_fifo()
    );
}

#[cfg(unix)]
#[test]
fn a_run_directory_in_use_is_refused() {
    let dir = tmp("inputs-run-in-use");
    std::fs::create_dir_all(&dir).expect("writable");
    let held = trainer::train::lock_run_dir(&dir).expect("lockable");
    let o = xtask(&[
        "train",
        "--config",
        s(&config("double_integrator.toml")),
        "--iterations",
        "1",
        "--envs",
        "2",
        "--out",
        s(&dir),
    ]);
    assert_bad(
        &o,
        &[&format!(
            "error: {} is in use by another training process (one run directory, one process)",
            dir.display()
        )],
    );
    assert_eq!(std::fs::read_dir(&dir).expect("readable").count(), 0);
    drop(held);
}

/// A `--config` file or a `--resume` directory that does not exist is bad input that
/// names its flag, in every command that reads one.
#[test]
fn a_missing_config_or_run_names_its_flag() {
    let dir = tmp("inputs-missing");
    let missing = dir.join("nope.toml");
    let m = s(&missing);
    let expected = format!("error: --config {m}: ");
    let out = dir.join("out");
    let csv = dir.join("out.csv");
    let commands: [&[&str]; 5] = [
        &["train", "--config", m, "--out", s(&out)],
        &[
            "simulate",
            "--config",
            m,
            "--env",
            "0,0,6,6,0",
            "--x0",
            "-1,0,0,0",
            "--p",
            "6,6",
            "--out",
            s(&csv),
        ],
        &["eval", "--config", m, "--model", m, "--out", s(&out)],
        &["gradcheck", "--config", m],
        &[
            "optimize-poles",
            "--config",
            m,
            "--env",
            "0,0,6,6,0",
            "--x0",
            "-1,0,0,0",
            "--out",
            s(&csv),
        ],
    ];
    for args in commands {
        let o = xtask(args);
        assert_bad(&o, &[&expected]);
        assert!(
            stderr(&o).starts_with(&expected),
            "{args:?}: {}",
            stderr(&o)
        );
    }
    let run = dir.join("no-run");
    let o = xtask(&["train", "--resume", s(&run)]);
    assert_bad(
        &o,
        &[&format!(
            "error: --resume {}: cannot read {}",
            run.display(),
            run.join("checkpoint.json").display()
        )],
    );
    assert!(!out.exists() && !csv.exists() && !run.exists());
}

/// A fresh net that gets no gradient (every output below its validity bound: the
/// eight-unit net of seed 0) is bad input: `train` exits 2 naming the settings, and leaves
/// no model.
#[test]
fn train_refuses_a_fresh_net_without_a_gradient() {
    let dir = tmp("inputs-no-gradient");
    let cfg = dir.join("dead.toml");
    edited_config(
        "double_integrator.toml",
        &cfg,
        &[("hidden = [100, 100]", "hidden = [8]")],
    );
    let run = dir.join("run");
    let o = xtask(&[
        "train",
        "--config",
        s(&cfg),
        "--out",
        s(&run),
        "--iterations",
        "3",
    ]);
    assert_bad(
        &o,
        &[
            "iteration 0: the batch gradient is exactly zero (poles in [0.1, 0.1])",
            "net.hidden",
        ],
    );
    assert!(!run.join("model.json").exists());
    assert!(!run.join("checkpoint.json").exists());
}

#[test]
fn a_thread_count_rayon_would_ignore_or_take_minutes_to_start_is_bad_input() {
    let out = tmp("inputs-threads.csv");
    let sim = |threads: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_xtask"))
            .args([
                "simulate",
                "--config",
                s(&config("double_integrator.toml")),
                "--env",
                "0,0,6,6,0",
                "--x0",
                "-1,0,0,0",
                "--p",
                "4,4",
                "--out",
                s(&out),
                "--force",
            ])
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .expect("the xtask binary runs")
    };
    // A pool of 100,000 threads did not start within minutes; rayon ignores "all".
    assert_bad(
        &sim("100000"),
        &["error: environment variable RAYON_NUM_THREADS = \"100000\": at most 1024 threads"],
    );
    assert_bad(
        &sim("all"),
        &["error: environment variable RAYON_NUM_THREADS = \"all\": not a thread count"],
    );
    assert!(!out.exists(), "nothing was written");
    for ok in ["3", "0", ""] {
        let o = sim(ok);
        assert_eq!(o.status.code(), Some(0), "{ok:?}: {}", stderr(&o));
    }
    assert!(out.exists(), "the accepted runs wrote their CSV");
}
