from collections.abc import Sequence
from typing import TypedDict

import numpy as np
import numpy.typing as npt

__version__: str
FALLBACK_ZETA: float

Array = npt.NDArray[np.float64]
Flags = npt.NDArray[np.bool_]

class Info(TypedDict):
    lam: Array
    delta: Array
    active: Flags
    mu_lower: Array
    mu_upper: Array
    active_lower: Flags
    active_upper: Flags
    infeasible: Flags
    fallback_zeta: float

def ecbf_qp(
    u_perf: Array,
    A: Array,
    b: Array,
    zeta: float | None = None,
    *,
    fallback_zeta: float = 1000.0,
    u_min: Array | None = None,
    u_max: Array | None = None,
) -> tuple[Array, Info]: ...

# (du_perf, dA, db) without limits; (du_perf, dA, db, du_min, du_max) when u_min or u_max
# is given, each limit gradient in its argument's shape, None for a side not given.
def ecbf_qp_vjp(
    u_perf: Array,
    A: Array,
    b: Array,
    u_bar: Array,
    zeta: float | None = None,
    *,
    fallback_zeta: float = 1000.0,
    u_min: Array | None = None,
    u_max: Array | None = None,
) -> tuple[Array, Array, Array] | tuple[Array, Array, Array, Array | None, Array | None]: ...

class FilterInfo(TypedDict):
    lam: Array
    delta: Array
    active: Flags
    saturated: Flags
    infeasible: bool
    A: Array
    b: Array

class FilterGradients(TypedDict):
    u_perf: Array
    x: Array
    poles: Array
    params: list[Array]
    u_min: Array
    u_max: Array

class SafetyFilter:
    def __init__(
        self,
        shapes: Sequence[str],
        params: Sequence[Sequence[float]],
        poles: Sequence[Sequence[float]],
        *,
        system: str = "integrator",
        order: int = 2,
        dim: int = 2,
        dt: float = 0.02,
        substeps: int = 1,
        u_min: Sequence[float] | None = None,
        u_max: Sequence[float] | None = None,
        zeta: float | None = None,
        fallback_zeta: float = 1000.0,
        h_margin: float = 0.0,
        sampled_data: bool = True,
        eps: float = 0.1,
        pole_cap: float | None = None,
    ) -> None: ...
    def filter(self, x: Sequence[float], u_perf: Sequence[float]) -> tuple[Array, FilterInfo]: ...
    def backward(
        self, x: Sequence[float], u_perf: Sequence[float], u_bar: Sequence[float]
    ) -> FilterGradients: ...
    def check_start(self, x: Sequence[float]) -> None: ...
    @property
    def n(self) -> int: ...
    @property
    def inputs(self) -> int: ...
    @property
    def barriers(self) -> int: ...
    @property
    def order(self) -> int: ...
