"""diffcbf.torch.EcbfQpLayer: the same numbers as the NumPy functions, torch's gradcheck,
dtype handling and a small training loop. Skipped where torch is not installed."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import diffcbf  # noqa: E402
from diffcbf.torch import EcbfQpLayer  # noqa: E402
from helpers import random_batch  # noqa: E402


def tensors(seed, n, m, d, dtype=torch.float64):
    return [torch.tensor(x, dtype=dtype, requires_grad=True) for x in random_batch(seed, n, m, d)]


@pytest.mark.parametrize("zeta", [None, 1e3, 0.5])
def test_forward_and_backward_are_the_numpy_functions(zeta):
    u_perf, A, b = tensors(1, 300, 3, 2)
    u = EcbfQpLayer.apply(u_perf, A, b, zeta)
    u_ref, _ = diffcbf.ecbf_qp(u_perf.detach().numpy(), A.detach().numpy(), b.detach().numpy(), zeta)
    assert u.dtype == torch.float64 and u.requires_grad
    assert u.detach().numpy().tobytes() == u_ref.tobytes()
    u_bar = torch.randn(300, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    (u * u_bar).sum().backward()
    ref = diffcbf.ecbf_qp_vjp(*(x.detach().numpy() for x in (u_perf, A, b)), u_bar.numpy(), zeta)
    for t, r in zip((u_perf, A, b), ref):
        assert t.grad.numpy().tobytes() == r.tobytes()


@pytest.mark.parametrize("zeta", [None, 2.0])
def test_gradcheck(zeta):
    inputs = tensors(3, 6, 2, 2)
    assert torch.autograd.gradcheck(lambda p, A, b: EcbfQpLayer.apply(p, A, b, zeta), inputs, eps=1e-6, atol=1e-6)


def test_only_requested_gradients_are_computed():
    u_perf, A, b = tensors(4, 20, 2, 2)
    A = A.detach()
    EcbfQpLayer.apply(u_perf, A, b, 1.0).sum().backward()
    assert A.grad is None
    assert u_perf.grad is not None and b.grad is not None


def test_float32_inputs_give_float32_outputs_and_gradients():
    u_perf, A, b = tensors(5, 20, 2, 2, dtype=torch.float32)
    u = EcbfQpLayer.apply(u_perf, A, b, 10.0)
    assert u.dtype == torch.float32
    u.sum().backward()
    assert u_perf.grad.dtype == A.grad.dtype == b.grad.dtype == torch.float32


def test_fallback_zeta_reaches_the_solver():
    u_perf = torch.tensor([[0.5, -0.25]], dtype=torch.float64, requires_grad=True)
    A = torch.zeros(1, 1, 2, dtype=torch.float64)
    b = torch.tensor([[-1.0]], dtype=torch.float64)
    u = EcbfQpLayer.apply(u_perf, A, b, None, 4.0)
    assert u.tolist() == [[0.5, -0.25]]
    u.sum().backward()
    assert u_perf.grad.tolist() == [[1.0, 1.0]]


def test_bad_input_raises_value_error():
    u_perf, A, b = tensors(6, 4, 2, 2)
    with pytest.raises(ValueError, match="A has shape"):
        EcbfQpLayer.apply(u_perf, A[:, :, :1], b, 1.0)
    with pytest.raises(ValueError, match="zeta = -1 is invalid"):
        EcbfQpLayer.apply(u_perf, A, b, -1.0)


def test_training_recovers_the_gain_of_the_constraint():
    # A batch of one-row filters with offsets b = c0 + k c1 (an ECBF gain k times a barrier
    # term); the targets are the filtered inputs for k = 2. Gradient descent on k through the
    # layer recovers it.
    rng = np.random.default_rng(7)
    n = 256
    u_perf = torch.tensor(rng.standard_normal((n, 2)))
    A = torch.tensor(rng.standard_normal((n, 1, 2)))
    c0 = torch.tensor(-1.0 - rng.random((n, 1)))
    c1 = torch.tensor(rng.random((n, 1)))
    target = EcbfQpLayer.apply(u_perf, A, c0 + 2.0 * c1, 1e3)
    k = torch.tensor(0.5, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([k], lr=0.1)
    losses = []
    for _ in range(150):
        opt.zero_grad()
        loss = ((EcbfQpLayer.apply(u_perf, A, c0 + k * c1, 1e3) - target) ** 2).mean()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 1e-6 * losses[0]
    assert abs(k.item() - 2.0) < 1e-3


def test_a_second_derivative_through_the_layer_raises():
    # The backward is NumPy: with create_graph=True its result has no graph through the QP,
    # so differentiating it again must raise, not return zeros for the QP's terms.
    u_perf, A, b = tensors(3, 5, 2, 2)
    u = EcbfQpLayer.apply(u_perf, A, b, 1e3)
    (g,) = torch.autograd.grad((u ** 2).sum(), u_perf, create_graph=True)
    with pytest.raises(RuntimeError):
        g.sum().backward()
