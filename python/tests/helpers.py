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
    """Residuals of the KKT conditions of every instance, all zero at the optimum.

    The Lagrangian is |u - u_perf|^2 + zeta |delta|^2 - lam . (A u + b + delta); for the hard
    QP (zeta None) delta = 0. Returns a dict of arrays, one per condition.
    """
    lam, delta = info["lam"], info["delta"]
    row = np.einsum("imk,ik->im", A, u) + b + delta
    res = {
        "primal": np.minimum(row, 0.0),
        "dual": np.minimum(lam, 0.0),
        "stationarity_u": u - u_perf - 0.5 * np.einsum("imk,im->ik", A, lam),
        "complementarity": lam * row,
    }
    if zeta is None:
        res["stationarity_delta"] = np.where(info["infeasible"][:, None], 0.0, delta)
    else:
        res["stationarity_delta"] = delta - lam / (2.0 * zeta)
    return res
