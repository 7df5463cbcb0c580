"""The controller's queryables: commands, gains and status; each validated, then applied whole."""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import numpy as np

from velkin.controller.client import KinematicsClient
from velkin.controller.core import (
    ZERO,
    ControllerCore,
)
from velkin.controller.law import Gains
from velkin.schemas import controller as msg
from velkin.transport.rpc import ServiceError


class ControllerHandlers:
    """The command queryables; each validates, then replaces the command or gains atomically."""

    def __init__(
        self,
        core: ControllerCore,
        kinematics: KinematicsClient | None = None,
        *,
        fresh: Callable[[], bool] = lambda: False,
    ) -> None:
        self.core = core
        self.kinematics = kinematics
        self.fresh = fresh  # whether a joint state arrived within stale_after_s (the loop knows)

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
        limits = self.core.limits
        for i, value in enumerate(target):
            if not limits.lower[i] <= value <= limits.upper[i]:
                name = self.core.kinematics.model.joint_names[i]
                raise ServiceError(
                    f"q{i + 1} = {value} is outside {name}'s limits "
                    f"[{limits.lower[i]}, {limits.upper[i]}]"
                )

    def stop(self, request: msg.StopRequest) -> msg.CommandReply:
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
        values = {
            name: cast(list[float], getattr(request, name))
            for name in ("kp", "ki", "kd", "saturation", "deadband")
            if getattr(request, name) is not None
        }
        for name, vector in values.items():
            assert vector is not None
            if any(v < 0 for v in vector) or (name == "saturation" and any(v == 0 for v in vector)):
                bound = "> 0" if name == "saturation" else ">= 0"
                raise ServiceError(f"`{name}` must be {bound} for every joint, got {vector}")
        if values:
            self.core.gains = self.core.gains.with_values(**values)
        if request.feedforward is not None:
            self.core.feedforward = request.feedforward
        return gains_reply(self.core)

    def status(self, request: msg.StatusRequest) -> msg.StatusReply:
        available = self.kinematics is not None and self.kinematics.available
        return status_reply(self.core, fresh=self.fresh(), kinematics_available=available)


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
    core: ControllerCore, *, fresh: bool, kinematics_available: bool
) -> msg.StatusReply:
    snap, command, statistics = core.snapshot, core.command, core.statistics
    state = snap.state
    compute = np.array(statistics.compute_s) if statistics.compute_s else np.zeros(1)
    return msg.StatusReply(
        profile=core.profile.name,
        mode=command.mode,
        command=list(command.values),
        command_timeout_s=command.timeout_s,
        state_fresh=fresh,
        kinematics_available=kinematics_available,
        seq=None if state is None else state.seq,
        sim_time_s=None if state is None else state.sim_time_s,
        position=None if state is None else state.position,
        velocity=None if state is None else state.velocity,
        reference_joint_velocity=list(snap.reference),
        reference_end_effector_velocity=None
        if snap.tool_reference is None
        else list(snap.tool_reference),
        effort=list(snap.effort),
        manipulability=snap.manipulability,
        singular=snap.manipulability is not None
        and snap.manipulability < core.limits.slowdown_manipulability,
        limiters=list(snap.limiters),
        halted_because=snap.halted_because,
        loop=msg.LoopStatistics(
            updates=statistics.updates,
            states_received=statistics.states_received,
            rate_hz=statistics.rate_hz(),
            compute_median_us=float(np.median(compute) * 1e6),
            compute_max_us=float(compute.max() * 1e6),
            kinematics_failures=statistics.kinematics_failures,
        ),
    )
