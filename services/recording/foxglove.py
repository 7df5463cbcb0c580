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

import contextlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np
from numpy.typing import NDArray

from velkin.robot.catalog import loadable_urdf
from velkin.robot.chain_kinematics import joint_motion, quaternion_from_matrix
from velkin.robot.model import Joint, RobotModel, parse_urdf, tree_joints
from velkin.robot.selection import choice_from_flags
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


def timestamp(stamp_ns: int) -> dict[str, int]:
    """foxglove `time`: seconds and nanoseconds since the Unix epoch."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _quaternion_product(a: Array, b: Array) -> Array:
    """a b of quaternions x, y, z, w: a (4,), b (M, 4)."""
    av, aw, bv, bw = a[:3], a[3], b[:, :3], b[:, 3:]
    product: Array = np.concatenate(
        [aw * bv + bw * av + np.cross(av, bv), aw * bw - bv @ av[:, None]], axis=1
    )
    return product


@dataclass(frozen=True)
class _Frame:
    """One joint as a transform: its links, and where it sits in its parent."""

    joint: Joint
    index: int | None  # its entry in the joint state, None for a joint that does not move
    translation: Array  # of the joint's origin in the parent (3,) (and of a still joint's child)
    rotation: Array  # of the origin, quaternion x, y, z, w (4,) (and of a still joint's child)
    slide: Array  # prismatic: the axis in the parent's frame, m per m of travel (3,)

    def poses(self, value: Array) -> tuple[list[list[float]], list[list[float]]]:
        """Translations (M, 3) and rotations (M, 4) of the child at joint values (M,), as lists:
        a revolute joint turns its origin's rotation by the angle about its axis, a prismatic
        one moves its origin along its axis."""
        rows = value.shape[0]
        if self.joint.type == "prismatic":
            translation = self.translation + value[:, None] * self.slide
            return translation.tolist(), [self.rotation.tolist()] * rows
        half = 0.5 * value[:, None]
        turn = np.concatenate([np.sin(half) * self.joint.axis, np.cos(half)], axis=1)
        rotation = _quaternion_product(self.rotation, turn)
        return [self.translation.tolist()] * rows, rotation.tolist()


def _frame(joint: Joint, index: int | None, value: float) -> _Frame:
    """The joint's frame; a still one (index None) at `value`, its transform then fixed."""
    origin = joint.parent_from_joint
    if index is not None:
        value = 0.0
    placed = origin @ joint_motion(joint, np.array([value]))[0]
    return _Frame(
        joint,
        index,
        translation=(origin if index is not None else placed)[:3, 3].copy(),
        rotation=quaternion_from_matrix((origin if index is not None else placed)[:3, :3]),
        slide=origin[:3, :3] @ joint.axis,
    )


class FoxgloveScene:
    """A robot's /tf, /robot_description and /commanded_twist messages (see the module)."""

    def __init__(self, model: RobotModel, description: str) -> None:
        self.model, self.description = model, description
        index = {name: i for i, name in enumerate(model.joint_names)}
        held = model.locked_positions
        self.frames = tuple(
            _frame(
                joint,
                index.get(joint.name),
                held.get(joint.name, joint.lock_position) if joint.actuated else 0.0,
            )
            for joint in tree_joints(model.urdf_text)
        )
        self._encoder = msgspec.json.Encoder()

    def robot_description(self) -> bytes:
        return self._encoder.encode({"data": self.description})

    def frame_transforms(self, q: Array, stamps_ns: Sequence[int]) -> list[bytes]:
        """One foxglove.FrameTransforms per row of q (M, N), the chain's joint positions."""
        rows = len(stamps_ns)
        poses = []
        for frame in self.frames:
            if frame.index is None:
                poses.append(
                    ([frame.translation.tolist()] * rows, [frame.rotation.tolist()] * rows)
                )
            else:
                poses.append(frame.poses(np.asarray(q[:, frame.index], dtype=np.float64)))
        messages = []
        for row in range(rows):
            stamp = timestamp(stamps_ns[row])
            transforms = [
                _transform(stamp, frame.joint, translations[row], rotations[row])
                for frame, (translations, rotations) in zip(self.frames, poses, strict=True)
            ]
            messages.append(self._encoder.encode({"transforms": transforms}))
        return messages

    def commanded_twist(self, tool: ToolState) -> bytes:
        """A foxglove.SceneUpdate: the arrow of the commanded tool velocity, in the base frame."""
        arrows = []
        linear = np.asarray((tool.commanded_twist or [0.0] * 6)[:3], dtype=np.float64)
        speed = float(np.linalg.norm(linear))
        if speed > STILL_SPEED_M_S:
            arrows.append(_arrow(tool.position, _x_onto(linear / speed), speed))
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


def _x_onto(direction: Array) -> list[float]:
    """The quaternion (x, y, z, w) turning the x axis onto the unit `direction` (an arrow's)."""
    x = np.array([1.0, 0.0, 0.0])
    w = 1.0 + float(x @ direction)
    if w < 1e-12:  # straight back along -x: half a turn about z
        return [0.0, 0.0, 1.0, 0.0]
    q = np.array([*np.cross(x, direction), w])
    unit: list[float] = (q / np.linalg.norm(q)).tolist()
    return unit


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
    """The robot's Foxglove channels: its model from the flags that chose it, where they give
    this URDF here (its meshes then at absolute paths), else from the URDF text alone."""
    with contextlib.suppress(ValueError, OSError):  # not here, or a mesh missing
        choice = choice_from_flags(robot.robot_flags)
        model = choice.model()
        if model.urdf_sha256 == robot.urdf_sha256:
            return FoxgloveScene(model, loadable_urdf(model, choice.package_path))
    model = parse_urdf(robot.urdf, base=robot.base_link, tool=robot.tool_link)
    return FoxgloveScene(model, robot.urdf)
