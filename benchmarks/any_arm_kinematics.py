"""The kinematics service on a 7-joint arm: service-side compute of `inverse_velocity` with the
QP, beside damped least squares in the same service and the service's own handler in this process.

    python benchmarks/any_arm_kinematics.py [--robot panda] [--queries N] [--json]

`velkin kinematics --robot panda` runs as a process of its own behind a router. This process
sends the same (q, twist) requests with `method: qp` and `method: damped`, interleaved, and takes
each call's service-side time from the trace the service publishes for it
(NS/trace/kinematics/inverse_velocity): `compute_s` (decode, solve, encode) and `duration_s`
(that and Zenoh's reply). The configurations
are the robot's home plus seeded perturbations of 0.2 rad, the twist all six rows (target: qp p50
<= 100 us).

Beside it, the same requests through the service's own code in this process (decode, the
handler, encode: what `compute_s` times), back to back and after an idle pause of IDLE_S before
each, as a service that waits for its next query is: on this machine code woken from a wait runs
about half as fast for its first hundred microseconds, which is most of the service's factor over
the back-to-back figure.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from stats import latency_summary, latency_text, print_json, print_table

from velkin.kinematics.config import KinematicsConfig
from velkin.kinematics.handlers import KinematicsHandlers
from velkin.robot.selection import RobotChoice
from velkin.schemas.base import decode, encode
from velkin.schemas.kinematics import INVERSE_VELOCITY, InverseVelocityRequest
from velkin.schemas.trace import ServiceCall
from velkin.stack.launch import Stack, free_loopback_port
from velkin.transport.rpc import decode_request
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import wait_for_services

TWIST = [0.0, 0.05, 0.0, 0.0, 0.0, 0.1]
#: the pause before each call of the in-process "after idle" figure (a query every millisecond)
IDLE_S = 0.001


def configurations(choice: RobotChoice, count: int) -> np.ndarray:
    home = np.array(choice.home())
    draws = np.random.default_rng(0).uniform(-0.2, 0.2, size=(count, home.size))
    drawn: np.ndarray = home + draws
    return drawn


def service_times(session: zenoh.Session, namespace: str, qs: np.ndarray) -> dict[str, list[float]]:
    """Service-side seconds per call, by method, from the traces."""
    traces = session.declare_subscriber(
        INVERSE_VELOCITY.trace_key_in(namespace), zenoh.handlers.FifoChannel(1_000_000)
    )
    querier = session.declare_querier(INVERSE_VELOCITY.key_in(namespace), timeout=2.0)
    methods = ("qp", "damped")
    for i, q in enumerate(qs):
        for method in methods if i % 2 else reversed(methods):
            body = {"q": q.tolist(), "twist": TWIST, "method": method}
            replies = list(querier.get(payload=json.dumps(body)))
            if not replies or replies[0].ok is None:
                raise RuntimeError(f"{method} did not answer: {replies}")
    time.sleep(0.5)
    times: dict[str, list[float]] = {}
    while (sample := traces.try_recv()) is not None:
        call = decode(sample.payload.to_bytes(), ServiceCall)
        method = json.loads(bytes(call.request))["method"]
        times.setdefault(f"{method}_compute", []).append(call.compute_s)
        times.setdefault(f"{method}_with_reply", []).append(call.duration_s)
    return {m: t[200:] for m, t in times.items()}  # the first 200 warm up


def handler_times(choice: RobotChoice, qs: np.ndarray, *, idle_s: float) -> list[float]:
    """The service's own code for each qp request in this process: decode, handler, encode
    (what its trace's compute_s times), each after a pause of idle_s (0: back to back)."""
    handlers = KinematicsHandlers(KinematicsConfig(robot=choice), lambda: None)
    times = []
    for q in qs:
        data = json.dumps({"q": q.tolist(), "twist": TWIST, "method": "qp"}).encode()
        if idle_s > 0.0:
            time.sleep(idle_s)
        started = time.perf_counter()
        encode(handlers.inverse_velocity(decode_request(data, InverseVelocityRequest)))
        times.append(time.perf_counter() - started)
    return times[200:]


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robot", default="panda", help="the arm (default: %(default)s)")
    parser.add_argument("--queries", type=int, default=3000, help="per method (default: 3000)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    args = parser.parse_args()
    choice = RobotChoice(args.robot)
    qs = configurations(choice, args.queries + 200)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="bench", connect=(endpoint,))
    with tempfile.TemporaryDirectory() as logs, Stack(options, log_dir=Path(logs)) as stack:
        stack.start_router(endpoint)
        stack.start("kinematics", "kinematics", *choice.as_args())
        with open_session(options) as session:
            wait_for_services(session, "bench", ["kinematics"], timeout_s=30)
            served = service_times(session, "bench", qs)
    result: dict[str, Any] = {
        "robot": args.robot,
        **{f"service_{name}": latency_summary(times) for name, times in served.items()},
        "handler_qp": latency_summary(handler_times(choice, qs, idle_s=0.0)),
        "handler_qp_after_idle": latency_summary(handler_times(choice, qs, idle_s=IDLE_S)),
    }
    if args.json:
        print_json(result)
        return 0
    rows = [
        (name, latency_text(s))
        for name, s in (
            ("service compute, method qp", result["service_qp_compute"]),
            ("service compute, method damped (baseline)", result["service_damped_compute"]),
            ("service with Zenoh's reply, method qp", result["service_qp_with_reply"]),
            ("the same code in this process, back to back", result["handler_qp"]),
            (
                f"the same code in this process, after {IDLE_S * 1e3:g} ms idle",
                result["handler_qp_after_idle"],
            ),
        )
    ]
    print_table(
        f"inverse_velocity on {args.robot}, service-side compute (target: qp p50 <= 100 us)", rows
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
