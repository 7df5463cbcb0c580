"""How fast each joint may move over the next period: within its position limits (with room to
brake), its velocity limit and its acceleration limit. The one set of joint limits (JointLimits)
and the one position-braking rule (braking_speeds): the differential IK's QP bounds, the
computed-torque law's joint modes (a joint-velocity reference clipped into them) and the PID's
reference limiter (velkin.controller.reference_limits) all take them from here."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
#: Active constraints are named by a limit + ":" + a joint; the limits as velkin.schemas.controller
#: names them (a copy: robot/ imports no schemas; tests/unit/schemas/test_shared_facts.py ties
#: them).
LIMIT_NAMES = ("position_limit", "velocity_limit", "acceleration_limit")
#: A bound within this of qdot (rad/s or m/s) is active: DAQP holds its active set to rounding.
ACTIVE_TOLERANCE = 1e-9
#: Position bounds brake at this share of the acceleration: the rest lets the others keep pace.
BRAKING_SHARE = 0.5
#: Room (rad or m) beyond which a joint counts as unlimited: keeps inf / inf out of the bounds.
UNLIMITED_ROOM = 1e12
_TOWARD = np.array([[-1.0], [1.0]])  # room to the upper limit shrinks with q, to the lower grows


@dataclass(frozen=True)
class JointLimits:
    """Per joint, in the Jacobian's column order (rad or m, per s, per s^2); inf where none."""

    lower: Array
    upper: Array
    velocity: Array
    acceleration: Array
    names: tuple[str, ...] = ()  # joint1..jointN when left out
    position_margin: float = 0.002  # rad or m: stop this far short of a position limit
    room_base: Array = field(init=False, repr=False)  # room to each limit = base + [-q, q]
    #: the same as Python floats, for the loops that run every period on a handful of joints
    floats: LimitFloats = field(init=False, repr=False)

    def __post_init__(self) -> None:
        given = (self.lower, self.upper, self.velocity, self.acceleration)
        low, high, speed, rate = (np.array(v, dtype=np.float64) for v in given)
        names = tuple(self.names) or tuple(f"joint{i + 1}" for i in range(low.size))
        if not all(a.shape == (len(names),) for a in (low, high, speed, rate)) or not names:
            raise ValueError("limits need four vectors and the names of one length (a joint each)")
        margin = self.position_margin
        if not (np.all(low <= high) and np.all(speed > 0) and np.all(rate > 0) and margin >= 0):
            raise ValueError("limits need lower <= upper, velocity, acceleration > 0, margin >= 0")
        base = np.minimum([high - margin, -low - margin], UNLIMITED_ROOM)
        values = {"lower": low, "upper": high, "velocity": speed, "acceleration": rate}
        floats = LimitFloats(
            velocity=tuple(speed.tolist()),
            acceleration=tuple(rate.tolist()),
            room_upper=tuple(base[0].tolist()),
            room_lower=tuple(base[1].tolist()),
        )
        every = {**values, "names": names, "room_base": base, "floats": floats}
        for name, value in every.items():
            object.__setattr__(self, name, value)


class LimitFloats(NamedTuple):
    """JointLimits' vectors as tuples of floats: the velocity and acceleration limits, and the
    room to the upper and the lower limit at q = 0 (room_base's rows)."""

    velocity: tuple[float, ...]
    acceleration: tuple[float, ...]
    room_upper: tuple[float, ...]
    room_lower: tuple[float, ...]


def braking_speeds(limits: JointLimits, q: Array, lead_s: float | Array) -> tuple[Array, Array]:
    """The fastest each joint may move toward its upper and its lower limit (>= 0) and still
    stop short of it by the margin: the largest v with v lead_s + v^2 / 2b <= room, lead_s at v
    and then braking at b = BRAKING_SHARE a. The QP's bounds lead by a period (the reference
    holds for one); the PID's limiter by none, v = sqrt(a room); a jerk-limited ramp by the time
    it takes to reach b too (jerk_lead, one per joint)."""
    if isinstance(lead_s, float) and lead_s == 0.0:  # the closed form, v^2 = 2 b room
        up_speeds, down_speeds = braking_speeds_without_lead(limits, np.asarray(q).tolist())
        return np.array(up_speeds), np.array(down_speeds)
    room = np.maximum(limits.room_base + _TOWARD * q, 0.0)
    braking = (2.0 / BRAKING_SHARE) * room / limits.acceleration  # v^2 at b over that room
    up, down = 2.0 * room / (lead_s + np.sqrt(lead_s * lead_s + braking))
    return up, down


def braking_speeds_without_lead(
    limits: JointLimits, q: Sequence[float]
) -> tuple[list[float], list[float]]:
    """braking_speeds with no lead (the PID's limiter, every period), v = sqrt(2 b room), on
    Python floats: numpy's per-call cost on a handful of joints was most of its time."""
    floats = limits.floats
    up, down = [], []
    for value, to_upper, to_lower, rate in zip(
        q, floats.room_upper, floats.room_lower, floats.acceleration, strict=True
    ):
        braking = 2.0 * (BRAKING_SHARE * rate)
        up.append(math.sqrt(braking * max(to_upper - value, 0.0)))
        down.append(math.sqrt(braking * max(to_lower + value, 0.0)))
    return up, down


def jerk_lead(limits: JointLimits, jerk: Array) -> Array:
    """The time a jerk-limited ramp takes to reach the braking acceleration b from none, b / j:
    what its position bounds lead by, besides a period (it brakes that much later)."""
    lead: Array = BRAKING_SHARE * limits.acceleration / jerk
    return lead


def velocity_bounds(
    limits: JointLimits,
    q: Array,
    qdot_prev: Array,
    dt_s: float,
    ramp_lead_s: Array | None = None,
) -> tuple[Array, Array, Array, Array]:
    """The bounds on qdot, and each limit's own (3, N): position (braking_speeds, a period
    ahead), velocity and acceleration; where an arm is too fast to stop in time, position and
    velocity hold over acceleration. With `ramp_lead_s` (jerk_lead: a jerk-limited ramp takes
    the step on from these bounds, velkin.controller.jerk_limits), no acceleration bound, and the
    position bounds lead by it too."""
    lead = dt_s if ramp_lead_s is None else dt_s + ramp_lead_s
    up, down = braking_speeds(limits, q, lead)
    step = limits.acceleration * dt_s if ramp_lead_s is None else np.full(q.shape, np.inf)
    below, slowest, faster, slower = -down, -limits.velocity, qdot_prev + step, qdot_prev - step
    own_lower = np.array([below, slowest, slower])
    own_upper = np.array([up, limits.velocity, faster])
    low, high = np.maximum(below, slowest), np.minimum(up, limits.velocity)  # hold 0
    lower = np.minimum(np.maximum(slower, low), high)
    return lower, np.minimum(np.maximum(faster, low), high), own_lower, own_upper


def active_limits(
    qdot: Array, own_lower: Array, own_upper: Array, names: tuple[str, ...]
) -> list[str]:
    """ "limit:joint" for each bound qdot is at (velocity_bounds' own bounds, 3 x N)."""
    hit = (qdot >= own_upper - ACTIVE_TOLERANCE) | (qdot <= own_lower + ACTIVE_TOLERANCE)
    if not hit.any():  # most periods: nothing binds
        return []
    return [
        f"{LIMIT_NAMES[limit]}:{names[joint]}" for limit, joint in zip(*hit.nonzero(), strict=True)
    ]


def limit_joint_velocity(
    target: Array,
    limits: JointLimits,
    q: Array,
    qdot_prev: Array,
    dt_s: float,
    *,
    ramp_lead_s: Array | None = None,
) -> tuple[Array, list[str]]:
    """A joint-velocity target clipped, joint by joint, into the bounds of the next period, and
    the limits that bind (a joint mode's reference: each joint stops at its own limit);
    velocity_bounds says what `ramp_lead_s` changes."""
    bounds = velocity_bounds(limits, q, qdot_prev, dt_s, ramp_lead_s)
    lower, upper, own_lower, own_upper = bounds
    qdot: Array = np.minimum(np.maximum(np.asarray(target, dtype=np.float64), lower), upper)
    return qdot, active_limits(qdot, own_lower, own_upper, limits.names)
