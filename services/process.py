"""What every velkin process does alike: logging, stopping cleanly on SIGINT or SIGTERM, and
saying which extra to install when an optional dependency is missing (how it takes the CPU is
velkin.scheduling)."""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import faulthandler
import importlib.util
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import NoReturn, Self, TypeVar

from velkin.scheduling import log_cpus_taken


def process_gone(pid: int) -> bool:
    """Whether process `pid` has ended on this machine (one that has exited but that its parent
    has not reaped yet, a zombie, has ended too)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # someone else's process: it runs
        return False
    with contextlib.suppress(OSError, IndexError):  # Linux says a zombie's state in /proc
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] in ("Z", "X")
    return False


class StartupError(Exception):
    """A process cannot start as asked (its text says why, in one line): the CLI prints it and
    exits with status 2, like a bad flag."""


#: The optional dependencies, by import name -> the extra of pyproject.toml that installs it.
EXTRAS = {"foxglove": "foxglove", "rosbags": "ros2"}


class MissingExtra(StartupError):
    """A command needs an optional dependency that is not installed: its text names the extra."""

    def __init__(self, extra: str, *, needed_by: str = "") -> None:
        who = f"{needed_by} " if needed_by else ""
        super().__init__(f"{who}needs the {extra} extra: pip install 'velkin[{extra}]'")


def missing_extra(error: ModuleNotFoundError) -> MissingExtra | None:
    """The extra that installs the module an import did not find, when it is one of EXTRAS."""
    extra = EXTRAS.get((error.name or "").partition(".")[0])
    return None if extra is None else MissingExtra(extra)


def require_extra(module: str, *, needed_by: str = "") -> None:
    """Raise MissingExtra unless the optional dependency `module` (a key of EXTRAS) is installed."""
    if importlib.util.find_spec(module) is None:
        raise MissingExtra(EXTRAS[module], needed_by=needed_by)


class Closable:
    """A resource that closes when its `with` block is left; `close` is safe to call twice."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


#: The exit status of a process one of whose threads died (sysexits' EX_SOFTWARE).
EXIT_THREAD_DIED = 70
T = TypeVar("T")


#: A velkin process writes every thread's stack to its log on this signal, and goes on (sent by
#: launch.stop_process after SIGINT's grace: a Panda demo's controller once hung, saying nothing).
STACKS_SIGNAL = signal.SIGUSR1


def setup_logging(name: str) -> logging.Logger:
    """Log lines `time level name: message` to stderr; VELKIN_LOG_LEVEL sets the level.

    From here on a thread that dies of an exception takes the process down (see
    `exit_when_a_thread_dies`): a process is whole or gone, never half alive with a healthy status.
    STACKS_SIGNAL writes the stacks (faulthandler: even while the main thread waits in native code).
    """
    logging.basicConfig(
        level=os.environ.get("VELKIN_LOG_LEVEL", "INFO").upper(),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    threading.excepthook = exit_when_a_thread_dies
    faulthandler.register(STACKS_SIGNAL, file=sys.stderr, all_threads=True)
    logger = logging.getLogger(f"velkin.{name}")
    log_cpus_taken(logger)
    return logger


def exit_when_a_thread_dies(hook: threading.ExceptHookArgs) -> None:
    """threading.excepthook: log the thread's death as critical and end the process at once.

    A control loop or a writer thread that dies would leave its process serving queries and
    holding its liveliness token while it does nothing; exiting drops the token, so that the
    watchdogs and supervisors see what happened. Exiting at once (no clean shutdown) is deliberate:
    the other threads may be waiting on the dead one.
    """
    if hook.exc_type is SystemExit:
        return
    name = hook.thread.name if hook.thread else "?"
    die_loudly(f"thread {name}", hook.exc_value or hook.exc_type())


def die_loudly(what: str, error: BaseException) -> NoReturn:
    """Log `what` died of `error` (its traceback) as critical, and end the process at once with
    EXIT_THREAD_DIED (exit_when_a_thread_dies says why at once)."""
    logging.getLogger("velkin").critical(
        "%s died: the process exits with status %d",
        what,
        EXIT_THREAD_DIED,
        exc_info=(type(error), error, error.__traceback__),
    )
    logging.shutdown()
    os._exit(EXIT_THREAD_DIED)


def dies_loudly(what: str, work: Callable[[T], None]) -> Callable[[T], None]:
    """`work` as a Zenoh callback that takes its process down loudly when it raises: Zenoh
    would print the error and go on calling it, a simulator then serving queries and holding
    its token while it no longer steps (work must handle what bad input it expects itself)."""

    def called(argument: T) -> None:
        try:
            work(argument)
        except Exception as error:  # whatever it was, the process ends on it
            die_loudly(what, error)

    return called


class RateLimitedLog:
    """Counts an event (a message that does not decode, a sample from a stranger) and logs it at
    most once per interval, with how many came since, so that a flood of garbage costs a line a
    second and not a line a message."""

    def __init__(self, logger: logging.Logger, what: str, *, interval_s: float = 1.0) -> None:
        self.logger, self.what, self.interval_s = logger, what, interval_s
        self.count = 0
        self._logged_count = 0
        self._next_log = 0.0
        self._lock = threading.Lock()

    def __call__(self, reason: object) -> None:
        """One more such event, for `reason` (the latest reason is the one logged)."""
        with self._lock:
            self.count += 1
            now = time.monotonic()
            if now < self._next_log:
                return
            since, self._logged_count = self.count - self._logged_count, self.count
            self._next_log = now + self.interval_s
        self.logger.warning(
            "%s (%d since the last report, %d in all): %s", self.what, since, self.count, reason
        )


def stop_event_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM, so that the main loop can leave its `with` blocks.

    The handler only writes a byte to a pipe, and a thread of its own sets the event. Python
    runs a handler in the main thread between two bytecodes, which may be inside `stop.wait`
    with the event's lock held: a handler that set the event itself then waited for that lock
    forever (a kinematics service that outlived its `velkin up`, its stack showing the handler
    nested in Event.wait; tests/stack/services/test_lifecycle.py)."""
    stop = threading.Event()
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)

    def handle(_signum: int, _frame: FrameType | None) -> None:
        with contextlib.suppress(BlockingIOError):  # full: a byte already waits to be read
            os.write(write_end, b"\0")

    def set_on_a_signal() -> None:
        os.read(read_end, 1)
        stop.set()

    threading.Thread(target=set_on_a_signal, name="stop-on-signal", daemon=True).start()
    signal.signal(signal.SIGINT, handle)
    signal.signal(signal.SIGTERM, handle)
    return stop


#: How often a main thread waiting for its stop event looks again (wait_until_stopped).
STOP_POLL_S = 0.2


def wait_until_stopped(stop: threading.Event) -> None:
    """Wait for `stop` in short waits, so that a signal's handler gets to set it.

    Python runs a signal's handler in the main thread, between bytecodes; a signal that Linux
    delivers to another thread (a Zenoh thread) does not interrupt the main thread's wait for a
    lock. Waiting without a timeout, a router killed with its `velkin up` (SIGTERM from
    PR_SET_PDEATHSIG) waited on, idle, in 2 of 8 runs of tests/stack/services/test_lifecycle.py.
    """
    while not stop.wait(STOP_POLL_S):
        pass


def read_bounded(path: Path, limit: int, what: str, error: type[ValueError] = ValueError) -> bytes:
    """An untrusted file's bytes, at most `limit` of them (never more read), or `error` in one
    line naming `what` and the file: it cannot be read, or it is larger."""
    try:
        with path.open("rb") as file:
            data = file.read(limit + 1)
    except OSError as failure:
        raise error(f"{what} {str(path)!r}: cannot read it ({failure.strerror})") from None
    if len(data) > limit:
        raise error(f"{what} {str(path)!r}: larger than {limit} bytes")
    return data


def numbers(count: int | None = None) -> Callable[[str], tuple[float, ...]]:
    """An argparse type: `count` finite numbers written a,b,c (None: one or more; the robot's
    joint count is checked once the robot is known)."""
    many = "one or more" if count is None else str(count)

    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {many} comma-separated numbers"
            ) from None
        if count is not None and len(values) != count:
            raise argparse.ArgumentTypeError(f"{text!r} has {len(values)} numbers, not {count}")
        if not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"{text!r} is not {many} finite numbers")
        return values

    return parse


#: Set by velkin.stack.launch in each child it starts: the pid the child must not outlive.
PARENT_PID_ENV = "VELKIN_PARENT_PID"
#: Set by velkin.stack.launch in each child it starts: which stack started it (its services'
#: liveliness tokens carry it, so that a stack's "ready" means its own processes are).
RUN_ID_ENV = "VELKIN_RUN_ID"


def run_id() -> str | None:
    """The id of the stack that started this process, or None when none did."""
    return os.environ.get(RUN_ID_ENV) or None


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent() -> None:
    """Under a velkin parent (PARENT_PID_ENV), ask Linux for SIGTERM when the parent goes, however
    it goes (SIGKILL, a closed terminal's SIGHUP): a killed `velkin up` left its router,
    simulator, kinematics and controller running under PID 1. If the parent is gone already,
    leave now. Elsewhere than Linux, or without the variable, nothing happens.

    Linux signals the death of the parent thread that started the child: velkin starts its
    children from the main thread."""
    expected = os.environ.pop(PARENT_PID_ENV, None)
    if expected is None or not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != int(expected):  # gone before the prctl, or behind a wrapper process
        try:
            os.kill(int(expected), 0)
        except ProcessLookupError:
            raise SystemExit(
                f"velkin: the process that started this one ({expected}) is gone"
            ) from None
