"""Kinematics of any serial chain from its URDF: forward kinematics and the geometric Jacobian.

Every function takes one configuration (N,) or a batch (M, N), N the chain's actuated joints in
order (RobotModel.joint_names), and is vectorised over the batch with numpy. Poses are of the tool
link's frame in the base link's frame ("world" here); the Jacobian is 6xN, rows vx, vy, vz, wx,
wy, wz, in the base frame, at the tool frame's origin. Locked joints on the path (mimic joints)
sit at their locked positions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from velkin.robot.joint import Joint
from velkin.robot.model import RobotModel

Array = NDArray[np.float64]


def as_batch(values: ArrayLike, *, width: int = 3, name: str = "q") -> tuple[Array, bool]:
    """(M, width) float array from one vector or a batch, and whether the input was a batch."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 1 and array.shape[0] == width:
        return array[np.newaxis, :], False
    if array.ndim == 2 and array.shape[1] == width:
        return array, True
    raise ValueError(f"{name} must have shape ({width},) or (N, {width}), got {array.shape}")


def unbatch(array: Array, batched: bool) -> Array:
    """The batch as given back: all of it, or its one row."""
    return array if batched else array[0]


def axis_rotation(axis: Array, angle: Array) -> Array:
    """(M, 3, 3) rotations by `angle` (M,) about the unit `axis` (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    rotation: Array = np.eye(3) + s * k + (1.0 - c) * (k @ k)
    return rotation


def joint_motion(joint: Joint, value: Array) -> Array:
    """(M, 4, 4) motion of a joint by `value` (M,) about or along its axis."""
    motion = np.broadcast_to(np.eye(4), (value.shape[0], 4, 4)).copy()
    if joint.type in ("revolute", "continuous"):
        motion[:, :3, :3] = axis_rotation(joint.axis, value)
    elif joint.type == "prismatic":
        motion[:, :3, 3] = value[:, None] * joint.axis
    return motion


def quaternion_from_matrix(rotation: Array) -> Array:
    """Unit quaternions (..., 4) as x, y, z, w with w >= 0, of rotation matrices (..., 3, 3)."""
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape == (3, 3):  # one matrix, every period of the controller's tool stream
        return _quaternion_of_one(r)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = (
        (r[..., i, 0], r[..., i, 1], r[..., i, 2]) for i in range(3)
    )
    # Row k of this symmetric matrix is 4 q_k q, its k-th entry 4 q_k^2. Shepperd's method: use,
    # per matrix, the row with the largest q_k^2 and normalise it; nothing small is divided by.
    rows = [
        [1 + r00 - r11 - r22, r01 + r10, r02 + r20, r21 - r12],
        [r01 + r10, 1 - r00 + r11 - r22, r12 + r21, r02 - r20],
        [r02 + r20, r12 + r21, 1 - r00 - r11 + r22, r10 - r01],
        [r21 - r12, r02 - r20, r10 - r01, 1 + r00 + r11 + r22],
    ]
    candidates = np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)  # (..., 4, 4)
    best = np.argmax(np.diagonal(candidates, axis1=-2, axis2=-1), axis=-1)
    chosen = np.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    quaternion = chosen / np.linalg.norm(chosen, axis=-1, keepdims=True)
    result: Array = np.where(quaternion[..., 3:] < 0.0, -quaternion, quaternion)
    return result


def _quaternion_of_one(rotation: Array) -> Array:
    """quaternion_from_matrix of one matrix, the same rule in floats: for one 3x3, numpy's cost
    per call was nearly all of the batch path's (about 100 us against 5)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation.tolist()
    rows = (
        (1 + r00 - r11 - r22, r01 + r10, r02 + r20, r21 - r12),
        (r01 + r10, 1 - r00 + r11 - r22, r12 + r21, r02 - r20),
        (r02 + r20, r12 + r21, 1 - r00 - r11 + r22, r10 - r01),
        (r21 - r12, r02 - r20, r10 - r01, 1 + r00 + r11 + r22),
    )
    chosen = rows[max(range(4), key=lambda k: rows[k][k])]  # the first largest, as argmax
    norm = math.sqrt(sum(v * v for v in chosen))
    sign = -1.0 if chosen[3] < 0.0 else 1.0
    return np.array([sign * v / norm for v in chosen])


@dataclass(frozen=True)
class ChainFrames:
    """Poses along the chain for a batch: each actuated joint's axis and origin, and the tool."""

    axes: Array  # (M, N, 3) joint axes in the base frame
    origins: Array  # (M, N, 3) joint origins in the base frame
    world_from_tool: Array  # (M, 4, 4)


def _cross_matrix(axis: Array) -> Array:
    x, y, z = axis
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


@dataclass(frozen=True)
class _Segment:
    """An actuated joint and the constant transform from the previous one's frame to its own."""

    joint: Joint
    before: Array  # (4, 4): previous actuated joint's moved frame -> this joint's frame
    cross: Array  # (3, 3): [axis]x, for Rodrigues' rotation about the axis
    cross_squared: Array  # (3, 3): [axis]x^2


def _segments(model: RobotModel) -> tuple[tuple[_Segment, ...], Array]:
    """The chain folded into actuated joints with constant transforms between, and the tail
    (last actuated joint's moved frame -> tool). Fixed and locked joints fold into the constants."""
    locked = model.locked_positions
    segments: list[_Segment] = []
    constant = np.eye(4)
    for joint in model.chain:
        constant = constant @ joint.parent_from_joint
        if joint.actuated and joint.name not in locked:
            cross = _cross_matrix(joint.axis)
            segments.append(_Segment(joint, constant, cross, cross @ cross))
            constant = np.eye(4)
        elif joint.actuated:
            constant = constant @ joint_motion(joint, np.array([locked[joint.name]]))[0]
    return tuple(segments), constant


class ChainKinematics:
    """Forward kinematics and the geometric Jacobian of a model's chain, for N joints."""

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self.segments, self.tail = _segments(model)
        self.dof = len(self.segments)
        self.prismatic = np.array([s.joint.type == "prismatic" for s in self.segments])
        self._one = _OneConfiguration(self.segments, self.prismatic)

    def frames(self, q: ArrayLike) -> ChainFrames:
        """Joint axes and origins and the tool pose, for a batch q (M, N) (or one (N,)).

        Rotations (M, 3, 3) and translations (M, 3) are carried apart: fewer operations than
        4x4 products, the same transforms."""
        batch, _ = as_batch(q, width=self.dof)
        sines = np.sin(batch)[:, :, None, None]
        versines = (1.0 - np.cos(batch))[:, :, None, None]
        rotation, translation = np.eye(3)[None], np.zeros((1, 3))
        axes, origins = [], []
        for index, segment in enumerate(self.segments):
            translation = rotation @ segment.before[:3, 3] + translation
            rotation = rotation @ segment.before[:3, :3]
            axis = rotation @ segment.joint.axis
            axes.append(axis)
            origins.append(translation)
            if segment.joint.type == "prismatic":
                translation = translation + batch[:, index, None] * axis
            else:  # Rodrigues: R = I + sin(q) [a]x + (1 - cos(q)) [a]x^2
                turn = sines[:, index] * segment.cross + versines[:, index] * segment.cross_squared
                rotation = rotation + rotation @ turn
        pose = np.broadcast_to(np.eye(4), (batch.shape[0], 4, 4)).copy()
        pose[:, :3, :3] = rotation @ self.tail[:3, :3]
        pose[:, :3, 3] = rotation @ self.tail[:3, 3] + translation
        return ChainFrames(
            axes=np.stack(np.broadcast_arrays(*axes), axis=1),
            origins=np.stack(np.broadcast_arrays(*origins), axis=1),
            world_from_tool=pose,
        )

    def tool_pose(self, q: ArrayLike) -> Array:
        """world_from_tool (.., 4, 4)."""
        batch, batched = as_batch(q, width=self.dof)
        return unbatch(self.frames(batch).world_from_tool, batched)

    def forward_position(self, q: ArrayLike) -> tuple[Array, Array]:
        """Tool position (.., 3) and world_from_tool (.., 4, 4), as Kinematics.forward_position."""
        pose = self.tool_pose(q)
        return pose[..., :3, 3].copy(), pose

    def orientation(self, q: ArrayLike) -> Array:
        """The tool frame's orientation as quaternions (.., 4), x, y, z, w with w >= 0."""
        return quaternion_from_matrix(self.tool_pose(q)[..., :3, :3])

    def jacobian(self, q: ArrayLike) -> Array:
        """6xN geometric Jacobian (.., 6, N): z x (o_tool - o_i) over z if revolute, z over 0
        if prismatic, each joint's axis z and origin o_i in the base frame."""
        return self.pose_and_jacobian(q)[1]

    def pose_and_jacobian(self, q: ArrayLike) -> tuple[Array, Array]:
        """world_from_tool (.., 4, 4) and the Jacobian (.., 6, N) from one walk of the chain."""
        batch, batched = as_batch(q, width=self.dof)
        if batch.shape[0] == 1:  # one configuration, every period of the controller: 3x faster
            last, axes, origins = self._one(batch[0])
            pose = last @ self.tail
            jacobian = self._one.jacobian(pose, axes, origins)
            return (pose[None], jacobian[None]) if batched else (pose, jacobian)
        frames = self.frames(batch)
        lever = frames.world_from_tool[:, None, :3, 3] - frames.origins  # (M, N, 3)
        prismatic = self.prismatic[None, :, None]
        linear = np.where(prismatic, frames.axes, np.cross(frames.axes, lever))
        angular = np.where(prismatic, 0.0, frames.axes)
        jacobian = np.concatenate([linear, angular], axis=2).transpose(0, 2, 1)
        pose = unbatch(frames.world_from_tool, batched)
        return pose, unbatch(np.ascontiguousarray(jacobian), batched)


class _OneConfiguration:
    """The chain walk for one configuration: each segment's constant and moved transforms
    folded into 4x4 arrays up front, B M(q) = B + sin q B[a]x + (1 - cos q) B[a]x^2 + q B[a],
    all segments at once, then one 4x4 product per segment (numpy's overhead per call, not
    arithmetic, is the cost of one configuration)."""

    def __init__(self, segments: tuple[_Segment, ...], prismatic: NDArray[np.bool_]) -> None:
        count = len(segments)
        before = np.stack([s.before for s in segments])
        self.axis = np.stack([s.joint.axis for s in segments])
        parts = np.zeros((3, count, 4, 4))
        parts[0, :, :3, :3] = np.stack([s.cross for s in segments])
        parts[1, :, :3, :3] = np.stack([s.cross_squared for s in segments])
        parts[2, :, :3, 3] = self.axis
        self.before, (self.sine, self.versine, self.slide) = before, before @ parts
        self.revolute = (~prismatic).astype(np.float64)
        self.prismatic = prismatic.astype(np.float64)

    def __call__(self, q: Array) -> tuple[Array, Array, Array]:
        """The last segment's moved frame (4, 4), each joint's axis and origin (N, 3)."""
        turn, slide = self.revolute * q, self.prismatic * q
        moved = (
            self.before
            + np.sin(turn)[:, None, None] * self.sine
            + (1.0 - np.cos(turn))[:, None, None] * self.versine
            + slide[:, None, None] * self.slide
        )
        frames = np.empty_like(moved)
        frame = frames[0] = moved[0]
        for i in range(1, q.size):
            frame = frames[i] = frame @ moved[i]
        axes = (frames[:, :3, :3] @ self.axis[:, :, None])[:, :, 0]
        origins = frames[:, :3, 3] - slide[:, None] * axes  # a slide moved the origin along
        return frame, axes, origins

    def jacobian(self, pose: Array, axes: Array, origins: Array) -> Array:
        """(6, N) from the tool pose and each joint's axis and origin."""
        revolute = self.revolute
        lever = pose[:3, 3] - origins
        jacobian = np.empty((6, axes.shape[0]))
        jacobian[0] = axes[:, 1] * lever[:, 2] - axes[:, 2] * lever[:, 1]
        jacobian[1] = axes[:, 2] * lever[:, 0] - axes[:, 0] * lever[:, 2]
        jacobian[2] = axes[:, 0] * lever[:, 1] - axes[:, 1] * lever[:, 0]
        jacobian[:3] = np.where(revolute > 0.0, jacobian[:3], axes.T)
        jacobian[3:] = (revolute[:, None] * axes).T
        return jacobian


def chain_frames(model: RobotModel, q: Array) -> ChainFrames:
    """Walk the URDF chain for a batch q (M, N): the generic forward kinematics."""
    return ChainKinematics(model).frames(q)


def generic_jacobian(model: RobotModel, q: ArrayLike) -> Array:
    """6xN geometric Jacobian by columns: z x (o_tool - o_i) if revolute, z if prismatic."""
    return ChainKinematics(model).jacobian(q)
