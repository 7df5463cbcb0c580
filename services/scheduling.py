"""How a velkin process takes the CPU: an observer runs niced below the control loop
(`--nice`), the loop's processes may run under SCHED_FIFO (`--rt-priority`), and so may a
recorder on a machine with other real-time work, below the loop's priority; any process may be
kept to some CPUs (`--cpus`)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os


def add_nice_argument(parser: argparse.ArgumentParser, *, default: int) -> None:
    """--nice: how much lower than the control loop this observer runs (CPU priority)."""
    parser.add_argument(
        "--nice",
        type=int,
        default=default,
        metavar="N",
        help="run at this much lower CPU priority, so that the control loop comes first "
        "(default: %(default)s; 0 keeps the normal priority)",
    )


def lower_priority(niceness: int) -> None:
    """Give the CPU to the control loop first; this process catches up while the loop waits."""
    if niceness > 0:
        os.nice(niceness)


#: The SCHED_FIFO priority `velkin up --rt-priority` suggests: above every normal process, below
#: the kernel's own threads (which run at 50 and up on PREEMPT_RT kernels).
SUGGESTED_RT_PRIORITY = 20


def add_rt_priority_argument(
    parser: argparse.ArgumentParser,
    *,
    default: int = 0,
    what: str = "this process",
    why: str | None = None,
) -> None:
    """--rt-priority: real-time scheduling of a process on the loop's path (simulator,
    controller, kinematics), or of a recorder, below the loop's (`why` says what it is for)."""
    why = why or (
        f"so that other work on the machine cannot delay it. {SUGGESTED_RT_PRIORITY} is a sane "
        "choice. The realtime clock only: a lockstep loop has no time to keep, and under "
        "SCHED_FIFO it runs flat out on every core and starves the rest"
    )
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=default,
        metavar="N",
        help=f"run {what} (and the Zenoh threads that carry its messages) under SCHED_FIFO at "
        f"priority N (1-99), {why}; needs root, CAP_SYS_NICE or an rtprio limit (ulimit -r), "
        "and where refused runs at normal priority and says so. 0: off (default: %(default)s)",
    )


def take_realtime_priority(priority: int, logger: logging.Logger) -> str | None:
    """Put the whole process under SCHED_FIFO at `priority`: every thread up now, and every one
    started later (glibc gives a new thread its creator's policy); None when it runs so, else
    why not (logged as a warning: the process goes on at normal priority)."""
    if priority <= 0:
        return "not asked for (--rt-priority 0)"
    if not 1 <= priority <= 99:
        return f"--rt-priority {priority} is outside 1-99"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        for task in os.listdir("/proc/self/task"):  # the threads already up (numpy's BLAS...)
            with contextlib.suppress(ProcessLookupError):  # one that ended meanwhile
                os.sched_setscheduler(int(task), os.SCHED_FIFO, os.sched_param(priority))
    except OSError as error:  # PermissionError without the right, others where unsupported
        why = (
            f"SCHED_FIFO {priority} refused ({error.strerror or error}): running at normal priority"
        )
        logger.warning("%s; run as root, with CAP_SYS_NICE, or raise `ulimit -r`", why)
        return why
    logger.info("under SCHED_FIFO at priority %d", priority)
    return None


def cpu_text(cpus: frozenset[int] | set[int]) -> str:
    """A CPU set as a list such as 0,2-3."""
    spans: list[list[int]] = []
    for cpu in sorted(cpus):
        if spans and cpu == spans[-1][1] + 1:
            spans[-1][1] = cpu
        else:
            spans.append([cpu, cpu])
    return ",".join(str(a) if a == b else f"{a}-{b}" for a, b in spans)


def cpu_list(text: str) -> frozenset[int]:
    """argparse type of --cpus: a list such as 0, 0,2 or 1-3, each a CPU this process may run
    on (os.sched_getaffinity)."""
    cpus: set[int] = set()
    allowed = os.sched_getaffinity(0)
    for part in text.split(","):
        first, dash, last = part.strip().partition("-")
        try:
            low, high = int(first), int(last) if dash else int(first)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a list of CPUs (such as 0, 0,2 or 1-3)"
            ) from None
        if low > high:
            raise argparse.ArgumentTypeError(f"{part.strip()!r}: a range runs from low to high")
        if not 0 <= low <= high <= max(allowed):
            raise argparse.ArgumentTypeError(
                f"{part.strip()!r}: this process may run on CPUs {cpu_text(allowed)} only"
            )
        cpus.update(range(low, high + 1))
    if not cpus <= allowed:
        raise argparse.ArgumentTypeError(
            f"CPUs {cpu_text(cpus - allowed)} are not among the CPUs this process may run on "
            f"({cpu_text(allowed)})"
        )
    return frozenset(cpus)


def add_cpus_argument(parser: argparse.ArgumentParser) -> None:
    """--cpus: the CPUs every thread of a process runs on (its CPU affinity)."""
    parser.add_argument(
        "--cpus",
        type=cpu_list,
        default=None,
        metavar="LIST",
        help="run every thread of this process, Zenoh's too, on these CPUs only (a list such "
        "as 0, 0,2 or 1-3; `taskset -a`): a lockstep loop's simulator and controller on one "
        "CPU hand each message over without waking another core (velkin up --loop-cpu; "
        "docs/benchmarks.md). Default: wherever the OS schedules it",
    )


#: The CPUs --cpus kept this process to (empty: not kept), for its log once it is set up.
_taken: list[frozenset[int]] = []


def take_cpus(cpus: frozenset[int] | None) -> None:
    """Run every thread of this process, those up now and every one started later (a new thread
    inherits its creator's affinity), on `cpus` (None: leave it as it is); ValueError, one
    line, where the OS refuses."""
    if cpus is None:
        return
    pinned: set[str] = set()
    try:
        os.sched_setaffinity(0, cpus)
        while unpinned := set(os.listdir("/proc/self/task")) - pinned:  # one may start another
            for task in unpinned:
                with contextlib.suppress(ProcessLookupError):  # one that ended meanwhile
                    os.sched_setaffinity(int(task), cpus)
                pinned.add(task)
    except OSError as error:
        raise ValueError(f"--cpus {cpu_text(cpus)}: {error.strerror or error}") from None
    _taken.append(cpus)


def log_cpus_taken(logger: logging.Logger) -> None:
    """Say in the log which CPUs --cpus kept this process to, if it did."""
    if _taken:
        logger.info("on CPUs %s (--cpus)", cpu_text(_taken[-1]))
