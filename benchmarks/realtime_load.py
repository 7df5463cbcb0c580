"""Realtime Task 3 on a busy machine, with and without real-time scheduling of the loop threads.

    python benchmarks/realtime_load.py [--busy 2] [--clients 0] [--robot rrbot] [--json]

Each run: `velkin up --clock realtime` (router, simulator, kinematics, controller), --busy plain
`while True: pass` processes sharing the cores, --clients processes each asking the kinematics
service 100 times a second (tests/support/load_client.py, as the load test's clients), then
Task 3 (vy = 0.2 m/s from rest, as `velkin scenario`) on rrbot, or on any other --robot the arm
scenario under computed torque (`velkin scenario arm`: +y, -z, then a turn about z), whose
figure is the tool's twist RMS error (issue 25 asks <= 1 mm/s for the Panda). Once with normal
scheduling, once with `--rt-priority 20` (SCHED_FIFO for the simulator's and the controller's
loop threads; this machine allows it to root). Beside each, an empty loop paced at 1 kHz under
the same load (the stack idle, the busy processes and clients still at work;
benchmarks/pacing_baseline.py) shows what the machine itself allows. A run whose stack stops
answering is reported as such.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import zenoh
from stats import print_json, print_table

from velkin.robot.selection import RobotChoice
from velkin.scenarios.arm_scenario import ArmScenarioConfig, run_arm_scenario
from velkin.scenarios.task3_figures import ScenarioConfig
from velkin.scenarios.task3_scenario import run_task3
from velkin.schemas import sim
from velkin.stack.launch import Stack, free_loopback_port
from velkin.stack.up import UpConfig, start_stack
from velkin.transport.rpc import NoReply, call
from velkin.transport.session import open_session

BUSY = "while True: pass"


def busy_processes(count: int) -> list[subprocess.Popen[bytes]]:
    return [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(count)]


def paced_baseline(seconds: float) -> dict[str, Any]:
    script = str(Path(__file__).with_name("pacing_baseline.py"))
    out = subprocess.run(
        [sys.executable, script, "--seconds", str(seconds)],
        capture_output=True,
        check=True,
        timeout=seconds + 30,
    )
    parsed: dict[str, Any] = json.loads(out.stdout)
    return parsed


def load_clients(count: int, config: UpConfig) -> list[subprocess.Popen[bytes]]:
    script = Path(__file__).parent.parent / "tests" / "support" / "load_client.py"
    flags = ["--queries", "1000000", "--rate-hz", "100", *config.options.to_flags()]
    return [
        subprocess.Popen(
            [sys.executable, str(script), *flags],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for _ in range(count)
    ]


def scenario_figures(session: zenoh.Session, config: UpConfig) -> dict[str, Any]:
    """Task 3 on rrbot, the arm scenario on any other arm: the tool's RMS errors."""
    if config.robot.robot == "rrbot":
        task3 = run_task3(session, config.namespace, ScenarioConfig(max_run_s=6.0))
        return {
            "rms_x_mm_s": task3.rms_error_x_mm_s,
            "rms_y_mm_s": task3.rms_error_y_mm_s,
            "window_s": task3.window_end_s - task3.window_start_s,
            "joint3_max_deviation_mm": task3.joint3_max_deviation_mm,
            "figures": asdict(task3),
        }
    model = config.robot.model()
    arm = run_arm_scenario(session, config.namespace, model, ArmScenarioConfig(config.robot.home()))
    return {
        "linear_rms_mm_s": arm.linear_rms_mm_s,
        "angular_rms_mrad_s": arm.angular_rms_mrad_s,
        "figures": asdict(arm),
    }


def run_once(
    rt_priority: int, busy: int, clients: int, logs: Path, robot: str = "rrbot"
) -> dict[str, Any]:
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        robot=RobotChoice(robot),
        clock="realtime",
        rt_priority=rt_priority,
        log_dir=logs / f"{robot}-rt{rt_priority}",
    )
    hogs = busy_processes(busy)
    try:
        with Stack(config.options, log_dir=config.log_dir) as stack:
            start_stack(config, stack)
            hogs += load_clients(clients, config)
            with open_session(config.options) as session:
                time.sleep(2.0 if clients else 0.0)  # the clients up and asking
                try:
                    before = call(session, config.namespace, sim.STATUS, sim.SimStatusRequest())
                    figures = scenario_figures(session, config)
                    after = call(session, config.namespace, sim.STATUS, sim.SimStatusRequest())
                except NoReply as error:  # a starved stack: that is the figure
                    return {"rt_priority": rt_priority, "error": str(error)}
            baseline = paced_baseline(5.0)  # under the same load: the stack and the others
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    periods = after.periods - before.periods
    return {
        "rt_priority": after.rt_priority,
        "rt_note": after.rt_note,
        "robot": robot,
        **figures,
        "missed_fraction": (after.late_periods - before.late_periods) / max(periods, 1),
        "jitter_p99_us": after.jitter_p99_us,
        "holds": after.holds - before.holds,
        "empty_loop_missed_fraction": baseline["missed"] / max(baseline["periods"], 1),
        "empty_loop_jitter_p99_us": baseline["jitter_p99_us"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--busy", type=int, default=2, help="busy processes (default: 2)")
    parser.add_argument(
        "--clients", type=int, default=0, help="kinematics clients at 100 Hz each (default: 0)"
    )
    parser.add_argument(
        "--robot",
        default="rrbot",
        help="the arm (default: rrbot, Task 3; any other: the arm scenario under computed torque)",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as logs:
        runs = {
            name: run_once(rt, args.busy, args.clients, Path(logs), args.robot)
            for name, rt in (("normal", 0), ("rt", 20))
        }
    if args.json:
        print_json(runs)
        return 0
    rows = []
    for name, run in runs.items():
        if "error" in run:
            rows.append((f"{name} (rt_priority {run['rt_priority']})", f"failed: {run['error']}"))
            continue
        tracking = (
            f"RMS x/y {run['rms_x_mm_s']:.3f}/{run['rms_y_mm_s']:.3f} mm/s over "
            f"{run['window_s']:.2f} s, joint 3 {run['joint3_max_deviation_mm']:.3f} mm"
            if "rms_x_mm_s" in run
            else f"twist RMS {run['linear_rms_mm_s']:.3f} mm/s, "
            f"{run['angular_rms_mrad_s']:.3f} mrad/s (target <= 1 mm/s)"
        )
        rows.append(
            (
                f"{name} (rt_priority {run['rt_priority']})",
                f"{tracking}, missed {100 * run['missed_fraction']:.2f} % (empty loop "
                f"{100 * run['empty_loop_missed_fraction']:.2f} %), p99 jitter "
                f"{run['jitter_p99_us']:.0f} us (empty {run['empty_loop_jitter_p99_us']:.0f}), "
                f"holds {run['holds']}",
            )
        )
    print_table(
        f"Realtime {'Task 3' if args.robot == 'rrbot' else 'arm scenario'} on {args.robot} with "
        f"{args.busy} busy processes on the cores and {args.clients} kinematics clients at "
        "100 Hz (target: missed <= 1.5 x the empty loop's)",
        rows,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
