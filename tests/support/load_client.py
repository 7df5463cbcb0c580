"""A client process for the load test: N kinematics queries at a steady rate, then a JSON line.

python tests/support/load_client.py --queries 1000 --rate-hz 100 --connect ENDPOINT [--namespace NS]
"""

from __future__ import annotations

import argparse
import json
import random
import time

from velkin.schemas.kinematics import INVERSE_VELOCITY
from velkin.transport.session import add_zenoh_arguments, open_session, zenoh_options
from velkin.transport.streams import wait_for_services


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--queries", type=int, default=1000)
    parser.add_argument("--rate-hz", type=float, default=100.0)
    add_zenoh_arguments(parser)
    args = parser.parse_args()
    options = zenoh_options(args)
    answered, errors, latencies = 0, 0, []
    with open_session(options) as session:
        wait_for_services(session, options.namespace, ["kinematics"], timeout_s=60)
        querier = session.declare_querier(INVERSE_VELOCITY.key_in(options.namespace), timeout=10.0)
        started = time.monotonic()
        for i in range(args.queries):
            due = started + i / args.rate_hz
            if (wait := due - time.monotonic()) > 0:
                time.sleep(wait)
            q = [random.uniform(-3, 3), random.uniform(0.2, 2.9), random.uniform(0, 2.1)]
            payload = json.dumps({"q": q, "velocity": [0.0, 0.1, 0.0]})
            sent = time.monotonic()
            replies = list(querier.get(payload=payload))
            latencies.append(time.monotonic() - sent)
            if replies and replies[0].ok is not None:
                answered += 1
            else:
                errors += 1
    latencies.sort()
    print(
        json.dumps(
            {
                "answered": answered,
                "errors": errors,
                "median_ms": 1e3 * latencies[len(latencies) // 2],
                "max_ms": 1e3 * latencies[-1],
            }
        ),
        flush=True,
    )


if __name__ == "__main__":
    main()
