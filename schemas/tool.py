"""The tool, each control period: where it is, how it moves, and what it was told (the original
published the tool pose with every joint state, and /end_effector_velocities)."""

from __future__ import annotations

from velkin.schemas.base import Message, StampNs, Topic, Vector3, Vector4, Vector6


class ToolState(Message, kw_only=True):
    """The tool frame at one joint state, in the base link's frame: its pose (FK of the measured
    q), its measured twist (J(q) qdot: vx, vy, vz m/s, wx, wy, wz rad/s) and, in a tool mode,
    the command (the rows it names; 0 in the free rows)."""

    seq: int  # the joint state it is of
    stamp_ns: StampNs
    sim_time_s: float
    position: Vector3  # m
    orientation: Vector4  # quaternion x, y, z, w (w >= 0)
    twist: Vector6
    #: tool modes: vx..wz in the base frame's axes, 0 where free (a tool-frame command turned
    #: into the base frame, its free rows 0 in the tool's axes); going to a pose
    #: (end_effector_pose), the goal's own twist at that time
    commanded_twist: Vector6 | None = None
    commanded_axes: list[str] | None = None  # the rows the command names, in its own frame
    command_id: int = 0  # the command in force (ControllerReference.command_id)


TOOL = Topic("controller/tool", ToolState)
