"""A torch autograd wrapper of the batched ECBF-QP (needs torch; ``diffcbf`` itself does not).

``EcbfQpLayer.apply(u_perf, A, b, zeta=None, fallback_zeta=1000.0)`` returns ``u`` (B, d)
of ``diffcbf.ecbf_qp`` and back-propagates into ``u_perf`` (B, d), ``A`` (B, m, d) and
``b`` (B, m) with ``diffcbf.ecbf_qp_vjp``: the exact KKT-adjoint gradients. ``zeta`` and
``fallback_zeta`` are floats (not differentiated). The backward runs in NumPy and is
marked ``once_differentiable``: a second derivative through the layer (``create_graph=True``
then another backward) raises instead of silently missing the QP's terms. The solve runs in Rust on the CPU in
float64: inputs of another dtype or device are converted, ``u`` and the gradients come back
in the dtype and on the device of ``u_perf`` (of each input for its gradient).

    layer_u = EcbfQpLayer.apply(u_perf, A, b, 1e3)
    loss = ((layer_u - target) ** 2).sum()
    loss.backward()  # u_perf.grad, A.grad, b.grad
"""

import torch
from torch.autograd.function import once_differentiable

from ._diffcbf import FALLBACK_ZETA, ecbf_qp, ecbf_qp_vjp

__all__ = ["EcbfQpLayer"]


def _numpy(t):
    return t.detach().to(device="cpu", dtype=torch.float64).numpy()


def _like(x, t):
    return torch.from_numpy(x).to(device=t.device, dtype=t.dtype)


class EcbfQpLayer(torch.autograd.Function):
    """``u = EcbfQpLayer.apply(u_perf, A, b, zeta=None, fallback_zeta=1000.0)``: the batched
    ECBF-QP ``min |u - u_perf|^2 + zeta |delta|^2  s.t.  A u + b + delta >= 0`` (hard QP
    without ``delta`` for ``zeta=None``; an infeasible hard QP is solved as the slack QP with
    ``fallback_zeta``), differentiable in ``u_perf``, ``A`` and ``b``."""

    @staticmethod
    def forward(ctx, u_perf, A, b, zeta=None, fallback_zeta=FALLBACK_ZETA):
        u, _ = ecbf_qp(_numpy(u_perf), _numpy(A), _numpy(b), zeta, fallback_zeta=fallback_zeta)
        ctx.save_for_backward(u_perf, A, b)
        ctx.zeta = zeta
        ctx.fallback_zeta = fallback_zeta
        return _like(u, u_perf)

    @staticmethod
    @once_differentiable
    def backward(ctx, u_grad):
        u_perf, A, b = ctx.saved_tensors
        du_perf, dA, db = ecbf_qp_vjp(
            _numpy(u_perf),
            _numpy(A),
            _numpy(b),
            _numpy(u_grad),
            ctx.zeta,
            fallback_zeta=ctx.fallback_zeta,
        )
        need = ctx.needs_input_grad
        return (
            _like(du_perf, u_perf) if need[0] else None,
            _like(dA, A) if need[1] else None,
            _like(db, b) if need[2] else None,
            None,
            None,
        )
