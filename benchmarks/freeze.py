"""The controller frozen (SIGSTOP) mid-motion, in realtime: what the arm does meanwhile and after.

    python benchmarks/freeze.py [--speed 0.05] [--json]

Each run: `velkin up --clock realtime --rt-priority 20`, the tool moving at --speed m/s toward -y
(far from both singularities of rrbot for the whole run), then the controller SIGSTOPped for
50 ms, later for 500 ms, and later for 2 s, and SIGCONTed each time. To the simulator a freeze is
a lost link: no command comes, the last one runs out (its valid_s) and the arm is held. Once with
drive commands (velkin's default) and once with raw efforts (`velkin controller --raw-efforts`,
as the original sent), the same freezes; `--controller-flags` gives the controller more flags
(e.g. '--jerk-limits 50').

Reported beside a baseline from the same run: the largest tool-velocity error over a window of
the same length with nobody frozen. For the 2 s freeze: the share of it the arm was held, how far
joint 3 moved. After the 500 ms and the 2 s freeze: the fastest tool speed in the second after
SIGCONT over the commanded speed (no lunge: at most 1.01).
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from stats import print_json, print_table

from velkin.robot.kinematics import default_kinematics
from velkin.scenarios.collect import Collector
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.stack.launch import Stack, free_loopback_port
from velkin.stack.up import UpConfig, start_stack
from velkin.transport.rpc import call
from velkin.transport.session import open_session

K = default_kinematics()
WINDOW_S = 0.3  # the disturbance is looked for over this long from the freeze on


def tool_error(states: list[sim.JointState], commanded: np.ndarray) -> float:
    """The largest |tool velocity - commanded| over states (m/s)."""
    if not states:
        return float("nan")
    q = np.array([s.position for s in states])
    qdot = np.array([s.velocity for s in states])
    velocity = K.forward_velocity(q, qdot)[:, :3]
    return float(np.linalg.norm(velocity - commanded, axis=1).max())


def between(states: list[sim.JointState], start_ns: int, end_ns: int) -> list[sim.JointState]:
    return [s for s in states if start_ns <= s.stamp_ns < end_ns]


def freeze(pid: int, seconds: float) -> tuple[int, int]:
    """SIGSTOP pid for `seconds`, then SIGCONT; the wall-clock ns of both."""
    stopped = time.time_ns()
    os.kill(pid, signal.SIGSTOP)
    time.sleep(seconds)
    os.kill(pid, signal.SIGCONT)
    return stopped, time.time_ns()


def fastest_after(states: list[sim.JointState], resumed_ns: int) -> float:
    """The fastest tool speed (m/s) in the second after `resumed_ns`."""
    resumed = between(states, resumed_ns, resumed_ns + int(1e9))
    if not resumed:
        return float("nan")
    q = np.array([s.position for s in resumed])
    qdot = np.array([s.velocity for s in resumed])
    return float(np.max(np.linalg.norm(K.forward_velocity(q, qdot)[:, :3], axis=1)))


def run_once(raw: bool, speed: float, logs: Path, flags: list[str]) -> dict[str, Any]:
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock="realtime",
        rt_priority=20,
        log_dir=logs / ("raw" if raw else "drive"),
        controller_arguments=(*(("--raw-efforts",) if raw else ()), *flags),
    )
    commanded = np.array([0.0, -speed, 0.0])
    with Stack(config.options, log_dir=config.log_dir) as stack:
        start_stack(config, stack)
        controller = next(c for c in stack.children if c.name == "controller").process.pid
        with open_session(config.options) as session:
            ns = config.namespace
            collector = Collector(session, ns)
            command = control.EndEffectorVelocityCommand(vx=0.0, vy=-speed, vz=0.0)
            call(session, ns, control.END_EFFECTOR_VELOCITY, command)
            time.sleep(1.0)  # up to speed
            quiet_start = time.time_ns()
            time.sleep(WINDOW_S)
            short = freeze(controller, 0.05)
            time.sleep(WINDOW_S + 0.7)
            cut = freeze(controller, 0.5)
            time.sleep(1.5)
            long = freeze(controller, 2.0)
            time.sleep(1.5)
            collector.collect()
            status = call(session, ns, sim.STATUS, sim.SimStatusRequest())
    states = collector.states
    quiet = between(states, quiet_start, quiet_start + int(WINDOW_S * 1e9))
    after_short = between(states, short[0], short[0] + int(WINDOW_S * 1e9))
    frozen = between(states, long[0], long[1])
    q3_start = frozen[0].position[2] if frozen else float("nan")
    return {
        "commands": "raw efforts" if raw else "drive commands",
        "baseline_error_mm_s": 1e3 * tool_error(quiet, commanded),
        "freeze_50ms_error_mm_s": 1e3 * tool_error(after_short, commanded),
        "freeze_2s_held_fraction": float(np.mean([s.held for s in frozen])) if frozen else 0.0,
        "freeze_2s_joint3_mm": 1e3 * max(abs(s.position[2] - q3_start) for s in frozen)
        if frozen
        else float("nan"),
        "after_500ms_over_commanded": fastest_after(states, cut[1]) / speed,
        "after_2s_over_commanded": fastest_after(states, long[1]) / speed,
        "commanded_mm_s": 1e3 * speed,
        "holds": status.holds,
        "rt_priority": status.rt_priority,
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--speed", type=float, default=0.05, help="tool speed, m/s (0.05)")
    parser.add_argument(
        "--controller-flags", type=shlex.split, default=[], help="more controller flags, quoted"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as logs:
        runs = [
            run_once(raw, args.speed, Path(logs), args.controller_flags) for raw in (False, True)
        ]
    if args.json:
        print_json({"runs": runs})
        return 0
    rows = [
        (
            run["commands"],
            f"50 ms freeze: error {run['freeze_50ms_error_mm_s']:.2f} mm/s (baseline "
            f"{run['baseline_error_mm_s']:.2f}); 2 s freeze: held "
            f"{100 * run['freeze_2s_held_fraction']:.0f} %, joint 3 "
            f"{run['freeze_2s_joint3_mm']:.3f} mm; fastest after SIGCONT, over the commanded "
            f"{run['commanded_mm_s']:.0f} mm/s: {run['after_500ms_over_commanded']:.4f} (500 ms "
            f"freeze), {run['after_2s_over_commanded']:.4f} (2 s); rt_priority "
            f"{run['rt_priority']}",
        )
        for run in runs
    ]
    print_table("The controller frozen mid-motion (realtime, 1 kHz)", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
