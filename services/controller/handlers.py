"""The controller's queryables: commands, gains and status; each validated, then applied whole."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from velkin.controller.bounds import BOUNDED, GainBounds
from velkin.controller.client import KinematicsClient
from velkin.controller.core import (
    ZERO,
    ControllerCore,
)
from velkin.controller.law import Gains
from velkin.schemas import controller as msg
from velkin.transport.rpc import ServiceError


class LoopView(Protocol):
    """What the status reports of the loop that feeds the core."""

    @property
    def fresh(self) -> bool: ...  # a joint state arrived within stale_after_s

    @property
    def skipped(self) -> int: ...  # states passed over to answer a newer one

    @property
    def rejected(self) -> int: ...  # states ignored: undecodable, or not from the live simulator


@dataclass
class IdleLoop:
    """No loop (a core driven directly, as in tests)."""

    fresh: bool = False
    skipped: int = 0
    rejected: int = 0


class ControllerHandlers:
    """The command queryables; each validates, then replaces the command or gains atomically."""

    def __init__(
        self,
        core: ControllerCore,
        kinematics: KinematicsClient | None = None,
        *,
        loop: LoopView | None = None,
    ) -> None:
        self.core = core
        self.kinematics = kinematics
        self.loop: LoopView = loop or IdleLoop()
        self.bounds = GainBounds.derive(
            core.profile, core.kinematics.model, core.dynamics, core.limits.acceleration
        )
        if complaints := self.bounds.violations(core.gains):  # as given on the command line
            raise ValueError(f"unsafe gains for this robot: {'; '.join(complaints)}")

    def _reply(self) -> msg.CommandReply:
        command = self.core.command
        return msg.CommandReply(
            accepted=True,
            mode=command.mode,
            command=list(command.values),
            timeout_s=command.timeout_s,
        )

    def joint_velocity(self, request: msg.JointVelocityCommand) -> msg.CommandReply:
        self.core.set_command(
            "joint_velocity", (request.vq1, request.vq2, request.vq3), request.timeout_s
        )
        return self._reply()

    def end_effector_velocity(self, request: msg.EndEffectorVelocityCommand) -> msg.CommandReply:
        self.core.set_command(
            "end_effector_velocity", (request.vx, request.vy, request.vz), request.timeout_s
        )
        return self._reply()

    def joint_position(self, request: msg.JointPositionCommand) -> msg.CommandReply:
        target = (request.q1, request.q2, request.q3)
        self._check_reachable(target)
        self.core.set_command("joint_position", target, None)
        return self._reply()

    def _check_reachable(self, target: tuple[float, float, float]) -> None:
        if (why := self.core.kinematics.model.outside_limits(target)) is not None:
            raise ServiceError(why)

    def stop(self, _request: msg.StopRequest) -> msg.CommandReply:
        self.core.set_command("stop", ZERO, None)
        return self._reply()

    def mode(self, request: msg.ModeRequest) -> msg.CommandReply:
        if request.mode == "joint_position":
            here = self.core.measured_position()
            if here is None:
                raise ServiceError("no joint state yet: cannot hold a position that is not known")
            self.core.set_command("joint_position", here, None)
        else:
            self.core.set_command(request.mode, ZERO, None)
        return self._reply()

    def gains(self, request: msg.GainsRequest) -> msg.GainsReply:
        """Set any subset of the gains, all of them within the bounds or none (GainBounds).

        `feedforward=false` drops the model's inertia, Coriolis and damping terms; a profile with
        gravity compensation (velkin's) keeps its gravity term, which holds joint 3 up.
        """
        values = {name: getattr(request, name) for name in BOUNDED}
        changed = {name: vector for name, vector in values.items() if vector is not None}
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


def gains_reply(core: ControllerCore) -> msg.GainsReply:
    gains: Gains = core.gains
    return msg.GainsReply(
        profile=core.profile.name,
        kp=list(gains.kp),
        ki=list(gains.ki),
        kd=list(gains.kd),
        saturation=list(gains.saturation),
        deadband=list(gains.deadband),
        derivative_cutoff_hz=gains.derivative_cutoff_hz,
        feedforward=core.feedforward,
        rate_hz=core.profile.rate_hz,
    )


def status_reply(
    core: ControllerCore, loop: LoopView, *, kinematics_available: bool
) -> msg.StatusReply:
    """What the controller is doing, from its last update and the latest state."""
    last, state, command = core.last_reference, core.last_state, core.command
    counters = core.statistics
    zeros = [0.0] * len(command.values)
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
        position=None if state is None else state.position,
        velocity=None if state is None else state.velocity,
        reference_joint_velocity=[0.0] * len(command.values)
        if last is None
        else last.joint_velocity,
        reference_end_effector_velocity=None if last is None else last.end_effector_velocity,
        effort=zeros if last is None else last.effort,
        manipulability=manipulability,
        singular=manipulability is not None
        and manipulability < core.limits.slowdown_manipulability,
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
        ),
    )
