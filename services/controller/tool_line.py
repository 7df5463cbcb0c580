"""The PID core's straight line: in end_effector_velocity mode, where the command says the tool
is (the commanded velocity integrated from where the tool was when the command came), and the
pull back onto it, so that the tool follows the line it was told to and not only its speed.

The line's point moves on at the share of the command the reference follows, less the pull
back: a slowed command (a singularity near) does not wind the line up. Where the tool is behind
its point along the line (it lagged its reference: a restart after the simulator held the arm,
a link that cut out), the point waits for it: only the pull across the line is kept, and the
tool is never caught up faster than commanded (behind a 500 ms cut the tool had run at 1.07 to
1.18 times its command, tests/stack/faults/test_hosts.py's "restored" phase; 1.000 since). A
new command starts its line where the tool is, and so does a command resumed after a halt (what
braking moved the tool is not to be taken back). Only the linear rows: the PID profiles command
no orientation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from velkin.controller.command import Command
from velkin.controller.keep_clear import cleared_by_damper
from velkin.schemas.controller import JERK_LIMIT

Triple = tuple[float, float, float]
ZERO: Triple = (0.0, 0.0, 0.0)


class ToolLine:
    """The line of the tool command in force, one control update at a time (on floats: three
    of them, every period)."""

    def __init__(self, gain_per_s: float) -> None:
        self.gain_per_s = gain_per_s  # 0: velocity alone (the original)
        self._point: Triple | None = None  # where the line says the tool is
        self._rate = ZERO  # m/s the point moves on at until the next update
        self._of: Command | None = None  # the command the line is of
        self._correction = ZERO  # this update's pull back onto the line, m/s

    def pull(self, position: Sequence[float], command: Command, dt_s: float) -> Triple:
        """The tool velocity (m/s) that takes the tool at `position` back onto the command's
        line: the gain times where the line says the tool is, less where it is, dt_s after the
        last update (the point moved on first: moved after, by the period just begun, it stood
        where the tool should be a period later than measured)."""
        if self.gain_per_s <= 0.0:
            return ZERO
        x, y, z = position
        if self._point is None or self._of is not command:
            self._point, self._rate, self._of = (x, y, z), ZERO, command
        else:
            (px, py, pz), (rx, ry, rz) = self._point, self._rate
            self._point = (px + rx * dt_s, py + ry * dt_s, pz + rz * dt_s)
        (px, py, pz), (ax, ay, az) = self._point, command.values
        norm = ax * ax + ay * ay + az * az
        ahead = ((px - x) * ax + (py - y) * ay + (pz - z) * az) / norm if norm > 0.0 else 0.0
        if ahead > 0.0:  # the tool behind its point: the point waits, never caught up faster
            px, py, pz = px - ahead * ax, py - ahead * ay, pz - ahead * az
            self._point = (px, py, pz)
        gain = self.gain_per_s
        self._correction = (gain * (px - x), gain * (py - y), gain * (pz - z))
        return self._correction

    def move_on(
        self,
        command: Command,
        tool_reference: Sequence[float] | None,
        *,
        halted: bool,
        limiters: Sequence[str],
    ) -> None:
        """After an update: dropped once halted; else moving on as the reference followed the
        command (follow), or as the tool goes where a distance's damper or a jerk-limited ramp
        shaped it (what either held back is not taken back faster than commanded)."""
        if halted:
            self.drop()
        elif tool_reference is not None and (cleared_by_damper(limiters) or JERK_LIMIT in limiters):
            self.follow_achieved(tool_reference)
        elif tool_reference is not None:
            self.follow(command, tool_reference)

    def follow(self, command: Command, tool_reference: Sequence[float]) -> None:
        """Set the rate the line's point moves on at until the next update, from the tool
        velocity the reference gives (m/s)."""
        if self._point is None or self._of is not command:
            return
        asked = command.values
        norm = math.fsum([a * a for a in asked])
        along = math.fsum(
            [(t - c) * a for t, c, a in zip(tool_reference, self._correction, asked, strict=True)]
        )
        share = min(max(along / norm, 0.0), 1.0) if norm > 0 else 0.0
        rx, ry, rz = [share * a for a in asked]
        self._rate = (rx, ry, rz)

    def follow_achieved(self, tool_reference: Sequence[float]) -> None:
        """Set the rate to the tool velocity the reference gives less the pull back, whatever
        its direction: where a distance's damper took part of the command away, the line goes
        where the tool goes, and keeps no wound-up part toward the obstacle."""
        if self._point is None:
            return
        rx, ry, rz = [t - c for t, c in zip(tool_reference, self._correction, strict=True)]
        self._rate = (rx, ry, rz)

    def drop(self) -> None:
        """Forget the line: the next update starts one where the tool is."""
        self._point = None
