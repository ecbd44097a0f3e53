"""Timings of diffcbf's batched ECBF-QP (forward, VJP), and of cvxpylayers on the same
batch where cvxpylayers and torch are installed (skipped otherwise). Not part of CI.

    python bench/bench_ecbf_qp.py [--batch 100000] [--repeat 30] [--cvxpy-batch 200]

Each diffcbf timing is one call on the whole batch (median and min over --repeat calls,
after one warm-up call). The acceptance figure is `ecbf_qp` + `ecbf_qp_vjp` on 100,000
one-row slack ECBF-QPs (d = 2, zeta = 1e3). cvxpylayers solves each QP by a conic solver
and differentiates it by diffcp; it is timed on a smaller batch (forward + backward
through torch) and its per-QP time scaled up, which is said where it is printed.
"""

import argparse
import os
import statistics
import threading
import time

import numpy as np

import diffcbf


def batch(seed, n, m, d):
    """Rows violated by u_perf in about half of the instances (the filter is busy)."""
    rng = np.random.default_rng(seed)
    u_perf = 2.0 * rng.standard_normal((n, d))
    A = 3.0 * rng.standard_normal((n, m, d))
    b = 1.5 * rng.standard_normal((n, m))
    u_bar = rng.standard_normal((n, d))
    return u_perf, A, b, u_bar


def timed(fn, repeat):
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def ms(seconds):
    return f"{1e3 * seconds:.2f} ms"


def bench_diffcbf(n, repeat):
    print(f"## diffcbf {diffcbf.__version__}: one call per batch of B = {n}")
    print(f"RAYON_NUM_THREADS = {os.environ.get('RAYON_NUM_THREADS', '(unset: all cores)')}, "
          f"{os.cpu_count()} cores\n")
    print("| problem | ecbf_qp median (min) | ecbf_qp_vjp median (min) | fwd + vjp median | per QP |")
    print("|---|---|---|---|---|")
    rows = {}
    for m, d, zeta in [(1, 2, 1e3), (1, 2, None), (2, 2, 1e3), (4, 2, 1e3), (8, 4, 1e3), (4, 2, None)]:
        u_perf, A, b, u_bar = batch(m * 10 + d, n, m, d)
        fwd = timed(lambda: diffcbf.ecbf_qp(u_perf, A, b, zeta), repeat)
        vjp = timed(lambda: diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, zeta), repeat)
        total = fwd[0] + vjp[0]
        kind = "slack, zeta = 1e3" if zeta else "hard (+ fallback)"
        name = f"m = {m}, d = {d}, {kind}"
        rows[(m, d, zeta)] = total
        print(f"| {name} | {ms(fwd[0])} ({ms(fwd[1])}) | {ms(vjp[0])} ({ms(vjp[1])}) | "
              f"{ms(total)} | {1e9 * total / n:.0f} ns |")
    total = rows[(1, 2, 1e3)]
    verdict = "meets" if total <= 0.050 else "MISSES"
    print(f"\nAcceptance (<= 50 ms for forward + VJP of {n} one-row slack QPs): "
          f"{ms(total)}, {verdict} it.\n")
    return total


def bench_gil(n):
    """Python keeps running in another thread while a batch is solved (the GIL is released)."""
    u_perf, A, b, _ = batch(1, n, 1, 2)
    count, stop = [0], threading.Event()

    def spin():
        while not stop.is_set():
            count[0] += 1

    t0 = time.perf_counter()
    spinner = threading.Thread(target=spin)
    spinner.start()
    time.sleep(0.2)
    idle = count[0] / (time.perf_counter() - t0)
    count[0] = 0
    t0 = time.perf_counter()
    solves = 0
    while time.perf_counter() - t0 < 0.5:
        diffcbf.ecbf_qp(u_perf, A, b, 1e3)
        solves += 1
    busy = count[0] / (time.perf_counter() - t0)
    stop.set()
    spinner.join()
    print("## GIL")
    print(f"A pure-Python loop in a second thread ran at {100 * busy / idle:.0f} % of its idle rate "
          f"while the main thread made {solves} calls of ecbf_qp on B = {n}.\n")


def bench_numpy_closed_form(n, repeat):
    """The one-row slack closed form vectorised in NumPy (forward only), for scale."""
    u_perf, A, b, _ = batch(12, n, 1, 2)
    zeta = 1e3
    a = A[:, 0, :]

    def closed_form():
        r = np.einsum("ik,ik->i", a, u_perf) + b[:, 0]
        lam = np.where(r < 0.0, -r / (0.5 * np.einsum("ik,ik->i", a, a) + 0.5 / zeta), 0.0)
        return u_perf + 0.5 * lam[:, None] * a

    med, low = timed(closed_form, repeat)
    ours, _ = diffcbf.ecbf_qp(u_perf, A, b, zeta)
    err = np.abs(closed_form() - ours).max()
    print("## NumPy, for scale")
    print(f"Vectorised NumPy closed form of the one-row slack QP, forward only, B = {n}: "
          f"{ms(med)} median ({ms(low)} min); max |u - u_diffcbf| = {err:.1e}.\n")


def bench_cvxpylayers(n, repeat):
    try:
        import cvxpy as cp
        import torch
        from cvxpylayers.torch import CvxpyLayer
    except ImportError as e:
        print(f"## cvxpylayers\nskipped: {e}\n")
        return
    import cvxpylayers

    d, m, zeta = 2, 1, 1e3
    u = cp.Variable(d)
    delta = cp.Variable(m)
    p_u = cp.Parameter(d)
    p_A = cp.Parameter((m, d))
    p_b = cp.Parameter(m)
    problem = cp.Problem(
        cp.Minimize(cp.sum_squares(u - p_u) + zeta * cp.sum_squares(delta)),
        [p_A @ u + p_b + delta >= 0],
    )
    assert problem.is_dpp()
    layer = CvxpyLayer(problem, parameters=[p_u, p_A, p_b], variables=[u])
    u_perf, A, b, u_bar = batch(1, n, m, d)
    tensors = [torch.tensor(x, requires_grad=True) for x in (u_perf, A, b)]
    weight = torch.tensor(u_bar)

    def fwd_bwd():
        for t in tensors:
            t.grad = None
        (out,) = layer(*tensors)
        (out * weight).sum().backward()
        return out

    med, low = timed(fwd_bwd, repeat)
    out = fwd_bwd().detach().numpy()
    ours, _ = diffcbf.ecbf_qp(u_perf, A, b, zeta)
    grads = diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, zeta)
    g_err = max(np.abs(t.grad.numpy() - g).max() for t, g in zip(tensors, grads))
    ours_t = timed(lambda: (diffcbf.ecbf_qp(u_perf, A, b, zeta),
                            diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, zeta)), repeat)
    print(f"## cvxpylayers {cvxpylayers.__version__} (torch {torch.__version__}, default solver)")
    print(f"Same one-row slack QPs, B = {n}, forward + backward through torch: "
          f"{ms(med)} median ({ms(low)} min), {1e6 * med / n:.0f} us per QP; "
          f"scaled to 100,000 QPs: {100_000 * med / n:.0f} s.")
    print(f"diffcbf on the same batch: {ms(ours_t[0])} median, "
          f"{1e9 * ours_t[0] / n:.0f} ns per QP, {med / ours_t[0]:.0f}x faster.")
    print(f"Agreement: max |u - u_diffcbf| = {np.abs(out - ours).max():.1e}, "
          f"max gradient difference = {g_err:.1e} (cvxpylayers solves to a tolerance).\n")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=30)
    parser.add_argument("--cvxpy-batch", type=int, default=200)
    parser.add_argument("--cvxpy-repeat", type=int, default=3)
    args = parser.parse_args()
    bench_diffcbf(args.batch, args.repeat)
    bench_numpy_closed_form(args.batch, args.repeat)
    bench_gil(10 * args.batch)
    bench_cvxpylayers(args.cvxpy_batch, args.cvxpy_repeat)


if __name__ == "__main__":
    main()
