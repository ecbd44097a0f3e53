"""Batched, differentiable ECBF-QP safety filters, solved in Rust.

Instance ``i`` of a batch is the ECBF-QP

    slack QP (zeta > 0):  min_{u, delta} |u - u_perf[i]|^2 + zeta |delta|^2
                          s.t. A[i] u + b[i] + delta >= 0
    hard QP (zeta None):  min_u |u - u_perf[i]|^2   s.t.  A[i] u + b[i] >= 0

``ecbf_qp`` solves a batch exactly (active-set method), ``ecbf_qp_vjp`` returns the
KKT-adjoint gradients of ``sum(u_bar * u)``; both take optional box limits ``u_min``,
``u_max``. ``simulate``, ``train`` and ``evaluate`` run one test-time episode, Algorithm 1
and the evaluation of a trained alpha-net from a config, as the command line does; a
safety violation raises ``SafetyViolation``. Arrays are NumPy ``float64``. The torch
wrapper ``diffcbf.torch.EcbfQpLayer`` is importable where torch is installed.
"""

from ._diffcbf import FALLBACK_ZETA, SafetyFilter, __version__, ecbf_qp, ecbf_qp_vjp
from .pipeline import SafetyViolation, evaluate, simulate, train

__all__ = [
    "FALLBACK_ZETA",
    "SafetyFilter",
    "SafetyViolation",
    "__version__",
    "ecbf_qp",
    "ecbf_qp_vjp",
    "evaluate",
    "simulate",
    "train",
]
