"""The joint drives' law: what the simulator applies at every physics step, standing for the drives
of a real arm. The one implementation of the law velkin.schemas.sim.DriveCommand states (the
contract on the wire, its formula there); controller/drive.py inverts it. Pure numpy: no
pybullet.

A raw effort (EffortCommand) is the same law with no gains: one constant effort, needing no state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from velkin.schemas import sim as msg

Array = NDArray[np.float64]


#: Simulation times closer than this are one time (sums of steps round): a step that starts as
#: the acceleration ends is past it.
SAME_TIME_S = 1e-9


@dataclass(frozen=True)
class DriveLaw:
    """One drive command's law (velkin.schemas.sim.DriveCommand's formula), T = t - start_s."""

    tau_ff: Array
    kp: Array | None = None  # None: no feedback (a raw effort)
    kd: Array | None = None
    q_ref: Array | None = None
    qd_ref: Array | None = None
    qdd_ref: Array | None = None  # None: a reference at constant velocity
    start_s: float = 0.0  # the simulation time at which q_ref holds
    qdd_for_s: float | None = None  # how long qdd_ref lasts (None: the whole command)
    tau_acc: Array | None = None  # the part of tau_ff that holds qdd_ref, dropped past qdd_for_s

    @classmethod
    def constant(cls, effort: list[float]) -> DriveLaw:
        """A raw effort, the same at every step."""
        return cls(tau_ff=np.array(effort, dtype=np.float64))

    @classmethod
    def of(cls, command: msg.DriveCommand, start_s: float = 0.0) -> DriveLaw:
        """A drive command's law, its reference holding at `start_s` (the time of its state)."""
        return cls(
            tau_ff=np.array(command.tau_ff, dtype=np.float64),
            kp=np.array(command.kp, dtype=np.float64),
            kd=np.array(command.kd, dtype=np.float64),
            q_ref=np.array(command.q_ref, dtype=np.float64),
            qd_ref=np.array(command.qd_ref, dtype=np.float64),
            qdd_ref=None if command.qdd_ref is None else np.array(command.qdd_ref, np.float64),
            start_s=start_s,
            qdd_for_s=command.qdd_for_s,
            tau_acc=None if command.tau_acc is None else np.array(command.tau_acc, np.float64),
        )

    @property
    def needs_state(self) -> bool:
        """Whether the effort depends on the measured state (then it is computed every step)."""
        return self.kp is not None

    def effort(self, q: Array, qdot: Array, t_s: float) -> Array:
        """The effort at simulation time t_s and state (q, qdot), before the effort limits."""
        if self.kp is None or self.kd is None or self.q_ref is None or self.qd_ref is None:
            return self.tau_ff
        elapsed_s = t_s - self.start_s
        position, velocity, tau_ff = self.q_ref + self.qd_ref * elapsed_s, self.qd_ref, self.tau_ff
        lasts_s, qdd_ref = self.qdd_for_s, self.qdd_ref
        if qdd_ref is not None:
            if lasts_s is None or elapsed_s < lasts_s - SAME_TIME_S:
                position = position + 0.5 * qdd_ref * elapsed_s**2
                velocity = velocity + qdd_ref * elapsed_s
            else:  # past the acceleration: on at the velocity reached, without its force
                gone_s = 0.5 * lasts_s**2 + lasts_s * (elapsed_s - lasts_s)
                position = position + qdd_ref * gone_s
                velocity = velocity + qdd_ref * lasts_s
                if self.tau_acc is not None:
                    tau_ff = tau_ff - self.tau_acc
        result: Array = tau_ff + self.kp * (position - q) + self.kd * (velocity - qdot)
        return result


#: A drive command's per-joint vectors.
DRIVE_VECTORS = ("q_ref", "qd_ref", "qdd_ref", "tau_ff", "tau_acc", "kp", "kd")
