"""Run a command to its end and write its peak resident memory (KiB) to a file.

`python tests/support/peak_rss.py OUT_FILE COMMAND...`: the command inherits this process's standard
streams, working folder and environment, and this process exits as it did.

Why a process between the test and the command: Linux carries a process's peak RSS across
fork and exec (exec takes the peak of the memory it replaces), so a command forked from pytest,
grown to a gigabyte over a long run, reports that gigabyte as its own peak. Forked from this
small process instead, it reports its own."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path


def main() -> None:
    out, command = Path(sys.argv[1]), sys.argv[2:]
    child = subprocess.Popen(command)
    _, status, usage = os.wait4(child.pid, 0)
    out.write_text(str(usage.ru_maxrss))
    if os.WIFSIGNALED(status):  # end as it ended, so that the caller sees the signal
        signal.signal(os.WTERMSIG(status), signal.SIG_DFL)
        os.kill(os.getpid(), os.WTERMSIG(status))
    sys.exit(os.waitstatus_to_exitcode(status))


def wrapped(command: list[str], out: Path) -> list[str]:
    """COMMAND run under this script, its peak RSS written to `out`."""
    return [sys.executable, str(Path(__file__).resolve()), str(out), *command]


def peak_kib(out: Path) -> int:
    """The peak RSS the script wrote (KiB)."""
    return int(out.read_text())


def own_peak_kib() -> int:
    """This process's own peak RSS (KiB) since its exec: VmHWM, which (unlike ru_maxrss) does not
    count the peak of the process it was forked from."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    raise RuntimeError("no VmHWM in /proc/self/status")


if __name__ == "__main__":
    main()
