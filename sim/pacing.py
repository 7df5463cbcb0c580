"""How fast a lockstep run may go: its speed cap (`--max-rtf`), at most a factor of real time for
interactive use (an idle lockstep stack otherwise runs as fast as the controller answers: 1.3
cores, and 44 MB of MCAP in five idle minutes when recording); and its recorders' pace
(`--recorder-wait-s`), never further ahead of a recorder than it can keep."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

log = logging.getLogger("velkin.sim")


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


@dataclass
class _Follower:
    """A recorder the simulator waits for: the last joint state it wrote, and since when."""

    state_seq: int
    advanced_at: float  # monotonic
    given_up: bool = False  # it wrote nothing for wait_s while waited for: not until it catches up


class RecorderPace:
    """Lockstep never outruns its recorders: a period may run only while the state it is about to
    publish is at most `window` periods ahead of the last one every live recorder has written
    (velkin.schemas.trace.RecorderProgress). In lockstep there is no real time to protect, so a
    recorder starved of CPU slows the simulation rather than losing its messages.

    A recorder that writes nothing for `wait_s` while it is waited for (frozen, hung) is given up
    until it has caught up again (within the window: the states sent while its link was congested
    are lost, and waiting for them would stand the run for good); one whose liveliness
    token is gone, or that says it is leaving, is forgotten. wait_s 0: never wait. Every method
    is called under the simulator's lock."""

    def __init__(self, window: int, wait_s: float, is_live: Callable[[str], bool]) -> None:
        self.window, self.wait_s, self.is_live = window, wait_s, is_live
        self.waits = 0  # times a period stood for a recorder
        self.timeouts = 0  # times a recorder was given up
        self._followers: dict[str, _Follower] = {}
        self._waiting = False

    def progress(self, source: str, state_seq: int | None, leaving: bool, seq_now: int) -> None:
        """A recorder's report. One not yet known that has written nothing is followed from the
        state now out, so that a recorder that joins late waits for none it could not get."""
        if leaving or self.wait_s == 0:
            self._followers.pop(source, None)
            return
        now = time.monotonic()
        follower = self._followers.get(source)
        if follower is None:
            self._followers[source] = _Follower(seq_now if state_seq is None else state_seq, now)
        elif state_seq is not None and state_seq != follower.state_seq:
            follower.state_seq, follower.advanced_at = state_seq, now
            if follower.given_up and seq_now - state_seq < self.window:
                log.info("recorder %s has caught up: lockstep waits for it again", source)
                follower.given_up = False

    def holds_back(self, seq: int) -> bool:
        """Whether the period after state `seq` must wait for a recorder."""
        if not self._followers:
            return False
        now, behind = time.monotonic(), False
        for source, follower in list(self._followers.items()):
            if follower.given_up or seq - follower.state_seq < self.window:
                continue
            if not self.is_live(source):
                del self._followers[source]
            elif now - follower.advanced_at >= self.wait_s:
                follower.given_up = True
                self.timeouts += 1
                log.warning(
                    "recorder %s wrote no joint state for %.1f s (frozen?): lockstep runs on "
                    "without waiting for it, and its file will miss what it does not get",
                    source,
                    now - follower.advanced_at,
                )
            else:
                behind = True
        if behind and not self._waiting:
            self.waits += 1
        self._waiting = behind
        return behind
