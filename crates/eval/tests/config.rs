//! The Table I configuration: embedded defaults, overrides, relative scenario paths, and
//! errors that name the field and the value.

use std::path::Path;

use eval::{Error, Scenario, Table1Config};

fn parse(text: &str) -> Result<Table1Config, Error> {
    Table1Config::from_toml_str(text, Path::new("."))
}

fn config_error(text: &str) -> (String, String, String) {
    match parse(text) {
        Err(Error::Config {
            field,
            value,
            reason,
        }) => (field, value, reason),
        other => panic!("expected a config error, got {other:?}"),
    }
}

#[test]
fn embedded_defaults_are_the_papers_sizes() {
    let cfg = Table1Config::embedded().unwrap();
    for s in Scenario::ALL {
        let c = cfg.scenario(s);
        assert_eq!(c.eval().experiments, 200, "{s}");
        assert_eq!(c.eval().subtasks, 4, "{s}");
        assert_eq!((c.train().iterations, c.train().envs), (100, 30), "{s}");
    }
    assert_eq!(cfg.scenario(Scenario::QuadrupleIntegrator).order(), 4);
    assert_eq!(
        cfg.scenario(Scenario::MultipleObstacles)
            .env()
            .obstacles
            .len(),
        2
    );
    assert_eq!(cfg.scales(), &[3.0, 0.5]);
    assert!(cfg.figures());
    // The resolved document reads back to the same configuration.
    let again = parse(&cfg.to_toml()).unwrap();
    assert_eq!(again.raw(), cfg.raw());
    // An empty document is the same protocol (every key has its default).
    let empty = parse("").unwrap();
    for s in Scenario::ALL {
        assert_eq!(empty.scenario(s), cfg.scenario(s));
    }
    assert_eq!(empty.optimum(), cfg.optimum());
}

#[test]
fn overrides_reach_every_scenario() {
    let cfg = parse(
        "[overrides]\ntrain_iterations = 7\nexperiments = 10\nsubtasks = 5\neval_seed = 42\n",
    )
    .unwrap();
    for s in Scenario::ALL {
        let c = cfg.scenario(s);
        assert_eq!(c.train().iterations, 7);
        assert_eq!(
            (c.eval().experiments, c.eval().subtasks, c.eval().seed),
            (10, 5, 42)
        );
    }
}

#[test]
fn unknown_keys_are_parse_errors_naming_the_key() {
    for (text, key) in [
        ("[optimum]\nstart = 3\n", "start"),
        ("[overides]\n", "overides"),
        ("[scenarios]\ndouble = \"x.toml\"\n", "double"),
    ] {
        match parse(text) {
            Err(Error::Toml { message, .. }) => assert!(message.contains(key), "{message}"),
            other => panic!("{text}: {other:?}"),
        }
    }
}

#[test]
fn invalid_values_name_field_and_value() {
    let (f, v, _) = config_error("[optimum]\ngrid_points = 0\n");
    assert_eq!((f.as_str(), v.as_str()), ("optimum.grid_points", "0"));
    let (f, v, _) = config_error("[optimum]\ngrid_min = 5.0\ngrid_max = 1.0\n");
    assert_eq!((f.as_str(), v.as_str()), ("optimum.grid_max", "1"));
    let (f, v, _) = config_error("[optimum]\nmax_combinations = 0\n");
    assert_eq!((f.as_str(), v.as_str()), ("optimum.max_combinations", "0"));
    let (f, v, _) = config_error("[constant]\nlearning_rate = 0.0\n");
    assert_eq!((f.as_str(), v.as_str()), ("constant.learning_rate", "0"));
    let (f, v, _) = config_error("[constant]\ngrid_min = -1.0\n");
    assert_eq!((f.as_str(), v.as_str()), ("constant.grid_min", "-1"));
    let (f, v, _) = config_error("[constant]\nselection_margin = 1.0\n");
    assert_eq!((f.as_str(), v.as_str()), ("constant.selection_margin", "1"));
    let (f, v, _) = config_error("[constant]\nselection_margin = -0.1\n");
    assert_eq!(
        (f.as_str(), v.as_str()),
        ("constant.selection_margin", "-0.1")
    );
    let (f, v, _) = config_error("[constant]\nselection_margin = nan\n");
    assert_eq!(
        (f.as_str(), v.as_str()),
        ("constant.selection_margin", "NaN")
    );
    let (f, v, _) = config_error("[constant]\nselection_points = 1001\n");
    assert_eq!(
        (f.as_str(), v.as_str()),
        ("constant.selection_points", "1001")
    );
    let (f, v, _) = config_error("[constant]\nselection_batches = 1001\n");
    assert_eq!(
        (f.as_str(), v.as_str()),
        ("constant.selection_batches", "1001")
    );
    let (f, v, _) = config_error("[optimum]\nstep_size = -0.5\n");
    assert_eq!((f.as_str(), v.as_str()), ("optimum.step_size", "-0.5"));
    let (f, v, _) = config_error("[optimum]\ntolerance = -1.0\n");
    assert_eq!((f.as_str(), v.as_str()), ("optimum.tolerance", "-1"));
    let (f, v, _) = config_error("[ablations]\nscales = [3.0, 0.0]\n");
    assert_eq!((f.as_str(), v.as_str()), ("ablations.scales[1]", "0"));
    let (f, v, _) = config_error("[overrides]\ntrain_envs = 0\n");
    assert_eq!((f.as_str(), v.as_str()), ("overrides.train_envs", "0"));
}

#[test]
fn overrides_are_validated_by_the_scenario_config() {
    match parse("[overrides]\nexperiments = 201\n") {
        Err(e @ Error::Scenario { .. }) => {
            let msg = e.to_string();
            assert!(
                msg.contains("double_integrator (after [overrides])"),
                "{msg}"
            );
            assert!(
                msg.contains("eval.experiments") && msg.contains("201"),
                "{msg}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn scenario_paths_are_relative_to_the_file() {
    let dir = std::env::temp_dir().join(format!("eval-config-test-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    std::fs::write(
        dir.join("sub/di.toml"),
        "[system]\norder = 2\n[eval]\nrandom_width = 2.5\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("t1.toml"),
        "[scenarios]\ndouble_integrator = \"sub/di.toml\"\n",
    )
    .unwrap();
    let cfg = Table1Config::load(&dir.join("t1.toml")).unwrap();
    assert_eq!(
        cfg.scenario(Scenario::DoubleIntegrator).eval().random_width,
        2.5
    );

    // The multiple-obstacle scenario reuses the double integrator's net: orders must agree.
    std::fs::write(dir.join("sub/qi.toml"), "[system]\norder = 4\n").unwrap();
    std::fs::write(
        dir.join("t2.toml"),
        "[scenarios]\nmultiple_obstacles = \"sub/qi.toml\"\n",
    )
    .unwrap();
    match Table1Config::load(&dir.join("t2.toml")) {
        Err(Error::Config { field, value, .. }) => {
            assert_eq!(field, "scenarios.multiple_obstacles");
            assert_eq!(value, "system.order = 4");
        }
        other => panic!("{other:?}"),
    }

    // A missing scenario file names the scenario and the path.
    std::fs::write(
        dir.join("t3.toml"),
        "[scenarios]\nquadruple_integrator = \"nope.toml\"\n",
    )
    .unwrap();
    let msg = Table1Config::load(&dir.join("t3.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("quadruple_integrator") && msg.contains("nope.toml"),
        "{msg}"
    );

    // A missing table1 file is an I/O error naming it.
    let err = Table1Config::load(&dir.join("absent.toml")).unwrap_err();
    assert!(
        matches!(&err, Error::Io { path, .. } if path.ends_with("absent.toml")),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
