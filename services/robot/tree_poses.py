"""Every joint of a URDF's tree as the transform from its parent link to its child link, for a
batch of configurations: what robot_state_publisher gives, for Foxglove's /tf and ROS 2's.

The chain's joints are at the configuration's positions, the held ones (fingers, mimic joints,
other branches) where velkin holds them (RobotModel.locked), the fixed ones where they are fixed.
Composing them from the base link gives every link where velkin's kinematics puts it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from velkin.robot.chain_kinematics import joint_motion, quaternion_from_matrix
from velkin.robot.joint import Joint
from velkin.robot.model import RobotModel, tree_joints

Array = NDArray[np.float64]
#: Per joint: its child's translations (M lists of 3) and rotations (M lists of x, y, z, w).
Poses = tuple[list[list[float]], list[list[float]]]


def _quaternion_product(a: Array, b: Array) -> Array:
    """a b of quaternions x, y, z, w: a (4,), b (M, 4)."""
    av, aw, bv, bw = a[:3], a[3], b[:, :3], b[:, 3:]
    product: Array = np.concatenate(
        [aw * bv + bw * av + np.cross(av, bv), aw * bw - bv @ av[:, None]], axis=1
    )
    return product


@dataclass(frozen=True)
class Frame:
    """One joint as a transform: its links, and where it sits in its parent."""

    joint: Joint
    index: int | None  # its entry in the joint state, None for a joint that does not move
    translation: Array  # of the joint's origin in the parent (3,) (and of a still joint's child)
    rotation: Array  # of the origin, quaternion x, y, z, w (4,) (and of a still joint's child)
    slide: Array  # prismatic: the axis in the parent's frame, m per m of travel (3,)

    def poses(self, value: Array) -> Poses:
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


def frame_of(joint: Joint, index: int | None, value: float) -> Frame:
    """The joint's frame: a moving one's (index given) at its origin, a still one's at `value`."""
    origin = joint.parent_from_joint
    placed = origin @ joint_motion(joint, np.array([0.0 if index is not None else value]))[0]
    return Frame(
        joint,
        index,
        translation=placed[:3, 3].copy(),
        rotation=quaternion_from_matrix(placed[:3, :3]),
        slide=origin[:3, :3] @ joint.axis,
    )


class TreePoses:
    """The transforms of every joint of a model's URDF (see the module)."""

    def __init__(self, model: RobotModel) -> None:
        index = {name: i for i, name in enumerate(model.joint_names)}
        held = model.locked_positions
        self.frames = tuple(
            frame_of(
                joint,
                index.get(joint.name),
                held.get(joint.name, joint.lock_position) if joint.actuated else 0.0,
            )
            for joint in tree_joints(model.urdf_text)
        )
        self.joints = tuple(frame.joint for frame in self.frames)

    def poses(self, q: Array) -> list[Poses]:
        """Per joint, in `joints` order: its child's poses at each row of q (M, N)."""
        rows = q.shape[0]
        poses = []
        for frame in self.frames:
            if frame.index is None:
                poses.append(
                    ([frame.translation.tolist()] * rows, [frame.rotation.tolist()] * rows)
                )
            else:
                poses.append(frame.poses(np.asarray(q[:, frame.index], dtype=np.float64)))
        return poses
