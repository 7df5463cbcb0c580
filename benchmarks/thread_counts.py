"""What a process's threads cost over a window, from /proc: CPU time and context switches (how
often a thread went to sleep or was put off the CPU: each is a wake-up to come), summed over the
threads, per period of a loop."""

from __future__ import annotations

import os
from dataclasses import dataclass

#: The kernel's clock ticks a second, the unit of CPU time in /proc/PID/task/TID/stat.
TICKS_PER_S = os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class ThreadCounts:
    """A process's threads' CPU seconds and context switches, summed, at one moment."""

    cpu_s: float
    switches: int

    @classmethod
    def of(cls, pid: int) -> ThreadCounts:
        cpu_ticks = switches = 0
        tasks = f"/proc/{pid}/task"
        for task in os.listdir(tasks):
            try:
                with open(f"{tasks}/{task}/stat") as stat:
                    fields = stat.read().rsplit(")", 1)[1].split()
                with open(f"{tasks}/{task}/status") as status:
                    lines = status.read().splitlines()
            except FileNotFoundError:  # a thread that ended meanwhile
                continue
            cpu_ticks += int(fields[11]) + int(fields[12])  # utime, stime
            switches += sum(int(line.split()[1]) for line in lines if "ctxt_switches" in line)
        return cls(cpu_ticks / TICKS_PER_S, switches)


def per_period(before: ThreadCounts, after: ThreadCounts, periods: int) -> dict[str, float]:
    """CPU microseconds and context switches a period between two counts."""
    periods = max(periods, 1)
    return {
        "cpu_us": (after.cpu_s - before.cpu_s) * 1e6 / periods,
        "switches": (after.switches - before.switches) / periods,
    }
