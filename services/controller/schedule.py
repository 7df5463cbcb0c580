"""The controller's pending commands and gains changes, each waiting for the first control update
at or after its at_sim_time_s (the next one when it names none).

At most MAX_PENDING wait at once: the queue was a list scanned whole under its lock at every
update, with a quadratic match of the due ones (15,000 commands scheduled at 1e9 s cut the loop
from 745 to 150-240 states/s; 6,000 due at one time stopped it for 3.6 s). They are kept in
time order, so that the due ones are a prefix found by bisection, and by number, so that a
cancel is a look-up: an update costs the same with a thousand waiting as with none.
"""

from __future__ import annotations

import bisect
import itertools
import math
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass

from velkin.controller.gains import Gains
from velkin.schemas.controller import MAX_PENDING

#: A command due at t is due at an update that begins within this of t (rounding of times).
DUE_TOLERANCE_S = 1e-9
#: The gains (and feed-forward switch) a gains change puts in force.
Promise = tuple[Gains, bool]


class ScheduleFull(ValueError):
    """MAX_PENDING submissions wait already; the text says so and what to do."""


@dataclass(frozen=True)
class Submitted:
    """A command or gains change waiting for its control update."""

    command_id: int
    at_sim_time_s: float | None
    apply: Callable[[], object]
    given_at: float  # time.monotonic() when it came
    promise: Promise | None = None  # a gains change's gains


class Schedule:
    """The pending submissions, in time order and by number, under one lock (the queryables'
    threads submit and cancel, the loop thread puts the due ones in force)."""

    def __init__(self, limit: int = MAX_PENDING) -> None:
        self.limit = limit
        self._ids = itertools.count(1)
        self._order: list[tuple[float, int]] = []  # (due time, number), sorted
        self._by_id: dict[int, Submitted] = {}
        self._lock = threading.Lock()

    def submit(
        self,
        apply: Callable[[], object],
        at_sim_time_s: float | None,
        *,
        promise: Promise | None = None,
        always: bool = False,
    ) -> int:
        """Queue one (`always`: even when full, as a stop is); its number, or ScheduleFull."""
        with self._lock:
            if len(self._by_id) >= self.limit and not always:
                raise ScheduleFull(
                    f"{len(self._by_id):,} commands are pending already, the most the "
                    f"controller keeps ({self.limit:,}): cancel some (controller/cancel, or "
                    "controller/stop for those scheduled ahead) or wait for them to take effect"
                )
            command_id = next(self._ids)
            due_s = -math.inf if at_sim_time_s is None else at_sim_time_s
            bisect.insort(self._order, (due_s, command_id))
            self._by_id[command_id] = Submitted(
                command_id, at_sim_time_s, apply, time.monotonic(), promise
            )
        return command_id

    def run_due(self, sim_time_s: float, run: Callable[[Submitted], None]) -> None:
        """Take out the submissions due at an update at sim_time_s and `run` each, in the order
        they came, under the lock: a cancel sees each either pending or in force."""
        with self._lock:
            if not self._order or self._order[0][0] > sim_time_s + DUE_TOLERANCE_S:
                return
            cut = bisect.bisect_right(self._order, (sim_time_s + DUE_TOLERANCE_S, math.inf))
            due = [self._by_id.pop(command_id) for _, command_id in self._order[:cut]]
            due.sort(key=lambda submitted: submitted.command_id)
            del self._order[:cut]
            for submitted in due:
                run(submitted)

    def cancel(
        self, command_ids: Collection[int] | None = None, *, scheduled_before: float | None = None
    ) -> list[int]:
        """Drop pending submissions: those numbered (None: every one), or, with
        scheduled_before, those naming an at_sim_time_s that came before that monotonic time
        (math.inf: all such). The numbers dropped, in order."""
        with self._lock:
            if scheduled_before is not None:
                dropped = [
                    s.command_id
                    for s in self._by_id.values()
                    if s.at_sim_time_s is not None and s.given_at < scheduled_before
                ]
            elif command_ids is None:
                dropped = list(self._by_id)
            else:
                dropped = [i for i in command_ids if i in self._by_id]
            for command_id in dropped:
                del self._by_id[command_id]
            gone = set(dropped)
            self._order = [key for key in self._order if key[1] not in gone]
        return sorted(dropped)

    def last_promise(self) -> Promise | None:
        """The gains of the newest pending gains change, None when none is pending."""
        with self._lock:
            promised = [(i, s.promise) for i, s in self._by_id.items() if s.promise is not None]
        return max(promised, key=lambda pair: pair[0])[1] if promised else None

    def __len__(self) -> int:
        with self._lock:
            return len(self._by_id)
