//! The argument handling of the eval examples (`convergence`, `stratified_constant`,
//! `state_feedback`, `side_choice`, `es_train`): every
//! bad argument exits 2 with a message naming it, before any training or evaluation runs;
//! `-h` prints the usage and exits 0.
//!
//! `cargo test` builds the examples next to the test binaries (`target/<profile>/examples`),
//! so these tests run the built programs.

// The unit tests of the examples' shared modules: `side_choice`'s choice net and
// neighbour choice, `es_train`'s search direction (an example's own tests would need
// `test = true`, which stops `cargo test` from building it as a program).
#[path = "../examples/common/choice_net.rs"]
mod choice_net;
#[path = "../examples/common/es.rs"]
mod es;
#[path = "../examples/common/neighbours.rs"]
mod neighbours;

use std::path::PathBuf;
use std::process::{Command, Output};

/// The built example `name`, beside this test's directory of binaries.
fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("path of the test binary");
    // target/<profile>/deps/examples-<hash> -> target/<profile>/examples/<name>
    let dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("the test binary lives in target/<profile>/deps")
        .join("examples");
    let path = dir.join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(
        path.exists(),
        "{} is not built: `cargo test -p eval` builds the examples (a single `--test` does not)",
        path.display()
    );
    path
}

fn run(name: &str, args: &[&str]) -> Output {
    let config = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/benchmark/limits.toml"
    );
    let args: Vec<&str> = args
        .iter()
        .map(|a| if *a == "CONFIG" { config } else { a })
        .collect();
    Command::new(example(name))
        .args(&args)
        .output()
        .expect("the example runs")
}

/// Exit status 2 and a message on stderr that contains `needle`, nothing on stdout.
fn refused(name: &str, args: &[&str], needle: &str) {
    let out = run(name, args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name} {args:?}: {stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains(needle),
        "{name} {args:?}: expected {needle:?} in {stderr:?}"
    );
    assert!(out.stdout.is_empty(), "{name} {args:?} printed a result");
}

#[test]
fn convergence_refuses_bad_arguments_by_name() {
    let c = "convergence";
    refused(c, &[], "usage: convergence CONFIG");
    refused(c, &["/nonexistent/config.toml"], "/nonexistent/config.toml");
    refused(
        c,
        &["CONFIG", "abc"],
        "ITERATIONS must be a non-negative integer, got \"abc\"",
    );
    refused(
        c,
        &["CONFIG", "-5"],
        "ITERATIONS must be a non-negative integer, got \"-5\"",
    );
    refused(
        c,
        &["CONFIG", "10", "x"],
        "EVERY must be a non-negative integer, got \"x\"",
    );
    refused(
        c,
        &["CONFIG", "10", "5", "1.5"],
        "VAL must be a non-negative integer, got \"1.5\"",
    );
    refused(
        c,
        &["CONFIG", "10", "0"],
        "EVERY and VAL must be at least 1 (got 0 and 200)",
    );
    refused(
        c,
        &["CONFIG", "10", "5", "0"],
        "EVERY and VAL must be at least 1 (got 5 and 0)",
    );
    refused(
        c,
        &["CONFIG", "1000001"],
        "ITERATIONS must be at most 1000000",
    );
    refused(c, &["CONFIG", "10", "5", "100001"], "VAL at most 100000");
    refused(
        c,
        &["CONFIG", "1", "1", "1", "extra"],
        "unexpected argument \"extra\"",
    );
}

#[test]
fn stratified_constant_refuses_bad_arguments_by_name() {
    let s = "stratified_constant";
    refused(s, &[], "usage: stratified_constant CONFIG");
    refused(s, &["/nonexistent/config.toml"], "/nonexistent/config.toml");
    refused(
        s,
        &["CONFIG", "many"],
        "TRAIN must be a non-negative integer, got \"many\"",
    );
    refused(
        s,
        &["CONFIG", "10", "-1"],
        "BINS must be a non-negative integer, got \"-1\"",
    );
    refused(
        s,
        &["CONFIG", "10", "2", "g"],
        "GRID must be a non-negative integer, got \"g\"",
    );
    refused(
        s,
        &["CONFIG", "3", "4"],
        "need TRAIN >= BINS >= 1 and GRID >= 1 (got TRAIN = 3, BINS = 4, GRID = 24)",
    );
    refused(
        s,
        &["CONFIG", "10", "0"],
        "(got TRAIN = 10, BINS = 0, GRID = 24)",
    );
    refused(
        s,
        &["CONFIG", "10", "2", "0"],
        "(got TRAIN = 10, BINS = 2, GRID = 0)",
    );
    refused(s, &["CONFIG", "100001"], "TRAIN must be at most 100000");
    refused(
        s,
        &["CONFIG", "10", "2", "1001"],
        "GRID at most 1000 (got TRAIN = 10, GRID = 1001)",
    );
    refused(
        s,
        &["CONFIG", "1", "1", "1", "extra"],
        "unexpected argument \"extra\"",
    );
    refused(s, &["CONFIG", "--effort"], "--effort needs a weight");
    refused(
        s,
        &["CONFIG", "--effort", "-1"],
        "--effort must be a finite weight >= 0, got \"-1\"",
    );
    refused(
        s,
        &["CONFIG", "--total-effort", "inf"],
        "--total-effort must be a finite weight >= 0, got \"inf\"",
    );
    refused(s, &["CONFIG", "--effort", "nan"], "got \"nan\"");
}

#[test]
fn state_feedback_refuses_bad_arguments_and_other_systems() {
    let s = "state_feedback";
    refused(s, &[], "usage: state_feedback CONFIG");
    refused(s, &["/nonexistent/config.toml"], "/nonexistent/config.toml");
    refused(
        s,
        &["CONFIG", "x"],
        "TRAIN must be a non-negative integer, got \"x\"",
    );
    refused(s, &["CONFIG", "0"], "TRAIN must be in 1..=100000, got 0");
    refused(
        s,
        &["CONFIG", "100001"],
        "TRAIN must be in 1..=100000, got 100001",
    );
    refused(
        s,
        &["CONFIG", "5", "extra"],
        "unexpected argument \"extra\"",
    );
    for other in ["two_obstacles", "unicycle"] {
        let config = format!(
            "{}/../../configs/benchmark/{other}.toml",
            env!("CARGO_MANIFEST_DIR")
        );
        refused(
            s,
            &[&config],
            "needs the planar double integrator (order = 2, 2D) with one ellipse obstacle",
        );
    }
}

#[test]
fn state_feedback_reports_every_family_against_the_constant() {
    // A small selection set; the example itself checks its simulator against the
    // benchmark's rollout before it selects anything (an error otherwise).
    let out = run("state_feedback", &["CONFIG", "4"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("4 training episodes, 200 test episodes"),
        "{stdout}"
    );
    for line in [
        "(the reference)",
        "  braking envelope Braking {",
        "  time to contact  Contact {",
    ] {
        assert!(stdout.contains(line), "{line:?} missing in {stdout}");
    }
    assert_eq!(stdout.matches("lower in ").count(), 2, "{stdout}");
}

#[test]
fn side_choice_refuses_bad_arguments_by_name() {
    let s = "side_choice";
    refused(s, &[], "usage: side_choice CONFIG");
    refused(s, &["/nonexistent/config.toml"], "/nonexistent/config.toml");
    refused(
        s,
        &["CONFIG", "many"],
        "TRAIN must be a non-negative integer, got \"many\"",
    );
    refused(
        s,
        &["CONFIG", "10", "-2"],
        "GRID must be a non-negative integer, got \"-2\"",
    );
    refused(
        s,
        &["CONFIG", "1"],
        "need 2 <= TRAIN <= 100000 and GRID >= 1 (got TRAIN = 1, GRID = 10)",
    );
    refused(s, &["CONFIG", "100001"], "(got TRAIN = 100001, GRID = 10)");
    refused(s, &["CONFIG", "10", "0"], "(got TRAIN = 10, GRID = 0)");
    refused(
        s,
        &["CONFIG", "10", "4097"],
        "GRID^m must be at most 4096 (got GRID = 4097 and m = 1 obstacle(s))",
    );
    refused(
        s,
        &["CONFIG", "10", "2", "both"],
        "CHOICES must be all, neighbours or net, got \"both\"",
    );
    refused(
        s,
        &["CONFIG", "10", "2", "net", "extra"],
        "unexpected argument \"extra\"",
    );
    let two = two_obstacles();
    refused(
        s,
        &[&two, "60000", "10"],
        "TRAIN x GRID^m must be at most 5000000 (got TRAIN = 60000, 100 candidates)",
    );
    refused(
        s,
        &[&two, "10", "65"],
        "GRID^m must be at most 4096 (got GRID = 65 and m = 2 obstacle(s))",
    );
}

fn two_obstacles() -> String {
    format!(
        "{}/../../configs/benchmark/two_obstacles.toml",
        env!("CARGO_MANIFEST_DIR")
    )
}

/// The line of `stdout` that starts (after indentation) with `label`.
fn line_of<'a>(stdout: &'a str, label: &str) -> &'a str {
    stdout
        .lines()
        .find(|l| l.trim_start().starts_with(label))
        .unwrap_or_else(|| panic!("no line {label:?} in {stdout}"))
}

#[test]
fn side_choice_scores_the_constants_the_choice_and_the_oracle() {
    let two = two_obstacles();
    let out = run("side_choice", &[&two, "12", "3"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains(
            "12 training episodes, 200 test episodes, 9 candidates (3 per obstacle, 2 obstacle(s)); 0 of the 1908 scored rollouts go below h = 0"
        ),
        "{stdout}"
    );
    // The grid of 3 values in [0.5, 200] is 0.5, 10 and 200; the equal constant is one
    // of them on both obstacles, and it is its own reference.
    let eq = line_of(&stdout, "equal constant [");
    assert!(
        ["[0.5, 0.5]", "[10.0, 10.0]", "[200.0, 200.0]"]
            .iter()
            .any(|c| eq.contains(c)),
        "{eq}"
    );
    assert!(
        eq.contains(
            "+0.00 % vs equal constant, paired +0.000 +- 0.000, lower in   0, higher in   0"
        ),
        "{eq}"
    );
    // The hindsight oracle takes every episode's best candidate, so it is never above the
    // equal constant and strictly below it somewhere.
    let oracle = line_of(&stdout, "per-episode best candidate");
    assert!(oracle.contains("higher in   0"), "{oracle}");
    assert!(!oracle.contains("lower in   0,"), "{oracle}");
    assert!(stdout.contains("leave-one-out on training"), "{stdout}");
    assert!(
        stdout.contains("  choice net (18 features, epoch "),
        "{stdout}"
    );

    // CHOICES fits one of the learned choices only; the rest is the same.
    for (choices, has, lacks) in [
        (
            "net",
            "  choice net (18 features",
            "leave-one-out on training",
        ),
        ("neighbours", "leave-one-out on training", "choice net"),
    ] {
        let one = run("side_choice", &[&two, "12", "3", choices]);
        let one = String::from_utf8_lossy(&one.stdout);
        assert!(
            one.contains(has) && !one.contains(lacks),
            "{choices}: {one}"
        );
        for label in [
            "equal constant [",
            "per-slot constant [",
            "per-episode best",
        ] {
            assert_eq!(line_of(&one, label), line_of(&stdout, label), "{choices}");
        }
        if choices == "net" {
            assert_eq!(
                line_of(&one, "choice net ("),
                line_of(&stdout, "choice net ("),
                "the choice net does not depend on the neighbour choice"
            );
        }
    }

    // With actuator limits the largest grid value (200) makes the hard QP infeasible and
    // collides in most episodes: counted in the header. The constants and the oracle
    // avoid it, but the choice net fitted on 12 episodes picks it for two test episodes,
    // which collide: the run prints everything and then fails by name.
    let out = run("side_choice", &["CONFIG", "12", "3"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stdout}");
    assert!(
        stdout.contains("3 candidates (3 per obstacle, 1 obstacle(s)); 211 of the 636 scored rollouts go below h = 0"),
        "{stdout}"
    );
    assert_eq!(stdout.matches("violations 0").count(), 3, "{stdout}");
    assert!(
        line_of(&stdout, "choice net (").contains("violations 2"),
        "{stdout}"
    );
    assert!(
        stderr.contains("the printed choices go below h = 0 in continuous time in 2 test episode runs (a safety violation)"),
        "{stderr}"
    );
}

#[test]
fn es_train_refuses_bad_arguments_by_name() {
    let s = "es_train";
    refused(s, &[], "usage: es_train CONFIG");
    refused(s, &["/nonexistent/config.toml"], "/nonexistent/config.toml");
    refused(
        s,
        &["CONFIG", "x"],
        "ITERATIONS must be a non-negative integer, got \"x\"",
    );
    refused(
        s,
        &["CONFIG", "5", "-1"],
        "PAIRS must be a non-negative integer, got \"-1\"",
    );
    refused(
        s,
        &["CONFIG", "5", "0"],
        "need ITERATIONS <= 100000 and 1 <= PAIRS <= 1000 (got ITERATIONS = 5, PAIRS = 0)",
    );
    refused(
        s,
        &["CONFIG", "100001"],
        "(got ITERATIONS = 100001, PAIRS = 16)",
    );
    refused(
        s,
        &["CONFIG", "5", "1001"],
        "(got ITERATIONS = 5, PAIRS = 1001)",
    );
    for bad in ["0", "-0.1", "nan", "inf", "big", "1e-9", "1e300"] {
        refused(
            s,
            &["CONFIG", "5", "2", bad],
            &format!("SIGMA must be a number in [1e-8, 10], got \"{bad}\""),
        );
    }
    for bad in ["0", "-0.1", "nan", "inf", "big", "1e-13", "1.5"] {
        refused(
            s,
            &["CONFIG", "5", "2", "0.1", bad],
            &format!("LR must be a number in [1e-12, 1], got \"{bad}\""),
        );
    }
    refused(
        s,
        &["CONFIG", "1", "1", "0.1", "0.1", "extra"],
        "unexpected argument \"extra\"",
    );
}

#[test]
fn es_train_scores_the_net_against_the_constant_as_it_trains() {
    let out = run("es_train", &["CONFIG", "2", "1"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("2 iterations of 30 episodes, 1 pairs, sigma 0.02, lr 0.01"),
        "{stdout}"
    );
    // Scored before training and after each of the two iterations (every = 2 / 8 -> 1).
    for k in ["iteration     0:", "iteration     1:", "iteration     2:"] {
        assert_eq!(stdout.matches(k).count(), 1, "{k} in {stdout}");
    }
    assert_eq!(stdout.matches("lower in ").count(), 3, "{stdout}");
    // The same numbers on one thread (the pairs are reduced in order).
    let config = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../configs/benchmark/limits.toml"
    );
    let one = Command::new(example("es_train"))
        .args([config, "2", "1"])
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .expect("the example runs");
    assert_eq!(String::from_utf8_lossy(&one.stdout), stdout);
}

#[test]
fn help_prints_the_usage_and_exits_0() {
    for (name, usage) in [
        ("convergence", "CONFIG [ITERATIONS] [EVERY] [VAL]"),
        ("stratified_constant", "CONFIG [TRAIN] [BINS] [GRID]"),
        ("state_feedback", "CONFIG [TRAIN]"),
        ("side_choice", "CONFIG [TRAIN] [GRID] [CHOICES]"),
        ("es_train", "CONFIG [ITERATIONS] [PAIRS] [SIGMA] [LR]"),
    ] {
        for flag in ["-h", "--help"] {
            // Help wins over every other argument, even a missing config.
            let out = run(name, &["/nonexistent/config.toml", flag]);
            let stdout = String::from_utf8_lossy(&out.stdout);
            assert_eq!(out.status.code(), Some(0), "{name} {flag}");
            assert!(stdout.contains(usage), "{name} {flag}: {stdout:?}");
            assert!(out.stderr.is_empty(), "{name} {flag}");
        }
    }
}
