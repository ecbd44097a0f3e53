"""diffcbf.simulate, train and evaluate: the episode the CLI writes, bit for bit; the
safety audit as an exception; training and evaluation results as the CLI's JSON; bad input.

The fixture `fixtures/simulate_di.csv` was written by the Rust CLI with

    cargo run --release -p xtask -- simulate --config configs/double_integrator.toml \\
        --p 6,6 --env 0,0,6,6,0.3 --x0 -1.0,0.05,0,0 --out python/tests/fixtures/simulate_di.csv

(shortest round-trip decimals, so every float parses back to its exact bits).
"""

import json
import re
from pathlib import Path

import numpy as np
import pytest

import diffcbf

ROOT = Path(__file__).resolve().parents[2]
DI = ROOT / "configs" / "double_integrator.toml"
FIXTURE = Path(__file__).parent / "fixtures" / "simulate_di.csv"

# A short double-integrator task without the sampled-data row or margin: large poles let h
# dip below zero between samples, which only the continuous-time audit sees.
SMALL = """
[system]
order = 2
[task]
horizon = 2.0
[ecbf]
h_margin = 0.0
sampled_data = false
[net]
hidden = [32]
[train]
iterations = 3
envs = 4
[eval]
experiments = 8
subtasks = 2
"""
ENV = [[0.0, 0.0, 6.0, 6.0, 0.3]]
X0 = [-1.0, 0.05, 2.0, 0.0]


def test_simulate_reproduces_the_cli_csv_bit_for_bit():
    rows = FIXTURE.read_text().splitlines()
    header = rows[0].split(",")
    assert header == ["t", "x0", "x1", "x2", "x3", "u_perf0", "u_perf1", "u0", "u1", "delta0", "h0"]
    table = [[float(v) if v else np.nan for v in row.split(",")] for row in rows[1:]]
    table = np.array(table)
    r = diffcbf.simulate(DI, [[0, 0, 6, 6, 0.3]], [-1.0, 0.05, 0, 0], poles=[6, 6])
    steps = len(table) - 1
    assert steps == 400
    col = {name: j for j, name in enumerate(header)}
    assert r["t"].tobytes() == table[:, col["t"]].tobytes()
    assert r["x"].tobytes() == np.ascontiguousarray(table[:, col["x0"]:col["x3"] + 1]).tobytes()
    assert r["u_perf"].tobytes() == np.ascontiguousarray(table[:-1, col["u_perf0"]:col["u_perf1"] + 1]).tobytes()
    assert r["u"].tobytes() == np.ascontiguousarray(table[:-1, col["u0"]:col["u1"] + 1]).tobytes()
    assert r["delta"].tobytes() == np.ascontiguousarray(table[:-1, col["delta0"]:col["delta0"] + 1]).tobytes()
    assert r["h"].tobytes() == np.ascontiguousarray(table[:, col["h0"]:col["h0"] + 1]).tobytes()
    assert np.isnan(table[-1, col["u0"]])
    assert r["poles"].tolist() == [[6.0, 6.0]]
    assert r["violation"] is False and r["min_h"] > 0.0 and r["audit_exact"] is True
    # The continuous-time minimum is at most the smallest sampled h.
    assert r["min_h"] <= r["h"].min()


def test_simulate_accepts_the_config_as_text_and_as_str_path():
    by_path = diffcbf.simulate(str(DI), ENV, [-1.0, 0.05, 0, 0], poles=[6, 6])
    by_text = diffcbf.simulate(DI.read_text(), ENV, [-1.0, 0.05, 0, 0], poles=[6, 6])
    assert by_path["x"].tobytes() == by_text["x"].tobytes()


def test_a_config_file_whose_name_holds_an_equals_sign_is_a_path(tmp_path):
    sweep = tmp_path / "lr=1e-3"
    sweep.mkdir()
    path = sweep / "small.toml"
    path.write_text(DI.read_text())
    by_name = diffcbf.simulate(str(path), ENV, [-1.0, 0.05, 0, 0], poles=[6, 6])
    by_path = diffcbf.simulate(DI, ENV, [-1.0, 0.05, 0, 0], poles=[6, 6])
    assert by_name["x"].tobytes() == by_path["x"].tobytes()
    # A missing file of that form is still TOML text (and fails to parse as such).
    with pytest.raises(ValueError, match="config parse error"):
        diffcbf.simulate(str(sweep / "missing.toml"), ENV, [-1.0, 0.05, 0, 0], poles=[6, 6])


def test_counts_take_any_integer_type_and_train_names_a_file_out_dir(run, tmp_path):
    out, _ = run
    ep = diffcbf.simulate(SMALL, model_path=out / "model.json", test_episode=np.int64(1))
    assert ep["loss"] == diffcbf.simulate(SMALL, model_path=out / "model.json", test_episode=1)["loss"]
    for bad in (True, 1.0, -1, "1"):
        with pytest.raises(ValueError, match=re.escape(f"test_episode = {bad!r} is invalid: a non-negative integer")):
            diffcbf.simulate(SMALL, model_path=out / "model.json", test_episode=bad)
    afile = tmp_path / "afile"
    afile.write_text("")
    with pytest.raises(ValueError, match=re.escape(f"out_dir {afile} is an existing file, not a run directory")):
        diffcbf.train(SMALL, afile, iterations=np.int32(1))


def test_a_violation_between_samples_raises_with_step_time_and_min_h():
    safe = diffcbf.simulate(SMALL, ENV, X0, poles=[20.0, 20.0])
    assert safe["min_h"] > 0.0
    with pytest.raises(diffcbf.SafetyViolation) as caught:
        diffcbf.simulate(SMALL, ENV, X0, poles=[50.0, 50.0])
    e = caught.value
    assert isinstance(e, RuntimeError)
    assert e.min_h < 0.0 and e.obstacle == 0
    assert e.step == e.result["min_h_step"] and e.time == e.result["min_h_time"]
    assert e.step * 0.02 <= e.time <= (e.step + 1) * 0.02
    assert e.result["violation"] is True and e.result["min_h"] == e.min_h
    # The audit's minimum over continuous time is below every sampled h.
    assert e.min_h < e.result["h"].min()
    assert re.match(r"safety violation: h = -\d\.\d+e-\d+ < 0 for obstacle #1 in step \d+ \(t = ", str(e))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"poles": [3.0, 3.0]}, "poles: p1 = 3 is below its validity bound b1 = 4.885643 for obstacle #1"),
        ({"poles": [6.0]}, "poles: the system has relative degree r = 2, got 1 pole(s)"),
        ({"poles": [6.0, -1.0]}, "poles: poles must be finite and positive, got -1"),
        ({"poles": [6.0, 6.0], "x0": [0.0, 0.0, 0.0]}, "x0: the config's system has n = 4 states, got 3"),
        ({"poles": [6.0, 6.0], "x0": [0.0, 0.0, 0.0, 0.0]}, "x0 starts inside obstacle #1 (h = -1.000000 < 0)"),
        ({"poles": [6.0, 6.0], "env": [[0.0, 0.0, -6.0, 6.0, 0.3]]}, "env[0] = [0.0, 0.0, -6.0, 6.0, 0.3]: "),
        ({}, "give poles=[p1, .., pr] or model_path=FILE"),
        ({"poles": [6.0, 6.0], "model_path": "model.json"}, "give either poles or model_path, not both"),
        # The command line's bound on every number of --p, --x0 and --env (1e12).
        ({"poles": [1e13, 1e13]}, "poles: 1e13 is beyond 1e12 in absolute value"),
        ({"poles": [6.0, 6.0], "x0": [-1e300, 0.05, 0.0, 0.0]}, "x0: -1e300 is beyond 1e12 in absolute value"),
        ({"poles": [6.0, 6.0], "env": [[0.0, 0.0, 1e13, 6.0, 0.3]]}, "env[0]: 1e13 is beyond 1e12 in absolute value"),
        # A string or a number is not a flag ("no" would be truthy).
        ({"poles": [6.0, 6.0], "slack": "no"}, "slack = 'no' is invalid: True or False"),
        ({"poles": [6.0, 6.0], "slack": 1}, "slack = 1 is invalid: True or False"),
    ],
)
def test_bad_simulate_arguments_are_value_errors_naming_them(kwargs, message):
    args = {"env": ENV, "x0": X0, **kwargs}
    with pytest.raises(ValueError, match=re.escape(message)):
        diffcbf.simulate(SMALL, **args)


def test_a_start_inside_the_margin_floor_names_the_floor():
    # h_margin = 0 with the sampled-data row: the rows use the floor 1e-10 times the unit
    # circle's rounding scale 2; a start at h = 2e-11 is inside it.
    floored = SMALL.replace("sampled_data = false", "sampled_data = true")
    message = (
        "x0 starts within the margin of obstacle #1 (h = 2.000000e-11 <= margin 2e-10 "
        "(ecbf.h_margin = 0, raised to the rounding floor of this obstacle))"
    )
    with pytest.raises(ValueError, match=re.escape(message)):
        diffcbf.simulate(floored, [[0.0, 0.0, 1.0, 1.0, 0.0]], [-1.00000000001, 0.0, 0.0, 0.0], poles=[6.0, 6.0])
    # Without the sampled-data row there is no floor: the same start is accepted.
    run = diffcbf.simulate(SMALL, [[0.0, 0.0, 1.0, 1.0, 0.0]], [-1.00000000001, 0.0, 0.0, 0.0], poles=[6.0, 6.0])
    assert run["h"][0, 0] > 0.0


def test_slack_takes_numpy_bools():
    hard = diffcbf.simulate(SMALL, env=ENV, x0=X0, poles=[6.0, 6.0], slack=np.bool_(False))
    assert hard["loss"] == diffcbf.simulate(SMALL, env=ENV, x0=X0, poles=[6.0, 6.0])["loss"]
    soft = diffcbf.simulate(SMALL, env=ENV, x0=X0, poles=[6.0, 6.0], slack=np.bool_(True))
    assert soft["loss"] == diffcbf.simulate(SMALL, env=ENV, x0=X0, poles=[6.0, 6.0], slack=True)["loss"]


def test_poles_above_the_cap_are_a_value_error_naming_them():
    # The unicycle caps its poles at pole_cap_dt / dt = 0.5 / 0.02 = 25.
    uni = ROOT / "configs" / "unicycle.toml"
    with pytest.raises(ValueError, match=re.escape("poles: p1 = 25.1 exceeds the pole cap 25 of this system")):
        diffcbf.simulate(str(uni), [[0.0, 0.0, 6.0, 6.0, 0.0]], [-1.0, 0.0, 0.0, 0.0], poles=[25.1, 25.0])


def test_a_bad_config_names_the_field():
    with pytest.raises(ValueError, match=re.escape("task.dt")):
        diffcbf.simulate(SMALL.replace("horizon = 2.0", "horizon = 2.0\ndt = -1.0"), ENV, X0, poles=[6, 6])
    with pytest.raises(ValueError, match="no_such_config.toml"):
        diffcbf.simulate("no_such_config.toml", ENV, X0, poles=[6, 6])
    with pytest.raises(TypeError, match="config must be a path or TOML text"):
        diffcbf.simulate(3, ENV, X0, poles=[6, 6])


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    return out, diffcbf.train(SMALL, out)


def test_train_writes_the_cli_files_and_returns_the_log(run):
    out, result = run
    assert result["iterations"] == 3
    assert [r["iteration"] for r in result["log"]] == [0, 1, 2]
    assert set(result["log"][0]) == {"iteration", "loss", "state_cost", "slack_cost", "grad_norm", "p_min", "p_max"}
    written = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert written == result["log"]
    for name in ("model.json", "checkpoint.json", "config.toml"):
        assert (out / name).is_file()
    assert result["model"] == str(out / "model.json")


def test_train_is_deterministic_and_refuses_an_existing_run(run, tmp_path):
    out, result = run
    again = diffcbf.train(SMALL, tmp_path / "again")
    assert again["log"] == result["log"]
    assert (tmp_path / "again" / "model.json").read_bytes() == (out / "model.json").read_bytes()
    with pytest.raises(ValueError, match="already holds a training run"):
        diffcbf.train(SMALL, out)
    longer = diffcbf.train(SMALL, tmp_path / "longer", iterations=5)
    assert longer["iterations"] == 5 and longer["log"][:3] == result["log"]
    with pytest.raises(ValueError, match="iterations = -1 is invalid"):
        diffcbf.train(SMALL, tmp_path / "bad", iterations=-1)


def test_simulate_with_the_trained_model(run):
    out, _ = run
    r = diffcbf.simulate(SMALL, ENV, X0, model_path=out / "model.json")
    assert r["poles"].shape == (1, 2) and np.all(r["poles"] > 0.0)
    with pytest.raises(ValueError, match=re.escape(str(out / "model.json"))):
        diffcbf.simulate(ROOT / "configs" / "quadruple_integrator.toml", ENV, [-1.0, 0.05] + [0.0] * 6, model_path=out / "model.json")


def test_train_refuses_a_fresh_net_without_a_gradient(tmp_path):
    # Eight hidden units (seed 0): every output is below its validity bound eps = 0.1, so
    # the head passes no gradient and the net could never move. As the CLI's exit 2.
    dead = SMALL.replace("hidden = [32]", "hidden = [8]")
    with pytest.raises(ValueError, match=re.escape("iteration 0: the batch gradient is exactly zero (poles in [0.1, 0.1])")) as caught:
        diffcbf.train(dead, tmp_path / "dead")
    assert "net.hidden" in str(caught.value)
    assert not (tmp_path / "dead" / "model.json").exists()


def test_train_and_evaluate_refuse_a_thread_count_too_large_to_start(run, tmp_path, monkeypatch):
    out, _ = run
    monkeypatch.setenv("RAYON_NUM_THREADS", "100000")
    message = re.escape('environment variable RAYON_NUM_THREADS = "100000": at most 1024 threads')
    with pytest.raises(ValueError, match=message):
        diffcbf.train(SMALL, tmp_path / "t")
    assert not (tmp_path / "t").exists()
    with pytest.raises(ValueError, match=message):
        diffcbf.evaluate(SMALL, out / "model.json", out_dir=tmp_path / "e")
    assert not (tmp_path / "e").exists()


def test_evaluate_returns_the_cli_json(run, tmp_path):
    out, _ = run
    result = diffcbf.evaluate(SMALL, out / "model.json", tmp_path / "eval")
    # simulate without env and x0 runs the config's test episodes: Ours' loss, poles and
    # audit there are the evaluation's, bit for bit.
    for k in (0, 5):
        ep = diffcbf.simulate(SMALL, model_path=out / "model.json", test_episode=k)
        rec = result["episodes"][k]
        assert rec["index"] == k
        assert ep["x"][0].tolist() == rec["x0"]
        assert ep["loss"] == rec["ours"]["loss"] and ep["min_h"] == rec["ours"]["min_h"]
        assert ep["poles"].ravel().tolist() == rec["ours"]["p"]
    with pytest.raises(ValueError, match=re.escape("test_episode = 8 is invalid: the config's test set has 8 episodes")):
        diffcbf.simulate(SMALL, model_path=out / "model.json", test_episode=8)
    with pytest.raises(ValueError, match=re.escape("give both env and x0, or neither")):
        diffcbf.simulate(SMALL, ENV, model_path=out / "model.json")
    report = result["report"]
    assert report == json.loads((tmp_path / "eval" / "eval.json").read_text())
    assert result["episodes"] == json.loads((tmp_path / "eval" / "episodes.json").read_text())
    assert report["experiments"] == 8 and report["subtasks"] == 2 and report["name"] == "scenario"
    assert len(result["episodes"]) == 8
    assert report["safety"]["violations"] == 0
    assert report["safety"]["min_h"] == min(
        rec[m]["min_h"] for rec in result["episodes"] for m in ("ours", "constant", "random", "optimal")
    )
    # Without out_dir the files go to a temporary directory; the results are the same.
    assert diffcbf.evaluate(SMALL, out / "model.json")["report"] == report


def test_evaluate_writes_only_into_a_fresh_directory_unless_forced(run, tmp_path):
    out, _ = run
    model = out / "model.json"
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    # The run directory holds the model (and the run's config.toml, which an evaluation
    # would replace): refused even with force.
    for force in (False, True):
        with pytest.raises(ValueError, match=re.escape(f"out_dir {out} contains the input model_path {model}")):
            diffcbf.evaluate(SMALL, model, out, force=force)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    config = tmp_path / "small.toml"
    config.write_text(SMALL)
    with pytest.raises(ValueError, match=re.escape(f"contains the input config {config}")):
        diffcbf.evaluate(config, model, tmp_path, force=True)
    target = tmp_path / "eval"
    first = diffcbf.evaluate(SMALL, model, target)["report"]
    written = (target / "eval.json").read_bytes()
    with pytest.raises(ValueError, match=re.escape(f"out_dir {target} already holds files (e.g. ")):
        diffcbf.evaluate(SMALL, model, target)
    assert (target / "eval.json").read_bytes() == written
    assert diffcbf.evaluate(SMALL, model, target, force=True)["report"] == first
    with pytest.raises(ValueError, match=re.escape("force = 'yes' is invalid: True or False")):
        diffcbf.evaluate(SMALL, model, target, force="yes")
    with pytest.raises(ValueError, match=re.escape(f"out_dir {config} is a file, not a directory")):
        diffcbf.evaluate(SMALL, model, config)


def test_evaluate_raises_on_a_violation_with_the_report(run, tmp_path):
    # Random valid poles up to 200 above their bounds: the random baseline's large poles
    # leave h < 0 between samples in some test episodes.
    out, _ = run
    wide = SMALL.replace("subtasks = 2", "subtasks = 2\nrandom_width = 200.0")
    with pytest.raises(diffcbf.SafetyViolation) as caught:
        diffcbf.evaluate(wide, out / "model.json", tmp_path / "eval")
    e = caught.value
    report, episodes = e.result["report"], e.result["episodes"]
    assert report["safety"]["violations"] > 0
    assert e.min_h == report["safety"]["min_h"] < 0.0
    worst = [rec[m] for rec in episodes for m in ("ours", "constant", "random", "optimal") if rec[m]["min_h"] == e.min_h]
    assert worst and (worst[0]["min_h_step"], worst[0]["min_h_time"]) == (e.step, e.time)
    assert re.search(r"safety violation: \d+ episodes with h < 0 over continuous time; the lowest, h = -", str(e))
    # As with the CLI, the reports are written before the violation is reported.
    assert json.loads((tmp_path / "eval" / "eval.json").read_text()) == report
