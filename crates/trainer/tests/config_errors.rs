//! Every shipped config loads, the configs of the new systems and shapes round-trip, and
//! each bad value is refused with an `Error::Config` whose message names the field and the
//! value exactly (`config field `<field>` = <value>: <reason>`).

mod common;

use std::path::PathBuf;

use ecbf::ShapeKind;
use trainer::config::{
    ControllerKind, MAX_ENVS, MAX_EXPERIMENTS, MAX_ITERATIONS, MAX_OBSTACLES, MAX_REJECTIONS,
    MAX_STEPS, MAX_TAPE, SystemSpec,
};
use trainer::train::TrainState;
use trainer::{Config, Error};

fn configs_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

const BASE: &str = "[system]\norder = 2\n";

/// Asserts that `toml` is rejected with a message containing every string of `needles`.
fn rejects(toml: &str, needles: &[&str]) {
    let err = Config::from_toml_str(toml).expect_err(toml);
    let msg = err.to_string();
    for n in needles {
        assert!(msg.contains(n), "message `{msg}` lacks `{n}` for\n{toml}");
    }
}

/// Asserts that `toml` is refused with exactly `Error::Config { field, value, reason }`.
fn refuses(toml: &str, field: &str, value: &str, reason: &str) {
    match Config::from_toml_str(toml) {
        Err(Error::Config {
            field: f,
            value: v,
            reason: r,
        }) => {
            assert_eq!(
                (f.as_str(), v.as_str(), r.as_str()),
                (field, value, reason),
                "for\n{toml}"
            );
            let msg = Error::Config {
                field: f,
                value: v,
                reason: r,
            }
            .to_string();
            assert_eq!(msg, format!("config field `{field}` = {value}: {reason}"));
        }
        other => panic!("expected a config error on `{field}`, got {other:?} for\n{toml}"),
    }
}

/// As [`refuses`], for a reason written by a lower crate (`ecbf`'s shape checks): the
/// field and the value exactly, the reason by its start.
fn refuses_starting(toml: &str, field: &str, value: &str, reason_start: &str) {
    match Config::from_toml_str(toml) {
        Err(Error::Config {
            field: f,
            value: v,
            reason: r,
        }) => {
            assert_eq!((f.as_str(), v.as_str()), (field, value), "for\n{toml}");
            assert!(r.starts_with(reason_start), "reason `{r}` for\n{toml}");
        }
        other => panic!("expected a config error on `{field}`, got {other:?} for\n{toml}"),
    }
}

#[test]
fn shipped_configs_load_and_round_trip() {
    // Every scenario config: configs/*.toml but the two protocol files, and the
    // benchmark's scenarios under configs/benchmark/.
    let mut names: Vec<String> = std::fs::read_dir(configs_dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml") && n != "table1.toml" && n != "benchmark.toml")
        .chain(
            std::fs::read_dir(configs_dir().join("benchmark"))
                .unwrap()
                .map(|e| format!("benchmark/{}", e.unwrap().file_name().to_string_lossy())),
        )
        .collect();
    names.sort();
    for name in [
        "double_integrator.toml",
        "double_integrator_3d.toml",
        "double_integrator_limits.toml",
        "multiple_obstacles.toml",
        "benchmark/limits.toml",
        "benchmark/unicycle.toml",
        "quadruple_integrator.toml",
        "unicycle.toml",
    ] {
        assert!(
            names.iter().any(|n| n == name),
            "{name} is not shipped: {names:?}"
        );
    }
    for name in &names {
        let cfg = Config::load(&configs_dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let again = Config::from_toml_str(&cfg.to_toml()).unwrap();
        assert_eq!(cfg, again, "{name} does not survive a round trip");
        trainer::problem::problem(&cfg).unwrap_or_else(|e| panic!("{name}: {e}"));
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
    let uni = Config::load(&configs_dir().join("unicycle.toml")).unwrap();
    assert_eq!(
        (uni.system(), uni.controller()),
        (SystemSpec::Unicycle, ControllerKind::Unicycle)
    );
    let di3 = Config::load(&configs_dir().join("double_integrator_3d.toml")).unwrap();
    assert_eq!(
        (di3.state_dim(), di3.shapes()),
        (6, &[ShapeKind::Ellipsoid][..])
    );
}

/// The resolved shapes of the new systems: dimensions, defaults of the controller, the
/// start box widened to the whole state, and a TOML round trip (what a checkpoint stores).
#[test]
fn new_systems_resolve_and_round_trip() {
    let limits = "[system]\norder = 2\nu_min = [-inf, -1.0]\nu_max = [2.0, inf]\n";
    // (config, system, controller, (n, inputs, position dim, r), env_dim)
    type Case<'a> = (
        &'a str,
        SystemSpec,
        ControllerKind,
        (usize, usize, usize, usize),
        usize,
    );
    let cases: [Case<'_>; 6] = [
        (
            common::DI3D_ELLIPSOID,
            SystemSpec::Integrator { order: 2, dim: 3 },
            ControllerKind::Lqr,
            (6, 3, 3, 2),
            6,
        ),
        (
            common::DI3D_SPHERE,
            SystemSpec::Integrator { order: 2, dim: 3 },
            ControllerKind::Lqr,
            (6, 3, 3, 2),
            4,
        ),
        (
            common::UNICYCLE,
            SystemSpec::Unicycle,
            ControllerKind::Unicycle,
            (4, 2, 2, 2),
            5,
        ),
        (
            common::DRAG,
            SystemSpec::Drag { dim: 2 },
            ControllerKind::Lqr,
            (4, 2, 2, 2),
            3,
        ),
        (
            common::MOVING_DI,
            SystemSpec::Integrator { order: 2, dim: 2 },
            ControllerKind::Lqr,
            (4, 2, 2, 2),
            5,
        ),
        (
            limits,
            SystemSpec::Integrator { order: 2, dim: 2 },
            ControllerKind::Lqr,
            (4, 2, 2, 2),
            5,
        ),
    ];
    for (text, spec, controller, dims, env_dim) in cases {
        let cfg = common::toml(text);
        assert_eq!(cfg.system(), spec, "{text}");
        assert_eq!(cfg.controller(), controller, "{text}");
        assert_eq!(
            (
                cfg.state_dim(),
                cfg.input_dim(),
                cfg.position_dim(),
                cfg.order()
            ),
            dims,
            "{text}"
        );
        assert_eq!(cfg.env_dim(), env_dim, "{text}");
        assert_eq!(cfg.start_low().len(), cfg.state_dim());
        assert_eq!(cfg.loss_weights().len(), cfg.state_dim());
        assert_eq!(cfg.x_goal().len(), cfg.state_dim());
        let again = Config::from_toml_str(&cfg.to_toml())
            .unwrap_or_else(|e| panic!("{e}\n{}", cfg.to_toml()));
        assert_eq!(cfg, again, "round trip of\n{text}");
    }
    let cfg = common::toml(limits);
    assert_eq!(
        cfg.limits(),
        Some((&[f64::NEG_INFINITY, -1.0][..], &[2.0, f64::INFINITY][..]))
    );
    let uni = common::toml(common::UNICYCLE);
    assert_eq!(uni.loss_weights(), [1.0, 1.0, 0.0, 1.0]);
    assert_eq!(uni.x_goal(), [1.0, 0.0, 0.0, 0.0]);
}

#[test]
fn unknown_key_is_named() {
    rejects("[system]\norder = 2\nspeed = 3\n", &["speed"]);
    rejects(
        "[system]\norder = 2\n[task]\nhorizont = 8.0\n",
        &["horizont"],
    );
    rejects("[system]\nkind = \"boat\"\n", &["boat"]);
    rejects(
        "[system]\norder = 2\n[controller]\nkind = \"pid\"\n",
        &["pid"],
    );
    rejects(
        "[system]\norder = 2\n[net]\ncontext = \"everything\"\n",
        &["everything"],
    );
    rejects(
        "[system]\norder = 2\n[ecbf]\nsampled_data = 1\n",
        &["sampled_data"],
    );
    let err = Config::from_toml_str("[system]\norder = 2\n[bogus]\n").unwrap_err();
    assert!(matches!(err, Error::Toml(_)), "{err:?}");
}

#[test]
fn negative_and_zero_dt() {
    refuses(
        &format!("{BASE}[task]\ndt = -0.02\n"),
        "task.dt",
        "-0.02",
        "must be positive",
    );
    refuses(
        &format!("{BASE}[task]\ndt = 0.0\n"),
        "task.dt",
        "0",
        "must be positive",
    );
}

#[test]
fn non_finite_values() {
    refuses(
        &format!("{BASE}[task]\ndt = nan\n"),
        "task.dt",
        "NaN",
        "must be finite",
    );
    refuses(
        &format!("{BASE}[task]\nhorizon = inf\n"),
        "task.horizon",
        "inf",
        "must be finite",
    );
    refuses(
        &format!("{BASE}[task]\ngoal = [1.0, -inf]\n"),
        "task.goal[1]",
        "-inf",
        "must be finite",
    );
    refuses(
        &format!("{BASE}[ecbf]\nzeta = nan\n"),
        "ecbf.zeta",
        "NaN",
        "must be finite",
    );
}

#[test]
fn empty_obstacle_list() {
    refuses(
        &format!("{BASE}[env]\nobstacles = []\n"),
        "env.obstacles",
        "[]",
        "needs at least one obstacle",
    );
}

#[test]
fn wrong_system_order_and_dimension() {
    refuses(
        "[system]\norder = 0\n",
        "system.order",
        "0",
        "must be in 1..=8",
    );
    refuses(
        "[system]\norder = 99\n",
        "system.order",
        "99",
        "must be in 1..=8",
    );
    refuses(
        "[system]\norder = 9\n",
        "system.order",
        "9",
        "must be in 1..=8",
    );
    rejects("[system]\norder = -2\n", &["order"]);
    refuses(
        "[system]\n",
        "system.order",
        "missing",
        "an integrator chain needs its order",
    );
    rejects("[task]\ndt = 0.1\n", &["system"]);
    refuses(
        "[system]\norder = 5\ndim = 3\n",
        "system.order",
        "5",
        "chains in 3 dimensions support orders 1..=4",
    );
    for dim in [0, 1, 4] {
        refuses(
            &format!("[system]\norder = 2\ndim = {dim}\n"),
            "system.dim",
            &dim.to_string(),
            "integrator chains support dim 2 or 3 (no obstacle shape is 1-dimensional)",
        );
    }
    // The largest and smallest orders of every dimension with a shape are accepted.
    for (order, dim) in [(8, 2), (1, 2), (4, 3), (1, 3)] {
        let text = if dim == 2 {
            format!("[system]\norder = {order}\n")
        } else {
            common::DI3D_SPHERE.replace("order = 2", &format!("order = {order}"))
        };
        let cfg = common::toml(&text);
        assert_eq!((cfg.order(), cfg.state_dim()), (order, order * dim));
    }
}

/// A chain on a line is refused by its dimension, before its obstacles: every shape is
/// planar or spatial, so the 1-dimensional goal and start box would not help.
#[test]
fn one_dimensional_chain_is_refused_by_its_dimension() {
    refuses(
        "[system]\norder = 2\ndim = 1\n[task]\ngoal = [1.0]\nstart_low = [-1.0]\nstart_high = [-1.0]\n",
        "system.dim",
        "1",
        "integrator chains support dim 2 or 3 (no obstacle shape is 1-dimensional)",
    );
    refuses(
        "[system]\norder = 5\ndim = 1\n",
        "system.dim",
        "1",
        "integrator chains support dim 2 or 3 (no obstacle shape is 1-dimensional)",
    );
}

#[test]
fn unicycle_and_drag_fields() {
    refuses(
        "[system]\nkind = \"unicycle\"\norder = 2\n",
        "system.order",
        "2",
        "the unicycle has no order to set",
    );
    refuses(
        "[system]\nkind = \"unicycle\"\ndim = 3\n",
        "system.dim",
        "3",
        "the unicycle is planar (dim = 2)",
    );
    refuses(
        "[system]\nkind = \"drag\"\ndim = 1\n",
        "system.dim",
        "1",
        "the drag point mass supports dim 2 or 3",
    );
    refuses(
        "[system]\nkind = \"drag\"\ndim = 4\n",
        "system.dim",
        "4",
        "the drag point mass supports dim 2 or 3",
    );
    refuses(
        "[system]\nkind = \"drag\"\norder = 2\n",
        "system.order",
        "2",
        "the drag point mass has no order to set",
    );
    refuses(
        "[system]\nkind = \"unicycle\"\nsubsteps = 0\n",
        "system.substeps",
        "0",
        "must be in 1..=64",
    );
    refuses(
        "[system]\nkind = \"unicycle\"\nsubsteps = 65\n",
        "system.substeps",
        "65",
        "must be in 1..=64",
    );
    assert_eq!(
        common::toml("[system]\nkind = \"unicycle\"\nsubsteps = 64\n")
            .raw()
            .system
            .substeps,
        64
    );
    refuses(
        "[system]\nkind = \"drag\"\n[system.drag]\nsigma = 0.0\n",
        "system.drag.sigma",
        "0",
        "must be in [1e-9, 1e9]",
    );
    refuses(
        "[system]\nkind = \"drag\"\n[system.drag]\nc_lin = -0.5\n",
        "system.drag.c_lin",
        "-0.5",
        "must be non-negative",
    );
    refuses(
        "[system]\nkind = \"drag\"\n[system.drag]\nc_quad = nan\n",
        "system.drag.c_quad",
        "NaN",
        "must be finite",
    );
    for gain in ["k_v", "k_a", "k_omega", "v_max", "rho"] {
        refuses(
            &format!("[system]\nkind = \"unicycle\"\n[controller]\n{gain} = -1.0\n"),
            &format!("controller.{gain}"),
            "-1",
            "must be positive",
        );
    }
    let drag3 = common::toml(
        "[system]\nkind = \"drag\"\ndim = 3\n[task]\ngoal = [1.0, 0.0, 0.0]\nstart_low = [-1.0, 0.0, 0.0]\nstart_high = [-1.0, 0.0, 0.0]\n[[env.obstacles]]\nshape = \"sphere\"\ncenter_mean = [0.0, 0.0, 0.0]\n",
    );
    assert_eq!(
        (drag3.system(), drag3.state_dim()),
        (SystemSpec::Drag { dim: 3 }, 6)
    );
}

#[test]
fn controller_kind_mismatches() {
    let reason =
        "lqr needs a linearisable system (integrator, drag); unicycle only drives the unicycle";
    refuses(
        "[system]\nkind = \"unicycle\"\n[controller]\nkind = \"lqr\"\n",
        "controller.kind",
        "lqr",
        reason,
    );
    refuses(
        "[system]\norder = 2\n[controller]\nkind = \"unicycle\"\n",
        "controller.kind",
        "unicycle",
        reason,
    );
    refuses(
        "[system]\nkind = \"drag\"\n[controller]\nkind = \"unicycle\"\n",
        "controller.kind",
        "unicycle",
        reason,
    );
    for (text, kind) in [
        (
            "[system]\nkind = \"unicycle\"\n[controller]\nkind = \"unicycle\"\n",
            ControllerKind::Unicycle,
        ),
        (
            "[system]\nkind = \"drag\"\n[controller]\nkind = \"lqr\"\n",
            ControllerKind::Lqr,
        ),
        (
            "[system]\norder = 3\n[controller]\nkind = \"lqr\"\n",
            ControllerKind::Lqr,
        ),
    ] {
        assert_eq!(common::toml(text).controller(), kind, "{text}");
    }
}

/// A wrong-length goal is refused, never truncated or padded.
#[test]
fn goal_length() {
    refuses(
        &format!("{BASE}[task]\ngoal = [1, 0, 5]\n"),
        "task.goal",
        "[1.0, 0.0, 5.0]",
        "needs exactly 2 entries, got 3",
    );
    refuses(
        &format!("{BASE}[task]\ngoal = [1.0]\n"),
        "task.goal",
        "[1.0]",
        "needs exactly 2 entries, got 1",
    );
    refuses(
        &common::DI3D_SPHERE.replace("goal = [1.0, 0.0, 0.0]", "goal = [1.0, 0.0]"),
        "task.goal",
        "[1.0, 0.0]",
        "needs exactly 3 entries, got 2",
    );
}

#[test]
fn start_box_of_position_or_whole_state() {
    let pos = common::toml(BASE);
    assert_eq!(pos.start_low(), [-1.2, -0.2, 0.0, 0.0]);
    assert_eq!(pos.start_high(), [-0.8, 0.2, 0.0, 0.0]);
    let whole = common::toml(common::MOVING_DI);
    assert_eq!(whole.start_low(), [-1.2, -0.2, 0.5, -0.5]);
    assert_eq!(whole.start_high(), [-0.8, 0.2, 1.5, 0.5]);
    refuses(
        &format!("{BASE}[task]\nstart_low = [0.0, 0.0, 0.0]\nstart_high = [0.0, 0.0, 0.0]\n"),
        "task.start_low",
        "[0.0, 0.0, 0.0]",
        "needs 2 (position) or 4 (whole state) entries, got 3",
    );
    refuses(
        &format!("{BASE}[task]\nstart_low = [0.0, 0.0, 0.0, 0.0]\nstart_high = [0.0, 0.0]\n"),
        "task.start_high",
        "[0.0, 0.0]",
        "needs exactly 4 entries, got 2",
    );
    refuses(
        &format!("{BASE}[task]\nstart_low = [0.0, 0.0]\nstart_high = [-1.0, 1.0]\n"),
        "task.start_high[0]",
        "-1",
        "must be >= task.start_low[0] = 0",
    );
    refuses(
        &format!(
            "{BASE}[task]\nstart_low = [0.0, 0.0, 0.0, 2.0]\nstart_high = [0.0, 0.0, 0.0, 1.0]\n"
        ),
        "task.start_high[3]",
        "1",
        "must be >= task.start_low[3] = 2",
    );
    refuses(
        &format!(
            "{BASE}[task]\nstart_low = [0.0, 0.0, nan, 0.0]\nstart_high = [0.0, 0.0, 0.0, 0.0]\n"
        ),
        "task.start_low[2]",
        "NaN",
        "must be finite",
    );
    // The unicycle's whole state is [px, py, theta, v].
    refuses(
        &format!(
            "{}start_low = [0.0, 0.0, 0.0]\nstart_high = [0.0, 0.0, 0.0]\n",
            common::UNICYCLE
        ),
        "task.start_low",
        "[0.0, 0.0, 0.0]",
        "needs 2 (position) or 4 (whole state) entries, got 3",
    );
}

#[test]
fn input_limits() {
    refuses(
        "[system]\norder = 2\nu_min = [1.0, 0.0]\nu_max = [0.0, 1.0]\n",
        "system.u_max[0]",
        "0",
        "must be >= system.u_min[0] = 1",
    );
    refuses(
        "[system]\norder = 2\nu_min = [0.0, 2.5]\nu_max = [1.0, 2.0]\n",
        "system.u_max[1]",
        "2",
        "must be >= system.u_min[1] = 2.5",
    );
    let numbers = "limits must be numbers, u_min < +inf, u_max > -inf";
    refuses(
        "[system]\norder = 2\nu_min = [nan, 0.0]\nu_max = [1.0, 1.0]\n",
        "system.u_min[0]",
        "NaN",
        numbers,
    );
    refuses(
        "[system]\norder = 2\nu_min = [inf, 0.0]\nu_max = [1.0, 1.0]\n",
        "system.u_min[0]",
        "inf",
        numbers,
    );
    refuses(
        "[system]\norder = 2\nu_min = [-1.0]\nu_max = [1.0, 1.0]\n",
        "system.u_min",
        "[-1.0]",
        "needs exactly 2 entries, got 1",
    );
    refuses(
        "[system]\norder = 2\nu_min = [-1.0, -1.0]\nu_max = [1.0, 1.0, 1.0]\n",
        "system.u_max",
        "[1.0, 1.0, 1.0]",
        "needs exactly 2 entries, got 3",
    );
    refuses(
        "[system]\norder = 2\nu_min = [-1.0, 0.0]\n",
        "system.u_max",
        "missing",
        "u_min needs u_max",
    );
    refuses(
        "[system]\norder = 2\nu_max = [-1.0, 0.0]\n",
        "system.u_min",
        "missing",
        "u_max needs u_min",
    );
    refuses(
        "[system]\nkind = \"unicycle\"\nu_min = [-1.0]\nu_max = [1.0]\n",
        "system.u_min",
        "[-1.0]",
        "needs exactly 2 entries, got 1",
    );
    // Equal limits are a fixed input, allowed.
    let fixed = common::toml("[system]\norder = 2\nu_min = [0.5, 0.0]\nu_max = [0.5, 1.0]\n");
    assert_eq!(fixed.limits(), Some((&[0.5, 0.0][..], &[0.5, 1.0][..])));
}

/// A NaN (or `-inf`) upper limit must be reported as `system.u_max[i]` with its own value.
#[test]
fn bad_upper_limit_names_u_max() {
    let numbers = "limits must be numbers, u_min < +inf, u_max > -inf";
    refuses(
        "[system]\norder = 2\nu_min = [-1.0, 0.0]\nu_max = [nan, 1.0]\n",
        "system.u_max[0]",
        "NaN",
        numbers,
    );
    refuses(
        "[system]\norder = 2\nu_min = [-1.0, 0.0]\nu_max = [1.0, -inf]\n",
        "system.u_max[1]",
        "-inf",
        numbers,
    );
}

#[test]
fn shapes_and_their_dimensions() {
    refuses_starting(
        &format!("{BASE}[[env.obstacles]]\nshape = \"blob\"\n"),
        "env.obstacles[0].shape",
        "blob",
        "unknown shape `blob` (known: ellipse, ellipsoid, circle, sphere, half_plane, half_space, polygon",
    );
    for shape in ["sphere", "ellipsoid", "half_space"] {
        refuses(
            &format!("{BASE}[[env.obstacles]]\nshape = \"{shape}\"\n"),
            "env.obstacles[0].shape",
            shape,
            "a 3-dimensional shape on a system whose position has 2 entries",
        );
    }
    for shape in ["ellipse", "circle", "half_plane", "polygon"] {
        refuses(
            &common::DI3D_SPHERE.replace("\"sphere\"", &format!("\"{shape}\"")),
            "env.obstacles[0].shape",
            shape,
            "a 2-dimensional shape on a system whose position has 3 entries",
        );
    }
    refuses(
        &format!(
            "{BASE}[[env.obstacles]]\nshape = \"ellipse\"\n[[env.obstacles]]\nshape = \"circle\"\n"
        ),
        "env.obstacles[1].shape",
        "circle",
        "one alpha-net serves every obstacle, so all obstacles need parameter vectors of the same length",
    );
    // Two shapes with the same parameter length may be mixed.
    let mixed = common::toml(&format!(
        "{BASE}[[env.obstacles]]\nshape = \"circle\"\n[[env.obstacles]]\nshape = \"half_plane\"\n"
    ));
    assert_eq!(mixed.shapes(), [ShapeKind::Circle, ShapeKind::HalfPlane]);
    assert_eq!(mixed.env_dim(), 3);
    refuses(
        &format!(
            "{BASE}[[env.obstacles]]\nshape = \"polygon\"\nvertices = [0.0, 0.0, 1.0, 0.0, 1.0, 1.0]\n[[env.obstacles]]\nshape = \"polygon\"\nvertices = [0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 1.0]\n"
        ),
        "env.obstacles[1].shape",
        "polygon",
        "one alpha-net serves every obstacle, so all obstacles need parameter vectors of the same length",
    );
}

#[test]
fn obstacle_fields() {
    refuses(
        &format!("{BASE}[[env.obstacles]]\nl_min = 5.0\nl_max = 4.0\n"),
        "env.obstacles[0].l_max",
        "4",
        "must be >= l_min = 5",
    );
    refuses(
        &format!("{BASE}[[env.obstacles]]\nl_min = -1.0\n"),
        "env.obstacles[0].l_min",
        "-1",
        "must be in [1e-9, 1e12]",
    );
    refuses(
        &format!("{BASE}[[env.obstacles]]\ncenter_std = -0.1\n"),
        "env.obstacles[0].center_std",
        "-0.1",
        "must be non-negative",
    );
    refuses(
        &format!("{BASE}[[env.obstacles]]\ncenter_mean = [0.0, 0.0, 0.0]\n"),
        "env.obstacles[0].center_mean",
        "[0.0, 0.0, 0.0]",
        "needs exactly 2 entries, got 3",
    );
    refuses(
        &format!(
            "{BASE}[[env.obstacles]]\nshape = \"circle\"\nradius_min = 0.5\nradius_max = 0.4\n"
        ),
        "env.obstacles[0].radius_max",
        "0.4",
        "must be >= radius_min = 0.5",
    );
    refuses(
        &format!("{BASE}[[env.obstacles]]\nshape = \"circle\"\nradius_min = 0.0\n"),
        "env.obstacles[0].radius_min",
        "0",
        "must be positive",
    );
    refuses(
        &format!("{BASE}[[env.obstacles]]\nshape = \"half_plane\"\nnormal = [0.0, 0.0]\n"),
        "env.obstacles[0].normal",
        "[0.0, 0.0]",
        "its length must be at least 1e-6",
    );
    refuses(
        &format!("{BASE}[[env.obstacles]]\nshape = \"half_plane\"\nnormal = [0.0, 1.0, 0.0]\n"),
        "env.obstacles[0].normal",
        "[0.0, 1.0, 0.0]",
        "needs exactly 2 entries, got 3",
    );
    refuses(
        &format!("{BASE}[[env.obstacles]]\nshape = \"half_plane\"\noffset_std = -1.0\n"),
        "env.obstacles[0].offset_std",
        "-1",
        "must be non-negative",
    );
    refuses_starting(
        &format!(
            "{BASE}[[env.obstacles]]\nshape = \"polygon\"\nvertices = [0.0, 0.0, 0.0, 1.0, 1.0, 0.0]\n"
        ),
        "env.obstacles[0].vertices",
        "[0.0, 0.0, 0.0, 1.0, 1.0, 0.0]",
        "polygon: the vertices must be in counter-clockwise order and strictly convex",
    );
    refuses(
        &format!(
            "{BASE}[[env.obstacles]]\nshape = \"polygon\"\nvertices = [0.0, 0.0, nan, 1.0, 1.0, 0.0]\n"
        ),
        "env.obstacles[0].vertices[2]",
        "NaN",
        "must be finite",
    );
    refuses(
        &format!("{BASE}[[env.obstacles]]\nshape = \"polygon\"\nvertices = [0.0, 0.0, 1.0]\n"),
        "env.obstacles[0].vertices",
        "[0.0, 0.0, 1.0]",
        "polygon: needs at least 3 and at most 16 vertices (an even number of 6 to 32 \
         parameters), got 3 parameters",
    );
    // 17 vertices: 34 parameters, two more than the most a polygon takes.
    let seventeen: Vec<f64> = (0..17)
        .flat_map(|i| {
            let a = std::f64::consts::TAU * f64::from(i) / 17.0;
            [a.cos(), a.sin()]
        })
        .collect();
    refuses(
        &format!("{BASE}[[env.obstacles]]\nshape = \"polygon\"\nvertices = {seventeen:?}\n"),
        "env.obstacles[0].vertices",
        &format!("{seventeen:?}"),
        "polygon: needs at least 3 and at most 16 vertices (an even number of 6 to 32 \
         parameters), got 34 parameters",
    );
    refuses(
        &format!("{BASE}[[env.obstacles]]\n[[env.obstacles]]\ncenter_std = nan\n"),
        "env.obstacles[1].center_std",
        "NaN",
        "must be finite",
    );
}

#[test]
fn start_box_and_margins() {
    refuses(
        &format!("{BASE}[ecbf]\neps = 0.0\n"),
        "ecbf.eps",
        "0",
        "must be positive",
    );
    refuses(
        &format!("{BASE}[ecbf]\npole_cap_dt = 0.0\n"),
        "ecbf.pole_cap_dt",
        "0",
        "must be positive",
    );
    refuses(
        &format!("{BASE}[ecbf]\npole_cap_dt = inf\n"),
        "ecbf.pole_cap_dt",
        "inf",
        "must be finite",
    );
    // The cap p dt <= pole_cap_dt applies where the sampled-data row does not.
    assert_eq!(common::toml(BASE).pole_cap(), f64::INFINITY);
    let uni = common::toml(&format!("{}[ecbf]\npole_cap_dt = 0.4\n", common::UNICYCLE));
    assert_eq!(uni.pole_cap(), 0.4 / 0.02);
    assert_eq!(common::toml(common::DRAG).pole_cap(), 0.5 / 0.02);
    refuses(
        &format!("{BASE}[ecbf]\nh_margin = 0.5\n"),
        "ecbf.h_margin",
        "0.5",
        "must be below env.min_h_start_goal = 0.1 (the start must be strictly safe)",
    );
    refuses(
        &format!("{BASE}[ecbf]\nh_margin = -1e-3\n"),
        "ecbf.h_margin",
        "-0.001",
        "must be non-negative",
    );
}

#[test]
fn lqr_and_loss_weights() {
    refuses(
        &format!("{BASE}[task]\nq_lqr = [1.0, 2.0]\n"),
        "task.q_lqr",
        "[1.0, 2.0]",
        "needs 1 or 4 entries, got 2",
    );
    refuses(
        &format!("{BASE}[task]\nr_lqr = [0.0]\n"),
        "task.r_lqr[0]",
        "0",
        "must be in [1e-9, 1e9]",
    );
    refuses(
        &format!("{BASE}[task]\nq_lqr = [-1.0]\n"),
        "task.q_lqr[0]",
        "-1",
        "must be 0 or in [1e-9, 1e9]",
    );
    refuses(
        &format!("{BASE}[task]\nloss_weights = [1.0, 2.0]\n"),
        "task.loss_weights",
        "[1.0, 2.0]",
        "needs 1 or 4 entries, got 2",
    );
    refuses(
        &format!("{BASE}[task]\nloss_weights = [1.0, 1.0, -2.0, 1.0]\n"),
        "task.loss_weights[2]",
        "-2",
        "must be 0 or in [1e-9, 1e9]",
    );
    let broadcast = common::toml(&format!("{BASE}[task]\nloss_weights = [0.5]\n"));
    assert_eq!(broadcast.loss_weights(), [0.5; 4]);
}

#[test]
fn training_and_eval_sizes() {
    refuses(
        &format!("{BASE}[train]\nenvs = 0\n"),
        "train.envs",
        "0",
        "must be at least 1",
    );
    refuses(
        &format!("{BASE}[train]\nlearning_rate = -1e-3\n"),
        "train.learning_rate",
        "-0.001",
        "must be positive",
    );
    refuses(
        &format!("{BASE}[train]\nclip_norm = 0.0\n"),
        "train.clip_norm",
        "0",
        "must be positive",
    );
    refuses(
        &format!("{BASE}[train]\nclip_norm = -2.0\n"),
        "train.clip_norm",
        "-2",
        "must be positive",
    );
    refuses(
        &format!("{BASE}[train]\nclip_norm = inf\n"),
        "train.clip_norm",
        "inf",
        "must be finite",
    );
    refuses(
        &format!("{BASE}[net]\nhidden = [100, 0]\n"),
        "net.hidden[1]",
        "0",
        "must be at least 1",
    );
    refuses(
        &format!("{BASE}[eval]\nexperiments = 201\n"),
        "eval.experiments",
        "201",
        "must be a positive multiple of eval.subtasks = 4",
    );
    refuses(
        &format!("{BASE}[train]\nseed = 7\n[eval]\nseed = 7\n"),
        "eval.seed",
        "7",
        "must differ from train.seed (test episodes must be disjoint from training)",
    );
    refuses(
        &format!("{BASE}[task]\nhorizon = 0.001\n"),
        "task.horizon",
        "0.001",
        "gives 0 steps of dt = 0.02; need 1..=1000000",
    );
    // Not a whole number of steps: refused, not rounded (dt = 10 over 8 s was one 10 s
    // step, an issue-8 reproducer).
    refuses(
        &format!("{BASE}[task]\ndt = 10.0\nhorizon = 8.0\n"),
        "task.horizon",
        "8",
        "is not a whole number of steps of dt = 10: horizon / dt = 0.8; make it a multiple of dt",
    );
    refuses_starting(
        &format!("{BASE}[task]\nhorizon = 8.01\n"),
        "task.horizon",
        "8.01",
        "is not a whole number of steps of dt = 0.02: horizon / dt = 400.5",
    );
}

/// Every documented size limit: the limit itself is accepted, one more is refused (so no
/// file can make the programs allocate without bound or loop for ever).
#[test]
fn sizes_above_the_documented_limits() {
    // Steps: dt = 1e-6 and horizon = steps * dt.
    let steps = |n: usize| {
        format!(
            "{BASE}[task]\ndt = 0.000001\nhorizon = {}\n",
            n as f64 * 1e-6
        )
    };
    assert_eq!(common::toml(&steps(MAX_STEPS)).steps(), MAX_STEPS);
    refuses(
        &steps(MAX_STEPS + 1),
        "task.horizon",
        "1.000001",
        "gives 1000001 steps of dt = 0.000001; need 1..=1000000",
    );
    // The tape: steps x obstacles.
    let obstacles = |m: usize| "[[env.obstacles]]\n".repeat(m);
    let tape_steps = MAX_TAPE / MAX_OBSTACLES;
    let at_tape = format!(
        "{BASE}[task]\ndt = 0.000001\nhorizon = {}\n[env]\n{}",
        tape_steps as f64 * 1e-6,
        obstacles(MAX_OBSTACLES)
    );
    assert_eq!(common::toml(&at_tape).steps(), tape_steps);
    let over = (tape_steps + 1) as f64 * 1e-6;
    let over_tape = format!(
        "{BASE}[task]\ndt = 0.000001\nhorizon = {over}\n[env]\n{}",
        obstacles(MAX_OBSTACLES)
    );
    refuses(
        &over_tape,
        "task.horizon",
        &over.to_string(),
        &format!(
            "{} steps x {MAX_OBSTACLES} obstacles exceed the tape limit {MAX_TAPE}",
            tape_steps + 1
        ),
    );
    refuses(
        &format!("{BASE}[env]\n{}", obstacles(MAX_OBSTACLES + 1)),
        "env.obstacles",
        &(MAX_OBSTACLES + 1).to_string(),
        &format!("must be at most {MAX_OBSTACLES}"),
    );
    for (section, key, limit, field) in [
        ("train", "envs", MAX_ENVS, "train.envs"),
        ("train", "iterations", MAX_ITERATIONS, "train.iterations"),
        (
            "env",
            "max_rejections",
            MAX_REJECTIONS,
            "env.max_rejections",
        ),
    ] {
        let at = common::toml(&format!("{BASE}[{section}]\n{key} = {limit}\n"));
        assert!(at.to_toml().contains(&format!("{key} = {limit}")), "{key}");
        refuses(
            &format!("{BASE}[{section}]\n{key} = {}\n", limit + 1),
            field,
            &(limit + 1).to_string(),
            &format!("must be at most {limit}"),
        );
    }
    let at = common::toml(&format!("{BASE}[eval]\nexperiments = {MAX_EXPERIMENTS}\n"));
    assert_eq!(at.eval().experiments, MAX_EXPERIMENTS);
    refuses(
        &format!(
            "{BASE}[eval]\nexperiments = {}\nsubtasks = 1\n",
            MAX_EXPERIMENTS + 1
        ),
        "eval.experiments",
        "1000001",
        "must be at most 1000000",
    );
    refuses(
        &format!("{BASE}[env]\nmax_rejections = 0\n"),
        "env.max_rejections",
        "0",
        "must be at least 1",
    );
    // Network sizes.
    let layers = |n: usize| vec!["1"; n].join(", ");
    assert_eq!(
        common::toml(&format!(
            "{BASE}[net]\nhidden = [{}]\n",
            layers(alphanet::MAX_LAYERS)
        ))
        .net()
        .hidden
        .len(),
        alphanet::MAX_LAYERS
    );
    refuses(
        &format!(
            "{BASE}[net]\nhidden = [{}]\n",
            layers(alphanet::MAX_LAYERS + 1)
        ),
        "net.hidden",
        "65",
        "must be at most 64",
    );
    let wide = common::toml(&format!(
        "{BASE}[net]\nhidden = [{}]\n",
        alphanet::MAX_LAYER_SIZE
    ));
    assert_eq!(wide.net().hidden, [alphanet::MAX_LAYER_SIZE]);
    refuses(
        &format!(
            "{BASE}[net]\nhidden = [10, {}]\n",
            alphanet::MAX_LAYER_SIZE + 1
        ),
        "net.hidden[1]",
        "65537",
        "must be at most 65536",
    );
    // Layers within the per-layer limit but too many parameters in total: the network
    // constructor refuses them with the count, before allocating.
    let huge = common::toml(&format!(
        "{BASE}[net]\nhidden = [{0}, {0}]\n",
        alphanet::MAX_LAYER_SIZE
    ));
    let err = TrainState::new(&huge).unwrap_err();
    assert_eq!(
        err.to_string(),
        "layer sizes [9, 65536, 65536, 2] need 4295819266 parameters, more than the limit 16777216"
    );
}

#[test]
fn wrong_types() {
    rejects("[system]\norder = \"two\"\n", &["order"]);
    rejects(&format!("{BASE}[task]\ndt = [0.1]\n"), &["dt"]);
    rejects(&format!("{BASE}[[env.obstacles]]\nshape = 3\n"), &["shape"]);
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
    assert_eq!(
        err.to_string(),
        "config field `train.envs` = 0: must be at least 1"
    );
    let err = cfg.with(|r| r.task.goal = vec![1.0, 0.0, 5.0]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "config field `task.goal` = [1.0, 0.0, 5.0]: needs exactly 2 entries, got 3"
    );
}

/// Plant settings of another state dimension than the config's are an error, not a panic.
#[test]
fn plant_settings_of_the_wrong_dimension_are_refused() {
    let cfg = common::config("double_integrator.toml");
    assert_eq!(
        trainer::problem::plant_settings::<6>(&cfg)
            .unwrap_err()
            .to_string(),
        "shape mismatch: plant settings of dimension 6 for a config with state dimension 4"
    );
    let ok = trainer::problem::plant_settings::<4>(&cfg).unwrap();
    assert_eq!((ok.steps, ok.r, ok.limits), (400, 2, None));
}

#[test]
fn magnitudes_beyond_the_documented_bounds() {
    // Values that passed "finite" before, and then overflowed the filter's arithmetic (a
    // start box of width inf panicked in the sampler; the others failed mid-training with
    // an internal name): each is refused by its field.
    let mag = "must be at most 1e6 in absolute value";
    let weights = "must be in [1e-9, 1e9]";
    let weights0 = "must be 0 or in [1e-9, 1e9]";
    for (toml, field, value, reason) in [
        (
            "[task]\nstart_low = [-1e308, -1e308]\nstart_high = [1e308, 1e308]\n",
            "task.start_low[0]",
            "-1e308",
            mag,
        ),
        (
            "[task]\nstart_high = [1e7, 0.2]\n",
            "task.start_high[0]",
            "1e7",
            mag,
        ),
        (
            "[task]\ngoal = [1e308, 0.0]\n",
            "task.goal[0]",
            "1e308",
            mag,
        ),
        (
            "[task]\ndt_ref = 5e-324\n",
            "task.dt_ref",
            "5e-324",
            weights,
        ),
        (
            "[task]\nloss_weights = [1e308]\n",
            "task.loss_weights[0]",
            "1e308",
            weights0,
        ),
        (
            "[task]\nq_lqr = [1e-308]\n",
            "task.q_lqr[0]",
            "1e-308",
            weights0,
        ),
        (
            "[task]\nr_lqr = [1e300]\n",
            "task.r_lqr[0]",
            "1e300",
            weights,
        ),
        ("[ecbf]\neps = 1e308\n", "ecbf.eps", "1e308", mag),
        ("[ecbf]\nzeta = 5e-324\n", "ecbf.zeta", "5e-324", weights),
        (
            "[ecbf]\nlambda_delta = 1e308\n",
            "ecbf.lambda_delta",
            "1e308",
            weights0,
        ),
        ("[ecbf]\nh_margin = 1e7\n", "ecbf.h_margin", "1e7", mag),
        (
            "[net]\ninit_scale = 1e308\n",
            "net.init_scale",
            "1e308",
            "must be at most 1e3",
        ),
        (
            "[eval]\nrandom_width = 1e308\n",
            "eval.random_width",
            "1e308",
            mag,
        ),
        (
            "[[env.obstacles]]\ncenter_mean = [1e308, 0.0]\n",
            "env.obstacles[0].center_mean[0]",
            "1e308",
            mag,
        ),
        (
            "[[env.obstacles]]\ncenter_std = 1e308\n",
            "env.obstacles[0].center_std",
            "1e308",
            mag,
        ),
        (
            "[[env.obstacles]]\ntheta_mean = 1e308\n",
            "env.obstacles[0].theta_mean",
            "1e308",
            mag,
        ),
        (
            "[[env.obstacles]]\nl_mean = 1e300\n",
            "env.obstacles[0].l_mean",
            "1e300",
            "must be at most 1e12 in absolute value",
        ),
        (
            "[[env.obstacles]]\nl_max = 1e308\n",
            "env.obstacles[0].l_max",
            "1e308",
            "must be in [1e-9, 1e12]",
        ),
        (
            "[[env.obstacles]]\nshape = \"circle\"\nradius_max = 1e200\n",
            "env.obstacles[0].radius_max",
            "1e200",
            mag,
        ),
        (
            "[system]\nu_min = [-3.0, -3.0]\nu_max = [1e308, 3.0]\n",
            "system.u_max[0]",
            "1e308",
            mag,
        ),
    ] {
        // `[system]` sections replace the base's.
        let doc = if toml.starts_with("[system]") {
            format!("[system]\norder = 2\n{}", &toml["[system]\n".len()..])
        } else {
            format!("{BASE}{toml}")
        };
        refuses(&doc, field, value, reason);
    }
    // Infinite limits still mean "no limit on that side".
    let one_sided = "[system]\norder = 2\nu_min = [-3.0, -inf]\nu_max = [inf, 3.0]\n";
    assert!(common::toml(one_sided).limits().is_some());
    // At the bounds: accepted.
    let edge = common::toml(&format!(
        "{BASE}[task]\ngoal = [1e6, -1e6]\nq_lqr = [1e9, 1e-9, 0.0, 1.0]\n[ecbf]\nzeta = 1e-9\nlambda_delta = 1e9\n"
    ));
    assert_eq!(edge.task().goal, vec![1e6, -1e6]);
    refuses(
        &format!("{BASE}[task]\nq_lqr = [0.0]\n"),
        "task.q_lqr",
        "[0.0]",
        "needs a positive entry (with Q = 0 the LQR has no stabilising solution)",
    );
    refuses(
        &format!("{BASE}[[env.obstacles]]\nshape = \"half_plane\"\nnormal = [1e-308, 0.0]\n"),
        "env.obstacles[0].normal",
        "[1e-308, 0.0]",
        "its length must be at least 1e-6",
    );
    // A pole cap at or below the validity margin admits no pole vector (the sampler gave
    // up and blamed env.min_h_start_goal).
    refuses(
        &format!("{}[ecbf]\npole_cap_dt = 1e-9\n", common::UNICYCLE),
        "ecbf.pole_cap_dt",
        "1e-9",
        "caps the poles at pole_cap_dt / dt = 5.0000000000000004e-8, not above the validity margin ecbf.eps = 0.1: no pole vector would be admissible",
    );
}

#[test]
fn an_lqr_too_fast_for_dt_is_refused_when_the_problem_is_built() {
    // Within every bound, but K = (122.5, 123.5) per axis against dt = 0.02: the sampled
    // loop diverges (spectral radius 1.474) and would amplify the state by 1e67 over the
    // 400 steps; rollouts of such configs overflowed with an internal message before.
    let cfg = common::toml(&format!("{BASE}[task]\nq_lqr = [1.5e4]\n"));
    match trainer::problem::problem(&cfg).err() {
        Some(Error::Config {
            field,
            value,
            reason,
        }) => {
            assert_eq!(
                (field.as_str(), value.as_str()),
                ("task.q_lqr", "[15000.0]")
            );
            assert_eq!(
                reason,
                "with task.r_lqr = [1.0] the LQR gain (largest entry 1.235e2) is too fast for task.dt = 0.02: the sampled closed loop Phi - Gamma K has spectral radius 1.474103, which amplifies the state by about 1e67 over the 400 steps (at most 1e50; lower q_lqr, raise r_lqr, or shorten dt)"
            );
        }
        other => panic!("expected a config error, got {other:?}"),
    }
    let huge = common::toml(&format!("{BASE}[task]\nq_lqr = [1e9]\nr_lqr = [1e-9]\n"));
    assert!(matches!(
        trainer::problem::problem(&huge).err(),
        Some(Error::Config { .. })
    ));
    // Diverging, but within the bound over the horizon (1.2129^400 = 1e33): computed as it
    // is; so is a one-step horizon at dt = 10 (radius 64.8), an issue-8 reproducer.
    for ok in [
        format!("{BASE}[task]\nq_lqr = [1.2e4]\n"),
        format!("{BASE}[task]\ndt = 10.0\nhorizon = 10.0\n"),
    ] {
        assert!(
            trainer::problem::problem(&common::toml(&ok)).is_ok(),
            "{ok}"
        );
    }
    // Every shipped chain config passes.
    for name in [
        "double_integrator.toml",
        "quadruple_integrator.toml",
        "double_integrator_3d.toml",
    ] {
        let cfg = Config::load(&configs_dir().join(name)).unwrap();
        assert!(trainer::problem::problem(&cfg).is_ok(), "{name}");
    }
}
