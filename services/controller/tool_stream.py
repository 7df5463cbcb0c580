"""NS/controller/tool: the tool's pose and measured twist at each control update, and the tool
command in force (velkin.schemas.tool.ToolState). Computed after the period's command is sent,
so that it never delays control, and only while something subscribes (controller/loop.py): with
no viewer, recorder or teleop listening, a period costs nothing for it."""

from __future__ import annotations

import time

import numpy as np

from velkin.controller.period import CoreBase
from velkin.controller.tool_tracking import on_rows
from velkin.robot.chain_kinematics import quaternion_from_matrix
from velkin.schemas.controller import ControllerReference
from velkin.schemas.sim import JointState
from velkin.schemas.tool import ToolState


class ToolStream:
    """The tool's state of a chain, one joint state at a time."""

    def __init__(self, core: CoreBase) -> None:
        self.core = core
        self.rigid_body = core.dynamics  # the loop's own model (Pinocchio), on the loop's thread

    def at(self, state: JointState, reference: ControllerReference) -> ToolState:
        """The tool at `state`, under the command `reference` was computed for."""
        q = np.array(state.position, dtype=np.float64)
        pose, jacobian = self.rigid_body.pose_and_jacobian(q)
        twist = jacobian @ np.array(state.velocity, dtype=np.float64)
        command = self.core.command
        commanded = axes = None
        if command.mode == "end_effector_velocity" and command.goal is not None:
            # going to a pose: the goal's own twist now, along its line (0 once there)
            commanded, axes = command.goal.twist(state.sim_time_s).tolist(), list(command.axes)
        elif command.mode == "end_effector_velocity":
            values = on_rows(command.axes, command.values)
            if command.frame == "tool":  # into the base frame's axes, as the measured twist
                values = np.concatenate((pose[:3, :3] @ values[:3], pose[:3, :3] @ values[3:]))
            commanded = values.tolist()
            axes = list(command.axes)
        return ToolState(
            seq=state.seq,
            stamp_ns=time.time_ns(),
            sim_time_s=state.sim_time_s,
            position=pose[:3, 3].tolist(),
            orientation=quaternion_from_matrix(pose[:3, :3]).tolist(),
            twist=twist.tolist(),
            commanded_twist=commanded,
            commanded_axes=axes,
            command_id=reference.command_id,
        )
