"""Jerk limits (`--jerk-limits`): the reference's acceleration changes by at most the jerk limit
per second, joint by joint, and the reference never runs past what it ramps toward.

A jerk limit alone on each period's step (the acceleration's change bounded, as a box in the QP)
cannot stop a ramp at its target: at full acceleration a joint needs a / j seconds to stop
accelerating, and runs a^2 / 2j past it meanwhile (0.08 rad/s at 4 rad/s^2 and 100 rad/s^3).
So under jerk limits a law finds its step in two parts:
- its target within the position and velocity limits alone, no acceleration bound, the position
  bounds leading by the time the ramp takes to brake (velkin.robot.joint_bounds.jerk_lead);
- the time-optimal jerk-limited ramp toward it from the last reference and its acceleration, by
  ruckig's velocity interface (the online trajectory generator of Berscheid and Kroeger, 2021),
  sampled a period on. Its profile is continuous in velocity and acceleration from one period to
  the next, so the reference's second difference over a period squared is within the jerk limit.

A tool command's ramp is phase-synchronised (every joint's profile a share of one, so the tool
keeps to the command's direction, as the acceleration limits' ramp along it does); a joint
mode's joints ramp each on its own, as each stops at its own limits.

The hard bounds (position, velocity) are applied again after the ramp: where one binds (a target
that moved faster than the ramp can follow, a start past a braking curve) it wins over the jerk
limit, and the reference names it; a distance's damper after that too (keep_clear.py).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    Synchronization,
)

from velkin.robot.joint_bounds import JointLimits, jerk_lead, limit_joint_velocity
from velkin.schemas.controller import JERK_LIMIT

Array = NDArray[np.float64]


class JerkLimiter:
    """The jerk-limited ramp of one controller's reference, period by period (one thread)."""

    def __init__(self, limits: JointLimits, jerk: Sequence[float]) -> None:
        count = len(limits.names)
        self.jerk = np.array(jerk, dtype=np.float64)
        if self.jerk.shape != (count,) or not (self.jerk > 0.0).all():
            raise ValueError(f"jerk limits need one value > 0 per joint, got {list(jerk)}")
        #: what the position bounds lead by under these limits (velocity_bounds' ramp_lead_s)
        self.lead_s = jerk_lead(limits, self.jerk)
        self._generator = Ruckig(count, 0.001)
        self._input = InputParameter(count)
        self._output = OutputParameter(count)
        given = self._input
        given.control_interface = ControlInterface.Velocity
        given.current_position = [0.0] * count  # unused by the velocity interface
        given.target_acceleration = [0.0] * count
        given.max_velocity = limits.velocity.tolist()
        given.max_acceleration = limits.acceleration.tolist()
        given.max_jerk = self.jerk.tolist()
        #: the last ramp's velocity and acceleration; None: start at rest acceleration
        self._last: tuple[list[float], list[float]] | None = None
        self.failures = 0  # ramps ruckig refused (then the step is the acceleration-limited one)

    def restart(self) -> None:
        """Start the next ramp with no acceleration (after a restart of the law)."""
        self._last = None

    def step(
        self, previous: Sequence[float], target: Sequence[float], dt_s: float, *, synchronized: bool
    ) -> list[float]:
        """The reference a period `dt_s` on from `previous` (the law's last reference) toward
        `target`: every joint's profile a share of one where `synchronized`."""
        given, output = self._input, self._output
        start = list(previous)
        acceleration = [0.0] * len(start)
        if self._last is not None and self._last[0] == start:  # the law kept the last ramp's
            acceleration = self._last[1]
        given.current_velocity = start
        given.current_acceleration = acceleration
        given.target_velocity = list(target)
        given.synchronization = Synchronization.Phase if synchronized else Synchronization.No
        self._generator.delta_time = dt_s
        if self._generator.update(given, output) not in (Result.Working, Result.Finished):
            self.failures += 1
            self._last = None
            return _acceleration_limited(start, list(target), dt_s, given.max_acceleration)
        velocity = list(output.new_velocity)
        self._last = (velocity, list(output.new_acceleration))
        return velocity


def _acceleration_limited(
    start: list[float], target: list[float], dt_s: float, rates: Sequence[float]
) -> list[float]:
    """Each joint toward its target within its acceleration limit (what a refused ramp does)."""
    return [
        old + min(max(new - old, -rate * dt_s), rate * dt_s)
        for old, new, rate in zip(start, target, rates, strict=True)
    ]


def ramped_within(
    jerk: JerkLimiter,
    target: Array,
    previous: Array,
    *,
    bounds: tuple[JointLimits, Array, float],
    synchronized: bool,
) -> tuple[Array, list[str]]:
    """The computed-torque law's step under jerk limits: the ramp from `previous` toward
    `target` (found within the hard bounds, their position bounds leading by jerk.lead_s),
    clipped into the hard bounds again (`bounds`: the limits, q and the period), and the names
    of what shaped it."""
    limits, q, dt_s = bounds
    ramp = jerk.step(previous.tolist(), target.tolist(), dt_s, synchronized=synchronized)
    ramped, hard_only = np.array(ramp), np.zeros_like(q)  # a period's lead, no acceleration bound
    reference, hard = limit_joint_velocity(ramped, limits, q, previous, dt_s, ramp_lead_s=hard_only)
    return reference, [JERK_LIMIT, *hard] if not np.array_equal(ramped, target) else hard
