"""`velkin up`'s supervision: a child that exits is started again, with backoff, and the rest of
the stack keeps running (one service's exit used to stop everything: `kill -TERM` of the
kinematics service ended the stack, and a SIGKILLed recorder or Foxglove server, or a recorder
whose disk filled, stopped the arm mid-motion).

The router and the services (sim, kinematics, controller) are restarted as they were; a service
that exits with status 2 (it cannot start as asked: a taken port, a second simulator) stops the
stack, since a restart would only repeat it. An observer (recorder, viewer, Foxglove server) is
restarted too, after the same backoff, and one that writes a file writes a NEW one: run.mcap,
then run.1.mcap, run.2.mcap, ... (never over a file that exists, so that what the old one wrote
can be recovered). An observer that exits with status 2 is not started again, and the stack runs
on without it. A recorder on a full disk exits (status 1) at its first write: it is restarted onto
a new file after 1, 2, 4, 8, 16, then every 30 s (each try leaves a small file), never in a tight
loop. Every loss is logged as a warning naming the child, its exit and its new file.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping
from pathlib import Path

from velkin.stack.launch import Child, Stack

log = logging.getLogger("velkin.up")

#: Seconds before the 1st, 2nd, ... restart in a row; a child that ran STEADY_S starts afresh.
BACKOFF_S = (1.0, 2.0, 4.0, 8.0, 16.0, 30.0)
STEADY_S = 30.0
CANNOT_START = 2


def next_free(path: Path) -> Path:
    """The first of PATH's siblings stem.1.suffix, stem.2.suffix, ... that does not exist."""
    number = 1
    while (candidate := path.with_name(f"{path.stem}.{number}{path.suffix}")).exists():
        number += 1
    return candidate


def with_new_file(command: list[str], flag: str, first: Path) -> list[str]:
    """`command` with the value after `flag` (the file it writes) replaced by a free name next
    to `first`."""
    at = command.index(flag) + 1
    return [*command[:at], str(next_free(first)), *command[at + 1 :]]


class Supervisor:
    """Restarts the stack's restartable children and its observers when they exit."""

    def __init__(
        self,
        stack: Stack,
        restartable: tuple[str, ...],
        *,
        observers: Mapping[str, str | None] | None = None,
    ) -> None:
        """`observers`: each observer's name, and the flag that names the file it writes (None
        for one that writes none)."""
        self.stack, self.restartable = stack, restartable
        self.observers = dict(observers or {})
        self.failures: dict[str, int] = {}  # restarts in a row, by name
        self.due: dict[str, tuple[float, list[str]]] = {}  # when and how each starts again
        self.first_files: dict[str, Path] = {}  # the file each observer wrote first

    def _exited(self, child: Child) -> bool:
        """Schedule the restart of an exited child; False when the stack must stop instead."""
        code = child.process.returncode
        observer = child.name in self.observers
        if code == CANNOT_START and observer:
            self._give_up(child)
            return True
        if code == CANNOT_START or not (observer or child.name in self.restartable):
            return False
        lived_s = time.monotonic() - child.started_at
        in_a_row = 0 if lived_s >= STEADY_S else self.failures.get(child.name, 0)
        self.failures[child.name] = in_a_row + 1
        delay_s = BACKOFF_S[min(in_a_row, len(BACKOFF_S) - 1)]
        command, writing = self._next_command(child)
        log.warning(
            "%s exited with %s after %.1f s; starting it again in %.0f s (the rest runs on)%s",
            child.name,
            code,
            lived_s,
            delay_s,
            writing,
        )
        self.due[child.name] = (time.monotonic() + delay_s, command)
        return True

    def _next_command(self, child: Child) -> tuple[list[str], str]:
        """The command that starts `child` again, and what to say about its file."""
        flag = self.observers.get(child.name)
        if flag is None or flag not in child.command:
            return child.command, ""
        old = Path(child.command[child.command.index(flag) + 1])
        first = self.first_files.setdefault(child.name, old)
        command = with_new_file(child.command, flag, first)
        new = command[command.index(flag) + 1]
        return command, f"; it writes {new} next, and {old} is kept as it was left"

    def _give_up(self, child: Child) -> None:
        """An observer that cannot start as asked: leave it out, and say so."""
        log.error(
            "%s exited with status %d (it cannot start as asked; see its log%s): not started "
            "again, the stack runs on without it",
            child.name,
            CANNOT_START,
            f", {child.log_path}" if child.log_path else "",
        )
        self.stack.forget(child)

    def check(self) -> bool:
        """One round: restart what is due, schedule what exited. False: stop the stack."""
        for child in list(self.stack.children):
            if child.running() or child.name in self.due:
                continue
            if not self._exited(child):
                return False
        for name, (at, command) in list(self.due.items()):
            if time.monotonic() >= at:
                child = next(c for c in self.stack.children if c.name == name)
                again = self.stack.restart(child, command)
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
