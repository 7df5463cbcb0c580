"""A tool pose to go to along a straight line at a speed, then hold (controller/end_effector_pose).

From where the tool is when the command takes effect, the goal's point moves along the line to
the target at the command's speed, and its orientation turns about one axis so that both arrive
together; from then on the point stays at the target. Each control update asks the law for the
goal's velocity plus the pull back onto where its point is (POSE_GAIN_PER_S), so that the tool
follows the line, not only its speed, and holds the target at the end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from velkin.controller.profiles import POSE_GAIN_PER_S
from velkin.controller.tool_tracking import axis_angle_rotation
from velkin.robot.inverse_position import quaternion_matrix, rotation_vector

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ToolGoal:
    """Where the tool goes, from where, how fast, and since when (simulation time)."""

    start: Array  # (3,) m
    target: Array  # (3,) m
    start_rotation: Array  # (3, 3)
    turn: Array  # (3,) rotation vector from start_rotation to the target's (0: keep it)
    speed_m_s: float
    started_s: float

    @classmethod
    def toward(
        cls,
        pose: Array,
        target: list[float],
        orientation: list[float] | None,
        speed_m_s: float,
        started_s: float,
    ) -> ToolGoal:
        """A goal from the measured pose (4x4) to a position (and orientation x, y, z, w)."""
        rotation = pose[:3, :3]
        turn = np.zeros(3)
        if orientation is not None:
            wanted = quaternion_matrix(np.array(orientation, dtype=np.float64))
            turn = rotation_vector((wanted @ rotation.T)[None])[0]
        return cls(
            pose[:3, 3].copy(), np.array(target, dtype=np.float64), rotation.copy(), turn,
            speed_m_s, started_s,
        )  # fmt: skip

    @property
    def duration_s(self) -> float:
        """How long the line takes at the speed."""
        return float(np.linalg.norm(self.target - self.start)) / self.speed_m_s

    def _fraction(self, sim_time_s: float) -> float:
        duration = self.duration_s
        return 1.0 if duration <= 0 else min(max((sim_time_s - self.started_s) / duration, 0), 1)

    def point(self, sim_time_s: float) -> Array:
        """Where the tool should be now."""
        point: Array = self.start + self._fraction(sim_time_s) * (self.target - self.start)
        return point

    def rotation(self, sim_time_s: float) -> Array:
        """How the tool should be turned now."""
        return axis_angle_rotation(self._fraction(sim_time_s) * self.turn) @ self.start_rotation

    def twist(self, sim_time_s: float) -> Array:
        """The goal's own twist now (6,): along the line and about the turn's axis, then 0."""
        if self._fraction(sim_time_s) >= 1.0 or self.duration_s <= 0:
            return np.zeros(6)
        return np.concatenate(
            ((self.target - self.start) / self.duration_s, self.turn / self.duration_s)
        )

    def linear_velocity(self, position: Array, sim_time_s: float) -> Array:
        """The tool velocity (m/s) for a tool at `position` now: the goal's own, plus the pull
        onto its point (its own gain: the goal must be held whatever a profile's line gain)."""
        pull = POSE_GAIN_PER_S * (self.point(sim_time_s) - position)
        velocity: Array = self.twist(sim_time_s)[:3] + pull
        return velocity
