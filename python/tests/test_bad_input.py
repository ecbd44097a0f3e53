"""Bad input raises ValueError (TypeError for a non-array or non-number) whose message names
the argument and the value; nothing crashes, nothing returns NaN."""

import re

import numpy as np
import pytest

import diffcbf


def good(n=3, m=2, d=2):
    u_perf = np.zeros((n, d))
    A = np.ones((n, m, d))
    b = np.zeros((n, m))
    u_bar = np.ones((n, d))
    return u_perf, A, b, u_bar


def call(fn, u_perf, A, b, u_bar, **kwargs):
    if fn is diffcbf.ecbf_qp:
        return fn(u_perf, A, b, **kwargs)
    return fn(u_perf, A, b, u_bar, **kwargs)


both = pytest.mark.parametrize("fn", [diffcbf.ecbf_qp, diffcbf.ecbf_qp_vjp], ids=["fwd", "vjp"])


def replaced(name, value):
    args = dict(zip(["u_perf", "A", "b", "u_bar"], good()))
    args[name] = value
    return args


@both
@pytest.mark.parametrize(
    "name, value, message",
    [
        ("u_perf", np.zeros((3, 2), dtype=np.float32), "u_perf must have dtype float64, got float32"),
        ("A", np.ones((3, 2, 2), dtype=np.int64), "A must have dtype float64, got int64"),
        ("b", np.zeros((3, 2), dtype=np.complex128), "b must have dtype float64, got complex128"),
        ("u_perf", np.zeros(3), "u_perf must have shape (B, d) (2 axes), got shape (3,)"),
        ("A", np.ones((3, 2)), "A must have shape (B, m, d) (3 axes), got shape (3, 2)"),
        ("A", np.ones((4, 2, 2)), "A has shape (4, 2, 2), expected (B, m, d) = (3, 2, 2) from u_perf"),
        ("A", np.ones((3, 2, 3)), "A has shape (3, 2, 3), expected (B, m, d) = (3, 2, 2) from u_perf"),
        ("b", np.zeros((3, 3)), "b has shape (3, 3), expected (B, m) = (3, 2) from u_perf and A"),
        ("b", np.zeros((2, 2)), "b has shape (2, 2), expected (B, m) = (3, 2) from u_perf and A"),
        ("b", np.zeros((3, 2, 1)), "b must have shape (B, m) (2 axes), got shape (3, 2, 1)"),
    ],
)
def test_dtype_and_shape(fn, name, value, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        call(fn, **replaced(name, value))


@pytest.mark.parametrize(
    "value, message",
    [
        (np.zeros((2, 2)), "u_bar has shape (2, 2), expected (B, d) = (3, 2) from u_perf"),
        (np.zeros((3, 3)), "u_bar has shape (3, 3), expected (B, d) = (3, 2) from u_perf"),
        (np.zeros((3, 2), dtype=np.float32), "u_bar must have dtype float64, got float32"),
        (np.zeros(6), "u_bar must have shape (B, d) (2 axes), got shape (6,)"),
    ],
)
def test_u_bar(value, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        call(diffcbf.ecbf_qp_vjp, **replaced("u_bar", value))


@pytest.mark.parametrize("bad, shown", [(np.nan, "NaN"), (np.inf, "inf"), (-np.inf, "-inf")])
@pytest.mark.parametrize(
    "fn, name, index",
    [
        (fn, name, index)
        for fn in (diffcbf.ecbf_qp, diffcbf.ecbf_qp_vjp)
        for name, index in [("u_perf", (2, 1)), ("A", (1, 0, 1)), ("b", (2, 1)), ("u_bar", (0, 0))]
        if fn is diffcbf.ecbf_qp_vjp or name != "u_bar"
    ],
)
def test_non_finite_entries_are_named_by_index(fn, name, index, bad, shown):
    args = replaced(name, good()[["u_perf", "A", "b", "u_bar"].index(name)].copy())
    args[name][index] = bad
    message = f"{name}[{', '.join(map(str, index))}] is not finite: {shown}"
    with pytest.raises(ValueError, match=re.escape(message)):
        call(fn, **args)


@both
def test_first_non_finite_entry_in_c_order_is_named(fn):
    args = replaced("A", np.ones((3, 2, 2)))
    args["A"][2, 0, 0] = np.nan
    args["A"][0, 1, 1] = np.inf
    with pytest.raises(ValueError, match=re.escape("A[0, 1, 1] is not finite: inf")):
        call(fn, **args)


@both
def test_empty_batch(fn):
    u_perf, A, b, u_bar = good(n=0)
    with pytest.raises(ValueError, match=re.escape("u_perf has shape (0, 2): the batch is empty (B = 0)")):
        call(fn, u_perf, A, b, u_bar)


@both
def test_no_rows(fn):
    u_perf, A, b, u_bar = good(m=0)
    with pytest.raises(ValueError, match=re.escape("A has shape (3, 0, 2): there are no constraint rows (m = 0)")):
        call(fn, u_perf, A, b, u_bar)


@both
def test_no_inputs(fn):
    u_perf, A, b, u_bar = good(d=0)
    with pytest.raises(ValueError, match=re.escape("u_perf has shape (3, 0): the input has no components (d = 0)")):
        call(fn, u_perf, A, b, u_bar)


@both
@pytest.mark.parametrize("m, d, what", [(33, 2, "m_max = 33 is invalid"), (1, 5, "d = 5 is invalid")])
def test_sizes_beyond_the_solver_name_a_and_the_rust_message(fn, m, d, what):
    with pytest.raises(ValueError, match=r"A has shape \(3, %d, %d\), which the solver does not support: %s" % (m, d, what)):
        call(fn, *good(m=m, d=d))


@both
@pytest.mark.parametrize("keyword", ["zeta", "fallback_zeta"])
@pytest.mark.parametrize(
    "value, shown",
    [(0.0, "0"), (-0.0, "-0"), (-1.0, "-1"), (np.nan, "NaN"), (np.inf, "inf"), (-np.inf, "-inf")],
)
def test_non_positive_or_non_finite_slack_weight(fn, keyword, value, shown):
    message = f"{keyword} = {shown} is invalid: the slack weight must be finite and positive"
    with pytest.raises(ValueError, match=re.escape(message)):
        call(fn, *good(), **{keyword: value})


@both
@pytest.mark.parametrize("keyword", ["zeta", "fallback_zeta"])
def test_slack_weight_of_the_wrong_type(fn, keyword):
    with pytest.raises(TypeError, match=f"{keyword} must be a float, got str"):
        call(fn, *good(), **{keyword: "1e3"})


@both
@pytest.mark.parametrize("name", ["u_perf", "A", "b"])
def test_not_an_array(fn, name):
    value = good()[["u_perf", "A", "b"].index(name)].tolist()
    with pytest.raises(TypeError, match=f"{name} must be a numpy.ndarray of float64 with shape .*, got list"):
        call(fn, **replaced(name, value))


def test_a_solver_failure_names_the_instance_and_keeps_the_rust_message():
    # Finite inputs whose solution overflows: u_0 >= 1e160 / 1e-160 = 1e320 in instance 1.
    u_perf, A, b, _ = good(n=3, m=2)
    A[:] = [[1.0, 0.0], [0.0, 1.0]]
    A[1] = [[1e-160, 0.0], [0.0, 1e-160]]
    b[:] = 1.0
    b[1] = [-1e160, -1.0]
    message = "instance 1: numerical failure: the ECBF-QP solution overflowed"
    with pytest.raises(ValueError, match=re.escape("ecbf_qp: " + message)):
        diffcbf.ecbf_qp(u_perf, A, b)
    with pytest.raises(ValueError, match=re.escape("ecbf_qp_vjp: " + message)):
        diffcbf.ecbf_qp_vjp(u_perf, A, b, np.ones((3, 2)))


@pytest.mark.parametrize("zeta", [None, 1e3])
@pytest.mark.parametrize("fn", [diffcbf.ecbf_qp, diffcbf.ecbf_qp_vjp], ids=["fwd", "vjp"])
def test_a_row_value_that_overflows_is_refused_not_ignored(fn, zeta):
    # Reproducer: a . u_perf + b = -1e308 - 1e308 overflows to -inf, and the one-row closed
    # form returned u = u_perf (violating the row by 1e308) with lam = 0 and no error.
    u_perf = np.array([[0.5, 0.0], [-1e308, 0.0]])
    A = np.array([[[1.0, 0.0]], [[1.0, 0.0]]])
    b = np.array([[0.0], [-1e308]])
    message = "instance 1: row 0: A[1, 0] . u_perf[1] + b[1, 0] overflows f64 (|b| = 1e308"
    with pytest.raises(ValueError, match=re.escape(message)):
        call(fn, u_perf, A, b, np.ones((2, 2)), zeta=zeta)
    # Rows that fit are solved: the same row one power of ten smaller binds exactly.
    u, info = diffcbf.ecbf_qp(u_perf / 10, A, b / 10)
    assert u.tolist() == [[0.05, 0.0], [1e307, 0.0]]
    assert info["active"].tolist() == [[False], [True]]
