"""Zenoh's thread pools (ZENOH_RUNTIME): velkin's choice, or other pools, beside Zenoh's own
default in the same run: rrbot's lockstep stack and the bare pipeline, rounds alternating.

    python benchmarks/zenoh_runtime.py [--runtime RON] [--rounds 4] [--seconds 5] [--observed]
        [--json]

Each round runs the bare pipeline and `velkin up --clock lockstep` (tool commanded at 0.05 m/s,
as benchmarks/control_loop.py) twice: with ZENOH_RUNTIME="()" in every process (Zenoh's default:
acc, net, tx and app a thread each, rx two), and tried: without ZENOH_RUNTIME, velkin's choice
(velkin.cli.LOOP_ZENOH_RUNTIME in the simulator and the controller, and in the bare pipeline's
processes of those roles; Zenoh's default in the others), or with --runtime in
every process. Printed per way: the steps per second (the median of each run's 1 s windows,
then the median and the lowest over the rounds), and the simulator's and controller's CPU and
context switches a period, all their threads summed (benchmarks/thread_counts.py), the median
over the rounds. --observed adds the stack with a recorder and a viewer. This process's own
Zenoh runtime (its sessions count the states) starts in the first run, under Zenoh's default,
and keeps it.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any
from unittest.mock import patch

import numpy as np
from loop_runs import costs_text, in_order, rounds_summary, rounds_text, run_bare, run_stack
from stats import print_json, print_table

from velkin.cli import LOOP_COMMANDS

#: ZENOH_RUNTIME for Zenoh's own default pools (an empty RON map: every pool as Zenoh has it).
ZENOH_DEFAULT = "()"
WAYS = ("zenoh_default", "tried")


def under(pools: str | None, run: Callable[[Path], dict[str, Any]], work: Path) -> dict[str, Any]:
    """Run with the processes started under `pools` (ZENOH_RUNTIME, which they inherit; None:
    unset, velkin's choice); the environment as it was afterwards."""
    with patch.dict(os.environ):
        os.environ.pop("ZENOH_RUNTIME", None)
        if pools is not None:
            os.environ["ZENOH_RUNTIME"] = pools
        return run(work)


def summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The rounds of one way: steps per second and each loop process's costs a period."""
    costs = {
        name: {
            key: float(np.median([run["per_period"][name][key] for run in runs]))
            for key in ("cpu_us", "switches")
        }
        for name in LOOP_COMMANDS
    }
    return {**rounds_summary(runs), "per_period": costs}


def text(result: dict[str, Any]) -> str:
    return f"{rounds_text(result)}; a period: {costs_text(result)}"


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=4, help="rounds, alternating (default: 4)")
    parser.add_argument("--seconds", type=float, default=5.0, help="a run (default: 5)")
    parser.add_argument("--observed", action="store_true", help="also with recorder and viewer")
    parser.add_argument(
        "--runtime",
        metavar="RON",
        help="pools for every process, to compare with Zenoh's default (default: none, "
        "velkin's choice: velkin.cli.LOOP_ZENOH_RUNTIME in the loop's processes)",
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    pools: dict[str, str | None] = {"zenoh_default": ZENOH_DEFAULT, "tried": args.runtime}
    loops: dict[str, Callable[[Path], dict[str, Any]]] = {
        "bare_pipeline": lambda logs: run_bare(args.seconds, logs),
        "lockstep": lambda logs: run_stack("lockstep", args.seconds, logs),
    }
    if args.observed:
        loops["lockstep_with_recorder_and_viewer"] = lambda logs: run_stack(
            "lockstep", args.seconds, logs, observed=True
        )
    runs: dict[str, dict[str, list[dict[str, Any]]]] = {
        loop: {way: [] for way in WAYS} for loop in loops
    }
    with tempfile.TemporaryDirectory() as logs:
        for round_ in range(args.rounds):
            for loop, run in loops.items():
                for way in in_order(WAYS, round_):
                    work = Path(logs) / f"{round_}-{way}"
                    runs[loop][way].append(under(pools[way], run, work))
            print(f"round {round_ + 1} of {args.rounds} done", file=sys.stderr)
    result = {loop: {way: summary(runs[loop][way]) for way in WAYS} for loop in loops}
    if args.json:
        print_json(result)
        return 0
    for loop, ways in result.items():
        default, tried = ways["zenoh_default"], ways["tried"]
        ratio = tried["median_steps_per_s"] / default["median_steps_per_s"]
        print_table(
            f"rrbot, {loop.replace('_', ' ')}, {args.rounds} rounds of {args.seconds:.0f} s",
            [
                ("Zenoh's default pools", text(default)),
                (
                    "velkin's choice" if args.runtime is None else f"ZENOH_RUNTIME={args.runtime}",
                    text(tried),
                ),
                ("tried / Zenoh's default", f"{ratio:.2f}x the steps per second"),
            ],
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
