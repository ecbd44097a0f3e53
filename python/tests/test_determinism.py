"""Results do not depend on the thread count or on how a batch is split: every instance is
solved by the same serial code, so a batch equals a loop over single instances bit for bit,
and RAYON_NUM_THREADS = 1, 2, 4 give identical bytes (and the same reported error)."""

import hashlib
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import diffcbf
from helpers import random_batch

# More instances than one rayon chunk (1024), so several threads share every batch.
N = 5000

SCRIPT = textwrap.dedent(
    """
    import hashlib, sys
    import numpy as np
    import diffcbf
    sys.path.insert(0, sys.argv[1])
    from helpers import random_batch

    u_perf, A, b = random_batch(42, %d, 3, 2)
    u_bar = np.random.default_rng(43).standard_normal(u_perf.shape)
    h = hashlib.sha256()
    for zeta in (None, 1e3):
        u, info = diffcbf.ecbf_qp(u_perf, A, b, zeta)
        for x in (u, info["lam"], info["delta"], info["active"], info["infeasible"]):
            h.update(x.tobytes())
        for x in diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, zeta):
            h.update(x.tobytes())
        # Limits shared by the batch: their gradient is a sum over every chunk.
        lim = {"u_min": np.array([-0.5, -1.0]), "u_max": np.full(u_perf.shape, 0.75)}
        u, info = diffcbf.ecbf_qp(u_perf, A, b, zeta, **lim)
        for x in (u, info["mu_lower"], info["mu_upper"], info["active_lower"], info["active_upper"]):
            h.update(x.tobytes())
        for x in diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, zeta, **lim):
            h.update(x.tobytes())
    # Two hard rows whose solution u_0 = 1e320 overflows in instances 1500 and 4000.
    u_perf, A, b = random_batch(47, %d, 2, 2)
    A[[1500, 4000]] = [[1e-160, 0.0], [0.0, 1e-160]]
    b[[1500, 4000]] = [-1e160, -1.0]
    try:
        diffcbf.ecbf_qp(u_perf, A, b)
    except ValueError as e:
        print(e)
    print(h.hexdigest())
    """
    % (N, N)
)


def run(threads, cwd):
    """The script's output with `threads` rayon threads. It runs in `cwd`, away from the
    source folder `diffcbf/`, which `python -c` would otherwise import instead of the
    installed package."""
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    here = os.path.dirname(os.path.abspath(__file__))
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, here], env=env, cwd=cwd, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.splitlines()


def test_thread_count_does_not_change_any_bit_or_the_error(tmp_path):
    outputs = {t: run(t, tmp_path) for t in (1, 2, 4)}
    assert outputs[1] == outputs[2] == outputs[4]
    error, digest = outputs[1]
    assert error.startswith("ecbf_qp: instance 1500: numerical failure")
    assert len(digest) == 64


@pytest.mark.parametrize("zeta", [None, 1e3, 0.5])
def test_a_batch_equals_a_loop_over_single_instances(zeta):
    u_perf, A, b = random_batch(44, 2100, 3, 2)
    u_bar = np.random.default_rng(45).standard_normal(u_perf.shape)
    u, info = diffcbf.ecbf_qp(u_perf, A, b, zeta)
    grads = diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, zeta)
    assert info["infeasible"].any() == (zeta is None)
    for i in range(0, 2100, 7):
        one = slice(i, i + 1)
        ui, infoi = diffcbf.ecbf_qp(u_perf[one], A[one], b[one], zeta)
        assert ui.tobytes() == u[one].tobytes()
        for key in ("lam", "delta", "active", "infeasible"):
            assert infoi[key].tobytes() == info[key][one].tobytes()
        for gi, g in zip(diffcbf.ecbf_qp_vjp(u_perf[one], A[one], b[one], u_bar[one], zeta), grads):
            assert gi.tobytes() == g[one].tobytes()


def test_repeated_calls_are_identical():
    u_perf, A, b = random_batch(46, 3000, 2, 2)
    first = hashlib.sha256(diffcbf.ecbf_qp(u_perf, A, b, 7.0)[0].tobytes()).hexdigest()
    for _ in range(3):
        assert hashlib.sha256(diffcbf.ecbf_qp(u_perf, A, b, 7.0)[0].tobytes()).hexdigest() == first


@pytest.mark.parametrize(
    "value, reason",
    [
        ("100000", "at most 1024 threads"),
        ("all", "not a thread count"),
    ],
)
def test_a_thread_count_rayon_would_ignore_or_take_minutes_to_start_is_a_value_error(monkeypatch, value, reason):
    # Checked before the pool starts, so the bad value never reaches rayon.
    monkeypatch.setenv("RAYON_NUM_THREADS", value)
    u_perf, A, b = random_batch(1, 4, 2, 2)
    message = f'environment variable RAYON_NUM_THREADS = "{value}": {reason}'
    with pytest.raises(ValueError, match=message):
        diffcbf.ecbf_qp(u_perf, A, b)
    with pytest.raises(ValueError, match=message):
        diffcbf.ecbf_qp_vjp(u_perf, A, b, np.ones_like(u_perf))
    monkeypatch.setenv("RAYON_NUM_THREADS", "2")
    u, _ = diffcbf.ecbf_qp(u_perf, A, b)
    assert u.shape == u_perf.shape
