"""ecbf_qp_vjp against central finite differences of sum(u_bar * u) on random batches.

Instances are independent, so one perturbed coordinate (j, k) of every instance at once
gives every instance's difference quotient from two batch solves. Instances whose active
set changes within the step (the function has a kink there) are excluded, and must be rare.
The step 1e-5 balances truncation against the solver's rounding, which the slack QP with
zeta = 1e3 and more active rows than inputs amplifies (its dual matrix has condition
number ~1e5): the tolerance is 5e-6 relative to 1 + |gradient|, per entry.
"""

import numpy as np
import pytest

import diffcbf
from helpers import random_batch

H = 1e-5


def per_instance(u, u_bar):
    return np.einsum("ik,ik->i", u, u_bar)


def central_differences(u_perf, A, b, u_bar, zeta, kw):
    """FD gradients of every instance and a mask of the instances with a stable active set."""
    base = diffcbf.ecbf_qp(u_perf, A, b, zeta, **kw)[1]
    stable = np.ones(len(u_perf), dtype=bool)
    grads = []
    for x in (u_perf, A, b):
        g = np.zeros_like(x)
        for idx in np.ndindex(x.shape[1:]):
            step = np.zeros_like(x)
            step[(slice(None),) + idx] = H
            values = []
            for sign in (1.0, -1.0):
                args = [u_perf, A, b]
                args[[u_perf is x, A is x, b is x].index(True)] = x + sign * step
                u, info = diffcbf.ecbf_qp(*args, zeta, **kw)
                values.append(per_instance(u, u_bar))
                stable &= (info["active"] == base["active"]).all(axis=1)
                stable &= info["infeasible"] == base["infeasible"]
            g[(slice(None),) + idx] = (values[0] - values[1]) / (2.0 * H)
        grads.append(g)
    return grads, stable


@pytest.mark.parametrize("m, d", [(1, 2), (2, 2), (3, 2), (4, 3), (8, 4)])
@pytest.mark.parametrize("zeta", [None, 1e3, 0.5])
def test_vjp_matches_central_differences(m, d, zeta):
    u_perf, A, b = random_batch(10 * m + d, 100, m, d)
    u_bar = np.random.default_rng(m * d).standard_normal((100, d))
    kw = {"fallback_zeta": 20.0}
    grads = diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, zeta, **kw)
    fd, stable = central_differences(u_perf, A, b, u_bar, zeta, kw)
    assert stable.mean() > 0.9
    _, info = diffcbf.ecbf_qp(u_perf, A, b, zeta, **kw)
    # Every test covers instances with active rows, and the hard QPs with m >= 3 also cover
    # the fallback of infeasible instances.
    assert info["active"][stable].any()
    if zeta is None and m >= 3:
        assert info["infeasible"][stable].any()
    for name, g, f in zip(("du_perf", "dA", "db"), grads, fd):
        assert g.shape == f.shape
        err = (np.abs(g - f) / (1.0 + np.abs(f)))[stable].max()
        assert err <= 5e-6, (name, err)


def test_vjp_is_linear_in_u_bar():
    u_perf, A, b = random_batch(11, 60, 3, 2)
    rng = np.random.default_rng(12)
    x, y = rng.standard_normal((2, 60, 2))
    gx = diffcbf.ecbf_qp_vjp(u_perf, A, b, x, 2.0)
    gy = diffcbf.ecbf_qp_vjp(u_perf, A, b, y, 2.0)
    gxy = diffcbf.ecbf_qp_vjp(u_perf, A, b, 2.0 * x - y, 2.0)
    for a, c, s in zip(gx, gy, gxy):
        np.testing.assert_allclose(s, 2.0 * a - c, rtol=1e-12, atol=1e-12)
