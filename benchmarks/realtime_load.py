"""Realtime Task 3 on a busy machine, with and without real-time scheduling of the loop threads.

    python benchmarks/realtime_load.py [--busy 2] [--clients 0] [--json]

Each run: `velkin up --clock realtime` (router, simulator, kinematics, controller), --busy plain
`while True: pass` processes sharing the cores, --clients processes each asking the kinematics
service 100 times a second (tests/support/load_client.py, as the load test's clients), then
Task 3 (vy = 0.2 m/s from rest, as `velkin scenario`). Once with normal scheduling, once with
`--rt-priority 20` (SCHED_FIFO for the simulator's and the controller's loop threads; this
machine allows it to root). Beside each, an empty loop paced at 1 kHz under the same load (the
stack idle, the busy processes and clients still at work; benchmarks/pacing_baseline.py) shows
what the machine itself allows. A run whose stack stops answering is reported as such.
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

from stats import print_json, print_table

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
    script = Path(__file__).parent.parent / "tests" / "load_client.py"
    flags = ["--queries", "1000000", "--rate-hz", "100", *config.options.to_flags()]
    return [
        subprocess.Popen(
            [sys.executable, str(script), *flags],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for _ in range(count)
    ]


def run_once(rt_priority: int, busy: int, clients: int, logs: Path) -> dict[str, Any]:
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock="realtime",
        rt_priority=rt_priority,
        log_dir=logs / f"rt{rt_priority}",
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
                    figures = run_task3(session, config.namespace, ScenarioConfig(max_run_s=6.0))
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
        "rms_x_mm_s": figures.rms_error_x_mm_s,
        "rms_y_mm_s": figures.rms_error_y_mm_s,
        "window_s": figures.window_end_s - figures.window_start_s,
        "joint3_max_deviation_mm": figures.joint3_max_deviation_mm,
        "missed_fraction": (after.late_periods - before.late_periods) / max(periods, 1),
        "jitter_p99_us": after.jitter_p99_us,
        "holds": after.holds - before.holds,
        "empty_loop_missed_fraction": baseline["missed"] / max(baseline["periods"], 1),
        "empty_loop_jitter_p99_us": baseline["jitter_p99_us"],
        "figures": asdict(figures),
    }


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--busy", type=int, default=2, help="busy processes (default: 2)")
    parser.add_argument(
        "--clients", type=int, default=0, help="kinematics clients at 100 Hz each (default: 0)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as logs:
        runs = {
            name: run_once(rt, args.busy, args.clients, Path(logs))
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
        rows.append(
            (
                f"{name} (rt_priority {run['rt_priority']})",
                f"RMS x/y {run['rms_x_mm_s']:.3f}/{run['rms_y_mm_s']:.3f} mm/s over "
                f"{run['window_s']:.2f} s, joint 3 {run['joint3_max_deviation_mm']:.3f} mm, "
                f"missed {100 * run['missed_fraction']:.2f} % (empty loop "
                f"{100 * run['empty_loop_missed_fraction']:.2f} %), p99 jitter "
                f"{run['jitter_p99_us']:.0f} us (empty {run['empty_loop_jitter_p99_us']:.0f}), "
                f"holds {run['holds']}",
            )
        )
    print_table(
        f"Realtime Task 3 with {args.busy} busy processes on the cores and {args.clients} "
        "kinematics clients at 100 Hz",
        rows,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
