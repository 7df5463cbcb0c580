"""The joint drives' law: what the simulator applies at every physics step, standing for the drives
of a real arm. The one implementation of the law velkin.schemas.sim.DriveCommand states (the
contract on the wire, its formula there); controller/drive.py inverts it. No pybullet.

A raw effort (EffortCommand) is the same law with no gains: one constant effort, needing no state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from velkin.schemas import sim as msg

Floats = tuple[float, ...]


#: Simulation times closer than this are one time (sums of steps round): a step that starts as
#: the acceleration ends is past it.
SAME_TIME_S = 1e-9


@dataclass(frozen=True)
class DriveLaw:
    """One drive command's law (velkin.schemas.sim.DriveCommand's formula), T = t - start_s.

    Its vectors are tuples of floats and the law is evaluated on floats: it runs at every physics
    substep on 3 to 7 joints, where numpy's per-call cost was most of the time (the arithmetic,
    operation by operation, is the same)."""

    tau_ff: Floats
    kp: Floats | None = None  # None: no feedback (a raw effort)
    kd: Floats | None = None
    q_ref: Floats | None = None
    qd_ref: Floats | None = None
    qdd_ref: Floats | None = None  # None: a reference at constant velocity
    start_s: float = 0.0  # the simulation time at which q_ref holds
    qdd_for_s: float | None = None  # how long qdd_ref lasts (None: the whole command)
    tau_acc: Floats | None = None  # the part of tau_ff that holds qdd_ref, dropped past qdd_for_s

    @classmethod
    def constant(cls, effort: Sequence[float]) -> DriveLaw:
        """A raw effort, the same at every step."""
        return cls(tau_ff=_floats(effort))

    @classmethod
    def of(cls, command: msg.DriveCommand, start_s: float = 0.0) -> DriveLaw:
        """A drive command's law, its reference holding at `start_s` (the time of its state)."""
        return cls(
            tau_ff=_floats(command.tau_ff),
            kp=_floats(command.kp),
            kd=_floats(command.kd),
            q_ref=_floats(command.q_ref),
            qd_ref=_floats(command.qd_ref),
            qdd_ref=None if command.qdd_ref is None else _floats(command.qdd_ref),
            start_s=start_s,
            qdd_for_s=command.qdd_for_s,
            tau_acc=None if command.tau_acc is None else _floats(command.tau_acc),
        )

    def at(self, start_s: float) -> DriveLaw:
        """This law with its reference holding at start_s (dataclasses.replace, without its
        per-call introspection: once a period)."""
        return DriveLaw(
            tau_ff=self.tau_ff,
            kp=self.kp,
            kd=self.kd,
            q_ref=self.q_ref,
            qd_ref=self.qd_ref,
            qdd_ref=self.qdd_ref,
            start_s=start_s,
            qdd_for_s=self.qdd_for_s,
            tau_acc=self.tau_acc,
        )

    @property
    def needs_state(self) -> bool:
        """Whether the effort depends on the measured state (then it is computed every step)."""
        return self.kp is not None

    def effort(
        self, q: Sequence[float], qdot: Sequence[float], t_s: float, step_s: float = 0.0
    ) -> list[float]:
        """The effort at simulation time t_s and state (q, qdot), before the effort limits, held
        for a physics step of step_s: where the acceleration ends within that step, its force
        (tau_acc) is applied for the share of the step it lasts, so that the arm stops
        accelerating where the reference does (a whole step's force had run a Panda's tool to
        52 mm/s at the end of a ramp to 50)."""
        if self.kp is None or self.kd is None or self.q_ref is None or self.qd_ref is None:
            return list(self.tau_ff)
        elapsed_s = t_s - self.start_s
        position = [p + v * elapsed_s for p, v in zip(self.q_ref, self.qd_ref, strict=True)]
        velocity, tau_ff = list(self.qd_ref), list(self.tau_ff)
        lasts_s, qdd_ref = self.qdd_for_s, self.qdd_ref
        if qdd_ref is not None:
            if lasts_s is None or elapsed_s < lasts_s - SAME_TIME_S:
                squared = elapsed_s**2
                position = [p + 0.5 * a * squared for p, a in zip(position, qdd_ref, strict=True)]
                velocity = [v + a * elapsed_s for v, a in zip(velocity, qdd_ref, strict=True)]
                ends_s = elapsed_s + step_s
                if (
                    lasts_s is not None
                    and self.tau_acc is not None
                    and ends_s > lasts_s + SAME_TIME_S
                ):
                    gone = 1.0 - (lasts_s - elapsed_s) / step_s  # of the step, past the end
                    tau_ff = [f - gone * a for f, a in zip(tau_ff, self.tau_acc, strict=True)]
            else:  # past the acceleration: on at the velocity reached, without its force
                gone_s = 0.5 * lasts_s**2 + lasts_s * (elapsed_s - lasts_s)
                position = [p + a * gone_s for p, a in zip(position, qdd_ref, strict=True)]
                velocity = [v + a * lasts_s for v, a in zip(velocity, qdd_ref, strict=True)]
                if self.tau_acc is not None:
                    tau_ff = [f - a for f, a in zip(tau_ff, self.tau_acc, strict=True)]
        return [
            f + p_gain * (p - measured) + d_gain * (v - rate)
            for f, p_gain, p, measured, d_gain, v, rate in zip(
                tau_ff, self.kp, position, q, self.kd, velocity, qdot, strict=True
            )
        ]


def _floats(values: Sequence[float]) -> Floats:
    return tuple(map(float, values))


#: A drive command's per-joint vectors.
DRIVE_VECTORS = ("q_ref", "qd_ref", "qdd_ref", "tau_ff", "tau_acc", "kp", "kd")
