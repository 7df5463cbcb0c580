"""The PID law's period, without the network: command -> reference -> limits -> effort.

The velkin and original profiles of the 3-joint arm they were tuned for (rrbot). Each period:
read the joint state, form the joint-velocity reference of the mode in force, make it safe
(reference_limits.py), compute efforts (pid_law.py, with feed-forward from the URDF), and say
what was done. The tool mode inverts the kinematics here, in the controller's own process, as
the computed-torque law does: no period waits on another process, so a kinematics service that
is gone or slow never halts the arm. period.py: what every law shares.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import cast

import numpy as np
from numpy.typing import NDArray

from velkin.controller.command import Command
from velkin.controller.gain_bounds import GainBounds
from velkin.controller.gains import Vector, vector
from velkin.controller.period import CoreBase
from velkin.controller.pid_law import PidState, feedforward_terms, pid_step, pid_terms
from velkin.controller.profiles import (
    DEFAULT_ACCELERATION_LIMITS,
    ControllerConfig,
    Profile,
    position_mode,
)
from velkin.controller.reference_limits import (
    SLOWDOWN_MANIPULABILITY,
    Limited,
    effort_budget,
    feedforward_acceleration,
    held_at_end_stops,
    limit_reference,
)
from velkin.controller.tool_line import ToolLine
from velkin.controller.tool_tracking import LINEAR
from velkin.robot.kinematics import Kinematics
from velkin.robot.rigid_body import RigidBody
from velkin.robot.scara_floats import InverseMethod, Planar
from velkin.schemas.controller import ControllerReference, Frame, PidTerms
from velkin.schemas.sim import JointState

Array = NDArray[np.float64]
ZERO: Vector = (0.0, 0.0, 0.0)
#: The tool rows the PID law follows, in the world frame.
PID_AXES = LINEAR


class PidCore(CoreBase):
    """One control period at a time, for whatever mode and gains are in force."""

    def __init__(
        self,
        profile: Profile,
        kinematics: Kinematics,
        dynamics: RigidBody,
        *,
        acceleration_limits: Vector = DEFAULT_ACCELERATION_LIMITS,
        effort_valid_s: float = ControllerConfig.effort_valid_s,
        drive_valid_s: float = ControllerConfig.drive_valid_s,
    ) -> None:
        super().__init__(
            profile,
            kinematics.model,
            dynamics,
            acceleration_limits=acceleration_limits,
            effort_valid_s=effort_valid_s,
            drive_valid_s=drive_valid_s,
        )
        self.kinematics = kinematics
        model = kinematics.model
        self.damping = model.damping
        self.effort_limits = model.effort_limits
        self._pid = PidState.zero()
        self._reference = ZERO
        #: the limiters' own last reference, before the distances' dampers slowed it (the same
        #: without a scene): the ramps go on from it (computed_torque.py's _law_reference)
        self._law_reference = ZERO
        self._line = ToolLine(profile.pose_gain_per_s)  # tool mode: the commanded line
        self._terms: PidTerms | None = None  # what the last effort was made of
        self._acceleration = ZERO  # this update's feed-forward acceleration (applied_acceleration)

    @property
    def tool_axes(self) -> tuple[str, ...]:
        return PID_AXES

    def tool_command_refusal(self, axes: Sequence[str], frame: Frame) -> str | None:
        return None if (tuple(axes), frame) == (PID_AXES, "world") else (
            f"profile {self.profile.name} follows vx, vy, vz in the world frame, all three: run "
            "the controller with --profile computed_torque for other rows or the tool frame"
        )  # fmt: skip

    def pose_goal_refusal(
        self, position: Sequence[float], orientation: Sequence[float] | None
    ) -> str | None:
        """An orientation (the PID follows the position alone), or a position out of reach."""
        if orientation is not None:
            return (
                f"profile {self.profile.name} follows the tool's position alone: run the "
                "controller with --profile computed_torque to give an orientation"
            )
        _, count = self.kinematics.inverse_position(position)
        if int(np.atleast_1d(count)[0]) == 0:
            return f"position {list(position)} is {self.kinematics.reach_error(np.array(position))}"
        return None

    def gain_bounds(self) -> GainBounds:
        accelerations = self.limits.floats.acceleration
        return GainBounds.derive(self.profile, self.model, self.dynamics, accelerations)

    def tool_pose(self, q: Sequence[float]) -> Array:
        pose: Array = self.kinematics.forward_position(q)[1]
        return pose

    def velocity_reference(self) -> Array:
        return np.array(self._reference, dtype=np.float64)

    def applied_acceleration(self, before: Array, dt_s: float) -> Array:  # noqa: ARG002
        """The feed-forward's own acceleration: guarded at the velocity limits."""
        return np.array(self._acceleration, dtype=np.float64)

    def velocity_gains(self, inertia: Array) -> Array:  # noqa: ARG002 (its gains are per joint)
        """The PID's proportional gain on the velocity error, per joint."""
        return np.array(self.gains.kp, dtype=np.float64)

    def _restart_from(self, state: JointState) -> None:
        """Start afresh from a measured state, with nothing to jump from."""
        self._pid = PidState.zero(effort=state.effort)
        within = self._within_velocity_limits(state.velocity)
        self._reference = vector(within) if self.profile.limiters else ZERO
        self._law_reference = self._reference
        self._effort = vector(state.effort)
        self._line.drop()

    def _target(
        self, state: JointState, command: Command, dt_s: float, midway: Planar
    ) -> tuple[Vector, str | None, Vector | None]:
        """The mode's joint-velocity target, why it halted (if it did), and any effort override
        (a tool mode's inverted at the `midway` configuration)."""
        if (why := command.halted(state.sim_time_s)) is not None:
            return ZERO, why, None
        if command.mode == "joint_velocity":
            return command.values, None, None
        if command.mode == "end_effector_velocity":
            method = cast(InverseMethod, self.profile.inverse_method)  # PID profiles: no qp
            position = self.kinematics.tool_position(state.position)
            velocity: Sequence[float]
            if command.goal is not None:
                goal = command.goal.linear_velocity(np.array(position), state.sim_time_s)
                velocity = goal.tolist()
            else:
                pull = self._line.pull(position, command, dt_s)
                velocity = [v + p for v, p in zip(command.values, pull, strict=True)]
            try:
                return midway.joint_velocity(velocity, method=method), None, None
            except ValueError as error:  # Singular: the exact method at a singular configuration
                self.statistics.kinematics_failures += 1
                return ZERO, f"kinematics: {error}", None
        if command.mode == "joint_position":
            target, effort = position_mode(self.profile, command.values, state)
            return target, None, effort
        return ZERO, None, None

    def _approach_rate(self, q: Sequence[float], target: Vector, manipulability: float) -> float:
        """dw/dt along the target, computed only near a singularity where it matters."""
        if manipulability >= SLOWDOWN_MANIPULABILITY:
            return 0.0
        gradient = self.kinematics.manipulability_gradient(q).tolist()
        return float(sum(g * v for g, v in zip(gradient, target, strict=True)))

    def _control(self, state: JointState, dt_s: float) -> ControllerReference:
        """One control update: target, safe reference, effort; what it came from."""
        command = self.command
        q = state.position
        midway = self.kinematics.at(self.midway(state))
        # the command's joint step (zero once halted: a timeout, no kinematics)
        target, halted, effort_override = self._target(state, command, dt_s, midway)
        manipulability = self.kinematics.at(q).manipulability
        tool_mode = command.mode == "end_effector_velocity"
        # the limits: singularity, position, velocity, acceleration, the effort budget
        reference, limiters, self._ramp_target = self._safe_reference(
            q, target, manipulability, dt_s, tool_mode=tool_mode
        )
        self._law_reference = reference
        if self.collisions is not None:  # kept clear of the arm itself and the scene
            metric = lambda: self.dynamics.jacobian(q)[:3] if tool_mode else None  # noqa: E731
            kept = self._clear(np.array(reference), np.array(q, dtype=np.float64), dt_s, metric)
            if kept.binding:
                reference, self._ramp_target = vector(kept.qdot.tolist()), kept.qdot.tolist()
                limiters = [*limiters, *kept.binding]
        # the effort: PID plus feed-forward toward it (no deadband hold while braking)
        braking = command.mode == "stop" or halted is not None
        effort = self._effort_for(state, reference, dt_s, effort_override, braking=braking)
        self._reference, self._effort = reference, effort
        tool_reference = list(midway.tool_velocity(reference)) if tool_mode else None
        # the tool's line moves on as the reference followed it (dropped once halted)
        self._line.move_on(command, tool_reference, halted=halted is not None, limiters=limiters)
        return self._reference_message(
            state, command, reference, effort, manipulability=manipulability,
            singular=manipulability < SLOWDOWN_MANIPULABILITY, limiters=limiters, halted=halted,
            tool=(tool_reference, None), terms=self._terms,
        )  # fmt: skip

    def _safe_reference(
        self,
        q: Sequence[float],
        target: Vector,
        manipulability: float,
        dt_s: float,
        *,
        tool_mode: bool,
    ) -> Limited:
        """The target made safe by the limiters (the original profile has none)."""
        if not self.profile.limiters:
            return Limited(target, [], target)
        return limit_reference(
            target,
            self._law_reference,
            position=q,
            manipulability=manipulability,
            approach_rate=self._approach_rate(q, target, manipulability) if tool_mode else None,
            dt_s=dt_s,
            limits=self.limits,
            budget=effort_budget(
                self.dynamics,
                self.damping,
                position=q,
                previous=self._law_reference,
                ceilings=(self.gains.saturation, self.effort_limits),
            ),
            jerk=self.jerk,
        )

    def _feedforward(
        self, state: JointState, reference: Vector, dt_s: float
    ) -> tuple[Vector, Vector]:
        """The reference's acceleration over the period (guarded), and the model's effort for
        it (keeping the gravity term, the effort safe to hold)."""
        acceleration = tuple(
            [(new - old) / dt_s for new, old in zip(reference, self._reference, strict=True)]
        )
        if self.profile.limiters:
            acceleration = feedforward_acceleration(state.velocity, acceleration, dt_s, self.limits)
        feedforward, self._static_effort = feedforward_terms(
            self.dynamics,
            self.damping,
            position=state.position,
            velocity=reference,
            acceleration=acceleration,
            dynamic=self.feedforward,
            gravity=self.feedforward or self.profile.gravity_compensation,
        )
        return acceleration, feedforward

    def _effort_for(
        self,
        state: JointState,
        reference: Vector,
        dt_s: float,
        effort_override: Vector | None,
        *,
        braking: bool,
    ) -> Vector:
        """PID on the velocity error plus feed-forward; finite, saturated, end stops applied.
        The feed-forward carries the arm to this reference over the period, so the PID takes
        the arm against the last one (against this one, it pushed each joint on by kp / m of a
        period's ramp, unequally, and bent Task 3's start off its line)."""
        acceleration, feedforward = self._feedforward(state, reference, dt_s)
        carried = self._reference if self.feedforward else reference
        # the last update's acceleration, which period.py keeps for the drives (0 after a restart)
        carried_rate = vector(self._reference_acceleration) if self.feedforward else None
        effort, self._pid = pid_step(
            self.gains,
            self._pid,
            reference=carried,
            velocity=state.velocity,
            feedforward=feedforward,
            dt_s=dt_s,
            reference_acceleration=carried_rate,
            hold_in_deadband=not braking,
        )
        self._acceleration = acceleration
        self._terms = pid_terms(self.gains, self._pid, carried, state.velocity, feedforward)
        if not all(map(math.isfinite, effort)):  # never send what the simulator cannot take
            self.statistics.nonfinite_efforts += 1
            effort = self._effort
        if effort_override is not None:
            self._terms = None
            effort = vector(
                min(max(e, -s), s)
                for e, s in zip(effort_override, self.gains.saturation, strict=True)
            )
        hold = self.gains.end_stop_effort_n
        return (
            effort if hold is None else held_at_end_stops(effort, state.position, hold, self.limits)
        )
