"""What keeps a joint-velocity reference safe: singularity, position, speed and acceleration.

Vectors are tuples of floats, one entry per joint (see control_law.py for why not numpy).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from velkin.controller.law import Vector
from velkin.schemas.controller import (
    ACCELERATION_LIMIT,
    POSITION_LIMIT,
    SINGULARITY,
    VELOCITY_LIMIT,
)


@dataclass(frozen=True)
class Limits:
    """The bounds a reference must keep; positions and velocities come from the URDF (inf: none)."""

    lower: Vector
    upper: Vector
    velocity: Vector
    acceleration: Vector
    slowdown_manipulability: float = 0.3
    stop_manipulability: float = 0.05
    position_margin: float = 0.002  # stop this far short of a position limit (m or rad)


def singularity_scale(manipulability: float, approach_rate: float, limits: Limits) -> float:
    """1 away from singularities, falling linearly to 0 at the stop threshold.

    Only motion that lowers the manipulability (approach_rate = dw/dt < 0) is slowed, so that the
    arm can always be driven back out of a singular region.
    """
    if approach_rate >= 0.0 or manipulability >= limits.slowdown_manipulability:
        return 1.0
    span = limits.slowdown_manipulability - limits.stop_manipulability
    return min(max((manipulability - limits.stop_manipulability) / span, 0.0), 1.0)


def position_limited(
    reference: Sequence[float], position: Sequence[float], limits: Limits
) -> Vector:
    """Cap each joint's speed toward its limits, so that it can brake in time and stop short."""
    limited = []
    for i, speed in enumerate(reference):
        braking = 0.5 * limits.acceleration[i]
        room_up = max(limits.upper[i] - limits.position_margin - position[i], 0.0)
        room_down = max(position[i] - limits.lower[i] - limits.position_margin, 0.0)
        top, bottom = math.sqrt(2.0 * braking * room_up), math.sqrt(2.0 * braking * room_down)
        limited.append(min(max(speed, -bottom), top))  # sqrt(inf) = inf: no limit
    return tuple(limited)


def velocity_limited(reference: Sequence[float], limits: Limits) -> Vector:
    """Scale the whole vector so that no joint exceeds its limit, keeping its direction."""
    ratio = max(abs(v) / limit for v, limit in zip(reference, limits.velocity, strict=True))
    return tuple(v / ratio for v in reference) if ratio > 1.0 else tuple(reference)


def acceleration_limited(
    reference: Sequence[float], previous: Sequence[float], dt_s: float, limits: Limits
) -> Vector:
    """Move from the previous reference toward this one no faster than the acceleration limits.

    The change is scaled as a whole, so that the reference turns without changing its direction.
    """
    change = [new - old for new, old in zip(reference, previous, strict=True)]
    ratio = max(abs(c) / (a * dt_s) for c, a in zip(change, limits.acceleration, strict=True))
    if ratio <= 1.0:
        return tuple(reference)
    return tuple(old + c / ratio for old, c in zip(previous, change, strict=True))


def limit_reference(
    target: Sequence[float],
    previous: Sequence[float],
    *,
    position: Sequence[float],
    manipulability: float,
    approach_rate: float | None,
    dt_s: float,
    limits: Limits,
) -> tuple[Vector, list[str]]:
    """The target joint velocity made safe, and the names of the limiters that changed it.

    `approach_rate` (dw/dt along the target) is given where the target comes from an end-effector
    command; it is None where joint velocities are commanded directly (no inversion to blow up).
    """
    active: list[str] = []
    reference = tuple(target)
    if approach_rate is not None:
        scale = singularity_scale(manipulability, approach_rate, limits)
        if scale < 1.0:
            reference = tuple(v * scale for v in reference)
            active.append(SINGULARITY)

    def by_position(r: Vector) -> Vector:
        return position_limited(r, position, limits)

    def by_velocity(r: Vector) -> Vector:
        return velocity_limited(r, limits)

    def by_acceleration(r: Vector) -> Vector:
        return acceleration_limited(r, previous, dt_s, limits)

    for name, step in (
        (POSITION_LIMIT, by_position),
        (VELOCITY_LIMIT, by_velocity),
        (ACCELERATION_LIMIT, by_acceleration),
    ):
        limited = step(reference)
        if limited != reference:
            active.append(name)
        reference = limited
    return reference, active
