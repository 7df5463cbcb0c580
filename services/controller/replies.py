"""The controller's replies that describe it: its gains and its status (the loop's view, the
last update's reference, the command in force)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from velkin.controller.gains import Gains
from velkin.controller.period import CoreBase
from velkin.schemas import controller as msg


class LoopView(Protocol):
    """What the status reports of the loop that feeds the core."""

    @property
    def fresh(self) -> bool: ...  # a joint state arrived within stale_after_s

    @property
    def skipped(self) -> int: ...  # states passed over to answer a newer one

    @property
    def rejected(self) -> int: ...  # states ignored: undecodable, or not from the live simulator

    @property
    def rt_priority(self) -> int: ...  # the loop thread's SCHED_FIFO priority, 0 when none

    @property
    def rt_note(self) -> str | None: ...  # why it runs at normal priority, if it does


@dataclass
class IdleLoop:
    """No loop (a core driven directly, as in tests)."""

    fresh: bool = False
    skipped: int = 0
    rejected: int = 0
    rt_priority: int = 0
    rt_note: str | None = "no loop"


def gains_reply(
    core: CoreBase,
    gains: Gains | None = None,
    feedforward: bool | None = None,
    *,
    command_id: int | None = None,
) -> msg.GainsReply:
    """The gains in force, or those given (a change's, once in force)."""
    gains = gains or core.gains
    return msg.GainsReply(
        profile=core.profile.name,
        law=core.profile.law,
        kp=list(gains.kp),
        ki=list(gains.ki),
        kd=list(gains.kd),
        saturation=list(gains.saturation),
        deadband=list(gains.deadband),
        derivative_cutoff_hz=gains.derivative_cutoff_hz,
        feedforward=core.feedforward if feedforward is None else feedforward,
        rate_hz=core.profile.rate_hz,
        command_id=command_id,
        limits=reference_limits(core),
    )


def reference_limits(core: CoreBase) -> msg.ReferenceLimits:
    """The limits the core's references keep besides the URDF's (its flags')."""
    collisions, jerk = core.collisions, core.jerk
    return msg.ReferenceLimits(
        acceleration=list(core.limits.floats.acceleration),
        jerk=None if jerk is None else jerk.jerk.tolist(),
        collision_margin_m=None if collisions is None else collisions.margin_m,
        collision_influence_m=None if collisions is None else collisions.influence_m,
        self_collision=collisions is not None and bool(collisions.arm.self_pairs),
        disabled_pairs=[] if collisions is None else list(collisions.arm.disabled),
    )


def status_reply(core: CoreBase, loop: LoopView) -> msg.StatusReply:
    """What the controller is doing, from its last update and the latest state. Asked on a
    query's thread while the loop runs: the command's id is read before the command, which the
    loop puts in force before its id (period.py's put_in_force), so that a reply naming the new
    id never shows the old command's mode."""
    command_id, command_since_s = core.command_id, core.command_since_s
    last, state, command = core.last_reference, core.last_state, core.command
    counters = core.statistics
    zeros = [0.0] * len(core.joint_names)
    compute = np.array(counters.compute_times_s() or [0.0])
    manipulability = None if last is None else last.manipulability
    return msg.StatusReply(
        profile=core.profile.name,
        mode=command.mode,
        command=list(command.values),
        command_timeout_s=command.timeout_s,
        state_fresh=loop.fresh,
        seq=None if state is None else state.seq,
        sim_time_s=None if state is None else state.sim_time_s,
        joint_names=core.joint_names,
        position=None if state is None else state.position,
        velocity=None if state is None else state.velocity,
        reference_joint_velocity=zeros if last is None else last.joint_velocity,
        reference_end_effector_velocity=None if last is None else last.end_effector_velocity,
        reference_end_effector_angular_velocity=None
        if last is None
        else last.end_effector_angular_velocity,
        effort=zeros if last is None else last.effort,
        manipulability=manipulability,
        singular=core.singular(),
        limiters=[] if last is None else last.limiters,
        halted_because=None if last is None else last.halted_because,
        loop=msg.LoopStatistics(
            updates=counters.updates,
            states_received=counters.states_received,
            states_skipped=loop.skipped,
            states_rejected=loop.rejected,
            rate_hz=counters.rate_hz(),
            compute_median_us=float(np.median(compute) * 1e6),
            compute_max_us=float(compute.max() * 1e6),
            kinematics_failures=counters.kinematics_failures,
            nonfinite_efforts=counters.nonfinite_efforts,
            rt_priority=loop.rt_priority,
            rt_note=loop.rt_note,
        ),
        command_id=command_id,
        command_since_s=command_since_s,
        pending_commands=core.pending,
        **_nearest(core),
    )


def _nearest(core: CoreBase) -> dict[str, Any]:
    """The status' distance fields: the pairs checked, the nearest and its distance."""
    if core.collisions is None:
        return {}
    nearest = core.nearest_pair
    return {
        "collision_pairs": core.collisions.pairs,
        "nearest_pair": None if nearest is None else nearest[0],
        "nearest_distance_m": None if nearest is None else nearest[1],
    }
