//! End-to-end tests of `cargo xtask train`, `gradcheck`, `eval` and `reproduce-table1`: the
//! built binary on the shipped configs (edited copies where a test needs other values),
//! good and bad flags, and what each command leaves on disk. `simulate` is in
//! `simulate.rs`.

mod common;

use std::path::Path;
use std::process::{Command, Output, Stdio};

use alphanet::AlphaNet;
use common::{
    assert_bad, assert_ok, config, edited_config, s, snapshot, stderr, stdout, tmp,
    train_small_model, xtask,
};
use trainer::Config;
use trainer::train::Checkpoint;

const RUN_FILES: [&str; 4] = ["checkpoint.json", "config.toml", "log.jsonl", "model.json"];

/// `train --config CONFIG --iterations N --envs 3 --out DIR` plus `extra`.
fn train(config: &Path, iterations: usize, out: &Path, extra: &[&str]) -> Output {
    let n = iterations.to_string();
    let mut args = vec![
        "train",
        "--config",
        s(config),
        "--iterations",
        &n,
        "--envs",
        "3",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    xtask(&args)
}

/// The names of the entries of `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut all: Vec<String> = std::fs::read_dir(dir)
        .expect("directory exists")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    all.sort();
    all
}

/// The `iteration` fields of the log's lines.
fn logged_iterations(dir: &Path) -> Vec<u64> {
    std::fs::read_to_string(dir.join("log.jsonl"))
        .expect("the log")
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("a JSON line");
            v["iteration"].as_u64().expect("an iteration")
        })
        .collect()
}

/// A pid that no process has: one of a child that has exited.
fn dead_pid() -> u32 {
    let mut child = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .arg("--help")
        .stdout(Stdio::null())
        .spawn()
        .expect("the xtask binary runs");
    let pid = child.id();
    child.wait().expect("the child exits");
    pid
}

#[test]
fn train_writes_model_checkpoint_log_and_config() {
    let out = tmp("train-files");
    let o = train(&config("double_integrator.toml"), 4, &out, &[]);
    assert_ok(&o);
    let text = stdout(&o);
    assert!(
        text.starts_with("trained 4 iterations (0 -> 4) in "),
        "{text}"
    );
    assert!(
        text.ends_with(&format!("\nwrote {}\n", out.join("model.json").display())),
        "{text}"
    );
    assert_eq!(names(&out), RUN_FILES);
    assert_eq!(logged_iterations(&out), [0, 1, 2, 3]);
    let resolved = Config::load(&out.join("config.toml")).expect("the resolved config loads");
    let tr = resolved.train();
    assert_eq!(
        (tr.iterations, tr.envs, tr.seed, tr.checkpoint_every),
        (4, 3, 0, 10)
    );
    let (state, ck_cfg) = Checkpoint::load(&out.join("checkpoint.json")).expect("checkpoint");
    assert_eq!(state.iteration, 4);
    assert_eq!(ck_cfg.to_toml(), resolved.to_toml());
    let model = AlphaNet::load_json(out.join("model.json")).expect("the model loads");
    assert!(
        model == state.net,
        "model.json is not the checkpoint's network"
    );
}

#[test]
fn train_resume_continues_bit_identically() {
    let dir = tmp("train-resume");
    // Two iterations per run in the file, so that the run below is resumed with its own
    // config and only --iterations changes.
    let cfg = dir.join("small.toml");
    edited_config(
        "double_integrator.toml",
        &cfg,
        &[
            ("iterations = 100", "iterations = 2"),
            ("envs = 30", "envs = 3"),
            ("checkpoint_every = 10", "checkpoint_every = 1"),
        ],
    );
    let full = dir.join("full");
    assert_ok(&train(&cfg, 4, &full, &[]));
    let half = dir.join("half");
    assert_ok(&xtask(&["train", "--config", s(&cfg), "--out", s(&half)]));
    assert_eq!(logged_iterations(&half), [0, 1]);
    let o = xtask(&[
        "train",
        "--resume",
        s(&half),
        "--config",
        s(&cfg),
        "--iterations",
        "4",
    ]);
    assert_ok(&o);
    assert!(
        stdout(&o).starts_with("trained 2 iterations (2 -> 4) in "),
        "{}",
        stdout(&o)
    );
    for f in RUN_FILES {
        let a = std::fs::read(full.join(f)).expect("uninterrupted run");
        let b = std::fs::read(half.join(f)).expect("resumed run");
        assert!(
            a == b,
            "{f} of the resumed run differs from the uninterrupted one"
        );
    }
    // The comparison can fail: another seed gives another model.
    let other = dir.join("other");
    assert_ok(&train(&cfg, 4, &other, &["--seed", "1"]));
    assert!(
        std::fs::read(full.join("model.json")).ok() != std::fs::read(other.join("model.json")).ok()
    );
    // The run's own resolved config is accepted too; a finished run has nothing to do.
    let o = xtask(&[
        "train",
        "--resume",
        s(&full),
        "--config",
        s(&full.join("config.toml")),
    ]);
    assert_ok(&o);
    assert_eq!(
        stdout(&o),
        "nothing to do: 4 of 4 iterations already done; the run's files are unchanged\n"
    );
    for f in RUN_FILES {
        assert!(
            std::fs::read(full.join(f)).ok() == std::fs::read(half.join(f)).ok(),
            "{f}"
        );
    }
    // Fewer iterations than the run has done: nothing to do, and nothing rewritten (the
    // config used to be rewritten to claim 2 iterations while the log held 4).
    let before = snapshot(&full);
    let o = xtask(&["train", "--resume", s(&full), "--iterations", "2"]);
    assert_ok(&o);
    assert_eq!(
        stdout(&o),
        "nothing to do: 4 of 2 iterations already done; the run's files are unchanged\n"
    );
    assert!(
        before == snapshot(&full),
        "a run with nothing to do was rewritten"
    );
    // A run killed between its last checkpoint and its model gets the model, nothing else.
    std::fs::remove_file(full.join("model.json")).expect("model exists");
    let o = xtask(&["train", "--resume", s(&full)]);
    assert_ok(&o);
    assert_eq!(
        stdout(&o),
        format!(
            "nothing to do: 4 of 4 iterations already done\nwrote {}\n",
            full.join("model.json").display()
        )
    );
    assert!(
        before["model.json"].0 == std::fs::read(full.join("model.json")).expect("written"),
        "the model differs from the run's"
    );
    for f in ["checkpoint.json", "log.jsonl", "config.toml"] {
        assert!(before[f] == snapshot(&full)[f], "{f} was rewritten");
    }
}

#[test]
fn train_refuses_an_existing_run_and_force_replaces_it() {
    let dir = tmp("train-existing");
    let di = config("double_integrator.toml");
    let run = dir.join("run");
    assert_ok(&train(&di, 4, &run, &[]));
    let stale = format!(".model.json.alphanet-tmp.{}.0", dead_pid());
    std::fs::write(run.join(&stale), "{\"form").expect("writable");
    let before = snapshot(&run);
    for extra in [&[][..], &["--seed", "3"]] {
        let o = train(&di, 4, &run, extra);
        assert_bad(
            &o,
            &[&format!(
                "{} already holds a training run ({} exists): continue it with --resume {}, or replace it with --force",
                run.display(),
                run.join("model.json").display(),
                run.display()
            )],
        );
        assert!(
            before == snapshot(&run),
            "a refused command wrote into the run"
        );
    }
    // One file of a run is enough to refuse.
    let partial = dir.join("partial");
    std::fs::create_dir_all(&partial).expect("writable");
    std::fs::write(partial.join("log.jsonl"), "").expect("writable");
    assert_bad(
        &train(&di, 1, &partial, &[]),
        &[&format!(
            "({} exists, {} does not): nothing to resume; replace it with --force",
            partial.join("log.jsonl").display(),
            partial.join("checkpoint.json").display()
        )],
    );
    assert_eq!(names(&partial), ["log.jsonl"]);

    let o = train(&di, 1, &run, &["--force"]);
    assert_ok(&o);
    assert!(stdout(&o).starts_with("trained 1 iterations (0 -> 1) in "));
    assert_eq!(
        names(&run),
        RUN_FILES,
        "the stale temporary file is removed too"
    );
    assert_eq!(logged_iterations(&run), [0]);
    let fresh = dir.join("fresh");
    assert_ok(&train(&di, 1, &fresh, &[]));
    for f in RUN_FILES {
        assert!(
            std::fs::read(run.join(f)).ok() == std::fs::read(fresh.join(f)).ok(),
            "{f} after --force differs from a fresh run's"
        );
    }
}

#[test]
fn train_refuses_an_out_that_contains_its_config() {
    let dir = tmp("train-config-inside");
    let inner = dir.join("inner");
    let cfg = inner.join("c.toml");
    edited_config("double_integrator.toml", &cfg, &[]);
    for out in [&inner, &dir, &inner.join(".")] {
        assert_bad(
            &train(&cfg, 1, out, &[]),
            &[&format!(
                "--out {} contains the input --config {}, which the run could overwrite",
                out.display(),
                cfg.display()
            )],
        );
        assert_eq!(names(&inner), ["c.toml"]);
    }
    assert_eq!(names(&dir), ["inner"]);
}

#[test]
fn train_resume_refuses_other_configs_and_flags_and_leaves_the_run_untouched() {
    let run = tmp("train-resume-refusals");
    assert_ok(&train(&config("double_integrator.toml"), 2, &run, &[]));
    let before = snapshot(&run);
    let quad = config("quadruple_integrator.toml");
    // The shipped double integrator differs from the run in train.envs (30, not 3).
    let di = config("double_integrator.toml");
    for other in [&quad, &di] {
        let o = xtask(&["train", "--resume", s(&run), "--config", s(other)]);
        assert_bad(
            &o,
            &[&format!(
                "--config {} is not the configuration of the run in {} (only --iterations may change on resume",
                other.display(),
                run.display()
            )],
        );
    }
    assert_bad(
        &xtask(&["train", "--resume", s(&run), "--envs", "3"]),
        &["--envs and --seed cannot change a run being resumed"],
    );
    assert_bad(
        &xtask(&["train", "--resume", s(&run), "--seed", "0"]),
        &["--envs and --seed cannot change a run being resumed"],
    );
    assert_bad(
        &xtask(&["train", "--resume", s(&run), "--out", s(&run)]),
        &["'--resume <RESUME>' cannot be used with '--out <OUT>'"],
    );
    assert_bad(
        &xtask(&["train", "--resume", s(&run), "--force"]),
        &["'--resume <RESUME>' cannot be used with '--force'"],
    );
    assert!(
        before == snapshot(&run),
        "a refused resume wrote into the run"
    );
}

/// A checkpoint whose net overflows in the first resumed iteration is the user's input:
/// exit 2, a message that says so, and the run's files unchanged (it was exit 1).
#[test]
fn a_resume_whose_checkpoint_fails_at_once_exits_2_and_leaves_the_run_untouched() {
    let run = tmp("train-resume-bad-net");
    assert_ok(&train(&config("double_integrator.toml"), 2, &run, &[]));
    let ck = run.join("checkpoint.json");
    let (mut state, cfg) = Checkpoint::load(&ck).expect("checkpoint");
    state.net.params_mut().fill(1e300);
    Checkpoint::save(&state, &cfg, &ck).expect("saved");
    let before = snapshot(&run);
    let o = xtask(&["train", "--resume", s(&run), "--iterations", "3"]);
    assert_bad(
        &o,
        &[
            &format!(
                "error: --resume {}: the first resumed iteration fails on the checkpoint's state \
                 and the run's config; the run's files are unchanged: iteration 2: ",
                run.display()
            ),
            "after 2 Adam steps",
        ],
    );
    let after = snapshot(&run);
    let changed: Vec<&String> = after
        .keys()
        .chain(before.keys())
        .filter(|k| before.get(*k) != after.get(*k))
        .collect();
    assert!(changed.is_empty(), "the failed resume rewrote {changed:?}");
}

#[test]
fn train_resume_refuses_a_corrupted_checkpoint() {
    let run = tmp("train-corrupted");
    assert_ok(&train(&config("double_integrator.toml"), 2, &run, &[]));
    let path = run.join("checkpoint.json");
    let good = std::fs::read_to_string(&path).expect("checkpoint");
    let payload = good.find("\"payload\":").expect("an envelope");
    let at = payload
        + good[payload..]
            .find(|c: char| c.is_ascii_digit())
            .expect("a digit");
    let digit = good.as_bytes()[at];
    let flipped = if digit == b'9' {
        '8'
    } else {
        char::from(digit + 1)
    };
    let bad = format!("{}{flipped}{}", &good[..at], &good[at + 1..]);
    std::fs::write(&path, &bad).expect("writable");
    let before = snapshot(&run);
    let o = xtask(&["train", "--resume", s(&run), "--iterations", "4"]);
    assert_bad(&o, &[&format!("{}: checksum mismatch", path.display())]);
    assert!(
        before == snapshot(&run),
        "a refused resume wrote into the run"
    );
    // The flipped digit was the only fault.
    std::fs::write(&path, &good).expect("writable");
    assert_ok(&xtask(&["train", "--resume", s(&run), "--iterations", "4"]));
    assert_eq!(logged_iterations(&run), [0, 1, 2, 3]);
}

#[test]
fn train_refuses_a_diverging_step_and_writes_no_null() {
    let no_null = |dir: &Path| {
        for (name, (bytes, _)) in snapshot(dir) {
            assert!(
                !String::from_utf8_lossy(&bytes).contains("null"),
                "{name} holds a null"
            );
        }
    };
    let dir = tmp("train-diverging");
    // learning_rate = 1e308: the very first Adam step would overflow and is refused.
    let huge = dir.join("lr1e308.toml");
    edited_config(
        "double_integrator.toml",
        &huge,
        &[
            ("learning_rate = 1e-3", "learning_rate = 1e308"),
            ("checkpoint_every = 10", "checkpoint_every = 1"),
        ],
    );
    let run = dir.join("first-step");
    let o = train(&huge, 5, &run, &[]);
    assert_eq!(o.status.code(), Some(1), "stderr: {}", stderr(&o));
    assert!(o.stdout.is_empty(), "{}", stdout(&o));
    assert!(
        stderr(&o).starts_with(
            "error: non-finite value: iteration 0, learning rate 1e308: Adam step refused: params["
        ) && stderr(&o).contains("would become inf; parameters and moments are unchanged"),
        "{}",
        stderr(&o)
    );
    assert_eq!(names(&run), ["config.toml", "log.jsonl"]);
    assert_eq!(logged_iterations(&run), Vec::<u64>::new());
    no_null(&run);

    // learning_rate = 1e300: the first step is finite, but the stepped net's outputs are not;
    // the step is refused before anything but the config and the empty log is written.
    let ruinous = dir.join("lr1e300.toml");
    edited_config(
        "double_integrator.toml",
        &ruinous,
        &[
            ("learning_rate = 1e-3", "learning_rate = 1e300"),
            ("checkpoint_every = 10", "checkpoint_every = 1"),
        ],
    );
    let run = dir.join("ruinous-step");
    let o = train(&ruinous, 5, &run, &[]);
    assert_eq!(o.status.code(), Some(1), "stderr: {}", stderr(&o));
    assert!(o.stdout.is_empty(), "{}", stdout(&o));
    assert_eq!(
        stderr(&o),
        "error: non-finite value: iteration 0: the Adam step (learning rate 1e300) ruins the \
         net (output[0] is not finite: inf); parameters and moments are unchanged\n"
    );
    assert_eq!(names(&run), ["config.toml", "log.jsonl"]);
    assert_eq!(logged_iterations(&run), Vec::<u64>::new());
    no_null(&run);
    // That run has no checkpoint: a rerun says there is nothing to resume (not "continue
    // it with --resume", which would fail), and --force replaces it.
    let before = snapshot(&run);
    let o = train(&ruinous, 5, &run, &[]);
    assert_bad(
        &o,
        &[&format!(
            "{} holds a training run that stopped before its first checkpoint ({} exists, {} does not): nothing to resume; replace it with --force",
            run.display(),
            run.join("log.jsonl").display(),
            run.join("checkpoint.json").display()
        )],
    );
    assert!(
        before == snapshot(&run),
        "a refused command wrote into the run"
    );

    // learning_rate = 1e100: the first step gives finite but huge parameters (checkpointed),
    // the second iteration's forward pass overflows.
    let big = dir.join("lr1e100.toml");
    edited_config(
        "double_integrator.toml",
        &big,
        &[
            ("learning_rate = 1e-3", "learning_rate = 1e100"),
            ("checkpoint_every = 10", "checkpoint_every = 1"),
        ],
    );
    let run = dir.join("second-step");
    let o = train(&big, 5, &run, &[]);
    assert_eq!(o.status.code(), Some(1), "stderr: {}", stderr(&o));
    assert!(o.stdout.is_empty(), "{}", stdout(&o));
    let message = stderr(&o);
    assert_eq!(
        message,
        "error: iteration 1: b[0] is not finite: -inf (in the rollouts of the net after 1 Adam \
         steps at learning rate 1e100)\n"
    );
    assert_eq!(names(&run), ["checkpoint.json", "config.toml", "log.jsonl"]);
    assert_eq!(logged_iterations(&run), [0]);
    no_null(&run);
    let (state, _) = Checkpoint::load(&run.join("checkpoint.json")).expect("loadable");
    assert_eq!(state.iteration, 1);
    assert!(state.net.params().iter().all(|v| v.is_finite()));
    // Resuming meets the same step and keeps the last good checkpoint; with no progress of
    // its own, the failure is the input's (exit 2).
    let checkpoint = snapshot(&run).remove("checkpoint.json");
    let o = xtask(&["train", "--resume", s(&run)]);
    assert_eq!(o.status.code(), Some(2), "stderr: {}", stderr(&o));
    assert_eq!(
        stderr(&o),
        format!(
            "error: --resume {}: the first resumed iteration fails on the checkpoint's state \
             and the run's config; the run's files are unchanged: {}",
            run.display(),
            message.trim_start_matches("error: ")
        )
    );
    assert!(checkpoint == snapshot(&run).remove("checkpoint.json"));
    assert_eq!(names(&run), ["checkpoint.json", "config.toml", "log.jsonl"]);
    assert_eq!(logged_iterations(&run), [0]);
}

#[test]
fn train_removes_stale_temp_files_when_a_run_starts() {
    let dir = tmp("train-stale");
    let pid = dead_pid();
    let stale = format!(".checkpoint.json.alphanet-tmp.{pid}.0");
    let kept = [".checkpoint.json.alphanet-tmp.x.0", "notes.txt"];
    let fill = |d: &Path| {
        std::fs::create_dir_all(d).expect("writable");
        for f in [stale.as_str()].iter().chain(&kept) {
            std::fs::write(d.join(f), "{\"form").expect("writable");
        }
    };
    let with_kept = |files: &[&str]| {
        let mut all: Vec<String> = files.iter().chain(&kept).map(|f| f.to_string()).collect();
        all.sort();
        all
    };
    // A new run in a directory that holds only leftovers.
    let run = dir.join("new");
    fill(&run);
    assert_ok(&train(&config("double_integrator.toml"), 2, &run, &[]));
    assert_eq!(names(&run), with_kept(&RUN_FILES));
    // A resumed run.
    fill(&run);
    assert_ok(&xtask(&["train", "--resume", s(&run), "--iterations", "3"]));
    assert_eq!(names(&run), with_kept(&RUN_FILES));
    assert_eq!(logged_iterations(&run), [0, 1, 2]);
}

#[test]
fn train_rejects_bad_input() {
    let out = tmp("train-bad");
    let di = config("double_integrator.toml");
    assert_bad(
        &xtask(&["train", "--out", s(&out)]),
        &["train needs --config FILE"],
    );
    assert_bad(
        &xtask(&["train", "--config", s(&di)]),
        &["train needs --out DIR (or --resume DIR)"],
    );
    let missing = Path::new("/nonexistent/nope.toml");
    assert_bad(
        &xtask(&["train", "--config", s(missing), "--out", s(&out)]),
        &["/nonexistent/nope.toml"],
    );
    assert_bad(
        &xtask(&["train", "--config", s(&di), "--envs", "0", "--out", s(&out)]),
        &["config field `train.envs` = 0: must be at least 1"],
    );
    assert_bad(
        &xtask(&[
            "train",
            "--config",
            s(&di),
            "--envs",
            "100001",
            "--out",
            s(&out),
        ]),
        &["config field `train.envs` = 100001: must be at most 100000"],
    );
    assert_bad(
        &xtask(&[
            "train",
            "--config",
            s(&di),
            "--iterations",
            "x",
            "--out",
            s(&out),
        ]),
        &["'x'", "--iterations"],
    );
    assert_bad(
        &xtask(&[
            "train",
            "--config",
            s(&di),
            "--iterations=-3",
            "--out",
            s(&out),
        ]),
        &["'-3'", "--iterations"],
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
        &["'-3'"],
    );
    let no_run = tmp("train-no-run");
    assert_bad(
        &xtask(&["train", "--resume", s(&no_run)]),
        &[&format!(
            "cannot read {}",
            no_run.join("checkpoint.json").display()
        )],
    );
    assert!(!out.exists() && !no_run.exists());
}

/// A negative number after a space reaches the value parser, which names the flag and the
/// value as typed (also `-1e-3`, which clap's negative-number test does not take).
#[test]
fn negative_values_are_reported_with_their_flag() {
    let di = config("double_integrator.toml");
    for (flag, value, reason) in [
        ("--tolerance", "-1", "must be finite and positive"),
        ("--tolerance", "-1e-3", "must be finite and positive"),
        ("--atol", "-1e-9", "must be finite and non-negative"),
    ] {
        let o = xtask(&["gradcheck", "--config", s(&di), flag, value]);
        assert_bad(&o, &[]);
        assert_eq!(
            first_line(&o),
            format!(
                "error: invalid value '{value}' for '{flag} <{}>': {reason}",
                flag[2..].to_uppercase()
            )
        );
    }
    let out = tmp("train-negative");
    let o = xtask(&[
        "train",
        "--config",
        s(&di),
        "--iterations",
        "-3",
        "--out",
        s(&out),
    ]);
    assert_bad(&o, &[]);
    assert_eq!(
        first_line(&o),
        "error: invalid value '-3' for '--iterations <ITERATIONS>': invalid digit found in string"
    );
    assert!(!out.exists());
}

/// The first line of the command's stderr.
fn first_line(o: &Output) -> String {
    stderr(o).lines().next().unwrap_or_default().to_owned()
}

/// `gradcheck` output: each row's relative error and verdict, the printed maximum and the
/// count of passing directions.
fn gradcheck_rows(text: &str) -> (Vec<(f64, bool)>, f64, usize) {
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("episode  analytic               finite difference      relative error  verdict")
    );
    let rest: Vec<&str> = lines.collect();
    let (last, rows) = rest.split_last().expect("a summary line");
    let rows = rows
        .iter()
        .map(|r| {
            let cols: Vec<&str> = r.split_whitespace().collect();
            let verdict = match cols.last() {
                Some(&"pass") => true,
                Some(&"FAIL") => false,
                _ => panic!("row `{r}`"),
            };
            let rel = cols[cols.len() - 2]
                .parse()
                .unwrap_or_else(|_| panic!("row `{r}`"));
            (rel, verdict)
        })
        .collect();
    let summary = last
        .strip_prefix("max relative error: ")
        .unwrap_or_else(|| panic!("summary `{last}`"));
    let (max, rest) = summary.split_once("; ").expect("a count");
    let passed = rest.split(' ').next().and_then(|v| v.parse().ok());
    (
        rows,
        max.parse().unwrap_or_else(|_| panic!("summary `{last}`")),
        passed.unwrap_or_else(|| panic!("summary `{last}`")),
    )
}

#[test]
fn gradcheck_passes_on_integrators_and_the_unicycle() {
    for name in [
        "double_integrator.toml",
        "double_integrator_3d.toml",
        "unicycle.toml",
    ] {
        let o = xtask(&[
            "gradcheck",
            "--config",
            s(&config(name)),
            "--episodes",
            "1",
            "--directions",
            "2",
        ]);
        assert_ok(&o);
        let text = stdout(&o);
        let (rows, max, passed) = gradcheck_rows(&text);
        assert_eq!(rows.len(), 2, "{name}: {text}");
        assert!(
            rows.iter().all(|(e, ok)| *e <= max && *ok),
            "{name}: {text}"
        );
        assert!(rows.iter().any(|(e, _)| *e == max), "{name}: {text}");
        assert!(max <= 1e-5, "{name}: {text}");
        assert_eq!(passed, 2, "{name}: {text}");
        assert!(
            text.ends_with("; 2 of 2 directions pass (tolerance 1.0e-5, atol 5.0e-8)\n"),
            "{name}: {text}"
        );
    }
}

/// Above a tolerance of 1e-300 with no absolute floor, the direction fails; the default
/// floor of 5e-8 alone accepts it (its difference is rounding, far below 5e-8).
#[test]
fn gradcheck_fails_with_exit_1_above_the_tolerance() {
    let run = |atol: &str| {
        xtask(&[
            "gradcheck",
            "--config",
            s(&config("double_integrator.toml")),
            "--episodes",
            "1",
            "--directions",
            "1",
            "--tolerance",
            "1e-300",
            "--atol",
            atol,
        ])
    };
    let o = run("0");
    assert_eq!(o.status.code(), Some(1), "stderr: {}", stderr(&o));
    let text = stdout(&o);
    let (rows, max, passed) = gradcheck_rows(&text);
    assert_eq!(rows.len(), 1, "{text}");
    assert!(!rows[0].1, "{text}");
    assert!(max > 1e-300, "{text}");
    assert_eq!(passed, 0, "{text}");
    assert!(
        text.ends_with("; 0 of 1 directions pass (tolerance 1.0e-300, atol 0.0e0)\n"),
        "{text}"
    );
    assert_eq!(
        stderr(&o),
        "gradcheck FAILED: 1 of 1 directions have |a - f| > 0.0e0 + 1.0e-300 max(|a|, |f|)\n"
    );
    let o = run("5e-8");
    assert_ok(&o);
    let (rows, _, passed) = gradcheck_rows(&stdout(&o));
    assert_eq!(
        (rows.len(), rows[0].1, passed),
        (1, true, 1),
        "{}",
        stdout(&o)
    );
}

#[test]
fn gradcheck_rejects_bad_input() {
    let dir = tmp("gradcheck-bad");
    let model = train_small_model(&dir.join("run"));
    let di = config("double_integrator.toml");
    let invalid = |value: &str, flag: &str, reason: &str| {
        format!(
            "error: invalid value '{value}' for '{flag} <{}>': {reason}",
            flag[2..].to_uppercase()
        )
    };
    let positive = "must be finite and positive";
    let non_negative = "must be finite and non-negative";
    let cases: [(&[&str], String); 15] = [
        (
            &["--tolerance", "nan"],
            invalid("nan", "--tolerance", positive),
        ),
        (&["--tolerance=-1"], invalid("-1", "--tolerance", positive)),
        (
            &["--tolerance", "-1"],
            invalid("-1", "--tolerance", positive),
        ),
        (
            &["--tolerance", "inf"],
            invalid("inf", "--tolerance", positive),
        ),
        (&["--tolerance", "0"], invalid("0", "--tolerance", positive)),
        (
            &["--tolerance", "tiny"],
            invalid("tiny", "--tolerance", positive),
        ),
        (&["--atol", "nan"], invalid("nan", "--atol", non_negative)),
        (&["--atol", "-0.1"], invalid("-0.1", "--atol", non_negative)),
        (&["--atol", "inf"], invalid("inf", "--atol", non_negative)),
        (
            &["--episodes", "0"],
            "error: --episodes and --directions must be at least 1".to_owned(),
        ),
        (
            &["--directions", "0"],
            "error: --episodes and --directions must be at least 1".to_owned(),
        ),
        (
            &["--episodes", "10001"],
            "error: --episodes and --directions must be at most 10000".to_owned(),
        ),
        (
            &["--directions", "10001"],
            "error: --episodes and --directions must be at most 10000".to_owned(),
        ),
        (
            &["--model", "/nonexistent/model.json"],
            "/nonexistent/model.json".to_owned(),
        ),
        (
            &["--config", "/nonexistent/c.toml"],
            "/nonexistent/c.toml".to_owned(),
        ),
    ];
    for (extra, needle) in cases {
        let mut args = vec!["gradcheck"];
        if !extra.contains(&"--config") {
            args.extend(["--config", s(&di)]);
        }
        args.extend_from_slice(extra);
        let o = xtask(&args);
        assert_bad(&o, &[&needle]);
        if needle.starts_with("error: ") {
            assert_eq!(first_line(&o), needle, "{extra:?}");
        }
    }
    let o = xtask(&[
        "gradcheck",
        "--config",
        s(&config("quadruple_integrator.toml")),
        "--model",
        s(&model),
    ]);
    assert_bad(
        &o,
        &[&format!("{}: shape mismatch", model.display()), "order 4"],
    );
}

/// The double integrator's config with a 4-episode test set in 2 subtasks.
fn small_eval_config(path: &Path) {
    edited_config(
        "double_integrator.toml",
        path,
        &[
            ("experiments = 200", "experiments = 4"),
            ("subtasks = 4", "subtasks = 2"),
        ],
    );
}

#[test]
fn eval_writes_its_reports() {
    let dir = tmp("eval-ok");
    let model = train_small_model(&dir.join("run"));
    let cfg = dir.join("di_small.toml");
    small_eval_config(&cfg);
    let out = dir.join("eval");
    let o = xtask(&[
        "eval",
        "--config",
        s(&cfg),
        "--model",
        s(&model),
        "--out",
        s(&out),
    ]);
    assert_ok(&o);
    assert!(
        stdout(&o).contains(&format!(
            "Wrote eval.json, eval.md, episodes.json, constant.json, config.toml, figures/ under {}",
            out.display()
        )),
        "{}",
        stdout(&o)
    );
    assert_eq!(
        names(&out),
        [
            "config.toml",
            "constant.json",
            "episodes.json",
            "eval.json",
            "eval.md",
            "figures"
        ]
    );
    assert_eq!(names(&out.join("figures")), ["ours_vs_optimum.svg"]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("eval.json")).expect("eval.json"))
            .expect("JSON");
    assert_eq!(report["experiments"], 4, "{report}");
    assert_eq!(report["safety"]["violations"], 0, "{report}");
}

/// `eval`'s whole stderr when the double integrator's `model` meets a config that needs
/// `needs` (layout, order and what the net would have to be trained for).
fn foreign_model_message(model: &Path, needs: &str) -> String {
    format!(
        "error: {}: network (inputs (obstacle 5, state 4, context 0), order 2, \
         trained for `system Integrator {{ order: 2, dim: 2 }}; relative degree 2; obstacle shapes \
         ellipse; context None`) cannot run a config that needs ({needs})\n",
        model.display()
    )
}

#[test]
fn eval_refuses_an_out_holding_its_inputs_and_a_model_for_another_system() {
    let dir = tmp("eval-bad");
    let run = dir.join("run");
    let model = train_small_model(&run);
    let cfg_dir = dir.join("cfg");
    let cfg = cfg_dir.join("di_small.toml");
    small_eval_config(&cfg);
    let before = (snapshot(&run), snapshot(&cfg_dir));
    let eval = |config: &Path, out: &Path| {
        xtask(&[
            "eval",
            "--config",
            s(config),
            "--model",
            s(&model),
            "--out",
            s(out),
        ])
    };
    assert_bad(
        &eval(&cfg, &run),
        &[&format!(
            "--out {} contains the input --model {}, which the run could overwrite",
            run.display(),
            model.display()
        )],
    );
    assert_bad(
        &eval(&cfg, &cfg_dir),
        &[&format!(
            "--out {} contains the input --config {}, which the run could overwrite",
            cfg_dir.display(),
            cfg.display()
        )],
    );
    assert_bad(
        &eval(&cfg, &dir),
        &[&format!(
            "--out {} contains the input --config",
            dir.display()
        )],
    );
    assert!(before == (snapshot(&run), snapshot(&cfg_dir)));

    let out = dir.join("eval");
    let cases = [
        (
            "quadruple_integrator.toml",
            "inputs (obstacle 5, state 8, context 0), order 4, \
             `system Integrator { order: 4, dim: 2 }; relative degree 4; obstacle shapes ellipse; context None`",
        ),
        (
            "double_integrator_3d.toml",
            "inputs (obstacle 6, state 6, context 0), order 2, \
             `system Integrator { order: 2, dim: 3 }; relative degree 2; obstacle shapes ellipsoid; context None`",
        ),
    ];
    for (name, needs) in cases {
        let o = eval(&config(name), &dir.join(name));
        assert_bad(&o, &[]);
        assert_eq!(stderr(&o), foreign_model_message(&model, needs));
        assert!(!dir.join(name).exists());
    }
    let missing = Path::new("/nonexistent/model.json");
    let o = xtask(&[
        "eval",
        "--config",
        s(&cfg),
        "--model",
        s(missing),
        "--out",
        s(&out),
    ]);
    assert_bad(&o, &["cannot read /nonexistent/model.json"]);
    assert!(!out.exists());
}

/// A refused eval writes nothing: a missing `--out` is not created, an existing empty one
/// stays empty.
#[test]
fn eval_refused_for_a_model_mismatch_creates_nothing() {
    let dir = tmp("eval-mismatch-out");
    let model = train_small_model(&dir.join("run"));
    let missing = dir.join("eval");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).expect("writable");
    let needs = "inputs (obstacle 5, state 8, context 0), order 4, \
                 `system Integrator { order: 4, dim: 2 }; relative degree 4; obstacle shapes \
                 ellipse; context None`";
    for out in [&missing, &empty] {
        let o = xtask(&[
            "eval",
            "--config",
            s(&config("quadruple_integrator.toml")),
            "--model",
            s(&model),
            "--out",
            s(out),
        ]);
        assert_bad(&o, &[]);
        assert_eq!(stderr(&o), foreign_model_message(&model, needs));
    }
    assert!(
        !missing.exists(),
        "a refused eval created {}",
        missing.display()
    );
    assert!(
        snapshot(&empty).is_empty(),
        "a refused eval wrote into {}",
        empty.display()
    );
}

/// Same layout sizes, another system: the model file's record of its system refuses it.
#[test]
fn eval_rejects_a_double_integrator_model_on_the_unicycle() {
    let dir = tmp("eval-unicycle-model");
    let model = train_small_model(&dir.join("run"));
    let cfg = dir.join("unicycle_small.toml");
    edited_config(
        "unicycle.toml",
        &cfg,
        &[
            ("experiments = 200", "experiments = 4"),
            ("subtasks = 4", "subtasks = 2"),
        ],
    );
    let out = dir.join("eval");
    let o = xtask(&[
        "eval",
        "--config",
        s(&cfg),
        "--model",
        s(&model),
        "--out",
        s(&out),
    ]);
    assert_bad(&o, &[]);
    assert_eq!(
        stderr(&o),
        foreign_model_message(
            &model,
            "inputs (obstacle 5, state 4, context 0), order 2, \
             `system Unicycle; relative degree 2; obstacle shapes ellipse; context None`"
        )
    );
    assert!(!out.exists());
}

#[test]
fn reproduce_table1_small_run_writes_reports() {
    let dir = tmp("reproduce-small");
    std::fs::create_dir_all(&dir).expect("writable");
    let cfg = dir.join("table1.toml");
    std::fs::write(
        &cfg,
        "[overrides]\ntrain_iterations = 2\ntrain_envs = 3\nexperiments = 4\nsubtasks = 2\n\
         [optimum]\ngrid_points = 3\nrefine_starts = 1\niterations = 2\n\
         [constant]\ngrid_points = 3\n[figures]\nenabled = false\n",
    )
    .expect("writable");
    let out = dir.join("out");
    let o = xtask(&["reproduce-table1", "--config", s(&cfg), "--out", s(&out)]);
    // "Ours below the best constant" is reported, not required: the barely trained nets
    // lose to the best constant in all three scenarios, exactly those checks are unticked,
    // and the run succeeds.
    assert_ok(&o);
    let checks: Vec<(bool, String)> = stdout(&o)
        .lines()
        .filter_map(|l| {
            let (ticked, rest) = if let Some(r) = l.strip_prefix("- [x] ") {
                (true, r)
            } else {
                (false, l.strip_prefix("- [ ] ")?)
            };
            let name = rest.split(": ").take(2).collect::<Vec<_>>().join(": ");
            Some((ticked, name))
        })
        .collect();
    let mut expected = Vec::new();
    for sc in [
        "double_integrator",
        "quadruple_integrator",
        "multiple_obstacles",
    ] {
        expected.push((true, format!("{sc}: optimum no worse than Ours")));
        expected.push((true, format!("{sc}: no continuous-time safety violation")));
        expected.push((false, format!("{sc}: Ours below the best constant")));
    }
    assert_eq!(checks, expected, "{}", stdout(&o));
    assert!(stdout(&o).contains("Double Integrator"), "{}", stdout(&o));
    // Figures are off: the summary lists no figures/, and none were written.
    let wrote = stdout(&o)
        .lines()
        .find(|l| l.starts_with("Wrote "))
        .expect("a summary line")
        .to_owned();
    assert!(
        wrote.ends_with("(table1.json, table1.md, config/, models/, episodes/)."),
        "{wrote}"
    );
    assert!(
        !out.join("figures")
            .join("fig1_motivating_example.svg")
            .exists()
    );
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("table1.json")).expect("table1.json"),
    )
    .expect("JSON");
    let scenarios = json["scenarios"].as_array().expect("scenarios");
    let names: Vec<&str> = scenarios
        .iter()
        .map(|sc| sc["name"].as_str().expect("a name"))
        .collect();
    assert_eq!(
        names,
        [
            "double_integrator",
            "quadruple_integrator",
            "multiple_obstacles"
        ]
    );
    for sc in scenarios {
        assert_eq!(sc["experiments"], 4);
        for k in ["ours", "constant", "random", "optimal"] {
            assert!(sc[k]["mean"].as_f64().expect("a mean").is_finite(), "{k}");
            assert!(sc[k]["std"].as_f64().expect("a std") >= 0.0, "{k}");
        }
        assert_eq!(sc["safety"]["violations"], 0);
    }
    assert!(out.join("table1.md").is_file());
    assert_bad(
        &xtask(&[
            "reproduce-table1",
            "--config",
            s(&dir.join("missing.toml")),
            "--out",
            s(&out),
        ]),
        &[s(&dir.join("missing.toml"))],
    );
}
