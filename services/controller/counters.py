"""The control loop's counters and recent timings, safe to read from another thread."""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field


@dataclass
class LoopCounters:
    """Counters and recent timings of the loop. The loop thread writes them and the status
    queryable reads them from another thread: the timings are copied under the lock."""

    updates: int = 0
    states_received: int = 0
    kinematics_failures: int = 0
    nonfinite_efforts: int = 0  # a law that produced NaN or inf: the previous effort was kept
    compute_s: deque[float] = field(default_factory=lambda: deque(maxlen=1000))
    update_walls: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    lock: threading.Lock = field(default_factory=threading.Lock)

    def timed(self, compute_s: float, *, updated: bool) -> None:
        """Count one period: its compute time, and whether it ran a control update."""
        with self.lock:
            self.compute_s.append(compute_s)
            if updated:
                self.updates += 1
                self.update_walls.append(time.monotonic())

    def compute_times_s(self) -> list[float]:
        with self.lock:
            return list(self.compute_s)

    def rate_hz(self) -> float:
        """Control updates per wall-clock second, over the last second."""
        now = time.monotonic()
        with self.lock:
            walls = list(self.update_walls)
        recent = [t for t in walls if now - t <= 1.0]
        if len(recent) < 2 or recent[-1] <= recent[0]:
            return 0.0
        return (len(recent) - 1) / (recent[-1] - recent[0])
