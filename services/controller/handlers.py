"""The controller's queryables: commands, gains and status. Each command or gains change is
validated when it comes (an error reply says what is wrong), then submitted whole to the loop,
which puts it in force at the first control update at or after its at_sim_time_s
(velkin.controller.base.CoreBase.submit); the reply names it by its number."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from velkin.controller.base import CoreBase
from velkin.controller.bounds import BOUNDED, GainBounds, TorqueGainBounds
from velkin.controller.client import KinematicsClient
from velkin.controller.core import ControllerCore
from velkin.controller.law import Gains
from velkin.schemas import controller as msg
from velkin.schemas.base import Scheduled
from velkin.transport.rpc import ServiceError

#: The tool rows and frame the PID law follows (through the kinematics service's inverse).
PID_AXES = ("vx", "vy", "vz")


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


class ControllerHandlers:
    """The command queryables; each validates, then replaces the command or gains atomically."""

    def __init__(
        self,
        core: CoreBase,
        kinematics: KinematicsClient | None = None,
        *,
        loop: LoopView | None = None,
    ) -> None:
        self.core = core
        self.kinematics = kinematics
        self.loop: LoopView = loop or IdleLoop()
        self.bounds: GainBounds | TorqueGainBounds = (
            GainBounds.derive(core.profile, core.model, core.dynamics, core.limits.acceleration)
            if isinstance(core, ControllerCore)
            else TorqueGainBounds.derive(core.profile, core.model)
        )
        if complaints := self.bounds.violations(core.gains):  # as given on the command line
            raise ValueError(f"unsafe gains for this robot: {'; '.join(complaints)}")
        #: the gains once every submitted change is in force: the next change builds on them
        self._promised: tuple[Gains, bool] = (core.gains, core.feedforward)

    def _submit(
        self,
        request: Scheduled,
        mode: msg.Mode,
        values: Sequence[float],
        timeout_s: float | None = None,
        *,
        axes: Sequence[str] = (),
        frame: msg.Frame = "world",
        apply: Callable[[], object] | None = None,
    ) -> msg.CommandReply:
        """Submit a checked command for its control update (`apply` puts it in force, when it
        is more than these values); the reply naming it."""
        core, values = self.core, list(values)
        at = request.at_sim_time_s
        command_id = core.submit(
            apply or (lambda: core.set_command(mode, values, timeout_s, axes=axes, frame=frame)),
            at,
        )
        tool = mode == "end_effector_velocity"
        return msg.CommandReply(
            accepted=True,
            mode=mode,
            command=values,
            axes=list(axes) if tool else None,
            frame=frame if tool else None,
            timeout_s=timeout_s,
            command_id=command_id,
            at_sim_time_s=at,
        )

    def _joint_vector(self, name: str, values: list[float]) -> list[float]:
        """`values` when it has one entry per joint, else a ServiceError naming them."""
        names = self.core.joint_names
        if len(values) != len(names):
            raise ServiceError(
                f"{name} has {len(values)} entries; this robot has {len(names)} joints, in this "
                f"order: {', '.join(names)}"
            )
        return values

    @property
    def _zero(self) -> list[float]:
        return [0.0] * len(self.core.joint_names)

    def joint_velocity(self, request: msg.JointVelocityCommand) -> msg.CommandReply:
        values = self._joint_vector("velocity", request.values())
        return self._submit(request, "joint_velocity", values, request.timeout_s)

    def end_effector_velocity(self, request: msg.EndEffectorVelocityCommand) -> msg.CommandReply:
        axes = request.axes()
        if self.core.profile.law == "pid" and (tuple(axes), request.frame) != (PID_AXES, "world"):
            raise ServiceError(
                f"profile {self.core.profile.name} follows vx, vy, vz in the world frame, all "
                "three: run the controller with --profile computed_torque for other rows or "
                "the tool frame"
            )
        values = [float(getattr(request, axis)) for axis in axes]
        return self._submit(
            request, "end_effector_velocity", values, request.timeout_s, axes=axes,
            frame=request.frame,
        )  # fmt: skip

    def joint_position(self, request: msg.JointPositionCommand) -> msg.CommandReply:
        target = self._joint_vector("position", request.values())
        if (why := self.core.model.outside_limits(target)) is not None:
            raise ServiceError(why)
        return self._submit(request, "joint_position", target)

    def stop(self, request: msg.StopRequest) -> msg.CommandReply:
        return self._submit(request, "stop", self._zero)

    def mode(self, request: msg.ModeRequest) -> msg.CommandReply:
        """Switch mode at rest. joint_position holds where the arm is when the switch takes
        effect (the reply says where it was when the request came)."""
        core = self.core
        if request.mode == "joint_position":
            here = core.measured_position()
            if here is None:
                raise ServiceError("no joint state yet: cannot hold a position that is not known")

            def hold_there() -> None:
                core.set_command("joint_position", core.measured_position() or here, None)

            return self._submit(request, "joint_position", here, apply=hold_there)
        if request.mode == "end_effector_velocity":  # at rest, the orientation held
            axes = PID_AXES if core.profile.law == "pid" else msg.TWIST_AXES
            return self._submit(request, request.mode, [0.0] * len(axes), axes=axes)
        return self._submit(request, request.mode, self._zero)

    def gains(self, request: msg.GainsRequest) -> msg.GainsReply:
        """Set any subset of the gains, all of them within the bounds or none (GainBounds).

        `feedforward=false` drops the model's inertia, Coriolis and damping terms; a profile with
        gravity compensation (velkin's) keeps its gravity term, which holds joint 3 up.
        """
        values = {name: getattr(request, name) for name in BOUNDED}
        changed = {
            name: self._joint_vector(name, vector)
            for name, vector in values.items()
            if vector is not None
        }
        promised, feedforward = self._promised
        if not changed and request.feedforward is None:  # a read
            return gains_reply(self.core, promised, feedforward)
        candidate = promised.with_values(**changed) if changed else promised
        if complaints := self.bounds.violations(candidate, promised):
            raise ServiceError("; ".join(complaints))
        if request.feedforward is not None:
            feedforward = request.feedforward
        self._promised = (candidate, feedforward)
        core = self.core

        def put_in_force() -> None:
            core.gains, core.feedforward = candidate, feedforward

        command_id = core.submit(put_in_force, request.at_sim_time_s)
        return gains_reply(core, candidate, feedforward, command_id=command_id)

    def status(self, _request: msg.StatusRequest) -> msg.StatusReply:
        available = self.kinematics is not None and self.kinematics.available
        return status_reply(self.core, self.loop, kinematics_available=available)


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
    )


def status_reply(core: CoreBase, loop: LoopView, *, kinematics_available: bool) -> msg.StatusReply:
    """What the controller is doing, from its last update and the latest state."""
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
        kinematics_available=kinematics_available,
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
        command_id=core.command_id,
        command_since_s=core.command_since_s,
        pending_commands=core.pending,
    )
