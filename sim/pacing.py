"""Lockstep's speed cap (`--max-rtf`): at most a factor of real time, for interactive use. An
idle lockstep stack otherwise runs as fast as the controller answers (1.3 cores, and 44 MB of
MCAP in five idle minutes when recording)."""

from __future__ import annotations

import time


class Pacer:
    """Holds each lockstep period until the wall clock allows it.

    A run that falls behind (a slow machine, a stall) counts afresh from where it is, never
    rushing to catch up: over any stretch of wall time the simulation moves on at most
    max_rtf times as far, plus a period. (Catching up on a lag under 0.1 s let a stack at
    max_rtf 1 simulate 2.010 s in 2.004 s of wall time.)"""

    def __init__(self, max_rtf: float | None, period_s: float) -> None:
        self.max_rtf, self.period_s = max_rtf, period_s
        self._origin: tuple[float, float] | None = None  # (wall, sim) it counts from

    def wait(self, sim_time_s: float) -> None:
        """Before the period that starts at sim_time_s: sleep until it is due."""
        if self.max_rtf is None:
            return
        now = time.monotonic()
        if self._origin is None:
            self._origin = (now, sim_time_s)
        wall_0, sim_0 = self._origin
        due = wall_0 + (sim_time_s + self.period_s - sim_0) / self.max_rtf
        if due > now:
            time.sleep(due - now)
        else:  # late: due now, and the schedule counts from here
            self._origin = (now - self.period_s / self.max_rtf, sim_time_s)
