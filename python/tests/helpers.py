"""Shared helpers: seeded random ECBF-QP batches and the KKT residuals of a solution."""

import numpy as np


def random_batch(seed, n, m, d, scale=1.0):
    """A batch whose performance input violates about half of the rows."""
    rng = np.random.default_rng(seed)
    u_perf = 2.0 * scale * rng.standard_normal((n, d))
    A = 3.0 * rng.standard_normal((n, m, d))
    b = 1.5 * scale * rng.standard_normal((n, m))
    return u_perf, A, b


def kkt_residuals(u_perf, A, b, u, info, zeta):
    """Relative residuals of the KKT conditions of every instance, all about zero (rounding)
    at the optimum.

    The Lagrangian is |u - u_perf|^2 + zeta |delta|^2 - lam . (A u + b + delta). For the hard
    QP (zeta None) delta = 0, except in the instances flagged infeasible, which are slack QPs
    with zeta = info["fallback_zeta"]. Each residual is divided by the size of the terms it
    compares, so a tolerance near machine precision applies at every scale.
    """
    lam, delta = info["lam"], info["delta"]
    Au = np.einsum("imk,ik->im", A, u)
    row = Au + b + delta
    row_size = np.einsum("imk,ik->im", np.abs(A), np.abs(u)) + np.abs(b) + delta
    pull = 0.5 * np.einsum("imk,im->ik", A, lam)
    pull_size = 0.5 * np.einsum("imk,im->ik", np.abs(A), lam)
    tiny = np.finfo(float).tiny
    if zeta is None:
        slack = np.broadcast_to(info["infeasible"][:, None], lam.shape)
        weight = info["fallback_zeta"]
    else:
        slack = np.ones(lam.shape, dtype=bool)
        weight = zeta
    target_delta = np.where(slack, lam / (2.0 * weight), 0.0)
    return {
        "primal": np.minimum(row, 0.0) / (row_size + tiny),
        "dual": np.minimum(lam, 0.0),
        "stationarity_u": (u - u_perf - pull) / (np.abs(u) + np.abs(u_perf) + pull_size + tiny),
        "stationarity_delta": (delta - target_delta) / (delta + target_delta + tiny),
        "complementarity": np.where(lam > 0.0, row / (row_size + tiny), 0.0),
    }


def active_set_is_the_combined_test(u_perf, A, b, u, info, zeta):
    """Whether info["active"] holds every row with lam_j M_j - row_j > 2e-9 rho_j and no row
    with lam_j M_j - row_j < 0.5e-9 rho_j: the solver's combined test
    lam_j M_j - row_j > 1e-9 rho_j, with margins for rounding at the threshold.

    M_j = |a_j|^2 / 2 + 1 / (2 zeta) is the row's curvature in the dual (no zeta term for a
    hard QP; the fallback weight for the instances flagged infeasible), row_j = a_j . u +
    b_j + delta_j and rho_j = |b_j| + delta_j + sum_k |A_jk| (|u_k| + |u_perf_k|) + lam_j M_j
    the magnitude of the terms the test compares.
    """
    lam, delta = info["lam"], info["delta"]
    if zeta is None:
        inv2z = np.where(info["infeasible"], 0.5 / info["fallback_zeta"], 0.0)[:, None]
    else:
        inv2z = 0.5 / zeta
    mass = 0.5 * np.einsum("imk,imk->im", A, A) + inv2z
    row = np.einsum("imk,ik->im", A, u) + b + delta
    pull = lam * mass
    rho = np.abs(b) + delta + np.einsum("imk,ik->im", np.abs(A), np.abs(u) + np.abs(u_perf)) + pull
    score = pull - row
    return bool(np.all(info["active"][score > 2e-9 * rho]) and not np.any(info["active"][score < 0.5e-9 * rho]))
