"""Running the loop's stacks for benchmarks/control_loop.py and benchmarks/zenoh_runtime.py:
velkin's lockstep or realtime stack (`velkin up`'s processes, the tool commanded at 0.05 m/s),
the bare pipeline (benchmarks/bare_pipeline.py), the same loop in one process; each run's steps
per second, counted from the joint states this process receives in 1 s windows, and its loop
processes' CPU and context switches a period (benchmarks/thread_counts.py)."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from thread_counts import ThreadTimes, per_period, threads_of

from velkin.cli import LOOP_COMMANDS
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
        """Steps per second in each window; sets `counted` to the states of all the windows."""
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


Threads = dict[str, dict[int, ThreadTimes]]


def child_threads(stack: Stack) -> Threads:
    """Each child process's threads now (not its own children's), by the child's name
    (velkin's and the bare pipeline's alike: the loop's processes are named as their commands,
    velkin.cli.LOOP_COMMANDS); one that has ended is left out."""
    threads = {}
    for child in stack.children:
        with contextlib.suppress(FileNotFoundError):  # it ended, or ends as it is read
            threads[child.name] = threads_of(child.process.pid)
    return threads


def loop_costs(before: Threads, after: Threads, periods: int) -> dict[str, dict[str, float]]:
    """Each loop process's CPU and context switches a period between two reads."""
    return {name: per_period(before[name], after[name], periods) for name in LOOP_COMMANDS}


def every_cost(before: Threads, after: Threads, periods: int) -> dict[str, float]:
    """Each child process's CPU microseconds a period between two reads, of those alive at
    both (the router, the observers and the loop's alike; on 2 cores the sum is what the loop
    competes with)."""
    return {
        name: per_period(before[name], after[name], periods)["cpu_us"]
        for name in after
        if name in before
    }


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
    configured: type[UpConfig] = UpConfig,
) -> dict[str, Any]:
    """Start a stack (with a recorder and a viewer when observed; its loop on `loop_cpu` where
    given; `configured` a variant of UpConfig to compare), command the tool, measure for
    `seconds`, and return what was seen."""
    pinned = "" if loop_cpu is None else f"-cpu{loop_cpu}"
    work = logs / f"{robot}-{clock}{'-observed' if observed else ''}{pinned}"
    config = configured(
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
            counts_before = child_threads(stack)
            # realtime: an empty loop paced the same way beside it (a lockstep loop keeps no
            # pace, is not compared with one, and would only lose CPU to it)
            baseline = None
            if clock == "realtime":
                pacing = [sys.executable, str(Path(__file__).with_name("pacing_baseline.py"))]
                paced = [*pacing, "--seconds", str(seconds)]
                baseline = subprocess.Popen(paced, stdout=subprocess.PIPE)
            started = time.monotonic()
            rates = counter.rates(max(1, round(seconds)))
            elapsed = time.monotonic() - started
            machine = None
            if baseline is not None:
                machine = json.loads(baseline.communicate(timeout=seconds + 30)[0])
            counts_after = child_threads(stack)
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
        "every_process_cpu_us": every_cost(counts_before, counts_after, periods),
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
            before = child_threads(stack)
            rates = counter.rates(max(1, round(seconds)))
            after = child_threads(stack)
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


def in_order(ways: tuple[str, ...], round_: int) -> tuple[str, ...]:
    """The order a round runs its ways in: as given, then reversed, alternating, so that no way
    always runs first (a quarter hour's drift falls on both)."""
    return ways if round_ % 2 == 0 else ways[::-1]


def rounds_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The steps per second of a way's rounds: each run's median, their median and lowest."""
    rates = [run["median_steps_per_s"] for run in runs]
    return {
        "rounds_steps_per_s": rates,
        "median_steps_per_s": float(np.median(rates)),
        "lowest_steps_per_s": float(min(rates)),
    }


def rounds_text(result: dict[str, Any]) -> str:
    """rounds_summary as a table shows it."""
    return (
        f"median {result['median_steps_per_s']:.0f} steps/s "
        f"(lowest {result['lowest_steps_per_s']:.0f})"
    )


def costs_text(run: dict[str, Any]) -> str:
    """The loop's processes' CPU and context switches a period, as a table shows them."""
    return ", ".join(
        f"{name} {cost['cpu_us']:.0f} us {cost['switches']:.1f} switches"
        for name, cost in run["per_period"].items()
    )
