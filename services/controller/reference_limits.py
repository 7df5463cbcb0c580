"""What keeps the PID's joint-velocity reference safe: singularity, position, speed,
acceleration (or jerk: jerk_limits.py) and the effort budget, and the PID's own guards (the
feed-forward's acceleration at the velocity limits, the original's hold at the end stops).

The limits are the robot's JointLimits (velkin.robot.joint_bounds, the one set, with its one
position-braking rule); this limiter scales the whole reference (its direction kept) where the
computed-torque law's QP clips joint by joint. Vectors are tuples of floats (pid_law.py: why).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from velkin.controller.gains import Vector, vector
from velkin.controller.jerk_limits import JerkLimiter
from velkin.controller.pid_law import InverseDynamics, model_effort
from velkin.robot.elementwise import float_list
from velkin.robot.joint_bounds import JointLimits, braking_speeds, braking_speeds_without_lead
from velkin.schemas.controller import (
    ACCELERATION_LIMIT,
    JERK_LIMIT,
    POSITION_LIMIT,
    SINGULARITY,
    VELOCITY_LIMIT,
)

Array = NDArray[np.float64]
#: Below this manipulability a tool command that lowers it slows, to rest at STOP_MANIPULABILITY.
SLOWDOWN_MANIPULABILITY = 0.3
STOP_MANIPULABILITY = 0.05


def singularity_scale(manipulability: float, approach_rate: float) -> float:
    """1 away from singularities, falling linearly to 0 at the stop threshold.

    Only motion that lowers the manipulability (approach_rate = dw/dt < 0) is slowed, so that the
    arm can always be driven back out of a singular region.
    """
    if approach_rate >= 0.0 or manipulability >= SLOWDOWN_MANIPULABILITY:
        return 1.0
    span = SLOWDOWN_MANIPULABILITY - STOP_MANIPULABILITY
    return min(max((manipulability - STOP_MANIPULABILITY) / span, 0.0), 1.0)


def position_limited(
    reference: Sequence[float],
    position: Sequence[float],
    limits: JointLimits,
    lead_s: Array | None = None,
) -> Vector:
    """Cap each joint's speed toward its limits, so that it can brake in time and stop short
    (braking_speeds with no lead: the reference is limited again every period; a jerk-limited
    ramp's `lead_s`, JerkLimiter.lead_s, where one follows)."""
    if lead_s is None:
        up, down = braking_speeds_without_lead(limits, position)
    else:
        arrays = braking_speeds(limits, np.array(position, dtype=np.float64), lead_s)
        up, down = arrays[0].tolist(), arrays[1].tolist()
    bounds = zip(reference, up, down, strict=True)
    return tuple([min(max(speed, -bottom), top) for speed, top, bottom in bounds])


def velocity_limited(reference: Sequence[float], limits: JointLimits) -> Vector:
    """Scale the whole vector so that no joint exceeds its limit, keeping its direction."""
    speeds = limits.floats.velocity
    ratio = max([abs(v) / limit for v, limit in zip(reference, speeds, strict=True)])
    return tuple([v / ratio for v in reference]) if ratio > 1.0 else tuple(reference)


def acceleration_limited(
    reference: Sequence[float], previous: Sequence[float], dt_s: float, limits: JointLimits
) -> Vector:
    """Move from the previous reference toward this one no faster than the acceleration limits.

    The change is scaled as a whole, so that the reference turns without changing its direction.
    """
    change = [new - old for new, old in zip(reference, previous, strict=True)]
    rates = limits.floats.acceleration
    ratio = max([abs(c) / (a * dt_s) for c, a in zip(change, rates, strict=True)])
    if ratio <= 1.0:
        return tuple(reference)
    return tuple([old + c / ratio for old, c in zip(previous, change, strict=True)])


def scaled_within_acceleration(
    reference: Sequence[float], previous: Sequence[float], dt_s: float, limits: JointLimits
) -> Vector:
    """The largest share s <= 1 of the reference that every joint reaches from the previous one
    within its acceleration limit, times the reference: a ramp along the reference's own
    direction, where acceleration_limited keeps the change's. Unchanged where no share does."""
    low, high = 0.0, 1.0
    for new, old, rate in zip(reference, previous, limits.floats.acceleration, strict=True):
        step = rate * dt_s
        if new > 0.0:
            low, high = max(low, (old - step) / new), min(high, (old + step) / new)
        elif new < 0.0:
            low, high = max(low, (old + step) / new), min(high, (old - step) / new)
        elif abs(old) > step:
            return tuple(reference)
    if low > high:
        return tuple(reference)
    return tuple([high * v for v in reference])


#: reference acceleration -> the efforts the model needs for it, along the previous reference.
EffortModel = Callable[[Vector], Vector]


@dataclass(frozen=True)
class EffortBudget:
    """What the actuators can give a change of reference: the model's efforts, and their ceiling.

    Without it the reference may ask for more acceleration than the saturated output can give:
    joint 1 then lags its reference, and the feed-forward, which assumes joint 1 follows, drives
    joint 2 through their coupling past its own reference (11 % over its velocity limit when
    both joints were sent to -2 rad/s).
    """

    effort_for: EffortModel
    ceiling: Vector  # |effort| the reference may ask of the model, per joint (N m or N)


#: The share of the output's saturation, beyond the gravity it holds, that the reference's
#: acceleration may take: the rest is left to the PID for what the model misses.
EFFORT_HEADROOM = 0.8


def effort_budget(
    model: InverseDynamics,
    damping: Sequence[float],
    *,
    position: Sequence[float],
    previous: Sequence[float],
    ceilings: tuple[Sequence[float], ...],
) -> EffortBudget:
    """The budget of the reference's next step at `position`, moving on from `previous`, under
    the lowest of `ceilings` (the output's saturation, the URDF's effort limits).

    The ceiling is the gravity effort plus EFFORT_HEADROOM of what the output has left above it:
    a share of the whole saturation fell below joint 3's weight at the smallest saturation the
    gains allow, and held the reference still. The model's efforts count with or without the
    feed-forward: the PID would have to give them.
    """

    def effort_for(acceleration: Vector) -> Vector:
        return model_effort(
            model, damping, position=position, velocity=previous, acceleration=acceleration
        )

    ceiling = []
    for weight, *limits in zip(float_list(model.gravity(position)), *ceilings, strict=True):
        ceiling.append(abs(weight) + EFFORT_HEADROOM * max(min(limits) - abs(weight), 0.0))
    return EffortBudget(effort_for, vector(ceiling))


def effort_limited(
    reference: Sequence[float], previous: Sequence[float], dt_s: float, budget: EffortBudget
) -> Vector:
    """Shorten the step from the previous reference until the model's efforts fit the ceiling.

    The efforts are affine in the acceleration, e(s) = e0 + s (e1 - e0) for the fraction s of
    the step, so each joint bounds s in closed form; the step keeps its direction. A joint over
    its ceiling with no acceleration at all (Coriolis at speed) bounds nothing: holding the step
    back for it would freeze the whole reference, and a stop with it. Within every ceiling at
    the whole step (most periods), the efforts without it are never needed: one model call.
    """
    change = [new - old for new, old in zip(reference, previous, strict=True)]
    if not any(change):
        return tuple(reference)
    full = budget.effort_for(tuple([c / dt_s for c in change]))
    if all(abs(whole) <= ceiling for whole, ceiling in zip(full, budget.ceiling, strict=True)):
        return tuple(reference)  # no joint bounds the step
    at_rest, fraction = budget.effort_for((0.0,) * len(change)), 1.0
    for base, whole, ceiling in zip(at_rest, full, budget.ceiling, strict=True):
        if abs(base) <= ceiling < abs(whole):  # so whole != base
            bound = ceiling if whole > base else -ceiling
            fraction = min(fraction, (bound - base) / (whole - base))
    if fraction >= 1.0:
        return tuple(reference)
    return tuple([old + fraction * c for old, c in zip(previous, change, strict=True)])


def feedforward_acceleration(
    velocity: Sequence[float], acceleration: Sequence[float], dt_s: float, limits: JointLimits
) -> Vector:
    """The reference's acceleration, less what would carry a joint from its measured `velocity`
    past its velocity limit over the coming period (a guard on the measured speed).

    When the PID measured the arm against the new reference, the arm ran a period ahead of a
    ramping reference, and as the ramp eased onto the limit that lead carried joints 1 and 2
    0.2 to 0.4 % past it; the guard stays for any lead a model error leaves. Joint by joint,
    and only toward the limit: a braking joint keeps all its deceleration.
    """
    guarded = []
    for speed, rate, limit in zip(velocity, acceleration, limits.floats.velocity, strict=True):
        if abs(speed + rate * dt_s) > limit and (rate > 0.0) == (speed > 0.0):
            guarded.append(math.copysign(max(limit - abs(speed), 0.0) / dt_s, rate))
        else:
            guarded.append(rate)
    return tuple(guarded)


class Limited(NamedTuple):
    """A safe reference, the limiters that changed it, and the velocity it ramps toward (the
    target within every limit but the acceleration's: where the drives stop accelerating)."""

    reference: Vector
    active: list[str]
    toward: Vector


def limit_reference(
    target: Sequence[float],
    previous: Sequence[float],
    *,
    position: Sequence[float],
    manipulability: float,
    approach_rate: float | None,
    dt_s: float,
    limits: JointLimits,
    budget: EffortBudget | None = None,
    jerk: JerkLimiter | None = None,
) -> Limited:
    """The target joint velocity made safe, and the names of the limiters that changed it.

    `approach_rate` (dw/dt along the target) is given where the target comes from an end-effector
    command; it is None where joint velocities are commanded directly (no inversion to blow up).
    Its ramp is a share of its target where one is within reach (the tool keeps to the command's
    direction). With an effort budget, the acceleration is also what the actuators can give
    (named as the acceleration limit). With jerk limits, the ramp is jerk_limits.py's.
    """
    active: list[str] = []
    reference = tuple(target)
    if approach_rate is not None:
        scale = singularity_scale(manipulability, approach_rate)
        if scale < 1.0:
            reference = tuple([v * scale for v in reference])
            active.append(SINGULARITY)

    def noted(name: str, before: Vector, after: Vector) -> Vector:
        if after != before and name not in active:
            active.append(name)
        return after

    # each limiter in turn, named where it changed the reference
    lead = None if jerk is None else jerk.lead_s
    limited = position_limited(reference, position, limits, lead)
    reference = noted(POSITION_LIMIT, reference, limited)
    reference = noted(VELOCITY_LIMIT, reference, velocity_limited(reference, limits))
    toward = reference  # what the acceleration's limits ramp toward
    ramp = (previous, position, dt_s, limits)
    for name, after in _ramped(reference, ramp, along=approach_rate is not None, jerk=jerk):
        reference = noted(name, reference, after)
    if budget is not None:
        limited = effort_limited(reference, previous, dt_s, budget)
        reference = noted(ACCELERATION_LIMIT, reference, limited)
    return Limited(reference, active, toward)


def _ramped(
    reference: Vector,
    ramp: tuple[Sequence[float], Sequence[float], float, JointLimits],
    *,
    along: bool,
    jerk: JerkLimiter | None,
) -> list[tuple[str, Vector]]:
    """The steps of the ramp toward `reference` from the previous one (`ramp`: it, the position,
    the period, the limits), each with the limiter it is named for: within the acceleration
    limits (along the reference's direction for a tool command), or the jerk-limited ramp and
    the hard bounds again."""
    previous, position, dt_s, limits = ramp
    if jerk is None:
        shared = (
            scaled_within_acceleration(reference, previous, dt_s, limits) if along else reference
        )
        return [(ACCELERATION_LIMIT, acceleration_limited(shared, previous, dt_s, limits))]
    ramped = vector(jerk.step(previous, reference, dt_s, synchronized=True))
    clipped = position_limited(ramped, position, limits)
    return [
        (JERK_LIMIT, ramped),
        (POSITION_LIMIT, clipped),
        (VELOCITY_LIMIT, velocity_limited(clipped, limits)),
    ]


def held_at_end_stops(
    effort: Sequence[float], position: Sequence[float], hold_n: float, limits: JointLimits
) -> Vector:
    """The original held joint 3 up with a fixed force whenever it sat at an end stop."""
    q3 = position[2]
    at_stop = q3 <= float(limits.lower[2]) + 1e-4 or q3 >= float(limits.upper[2]) - 1e-4
    return (effort[0], effort[1], hold_n) if at_stop else tuple(effort)
