"""ECBF-QPs small enough to solve by hand: one row, two rows, hard, slack and the fallback.

One row, slack: with r = a . u_perf + b < 0, lam = -r / (|a|^2 / 2 + 1 / (2 zeta)),
u = u_perf + lam a / 2, delta = lam / (2 zeta); hard: lam = -2 r / |a|^2. The gradients
follow from u = u_perf - a r / (|a|^2 + 1/zeta) (hard: without 1/zeta).
"""

import numpy as np
import pytest

import diffcbf

# Several rows go through an active-set method whose factorisations round: a few ulps.
ULPS = {"rtol": 1e-15, "atol": 1e-15}


def one(u_perf, A, b):
    """A batch of one instance."""
    return (
        np.array([u_perf], dtype=np.float64),
        np.array([A], dtype=np.float64),
        np.array([b], dtype=np.float64),
    )


def test_one_row_hard():
    # Keep u_0 >= 0 while u_perf = (-1, 2): the projection (0, 2), lam = -2 r / |a|^2 = 2.
    args = one([-1.0, 2.0], [[1.0, 0.0]], [0.0])
    u, info = diffcbf.ecbf_qp(*args)
    assert u.tolist() == [[0.0, 2.0]]
    assert info["lam"].tolist() == [[2.0]]
    assert info["delta"].tolist() == [[0.0]]
    assert info["active"].tolist() == [[True]]
    assert info["infeasible"].tolist() == [False]
    # d u_0 / d(u_perf, a, b) of u_0 = p_0 - a_0 (a . p + b) / |a|^2 at a = (1, 0).
    du, dA, db = diffcbf.ecbf_qp_vjp(*args, np.array([[1.0, 0.0]]))
    assert du.tolist() == [[0.0, 0.0]]
    assert dA.tolist() == [[[0.0, -2.0]]]
    assert db.tolist() == [[-1.0]]


def test_one_row_slack():
    # zeta = 1: lam = 1 / (1/2 + 1/2) = 1, u = (-1/2, 2), delta = 1/2, a . u + b + delta = 0.
    args = one([-1.0, 2.0], [[1.0, 0.0]], [0.0])
    u, info = diffcbf.ecbf_qp(*args, 1.0)
    assert u.tolist() == [[-0.5, 2.0]]
    assert info["lam"].tolist() == [[1.0]]
    assert info["delta"].tolist() == [[0.5]]
    assert info["active"].tolist() == [[True]]
    assert info["infeasible"].tolist() == [False]
    # u_0 = p_0 - a_0 (a . p + b) / (|a|^2 + 1): d/dp = (1/2, 0), d/da = (1/2, -1), d/db = -1/2.
    du, dA, db = diffcbf.ecbf_qp_vjp(*args, np.array([[1.0, 0.0]]), 1.0)
    assert du.tolist() == [[0.5, 0.0]]
    assert dA.tolist() == [[[0.5, -1.0]]]
    assert db.tolist() == [[-0.5]]
    # u_1 = p_1 - a_1 (a . p + b) / (|a|^2 + 1): d/dp = (0, 1), d/da = (0, 1/2), d/db = 0.
    du, dA, db = diffcbf.ecbf_qp_vjp(*args, np.array([[0.0, 1.0]]), 1.0)
    assert du.tolist() == [[0.0, 1.0]]
    assert dA.tolist() == [[[0.0, 0.5]]]
    assert db.tolist() == [[0.0]]


def test_inactive_row_leaves_u_perf_and_has_no_gradient():
    args = one([3.0, -1.0], [[1.0, 0.0]], [0.0])
    for zeta in (None, 10.0):
        u, info = diffcbf.ecbf_qp(*args, zeta)
        assert u.tolist() == [[3.0, -1.0]]
        assert info["lam"].tolist() == [[0.0]]
        assert info["active"].tolist() == [[False]]
        du, dA, db = diffcbf.ecbf_qp_vjp(*args, np.array([[2.0, -3.0]]), zeta)
        assert du.tolist() == [[2.0, -3.0]]
        assert np.all(dA == 0.0) and np.all(db == 0.0)


def test_two_orthogonal_rows():
    # u_0 >= 1 and u_1 >= 1 from u_perf = 0.
    args = one([0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]], [-1.0, -1.0])
    u, info = diffcbf.ecbf_qp(*args)
    np.testing.assert_allclose(u, [[1.0, 1.0]], **ULPS)
    np.testing.assert_allclose(info["lam"], [[2.0, 2.0]], **ULPS)
    assert info["active"].tolist() == [[True, True]]
    # Both rows active: u = -b does not depend on u_perf; d u_0 / d b_0 = -1 and
    # d u_0 / d A_00 = -u_0 (from A u = -b).
    du, dA, db = diffcbf.ecbf_qp_vjp(*args, np.array([[1.0, 0.0]]))
    np.testing.assert_allclose(du, [[0.0, 0.0]], **ULPS)
    np.testing.assert_allclose(db, [[-1.0, 0.0]], **ULPS)
    np.testing.assert_allclose(dA, [[[-1.0, -1.0], [0.0, 0.0]]], **ULPS)
    # Slack, zeta = 1: the rows decouple, each lam = -r / (1/2 + 1/2) = 1.
    u, info = diffcbf.ecbf_qp(*args, 1.0)
    np.testing.assert_allclose(u, [[0.5, 0.5]], **ULPS)
    np.testing.assert_allclose(info["lam"], [[1.0, 1.0]], **ULPS)
    np.testing.assert_allclose(info["delta"], [[0.5, 0.5]], **ULPS)


def test_two_rows_one_inactive():
    # u_perf = (0, 3) already satisfies u_1 >= 1: only row 0 binds.
    args = one([0.0, 3.0], [[1.0, 0.0], [0.0, 1.0]], [-1.0, -1.0])
    u, info = diffcbf.ecbf_qp(*args)
    np.testing.assert_allclose(u, [[1.0, 3.0]], **ULPS)
    np.testing.assert_allclose(info["lam"], [[2.0, 0.0]], **ULPS)
    assert info["active"].tolist() == [[True, False]]


def test_two_coupled_rows_meet_at_a_vertex():
    # u_0 + u_1 >= 2 and u_0 - u_1 >= 0 from u_perf = (0, 1): the vertex (1, 1), where
    # u - u_perf = (1, 0) = A^T lam / 2 gives lam = (1, 1).
    args = one([0.0, 1.0], [[1.0, 1.0], [1.0, -1.0]], [-2.0, 0.0])
    u, info = diffcbf.ecbf_qp(*args)
    np.testing.assert_allclose(u, [[1.0, 1.0]], **ULPS)
    np.testing.assert_allclose(info["lam"], [[1.0, 1.0]], **ULPS)
    assert info["active"].tolist() == [[True, True]]
    # At the vertex A u = -b: u_0 = -(b_0 + b_1) / 2, so d u_0 / d b = (-1/2, -1/2), and
    # d u = -A^{-1} (dA u) gives d u_0 / d A_jk = -(A^{-1})_0j u_k = -u_k / 2.
    du, dA, db = diffcbf.ecbf_qp_vjp(*args, np.array([[1.0, 0.0]]))
    np.testing.assert_allclose(du, [[0.0, 0.0]], **ULPS)
    np.testing.assert_allclose(db, [[-0.5, -0.5]], **ULPS)
    np.testing.assert_allclose(dA, [[[-0.5, -0.5], [-0.5, -0.5]]], **ULPS)


@pytest.mark.parametrize("fallback_zeta, lam", [(None, 2000.0), (4.0, 8.0)])
def test_infeasible_hard_row_falls_back_to_the_slack_qp(fallback_zeta, lam):
    # 0 . u - 1 >= 0 has no solution; the slack QP gives lam = 1 / (1 / (2 zeta)) = 2 zeta,
    # delta = 1, u = u_perf.
    args = one([0.5, -0.25], [[0.0, 0.0]], [-1.0])
    kwargs = {} if fallback_zeta is None else {"fallback_zeta": fallback_zeta}
    u, info = diffcbf.ecbf_qp(*args, **kwargs)
    assert info["infeasible"].tolist() == [True]
    assert info["fallback_zeta"] == (fallback_zeta or diffcbf.FALLBACK_ZETA)
    assert u.tolist() == [[0.5, -0.25]]
    assert info["lam"].tolist() == [[lam]]
    assert info["delta"].tolist() == [[1.0]]
    # The fallback's u does not depend on b (the slack absorbs it); d u / d u_perf = I.
    du, dA, db = diffcbf.ecbf_qp_vjp(*args, np.array([[1.0, 2.0]]), **kwargs)
    assert du.tolist() == [[1.0, 2.0]]
    assert db.tolist() == [[0.0]]


def test_fallback_only_for_the_infeasible_instances():
    u_perf = np.array([[-1.0, 2.0], [0.5, -0.25]])
    A = np.array([[[1.0, 0.0]], [[0.0, 0.0]]])
    b = np.array([[0.0], [-1.0]])
    u, info = diffcbf.ecbf_qp(u_perf, A, b)
    assert info["infeasible"].tolist() == [False, True]
    assert u.tolist() == [[0.0, 2.0], [0.5, -0.25]]
    assert info["delta"].tolist() == [[0.0], [1.0]]


def test_default_fallback_zeta_is_the_documented_one():
    assert diffcbf.FALLBACK_ZETA == 1000.0
    assert "fallback_zeta=1000.0" in diffcbf.ecbf_qp.__text_signature__
    assert "fallback_zeta=1000.0" in diffcbf.ecbf_qp_vjp.__text_signature__
