"""Where the tool should be: the commanded twist integrated from where it was when the command
came, so that velocity errors do not add up to drift.

Each period the target first moves on, at its rate, by the time since the last update; the
twist asked of the QP is then the command plus the pose gain (the profile's pose_gain_per_s;
POSE_GAIN_PER_S for a pose goal) times the pose error (target - measured) on the rows the
command controls; and the target's rate
becomes what the QP could follow (scale times the command, less what the joints cannot give
where there are more rows than joints), so that a slowed or unreachable command does not wind
the target up.
The error is corrected only for a group of rows controlled whole: the three linear rows, or the
three angular rows. A partly free group (say vx, vy controlled and vz free, in the tool's frame)
follows the velocity alone: its free motion would otherwise leak into the controlled rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio
from numpy.typing import NDArray

from velkin.robot.diffik import OFF_DIRECTION, Solution
from velkin.schemas.kinematics import TWIST_AXES

Array = NDArray[np.float64]
LINEAR, ANGULAR = TWIST_AXES[:3], TWIST_AXES[3:]
_NONE = np.zeros(3)  # the error of a group that is not corrected (never written)


def on_rows(axes: Sequence[str], values: Sequence[float] | Array) -> Array:
    """`values`, one for each of the rows `axes`, as a twist (6,) in TWIST_AXES' order: 0 on
    the rows left out."""
    if tuple(axes) == TWIST_AXES:
        return np.array(values, dtype=np.float64)
    twist = np.zeros(6)
    for axis, value in zip(axes, values, strict=True):
        twist[TWIST_AXES.index(axis)] = value
    return twist


def axis_angle_rotation(rotation_vector_rad: Array) -> Array:
    """The rotation matrix of a rotation vector (Rodrigues; Pinocchio's exp3, 0.3 us where
    numpy's was 15)."""
    rotation: Array = pinocchio.exp3(np.asarray(rotation_vector_rad, dtype=np.float64))
    return rotation


def rotation_vector_of(rotation: Array) -> Array:
    """The rotation vector (3,), axis times angle in [0, pi], of one rotation matrix (Pinocchio's
    log3: 0.7 us, where velkin.robot.inverse_position.rotation_vector's batch of one was 100)."""
    vector: Array = pinocchio.log3(rotation)
    return vector


@dataclass
class PoseTarget:
    """The pose the tool should have (world frame), and which error groups are corrected."""

    position: Array
    rotation: Array
    correct_linear: bool
    correct_angular: bool
    #: the world twist it moves at until the next update: what the arm was last asked to follow
    rate: Array = field(default_factory=lambda: np.zeros(6))

    @classmethod
    def start(cls, pose: Array, axes: tuple[str, ...]) -> PoseTarget:
        """A target at the measured pose (4x4), for a command on `axes`."""
        return cls(
            position=pose[:3, 3].copy(),
            rotation=pose[:3, :3].copy(),
            correct_linear=set(LINEAR) <= set(axes),
            correct_angular=set(ANGULAR) <= set(axes),
        )

    def error(self, pose: Array) -> Array:
        """(6,) world-frame error target - measured: position, then rotation vector; 0 for a
        group that is not corrected."""
        linear = self.position - pose[:3, 3] if self.correct_linear else _NONE
        angular = (
            rotation_vector_of(self.rotation @ pose[:3, :3].T) if self.correct_angular else _NONE
        )
        return np.concatenate((linear, angular))

    def move_on(self, dt_s: float) -> None:
        """Move the target on at its rate for the dt_s since the last update, before its error
        is taken: moved after, by the period just begun, it stood where the tool should be a
        period later than measured, and a skipped state (a period twice as long) read as a
        jump along the command (2 mm/s at 0.2 m/s and 10/s)."""
        self.position = self.position + self.rate[:3] * dt_s
        if self.rate[3:].any():  # a line (the PID's) turns nothing: no rotation to make
            self.rotation = axis_angle_rotation(self.rate[3:] * dt_s) @ self.rotation


def frame_rotation(pose: Array, frame: str) -> Array | None:
    """(6, 6) taking a world-frame twist into the command's frame; None for world (no turn)."""
    if frame == "world":
        return None
    inverse = pose[:3, :3].T
    block = np.zeros((6, 6))
    block[:3, :3] = block[3:, 3:] = inverse
    return block


def followed_twist(
    solution: Solution, residual: Array, twist: Array, to_frame: Array | None, *, moves: bool
) -> Array:
    """The world twist the target moves at until the next update (0 under a goal, which
    places it itself): the share of the command followed, less what the joints cannot give
    at all (more rows than joints: the least-squares residual), so that an unreachable part
    never winds up. Off the direction (a sharp turn under the acceleration limits) the
    residual is a transient, and what it leaves is taken back."""
    if not moves:
        return np.zeros(6)
    followed = solution.scale * twist
    if OFF_DIRECTION not in solution.active:
        followed -= residual
    return followed if to_frame is None else to_frame.T @ followed
