"""The KKT conditions hold on random batches, for every mode and size, over extreme scales;
and the memory layout of an input never changes a result."""

import numpy as np
import pytest

import diffcbf
from helpers import active_set_is_the_combined_test, kkt_residuals, random_batch

SIZES = [(1, 1), (1, 2), (2, 2), (3, 2), (4, 3), (8, 4), (8, 1)]


@pytest.mark.parametrize("m, d", SIZES)
@pytest.mark.parametrize("zeta", [None, 1e3, 0.3])
@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_kkt_conditions(m, d, zeta, scale):
    u_perf, A, b = random_batch(100 * m + d, 300, m, d, scale)
    u, info = diffcbf.ecbf_qp(u_perf, A, b, zeta)
    assert u.shape == (300, d) and u.dtype == np.float64
    for key, shape in [("lam", (300, m)), ("delta", (300, m)), ("active", (300, m))]:
        assert info[key].shape == shape
    assert info["active"].dtype == np.bool_ and info["infeasible"].dtype == np.bool_
    for name, res in kkt_residuals(u_perf, A, b, u, info, zeta).items():
        assert np.all(np.isfinite(res)), name
        assert np.abs(res).max() <= 1e-9, (name, np.abs(res).max())
    assert np.all(info["lam"] >= 0.0) and np.all(info["delta"] >= 0.0)
    # The active set is the combined test lam_j M_j - row_j > 1e-9 rho_j of the solver, with
    # M_j = |a_j|^2 / 2 + 1 / (2 zeta) (no zeta term for the hard QP; the fallback's zeta
    # for its instances) and the row's magnitude
    # rho_j = |b_j| + delta_j + sum_k |A_jk| (|u_k| + |u_perf_k|) + lam_j M_j (up to
    # rounding at the threshold).
    assert active_set_is_the_combined_test(u_perf, A, b, u, info, zeta)
    if zeta is not None or m == 1:
        # A slack QP is always feasible, one random hard row unless a = 0.
        assert not info["infeasible"].any()


def test_hard_batches_with_infeasible_instances_satisfy_the_fallback_kkt():
    # Rows 0 and 1 contradict each other in every other instance.
    u_perf, A, b = random_batch(7, 200, 3, 2)
    A[::2, 1] = -A[::2, 0]
    b[::2, 0] = -np.abs(b[::2, 0]) - 0.1
    b[::2, 1] = b[::2, 0]
    u, info = diffcbf.ecbf_qp(u_perf, A, b, fallback_zeta=50.0)
    assert info["infeasible"][::2].all()
    assert info["fallback_zeta"] == 50.0
    for name, res in kkt_residuals(u_perf, A, b, u, info, None).items():
        assert np.abs(res).max() <= 1e-9, name
    assert np.all(info["delta"][info["infeasible"]].max(axis=1) > 0.0)
    assert np.all(info["delta"][~info["infeasible"]] == 0.0)


def bits(x):
    return np.ascontiguousarray(x).view(np.uint64)


@pytest.mark.parametrize("zeta", [None, 2.0])
def test_every_memory_layout_gives_the_same_bits(zeta):
    u_perf, A, b = random_batch(3, 50, 3, 2)
    u_bar = np.random.default_rng(4).standard_normal((50, 2))
    reference = diffcbf.ecbf_qp(u_perf, A, b, zeta)
    reference_vjp = diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, zeta)
    big = np.zeros((100, 3, 4))
    big[::2, :, ::2] = A
    read_only = [x.copy() for x in (u_perf, A, b)]
    for x in read_only:
        x.flags.writeable = False
    misaligned = np.frombuffer(b"\0" + u_perf.tobytes(), dtype=np.float64, offset=1).reshape(50, 2)
    assert not misaligned.flags.aligned
    layouts = {
        "fortran": (np.asfortranarray(u_perf), np.asfortranarray(A), np.asfortranarray(b)),
        "strided": (u_perf, big[::2, :, ::2], b),
        "transposed": (u_perf.T.copy().T, A.transpose(0, 2, 1).copy().transpose(0, 2, 1), b.T.copy().T),
        "read_only": tuple(read_only),
        "misaligned": (misaligned, A, b),
    }
    for name, args in layouts.items():
        assert not all(x.flags.c_contiguous for x in args) or name in ("read_only", "misaligned")
        u, info = diffcbf.ecbf_qp(*args, zeta)
        assert np.array_equal(bits(u), bits(reference[0])), name
        for key in ("lam", "delta"):
            assert np.array_equal(bits(info[key]), bits(reference[1][key])), (name, key)
        grads = diffcbf.ecbf_qp_vjp(*args, np.asfortranarray(u_bar), zeta)
        for g, r in zip(grads, reference_vjp):
            assert np.array_equal(bits(g), bits(r)), name


def test_inputs_are_not_modified():
    u_perf, A, b = random_batch(5, 40, 2, 2)
    copies = [x.copy() for x in (u_perf, A, b)]
    diffcbf.ecbf_qp(u_perf, A, b)
    diffcbf.ecbf_qp_vjp(u_perf, A, b, np.ones((40, 2)), 1.0)
    for x, c in zip((u_perf, A, b), copies):
        assert np.array_equal(x, c)


def test_outputs_are_fresh_writeable_arrays():
    u_perf, A, b = random_batch(6, 10, 2, 2)
    u, info = diffcbf.ecbf_qp(u_perf, A, b)
    for x in (u, info["lam"], info["delta"], info["active"], info["infeasible"]):
        assert x.flags.c_contiguous and x.flags.writeable
        assert not np.shares_memory(x, u_perf)
    u[:] = 0.0
    again, _ = diffcbf.ecbf_qp(u_perf, A, b)
    assert not np.array_equal(again, u)
