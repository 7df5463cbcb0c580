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


class Singular(ValueError):
    """An exact inversion asked for at a singular configuration."""


def singular_error(q: list[float], manipulability: float) -> Singular:
    """The error of an exact inversion at the singular configuration q."""
    return Singular(
        f"configuration {q} is singular (manipulability {abs(manipulability):.3g}): the exact "
        "inverse does not exist; use method 'damped'"
    )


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


# -- rrbot's linear Jacobian blockdiag(P, 1), P = [[a, b], [c, d]] (velkin.robot.kinematics) ---


#: P's (a, b, c, d) and a vector's three entries: floats, or numpy columns
Quad = tuple[Any, Any, Any, Any]
Trio = tuple[Any, Any, Any]


def planar_block(ops: Backend, a1: float, a2: float, q1: Any, q2: Any) -> Quad:
    """a, b, c, d of P at joint angles q1, q2, for links a1 and a2 (m)."""
    s1, c1, s12, c12 = ops.sin(q1), ops.cos(q1), ops.sin(q1 + q2), ops.cos(q1 + q2)
    return -(a2 * s12 + a1 * s1), -a2 * s12, a2 * c12 + a1 * c1, a2 * c12


def exact_inverse(planar: Quad, velocity: Trio) -> Trio:
    """qdot with blockdiag(P, 1) qdot = v (det P != 0), P = (a, b, c, d)."""
    (a, b, c, d), (v1, v2, v3) = planar, velocity
    det = a * d - b * c
    return (d * v1 - b * v2) / det, (a * v2 - c * v1) / det, v3


#: The damped inversion's defaults: the manipulability below which it damps, and the largest
#: damping (m), at the singularity itself.
DAMPING_THRESHOLD = 0.1
MAX_DAMPING_M = 0.1


def check_inversion(method: str, damping_threshold: float, max_damping_m: float) -> None:
    """ValueError for a method that is not one, or a damped one that cannot damp."""
    if method not in ("exact", "damped"):
        raise ValueError(f"method must be 'exact' or 'damped', got {method!r}")
    if method == "damped" and not (damping_threshold > 0.0 and max_damping_m > 0.0):
        raise ValueError("damped inversion needs damping_threshold > 0 and max_damping_m > 0")


def damping_squared(ops: Backend, det: Any, damping_threshold: float, max_damping_m: float) -> Any:
    """l^2 = max_damping^2 (1 - (w / threshold)^2) below the manipulability threshold, 0 above."""
    ratio = ops.minimum(ops.abs(det) / damping_threshold, 1.0)
    return max_damping_m**2 * (1.0 - ratio * ratio)


def damped_inverse(planar: Quad, velocity: Trio, damping_sq: Any) -> Trio:
    """Damped least squares, qdot = Jv^T (Jv Jv^T + l^2 I)^-1 v, l^2 = damping_sq."""
    (a, b, c, d), (v1, v2, v3) = planar, velocity
    g11, g12, g22 = a * a + b * b + damping_sq, a * c + b * d, c * c + d * d + damping_sq
    gram_det = g11 * g22 - g12 * g12  # > 0: the damping is > 0 wherever det P = 0
    y1, y2 = (g22 * v1 - g12 * v2) / gram_det, (g11 * v2 - g12 * v1) / gram_det
    return a * y1 + c * y2, b * y1 + d * y2, v3 / (1.0 + damping_sq)
