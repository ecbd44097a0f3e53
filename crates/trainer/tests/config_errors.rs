//! Every shipped config loads, and each class of bad config gives an error that names the
//! field and the value.

use std::path::PathBuf;

use trainer::{Config, Error};

fn configs_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

const BASE: &str = "[system]\norder = 2\n";

#[test]
fn shipped_configs_load_and_round_trip() {
    for name in [
        "double_integrator.toml",
        "quadruple_integrator.toml",
        "multiple_obstacles.toml",
    ] {
        let cfg = Config::load(&configs_dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let again = Config::from_toml_str(&cfg.to_toml()).unwrap();
        assert_eq!(cfg, again, "{name} does not survive a round trip");
    }
    let di = Config::load(&configs_dir().join("double_integrator.toml")).unwrap();
    assert_eq!(
        di,
        Config::from_toml_str(BASE).unwrap(),
        "file and defaults disagree"
    );
    let mo = Config::load(&configs_dir().join("multiple_obstacles.toml")).unwrap();
    assert_eq!(mo.env().obstacles.len(), 2);
    let qi = Config::load(&configs_dir().join("quadruple_integrator.toml")).unwrap();
    assert_eq!((qi.order(), qi.state_dim()), (4, 8));
}

/// Asserts that `toml` is rejected with a message containing every string of `needles`.
fn rejects(toml: &str, needles: &[&str]) {
    let err = Config::from_toml_str(toml).expect_err(toml);
    let msg = err.to_string();
    for n in needles {
        assert!(msg.contains(n), "message `{msg}` lacks `{n}` for\n{toml}");
    }
}

#[test]
fn unknown_key_is_named() {
    rejects("[system]\norder = 2\nspeed = 3\n", &["speed"]);
    rejects(
        "[system]\norder = 2\n[task]\nhorizont = 8.0\n",
        &["horizont"],
    );
    let err = Config::from_toml_str("[system]\norder = 2\n[bogus]\n").unwrap_err();
    assert!(matches!(err, Error::Toml(_)), "{err:?}");
}

#[test]
fn negative_and_zero_dt() {
    rejects(
        &format!("{BASE}[task]\ndt = -0.02\n"),
        &["task.dt", "-0.02", "positive"],
    );
    rejects(&format!("{BASE}[task]\ndt = 0.0\n"), &["task.dt", "0"]);
}

#[test]
fn non_finite_values() {
    rejects(&format!("{BASE}[task]\ndt = nan\n"), &["task.dt", "NaN"]);
    rejects(
        &format!("{BASE}[task]\nhorizon = inf\n"),
        &["task.horizon", "inf"],
    );
    rejects(
        &format!("{BASE}[task]\ngoal = [1.0, -inf]\n"),
        &["task.goal[1]"],
    );
    rejects(&format!("{BASE}[ecbf]\nzeta = nan\n"), &["ecbf.zeta"]);
}

#[test]
fn empty_obstacle_list() {
    rejects(
        &format!("{BASE}[env]\nobstacles = []\n"),
        &["env.obstacles", "at least one"],
    );
}

#[test]
fn wrong_system_order() {
    rejects("[system]\norder = 0\n", &["system.order", "0"]);
    rejects("[system]\norder = 99\n", &["system.order", "99"]);
    rejects("[system]\norder = -2\n", &["order"]);
    rejects("[task]\ndt = 0.1\n", &["system"]);
}

#[test]
fn obstacle_fields() {
    rejects(
        &format!("{BASE}[[env.obstacles]]\nl_min = 5.0\nl_max = 4.0\n"),
        &["env.obstacles[0].l_max", "4", "l_min"],
    );
    rejects(
        &format!("{BASE}[[env.obstacles]]\nl_min = -1.0\n"),
        &["env.obstacles[0].l_min", "-1"],
    );
    rejects(
        &format!("{BASE}[[env.obstacles]]\ncenter_std = -0.1\n"),
        &["env.obstacles[0].center_std"],
    );
}

#[test]
fn start_box_and_margins() {
    rejects(
        &format!("{BASE}[task]\nstart_low = [0.0, 0.0]\nstart_high = [-1.0, 1.0]\n"),
        &["task.start_high[0]", "-1"],
    );
    rejects(&format!("{BASE}[ecbf]\neps = 0.0\n"), &["ecbf.eps"]);
    rejects(
        &format!("{BASE}[ecbf]\nh_margin = 0.5\n"),
        &["ecbf.h_margin", "0.5"],
    );
}

#[test]
fn lqr_weights() {
    rejects(
        &format!("{BASE}[task]\nq_lqr = [1.0, 2.0]\n"),
        &["task.q_lqr", "1 or 4"],
    );
    rejects(
        &format!("{BASE}[task]\nr_lqr = [0.0]\n"),
        &["task.r_lqr[0]"],
    );
    rejects(
        &format!("{BASE}[task]\nq_lqr = [-1.0]\n"),
        &["task.q_lqr[0]", "-1"],
    );
}

#[test]
fn training_and_eval_sizes() {
    rejects(&format!("{BASE}[train]\nenvs = 0\n"), &["train.envs"]);
    rejects(
        &format!("{BASE}[train]\nlearning_rate = -1e-3\n"),
        &["train.learning_rate"],
    );
    rejects(
        &format!("{BASE}[net]\nhidden = [100, 0]\n"),
        &["net.hidden[1]"],
    );
    rejects(
        &format!("{BASE}[eval]\nexperiments = 201\n"),
        &["eval.experiments", "201"],
    );
    rejects(
        &format!("{BASE}[train]\nseed = 7\n[eval]\nseed = 7\n"),
        &["eval.seed", "disjoint"],
    );
    rejects(
        &format!("{BASE}[task]\nhorizon = 0.001\n"),
        &["task.horizon", "steps"],
    );
}

#[test]
fn wrong_types() {
    rejects("[system]\norder = \"two\"\n", &["order"]);
    rejects(&format!("{BASE}[task]\ndt = [0.1]\n"), &["dt"]);
}

#[test]
fn missing_file_names_the_path() {
    let err = Config::load(&configs_dir().join("no_such_file.toml")).unwrap_err();
    assert!(err.to_string().contains("no_such_file.toml"), "{err}");
}

#[test]
fn overrides_are_validated() {
    let cfg = Config::from_toml_str(BASE).unwrap();
    let ok = cfg.with(|r| r.train.iterations = 3).unwrap();
    assert_eq!(ok.train().iterations, 3);
    let err = cfg.with(|r| r.train.envs = 0).unwrap_err();
    assert!(err.to_string().contains("train.envs"));
}
