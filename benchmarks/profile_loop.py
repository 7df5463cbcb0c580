"""Where the lockstep loop's time goes: py-spy samples the simulator, the controller and the
kinematics service of a lockstep stack (the tool commanded; the controller inverts the kinematics
itself, so the kinematics service idles) and prints, per process, the functions that hold the
most samples.

    python benchmarks/profile_loop.py [--seconds 5] [--robot rrbot] [--top 12] [--output DIR]
                                       [--observers] [--native]

First, for CPU_WINDOW_S, each process's CPU time (user and system, from /proc, every thread's,
Zenoh's and Rerun's native ones too) per period of the loop, and its busiest threads' (Python's
own by thread id, Zenoh's runtime threads by name): on 2 cores, what an observer spends is the
loop's to lose. Each process's samples are then also written as a flame graph
(DIR/NAME.svg) and as collapsed stacks
(DIR/NAME.txt). "self" counts the samples in which a function itself was running; "total" those
in which it was on the stack. Threads waiting (idle, blocked on a channel) are left out
(py-spy's default), so the figures are the work done. Needs py-spy (`pip install py-spy`) and the
right to trace the processes (root, or ptrace_scope 0). With --native, a thread waiting in native
code (a Zenoh channel's recv) counts as working: read the CPU figures above for what is spent.
"""

from __future__ import annotations

import argparse
import collections
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh
from thread_counts import label, spent, threads_of

from velkin.robot.selection import RobotChoice
from velkin.schemas import controller as control
from velkin.schemas.sim import JOINT_STATES
from velkin.stack.launch import Stack, free_loopback_port
from velkin.stack.up import UpConfig, start_stack
from velkin.transport.rpc import call
from velkin.transport.session import open_session

PROFILED = ("sim", "controller", "kinematics")
CPU_WINDOW_S = 3.0
OBSERVERS = ("recorder", "viewer")


def py_spy() -> str | None:
    """py-spy on the PATH, or beside this Python (a virtual environment's bin/)."""
    beside = Path(sys.executable).with_name("py-spy")
    return shutil.which("py-spy") or (str(beside) if beside.exists() else None)


def record(
    spy: str, pid: int, seconds: float, out: Path, fmt: str, *, native: bool = False
) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [
            spy,
            "record",
            "--pid",
            str(pid),
            "--duration",
            str(round(seconds)),
            "--rate",
            "250",
            "--format",
            fmt,
            "--output",
            str(out),
            # native frames need the process paused while it is sampled
            *(["--native"] if native else ["--nonblocking"]),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def cpu_per_period(
    session: zenoh.Session, namespace: str, pids: dict[str, int], window_s: float
) -> tuple[float, dict[str, float], dict[str, dict[str, float]]]:
    """Steps per second over window_s, each process's CPU microseconds per step, and each of its
    threads' (the busiest first)."""
    steps = [0]
    counter = session.declare_subscriber(
        JOINT_STATES.key_in(namespace), lambda _sample: steps.__setitem__(0, steps[0] + 1)
    )
    before = {name: threads_of(pid) for name, pid in pids.items()}
    first, started = steps[0], time.monotonic()
    time.sleep(window_s)
    after = {name: threads_of(pid) for name, pid in pids.items()}
    counted, elapsed = steps[0] - first, time.monotonic() - started
    counter.undeclare()  # type: ignore[no-untyped-call]
    threads = {}
    for name in pids:
        used = spent(before[name], after[name]).items()
        threads[name] = {
            label(tid, thread.name): 1e6 * thread.cpu_s / max(counted, 1)
            for tid, thread in sorted(used, key=lambda item: -item[1].cpu_s)
        }
    per_step = {name: sum(times.values()) for name, times in threads.items()}
    return counted / elapsed, per_step, threads


def summarise(collapsed: Path, top: int) -> list[tuple[str, int, int]]:
    """(function, self samples, total samples), the most `self` first."""
    own: collections.Counter[str] = collections.Counter()
    total: collections.Counter[str] = collections.Counter()
    for line in collapsed.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = [f.split(" (")[0] + " (" + f.split(" (")[-1] for f in stack.split(";")]
        own[frames[-1]] += int(count)
        for frame in set(frames):
            total[frame] += int(count)
    return [(f, n, total[f]) for f, n in own.most_common(top)]


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=5.0, help="how long to sample")
    parser.add_argument("--robot", default="rrbot", help="the arm (default: rrbot)")
    parser.add_argument("--top", type=int, default=12, help="functions shown per process")
    parser.add_argument("--output", type=Path, help="where the flame graphs go (default: a temp)")
    parser.add_argument(
        "--observers",
        action="store_true",
        help="attach the recorder and the viewer too (writing into --output), and profile them",
    )
    parser.add_argument(
        "--native",
        action="store_true",
        help="sample native frames too (Zenoh's, numpy's, pybullet's), where Python shows one line",
    )
    args = parser.parse_args()
    if (spy := py_spy()) is None:
        print("py-spy is not installed: pip install py-spy", file=sys.stderr)
        return 2
    out = args.output or Path(tempfile.mkdtemp(prefix="velkin-profile-"))
    out.mkdir(parents=True, exist_ok=True)
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        robot=RobotChoice(args.robot),
        clock="lockstep",
        log_dir=out / "logs",
        record=out / "run.mcap" if args.observers else None,
        rrd=out / "run.rrd" if args.observers else None,
    )
    profiled = PROFILED + (OBSERVERS if args.observers else ())
    with Stack(config.options, log_dir=config.log_dir) as stack:
        start_stack(config, stack)
        pids = {c.name: c.process.pid for c in stack.children if c.name in profiled}
        with open_session(config.options) as session:
            command = control.EndEffectorVelocityCommand(vx=0.0, vy=0.05, vz=0.0)
            call(session, config.namespace, control.END_EFFECTOR_VELOCITY, command)
            time.sleep(1.0)
            every = {c.name: c.process.pid for c in stack.children}
            rate, per_step, threads = cpu_per_period(session, config.namespace, every, CPU_WINDOW_S)
            samplers = [
                record(spy, pid, args.seconds, out / f"{name}.{ext}", fmt, native=args.native)
                for name, pid in pids.items()
                for ext, fmt in (("txt", "raw"), ("svg", "flamegraph"))
            ]
            for sampler in samplers:
                sampler.wait(timeout=args.seconds + 60)
    print(f"\nCPU per period over {CPU_WINDOW_S:.0f} s, {rate:.0f} steps/s (every thread's)")
    for name, us in sorted(per_step.items(), key=lambda item: -item[1]):
        busiest = sorted(threads[name].items(), key=lambda item: -item[1])[:6]
        spread = ", ".join(f"{thread} {spent:.0f}" for thread, spent in busiest if spent > 0)
        print(f"  {name:<12} {us:6.0f} us a period, {us * rate / 1e4:5.1f} % of a core: {spread}")
    for name in pids:
        collapsed = out / f"{name}.txt"
        if not collapsed.exists():
            print(f"{name}: no samples (py-spy could not trace it)")
            continue
        rows = summarise(collapsed, args.top)
        samples = sum(int(line.rpartition(" ")[2]) for line in collapsed.read_text().splitlines())
        print(f"\n{name}: {samples} samples of work; flame graph {out / (name + '.svg')}")
        for function, own, total in rows:
            print(
                f"  self {100 * own / samples:5.1f} %  total {100 * total / samples:5.1f} %  "
                f"{function}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
