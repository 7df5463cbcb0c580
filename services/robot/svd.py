"""The singular value decomposition the control period takes (velkin.robot.diffik's, every period
of a tool command): np.linalg.svd's, by the LAPACK gufunc it wraps, called directly, without
numpy's checks and conversions around it (benchmarks/controller_compute.py prints the Panda's
period both ways); the result is the same to the bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
_SUM = np.add.reduce  # inf or nan anywhere makes the sum so

try:  # numpy's own module of the gufuncs np.linalg wraps (numpy 1.x and 2.x)
    from numpy.linalg import _umath_linalg

    _FULL: Callable[..., Any] | None = _umath_linalg.svd_f
except (ImportError, AttributeError):  # another numpy: its public call
    _FULL = None


def full_svd(matrix: Array) -> tuple[Array, Array, Array]:
    """np.linalg.svd(matrix) of a real matrix: U, the singular values (largest first) and V^T,
    full; numpy's own call where the gufunc is missing or its result is not finite (a matrix
    LAPACK cannot decompose: numpy's call raises LinAlgError for it)."""
    if _FULL is not None and math.isfinite(float(_SUM(matrix, axis=None))):
        u, sigma, vt = _FULL(matrix, signature="d->ddd")
        if math.isfinite(float(_SUM(sigma))):  # LAPACK converged
            return u, sigma, vt
    u, sigma, vt = np.linalg.svd(matrix)
    return u, sigma, vt
