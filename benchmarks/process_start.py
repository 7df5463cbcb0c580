"""What starting a velkin process costs: the CPU of `velkin COMMAND --help` (Python, the command's
imports and its parser: what every start pays before its own set-up) for each process a stack
runs, and the wall time and CPU until a lockstep rrbot stack is ready, each beside the same with
OpenBLAS's thread pool as it was before velkin set one thread (OPENBLAS_NUM_THREADS set to the
CPUs the process may use), the two alternating.

    python benchmarks/process_start.py [--starts 10] [--stacks 4] [--json]

A test suite starts several hundred such processes (`make test`), and a stack's start is the
wait before a user's first command; each figure is the median and p99 over the starts.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from stats import latency_summary, print_json, print_table

from velkin.cli import BLAS_THREAD_VARIABLES
from velkin.stack.launch import Stack, free_loopback_port, velkin_command
from velkin.stack.up import UpConfig, start_stack

#: `velkin up`, and the processes of a stack as it and its observers start them
COMMANDS = ("up", "router", "sim", "kinematics", "controller", "record", "view")
#: OpenBLAS as numpy loads it when nothing says otherwise: a thread per CPU
POOLED = str(len(os.sched_getaffinity(0)))


def children_cpu_s() -> float:
    used = resource.getrusage(resource.RUSAGE_CHILDREN)
    return used.ru_utime + used.ru_stime


def environment(pooled: bool) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    return {**env, "OPENBLAS_NUM_THREADS": POOLED} if pooled else env


def help_cpu_s(command: str, pooled: bool) -> float:
    """One `velkin COMMAND --help`: its CPU, user and system."""
    before = children_cpu_s()
    subprocess.run(
        velkin_command(command, "--help"),
        env=environment(pooled),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        check=True,
    )
    return children_cpu_s() - before


def stack_start(pooled: bool) -> tuple[float, float]:
    """A lockstep rrbot stack (router, sim, kinematics, controller) started until ready, then
    stopped: the wall time to ready, and its processes' CPU."""
    saved = os.environ.copy()
    os.environ.clear()
    os.environ.update(environment(pooled))  # the stack's children take this process's environment
    try:
        with tempfile.TemporaryDirectory() as folder:
            config = UpConfig(
                listen=f"tcp/127.0.0.1:{free_loopback_port()}",
                clock="lockstep",
                until_s=0.0,  # standing: its CPU is the start's alone
                log_dir=Path(folder),
            )
            before, started = children_cpu_s(), time.perf_counter()
            with Stack(config.options, log_dir=config.log_dir) as stack:
                start_stack(config, stack)
                ready_s = time.perf_counter() - started
            return ready_s, children_cpu_s() - before
    finally:
        os.environ.clear()
        os.environ.update(saved)


def text(values: dict[str, float]) -> str:
    """A latency_summary of seconds, in seconds."""
    return f"median {values['median_us'] / 1e6:.2f} s, p99 {values['p99_us'] / 1e6:.2f} s"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--starts", type=int, default=10, help="--help runs per command and way")
    parser.add_argument("--stacks", type=int, default=4, help="stack starts per way")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    ways = {"one thread (velkin)": False, f"a pool of {POOLED} (before)": True}
    helps: dict[str, dict[str, list[float]]] = {c: {w: [] for w in ways} for c in COMMANDS}
    for command in COMMANDS:
        for _ in range(args.starts):
            for way, pooled in ways.items():
                helps[command][way].append(help_cpu_s(command, pooled))
        print(f"  {command}: {args.starts} starts each way", file=sys.stderr)
    ready: dict[str, list[float]] = {w: [] for w in ways}
    stack_cpu: dict[str, list[float]] = {w: [] for w in ways}
    for _ in range(args.stacks):
        for way, pooled in ways.items():
            ready_s, cpu_s = stack_start(pooled)
            ready[way].append(ready_s)
            stack_cpu[way].append(cpu_s)
    result: dict[str, Any] = {
        "help_cpu": {c: {w: latency_summary(v) for w, v in by.items()} for c, by in helps.items()},
        "stack_ready": {w: latency_summary(v) for w, v in ready.items()},
        "stack_cpu": {w: latency_summary(v) for w, v in stack_cpu.items()},
    }
    if args.json:
        print_json(result)
        return 0
    for command in COMMANDS:
        rows = [(way, text(result["help_cpu"][command][way])) for way in ways]
        print_table(f"CPU of `velkin {command} --help`, by OpenBLAS's threads", rows)
    print_table(
        "A lockstep rrbot stack started until ready: wall time, and its processes' CPU",
        [(way, f"ready {text(result['stack_ready'][way])}; CPU {text(result['stack_cpu'][way])}")
         for way in ways],
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
