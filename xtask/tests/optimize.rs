//! End-to-end tests of `cargo xtask optimize-poles`: the documented JSON for one episode,
//! its agreement with `simulate` at the poles it reports, the net's poles as an extra
//! start, bad input (exit 2, nothing written) and an existing output file.

mod common;

use common::{assert_bad, assert_ok, config, s, stderr, stdout, tmp, train_small_model, xtask};

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("the JSON was written"))
        .expect("valid JSON")
}

/// The loss `simulate` reports on its summary line (`loss L`).
fn simulated_loss(poles: &[f64], out: &std::path::Path) -> f64 {
    let p: Vec<String> = poles.iter().map(|v| format!("{v:e}")).collect();
    let p = format!("--p={}", p.join(","));
    let o = xtask(&[
        "simulate",
        "--config",
        s(&config("double_integrator.toml")),
        &p,
        "--env=0,0,6,6,0.3",
        "--x0=-1,0.15,0,0",
        "--out",
        s(out),
    ]);
    assert_ok(&o);
    let line = stdout(&o);
    let from = line.find("loss ").expect("a loss on the summary line") + 5;
    let rest = &line[from..];
    let end = rest
        .find(|c: char| c == ',' || c.is_whitespace())
        .unwrap_or(rest.len());
    rest[..end].parse().expect("a number")
}

#[test]
fn optimize_poles_writes_the_best_found_poles_of_one_episode() {
    let dir = tmp("optimize-one");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("best.json");
    let o = xtask(&[
        "optimize-poles",
        "--config",
        s(&config("double_integrator.toml")),
        "--env",
        "0,0,6,6,0.3",
        "--x0",
        "-1,0.15,0,0",
        "--out",
        s(&out),
    ]);
    assert_ok(&o);
    let v = json(&out);
    let mut keys: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "evaluations",
            "final_distance",
            "loss",
            "min_h",
            "poles",
            "source"
        ]
    );
    let poles: Vec<f64> = v["poles"][0]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_f64().unwrap())
        .collect();
    assert_eq!(v["poles"].as_array().unwrap().len(), 1);
    assert_eq!(poles.len(), 2);
    assert!(poles.iter().all(|p| *p > 0.0), "{poles:?}");
    assert!(v["min_h"].as_f64().unwrap() >= 0.0);
    assert!(v["evaluations"].as_u64().unwrap() > 0);
    // The start is off the obstacle's axis: the robot passes it and reaches the goal.
    assert!(v["final_distance"].as_f64().unwrap() < 0.05, "{v}");
    // The reported loss is the episode's loss at the reported poles (the same hard-QP
    // rollout as `simulate`, to the printed precision), and within the search's stated
    // accuracy (0.1 %) of, or below, a scan of equal poles: the loss is flat near its
    // optimum, where the refinement stops at a relative improvement of 1e-4 per step.
    let loss = v["loss"].as_f64().unwrap();
    let at_best = simulated_loss(&poles, &dir.join("best.csv"));
    assert!(
        (at_best - loss).abs() <= 1e-6 * loss.abs(),
        "optimize-poles {loss} vs simulate {at_best}"
    );
    for p in [1.0, 3.0, 10.0, 30.0, 100.0] {
        let guess = simulated_loss(&[p, p], &dir.join(format!("guess{p}.csv")));
        assert!(
            loss <= guess * (1.0 + 1e-3),
            "the optimum {loss} is worse than p = {p}: {guess}"
        );
    }
}

#[test]
fn optimize_poles_with_a_model_and_bad_input() {
    let dir = tmp("optimize-model");
    let model = train_small_model(&dir.join("run"));
    let out = dir.join("best.json");
    let di = config("double_integrator.toml");
    let base = |extra: &[&str]| {
        let mut a = vec![
            "optimize-poles",
            "--config",
            s(&di),
            "--env",
            "0,0,6,6,0.3",
            "--x0",
            "-1,0,0,0",
            "--out",
            s(&out),
        ];
        a.extend_from_slice(extra);
        xtask(&a)
    };
    // Bad values: exit 2, nothing written.
    for (extra, needle) in [
        (&["--x0", "-1,0,0"][..], "--x0"),
        (&["--env", "0,0,-6,6,0.3"][..], "--env"),
        // Inside the obstacle, and outside it but within the margin 1e-3 (theta = 0).
        (
            &["--x0", "0,0,0,0", "--env", "0,0,6,6,0"][..],
            "--x0 starts inside obstacle #1 (h = -1.000000 < 0)",
        ),
        (
            &["--x0=-0.40835,0,0,0", "--env", "0,0,6,6,0"][..],
            "--x0 starts within the margin of obstacle #1 (h = 0.000498 <= margin 0.001)",
        ),
        (
            &["--model", "/nonexistent/model.json"][..],
            "/nonexistent/model.json",
        ),
    ] {
        let mut a = vec!["optimize-poles", "--config", s(&di), "--out", s(&out)];
        if !extra[0].starts_with("--x0") {
            a.extend(["--x0", "-1,0,0,0"]);
        }
        if !extra.contains(&"--env") {
            a.extend(["--env", "0,0,6,6,0.3"]);
        }
        a.extend_from_slice(extra);
        let o = xtask(&a);
        assert_bad(&o, &[needle]);
        assert!(!out.exists(), "{a:?} wrote {}", out.display());
    }
    let o = base(&["--model", s(&model)]);
    assert_ok(&o);
    let first = std::fs::read_to_string(&out).unwrap();
    // An existing output is kept unless --force; forced, the same search gives the same file.
    let o = base(&["--model", s(&model)]);
    assert_bad(&o, &[]);
    assert_eq!(
        stderr(&o),
        format!(
            "error: --out {} already exists: choose another file, or give --force to replace it\n",
            out.display()
        )
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), first);
    assert_ok(&base(&["--model", s(&model), "--force"]));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), first);
}
