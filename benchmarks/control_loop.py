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
The empty paced loop runs beside realtime runs only: beside a lockstep one it would take CPU
from a loop it is not compared with.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

from loop_runs import costs_text, in_process_steps_per_s, pinned_runs, run_bare, run_stack
from stats import print_json, print_table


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
