"""Elementwise maths for the closed form: Python floats for one configuration (microseconds, the
services' hot path) or numpy columns for a batch, written once for both."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Below this manipulability the arm counts as singular: exact inversion is refused and the
#: condition number is reported as infinite.
SINGULAR_MANIPULABILITY = 1e-9


def singular_values_p1(ops: Backend, a: Any, b: Any, c: Any, d: Any) -> tuple[Any, Any, Any]:
    """Singular values of blockdiag(P, 1), largest first: those of P = [[a, b], [c, d]], and 1."""
    total, det = a * a + b * b + c * c + d * d, a * d - b * c
    spread = ops.sqrt(ops.maximum(total * total - 4.0 * det * det, 0.0))
    planar_max = ops.sqrt((total + spread) / 2.0)
    planar_min = ops.sqrt(ops.maximum((total - spread) / 2.0, 0.0))
    top, bottom = ops.maximum(planar_max, 1.0), ops.minimum(planar_min, 1.0)
    return top, planar_max + planar_min + 1.0 - top - bottom, bottom


class Backend:
    """Elementwise maths on Python floats (one configuration) or numpy arrays (a batch)."""

    def __init__(self, module: Any, minimum: Any, maximum: Any, ratio_or_inf: Any) -> None:
        self.sin, self.cos, self.sqrt = module.sin, module.cos, module.sqrt
        self.abs, self.minimum, self.maximum, self.ratio_or_inf = (
            abs,
            minimum,
            maximum,
            ratio_or_inf,
        )


def _ratio_or_inf_arrays(top: Array, bottom: Array) -> Array:
    infinite = np.full_like(top, np.inf)
    return np.divide(top, bottom, out=infinite, where=bottom > SINGULAR_MANIPULABILITY)


FLOATS = Backend(
    math,
    min,
    max,
    lambda top, bottom: top / bottom if bottom > SINGULAR_MANIPULABILITY else math.inf,
)
ARRAYS = Backend(np, np.minimum, np.maximum, _ratio_or_inf_arrays)


def split(
    values: ArrayLike, name: str, *, like: Any = None
) -> tuple[Backend, tuple[Any, Any, Any]]:
    """The three columns of a (3,) or (N, 3) input: Python floats for one row, arrays for N.

    With `like` (a column computed from q), check that the rows go with q: one row for all, or
    one row per configuration.
    """
    array = configurations(values, name)
    if (like is not None and array.ndim == 2 and array.shape[0] != np.size(like)) or (
        like is not None and array.ndim == 2 and np.ndim(like) == 0
    ):
        raise ValueError(f"{name} has {array.shape[0]} rows, q has {np.size(like)}")
    if array.ndim == 1:
        first, second, third = array.tolist()
        return FLOATS, (first, second, third)
    return ARRAYS, (array[:, 0], array[:, 1], array[:, 2])


def float_list(values: Iterable[float]) -> list[float]:
    """Values as Python floats (an array's by tolist: numpy's scalars cost ten times as much in
    Python's arithmetic)."""
    if isinstance(values, np.ndarray):
        result: list[float] = values.tolist()
        return result
    return [float(v) for v in values]


def columns(*values: Any) -> Array:
    """Stack elementwise results as the last axis: (k,) for one configuration, (N, k) for N."""
    if not any(isinstance(v, np.ndarray) for v in values):
        return np.array(values, dtype=np.float64)
    return np.stack(np.broadcast_arrays(*values), axis=-1)


def configurations(values: ArrayLike, name: str) -> Array:
    """values as a float array of shape (3,) or (N, 3), or ValueError."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim not in (1, 2) or array.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (3,) or (N, 3), got {array.shape}")
    return array
