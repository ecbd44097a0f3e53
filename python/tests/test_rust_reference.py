"""diffcbf reproduces the Rust API bit for bit.

The reference is `examples/rust_reference.rs`: a serial loop over `diffqp::EcbfQp::solve`
and `EcbfQp::backward` (with the same fallback for infeasible hard QPs) on fixed batches,
written as JSON (shortest round-trip decimal, so every float parses back to its exact
bits). CI regenerates it from the current Rust sources and points DIFFCBF_RUST_REFERENCE at
the file; without the variable the committed fixture is used, regenerated with

    cargo run --release --manifest-path python/Cargo.toml --example rust_reference \\
        > python/tests/fixtures/rust_reference.json
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest

import diffcbf

FIXTURE = Path(__file__).parent / "fixtures" / "rust_reference.json"


def load_cases():
    path = Path(os.environ.get("DIFFCBF_RUST_REFERENCE", FIXTURE))
    return json.loads(path.read_text())["cases"]


CASES = load_cases()


def bits(x):
    return np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)


def test_the_reference_covers_every_path():
    names = [c["name"] for c in CASES]
    assert len(names) == len(set(names)) >= 6
    assert {c["zeta"] is None for c in CASES} == {True, False}
    assert {c["shape"]["m"] for c in CASES} >= {1, 2, 3}
    assert any(any(c["outputs"]["infeasible"]) for c in CASES)
    assert all(any(c["outputs"]["active"]) for c in CASES)


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_bit_for_bit(case):
    n, d, m = case["shape"]["B"], case["shape"]["d"], case["shape"]["m"]
    inp, out = case["inputs"], case["outputs"]
    u_perf = np.array(inp["u_perf"]).reshape(n, d)
    A = np.array(inp["A"]).reshape(n, m, d)
    b = np.array(inp["b"]).reshape(n, m)
    u_bar = np.array(inp["u_bar"]).reshape(n, d)
    kw = {"fallback_zeta": case["fallback_zeta"]}
    u, info = diffcbf.ecbf_qp(u_perf, A, b, case["zeta"], **kw)
    assert np.array_equal(bits(u), bits(np.array(out["u"]).reshape(n, d)))
    assert np.array_equal(bits(info["lam"]), bits(np.array(out["lam"]).reshape(n, m)))
    assert np.array_equal(bits(info["delta"]), bits(np.array(out["delta"]).reshape(n, m)))
    assert info["active"].tolist() == np.array(out["active"]).reshape(n, m).tolist()
    assert info["infeasible"].tolist() == out["infeasible"]
    du, dA, db = diffcbf.ecbf_qp_vjp(u_perf, A, b, u_bar, case["zeta"], **kw)
    assert np.array_equal(bits(du), bits(np.array(out["du_perf"]).reshape(n, d)))
    assert np.array_equal(bits(dA), bits(np.array(out["dA"]).reshape(n, m, d)))
    assert np.array_equal(bits(db), bits(np.array(out["db"]).reshape(n, m)))
