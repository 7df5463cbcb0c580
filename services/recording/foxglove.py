"""What Foxglove needs to show a recording's arm from the file alone, derived by the recorder.

- `/tf` (foxglove.FrameTransforms), one message per joint state: every joint of the URDF as the
  transform from its parent link to its child link, as robot_state_publisher would give it. The
  chain's joints are at the state's positions, the held ones (fingers, mimic joints, other
  branches) where velkin holds them (RobotModel.locked), the fixed ones where they are fixed.
  Composing them from the base link gives every link where velkin's kinematics puts it.
- `/robot_description` (std_msgs/msg/String), once: the URDF, its meshes at absolute paths when
  they resolve on the recording machine, so that Foxglove's URDF layer draws the arm on `/tf`.
- `/commanded_twist` (foxglove.SceneUpdate), one per controller/tool message: an arrow at the
  tool along the commanded linear velocity, ARROW_M_PER_M_S long per m/s (none in joint modes).

Timestamps are the joint state's (tool state's) stamp_ns, which is also its publish_time, so
that Foxglove's playback clock (log time) looks the transforms up where they were taken.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

import msgspec
import numpy as np
from numpy.typing import NDArray

from velkin.robot.joint import Joint
from velkin.robot.model import RobotModel
from velkin.robot.selection import described_model
from velkin.robot.tree_poses import TreePoses
from velkin.schemas import sim
from velkin.schemas.tool import ToolState

Array = NDArray[np.float64]

TF_TOPIC = "/tf"
ROBOT_DESCRIPTION_TOPIC = "/robot_description"
COMMANDED_TWIST_TOPIC = "/commanded_twist"
FRAME_TRANSFORMS = "foxglove.FrameTransforms"
SCENE_UPDATE = "foxglove.SceneUpdate"
STRING = "std_msgs/msg/String"

ARROW_M_PER_M_S = 1.0  # the arrow's length per m/s of commanded tool speed
ARROW_SHAFT_DIAMETER_M = 0.01
ARROW_HEAD_M = 0.03
ARROW_COLOUR = {"r": 1.0, "g": 0.55, "b": 0.1, "a": 1.0}
STILL_SPEED_M_S = 1e-9  # slower than this, no arrow: it has no direction
MAX_NS = 1 << 63  # a stamp beyond (or below 0) is no time: no /tf for it, an arrow at its bound


class Positions(Protocol):
    """What /tf needs of a joint state (velkin.schemas.sim.JointState has it)."""

    stamp_ns: int
    name: list[str]
    position: list[float]


def timestamp(stamp_ns: int) -> dict[str, int]:
    """foxglove `time`: seconds and nanoseconds since the Unix epoch."""
    sec, nsec = divmod(min(max(int(stamp_ns), 0), MAX_NS - 1), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


class FoxgloveScene:
    """A robot's /tf, /robot_description and /commanded_twist messages (see the module)."""

    def __init__(self, model: RobotModel, description: str) -> None:
        self.model, self.description = model, description
        self.tree = TreePoses(model)
        self._encoder = msgspec.json.Encoder()

    def robot_description(self) -> bytes:
        return self._encoder.encode({"data": self.description})

    def frame_transforms(self, q: Array, stamps_ns: Sequence[int]) -> list[bytes]:
        """One foxglove.FrameTransforms per row of q (M, N), the chain's joint positions."""
        poses = self.tree.poses(q)
        messages = []
        for row, stamp_ns in enumerate(stamps_ns):
            stamp = timestamp(stamp_ns)
            transforms = [
                _transform(stamp, joint, translations[row], rotations[row])
                for joint, (translations, rotations) in zip(self.tree.joints, poses, strict=True)
            ]
            messages.append(self._encoder.encode({"transforms": transforms}))
        return messages

    def transforms_of(self, states: Sequence[Positions]) -> tuple[list[tuple[int, bytes]], int]:
        """The /tf of each joint state that is of the robot's joints: (its index in `states`,
        the message) pairs; and how many were not (another stack's, or forged)."""
        names = self.model.joint_names
        fit = [
            i
            for i, s in enumerate(states)
            if s.name == names and len(s.position) == len(names) and 0 <= s.stamp_ns < MAX_NS
        ]
        if not fit:
            return [], len(states)
        q = np.array([states[i].position for i in fit], dtype=np.float64)
        messages = self.frame_transforms(q, [states[i].stamp_ns for i in fit])
        return list(zip(fit, messages, strict=True)), len(states) - len(fit)

    def commanded_twist(self, tool: ToolState) -> bytes:
        """A foxglove.SceneUpdate: the arrow of the commanded tool velocity, in the base frame."""
        arrows = []
        vx, vy, vz = (float(v) for v in (tool.commanded_twist or [0.0] * 6)[:3])
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > STILL_SPEED_M_S:
            arrows.append(_arrow(tool.position, _x_onto(vx / speed, vy / speed, vz / speed), speed))
        entity = {
            "timestamp": timestamp(tool.stamp_ns),
            "frame_id": self.model.base_link,
            "id": "commanded_twist",
            "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False,
            "metadata": [{"key": "speed_m_s", "value": repr(speed)}],
            "arrows": arrows,
            "cubes": [],
            "spheres": [],
            "cylinders": [],
            "lines": [],
            "triangles": [],
            "texts": [],
            "models": [],
        }
        return self._encoder.encode({"deletions": [], "entities": [entity]})


def _transform(
    stamp: dict[str, int], joint: Joint, translation: list[float], rotation: list[float]
) -> dict[str, Any]:
    return {
        "timestamp": stamp,
        "parent_frame_id": joint.parent,
        "child_frame_id": joint.child,
        "translation": dict(zip("xyz", translation, strict=True)),
        "rotation": dict(zip("xyzw", rotation, strict=True)),
    }


def _x_onto(dx: float, dy: float, dz: float) -> list[float]:
    """The quaternion (x, y, z, w) turning the x axis onto the unit direction (dx, dy, dz), an
    arrow's: (x cross d, 1 + x . d), normalised. In floats: once per tool message, numpy's cost
    per call on 3-vectors made it 100 us where this is a few."""
    w = 1.0 + dx
    if w < 1e-12:  # straight back along -x: half a turn about z
        return [0.0, 0.0, 1.0, 0.0]
    norm = math.sqrt(dz * dz + dy * dy + w * w)
    return [0.0, -dz / norm, dy / norm, w / norm]


def _arrow(position: Sequence[float], orientation: list[float], speed_m_s: float) -> dict[str, Any]:
    length = speed_m_s * ARROW_M_PER_M_S
    return {
        "pose": {
            "position": dict(zip("xyz", map(float, position), strict=True)),
            "orientation": dict(zip("xyzw", orientation, strict=True)),
        },
        "shaft_length": max(length - ARROW_HEAD_M, 0.0),
        "shaft_diameter": ARROW_SHAFT_DIAMETER_M,
        "head_length": min(ARROW_HEAD_M, length),
        "head_diameter": 2 * ARROW_SHAFT_DIAMETER_M,
        "color": ARROW_COLOUR,
    }


def scene_of_robot(robot: sim.RobotReply) -> FoxgloveScene:
    """The Foxglove channels of the robot the simulator describes (velkin.robot.selection)."""
    return FoxgloveScene(*described_model(robot))
