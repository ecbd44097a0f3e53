//! End-to-end tests of `cargo xtask simulate`: the documented CSV on every shipped config,
//! the issue-8 reproducers (huge poles, tiny obstacles, a coarse time grid, a moving start)
//! that used to leave the obstacle between samples, bad input (exit 2, nothing written),
//! and a constructed violation (exit 3).

mod common;

use std::path::Path;

use common::{
    assert_bad, assert_ok, config, edited_config, s, snapshot, stderr, stdout, tmp,
    train_small_model, xtask,
};

/// The CSV as a header and rows of fields.
fn read_csv(path: &Path) -> (String, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).expect("the CSV was written");
    let mut lines = text.lines();
    let header = lines.next().expect("a header").to_owned();
    let rows = lines
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect();
    (header, rows)
}

fn number(field: &str) -> f64 {
    let v: f64 = field
        .parse()
        .unwrap_or_else(|_| panic!("`{field}` is a number"));
    assert!(v.is_finite(), "`{field}` is finite");
    v
}

/// The text of `line` between `start` and the next `end` after it.
fn between<'a>(line: &'a str, start: &str, end: &str) -> &'a str {
    let from = line
        .find(start)
        .unwrap_or_else(|| panic!("`{line}` lacks `{start}`"))
        + start.len();
    let len = line[from..]
        .find(end)
        .unwrap_or_else(|| panic!("`{line}` lacks `{end}` after `{start}`"));
    &line[from..from + len]
}

/// The summary's "min h over continuous time V (METHOD)".
fn printed_min_h(summary: &str) -> (f64, String) {
    let h = number(between(summary, "min h over continuous time ", " ("));
    let method = between(summary, "continuous time ", ")");
    let method = method[method.find('(').expect("a method") + 1..].to_owned();
    (h, method)
}

/// The dimensions of a run: `n` states, `inputs` inputs, `m` obstacles.
#[derive(Clone, Copy)]
struct Dims {
    n: usize,
    inputs: usize,
    m: usize,
}

/// Checks the layout of the CSV at `out` (module docs of `simulate`): `samples` rows at
/// `t = k dt`, the first one at `x0`, the last one without control fields, zero slack and
/// `h > 0` at every sample (hard QP, every step feasible). Returns the smallest sampled `h`.
fn check_csv(out: &Path, header: &str, d: Dims, x0: &[f64], samples: usize, dt: f64) -> f64 {
    let (head, rows) = read_csv(out);
    assert_eq!(head, header);
    let width = 1 + d.n + 2 * d.inputs + 2 * d.m;
    assert_eq!(head.split(',').count(), width);
    assert_eq!(rows.len(), samples, "one row per sample");
    let controls = 1 + d.n..1 + d.n + 2 * d.inputs + d.m;
    let mut h_min = f64::INFINITY;
    for (k, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), width, "row {k}: {row:?}");
        assert!(
            (number(&row[0]) - k as f64 * dt).abs() < 1e-9,
            "row {k}: {row:?}"
        );
        if k + 1 == samples {
            assert!(
                row[controls.clone()].iter().all(String::is_empty),
                "{row:?}"
            );
        } else {
            for f in &row[controls.clone()] {
                number(f);
            }
            for f in &row[1 + d.n + 2 * d.inputs..1 + d.n + 2 * d.inputs + d.m] {
                assert_eq!(number(f), 0.0, "row {k}: slack of the hard QP: {row:?}");
            }
        }
        for f in &row[1..=d.n] {
            number(f);
        }
        for f in &row[width - d.m..] {
            let h = number(f);
            assert!(h > 0.0, "row {k}: h = {h}: {row:?}");
            h_min = h_min.min(h);
        }
    }
    let start: Vec<f64> = rows[0][1..=d.n].iter().map(|f| number(f)).collect();
    assert_eq!(start, x0);
    h_min
}

/// A safe episode: the command line and what the CSV must look like.
struct Safe<'a> {
    config: &'a Path,
    p: &'a str,
    envs: &'a [&'a str],
    x0: &'a [f64],
    header: &'a str,
    dims: Dims,
    samples: usize,
    dt: f64,
    method: &'a str,
}

/// Runs `simulate` on a safe episode: exit 0, the one-line summary with `min h > 0` and no
/// infeasible step, and the CSV of [`check_csv`]. Returns the printed continuous-time
/// minimum of `h`.
fn run_safe(case: &Safe<'_>, out: &Path) -> f64 {
    let p = format!("--p={}", case.p);
    let x0: Vec<String> = case.x0.iter().map(f64::to_string).collect();
    let x0 = format!("--x0={}", x0.join(","));
    let mut args = vec![
        "simulate",
        "--config",
        s(case.config),
        &p,
        &x0,
        "--out",
        s(out),
    ];
    for e in case.envs {
        args.extend(["--env", e]);
    }
    let o = xtask(&args);
    assert_ok(&o);
    let summary = stdout(&o);
    assert_eq!(summary.lines().count(), 1, "{summary}");
    assert!(
        summary.starts_with(&format!(
            "wrote {} ({} samples): ",
            out.display(),
            case.samples
        )),
        "{summary}"
    );
    assert!(
        summary.ends_with(", infeasible hard-QP steps 0\n"),
        "{summary}"
    );
    let (h, method) = printed_min_h(&summary);
    assert_eq!(method, case.method, "{summary}");
    assert!(h > 0.0, "{summary}");
    let sampled = check_csv(out, case.header, case.dims, case.x0, case.samples, case.dt);
    // The continuous-time minimum includes the samples (printed to 5 digits).
    assert!(
        sampled >= h * (1.0 - 1e-4),
        "sampled {sampled} < audited {h}"
    );
    h
}

const PLANAR: &str = "t,x0,x1,x2,x3,u_perf0,u_perf1,u0,u1,delta0,h0";
const PLANAR_DIMS: Dims = Dims {
    n: 4,
    inputs: 2,
    m: 1,
};

#[test]
fn simulate_writes_the_documented_csv_for_every_shipped_config() {
    let cases = [
        (
            "double_integrator.toml",
            "2,3",
            &["0,0,6,6,0.3"][..],
            &[-1.0, 0.05, 0.0, 0.0][..],
            PLANAR,
            PLANAR_DIMS,
            "exact",
        ),
        (
            "quadruple_integrator.toml",
            "2,2,2,2",
            &["0,0,6,6,0.3"],
            &[-1.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            "t,x0,x1,x2,x3,x4,x5,x6,x7,u_perf0,u_perf1,u0,u1,delta0,h0",
            Dims {
                n: 8,
                inputs: 2,
                m: 1,
            },
            "exact",
        ),
        (
            "multiple_obstacles.toml",
            "2,3",
            &["-0.35,0.25,6,6,0", "0.35,-0.25,6,6,0"],
            &[-1.0, 0.05, 0.0, 0.0],
            "t,x0,x1,x2,x3,u_perf0,u_perf1,u0,u1,delta0,delta1,h0,h1",
            Dims {
                n: 4,
                inputs: 2,
                m: 2,
            },
            "exact",
        ),
        (
            "double_integrator_3d.toml",
            "2,3",
            &["0,0,0,6,6,6"],
            &[-1.0, 0.05, 0.05, 0.0, 0.0, 0.0],
            "t,x0,x1,x2,x3,x4,x5,u_perf0,u_perf1,u_perf2,u0,u1,u2,delta0,h0",
            Dims {
                n: 6,
                inputs: 3,
                m: 1,
            },
            "exact",
        ),
        (
            "unicycle.toml",
            "2,3",
            &["0,0,6,6,0.3"],
            &[-1.0, 0.05, 0.0, 0.0],
            PLANAR,
            PLANAR_DIMS,
            "sampled estimate",
        ),
    ];
    for (name, p, envs, x0, header, dims, method) in cases {
        let out = tmp(&format!("simulate-shipped-{name}.csv"));
        let case = Safe {
            config: &config(name),
            p,
            envs,
            x0,
            header,
            dims,
            samples: 401,
            dt: 0.02,
            method,
        };
        run_safe(&case, &out);
    }
}

#[test]
fn simulate_issue8_reproducers_are_safe() {
    let di = config("double_integrator.toml");
    let at_rest = [-1.0, 0.05, 0.0, 0.0];
    let cases = [
        // Huge poles: the filter used to leave the obstacle between samples.
        ("500,500", "0,0,6,6,0.3", &at_rest[..]),
        ("1000,1000", "0,0,6,6,0.3", &at_rest),
        ("1e6,1e6", "0,0,6,6,0.3", &at_rest),
        // Tiny obstacles (semi-axes 0.14, 0.07 and 1e-6).
        ("10,10", "0,0,50,50,0", &at_rest),
        ("10,10", "0,0,200,200,0", &at_rest),
        ("10,10", "0,0,1e12,1e12,0", &at_rest),
        // A moving start towards the obstacle.
        ("500,500", "0,0,6,6,0.3", &[-1.0, 0.05, 3.0, 0.0]),
    ];
    for (k, (p, env, x0)) in cases.into_iter().enumerate() {
        let case = Safe {
            config: &di,
            p,
            envs: &[env],
            x0,
            header: PLANAR,
            dims: PLANAR_DIMS,
            samples: 401,
            dt: 0.02,
            method: "exact",
        };
        run_safe(&case, &tmp(&format!("simulate-issue8-{k}.csv")));
    }
    // A coarse grid: dt = 10 s over a 10 s horizon is one step (8 s is refused: not a
    // whole number of steps).
    let coarse = tmp("simulate-issue8-dt10");
    let cfg = coarse.join("dt10.toml");
    edited_config(
        "double_integrator.toml",
        &cfg,
        &[
            ("dt = 0.02", "dt = 10.0"),
            ("horizon = 8.0", "horizon = 10.0"),
        ],
    );
    let case = Safe {
        config: &cfg,
        p: "10,10",
        envs: &["0,0,6,6,0.3"],
        x0: &at_rest,
        header: PLANAR,
        dims: PLANAR_DIMS,
        samples: 2,
        dt: 10.0,
        method: "exact",
    };
    run_safe(&case, &coarse.join("sim.csv"));
}

/// `h_margin = 0` with the sampled-data row: the rows use the margin floor (`1e-10` times
/// the barrier's rounding scale) and the sampled-data row keeps `h` above half of it. A
/// huge thin ellipse (weights 1e-9 and 1e-3, rounding scale `1 + 1e3`) approached with
/// poles of 316 (`dt p = 6.3`): each step could lose 99 % of `h`, and `h` went down to
/// 1.75e-13, about its own rounding (a helper's sweep). Now it stays above the reserve
/// `5.005e-8`.
#[test]
fn simulate_with_h_margin_zero_keeps_h_above_the_floor_reserve() {
    let dir = tmp("simulate-margin-floor");
    let cfg = dir.join("m0.toml");
    edited_config(
        "double_integrator.toml",
        &cfg,
        &[("h_margin = 1e-3", "h_margin = 0.0")],
    );
    let x0 = [
        -45.48230011326792,
        -83.25479191257779,
        0.14943813247359916,
        0.9887710779360422,
    ];
    let case = Safe {
        config: &cfg,
        p: "316.22776601683796,316.22776601683796",
        envs: &["0,0,1e-9,1e-3,0.5"],
        x0: &x0,
        header: PLANAR,
        dims: PLANAR_DIMS,
        samples: 401,
        dt: 0.02,
        method: "exact",
    };
    let h = run_safe(&case, &dir.join("sim.csv"));
    let reserve = 0.5 * 1e-10 * (1.0 + 1e3);
    assert!(h >= reserve, "min h {h} below the reserve {reserve}");
}

/// A start between 0 and the margin floor is refused, and the message gives `h` with its
/// digits and the floored margin, not the configured `h_margin = 0` (which the start
/// exceeds). A unit circle has rounding scale 2: the floor is 2e-10.
#[test]
fn simulate_refuses_a_start_inside_the_margin_floor_and_names_it() {
    let dir = tmp("simulate-floor-start");
    let cfg = dir.join("m0.toml");
    edited_config(
        "double_integrator.toml",
        &cfg,
        &[("h_margin = 1e-3", "h_margin = 0.0")],
    );
    let out = dir.join("sim.csv");
    let args = [
        "simulate",
        "--config",
        s(&cfg),
        "--out",
        s(&out),
        "--p=6,6",
        "--env=0,0,1,1,0",
        "--x0=-1.00000000001,0,0,0",
    ];
    let o = xtask(&args);
    assert_bad(
        &o,
        &[
            "--x0 starts within the margin of obstacle #1 (h = 2.000000e-11 <= margin 2e-10 \
           (ecbf.h_margin = 0, raised to the rounding floor of this obstacle))",
        ],
    );
    assert!(!out.exists());
    // Above the floor the same start is accepted.
    let mut args = args;
    args[7] = "--x0=-1.000000001,0,0,0";
    let o = xtask(&args);
    assert_ok(&o);
}

#[test]
fn simulate_rejects_bad_input_and_writes_nothing() {
    let di = config("double_integrator.toml");
    let d3 = config("double_integrator_3d.toml");
    let two = config("multiple_obstacles.toml");
    let out = tmp("simulate-bad.csv");
    let env = "--env=0,0,6,6,0";
    let x0 = "--x0=-1,0,0,0";
    let cases: [(&Path, &[&str], &[&str]); 29] = [
        // --env: parameter count for the shape, non-positive axes, numbers.
        (
            &di,
            &["--p=2,3", "--env=0,0,6,6", x0],
            &["--env #1 `0,0,6,6`", "ellipse: needs 5 parameters, got 4"],
        ),
        (
            &di,
            &["--p=2,3", "--env=0,0,6,6,0,1", x0],
            &[
                "--env #1 `0,0,6,6,0,1`",
                "ellipse: needs 5 parameters, got 6",
            ],
        ),
        (
            &d3,
            &["--p=2,3", "--env=0,0,6,6,0", "--x0=-1,0,0,0,0,0"],
            &[
                "--env #1 `0,0,6,6,0`",
                "ellipsoid: needs 6 parameters, got 5",
            ],
        ),
        (
            &two,
            &[
                "--p=2,3",
                "--env=-0.35,0.25,6,6,0",
                "--env=0.35,-0.25,6,6",
                x0,
            ],
            &["--env #2 `0.35,-0.25,6,6`", "needs 5 parameters, got 4"],
        ),
        (
            &di,
            &["--p=2,3", "--env=0,0,0,6,0", x0],
            &["--env #1 `0,0,0,6,0`", "l1 must be positive, got 0"],
        ),
        (
            &di,
            &["--p=2,3", "--env=0,0,6,-6,0", x0],
            &["--env #1 `0,0,6,-6,0`", "l2 must be positive, got -6"],
        ),
        (
            &d3,
            &["--p=2,3", "--env=0,0,0,6,6,0", "--x0=-1,0,0,0,0,0"],
            &["--env #1 `0,0,0,6,6,0`", "l3 must be positive, got 0"],
        ),
        (
            &di,
            &["--p=2,3", "--env=0,0,6,nan,0", x0],
            &["--env #1", "`nan` is not finite (in `0,0,6,nan,0`)"],
        ),
        (
            &di,
            &["--p=2,3", "--env=0,0,6,6,y", x0],
            &["--env #1", "`y` is not a number (in `0,0,6,6,y`)"],
        ),
        // --x0: non-finite entries, length, inside the obstacle.
        (
            &di,
            &["--p=2,3", env, "--x0=-1,0,nan,0"],
            &["--x0", "`nan` is not finite (in `-1,0,nan,0`)"],
        ),
        (
            &di,
            &["--p=2,3", env, "--x0=-1,0,inf,0"],
            &["--x0", "`inf` is not finite (in `-1,0,inf,0`)"],
        ),
        (
            &di,
            &["--p=2,3", env, "--x0=-1,0,0,-inf"],
            &["--x0", "`-inf` is not finite (in `-1,0,0,-inf`)"],
        ),
        (
            &di,
            &["--p=2,3", env, "--x0=-1,0"],
            &["--x0", "n = 4 states, got 2 in `-1,0`"],
        ),
        (
            &di,
            &["--p=2,3", env, "--x0=0.1,0,0,0"],
            &["--x0 starts inside obstacle #1 (h = -0.940000 < 0)"],
        ),
        (
            &two,
            &[
                "--p=2,3",
                "--env=-0.35,0.25,6,6,0",
                "--env=0.35,-0.25,6,6,0",
                "--x0=0.35,-0.25,0,0",
            ],
            &["--x0 starts inside obstacle #2 (h = -1.000000 < 0)"],
        ),
        // --p: non-finite, count, sign, validity bound at a moving start.
        (
            &di,
            &["--p=2,nan", env, x0],
            &["--p", "`nan` is not finite (in `2,nan`)"],
        ),
        (
            &di,
            &["--p=inf,3", env, x0],
            &["--p", "`inf` is not finite (in `inf,3`)"],
        ),
        (
            &di,
            &["--p=1,x", env, x0],
            &["--p", "`x` is not a number (in `1,x`)"],
        ),
        (
            &di,
            &["--p=1,2,3", env, x0],
            &["--p", "relative degree r = 2, got 3 pole(s) in `1,2,3`"],
        ),
        (
            &di,
            &["--p=-2,3", env, x0],
            &["--p", "poles must be positive, got -2 in `-2,3`"],
        ),
        (
            &di,
            &["--p=0,3", env, x0],
            &["--p", "poles must be positive, got 0 in `0,3`"],
        ),
        (
            &di,
            &["--p=1e300,1e300", env, x0],
            &["--p: `1e300` is beyond 1e12 in absolute value (in `1e300,1e300`)"],
        ),
        (
            &di,
            &["--p=2,3", env, "--x0=-1,0,3,0"],
            &["--p: p1 = 2 is below its validity bound b1 = 7.301440 for obstacle #1"],
        ),
        (
            &di,
            &["--p=0.01,1", env, x0],
            &["--p: p1 = 0.01 is below its validity bound b1 = 0.100000 for obstacle #1"],
        ),
        // Gains: neither, both, a missing or foreign model file.
        (&di, &[env, x0], &["--model <MODEL>|--p <P>"]),
        (
            &di,
            &["--p=2,3", "--model=/nonexistent/model.json", env, x0],
            &["--model", "--p"],
        ),
        (
            &di,
            &["--model=/nonexistent/model.json", env, x0],
            &["/nonexistent/model.json"],
        ),
        (&di, &["--model", s(&di), env, x0], &[s(&di)]),
        // A missing config.
        (
            Path::new("/nonexistent/c.toml"),
            &["--p=2,3", env, x0],
            &["/nonexistent/c.toml"],
        ),
    ];
    for (cfg, extra, needles) in cases {
        let mut args = vec!["simulate", "--config", s(cfg), "--out", s(&out)];
        args.extend_from_slice(extra);
        let o = xtask(&args);
        assert_bad(&o, needles);
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
}

#[test]
fn simulate_refuses_to_overwrite_its_inputs() {
    let dir = tmp("simulate-inputs");
    let model = train_small_model(&dir.join("run"));
    let cfg = dir.join("cfg").join("c.toml");
    edited_config("double_integrator.toml", &cfg, &[]);
    // A hard link is the same file by another name.
    let hard = dir.join("cfg").join("hard.toml");
    std::fs::hard_link(&cfg, &hard).unwrap();
    let inputs = || (snapshot(&dir.join("run")), snapshot(&dir.join("cfg")));
    let before = inputs();
    let dotted = dir.join("cfg").join(".").join("c.toml");
    let by_p = ["--p", "2,3"];
    let by_model = ["--model", s(&model)];
    let cases = [
        (cfg.as_path(), by_p, "--config"),
        (dotted.as_path(), by_p, "--config"),
        (cfg.as_path(), by_model, "--config"),
        (model.as_path(), by_model, "--model"),
        (hard.as_path(), by_p, "--config"),
    ];
    // Refused even with --force, which only allows replacing an earlier output.
    for (out, gains, input) in cases {
        let o = xtask(&[
            "simulate",
            "--config",
            s(&cfg),
            gains[0],
            gains[1],
            "--env=0,0,6,6,0",
            "--x0=-1,0,0,0",
            "--out",
            s(out),
            "--force",
        ]);
        assert_bad(
            &o,
            &[&format!(
                "--out {} would overwrite the input {input}",
                out.display()
            )],
        );
    }
    assert!(before == inputs(), "an input was rewritten");
}

#[test]
fn simulate_rejects_a_model_for_another_system() {
    let dir = tmp("simulate-foreign-model");
    let model = train_small_model(&dir.join("run"));
    let out = dir.join("sim.csv");
    let cases = [
        (
            "quadruple_integrator.toml",
            "0,0,6,6,0",
            "-1,0,0,0,0,0,0,0",
            "inputs (obstacle 5, state 8, context 0) and order 4",
        ),
        (
            "double_integrator_3d.toml",
            "0,0,0,6,6,6",
            "-1,0,0,0,0,0",
            "inputs (obstacle 6, state 6, context 0) and order 2",
        ),
    ];
    for (name, env, x0, needs) in cases {
        let o = xtask(&[
            "simulate",
            "--config",
            s(&config(name)),
            "--model",
            s(&model),
            "--env",
            env,
            "--x0",
            x0,
            "--out",
            s(&out),
        ]);
        assert_bad(&o, &[]);
        assert_eq!(
            stderr(&o),
            format!(
                "error: {}: shape mismatch: network with inputs (obstacle 5, state 4, context \
                 0) and order 2 cannot run a config with {needs}\n",
                model.display()
            )
        );
        assert!(!out.exists());
    }
}

/// Same layout sizes, another system: the model file's record of its system refuses it.
#[test]
fn simulate_rejects_a_double_integrator_model_on_the_unicycle() {
    let dir = tmp("simulate-unicycle-model");
    let model = train_small_model(&dir.join("run"));
    let out = dir.join("sim.csv");
    let o = xtask(&[
        "simulate",
        "--config",
        s(&config("unicycle.toml")),
        "--model",
        s(&model),
        "--env=0,0,6,6,0",
        "--x0=-1,0,0,0",
        "--out",
        s(&out),
    ]);
    assert_bad(&o, &[]);
    assert_eq!(
        stderr(&o),
        format!(
            "error: {}: shape mismatch: network trained for `system Integrator {{ order: 2, dim: \
             2 }}; relative degree 2; obstacle shapes ellipse; context None` cannot run a config \
             for `system Unicycle; relative degree 2; obstacle shapes ellipse; context None`\n",
            model.display()
        )
    );
    assert!(!out.exists());
}

#[test]
fn simulate_exits_3_on_a_continuous_time_violation() {
    // The unicycle's filter has no sampled-data row; with huge poles (allowed by raising
    // the pole cap to 50 / dt = 2500) and a fast start straight at the obstacle the held
    // input carries it inside within step 12.
    let out = tmp("simulate-violation.csv");
    let shipped = xtask(&[
        "simulate",
        "--config",
        s(&config("unicycle.toml")),
        "--p=1000,1000",
        "--env=0,0,6,6,0",
        "--x0=-1,0,0,3",
        "--out",
        s(&out),
    ]);
    assert_bad(&shipped, &[]);
    assert_eq!(
        stderr(&shipped),
        "error: --p: p1 = 1000 exceeds the pole cap 25 of this system (ecbf.pole_cap_dt / \
         task.dt: faster poles are unsafe between samples)\n"
    );
    assert!(!out.exists());
    let cfg = tmp("simulate-violation.toml");
    edited_config(
        "unicycle.toml",
        &cfg,
        &[(
            "lambda_delta = 100.0",
            "lambda_delta = 100.0\npole_cap_dt = 50.0",
        )],
    );
    let o = xtask(&[
        "simulate",
        "--config",
        s(&cfg),
        "--p=1000,1000",
        "--env=0,0,6,6,0",
        "--x0=-1,0,0,3",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(3), "stderr: {}", stderr(&o));
    let summary = stdout(&o);
    assert_eq!(summary.lines().count(), 1, "{summary}");
    assert!(
        summary.starts_with(&format!("wrote {} (401 samples): ", out.display())),
        "{summary}"
    );
    let (printed, method) = printed_min_h(&summary);
    assert_eq!(method, "sampled estimate");
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("error: safety violation: h = "), "{err}");
    let h = number(between(&err, "h = ", " < 0"));
    let step: usize = between(&err, "in step ", " (t = ").parse().expect("a step");
    let t = number(between(&err, "(t = ", " s)"));
    assert!(err.contains("< 0 for obstacle #1 in step"), "{err}");
    assert!(h < 0.0, "{err}");
    assert!((h - printed).abs() <= 1e-4 * h.abs(), "{err} vs {summary}");
    assert_eq!(step, 12, "{err}");
    assert!((0.24..=0.26).contains(&t), "{err}");
    // The CSV is written; the audit's minimum is at or below every sample's h.
    let (head, rows) = read_csv(&out);
    assert_eq!(head, PLANAR);
    assert_eq!(rows.len(), 401);
    let sampled = rows
        .iter()
        .map(|r| number(&r[10]))
        .fold(f64::INFINITY, f64::min);
    assert!(
        h <= sampled,
        "audit {h} above the sampled minimum {sampled}"
    );
}

#[test]
fn simulate_refuses_an_existing_out_file_unless_forced() {
    let dir = tmp("simulate-existing");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("mine.csv");
    let di = config("double_integrator.toml");
    std::fs::write(&out, "a user's own file\n").unwrap();
    let args = |out: &Path, force: bool| {
        let mut a = vec![
            "simulate",
            "--config",
            s(&di),
            "--p=2,3",
            "--env=0,0,6,6,0",
            "--x0=-1,0,0,0",
            "--out",
            s(out),
        ];
        if force {
            a.push("--force");
        }
        xtask(&a)
    };
    let o = args(&out, false);
    assert_bad(&o, &[]);
    assert_eq!(
        stderr(&o),
        format!(
            "error: --out {} already exists: choose another file, or give --force to replace it\n",
            out.display()
        )
    );
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        "a user's own file\n"
    );
    assert_ok(&args(&out, true));
    assert!(std::fs::read_to_string(&out).unwrap().starts_with("t,x0,"));
    // A directory is never an output file, forced or not.
    let o = args(&dir, true);
    assert_bad(&o, &["is a directory, not a file"]);
}

/// With `--slack` (the always-feasible training QP) the summary has no count of infeasible
/// hard-QP steps: no hard QP runs.
#[test]
fn simulate_with_slack_reports_no_hard_qp_count() {
    let di = config("double_integrator.toml");
    let out = tmp("simulate-slack").join("slack.csv");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "simulate",
            "--config",
            s(&di),
            "--p=6,6",
            "--env=0,0,6,6,0",
            "--x0=-1,0,0,0",
            "--out",
            s(&out),
        ];
        args.extend(extra);
        let o = xtask(&args);
        assert_ok(&o);
        stdout(&o)
    };
    let slack = run(&["--slack"]);
    assert!(slack.ends_with("(exact)\n"), "{slack}");
    assert!(!slack.contains("infeasible"), "{slack}");
    let hard = run(&["--force"]);
    assert!(
        hard.ends_with("(exact), infeasible hard-QP steps 0\n"),
        "{hard}"
    );
}
