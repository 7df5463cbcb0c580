"""From a control law's effort to a drive command (velkin.schemas.sim.DriveCommand): the setpoints
and gains that the joint drives (the simulator) apply at every physics step, by the law
velkin.sim.drive.DriveLaw implements (the one implementation; the schema states it).

The law's effort e was computed for one measured state (q, qdot), toward a joint-velocity
reference r for the end of the period: its feed-forward carries the arm there from the last
reference r_prev, where the arm should be at that state. The command carries r_prev as qd_ref
(r itself where the law has no feed-forward), the feed-forward's acceleration as qdd_ref (the
rate (r - r_prev) / dt, cut near a velocity limit) for ACCELERATION_PERIODS periods from the
update (qdd_for_s) with its force M qdd_ref (tau_acc, which the drives drop with it), q_ref = q,
gains kp and kd from the dynamics model, and

    tau_ff = e - kd (r_prev - qdot)

so that at the state it was computed for the drives give exactly e: in lockstep a run is the
law's, to the last bit of the effort. Between commands, or while one is late, the drives go on
following the reference from the state of each step: q_ref moves on as the feed-forward carries
the arm, and an arm that falls behind or runs ahead is pulled back by kp and kd instead of getting
a stale effort.

The gains are the law's own velocity gain per joint (the PID's kp in N m s/rad; the computed-
torque law's Kv in 1/s times the joint's inertia), with the position gain that makes the joint
critically damped: kp = kd^2 / (4 m), m the joint's effective inertia at q, 1 / (M(q)^-1)_jj (what
the joint moves when the others are free: velkin.robot.rigid_body's joint_inertias). With that
inertia the drives' feedback on all joints together is no stiffer than kd / m on any one of them
(the eigenvalues of M^-1 diag(m) are at most the number of joints), so that it stays stable at
the 1 ms physics step.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from velkin.schemas.base import LARGEST_NUMBER
from velkin.schemas.sim import DriveCommand, JointState

Array = NDArray[np.float64]

#: A drive command's acceleration lasts this many control periods from the update that set it
#: (its qdd_for_s): a state or three skipped on a loaded host leave the ramp exact (with the
#: acceleration ended at its period, a tool with every third state skipped strayed 1 mm off its
#: line: tests/unit/controller/test_straight_line.py), and a command left the newest for long
#: carries the reference at most that far past it (at 4 rad/s^2, 0.016 rad/s; extrapolated for
#: its whole valid_s, 0.36: tests/unit/controller/test_drive.py).
ACCELERATION_PERIODS = 4


def drive_gains(velocity_gain: Array, inertia: Array) -> tuple[list[float], list[float]]:
    """(kp, kd): kd the velocity gain (N m s/rad or N s/m), kp = kd^2 / (4 m), each within
    [0, LARGEST_NUMBER] (on floats: a handful of joints, every period)."""
    kd = [min(max(k, 0.0), LARGEST_NUMBER) for k in velocity_gain.tolist()]
    kp = [
        min(max(k * k / (4.0 * m), 0.0), LARGEST_NUMBER) if m != 0.0 else _stiffest(k)
        for k, m in zip(kd, inertia.tolist(), strict=True)
    ]
    return kp, kd


def _stiffest(kd: float) -> float:
    """kp over no inertia: the largest gain there is, none without a velocity gain."""
    return LARGEST_NUMBER if kd > 0.0 else 0.0


def drive_command(
    state: JointState,
    effort: Sequence[float],
    reference: list[float],
    gains: tuple[list[float], list[float]],
    *,
    valid_s: float,
    acceleration: tuple[Array, float] | None = None,
    acceleration_effort: Array | None = None,
) -> DriveCommand:
    """The drive command that gives `effort` at `state` and follows `reference` (the velocity
    the arm should have at `state`) from there, accelerating as `acceleration` says (the
    reference's, and for how long from `state`) and then going on at the velocity
    reached; `acceleration_effort` is the part of `effort` that holds that acceleration (M
    qdd), which the drives drop with it."""
    kp, kd = gains
    # on floats, as numpy's clip of effort - kd (reference - velocity): a handful of joints
    tau_ff = [
        min(max(e - k * (r - v), -LARGEST_NUMBER), LARGEST_NUMBER)
        for e, k, r, v in zip(effort, kd, reference, state.velocity, strict=True)
    ]
    return DriveCommand(
        seq=state.seq,
        stamp_ns=time.time_ns(),
        q_ref=list(state.position),
        qd_ref=reference,
        tau_ff=tau_ff,
        kp=kp,
        kd=kd,
        valid_s=valid_s,
        qdd_ref=None if acceleration is None else acceleration[0].tolist(),
        qdd_for_s=None if acceleration is None else acceleration[1],
        tau_acc=None if acceleration_effort is None else acceleration_effort.tolist(),
    )
