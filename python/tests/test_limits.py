"""Box limits u_min <= u <= u_max of ecbf_qp and ecbf_qp_vjp: closed forms with a binding
limit, the KKT conditions with limit multipliers, central finite differences of every
gradient including du_min and du_max, and bad limits.

With limits the stationarity condition is u = u_perf + (A^T lam + mu_lower - mu_upper) / 2,
mu_lower, mu_upper >= 0, mu_lower_k > 0 only where u_k = u_min_k, mu_upper_k > 0 only where
u_k = u_max_k. The limits are hard in every mode (the slack never softens them).
"""

import re

import numpy as np
import pytest

import diffcbf
from helpers import random_batch

INF = np.inf


def one(u_perf, A, b):
    return np.array([u_perf], float), np.array([A], float), np.array([b], float)


def test_row_and_upper_limit_both_bind():
    # u_0 >= 1 (a = (1, 0), b = -1) with |u| <= 2 from u_perf = (0, 3): the row lifts u_0 to
    # 1 (lam = 2), the limit clips u_1 to 2 (mu_upper_1 = 2 (3 - 2) = 2).
    args = one([0.0, 3.0], [[1.0, 0.0]], [-1.0])
    lim = {"u_min": np.array([-2.0, -2.0]), "u_max": np.array([2.0, 2.0])}
    u, info = diffcbf.ecbf_qp(*args, **lim)
    assert u.tolist() == [[1.0, 2.0]]
    assert info["lam"].tolist() == [[2.0]]
    assert info["mu_upper"].tolist() == [[0.0, 2.0]]
    assert info["mu_lower"].tolist() == [[0.0, 0.0]]
    assert info["active_upper"].tolist() == [[False, True]]
    assert info["active_lower"].tolist() == [[False, False]]
    assert info["active"].tolist() == [[True]]
    # l = u_0 + u_1 = -b + u_max_1: dl/db = -1, dl/du_max = (0, 1), nothing through u_perf.
    du, dA, db, du_min, du_max = diffcbf.ecbf_qp_vjp(*args, np.ones((1, 2)), **lim)
    assert du.tolist() == [[0.0, 0.0]]
    assert db.tolist() == [[-1.0]]
    assert du_max.tolist() == [0.0, 1.0]
    assert du_min.tolist() == [0.0, 0.0]
    # u_0 = -(b + a_1 u_1) / a_0 with u_1 = u_max_1: d u_0 / d a = -(u_0, u_1) / a_0.
    assert dA.tolist() == [[[-1.0, -2.0]]]


def test_limit_pins_one_coordinate_and_the_row_pushes_the_other():
    # u_0 + u_1 >= 3 from 0 with u_0 <= 1: lam / 2 = 2 on the free coordinate, u = (1, 2),
    # mu_upper_0 = lam - 2 u_0 = 2.
    args = one([0.0, 0.0], [[1.0, 1.0]], [-3.0])
    lim = {"u_max": np.array([[1.0, INF]])}
    u, info = diffcbf.ecbf_qp(*args, **lim)
    assert u.tolist() == [[1.0, 2.0]]
    assert info["lam"].tolist() == [[4.0]]
    assert info["mu_upper"].tolist() == [[2.0, 0.0]]
    assert info["active_upper"].tolist() == [[True, False]]
    # u_1 = (-b - a_0 u_max_0) / a_1: d/db = -1, d/du_max_0 = -1, d/da = (-u_max_0, -u_1).
    du, dA, db, du_min, du_max = diffcbf.ecbf_qp_vjp(*args, np.array([[0.0, 1.0]]), **lim)
    assert du_min is None
    assert du_max.shape == (1, 2)
    np.testing.assert_allclose(du_max, [[-1.0, 0.0]], rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(db, [[-1.0]], rtol=1e-15)
    np.testing.assert_allclose(dA, [[[-1.0, -2.0]]], rtol=1e-15)
    np.testing.assert_allclose(du, [[0.0, 0.0]], atol=1e-15)


def test_slack_never_softens_a_limit():
    # u_0 >= 3 with u_0 <= 1 and zeta = 1: the slack takes delta = 2 (lam = 2 zeta delta = 4),
    # u_0 stays at its limit (mu_upper_0 = lam - 2 = 2).
    args = one([0.0, 0.0], [[1.0, 0.0]], [-3.0])
    u, info = diffcbf.ecbf_qp(*args, 1.0, u_max=np.array([1.0, INF]))
    assert u.tolist() == [[1.0, 0.0]]
    assert info["delta"].tolist() == [[2.0]]
    assert info["lam"].tolist() == [[4.0]]
    assert info["mu_upper"].tolist() == [[2.0, 0.0]]
    assert info["infeasible"].tolist() == [False]


def test_a_hard_qp_made_infeasible_by_a_limit_falls_back_with_the_limit_kept():
    # The same with the hard QP: infeasible, so the slack QP with fallback_zeta = 4 gives
    # delta = 2, lam = 16, mu_upper_0 = 14.
    args = one([0.0, 0.0], [[1.0, 0.0]], [-3.0])
    u, info = diffcbf.ecbf_qp(*args, fallback_zeta=4.0, u_max=np.array([1.0, INF]))
    assert info["infeasible"].tolist() == [True]
    assert u.tolist() == [[1.0, 0.0]]
    assert info["delta"].tolist() == [[2.0]]
    assert info["lam"].tolist() == [[16.0]]
    assert info["mu_upper"].tolist() == [[14.0, 0.0]]


def test_equal_limits_fix_the_coordinate():
    args = one([5.0, -1.0], [[0.0, 1.0]], [0.0])
    u, info = diffcbf.ecbf_qp(*args, u_min=np.array([0.5, -INF]), u_max=np.array([0.5, INF]))
    assert u.tolist() == [[0.5, 0.0]]
    assert info["active_upper"].tolist() == [[True, False]]
    assert info["mu_upper"].tolist() == [[9.0, 0.0]]


def test_infinite_limits_change_nothing_and_shared_equals_per_instance():
    u_perf, A, b = random_batch(3, 200, 3, 2)
    for zeta in (None, 10.0):
        free, info_free = diffcbf.ecbf_qp(u_perf, A, b, zeta)
        u, info = diffcbf.ecbf_qp(u_perf, A, b, zeta, u_min=np.full(2, -INF), u_max=np.full((200, 2), INF))
        np.testing.assert_allclose(u, free, rtol=1e-12, atol=1e-12)
        assert np.array_equal(info["active"], info_free["active"])
        assert not info["active_lower"].any() and not info["active_upper"].any()
        assert np.all(info["mu_lower"] == 0.0) and np.all(info["mu_upper"] == 0.0)
        lo, hi = np.array([-0.5, -1.0]), np.array([1.0, 0.25])
        shared = diffcbf.ecbf_qp(u_perf, A, b, zeta, u_min=lo, u_max=hi)
        per = diffcbf.ecbf_qp(u_perf, A, b, zeta, u_min=np.tile(lo, (200, 1)), u_max=np.tile(hi, (200, 1)))
        assert shared[0].tobytes() == per[0].tobytes()
        assert shared[1]["active_upper"].any() and shared[1]["active_lower"].any()
        # The gradient of a shared limit is the sum of the per-instance gradients.
        u_bar = np.random.default_rng(4).standard_normal((200, 2))
        g_shared = diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, zeta, u_min=lo, u_max=hi)
        g_per = diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, zeta, u_min=np.tile(lo, (200, 1)), u_max=np.tile(hi, (200, 1)))
        for gs, gp in zip(g_shared[:3], g_per[:3]):
            assert gs.tobytes() == gp.tobytes()
        np.testing.assert_allclose(g_shared[3], g_per[3].sum(axis=0), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(g_shared[4], g_per[4].sum(axis=0), rtol=1e-12, atol=1e-12)
        assert np.abs(g_shared[4]).max() > 0.0


def limited_batch(seed, n, m, d, scale=1.0):
    """A random batch with limits that bind in many instances (and rows that bind too)."""
    u_perf, A, b = random_batch(seed, n, m, d, scale)
    rng = np.random.default_rng(seed + 1)
    u_min = -scale * (0.2 + 2.0 * rng.random((n, d)))
    u_max = scale * (0.2 + 2.0 * rng.random((n, d)))
    u_min[rng.random((n, d)) < 0.2] = -INF
    u_max[rng.random((n, d)) < 0.2] = INF
    return u_perf, A, b, u_min, u_max


@pytest.mark.parametrize("m, d", [(1, 1), (1, 2), (2, 2), (3, 3), (8, 4)])
@pytest.mark.parametrize("zeta", [None, 1e3, 0.3])
@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_kkt_conditions_with_limits(m, d, zeta, scale):
    u_perf, A, b, lo, hi = limited_batch(7 * m + d, 300, m, d, scale)
    u, info = diffcbf.ecbf_qp(u_perf, A, b, zeta, u_min=lo, u_max=hi)
    lam, delta, mu_l, mu_u = info["lam"], info["delta"], info["mu_lower"], info["mu_upper"]
    tiny = np.finfo(float).tiny
    size = np.abs(u) + np.abs(u_perf) + 0.5 * np.einsum("imk,im->ik", np.abs(A), lam) + mu_l + mu_u
    stationarity = u - u_perf - 0.5 * (np.einsum("imk,im->ik", A, lam) + mu_l - mu_u)
    assert np.abs(stationarity / (size + tiny)).max() <= 1e-9
    # Limits and rows hold to rounding.
    scale_u = np.abs(u) + np.abs(u_perf) + tiny
    assert np.all(u - lo >= -1e-12 * scale_u) and np.all(hi - u >= -1e-12 * scale_u)
    row = np.einsum("imk,ik->im", A, u) + b + delta
    row_size = np.einsum("imk,ik->im", np.abs(A), np.abs(u)) + np.abs(b) + delta
    assert np.all(row >= -1e-9 * row_size)
    assert np.all(lam >= 0.0) and np.all(mu_l >= 0.0) and np.all(mu_u >= 0.0)
    # Complementarity: a positive multiplier only where its limit or row holds with equality.
    at_lo = np.abs(u - lo) <= 1e-12 * scale_u
    at_hi = np.abs(hi - u) <= 1e-12 * scale_u
    assert np.all(at_lo[mu_l > 0.0]) and np.all(at_hi[mu_u > 0.0])
    assert np.all(np.abs(row[lam > 0.0]) <= 1e-9 * row_size[lam > 0.0])
    assert np.all(at_lo[info["active_lower"]]) and np.all(at_hi[info["active_upper"]])
    assert (info["active_lower"] | info["active_upper"]).any()
    assert info["active"].any()


H = 1e-5


def fd_gradients(args, u_bar, zeta, kw):
    """Central differences of sum(u_bar * u) in every argument (all (B, ...) arrays), and a
    mask of the instances whose active rows and limits do not change within the step."""

    def solve(a):
        u, info = diffcbf.ecbf_qp(a[0], a[1], a[2], zeta, u_min=a[3], u_max=a[4], **kw)
        key = np.concatenate([info["active"], info["active_lower"], info["active_upper"], info["infeasible"][:, None]], axis=1)
        return np.einsum("ik,ik->i", u, u_bar), key

    _, base = solve(args)
    stable = np.ones(len(u_bar), dtype=bool)
    grads = []
    for which, x in enumerate(args):
        g = np.zeros_like(x)
        for idx in np.ndindex(x.shape[1:]):
            values = []
            for sign in (1.0, -1.0):
                step = np.zeros_like(x)
                # Infinite limits stay infinite (inf + h = inf): their gradient is zero.
                step[(slice(None),) + idx] = sign * H
                moved = list(args)
                moved[which] = x + step
                value, key = solve(moved)
                values.append(value)
                stable &= (key == base).all(axis=1)
            g[(slice(None),) + idx] = (values[0] - values[1]) / (2.0 * H)
        grads.append(np.nan_to_num(g, nan=0.0))
    return grads, stable


@pytest.mark.parametrize("m, d", [(1, 2), (2, 2), (3, 3), (4, 2)])
@pytest.mark.parametrize("zeta", [None, 1e3, 0.5])
def test_vjp_with_limits_matches_central_differences(m, d, zeta):
    args = limited_batch(13 * m + d, 100, m, d)
    u_bar = np.random.default_rng(m + d).standard_normal((100, d))
    kw = {"fallback_zeta": 20.0}
    grads = diffcbf.ecbf_qp_vjp(*args[:3], u_bar, zeta, u_min=args[3], u_max=args[4], **kw)
    assert len(grads) == 5
    fd, stable = fd_gradients(args, u_bar, zeta, kw)
    assert stable.mean() > 0.8
    _, info = diffcbf.ecbf_qp(*args[:3], zeta, u_min=args[3], u_max=args[4], **kw)
    assert (info["active_upper"] | info["active_lower"])[stable].any()
    for name, g, f in zip(("du_perf", "dA", "db", "du_min", "du_max"), grads, fd):
        assert g.shape == f.shape, name
        err = (np.abs(g - f) / (1.0 + np.abs(f)))[stable].max()
        assert err <= 5e-6, (name, err)
    # The limit gradients are not trivially zero where limits bind.
    assert np.abs(grads[3][stable]).max() > 0.1 and np.abs(grads[4][stable]).max() > 0.1


def good(n=3, d=2):
    return np.zeros((n, d)), np.ones((n, 1, d)), np.zeros((n, 1)), np.ones((n, d))


both = pytest.mark.parametrize("fn", [diffcbf.ecbf_qp, diffcbf.ecbf_qp_vjp], ids=["fwd", "vjp"])


def call(fn, **limits):
    u_perf, A, b, u_bar = good()
    if fn is diffcbf.ecbf_qp:
        return fn(u_perf, A, b, **limits)
    return fn(u_perf, A, b, u_bar, **limits)


@both
@pytest.mark.parametrize(
    "limits, message",
    [
        ({"u_min": np.array([1.0, 0.0]), "u_max": np.array([0.5, 1.0])},
         "u_min[0] = 1 > u_max[0] = 0.5: every lower limit must be at most its upper limit"),
        ({"u_min": np.array([[0.0, 0.0], [0.0, 2.0], [0.0, 0.0]]), "u_max": np.array([1.0, 1.0])},
         "u_min[1, 1] = 2 > u_max[1] = 1: every lower limit must be at most its upper limit"),
        ({"u_min": np.array([0.0, np.nan])}, "u_min[1] is NaN: NaN"),
        ({"u_max": np.array([[0.0, 1.0], [0.0, 1.0], [np.nan, 1.0]])}, "u_max[2, 0] is NaN: NaN"),
        ({"u_min": np.array([0.0, INF])}, "u_min[1] = inf is invalid: a lower limit must be below +inf"),
        ({"u_max": np.array([-INF, 0.0])}, "u_max[0] = -inf is invalid: an upper limit must be above -inf"),
        ({"u_min": np.zeros(3)}, "u_min has shape (3,), expected (d,) = (2,) from u_perf"),
        ({"u_max": np.zeros((2, 2))}, "u_max has shape (2, 2), expected (B, d) = (3, 2) from u_perf"),
        ({"u_max": np.zeros((3, 2, 1))}, "u_max must have shape (d,) = (2,) or (B, d) = (3, 2), got 3 axes"),
        ({"u_min": np.zeros(2, dtype=np.float32)}, "u_min must have dtype float64, got float32"),
    ],
)
def test_bad_limits_name_the_argument_and_the_entry(fn, limits, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        call(fn, **limits)


@both
def test_limits_of_the_wrong_type(fn):
    with pytest.raises(TypeError, match="u_max must be a numpy.ndarray of float64 with shape .*, got list"):
        call(fn, u_max=[1.0, 1.0])


def test_without_limits_the_vjp_is_the_three_tuple():
    assert len(diffcbf.ecbf_qp_vjp(*good())) == 3
    assert len(diffcbf.ecbf_qp_vjp(*good(), u_min=None, u_max=None)) == 3
