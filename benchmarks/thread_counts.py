"""What a process's threads cost over a window, from /proc: each thread's CPU time and context
switches (voluntary: it went to sleep, and its next wake-up is one; involuntary: it was put off
its CPU), by thread id, and their sums per period of a loop."""

from __future__ import annotations

import os
from dataclasses import dataclass

#: The kernel's clock ticks a second, the unit of CPU time in /proc/PID/task/TID/stat.
TICKS_PER_S = os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class ThreadTimes:
    """One thread's name, CPU seconds and context switches so far."""

    name: str
    cpu_s: float = 0.0
    switches: int = 0


def threads_of(pid: int) -> dict[int, ThreadTimes]:
    """A process's threads now, by thread id (one that ends while it is read is left out)."""
    threads = {}
    tasks = f"/proc/{pid}/task"
    for task in os.listdir(tasks):
        try:
            with open(f"{tasks}/{task}/stat") as stat:
                text = stat.read()
            with open(f"{tasks}/{task}/status") as status:
                lines = status.read().splitlines()
        except OSError:  # the thread ended meanwhile
            continue
        fields = text.rsplit(")", 1)[1].split()  # [11], [12]: utime, stime (stat's 14th, 15th)
        threads[int(task)] = ThreadTimes(
            name=text[text.index("(") + 1 : text.rindex(")")],
            cpu_s=(int(fields[11]) + int(fields[12])) / TICKS_PER_S,
            switches=sum(int(line.split()[1]) for line in lines if "ctxt_switches" in line),
        )
    return threads


def label(tid: int, name: str) -> str:
    """A thread as a table names it: "python <tid>" for Python's own threads (the main one, a
    loop, a callback's), Zenoh's runtime threads by their names (tx-0, rx-0, net-0, acc-0)."""
    return f"python {tid}" if name in ("python", "velkin") else name


def spent(before: dict[int, ThreadTimes], after: dict[int, ThreadTimes]) -> dict[int, ThreadTimes]:
    """What each thread alive at `after` spent since `before` (a thread started meanwhile, all
    of its own; one that ended meanwhile is missing, its part of the window with it)."""
    return {
        tid: ThreadTimes(
            now.name,
            now.cpu_s - before.get(tid, ThreadTimes(now.name)).cpu_s,
            now.switches - before.get(tid, ThreadTimes(now.name)).switches,
        )
        for tid, now in after.items()
    }


def per_period(
    before: dict[int, ThreadTimes], after: dict[int, ThreadTimes], periods: int
) -> dict[str, float]:
    """CPU microseconds and context switches a period, all threads summed, between two reads."""
    threads = spent(before, after).values()
    periods = max(periods, 1)
    return {
        "cpu_us": sum(thread.cpu_s for thread in threads) * 1e6 / periods,
        "switches": sum(thread.switches for thread in threads) / periods,
    }
