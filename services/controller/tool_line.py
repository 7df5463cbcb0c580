"""The PID core's straight line: in end_effector_velocity mode, where the command says the tool
is (the commanded velocity integrated from where the tool was when the command came), and the
pull back onto it, so that the tool follows the line it was told to and not only its speed.

The line's point moves on at the share of the command the reference follows, less the pull
back: a slowed command (a singularity near) does not wind the line up. A new command starts its
line where the tool is, and so does a command resumed after a halt (what braking moved the tool
is not to be taken back). Only the linear rows: the PID profiles command no orientation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from velkin.controller.command import Command
from velkin.controller.tool_tracking import LINEAR, PoseTarget

Array = NDArray[np.float64]


class ToolLine:
    """The line of the tool command in force, one control update at a time."""

    def __init__(self, gain_per_s: float) -> None:
        self.gain_per_s = gain_per_s  # 0: velocity alone (the original)
        self._line: PoseTarget | None = None
        self._of: Command | None = None  # the command the line is of
        self._correction = np.zeros(3)  # this update's pull back onto the line, m/s

    def pull(self, pose: Array, command: Command, dt_s: float) -> Array:
        """The tool velocity (m/s) that takes the tool at `pose` (4x4) back onto the command's
        line: the gain times where the line says the tool is, less where it is, dt_s after the
        last update."""
        if self.gain_per_s <= 0.0:
            return np.zeros(3)
        if self._line is None or self._of is not command:
            self._line, self._of = PoseTarget.start(pose, LINEAR), command
        else:
            self._line.move_on(dt_s)
        self._correction = self.gain_per_s * self._line.error(pose)[:3]
        return self._correction

    def follow(self, command: Command, tool_reference: Sequence[float]) -> None:
        """Set the rate the line's point moves on at until the next update, from the tool
        velocity the reference gives (m/s)."""
        if self._line is None or self._of is not command:
            return
        asked = command.values  # three floats: numpy costs more than the arithmetic
        norm = math.fsum(a * a for a in asked)
        along = math.fsum(
            (t - c) * a
            for t, c, a in zip(tool_reference, self._correction.tolist(), asked, strict=True)
        )
        share = min(max(along / norm, 0.0), 1.0) if norm > 0 else 0.0
        self._line.rate = np.array([share * a for a in asked] + [0.0, 0.0, 0.0])

    def drop(self) -> None:
        """Forget the line: the next update starts one where the tool is."""
        self._line = None
