"""The controller's queryables: commands, gains and status. Each command or gains change is
validated when it comes (an error reply says what is wrong), then submitted whole to the loop,
which puts it in force at the first control update at or after its at_sim_time_s
(velkin.controller.period.CoreBase.submit); the reply names it by its number. What a law accepts
(tool rows and frames, pose goals, gains) the law answers itself (CoreBase): no handler knows
which law it serves."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from velkin.controller.gain_bounds import BOUNDED, GainCheck
from velkin.controller.period import CoreBase
from velkin.controller.replies import IdleLoop, LoopView, gains_reply, status_reply
from velkin.controller.schedule import Promise, ScheduleFull
from velkin.controller.tool_goal import ToolGoal
from velkin.schemas import controller as msg
from velkin.schemas.base import Scheduled
from velkin.transport.rpc import ServiceError


class ControllerHandlers:
    """The command queryables; each validates, then replaces the command or gains atomically."""

    def __init__(
        self,
        core: CoreBase,
        *,
        loop: LoopView | None = None,
    ) -> None:
        self.core = core
        self.loop: LoopView = loop or IdleLoop()
        self.bounds: GainCheck = core.gain_bounds()
        if complaints := self.bounds.violations(core.gains):  # as given on the command line
            raise ValueError(f"unsafe gains for this robot: {'; '.join(complaints)}")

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
        command_id = self._queue(
            apply or (lambda: core.set_command(mode, values, timeout_s, axes=axes, frame=frame)),
            at,
            always=mode == "stop" and at is None,  # a stop now is never refused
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

    def _queue(
        self,
        apply: Callable[[], object],
        at_sim_time_s: float | None,
        *,
        promise: Promise | None = None,
        always: bool = False,
    ) -> int:
        """Submit to the core's schedule; a ServiceError when it is full."""
        try:
            return self.core.schedule.submit(apply, at_sim_time_s, promise=promise, always=always)
        except ScheduleFull as error:
            raise ServiceError(str(error)) from None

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
        if (why := self.core.tool_command_refusal(axes, request.frame)) is not None:
            raise ServiceError(why)
        values = [float(getattr(request, axis)) for axis in axes]
        return self._submit(
            request, "end_effector_velocity", values, request.timeout_s, axes=axes,
            frame=request.frame,
        )  # fmt: skip

    def end_effector_pose(self, request: msg.EndEffectorPoseCommand) -> msg.CommandReply:
        """Go to a tool position (orientation) along a straight line, then hold it: a tool mode
        whose velocity the goal gives each period (velkin.controller.tool_goal)."""
        core = self.core
        if (why := core.pose_goal_refusal(request.position, request.orientation)) is not None:
            raise ServiceError(why)
        if core.last_state is None:
            raise ServiceError("no joint state yet: where the line starts is not known")
        axes = core.tool_axes
        mode: msg.Mode = "end_effector_velocity"  # a tool mode, its velocity the goal's

        def go() -> None:
            state = core.last_state
            assert state is not None  # the loop has one at any control update
            goal = ToolGoal.toward(
                core.tool_pose(state.position), request.position, request.orientation,
                request.speed, state.sim_time_s,
            )  # fmt: skip
            core.set_command(mode, [0.0] * len(axes), None, axes=axes, goal=goal)

        return self._submit(request, mode, [0.0] * len(axes), axes=axes, apply=go)

    def joint_position(self, request: msg.JointPositionCommand) -> msg.CommandReply:
        target = self._joint_vector("position", request.values())
        if (why := self.core.model.outside_limits(target)) is not None:
            raise ServiceError(why)
        return self._submit(request, "joint_position", target)

    def stop(self, request: msg.StopRequest) -> msg.CommandReply:
        """Stop; one for now also cancels every command and gains change scheduled ahead."""
        cancelled = []
        if request.at_sim_time_s is None:
            cancelled = self.core.schedule.cancel(scheduled_before=math.inf)
        reply = self._submit(request, "stop", self._zero)
        reply.cancelled = cancelled
        return reply

    def cancel(self, request: msg.CancelRequest) -> msg.CancelReply:
        """Cancel pending commands and gains changes: those named, or all."""
        cancelled = self.core.schedule.cancel(request.command_ids)
        return msg.CancelReply(cancelled=cancelled, pending_commands=self.core.pending)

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
            axes = core.tool_axes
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
        promised, feedforward = self._promised()
        if not changed and request.feedforward is None:  # a read
            return gains_reply(self.core, promised, feedforward)
        candidate = promised.with_values(**changed) if changed else promised
        if complaints := self.bounds.violations(candidate, promised):
            raise ServiceError("; ".join(complaints))
        if request.feedforward is not None:
            feedforward = request.feedforward
        core = self.core

        def put_in_force() -> None:
            core.gains, core.feedforward = candidate, feedforward

        command_id = self._queue(
            put_in_force, request.at_sim_time_s, promise=(candidate, feedforward)
        )
        return gains_reply(core, candidate, feedforward, command_id=command_id)

    def _promised(self) -> Promise:
        """The gains once every pending change is in force: the next change builds on them."""
        return self.core.schedule.last_promise() or (self.core.gains, self.core.feedforward)

    def status(self, _request: msg.StatusRequest) -> msg.StatusReply:
        return status_reply(self.core, self.loop)
