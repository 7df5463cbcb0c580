"""`velkin up`'s supervision: a service that exits is started again, with backoff, and the rest of
the stack keeps running (one service's exit used to stop everything: `kill -TERM` of the
kinematics service ended the stack).

The router and the services (sim, kinematics, controller) are restarted; an observer (recorder,
viewer) is not, since a new recorder would start another file: its exit stops the stack, as does
any child's exit status 2 (it cannot start as asked: a taken port, a second simulator), which a
restart would only repeat.
"""

from __future__ import annotations

import logging
import threading
import time

from velkin.stack.launch import Child, Stack

log = logging.getLogger("velkin.up")

#: Seconds before the 1st, 2nd, ... restart in a row; a child that ran STEADY_S starts afresh.
BACKOFF_S = (1.0, 2.0, 4.0, 8.0, 16.0, 30.0)
STEADY_S = 30.0
CANNOT_START = 2


class Supervisor:
    """Restarts the stack's restartable children when they exit."""

    def __init__(self, stack: Stack, restartable: tuple[str, ...]) -> None:
        self.stack, self.restartable = stack, restartable
        self.failures: dict[str, int] = {}  # restarts in a row, by name
        self.due: dict[str, float] = {}  # when each exited child starts again

    def _exited(self, child: Child) -> bool:
        """Schedule the restart of an exited child; False when the stack must stop instead."""
        code = child.process.returncode
        if child.name not in self.restartable or code == CANNOT_START:
            return False
        lived_s = time.monotonic() - child.started_at
        in_a_row = 0 if lived_s >= STEADY_S else self.failures.get(child.name, 0)
        self.failures[child.name] = in_a_row + 1
        delay_s = BACKOFF_S[min(in_a_row, len(BACKOFF_S) - 1)]
        log.warning(
            "%s exited with %s after %.1f s; starting it again in %.0f s (the rest runs on)",
            child.name,
            code,
            lived_s,
            delay_s,
        )
        self.due[child.name] = time.monotonic() + delay_s
        return True

    def check(self) -> bool:
        """One round: restart what is due, schedule what exited. False: stop the stack."""
        for child in list(self.stack.children):
            if child.running() or child.name in self.due:
                continue
            if not self._exited(child):
                return False
        for name, at in list(self.due.items()):
            if time.monotonic() >= at:
                child = next(c for c in self.stack.children if c.name == name)
                again = self.stack.restart(child)
                del self.due[name]
                log.info("started %s again (pid %d)", name, again.process.pid)
        return True

    def run(self, stop: threading.Event, *, every_s: float = 0.5) -> int:
        """Supervise until `stop` is set (0), or until a child that is not restarted exits (1)."""
        while not stop.wait(every_s):
            if not self.check():
                log.error("stopping the stack: %s", self.stack.describe_failures())
                return 1
        return 0
