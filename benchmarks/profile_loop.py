"""Where the lockstep loop's time goes: py-spy samples the simulator, the controller and the
kinematics service of a lockstep stack (the tool commanded, so that every period also asks the
kinematics service) and prints, per process, the functions that hold the most samples.

    python benchmarks/profile_loop.py [--seconds 5] [--robot rrbot] [--top 12] [--output DIR]

Each process's samples are also written as a flame graph (DIR/NAME.svg) and as collapsed stacks
(DIR/NAME.txt). "self" counts the samples in which a function itself was running; "total" those
in which it was on the stack. Threads waiting (idle, blocked on a channel) are left out
(py-spy's default), so the figures are the work done. Needs py-spy (`pip install py-spy`) and the
right to trace the processes (root, or ptrace_scope 0).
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

from velkin.robot.selection import RobotChoice
from velkin.schemas import controller as control
from velkin.stack.launch import Stack, free_loopback_port
from velkin.stack.up import UpConfig, start_stack
from velkin.transport.rpc import call
from velkin.transport.session import open_session

PROFILED = ("sim", "controller", "kinematics")
OBSERVERS = ("recorder", "viewer")


def py_spy() -> str | None:
    """py-spy on the PATH, or beside this Python (a virtual environment's bin/)."""
    beside = Path(sys.executable).with_name("py-spy")
    return shutil.which("py-spy") or (str(beside) if beside.exists() else None)


def record(spy: str, pid: int, seconds: float, out: Path, fmt: str) -> subprocess.Popen[bytes]:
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
            "--nonblocking",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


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
            samplers = [
                record(spy, pid, args.seconds, out / f"{name}.{ext}", fmt)
                for name, pid in pids.items()
                for ext, fmt in (("txt", "raw"), ("svg", "flamegraph"))
            ]
            for sampler in samplers:
                sampler.wait(timeout=args.seconds + 60)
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
