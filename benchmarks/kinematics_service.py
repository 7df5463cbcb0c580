"""Kinematics service round trip beside a bare echo queryable, and batch Jacobian throughput.

    python benchmarks/kinematics_service.py [--queries N] [--json]

The service (`velkin kinematics`) and the echo (benchmarks/echo_queryable.py) run as processes of
their own behind one router; this process queries them in turn with the same payload, so that both
see the same machine load, and reports median and p99 of each and their ratio: first as a client
pays it with nobody reading the service's traces (the service then builds none), then with this
process subscribed to them (as a recorder is), which also gives the service's own time per query
from each trace's compute_s. Then the library's
Jacobian over one batch, beside a plain Python loop of the same closed form per configuration.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zenoh
from stats import latency_summary, latency_text, print_json, print_table

from velkin.robot.kinematics import default_kinematics
from velkin.schemas.base import decode
from velkin.schemas.kinematics import INVERSE_VELOCITY
from velkin.schemas.trace import ServiceCall
from velkin.stack.launch import Stack, free_loopback_port
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import wait_for_services

PAYLOAD = b'{"q": [0.1, 1.2, 1.0], "velocity": [0.0, 0.2, 0.0]}'


def round_trips(
    session: zenoh.Session, namespace: str, queries: int, *, traced: bool
) -> dict[str, list[float]]:
    """Interleaved round trips (alternating which goes first) to the service and to the echo;
    `traced`: with a subscriber to the service's traces, whose compute_s go in "compute"."""
    queriers = {
        "kinematics": session.declare_querier(INVERSE_VELOCITY.key_in(namespace), timeout=2.0),
        "echo": session.declare_querier(f"{namespace}/echo/echo", timeout=2.0),
    }
    samples: dict[str, list[float]] = {name: [] for name in queriers}
    samples["compute"] = []  # the service's own time per query, from its trace
    tracer = None
    if traced:
        tracer = session.declare_subscriber(
            INVERSE_VELOCITY.trace_key_in(namespace),
            lambda sample: samples["compute"].append(
                decode(sample.payload.to_bytes(), ServiceCall).compute_s
            ),
        )
        time.sleep(0.5)  # the service learns of the trace's subscriber
    order = list(queriers)
    for i in range(queries + 500):
        for name in order if i % 2 else reversed(order):
            started = time.perf_counter()
            replies = list(queriers[name].get(payload=PAYLOAD))
            elapsed = time.perf_counter() - started
            if not replies or replies[0].ok is None:
                raise RuntimeError(f"{name} did not answer")
            if i >= 500:  # the first 500 warm both paths up
                samples[name].append(elapsed)
    del tracer  # undeclared as it goes
    return samples


def plain_python_jacobians(q: np.ndarray, a1: float, a2: float) -> list[list[list[float]]]:
    """The closed form, one configuration at a time, in plain Python."""
    out = []
    for q1, q2, _ in q.tolist():
        s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q1 + q2), math.cos(q1 + q2)
        out.append(
            [
                [-(a2 * s12 + a1 * s1), -a2 * s12, 0.0],
                [a2 * c12 + a1 * c1, a2 * c12, 0.0],
                [0.0, 0.0, 1.0],
                [0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
            ]
        )
    return out


def jacobian_throughput(batch: int) -> dict[str, float]:
    """Configurations per second: the library on one batch (best of 5) and the plain loop."""
    kinematics = default_kinematics()
    q = np.random.default_rng(0).uniform([-np.pi, -np.pi, 0], [np.pi, np.pi, 2.1], (batch, 3))
    best = math.inf
    for _ in range(5):
        started = time.perf_counter()
        kinematics.jacobian(q)
        best = min(best, time.perf_counter() - started)
    loop_q = q[: batch // 10]
    started = time.perf_counter()
    plain_python_jacobians(loop_q, kinematics.scara.a1_m, kinematics.scara.a2_m)
    loop_s = time.perf_counter() - started
    return {"batch_per_s": batch / best, "plain_loop_per_s": len(loop_q) / loop_s}


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--queries", type=int, default=5000, help="round trips to each (default: 5000)"
    )
    parser.add_argument(
        "--batch", type=int, default=100_000, help="Jacobian batch size (default: 1e5)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="bench", connect=(endpoint,))
    echo_script = str(Path(__file__).with_name("echo_queryable.py"))
    with tempfile.TemporaryDirectory() as logs, Stack(options, log_dir=Path(logs)) as stack:
        stack.start_router(endpoint)
        stack.start("kinematics", "kinematics")
        stack.start_command("echo", [sys.executable, echo_script, *options.to_flags()])
        with open_session(options) as session:
            wait_for_services(session, "bench", ["kinematics", "echo"], timeout_s=30)
            untraced = round_trips(session, "bench", args.queries, traced=False)
            samples = round_trips(session, "bench", args.queries, traced=True)
    service, echo = latency_summary(untraced["kinematics"]), latency_summary(untraced["echo"])
    traced = latency_summary(samples["kinematics"]), latency_summary(samples["echo"])
    throughput = jacobian_throughput(args.batch)
    result = {
        "queries_each": args.queries,
        "kinematics_inverse_velocity": service,
        "bare_echo": echo,
        "ratio_median": service["median_us"] / echo["median_us"],
        "ratio_p99": service["p99_us"] / echo["p99_us"],
        "traced": {"kinematics_inverse_velocity": traced[0], "bare_echo": traced[1]},
        "traced_ratio_median": traced[0]["median_us"] / traced[1]["median_us"],
        "service_compute": latency_summary(samples["compute"]),
        "jacobians": throughput,
        "batch_over_loop": throughput["batch_per_s"] / throughput["plain_loop_per_s"],
    }
    if args.json:
        print_json(result)
        return 0
    compute = result["service_compute"]
    print_table(
        f"Round trip over Zenoh, {args.queries} interleaved queries each (target: ratio <= 1.2)",
        [
            (
                "kinematics/inverse_velocity",
                latency_text(service),
            ),
            (
                "bare echo queryable",
                latency_text(echo),
            ),
            (
                "ratio service / echo",
                f"median {result['ratio_median']:.2f}, p99 {result['ratio_p99']:.2f}",
            ),
            (
                "the same with its traces read (as by a recorder)",
                f"service median {traced[0]['median_us']:.0f} us, echo "
                f"{traced[1]['median_us']:.0f} us: ratio {result['traced_ratio_median']:.2f}",
            ),
            (
                "the service's own time (decode, solve, encode: its trace's compute_s)",
                f"median {compute['median_us']:.0f} us: the echo plus that is a ratio of "
                f"{(echo['median_us'] + compute['median_us']) / echo['median_us']:.2f}",
            ),
        ],
    )
    print_table(
        "Jacobians (6x3) per second (target: batch >= 5 million/s)",
        [
            (
                f"library, one batch of {args.batch}",
                f"{throughput['batch_per_s'] / 1e6:.2f} million/s",
            ),
            ("plain Python loop", f"{throughput['plain_loop_per_s'] / 1e6:.2f} million/s"),
            ("ratio", f"{result['batch_over_loop']:.1f}x"),
        ],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
