"""The pipeline from Python: one test-time episode, training and evaluation, run by the same
Rust code as ``cargo xtask simulate``, ``train`` and ``eval``.

An episode integrates ``x' = f(x) + g(x) u`` under zero-order hold with the config's step
``dt``. At sample ``t`` the performance controller gives ``u_perf[t]``, the ECBF-QP
``min |u - u_perf[t]|^2  s.t.  L_f^r h_j + L_g L_f^(r-1) h_j u + K_alpha(p_j) eta_j >= 0``
(hard at test time, with the config's margin on ``h`` and input limits) gives ``u[t]``,
held until ``t + 1``. The continuous-time audit computes the exact minimum of every
``h_j`` over each hold interval; a negative minimum raises :class:`SafetyViolation`.
"""

import json
import operator
import os
import tempfile
from pathlib import Path

import numpy

from . import _diffcbf

__all__ = ["SafetyViolation", "simulate", "train", "evaluate"]


class SafetyViolation(RuntimeError):
    """The continuous-time audit found ``h < 0``.

    Attributes: ``step`` (the hold interval of the minimum), ``time`` (seconds since the
    episode start), ``min_h`` (the minimum of ``h``, negative), ``obstacle`` (its index) and
    ``result`` (what the call would have returned: the episode's arrays for
    :func:`simulate`, the report for :func:`evaluate`).
    """

    def __init__(self, message, *, step, time, min_h, obstacle, result):
        super().__init__(message)
        self.step = step
        self.time = time
        self.min_h = min_h
        self.obstacle = obstacle
        self.result = result


def _config(config):
    """``(source, is_path)``: a ``pathlib.Path``, a ``str`` naming an existing file, or a
    ``str`` without a newline or ``=`` is a file name; any other ``str`` is the TOML text
    itself."""
    if isinstance(config, os.PathLike):
        return os.fspath(config), True
    if isinstance(config, str):
        text = "\n" in config or "=" in config
        return config, not text or (config.strip() == config and Path(config).is_file())
    raise TypeError(f"config must be a path or TOML text (str), got {type(config).__name__}")


def _floats(name, value):
    try:
        return [float(v) for v in value]
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a sequence of numbers, got {value!r}") from None


def _flag(name, value):
    """``value`` as a ``bool`` (``bool`` or ``numpy.bool_``; not a string or a number,
    where ``"no"`` would silently mean ``True``)."""
    if isinstance(value, (bool, numpy.bool_)):
        return bool(value)
    raise ValueError(f"{name} = {value!r} is invalid: True or False")


def _count(name, value):
    """``value`` as a non-negative ``int`` (any integer type: ``int``, ``numpy.int64``, ...;
    not ``bool``)."""
    if not isinstance(value, bool):
        try:
            n = operator.index(value)
        except TypeError:
            pass
        else:
            if n >= 0:
                return n
    raise ValueError(f"{name} = {value!r} is invalid: a non-negative integer")


def simulate(config, env=None, x0=None, *, poles=None, model_path=None, slack=False, test_episode=0):
    """One test-time episode, exactly as ``cargo xtask simulate`` runs it.

    ``config``: a config file (``configs/*.toml``) or its TOML text. ``env``: one parameter
    vector per obstacle (the shape's, e.g. ``[cx, cy, l1, l2, theta]`` for an ellipse);
    with as many vectors as the config has obstacles, obstacle ``j`` has the config's shape
    ``j``, otherwise every obstacle has the shape of the config's first obstacle.
    ``x0``: the initial state (``n``). Without ``env`` and ``x0`` the episode is test
    episode ``test_episode`` of the config (one of the ``eval.experiments`` episodes that
    ``cargo xtask eval`` evaluates). The gains come from ``poles`` (``r`` poles applied
    to every obstacle, finite, positive and at or above the validity bounds at ``x0``) or
    from the trained alpha-net ``model_path`` (``model.json``). ``slack=True`` uses the
    training QP with slack instead of the hard test-time QP.

    Returns a dict of NumPy arrays, the columns of the CLI's CSV: ``t`` (T+1,), ``x``
    (T+1, n), ``u_perf`` and ``u`` (T, M) (row ``t`` is held from sample ``t`` to
    ``t + 1``), ``delta`` (T, m), ``h`` (T+1, m) (the true barrier at the samples, without
    the margin), ``poles`` (m, r); and the scalars ``loss``, ``state_cost``,
    ``slack_cost``, ``infeasible_steps``, ``min_h`` (the continuous-time minimum of ``h``),
    ``min_h_step``, ``min_h_time``, ``min_h_obstacle``, ``audit_exact`` and ``violation``
    (``min_h < 0``).

    Raises :class:`SafetyViolation` (with the dict as ``.result``) when ``min_h < 0``,
    ``ValueError`` for a bad config, obstacle, state, pole or model file.
    """
    source, is_path = _config(config)
    envs = None if env is None else [_floats("env[%d]" % j, e) for j, e in enumerate(env)]
    x0 = None if x0 is None else _floats("x0", x0)
    model = None if model_path is None else os.fspath(model_path)
    poles = None if poles is None else _floats("poles", poles)
    test_episode = _count("test_episode", test_episode)
    result = _diffcbf._simulate(source, is_path, envs, x0, poles, model, _flag("slack", slack), test_episode)
    if result["violation"]:
        raise SafetyViolation(
            f"safety violation: h = {result['min_h']:.6e} < 0 for obstacle #{result['min_h_obstacle'] + 1} "
            f"in step {result['min_h_step']} (t = {result['min_h_time']:.6f} s)",
            step=result["min_h_step"],
            time=result["min_h_time"],
            min_h=result["min_h"],
            obstacle=result["min_h_obstacle"],
            result=result,
        )
    return result


def train(config, out_dir, iterations=None):
    """Algorithm 1 from a config into the new run directory ``out_dir``, exactly as
    ``cargo xtask train --config CONFIG --out OUT_DIR [--iterations N]``: writes
    ``model.json``, ``checkpoint.json``, ``log.jsonl`` and the resolved ``config.toml``.

    Returns ``{"iterations": N, "log": [...], "model": path, "checkpoint": path}`` where
    ``log`` holds the per-iteration reports, the records of ``log.jsonl`` (``iteration``,
    ``loss``, ``state_cost``, ``slack_cost``, ``grad_norm``, ``p_min``, ``p_max``).
    Raises ``ValueError`` for a bad config (among them one whose fresh net gets an exactly
    zero gradient at iteration 0: every output below its validity bound, so the net could
    never move; a wider ``net.hidden``, a larger ``net.init_scale`` or another
    ``train.seed`` starts elsewhere) or an ``out_dir`` that already holds a run,
    ``RuntimeError`` if training fails.
    """
    source, is_path = _config(config)
    if iterations is not None:
        iterations = _count("iterations", iterations)
    out = Path(out_dir)
    if out.is_file():
        raise ValueError(f"out_dir {out} is an existing file, not a run directory")
    log, done = _diffcbf._train(source, is_path, os.fspath(out), iterations)
    return {
        "iterations": done,
        "log": json.loads(log),
        "model": str(out / "model.json"),
        "checkpoint": str(out / "checkpoint.json"),
    }


def evaluate(config, model_path, out_dir=None, *, name=None, force=False):
    """The evaluation of ``cargo xtask eval --config CONFIG --model MODEL --out OUT_DIR``:
    Ours, the best constant poles, random valid gains and the per-environment optimum on the
    config's test set, with the continuous-time safety audit. Writes ``eval.json``,
    ``eval.md``, ``episodes.json``, ``constant.json``, ``config.toml`` and
    ``figures/ours_vs_optimum.svg`` under ``out_dir`` (a temporary directory, removed
    afterwards, when ``None``).

    Returns ``{"report": ..., "episodes": [...]}``: the contents of ``eval.json`` (the
    scenario row: ``ours``, ``constant``, ``random``, ``optimal`` statistics, ``safety``,
    ...) and of ``episodes.json`` (every method's result on every test episode). ``name``
    is the scenario name in the report (default: the config file's stem, or
    ``"scenario"``). As with the CLI's ``--out``, an ``out_dir`` that already holds files
    (a training run, an earlier evaluation) is refused unless ``force=True``, and one that
    contains the config file or the model is refused always.

    Raises :class:`SafetyViolation` (with the dict as ``.result``) when any method's episode
    has ``h < 0`` over continuous time, ``ValueError`` for a bad config, model or
    ``out_dir``.
    """
    source, is_path = _config(config)
    if name is None:
        name = Path(source).stem if is_path else "scenario"
    model = os.fspath(model_path)
    if out_dir is None:
        with tempfile.TemporaryDirectory() as tmp:
            report, episodes = _diffcbf._evaluate(source, is_path, model, tmp, name, False, False)
    else:
        report, episodes = _diffcbf._evaluate(source, is_path, model, os.fspath(out_dir), name, True, _flag("force", force))
    result = {"report": json.loads(report), "episodes": json.loads(episodes)}
    safety = result["report"]["safety"]
    if safety["violations"] > 0:
        worst = min(
            ((rec[method], rec["index"], method) for rec in result["episodes"] for method in ("ours", "constant", "random", "optimal")),
            key=lambda item: item[0]["min_h"],
        )
        ev, index, method = worst
        raise SafetyViolation(
            f"safety violation: {safety['violations']} episodes with h < 0 over continuous time; "
            f"the lowest, h = {ev['min_h']:.6e}, in test episode {index} ({method}), "
            f"obstacle #{ev['min_h_obstacle'] + 1}, step {ev['min_h_step']} (t = {ev['min_h_time']:.6f} s)",
            step=ev["min_h_step"],
            time=ev["min_h_time"],
            min_h=ev["min_h"],
            obstacle=ev["min_h_obstacle"],
            result=result,
        )
    return result
