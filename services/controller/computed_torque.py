"""The computed-torque law for any serial arm, without the network: command -> QP -> effort.

Each period, from the joint state:
- the reference r (joint velocities for the end of the period): in the tool mode, the QP of
  velkin.robot.diffik on the commanded rows (plus the pose error, tool_tracking.py), with the
  Jacobian halfway through the period (CoreBase.midway), within every joint's position,
  velocity and acceleration limits, scaled along the command where it cannot be met; in the
  joint modes, the target clipped joint by joint into the same bounds
  (velkin.robot.joint_bounds). Under jerk limits the QP's bounds leave the acceleration out,
  and jerk_limits.py's ramp takes the reference there;
- the effort toward it, from the URDF's dynamics (torque_effort.py):

      effort = M(q) (a_ref + Kv e + Ki integral(e)) + C(q, qdot) qdot + g(q) + D qdot

  With the model exact, e shrinks by (1 - Kv dt) each period: Kv and Ki are in 1/s and 1/s^2,
  the same for every arm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from velkin.controller.command import Command
from velkin.controller.gain_bounds import ComputedTorqueGainBounds
from velkin.controller.gains import Vector, vector
from velkin.controller.jerk_limits import ramped_within
from velkin.controller.keep_clear import tool_rows
from velkin.controller.period import CoreBase
from velkin.controller.profiles import POSE_GAIN_PER_S, Profile
from velkin.controller.tool_tracking import (
    PoseTarget,
    followed_twist,
    frame_rotation,
    on_rows,
)
from velkin.controller.torque_effort import TorqueEffort
from velkin.robot.diffik import (
    AXES,
    SINGULAR,
    Posture,
    Problem,
    Solution,
    solve_qp,
)
from velkin.robot.joint_bounds import limit_joint_velocity
from velkin.robot.model import RobotModel
from velkin.robot.rigid_body import RigidBody
from velkin.schemas.controller import JERK_LIMIT, ControllerReference, Frame
from velkin.schemas.sim import JointState

Array = NDArray[np.float64]
#: The QP's price of null-space motion (m^2/rad^2 per |twist|^2, velkin.robot.diffik): a redundant
#: arm reconfigures only where that buys real speed along the command, not a crawl at a limit.
NULLSPACE_DAMPING = 0.1


class ComputedTorqueCore(CoreBase):
    """One control period at a time of the computed-torque law, for any chain."""

    _scale: float | None = None  # the last update's share of the twist (a tool mode's)

    def __init__(
        self,
        profile: Profile,
        model: RobotModel,
        dynamics: RigidBody,
        *,
        acceleration_limits: tuple[float, ...],
        effort_valid_s: float,
        drive_valid_s: float,
    ) -> None:
        super().__init__(
            profile,
            model,
            dynamics,
            acceleration_limits=acceleration_limits,
            effort_valid_s=effort_valid_s,
            drive_valid_s=drive_valid_s,
        )
        count = len(model.joints)
        self.damping = np.array(model.damping)
        self._reference = np.zeros(count)
        #: the law's own last reference, before the distances' dampers slowed it (the same
        #: without a scene): its ramps go on from it, so that a damper that takes a direction
        #: away leaves the rest of the command to ramp up as it would
        self._law_reference = self._reference
        self.torque = TorqueEffort(dynamics, self.damping)
        self._pose_target: PoseTarget | None = None
        self._correction = np.zeros(6)  # the last update's pull onto the pose target (world)
        self._target_for: tuple[tuple[str, ...], str] | None = None  # its rows and frame
        self._posture = Posture(np.zeros(count))  # where the null space drifts toward
        #: the tool command in force, and its twist (6,)
        self._twist: tuple[Command | None, Array] = (None, np.zeros(6))

    @property
    def tool_axes(self) -> tuple[str, ...]:
        return AXES

    def tool_command_refusal(self, axes: Sequence[str], frame: Frame) -> str | None:
        del axes, frame  # the QP follows any rows, in either frame
        return None

    def pose_goal_refusal(
        self, position: Sequence[float], orientation: Sequence[float] | None
    ) -> str | None:
        del position, orientation  # one out of reach is followed as far as it goes (the QP)
        return None

    def gain_bounds(self) -> ComputedTorqueGainBounds:
        return ComputedTorqueGainBounds.derive(self.profile, self.model)

    def velocity_reference(self) -> Array:
        return self._reference

    def velocity_gains(self, inertia: Array) -> Array:
        """Kv (1/s) times each joint's effective inertia: the law's M(q) Kv, joint by joint."""
        result: Array = self.torque.gain_vectors(self.gains)[0] * inertia
        return result

    def _restart_from(self, state: JointState) -> None:
        self._reference = self._within_velocity_limits(state.velocity)
        self._law_reference = self._reference
        self.torque.restart()
        self._effort = vector(state.effort)
        self._pose_target = None
        self._scale = None

    def tool_pose(self, q: Sequence[float]) -> Array:
        return self.dynamics.tool_pose(q)

    def _control(self, state: JointState, dt_s: float) -> ControllerReference:
        command = self.command
        q = np.array(state.position, dtype=np.float64)
        qdot = np.array(state.velocity, dtype=np.float64)
        pose = self.dynamics.tool_pose(q)
        jacobian = self.dynamics.jacobian(np.array(self.midway(state)))
        halted = command.halted(state.sim_time_s)
        scale: float | None = None
        unfollowed: list[float] | None = None
        if command.mode == "end_effector_velocity" and halted is None:
            solution, residual = self._tool_reference(
                command, q, (pose, jacobian), dt_s, sim_time_s=state.sim_time_s
            )
            reference, limiters, scale = solution.qdot, list(solution.active), solution.scale
            sigma = solution.singular_values  # of the controlled rows, from the QP's own SVD
            unfollowed, self._ramp_target = residual.tolist(), self._ramp_end(solution)
        else:
            self._pose_target = None
            target = self._joint_target(command, q, halted)
            lead = None if self.jerk is None else self.jerk.lead_s
            reference, limiters = limit_joint_velocity(
                target, self.limits, q, self._law_reference, dt_s, ramp_lead_s=lead
            )
            self._ramp_target, self._scale = target.tolist(), None
            sigma = np.asarray(np.linalg.svd(jacobian, compute_uv=False), dtype=np.float64)
        reference, limiters = self._shaped(
            reference, limiters, q, dt_s, frame=(command, pose, jacobian, halted)
        )
        self._reference, self._effort = reference, self._effort_toward(q, qdot, reference, dt_s)
        twist = (jacobian @ reference).tolist()
        return self._reference_message(
            state, command, reference.tolist(), self._effort,
            manipulability=math.prod(sigma.tolist()), singular=SINGULAR in limiters,
            limiters=limiters, halted=halted, tool=(twist[:3], twist[3:]),
            scale=scale, unfollowed=unfollowed,
        )  # fmt: skip

    def _shaped(
        self,
        reference: Array,
        limiters: list[str],
        q: Array,
        dt_s: float,
        *,
        frame: tuple[Command, Array, Array, str | None],
    ) -> tuple[Array, list[str]]:
        """The law's reference through the jerk-limited ramp (jerk_limits.py, where there are
        jerk limits), then kept clear (keep_clear.py), and the limiters that shaped it; where
        either did, the tool's pose target moves as the tool does (`frame`: the command, the
        tool's pose and Jacobian, why the command halted)."""
        command, pose, jacobian, halted = frame
        if self.jerk is not None:  # the jerk-limited ramp toward that
            self._ramp_target, bounds = reference.tolist(), (self.limits, q, dt_s)
            tool_mode = command.mode == "end_effector_velocity" and halted is None
            reference, ramp = ramped_within(
                self.jerk, reference, self._law_reference, bounds=bounds, synchronized=tool_mode
            )
            limiters = list(dict.fromkeys([*limiters, *ramp]))
            if JERK_LIMIT in ramp:
                self._follow_the_tool(jacobian @ reference)
        self._law_reference = reference
        if self.collisions is not None:  # kept clear of the arm itself and the scene
            rows = lambda: tool_rows(command, pose, jacobian, halted)  # noqa: E731 (asked late)
            kept = self._clear(reference, q, dt_s, rows)
            if kept.binding:
                reference, limiters = kept.qdot, [*limiters, *kept.binding]
                self._ramp_target = reference.tolist()
                self._follow_the_tool(jacobian @ reference)
        return reference, limiters

    def _follow_the_tool(self, twist: Array) -> None:
        """The pose target moves on at the tool's `twist`, less its pull back (no wound-up part
        of a command a ramp or a damper held back, and nothing taken back faster than asked)."""
        if self._pose_target is not None:
            self._pose_target.rate = twist - self._correction

    def _effort_toward(self, q: Array, qdot: Array, reference: Array, dt_s: float) -> Vector:
        """torque_effort.py's effort toward `reference`; the last one where the model gives no
        finite one (never sent what the simulator cannot take)."""
        law = (self.gains, self.feedforward)
        effort = self.torque.toward(law, (q, qdot), (self._reference, reference), dt_s)
        if not np.isfinite(effort).all():
            self.statistics.nonfinite_efforts += 1
            return self._effort
        self._static_effort = vector(self.dynamics.gravity(q))
        return vector(effort)

    def _ramp_end(self, solution: Solution) -> list[float] | None:
        """Where the tool's ramp ends: the velocity this update's step reaches, carried on, at
        the twist's scale cap; r where the scale does not rise; None at a command's first."""
        before, self._scale = self._scale, solution.scale
        if before is None or solution.scale <= before:
            return None if before is None else solution.qdot.tolist()
        share = (solution.scale_cap - before) / (solution.scale - before)
        previous, reached = self._law_reference.tolist(), solution.qdot.tolist()  # r_prev, r
        return [old + (new - old) * share for old, new in zip(previous, reached, strict=True)]

    def _joint_target(self, command: Command, q: Array, halted: str | None) -> Array:
        """The joint modes' velocity target (zero once halted or stopped)."""
        if halted is not None or command.mode in ("stop", "end_effector_velocity"):
            return np.zeros_like(q)
        values = np.array(command.values, dtype=np.float64)
        if command.mode == "joint_position":
            toward: Array = self.profile.position_gain * (values - q)
            return toward
        return values

    def _tool_reference(
        self,
        command: Command,
        q: Array,
        pose_and_jacobian: tuple[Array, Array],
        dt_s: float,
        *,
        sim_time_s: float,
    ) -> tuple[Solution, Array]:
        """The QP's solution for the command's rows, in its frame, and its residual on all six
        rows (0 on the free ones)."""
        pose, jacobian = pose_and_jacobian
        # One target while tool commands on the same rows and frame follow each other (a
        # teleoperator streaming twists): what a transition leaves is taken back, never kept.
        rows = (command.axes, command.frame)
        if self._pose_target is None or self._target_for != rows:
            self._pose_target = PoseTarget.start(pose, command.axes)
            self._target_for, self._posture = rows, Posture(q.copy())
        else:
            self._pose_target.move_on(dt_s)
        twist = self._twist_of(command, self._pose_target, sim_time_s)
        # a goal is held at its own gain, whatever the profile's line gain (as under the PID)
        gain = self.profile.pose_gain_per_s if command.goal is None else POSE_GAIN_PER_S
        correction, framed = gain * self._pose_target.error(pose), jacobian
        self._correction = correction  # world: what a damper's target rate leaves out
        to_frame = frame_rotation(pose, command.frame)  # None in the world frame
        if to_frame is not None:
            correction, framed = to_frame @ correction, to_frame @ jacobian
        solution = solve_qp(
            Problem(
                jacobian=framed,
                twist=twist + correction,
                axes=command.axes,
                q=q,
                qdot_prev=self._law_reference,
                dt_s=dt_s,
                limits=self.limits,
                posture=self._posture,
                nullspace_damping=NULLSPACE_DAMPING,
                ramp_lead_s=None if self.jerk is None else self.jerk.lead_s,
            )
        )
        residual = on_rows(solution.axes, solution.residual)
        self._pose_target.rate = followed_twist(
            solution, residual, twist, to_frame, moves=command.goal is None
        )
        return solution, residual

    def _twist_of(self, command: Command, target: PoseTarget, sim_time_s: float) -> Array:
        """The command's twist (6,); under a goal the goal's, the pose target put on its point
        (along its line, then held)."""
        goal = command.goal
        if goal is not None:
            target.position, target.rotation = goal.point(sim_time_s), goal.rotation(sim_time_s)
            return goal.twist(sim_time_s)
        if self._twist[0] is not command:  # a command is replaced whole: its twist made once
            self._twist = (command, on_rows(command.axes, command.values))
        return self._twist[1]
