"""The controller's queryables: commands, gains and status; each validated, then applied whole."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from velkin.controller.base import CoreBase
from velkin.controller.bounds import BOUNDED, GainBounds, TorqueGainBounds
from velkin.controller.client import KinematicsClient
from velkin.controller.core import ControllerCore
from velkin.controller.law import Gains
from velkin.schemas import controller as msg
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

    def _reply(self) -> msg.CommandReply:
        command = self.core.command
        tool = command.mode == "end_effector_velocity"
        return msg.CommandReply(
            accepted=True,
            mode=command.mode,
            command=list(command.values),
            axes=list(command.axes) if tool else None,
            frame=command.frame if tool else None,
            timeout_s=command.timeout_s,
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
        self.core.set_command("joint_velocity", values, request.timeout_s)
        return self._reply()

    def end_effector_velocity(self, request: msg.EndEffectorVelocityCommand) -> msg.CommandReply:
        axes = request.axes()
        if self.core.profile.law == "pid" and (tuple(axes), request.frame) != (PID_AXES, "world"):
            raise ServiceError(
                f"profile {self.core.profile.name} follows vx, vy, vz in the world frame, all "
                "three: run the controller with --profile computed_torque for other rows or "
                "the tool frame"
            )
        values = [float(getattr(request, axis)) for axis in axes]
        self.core.set_command(
            "end_effector_velocity", values, request.timeout_s, axes=axes, frame=request.frame
        )
        return self._reply()

    def joint_position(self, request: msg.JointPositionCommand) -> msg.CommandReply:
        target = self._joint_vector("position", request.values())
        if (why := self.core.model.outside_limits(target)) is not None:
            raise ServiceError(why)
        self.core.set_command("joint_position", target, None)
        return self._reply()

    def stop(self, _request: msg.StopRequest) -> msg.CommandReply:
        self.core.set_command("stop", self._zero, None)
        return self._reply()

    def mode(self, request: msg.ModeRequest) -> msg.CommandReply:
        if request.mode == "joint_position":
            here = self.core.measured_position()
            if here is None:
                raise ServiceError("no joint state yet: cannot hold a position that is not known")
            self.core.set_command("joint_position", here, None)
        elif request.mode == "end_effector_velocity":  # at rest, the orientation held
            axes = PID_AXES if self.core.profile.law == "pid" else msg.TWIST_AXES
            self.core.set_command(request.mode, [0.0] * len(axes), None, axes=axes)
        else:
            self.core.set_command(request.mode, self._zero, None)
        return self._reply()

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
        candidate = self.core.gains.with_values(**changed) if changed else self.core.gains
        if complaints := self.bounds.violations(candidate, self.core.gains):
            raise ServiceError("; ".join(complaints))
        self.core.gains = candidate
        if request.feedforward is not None:
            self.core.feedforward = request.feedforward
        return gains_reply(self.core)

    def status(self, _request: msg.StatusRequest) -> msg.StatusReply:
        available = self.kinematics is not None and self.kinematics.available
        return status_reply(self.core, self.loop, kinematics_available=available)


def gains_reply(core: CoreBase) -> msg.GainsReply:
    gains: Gains = core.gains
    return msg.GainsReply(
        profile=core.profile.name,
        law=core.profile.law,
        kp=list(gains.kp),
        ki=list(gains.ki),
        kd=list(gains.kd),
        saturation=list(gains.saturation),
        deadband=list(gains.deadband),
        derivative_cutoff_hz=gains.derivative_cutoff_hz,
        feedforward=core.feedforward,
        rate_hz=core.profile.rate_hz,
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
    )
