//! Checkpoints and resume: a run interrupted at a checkpoint and resumed continues
//! bit-identically to an uninterrupted one, the log keeps exactly one line per iteration, a
//! checkpoint round-trips bit for bit with its configuration, a corrupted or foreign file
//! is a clear error naming the path (a flipped digit fails the checksum), a state of
//! another configuration is refused, and a diverging step is refused without touching the
//! last good checkpoint.

mod common;

use alphanet::save_checked_json;
use common::TempDir;
use trainer::train::{
    CHECKPOINT_FORMAT, CHECKPOINT_VERSION, Checkpoint, IterationReport, RunFiles, TrainState,
    train, train_iteration,
};
use trainer::{Config, Error};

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

fn assert_same_state(a: &TrainState, b: &TrainState) {
    assert_eq!(a.iteration, b.iteration);
    assert_eq!(
        common::bits(a.net.params()),
        common::bits(b.net.params()),
        "network differs"
    );
    assert_eq!(a.net, b.net, "layout, normalisation or sizes differ");
    assert_eq!(
        common::bits(a.adam.first_moment()),
        common::bits(b.adam.first_moment()),
        "Adam m differs"
    );
    assert_eq!(
        common::bits(a.adam.second_moment()),
        common::bits(b.adam.second_moment()),
        "Adam v differs"
    );
    assert_eq!(a.adam.steps(), b.adam.steps());
    assert_eq!(a.adam.config(), b.adam.config());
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
    let (loaded, cfg) = Checkpoint::load(&full_files.checkpoint).unwrap();
    assert_same_state(&loaded, &full);
    assert_eq!(cfg, small(6));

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
    let (loaded, cfg) = Checkpoint::load(&files.checkpoint).unwrap();
    assert_same_state(&loaded, &first);
    assert_eq!(loaded.iteration, 3);
    assert_eq!(cfg, small(3));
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
    assert_eq!(
        std::fs::read(&files.checkpoint).unwrap(),
        std::fs::read(&full_files.checkpoint).unwrap(),
        "checkpoint.json differs"
    );
}

#[test]
fn a_resume_that_fails_before_its_first_checkpoint_leaves_the_config_unchanged() {
    let dir = TempDir::new("resume-fails");
    let files = RunFiles::in_dir(dir.path());
    train(
        &small(3),
        TrainState::new(&small(3)).unwrap(),
        Some(dir.path()),
        |_| {},
    )
    .unwrap();
    let config_before = std::fs::read(&files.config).unwrap();
    let checkpoint_before = std::fs::read(&files.checkpoint).unwrap();
    // A log two lines ahead of the checkpoint (a kill after iteration 5): the failed resume
    // must not trim it either.
    let mut log_before = std::fs::read_to_string(&files.log).unwrap();
    let last = log_before
        .lines()
        .last()
        .unwrap()
        .replace("\"iteration\":2", "\"iteration\":3");
    log_before.push_str(&format!("{last}\n"));
    std::fs::write(&files.log, &log_before).unwrap();
    // A net whose forward overflows: the first resumed iteration fails.
    let (mut loaded, _) = Checkpoint::load(&files.checkpoint).unwrap();
    loaded.net.params_mut().fill(1e300);
    let err = train(&small(9), loaded, Some(dir.path()), |_| {}).unwrap_err();
    assert!(
        matches!(err, Error::Iteration { iteration: 3, .. }),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&files.config).unwrap(),
        config_before,
        "config.toml still says the checkpoint's train.iterations = 3"
    );
    assert_eq!(std::fs::read(&files.checkpoint).unwrap(), checkpoint_before);
    assert_eq!(std::fs::read_to_string(&files.log).unwrap(), log_before);
    // A resume that reaches its first checkpoint writes the new config with it.
    let (loaded, _) = Checkpoint::load(&files.checkpoint).unwrap();
    train(&small(6), loaded, Some(dir.path()), |_| {}).unwrap();
    assert_eq!(
        std::fs::read_to_string(&files.config).unwrap(),
        small(6).to_toml()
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
    let (loaded, _) = Checkpoint::load(&files.checkpoint).unwrap();
    train(&small(5), loaded, Some(dir.path()), |_| {}).unwrap();
    assert_eq!(log_lines(&files).len(), 5);
    // The crash: the checkpoint of iteration 5 never made it to disk.
    std::fs::write(&files.checkpoint, at_3).unwrap();
    let (resumed, _) = train(
        &small(6),
        Checkpoint::load(&files.checkpoint).unwrap().0,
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

/// Save, load, save again: the state and the configuration come back bit for bit, and the
/// second file is byte-identical to the first, for every system.
#[test]
fn checkpoint_round_trip_is_bit_identical() {
    let dir = TempDir::new("round-trip");
    for (i, cfg) in [
        small(2),
        common::toml(common::UNICYCLE),
        common::toml(common::DI3D_ELLIPSOID),
        common::toml(common::MOVING_DI),
        common::config("quadruple_integrator.toml"),
    ]
    .into_iter()
    .enumerate()
    {
        let cfg = cfg
            .with(|r| {
                r.train.envs = 3;
                r.task.horizon = 2.0;
            })
            .unwrap();
        let problem = trainer::problem::problem(&cfg).unwrap();
        let mut state = TrainState::new(&cfg).unwrap();
        train_iteration(&*problem, &mut state).unwrap();
        let path = dir.path().join(format!("ck{i}.json"));
        Checkpoint::save(&state, &cfg, &path).unwrap();
        let (loaded, loaded_cfg) = Checkpoint::load(&path).unwrap();
        assert_same_state(&loaded, &state);
        assert_eq!(loaded_cfg, cfg);
        let again = dir.path().join(format!("ck{i}-again.json"));
        Checkpoint::save(&loaded, &loaded_cfg, &again).unwrap();
        assert_eq!(
            std::fs::read(&path).unwrap(),
            std::fs::read(&again).unwrap()
        );
    }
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
    let cfg = small(1);
    let state = TrainState::new(&cfg).unwrap();
    let good_path = dir.path().join("good.json");
    Checkpoint::save(&state, &cfg, &good_path).unwrap();
    let good = std::fs::read_to_string(&good_path).unwrap();
    assert_same_state(&Checkpoint::load(&good_path).unwrap().0, &state);

    rejects(
        &dir,
        "truncated.json",
        &good[..good.len() / 2],
        &["is truncated"],
    );
    rejects(&dir, "empty.json", "", &["is truncated"]);
    rejects(
        &dir,
        "foreign.json",
        r#"{"hello": "world"}"#,
        &["trainer.checkpoint", "no \"format\" field"],
    );
    rejects(
        &dir,
        "not_json.json",
        "iteration = 3\n",
        &["is not valid JSON"],
    );
    // A network file is JSON, but not a checkpoint.
    let model = dir.path().join("model.json");
    state.net.save_json(&model).unwrap();
    let model_text = std::fs::read_to_string(&model).unwrap();
    rejects(
        &dir,
        "model_as_checkpoint.json",
        &model_text,
        &["trainer.checkpoint", "\"alphanet.net\""],
    );

    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["format_version"] = serde_json::json!(CHECKPOINT_VERSION + 1);
    rejects(
        &dir,
        "version.json",
        &v.to_string(),
        &["format_version 3", "[2]"],
    );
    let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
    v["format"] = serde_json::json!("alphanet.mlp");
    rejects(
        &dir,
        "format.json",
        &v.to_string(),
        &["\"alphanet.mlp\"", CHECKPOINT_FORMAT],
    );

    let missing = dir.path().join("missing.json");
    let msg = Checkpoint::load(&missing).unwrap_err().to_string();
    assert!(msg.contains("missing.json"), "{msg}");
}

/// One digit of one parameter changed after the file was written: the checksum catches it.
#[test]
fn a_flipped_digit_fails_the_checksum() {
    let dir = TempDir::new("checksum");
    let cfg = small(1);
    let state = TrainState::new(&cfg).unwrap();
    let path = dir.path().join("checkpoint.json");
    Checkpoint::save(&state, &cfg, &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    // The last digit of the last parameter (the file ends with `...]}}}`).
    let at = text.rfind(|c: char| c.is_ascii_digit()).unwrap();
    let digit = text.as_bytes()[at];
    let flipped = if digit == b'9' {
        '8'
    } else {
        (digit + 1) as char
    };
    let mut bad = text.clone();
    bad.replace_range(at..=at, &flipped.to_string());
    assert_ne!(bad, text);
    let bad_path = dir.path().join("flipped.json");
    std::fs::write(&bad_path, &bad).unwrap();
    let msg = Checkpoint::load(&bad_path).unwrap_err().to_string();
    assert!(msg.contains("flipped.json: checksum mismatch"), "{msg}");
    assert!(msg.contains("modified or corrupted"), "{msg}");
    // The untouched file still loads.
    Checkpoint::load(&path).unwrap();
    // A digit flipped in the stored configuration is caught the same way.
    let at = text
        .find("seed = 0")
        .expect("the stored config holds the seed");
    let mut bad = text.clone();
    bad.replace_range(at + 7..at + 8, "1");
    std::fs::write(&bad_path, &bad).unwrap();
    let msg = Checkpoint::load(&bad_path).unwrap_err().to_string();
    assert!(msg.contains("checksum mismatch"), "{msg}");
}

/// A checkpoint's content is checked against the configuration it carries: an invalid
/// configuration, a network of another system, an optimiser of another size.
#[test]
fn inconsistent_checkpoints_are_refused() {
    let dir = TempDir::new("inconsistent");
    let cfg = small(1);
    let state = TrainState::new(&cfg).unwrap();
    let write = |name: &str, ck: &Checkpoint| {
        let path = dir.path().join(name);
        save_checked_json(&path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, ck).unwrap();
        path
    };
    let ck = |config: String, net: &TrainState, adam: &TrainState| Checkpoint {
        iteration: 0,
        net: net.net.clone(),
        adam: adam.adam.clone(),
        config,
    };
    let path = write(
        "bad_config.json",
        &ck("[system]\norder = 0\n".into(), &state, &state),
    );
    let msg = Checkpoint::load(&path).unwrap_err().to_string();
    assert_eq!(
        msg,
        format!(
            "{}: the checkpoint's configuration is invalid: config field `system.order` = 0: must be in 1..=8",
            path.display()
        )
    );
    let qi = common::config("quadruple_integrator.toml");
    let path = write("other_system.json", &ck(qi.to_toml(), &state, &state));
    let msg = Checkpoint::load(&path).unwrap_err().to_string();
    assert!(
        msg.starts_with(&format!(
            "{}: shape mismatch: network with inputs (obstacle 5, state 4, context 0) and order 2 cannot run a config with inputs (obstacle 5, state 8, context 0) and order 4",
            path.display()
        )),
        "{msg}"
    );
    assert!(
        msg.contains("order 2 cannot run a config with") && msg.contains("order 4"),
        "{msg}"
    );
    let other = TrainState::new(&cfg.with(|r| r.net.hidden = vec![7]).unwrap()).unwrap();
    let path = write("mismatch.json", &ck(cfg.to_toml(), &state, &other));
    let msg = Checkpoint::load(&path).unwrap_err().to_string();
    assert_eq!(
        msg,
        format!(
            "{}: optimiser has {} parameters, network {}",
            path.display(),
            other.net.num_params(),
            state.net.num_params()
        )
    );
}

/// `check_fits` refuses a state whose network cannot run the configuration (another
/// layout or order), and `train` refuses to start from it.
#[test]
fn a_state_of_another_config_is_refused() {
    let di = small(1);
    let state = TrainState::new(&di).unwrap();
    state.check_fits(&di).unwrap();
    for other in [
        common::config("quadruple_integrator.toml"),
        common::toml(common::DI3D_ELLIPSOID),
        common::toml(common::DRAG),
        common::toml("[system]\norder = 3\n"),
    ] {
        let err = state.check_fits(&other).unwrap_err();
        assert!(matches!(err, Error::Shape(_)), "{err:?}");
        let msg = err.to_string();
        assert!(
            msg.starts_with("shape mismatch: network with inputs (obstacle 5, state 4, context 0) and order 2 cannot run a config with inputs"),
            "{msg}"
        );
        let dir = TempDir::new("refused");
        let err = train(&other, state.clone(), Some(dir.path()), |_| {}).unwrap_err();
        assert_eq!(err.to_string(), msg);
        assert!(
            dir.entries().is_empty(),
            "a refused run wrote {:?}",
            dir.entries()
        );
    }
    // The unicycle's state has 4 entries like the double integrator's, and an ellipse: the
    // same layout and order, but the net records the system it was trained for.
    let err = state
        .check_fits(&common::toml(common::UNICYCLE))
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "shape mismatch: network trained for `system Integrator { order: 2, dim: 2 }; relative degree 2; obstacle shapes ellipse; context None` cannot run a config for `system Unicycle; relative degree 2; obstacle shapes ellipse; context None`"
    );
    // Circles and walls have parameter vectors of the same length; the shape is recorded.
    let circle = "[system]\norder = 2\n[[env.obstacles]]\nshape = \"circle\"\n";
    let wall = "[system]\norder = 2\n[[env.obstacles]]\nshape = \"half_plane\"\n";
    let on_circles = TrainState::new(&common::toml(circle)).unwrap();
    let err = on_circles.check_fits(&common::toml(wall)).unwrap_err();
    assert!(err.to_string().contains("obstacle shapes circle; context None` cannot run a config for `system Integrator { order: 2, dim: 2 }; relative degree 2; obstacle shapes half_plane"), "{err}");
    // The one-obstacle net serves every obstacle of the two-obstacle scenario (the paper's
    // protocol).
    state
        .check_fits(&common::config("multiple_obstacles.toml"))
        .unwrap();
}

/// `check_fits` documents that it checks the learning rate too.
#[test]
fn check_fits_refuses_another_learning_rate() {
    let state = TrainState::new(&small(1)).unwrap();
    let faster = small(1).with(|r| r.train.learning_rate = 1e-2).unwrap();
    assert!(
        state.check_fits(&faster).is_err(),
        "a state with lr 1e-3 fits a config with lr 1e-2"
    );
}

#[test]
fn checkpoint_writes_are_atomic() {
    let dir = TempDir::new("atomic");
    let cfg = small(1);
    let state = TrainState::new(&cfg).unwrap();
    let path = dir.path().join("checkpoint.json");
    for _ in 0..3 {
        Checkpoint::save(&state, &cfg, &path).unwrap();
    }
    // Written through a temporary file and a rename: nothing else is left behind.
    assert_eq!(dir.entries(), ["checkpoint.json"]);
    assert_same_state(&Checkpoint::load(&path).unwrap().0, &state);

    // A write that cannot land (the target is a non-empty directory) fails, names the
    // path, leaves the directory as it was and no temporary file behind.
    let blocked = dir.path().join("blocked.json");
    std::fs::create_dir(&blocked).unwrap();
    std::fs::write(blocked.join("keep"), "x").unwrap();
    let msg = Checkpoint::save(&state, &cfg, &blocked)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("blocked.json"), "{msg}");
    assert_eq!(dir.entries(), ["blocked.json", "checkpoint.json"]);
    assert_eq!(std::fs::read_to_string(blocked.join("keep")).unwrap(), "x");
    // A missing parent directory is an error too.
    let nowhere = dir.path().join("no/such/dir/checkpoint.json");
    assert!(Checkpoint::save(&state, &cfg, &nowhere).is_err());
    assert_eq!(dir.entries(), ["blocked.json", "checkpoint.json"]);
}

/// Trains `cfg` for 2 iterations into `dir` (checkpoint every iteration) and returns the
/// loaded state with the bytes of the checkpoint, the model and the log (`config.toml` is
/// the resumed run's own, rewritten when it starts).
fn good_run(dir: &TempDir) -> (TrainState, Config, Vec<(String, Vec<u8>)>) {
    let cfg = small(2).with(|r| r.train.checkpoint_every = 1).unwrap();
    train(
        &cfg,
        TrainState::new(&cfg).unwrap(),
        Some(dir.path()),
        |_| {},
    )
    .unwrap();
    let files = RunFiles::in_dir(dir.path());
    let (state, loaded) = Checkpoint::load(&files.checkpoint).unwrap();
    assert_eq!(state.iteration, 2);
    let bytes = [&files.checkpoint, &files.model, &files.log]
        .iter()
        .map(|p| (p.display().to_string(), std::fs::read(p).unwrap()))
        .collect();
    (state, loaded, bytes)
}

fn assert_files_unchanged(bytes: &[(String, Vec<u8>)], what: &str) {
    for (path, before) in bytes {
        assert!(
            std::fs::read(path).unwrap() == *before,
            "{what}: {path} was overwritten"
        );
    }
}

/// A gradient that overflows (a unit whose activation is 1e200, read through weights of
/// 1e-200: the forward is finite, `dL/dW` is not) is refused before the step: the state
/// does not change, and resuming a run from such a state writes nothing over the last good
/// checkpoint, log or model.
#[test]
fn a_poisoned_gradient_is_refused_and_nothing_is_overwritten() {
    let dir = TempDir::new("poisoned");
    let (mut state, cfg, bytes) = good_run(&dir);
    // Layout (9 -> 100 -> 100 -> 2): W1 at 0..900, b1 at 900..1000, W2 (row-major) from 1000.
    state.net.params_mut()[900] = 1e200;
    for j in 0..100 {
        state.net.params_mut()[1000 + j * 100] = 1e-200;
    }
    let before = state.clone();
    let problem = trainer::problem::problem(&cfg).unwrap();
    let mut probe = state.clone();
    let err = train_iteration(&*problem, &mut probe).unwrap_err();
    assert_eq!(
        err.to_string(),
        "non-finite value: iteration 2: gradient norm inf"
    );
    assert_same_state(&probe, &before);
    let longer = cfg.with(|r| r.train.iterations = 4).unwrap();
    let err = train(&longer, state, Some(dir.path()), |_| {}).unwrap_err();
    assert!(matches!(err, Error::NonFinite(_)), "{err:?}");
    assert_files_unchanged(&bytes, "poisoned gradient");
    // A non-finite parameter is refused by the optimiser, also without a trace.
    let mut state = before.clone();
    state.net.params_mut()[0] = f64::NAN;
    let err = train(&longer, state, Some(dir.path()), |_| {}).unwrap_err();
    assert_eq!(
        err.to_string(),
        "non-finite value: iteration 2, learning rate 1e-3: Adam step refused: params[0] would \
         become NaN; parameters and moments are unchanged"
    );
    assert_files_unchanged(&bytes, "NaN parameter");
}

/// A learning rate of 1e300 moves every parameter by about 1e300: the network is ruined
/// (its next forward overflows), so that step must be refused like a non-finite one, and
/// the last good checkpoint must stay.
#[test]
fn a_diverging_learning_rate_is_refused_and_nothing_is_overwritten() {
    let dir = TempDir::new("diverging");
    let (mut state, cfg, bytes) = good_run(&dir);
    state.adam.set_lr(1e300).unwrap();
    // The config says so too: `train` refuses a state whose settings differ from it.
    let longer = cfg
        .with(|r| {
            r.train.iterations = 4;
            r.train.learning_rate = 1e300;
        })
        .unwrap();
    // One iteration by hand: refused, and the state is exactly what it was.
    let problem = trainer::problem::problem(&longer).unwrap();
    let mut stepped = state.clone();
    let err = trainer::train::train_iteration(&*problem, &mut stepped).unwrap_err();
    assert!(
        err.to_string().starts_with(
            "non-finite value: iteration 2: the Adam step (learning rate 1e300) ruins the net ("
        ) && err
            .to_string()
            .ends_with("); parameters and moments are unchanged"),
        "{err}"
    );
    assert_eq!(stepped.iteration, state.iteration);
    assert_eq!(stepped.net.params(), state.net.params());
    assert_eq!(stepped.adam.first_moment(), state.adam.first_moment());
    assert_eq!(stepped.adam.second_moment(), state.adam.second_moment());
    assert_eq!(stepped.adam.steps(), state.adam.steps());
    let err = train(&longer, state, Some(dir.path()), |_| {}).unwrap_err();
    assert!(err.to_string().contains("ruins the net"), "{err}");
    assert_files_unchanged(&bytes, "learning rate 1e300");
}

/// A net whose output bound is not finite but whose outputs are: the last hidden layer's
/// unit 0 is switched off for every input (zero weights, bias -1e6) and carries an output
/// weight of 1e305. The cheap proof of finite outputs fails, the forwards then show them
/// finite, and the step is taken (refusing on the bound alone would stop a sound net).
#[test]
fn an_inconclusive_output_bound_falls_back_to_the_forwards() {
    let cfg = small(1);
    let mut state = TrainState::new(&cfg).unwrap();
    let mlp = state.net.mlp();
    let last = mlp.num_layers() - 1;
    let (w_in, b_in) = (
        mlp.weight_range(last - 1).unwrap(),
        mlp.bias_range(last - 1).unwrap(),
    );
    let n_hidden = mlp.layer_sizes()[last - 1];
    let w_out = mlp.weight_range(last).unwrap().start;
    let params = state.net.params_mut();
    params[w_in.start..w_in.start + n_hidden].fill(0.0);
    params[b_in.start] = -1e6;
    params[w_out] = 1e305;
    assert!(state.net.mlp().output_bound(0.0) > 1e300);
    let problem = trainer::problem::problem(&cfg).unwrap();
    let before = state.net.params().to_vec();
    train_iteration(&*problem, &mut state).unwrap();
    assert_eq!(state.iteration, 1);
    assert_ne!(state.net.params(), &before[..]);
    // Unit 0 never fires, so its weights have zero gradient and stay as they were.
    assert_eq!(state.net.params()[w_out], 1e305);
    assert_eq!(state.net.params()[b_in.start], -1e6);
}

#[test]
fn one_process_per_run_directory() {
    let dir = TempDir::new("locked");
    let held = trainer::train::lock_run_dir(dir.path()).unwrap();
    let err = train(
        &small(2),
        TrainState::new(&small(2)).unwrap(),
        Some(dir.path()),
        |_| {},
    )
    .expect_err("the directory is locked");
    assert_eq!(
        err.to_string(),
        format!(
            "{} is in use by another training process (one run directory, one process)",
            dir.path().display()
        )
    );
    assert_eq!(dir.entries(), Vec::<String>::new(), "nothing written");
    // A second lock in the same process is refused too (flock is per open file).
    assert!(matches!(
        trainer::train::lock_run_dir(dir.path()),
        Err(trainer::Error::Busy { .. })
    ));
    drop(held);
    train(
        &small(2),
        TrainState::new(&small(2)).unwrap(),
        Some(dir.path()),
        |_| {},
    )
    .unwrap();
    assert_eq!(
        dir.entries(),
        ["checkpoint.json", "config.toml", "log.jsonl", "model.json"]
    );
}

/// A fresh run into the directory of a finished one replaces it (`train --force`). When it
/// fails before its first checkpoint (here the sampler gives up at iteration 0), the old
/// run's model and checkpoint must not stay beside the new run's config, which would claim
/// the old model as the new run's.
#[test]
fn a_replacing_run_that_fails_leaves_no_model_of_the_old_one() {
    let dir = TempDir::new("replaced");
    good_run(&dir);
    let files = RunFiles::in_dir(dir.path());
    assert!(files.model.exists() && files.checkpoint.exists());
    // Every obstacle covers every start: the rejection sampler gives up.
    let hopeless = small(2)
        .with(|r| {
            r.env.max_rejections = 20;
            r.env.obstacles[0].center_mean = vec![-1.0, 0.0];
            r.env.obstacles[0].center_std = 0.0;
        })
        .unwrap();
    let err = train(
        &hopeless,
        TrainState::new(&hopeless).unwrap(),
        Some(dir.path()),
        |_| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("env.min_h_start_goal"), "{err}");
    assert_eq!(dir.entries(), ["config.toml", "log.jsonl"]);
    assert_eq!(
        std::fs::read_to_string(&files.config).unwrap(),
        hopeless.to_toml()
    );
    assert_eq!(std::fs::read_to_string(&files.log).unwrap(), "");
}
