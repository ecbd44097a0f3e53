from typing import TypedDict

import numpy as np
import numpy.typing as npt

__version__: str
FALLBACK_ZETA: float

class Info(TypedDict):
    lam: npt.NDArray[np.float64]
    delta: npt.NDArray[np.float64]
    active: npt.NDArray[np.bool_]
    infeasible: npt.NDArray[np.bool_]
    fallback_zeta: float

def ecbf_qp(
    u_perf: npt.NDArray[np.float64],
    A: npt.NDArray[np.float64],
    b: npt.NDArray[np.float64],
    zeta: float | None = None,
    *,
    fallback_zeta: float = 1000.0,
) -> tuple[npt.NDArray[np.float64], Info]: ...
def ecbf_qp_vjp(
    u_perf: npt.NDArray[np.float64],
    A: npt.NDArray[np.float64],
    b: npt.NDArray[np.float64],
    u_bar: npt.NDArray[np.float64],
    zeta: float | None = None,
    *,
    fallback_zeta: float = 1000.0,
) -> tuple[
    npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]
]: ...
