//! Checkpoints and resume (issue 4): a run interrupted at a checkpoint and resumed
//! continues bit-identically to an uninterrupted one, the log keeps exactly one line per
//! iteration, and bad checkpoint files are clear errors naming the path.

mod common;

use common::TempDir;
use trainer::Config;
use trainer::train::{
    CHECKPOINT_FORMAT, CHECKPOINT_VERSION, Checkpoint, IterationReport, RunFiles, TrainState, train,
};

fn small(iterations: usize) -> Config {
    common::config("double_integrator.toml")
        .with(|r| {
            r.train.iterations = iterations;
            r.train.envs = 4;
            r.train.checkpoint_every = 3;
            r.task.horizon = 4.0;
        })
        .unwrap()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn assert_same_state(a: &TrainState, b: &TrainState) {
    assert_eq!(a.iteration, b.iteration);
    assert_eq!(
        bits(a.net.params()),
        bits(b.net.params()),
        "network differs"
    );
    assert_eq!(
        bits(a.adam.first_moment()),
        bits(b.adam.first_moment()),
        "Adam m differs"
    );
    assert_eq!(
        bits(a.adam.second_moment()),
        bits(b.adam.second_moment()),
        "Adam v differs"
    );
    assert_eq!(a.adam.steps(), b.adam.steps());
}

fn log_lines(files: &RunFiles) -> Vec<IterationReport> {
    std::fs::read_to_string(&files.log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn resume_from_a_checkpoint_is_bit_identical() {
    let full_dir = TempDir::new("resume-full");
    let (full, full_reports) = train(
        &small(6),
        TrainState::new(&small(6)).unwrap(),
        Some(full_dir.path()),
        |_| {},
    )
    .unwrap();
    let full_files = RunFiles::in_dir(full_dir.path());
    assert_eq!(full.iteration, 6);
    assert_eq!(log_lines(&full_files), full_reports);
    assert_same_state(&Checkpoint::load(&full_files.checkpoint).unwrap(), &full);

    // Stop at 3 (a checkpoint), load it, continue to 6 in the same directory.
    let dir = TempDir::new("resume-split");
    let files = RunFiles::in_dir(dir.path());
    let (first, _) = train(
        &small(3),
        TrainState::new(&small(3)).unwrap(),
        Some(dir.path()),
        |_| {},
    )
    .unwrap();
    let loaded = Checkpoint::load(&files.checkpoint).unwrap();
    assert_same_state(&loaded, &first);
    assert_eq!(loaded.iteration, 3);
    let (resumed, reports) = train(&small(6), loaded, Some(dir.path()), |_| {}).unwrap();
    assert_same_state(&resumed, &full);
    assert_eq!(reports, full_reports[3..]);
    // The log after the resume: exactly one line per iteration, equal to the full run's.
    let log = log_lines(&files);
    assert_eq!(
        log.iter().map(|r| r.iteration).collect::<Vec<_>>(),
        (0..6).collect::<Vec<_>>()
    );
    assert_eq!(log, full_reports);
    assert_eq!(
        std::fs::read(&files.model).unwrap(),
        std::fs::read(&full_files.model).unwrap(),
        "model.json differs"
    );
}

/// A run killed after iteration 5 leaves the log two lines ahead of the checkpoint of
/// iteration 3; resuming from that checkpoint rewrites those lines instead of duplicating
/// them.
#[test]
fn resume_after_a_crash_trims_the_log() {
    let dir = TempDir::new("resume-crash");
    let files = RunFiles::in_dir(dir.path());
    train(
        &small(3),
        TrainState::new(&small(3)).unwrap(),
        Some(dir.path()),
        |_| {},
    )
    .unwrap();
    let at_3 = std::fs::read(&files.checkpoint).unwrap();
    let loaded = Checkpoint::load(&files.checkpoint).unwrap();
    train(&small(5), loaded, Some(dir.path()), |_| {}).unwrap();
    assert_eq!(log_lines(&files).len(), 5);
    // The crash: the checkpoint of iteration 5 never made it to disk.
    std::fs::write(&files.checkpoint, at_3).unwrap();
    let (resumed, _) = train(
        &small(6),
        Checkpoint::load(&files.checkpoint).unwrap(),
        Some(dir.path()),
        |_| {},
    )
    .unwrap();
    let log = log_lines(&files);
    assert_eq!(
        log.iter().map(|r| r.iteration).collect::<Vec<_>>(),
        (0..6).collect::<Vec<_>>()
    );
    let (full, full_reports) =
        train(&small(6), TrainState::new(&small(6)).unwrap(), None, |_| {}).unwrap();
    assert_same_state(&resumed, &full);
    assert_eq!(log, full_reports);
}

#[test]
fn a_run_leaves_exactly_its_files() {
    let dir = TempDir::new("files");
    train(
        &small(4),
        TrainState::new(&small(4)).unwrap(),
        Some(dir.path()),
        |_| {},
    )
    .unwrap();
    assert_eq!(
        dir.entries(),
        ["checkpoint.json", "config.toml", "log.jsonl", "model.json"]
    );
    let cfg = Config::load(&RunFiles::in_dir(dir.path()).config).unwrap();
    assert_eq!(cfg, small(4));
}

/// Asserts that loading `text` as a checkpoint fails with a message containing the path
/// and every string of `needles`.
fn rejects(dir: &TempDir, name: &str, text: &str, needles: &[&str]) {
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    let err = Checkpoint::load(&path).expect_err(name);
    let msg = err.to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "`{msg}` does not name {}",
        path.display()
    );
    for n in needles {
        assert!(msg.contains(n), "`{msg}` lacks `{n}`");
    }
}

#[test]
fn bad_checkpoint_files_are_clear_errors() {
    let dir = TempDir::new("bad-checkpoints");
    let state = TrainState::new(&small(1)).unwrap();
    let good_path = dir.path().join("good.json");
    Checkpoint::save(&state, &good_path).unwrap();
    let good = std::fs::read_to_string(&good_path).unwrap();
    assert_same_state(&Checkpoint::load(&good_path).unwrap(), &state);

    rejects(
        &dir,
        "truncated.json",
        &good[..good.len() / 2],
        &["not a valid checkpoint"],
    );
    rejects(&dir, "empty.json", "", &["not a valid checkpoint"]);
    rejects(
        &dir,
        "foreign.json",
        r#"{"hello": "world"}"#,
        &["not a valid checkpoint"],
    );
    rejects(
        &dir,
        "not_json.json",
        "iteration = 3\n",
        &["not a valid checkpoint"],
    );
    // A network file is JSON, but not a checkpoint.
    let model = dir.path().join("model.json");
    state.net.save_json(&model).unwrap();
    let model_text = std::fs::read_to_string(&model).unwrap();
    rejects(
        &dir,
        "model_as_checkpoint.json",
        &model_text,
        &["not a valid checkpoint"],
    );

    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["format_version"] = serde_json::json!(CHECKPOINT_VERSION + 1);
    let wrong_version = (CHECKPOINT_VERSION + 1).to_string();
    rejects(
        &dir,
        "version.json",
        &v.to_string(),
        &["version", &wrong_version],
    );
    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["format"] = serde_json::json!("alphanet.mlp");
    rejects(
        &dir,
        "format.json",
        &v.to_string(),
        &["alphanet.mlp", CHECKPOINT_FORMAT],
    );
    // Optimiser and network of different sizes.
    let other = TrainState::new(&small(1).with(|r| r.net.hidden = vec![7]).unwrap()).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["adam"] = serde_json::to_value(&other.adam).unwrap();
    rejects(&dir, "mismatch.json", &v.to_string(), &["parameters"]);

    let missing = dir.path().join("missing.json");
    let msg = Checkpoint::load(&missing).unwrap_err().to_string();
    assert!(msg.contains("missing.json"), "{msg}");
}

#[test]
fn checkpoint_writes_are_atomic() {
    let dir = TempDir::new("atomic");
    let state = TrainState::new(&small(1)).unwrap();
    let path = dir.path().join("checkpoint.json");
    for _ in 0..3 {
        Checkpoint::save(&state, &path).unwrap();
    }
    // Written through a temporary file and a rename: nothing else is left behind.
    assert_eq!(dir.entries(), ["checkpoint.json"]);
    assert_same_state(&Checkpoint::load(&path).unwrap(), &state);

    // A write that cannot land (the target is a non-empty directory) fails, names the
    // path, leaves the directory as it was and no temporary file behind.
    let blocked = dir.path().join("blocked.json");
    std::fs::create_dir(&blocked).unwrap();
    std::fs::write(blocked.join("keep"), "x").unwrap();
    let msg = Checkpoint::save(&state, &blocked).unwrap_err().to_string();
    assert!(msg.contains("blocked.json"), "{msg}");
    assert_eq!(dir.entries(), ["blocked.json", "checkpoint.json"]);
    assert_eq!(std::fs::read_to_string(blocked.join("keep")).unwrap(), "x");
    // A missing parent directory is an error too.
    let nowhere = dir.path().join("no/such/dir/checkpoint.json");
    assert!(Checkpoint::save(&state, &nowhere).is_err());
    assert_eq!(dir.entries(), ["blocked.json", "checkpoint.json"]);
}
