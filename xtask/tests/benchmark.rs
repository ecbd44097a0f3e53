//! `cargo xtask benchmark`: a scaled-down protocol end to end (exit 0, the files, the
//! table on stdout) and the exit status 2 of bad flags and files.

mod common;

use common::{assert_bad, config, s, stdout, tmp, xtask};

/// A protocol of one scaled-down scenario (the shipped wide-obstacles config) in `dir`.
fn tiny_protocol(dir: &std::path::Path) -> std::path::PathBuf {
    common::edited_config(
        "benchmark/wide_obstacles.toml",
        &dir.join("wide.toml"),
        &[
            ("iterations = 400", "iterations = 2"),
            ("envs = 30", "envs = 3"),
            ("experiments = 200", "experiments = 4"),
            ("subtasks = 4", "subtasks = 2"),
        ],
    );
    let path = dir.join("protocol.toml");
    std::fs::write(
        &path,
        "figures = false\n[optimum]\ngrid_points = 3\nrefine_starts = 1\niterations = 3\n\
         [constant]\ngrid_points = 3\n[[scenarios]]\nname = \"wide\"\nconfig = \"wide.toml\"\n\
         purpose = \"sizes\"\n",
    )
    .unwrap();
    path
}

#[test]
fn a_small_protocol_runs_and_writes_its_files() {
    let dir = tmp("bench-small");
    let protocol = tiny_protocol(&dir);
    let out = dir.join("out");
    let o = xtask(&["benchmark", "--config", s(&protocol), "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(0), "{}", common::stderr(&o));
    let text = stdout(&o);
    assert!(
        text.starts_with("| Scenario | Random | Best constant |"),
        "{text}"
    );
    assert!(text.contains("| wide | "), "{text}");
    assert!(text.contains("- **wide**: sizes"), "{text}");
    for f in [
        "benchmark.json",
        "benchmark.md",
        "config/wide.toml",
        "episodes/wide.json",
        "models/wide.json",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert!(!out.join("figures").exists());
    // Figures are off, so the summary line does not list them.
    assert!(
        text.contains(
            "(benchmark.json, benchmark.md, benchmark.toml, config/, models/, episodes/)."
        ),
        "{text}"
    );

    // A second run into the same directory is refused and changes nothing; --force replaces.
    let before = std::fs::read(out.join("benchmark.json")).unwrap();
    std::fs::write(out.join("benchmark.json"), b"mine").unwrap();
    let o = xtask(&["benchmark", "--config", s(&protocol), "--out", s(&out)]);
    assert_bad(&o, &["--out", "already holds files", "--force"]);
    assert_eq!(std::fs::read(out.join("benchmark.json")).unwrap(), b"mine");
    let o = xtask(&[
        "benchmark",
        "--config",
        s(&protocol),
        "--out",
        s(&out),
        "--force",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", common::stderr(&o));
    assert_eq!(std::fs::read(out.join("benchmark.json")).unwrap(), before);
}

/// `eval` and `reproduce-table1` into a directory that holds a training run are refused
/// (exit 2) and leave every file as it was.
#[test]
fn eval_and_reproduce_never_replace_a_run_without_force() {
    let dir = tmp("bench-no-replace");
    let run = dir.join("run");
    let trained = common::train_small_model(&run);
    // The model outside the run, so that only the run's files stand in the way.
    let model = dir.join("model.json");
    std::fs::copy(&trained, &model).unwrap();
    let snapshot = common::snapshot(&run);
    let o = xtask(&[
        "eval",
        "--config",
        s(&config("double_integrator.toml")),
        "--model",
        s(&model),
        "--out",
        s(&run),
    ]);
    assert_bad(&o, &["--out", "already holds files", "--force"]);
    assert_eq!(common::snapshot(&run), snapshot);
    let o = xtask(&["reproduce-table1", "--out", s(&run)]);
    assert_bad(&o, &["--out", "already holds files"]);
    assert_eq!(common::snapshot(&run), snapshot);
}

#[test]
fn bad_flags_and_files_exit_2() {
    let dir = tmp("bench-bad");
    let protocol = tiny_protocol(&dir);
    // --out containing the protocol would overwrite what was read.
    let o = xtask(&["benchmark", "--config", s(&protocol), "--out", s(&dir)]);
    assert_bad(&o, &["--out", "--config"]);
    let missing = dir.join("missing.toml");
    let o = xtask(&[
        "benchmark",
        "--config",
        s(&missing),
        "--out",
        s(&dir.join("o")),
    ]);
    assert_bad(&o, &["missing.toml"]);
    std::fs::write(dir.join("bad.toml"), "scenarios = []\n").unwrap();
    let o = xtask(&[
        "benchmark",
        "--config",
        s(&dir.join("bad.toml")),
        "--out",
        s(&dir.join("o")),
    ]);
    assert_bad(&o, &["`scenarios` = []: needs at least one scenario"]);
    assert!(!dir.join("o").exists());
    let o = xtask(&["benchmark", "--frobnicate"]);
    assert_bad(&o, &["--frobnicate"]);
}
