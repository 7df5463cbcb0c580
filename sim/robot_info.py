"""What the simulator says about its robot: one line for its log, and `sim/robot`'s reply."""

from __future__ import annotations

from typing import cast

from velkin.robot.model import RobotModel
from velkin.schemas import sim as msg
from velkin.schemas.sim import JointKind
from velkin.sim.config import PHYSICS_STEP_S, SimConfig


def describe(model: RobotModel) -> str:
    """One line naming the robot, its chain and its locked joints."""
    locked = ", ".join(f"{j.name} at {j.position:g} ({j.reason})" for j in model.locked)
    return (
        f"robot {model.name}: {len(model.joints)} joints ({', '.join(model.joint_names)}), "
        f"base {model.base_link}, tool {model.tool_link}, locked: {locked or 'none'}"
    )


def robot_reply(
    model: RobotModel, config: SimConfig, robot_flags: list[str] | None = None
) -> msg.RobotReply:
    """The robot's description, from the URDF (and the flags that chose it)."""
    return msg.RobotReply(
        name=model.name,
        joints=[
            msg.JointInfo(
                name=j.name,
                type=cast(JointKind, j.type),  # actuated joints are never "fixed"
                lower=j.lower,
                upper=j.upper,
                velocity_limit=j.velocity_limit,
                effort_limit=j.effort_limit,
                damping=j.damping,
            )
            for j in model.joints
        ],
        base_link=model.base_link,
        tool_link=model.tool_link,
        locked=[
            msg.LockedJointInfo(
                name=j.name, type=cast(JointKind, j.type), position=j.position, reason=j.reason
            )
            for j in model.locked
        ],
        urdf_sha256=model.urdf_sha256,
        clock=config.clock,
        period_s=config.period_s,
        physics_step_s=PHYSICS_STEP_S,
        urdf=model.urdf_text,
        robot_flags=list(robot_flags or []),
    )
