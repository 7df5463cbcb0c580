"""How the observers join the stack: as peers of the loop's processes (velkin's choice), or as
clients of the router (tried), beside each other in the same run.

    python benchmarks/observer_links.py [--rounds 5] [--seconds 5] [--robot rrbot] [--json]

Each round runs `velkin up --clock lockstep` with a recorder and a viewer (the tool commanded at
0.05 m/s, as benchmarks/control_loop.py) twice, once each way, the order alternating. As peers,
the simulator and the controller hold a link to each observer and send each sample once per
link, from the loop's own threads; as clients, they send it once to the router, which sends it
on. Printed per way: the steps per second (the median of each run's 1 s windows, then the median
and the lowest over the rounds), the median over the rounds of each process's CPU a period,
every thread's (benchmarks/thread_counts.py), and the median of each run's sum over its
processes: on 2 cores what any process spends is the loop's to lose. A process that ended
during a run is left out of that run's figures (counted as 0 in the medians).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from loop_runs import in_order, rounds_summary, rounds_text, run_stack
from stats import print_json, print_table

from velkin.stack.up import UpConfig
from velkin.transport.session import ZenohOptions

WAYS = ("peers", "clients")


class ClientObservers(UpConfig):
    """`velkin up` with its observers (UpConfig.observers) joining as clients of the router
    (listening nowhere)."""

    def options_of(self, name: str) -> ZenohOptions:
        options = super().options_of(name)
        observers = {observer for observer, _ in self.observers}
        return replace(options, mode="client", listen=()) if name in observers else options


def summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The rounds of one way: steps per second, and each process's CPU a period."""
    names = sorted({name for run in runs for name in run["every_process_cpu_us"]})
    cpu = {
        name: float(np.median([run["every_process_cpu_us"].get(name, 0.0) for run in runs]))
        for name in names
    }
    totals = [sum(run["every_process_cpu_us"].values()) for run in runs]
    return {
        **rounds_summary(runs),
        "cpu_us_a_period": cpu,
        "total_cpu_us_a_period": float(np.median(totals)),
    }


def text(result: dict[str, Any]) -> str:
    spread = ", ".join(f"{name} {us:.0f}" for name, us in result["cpu_us_a_period"].items())
    total = result["total_cpu_us_a_period"]
    return f"{rounds_text(result)}; CPU a period {total:.0f} us: {spread}"


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=5, help="rounds, alternating (default: 5)")
    parser.add_argument("--seconds", type=float, default=5.0, help="a run (default: 5)")
    parser.add_argument("--robot", default="rrbot", help="the arm (default: rrbot)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    configured: dict[str, type[UpConfig]] = {"peers": UpConfig, "clients": ClientObservers}
    runs: dict[str, list[dict[str, Any]]] = {way: [] for way in WAYS}
    with tempfile.TemporaryDirectory() as logs:
        for round_ in range(args.rounds):
            for way in in_order(WAYS, round_):
                work = Path(logs) / f"{round_}-{way}"
                runs[way].append(
                    run_stack(
                        "lockstep",
                        args.seconds,
                        work,
                        observed=True,
                        robot=args.robot,
                        configured=configured[way],
                    )
                )
            print(f"round {round_ + 1} of {args.rounds} done", file=sys.stderr)
    result = {way: summary(runs[way]) for way in WAYS}
    if args.json:
        print_json(result)
        return 0
    peers, clients = result["peers"], result["clients"]
    ratio = clients["median_steps_per_s"] / peers["median_steps_per_s"]
    print_table(
        f"{args.robot}, lockstep with recorder and viewer, {args.rounds} rounds of "
        f"{args.seconds:.0f} s",
        [
            ("observers as peers (velkin's)", text(peers)),
            ("observers as clients of the router (tried)", text(clients)),
            ("clients / peers", f"{ratio:.2f}x the steps per second"),
        ],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
