"""The controlled rows of a Jacobian and their conditioning: singular values, manipulability,
condition number, for one configuration or a batch."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from velkin.kinematics.vectors import Array
from velkin.robot.diffik import AXES
from velkin.robot.kinematics import condition_from_singular_values
from velkin.schemas.kinematics import Axis

LINEAR = AXES[:3]


def default_axes(dof: int) -> tuple[str, ...]:
    """The rows a chain controls unless told: all six with six joints or more, else the linear
    three (rrbot's: its manipulability has always been the linear block's)."""
    return AXES if dof >= 6 else LINEAR


def chosen_axes(requested: Sequence[str] | None, default: tuple[str, ...]) -> tuple[str, ...]:
    """The requested rows in vx..wz order, each once; the default when none are named."""
    if requested is None:
        return default
    return tuple(a for a in AXES if a in set(requested))


def axis_names(axes: Sequence[str]) -> list[Axis]:
    """The rows as a reply names them."""
    return [cast(Axis, a) for a in axes]


def row_indices(axes: Sequence[str]) -> list[int]:
    """Where the rows sit in a Jacobian or a twist."""
    return [AXES.index(a) for a in axes]


def rows(jacobian: Array, axes: Sequence[str]) -> Array:
    """The controlled rows (.., r, N) of Jacobians (.., 6, N)."""
    return jacobian[..., row_indices(axes), :]


@dataclass(frozen=True)
class Conditioning:
    """Per configuration (M,): singular values (M, min(r, N)), largest first, their product
    (the manipulability) and sigma_max / sigma_min (inf where singular)."""

    singular_values: Array
    manipulability: Array
    condition_number: Array


def conditioning(controlled: Array) -> Conditioning:
    """Of the controlled rows (M, r, N)."""
    sigma = np.linalg.svd(controlled, compute_uv=False)
    return from_singular_values(np.asarray(sigma, dtype=np.float64))


def from_singular_values(sigma: Array) -> Conditioning:
    """Of singular values (M, k), largest first."""
    return Conditioning(
        singular_values=sigma,
        manipulability=np.prod(sigma, axis=-1),
        condition_number=condition_from_singular_values(sigma),
    )


def damping_for(sigma_min: Array, threshold: float, max_damping: float) -> Array:
    """The damping (M,) where the smallest singular value is below threshold:
    max_damping sqrt(1 - (sigma_min / threshold)^2), 0 above it."""
    ratio = np.minimum(sigma_min / threshold, 1.0)
    damping: Array = max_damping * np.sqrt(1.0 - ratio * ratio)
    return damping
