"""diffcbf.SafetyFilter: rows and the filtered input by hand, agreement with ecbf_qp on its
own rows, central finite differences of the backward, limits, bad input.

Planar double integrator x = (p, v), circle h = |p - c|^2 / R^2 - 1 (params (cx, cy, R)),
r = 2: h' = 2 (p - c) . v / R^2, h'' = (2 |v|^2 + 2 (p - c) . u) / R^2, so the row is
a = 2 (p - c) / R^2, b = 2 |v|^2 / R^2 + k_1 h' + k_0 (h - margin) with
s^2 + k_1 s + k_0 = (s + p_1)(s + p_2).
"""

import re

import numpy as np
import pytest

import diffcbf

CIRCLE = {"shapes": ["circle"], "params": [[0.0, 0.0, 0.5]], "poles": [[6.0, 3.0]]}
X = [-1.0, 0.0, 2.0, 0.0]


def test_the_row_and_the_filtered_input_by_hand():
    f = diffcbf.SafetyFilter(**CIRCLE, sampled_data=False)
    assert (f.n, f.inputs, f.barriers, f.order) == (4, 2, 1, 2)
    f.check_start(X)
    u, info = f.filter(X, [1.0, 0.0])
    # R^2 = 1/4: h = 3, h' = -16, k = (18, 9): b = 32 - 144 + 54 = -58, a = (-8, 0).
    assert info["A"].tolist() == [[-8.0, 0.0]]
    assert info["b"].tolist() == [-58.0]
    # r = a . u_perf + b = -66, lam = -2 r / |a|^2 = 2.0625, u = u_perf + lam a / 2.
    assert u.tolist() == [-7.25, 0.0]
    assert info["lam"].tolist() == [2.0625]
    assert info["active"].tolist() == [True]
    assert info["infeasible"] is False
    assert info["saturated"].tolist() == [False, False]
    # The margin shifts h: b drops by k_0 margin = 18 * 0.1.
    _, shifted = diffcbf.SafetyFilter(**CIRCLE, sampled_data=False, h_margin=0.1).filter(X, [1.0, 0.0])
    np.testing.assert_allclose(shifted["b"], [-58.0 - 1.8], rtol=1e-15)


@pytest.mark.parametrize("sampled_data", [True, False])
@pytest.mark.parametrize("zeta", [None, 5.0])
def test_the_filter_solves_ecbf_qp_on_its_own_rows(sampled_data, zeta):
    f = diffcbf.SafetyFilter(
        shapes=["circle", "ellipse"],
        params=[[0.0, 0.0, 0.5], [0.3, -0.6, 6.0, 4.0, 0.3]],
        poles=[[6.0, 3.0]],
        sampled_data=sampled_data,
        zeta=zeta,
        h_margin=1e-3,
    )
    for x, u_perf in [(X, [1.0, 0.0]), ([-0.6, -0.2, 1.0, 0.5], [2.0, -1.0]), ([-2.0, 1.0, 0.0, 0.0], [0.0, 0.0])]:
        u, info = f.filter(x, u_perf)
        ref, ref_info = diffcbf.ecbf_qp(np.array([u_perf]), info["A"][None], info["b"][None], zeta)
        assert u.tobytes() == ref[0].tobytes()
        assert info["lam"].tobytes() == ref_info["lam"][0].tobytes()
        assert info["active"].tolist() == ref_info["active"][0].tolist()


def test_limits_clip_and_are_reported():
    f = diffcbf.SafetyFilter(**CIRCLE, u_min=[-1.0, -1.0], u_max=[1.0, 1.0])
    u, info = f.filter([-5.0, 0.0, 0.0, 0.0], [0.0, 3.0])
    assert u.tolist() == [0.0, 1.0]
    assert info["saturated"].tolist() == [False, True]
    # Braking harder than u_min allows: the hard QP is infeasible, the fallback reported,
    # the limit kept.
    u, info = f.filter(X, [1.0, 0.0])
    assert info["infeasible"] is True
    assert u.tolist() == [-1.0, 0.0]
    one_sided = diffcbf.SafetyFilter(**CIRCLE, u_max=[np.inf, 0.5])
    assert one_sided.filter([-5.0, 0.0, 0.0, 0.0], [0.0, 3.0])[0].tolist() == [0.0, 0.5]


def test_backward_matches_central_differences():
    params = [[0.1, -0.05, 0.5]]
    kw = {"shapes": ["circle"], "sampled_data": False, "u_min": [-30.0, -0.5], "u_max": [30.0, 0.5]}
    x, u_perf, u_bar = [-1.0, 0.1, 2.0, 0.3], [1.0, 0.2], np.array([0.7, -1.3])
    poles = [[6.0, 3.0]]
    f = diffcbf.SafetyFilter(params=params, poles=poles, **kw)
    _, info = f.filter(x, u_perf)
    assert info["active"].tolist() == [True] and info["saturated"].tolist() == [False, True]
    g = f.backward(x, u_perf, list(u_bar))

    def value(x=x, u_perf=u_perf, params=params, poles=poles, u_min=kw["u_min"], u_max=kw["u_max"]):
        fk = diffcbf.SafetyFilter(params=params, poles=poles, **{**kw, "u_min": u_min, "u_max": u_max})
        return float(fk.filter(x, u_perf)[0] @ u_bar)

    h = 1e-6

    def fd(name, base, shape=None):
        flat = np.array(base, dtype=float).ravel()
        out = np.zeros_like(flat)
        for i in range(flat.size):
            hi, lo = flat.copy(), flat.copy()
            hi[i] += h
            lo[i] -= h
            shaped = (lambda v: v.reshape(np.shape(base)).tolist())
            out[i] = (value(**{name: shaped(hi)}) - value(**{name: shaped(lo)})) / (2 * h)
        return out.reshape(np.shape(base))

    for name, base, got in [
        ("x", x, g["x"]),
        ("u_perf", u_perf, g["u_perf"]),
        ("poles", poles, g["poles"]),
        ("params", params, np.array(g["params"])),
        ("u_min", kw["u_min"], g["u_min"]),
        ("u_max", kw["u_max"], g["u_max"]),
    ]:
        np.testing.assert_allclose(got, fd(name, base), rtol=1e-6, atol=1e-6, err_msg=name)
    # u_1 sits at u_max_1, so u_bar_1 flows to u_max_1 (less what the row takes).
    assert g["u_max"][1] != 0.0 and g["u_min"][1] == 0.0
    assert np.abs(g["x"]).max() > 1.0 and np.abs(g["poles"]).max() > 0.01


def test_unicycle_and_higher_chains_build():
    uni = diffcbf.SafetyFilter(["circle"], [[0.0, 0.0, 0.3]], [[2.0, 2.0]], system="unicycle", substeps=2)
    assert (uni.n, uni.inputs, uni.order) == (4, 2, 2)
    u, _ = uni.filter([-1.0, 0.0, 0.0, 0.5], [0.5, 0.0])
    assert u.shape == (2,) and np.all(np.isfinite(u))
    quad = diffcbf.SafetyFilter(["ellipse"], [[0.0, 0.0, 6.0, 6.0, 0.3]], [[3.0] * 4], order=4)
    assert (quad.n, quad.order) == (8, 4)
    quad.check_start([-1.0, 0.05] + [0.0] * 6)


def test_the_unicycle_caps_its_poles_at_half_over_dt_by_default():
    # No sampled-data guarantee: poles above ecbf.pole_cap_dt / dt = 0.5 / 0.02 = 25 are
    # refused unless the cap is lifted explicitly; chains need no cap.
    args = (["circle"], [[0.0, 0.0, 0.3]])
    with pytest.raises(ValueError, match=re.escape("exceeds the filter's pole cap 25")):
        diffcbf.SafetyFilter(*args, [[1000.0, 1000.0]], system="unicycle")
    diffcbf.SafetyFilter(*args, [[25.0, 25.0]], system="unicycle")
    diffcbf.SafetyFilter(*args, [[1000.0, 1000.0]], system="unicycle", pole_cap=float("inf"))
    diffcbf.SafetyFilter(*args, [[1000.0, 1000.0]])


def test_one_shape_name_may_be_a_plain_str():
    as_list = diffcbf.SafetyFilter(**CIRCLE)
    as_str = diffcbf.SafetyFilter(**{**CIRCLE, "shapes": "circle"})
    u_list, _ = as_list.filter(X, [1.0, 0.0])
    u_str, _ = as_str.filter(X, [1.0, 0.0])
    assert u_list.tolist() == u_str.tolist()
    # Two barriers, one name for both.
    two = diffcbf.SafetyFilter("circle", [[1.0, 0.0, 0.5], [1.0, 2.0, 0.5]], [[2.0, 2.0]])
    assert two.barriers == 2


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"shapes": ["blob"]}, "shapes[0]: "),
        ({"params": [[0.0, 0.0, -0.5]]}, "params[0] = [0.0, 0.0, -0.5] (circle): "),
        ({"poles": [[6.0]]}, "poles[0] has 1 entries, expected 2 (the relative degree r)"),
        ({"poles": [[6.0, -3.0]]}, "pole"),
        ({"params": []}, "params: give one parameter vector per barrier (got none)"),
        ({"system": "boat"}, 'system = "boat": the built-in systems are "integrator" and "unicycle"'),
        ({"order": 5, "dim": 3, "poles": [[3.0] * 5]}, "order = 5, dim = 3: no integrator chain of order 5 in 3 dimensions"),
        ({"u_min": [1.0, 0.0], "u_max": [0.0, 1.0]}, "limit"),
        ({"u_min": [0.0]}, "u_min has 1 entries, expected 2 (one per input)"),
        ({"zeta": -1.0}, "zeta"),
        ({"dt": 0.0}, "dt"),
        ({"pole_cap": -1.0}, "pole_cap = -1 is invalid: a positive number (1/s), or inf for no cap"),
        ({"pole_cap": float("nan")}, "pole_cap = NaN is invalid"),
        ({"fallback_zeta": 0.0}, "fallback_zeta = 0 is invalid: the slack weight of the infeasibility fallback"),
        ({"shapes": 7}, "shapes = 7: give a shape name (str) or a list of names, one per barrier"),
        ({"system": "unicycle", "order": 3}, 'order = 3 does not apply to system = "unicycle"'),
        ({"system": "unicycle", "dim": 3}, 'dim = 3 does not apply to system = "unicycle"'),
        ({"substeps": 4}, 'substeps = 4 does not apply to system = "integrator"'),
    ],
)
def test_bad_construction_is_a_value_error_naming_the_argument(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        diffcbf.SafetyFilter(**{**CIRCLE, **kwargs})


def test_bad_states_and_starts():
    f = diffcbf.SafetyFilter(**CIRCLE)
    with pytest.raises(ValueError, match="x"):
        f.filter([0.0, 0.0], [1.0, 0.0])
    with pytest.raises(ValueError, match="u_perf"):
        f.filter(X, [1.0])
    # Inside the obstacle, and a pole below its validity bound at a fast approach.
    with pytest.raises(ValueError):
        f.check_start([0.1, 0.0, 0.0, 0.0])
    slow = diffcbf.SafetyFilter(**{**CIRCLE, "poles": [[0.5, 0.5]]})
    with pytest.raises(ValueError, match="bound"):
        slow.check_start(X)
