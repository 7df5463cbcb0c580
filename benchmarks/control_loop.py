"""The control loop's speed: lockstep across processes beside the same loop in one process, and
realtime at 1 kHz (achieved rate, period jitter, missed periods) beside an empty loop paced the same
way in the same run (benchmarks/pacing_baseline.py), which shows what the machine itself allows.

    python benchmarks/control_loop.py [--lockstep-s 5] [--realtime-s 30] [--robot panda] [--json]

Lockstep: `velkin up --clock lockstep` (router, simulator, kinematics, controller as processes of
their own) with the tool commanded at 0.05 m/s (the controller inverts the kinematics itself
each period); steps per second are counted from the joint states this process receives, in 1 s
windows.
The floor beside it is the same simulator and controller in one process, without Zenoh.
Any arm: the same lockstep stack on --robot (default panda, computed-torque law, all six tool
rows held) beside rrbot's in the same run (target: at least rrbot's steps/s).
The bare pipeline beside them (benchmarks/bare_pipeline.py): the same three processes' message
pattern (state, drive command) with no computation. For both, the simulator's and controller's
CPU and context switches a period, all their threads summed (benchmarks/thread_counts.py). A
lockstep loop is serial, so its period is at least the bare pipeline's plus the work of one
period (the floor's): the benchmark prints that bound beside the ratio.
One CPU: the bare pipeline and rrbot's stack again (alone, then with recorder and viewer) with
the loop's processes on one CPU (`velkin up --loop-cpu`, the last CPU this process may use;
`taskset -c` for the bare pipeline's), each beside its unpinned run.
Realtime: `velkin up --clock realtime`, the same command, for --realtime-s; the simulator's own
status gives jitter (how late each period started) and missed periods (over one period late).
The empty paced loop runs beside realtime runs only: beside a lockstep one it took CPU from the
loop it was not compared with.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from subprocess import PIPE
from typing import Any

import numpy as np
import zenoh
from stats import print_json, print_table
from thread_counts import ThreadCounts, per_period

from velkin.robot.selection import RobotChoice
from velkin.scenarios.local_loop import control_loop
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.sim import Clock
from velkin.stack.launch import Stack, free_loopback_port
from velkin.stack.up import UpConfig, start_stack
from velkin.transport.rpc import call
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import wait_for_services

VELOCITY = (0.0, 0.05, 0.0)


def in_process_steps_per_s(steps: int) -> float:
    """The floor: simulator and controller in this process, no Zenoh, tool mode."""
    with control_loop() as loop:
        loop.core.set_command("end_effector_velocity", VELOCITY, None)
        loop.run(0.1)
        started = time.perf_counter()
        loop.run(steps * loop.simulator.config.period_s)
        return steps / (time.perf_counter() - started)


class StateCounter:
    """Counts the joint states a stack publishes, in wall-clock windows (FIFO channel, drained
    between samples of the count, so that counting costs the loop as little as possible)."""

    def __init__(self, session: zenoh.Session, namespace: str) -> None:
        self.subscriber = session.declare_subscriber(
            sim.JOINT_STATES.key_in(namespace), zenoh.handlers.FifoChannel(1_000_000)
        )
        self.counted = 0

    def _take(self) -> int:
        count = 0
        while self.subscriber.try_recv() is not None:
            count += 1
        return count

    def rates(self, windows: int, window_s: float = 1.0) -> list[float]:
        """Steps per second in each window; `counted` is their states in all."""
        self._take()
        rates, self.counted = [], 0
        for _ in range(windows):
            started, count = time.monotonic(), 0
            while time.monotonic() - started < window_s:
                time.sleep(0.05)
                count += self._take()
            rates.append(count / (time.monotonic() - started))
            self.counted += count
        return rates


#: The loop's two processes, whose threads' CPU and wake-ups a period are counted.
LOOP_PROCESSES = ("sim", "controller")


def loop_counts(stack: Stack) -> dict[str, ThreadCounts]:
    """The loop's processes' thread counts now (velkin's and the bare pipeline's alike)."""
    pids = {child.name: child.process.pid for child in stack.children}
    return {name: ThreadCounts.of(pids[name]) for name in LOOP_PROCESSES}


def loop_costs(
    before: dict[str, ThreadCounts], after: dict[str, ThreadCounts], periods: int
) -> dict[str, dict[str, float]]:
    return {name: per_period(before[name], after[name], periods) for name in LOOP_PROCESSES}


def tool_command(session: zenoh.Session, namespace: str) -> control.EndEffectorVelocityCommand:
    """vy = 0.05 m/s: the three linear rows for the PID law (rrbot), all six for any other."""
    gains = call(session, namespace, control.GAINS, control.GainsRequest())
    vx, vy, vz = VELOCITY
    if gains.law == "pid":
        return control.EndEffectorVelocityCommand(vx=vx, vy=vy, vz=vz)
    return control.EndEffectorVelocityCommand(vx=vx, vy=vy, vz=vz, wx=0.0, wy=0.0, wz=0.0)


def run_stack(
    clock: Clock,
    seconds: float,
    logs: Path,
    *,
    observed: bool = False,
    robot: str = "rrbot",
    loop_cpu: int | None = None,
) -> dict[str, Any]:
    """Start a stack (with a recorder and a viewer when observed; its loop on `loop_cpu` where
    given), command the tool, measure for `seconds`, and return what was seen."""
    pinned = "" if loop_cpu is None else f"-cpu{loop_cpu}"
    work = logs / f"{robot}-{clock}{'-observed' if observed else ''}{pinned}"
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        robot=RobotChoice(robot),
        clock=clock,
        log_dir=work,
        record=work / "run.mcap" if observed else None,
        rrd=work / "run.rrd" if observed else None,
        loop_cpu=loop_cpu,
    )
    with Stack(config.options, log_dir=config.log_dir) as stack:
        start_stack(config, stack)
        with open_session(config.options) as session:
            counter = StateCounter(session, config.namespace)
            command = tool_command(session, config.namespace)
            call(session, config.namespace, control.END_EFFECTOR_VELOCITY, command)
            time.sleep(1.0)
            before = call(session, config.namespace, sim.STATUS, sim.SimStatusRequest())
            counts_before = loop_counts(stack)
            # realtime: an empty loop paced the same way beside it (lockstep has no pace to keep,
            # and the empty loop's wake-ups would only take CPU from the loop it is compared to)
            baseline = None
            if clock == "realtime":
                pacing = [sys.executable, str(Path(__file__).with_name("pacing_baseline.py"))]
                baseline = subprocess.Popen([*pacing, "--seconds", str(seconds)], stdout=PIPE)
            started = time.monotonic()
            rates = counter.rates(max(1, round(seconds)))
            elapsed = time.monotonic() - started
            machine = None
            if baseline is not None:
                machine = json.loads(baseline.communicate(timeout=seconds + 30)[0])
            counts_after = loop_counts(stack)
            after = call(session, config.namespace, sim.STATUS, sim.SimStatusRequest())
            status = call(session, config.namespace, control.STATUS, control.StatusRequest())
    periods = after.periods - before.periods
    return {
        "windows_steps_per_s": rates,
        "median_steps_per_s": float(np.median(rates)),
        "periods": periods,
        "achieved_hz": periods / elapsed,
        "late_periods": after.late_periods - before.late_periods,
        "missed_fraction": (after.late_periods - before.late_periods) / max(periods, 1),
        "jitter_p50_us": after.jitter_p50_us,
        "jitter_p99_us": after.jitter_p99_us,
        "holds": after.holds,
        "controller_halted_because": status.halted_because,
        "controller_compute_median_us": status.loop.compute_median_us,
        "per_period": loop_costs(counts_before, counts_after, periods),
        "empty_loop_baseline": machine,
    }


def run_bare(seconds: float, logs: Path, cpu: int | None = None) -> dict[str, Any]:
    """The bare pipeline (benchmarks/bare_pipeline.py): the same processes' message pattern
    behind a router, with no computation; steps per second counted the same way. Its three
    processes on `cpu` alone where given (as `--loop-cpu` puts velkin's)."""
    pinned = [] if cpu is None else ["taskset", "-c", str(cpu)]
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="bare", connect=(endpoint,))
    script = str(Path(__file__).with_name("bare_pipeline.py"))
    with Stack(options, log_dir=logs / f"bare{'' if cpu is None else cpu}") as stack:
        stack.start_router(endpoint)
        for role in ("kinematics", "controller", "sim"):
            command = [*pinned, sys.executable, script, role, *options.to_flags()]
            stack.start_command(role, command)
        with open_session(options) as session:
            wait_for_services(session, "bare", ["kinematics", "controller", "sim"], timeout_s=30)
            counter = StateCounter(session, "bare")
            time.sleep(1.0)
            before = loop_counts(stack)
            rates = counter.rates(max(1, round(seconds)))
            after = loop_counts(stack)
    return {
        "windows_steps_per_s": rates,
        "median_steps_per_s": float(np.median(rates)),
        "per_period": loop_costs(before, after, counter.counted),
    }


def pinned_runs(seconds: float, logs: Path) -> dict[str, Any] | None:
    """The bare pipeline and rrbot's lockstep stack (alone, then observed) with their loop's
    processes on one CPU (`velkin up --loop-cpu`: the last this process may use); None on a
    machine with one."""
    cpus = os.sched_getaffinity(0)
    if len(cpus) < 2:
        return None
    cpu = max(cpus)
    return {
        "cpu": cpu,
        "bare_pipeline": run_bare(seconds, logs, cpu),
        "lockstep": run_stack("lockstep", seconds, logs, loop_cpu=cpu),
        "lockstep_with_recorder_and_viewer": run_stack(
            "lockstep", seconds, logs, observed=True, loop_cpu=cpu
        ),
    }


def print_one_cpu(
    one_cpu: dict[str, Any],
    lockstep: dict[str, Any],
    bare: dict[str, Any],
    observed: dict[str, Any],
) -> None:
    alone, seen = one_cpu["lockstep"], one_cpu["lockstep_with_recorder_and_viewer"]
    pinned_bare = one_cpu["bare_pipeline"]["median_steps_per_s"]

    def beside(run: dict[str, Any], unpinned: dict[str, Any]) -> str:
        rate = run["median_steps_per_s"]
        return (
            f"median {rate:.0f} steps/s, {rate / unpinned['median_steps_per_s']:.2f}x the "
            f"same unpinned; / bare on one CPU {rate / pinned_bare:.3f}"
        )

    print_table(
        f"Lockstep with the loop's processes on CPU {one_cpu['cpu']} (--loop-cpu), rrbot",
        [
            (
                "bare pipeline on one CPU",
                f"median {pinned_bare:.0f} steps/s, "
                f"{pinned_bare / bare['median_steps_per_s']:.2f}x the bare unpinned",
            ),
            ("velkin on one CPU", beside(alone, lockstep)),
            ("velkin on one CPU, with recorder and viewer", beside(seen, observed)),
        ],
    )


def costs_text(run: dict[str, Any]) -> str:
    """The loop's processes' CPU and context switches a period, as a table shows them."""
    return ", ".join(
        f"{name} {cost['cpu_us']:.0f} us {cost['switches']:.1f}"
        for name, cost in run["per_period"].items()
    )


def _baseline_text(machine: dict[str, Any]) -> str:
    missed = 100 * machine["missed"] / max(machine["periods"], 1)
    return (
        f"missed {machine['missed']} of {machine['periods']} ({missed:.3f} %), "
        f"jitter p50 {machine['jitter_p50_us']:.0f} us, p99 {machine['jitter_p99_us']:.0f} us"
    )


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--lockstep-s", type=float, default=5.0, help="lockstep measurement (default: 5)"
    )
    parser.add_argument(
        "--realtime-s", type=float, default=30.0, help="realtime measurement (default: 30)"
    )
    parser.add_argument(
        "--robot", default="panda", help="the arm compared with rrbot in lockstep (default: panda)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    floor = in_process_steps_per_s(5000)
    with tempfile.TemporaryDirectory() as logs:
        bare = run_bare(args.lockstep_s, Path(logs))
        lockstep = run_stack("lockstep", args.lockstep_s, Path(logs))
        arm = run_stack("lockstep", args.lockstep_s, Path(logs), robot=args.robot)
        observed = run_stack("lockstep", args.lockstep_s, Path(logs), observed=True)
        one_cpu = pinned_runs(args.lockstep_s, Path(logs))
        realtime = observed_realtime = None
        if args.realtime_s > 0:
            realtime = run_stack("realtime", args.realtime_s, Path(logs))
            observed_realtime = run_stack("realtime", args.realtime_s, Path(logs), observed=True)
    result = {
        "in_process_steps_per_s": floor,
        "bare_pipeline": bare,
        "lockstep": lockstep,
        f"lockstep_{args.robot}": arm,
        "lockstep_with_recorder_and_viewer": observed,
        "loop_on_one_cpu": one_cpu,
        "realtime": realtime,
        "realtime_with_recorder_and_viewer": observed_realtime,
    }
    if args.json:
        print_json(result)
        return 0
    rates = lockstep["windows_steps_per_s"]
    bound = 1.0 / (1.0 / bare["median_steps_per_s"] + 1.0 / floor)
    print_table(
        "Lockstep across processes, tool mode (target: >= 1000 steps/s)",
        [
            (
                "separate processes over Zenoh",
                f"median {lockstep['median_steps_per_s']:.0f} steps/s "
                f"(windows {min(rates):.0f} .. {max(rates):.0f})",
            ),
            ("one process, no Zenoh (floor)", f"{floor:.0f} steps/s"),
            ("ratio processes / one process", f"{lockstep['median_steps_per_s'] / floor:.3f}"),
            (
                "bare pipeline: the same messages, no work",
                f"median {bare['median_steps_per_s']:.0f} steps/s; velkin / bare "
                f"{lockstep['median_steps_per_s'] / bare['median_steps_per_s']:.3f} "
                "(target >= 0.8), with recorder and viewer "
                f"{observed['median_steps_per_s'] / bare['median_steps_per_s']:.3f} (>= 0.7)",
            ),
            (
                "bound: the bare messaging plus velkin's work in one process",
                f"{bound:.0f} steps/s, velkin / bare at most "
                f"{bound / bare['median_steps_per_s']:.3f} (a serial loop's period"
                " is at least both)",
            ),
            (
                "CPU and context switches a period",
                f"velkin {costs_text(lockstep)}; bare {costs_text(bare)}",
            ),
            (
                "with recorder and viewer attached",
                f"median {observed['median_steps_per_s']:.0f} steps/s, "
                f"{100 * (1 - observed['median_steps_per_s'] / lockstep['median_steps_per_s']):.1f}"
                " % slower (target: < 10 %)",
            ),
        ],
    )
    if one_cpu is not None:
        print_one_cpu(one_cpu, lockstep, bare, observed)
    arm_rates = arm["windows_steps_per_s"]
    print_table(
        f"Lockstep across processes, {args.robot} beside rrbot (target: >= rrbot's)",
        [
            (
                f"{args.robot}",
                f"median {arm['median_steps_per_s']:.0f} steps/s "
                f"(windows {min(arm_rates):.0f} .. {max(arm_rates):.0f}), controller compute "
                f"median {arm['controller_compute_median_us']:.0f} us",
            ),
            (
                "rrbot",
                f"median {lockstep['median_steps_per_s']:.0f} steps/s, controller compute "
                f"median {lockstep['controller_compute_median_us']:.0f} us",
            ),
            (
                f"ratio {args.robot} / rrbot",
                f"{arm['median_steps_per_s'] / lockstep['median_steps_per_s']:.3f}",
            ),
        ],
    )
    if realtime is not None:
        print_table(
            f"Realtime at 1 kHz for {args.realtime_s:.0f} s (target: < 0.1 % missed periods)",
            [
                (
                    "achieved rate",
                    f"{realtime['achieved_hz']:.1f} Hz over {realtime['periods']} periods",
                ),
                (
                    "period start jitter",
                    f"p50 {realtime['jitter_p50_us']:.0f} us, "
                    f"p99 {realtime['jitter_p99_us']:.0f} us",
                ),
                (
                    "missed periods (> 1 period late)",
                    f"{realtime['late_periods']} ({100 * realtime['missed_fraction']:.3f} %)",
                ),
                ("an empty 1 kHz loop, same run", _baseline_text(realtime["empty_loop_baseline"])),
                ("watchdog holds", str(realtime["holds"])),
            ],
        )
    if observed_realtime is not None and realtime is not None:
        print_table(
            "Realtime with recorder and viewer attached",
            [
                (
                    "achieved rate",
                    f"{observed_realtime['achieved_hz']:.1f} Hz "
                    f"({100 * (1 - observed_realtime['achieved_hz'] / realtime['achieved_hz']):.2f}"
                    " % below the run without)",
                ),
                (
                    "missed periods",
                    f"{observed_realtime['late_periods']} "
                    f"({100 * observed_realtime['missed_fraction']:.3f} %)",
                ),
                (
                    "an empty 1 kHz loop, same run",
                    _baseline_text(observed_realtime["empty_loop_baseline"]),
                ),
            ],
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
