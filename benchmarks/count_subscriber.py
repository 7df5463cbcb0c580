"""A bare Zenoh subscriber that only counts: the baseline for the recorder's sustained rate.

    python benchmarks/count_subscriber.py --key NS/bench/** --expect N [zenoh flags]

It declares NS/alive/counter when subscribed, drains a FIFO channel (the least a subscriber can
do; the recorder hands each sample to a byte-bounded queue in a callback), and
prints one JSON line when it has counted N samples (or after --timeout-s): count and seconds
from the first sample to the last.
"""

from __future__ import annotations

import argparse
import json
import time

import zenoh

from velkin.schemas.base import alive_key
from velkin.transport.session import add_zenoh_arguments, open_session, zenoh_options


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--key", required=True)
    parser.add_argument("--expect", type=int, required=True)
    parser.add_argument("--timeout-s", type=float, default=120.0)
    add_zenoh_arguments(parser)
    args = parser.parse_args()
    options = zenoh_options(args)
    with open_session(options) as session:
        subscriber = session.declare_subscriber(args.key, zenoh.handlers.FifoChannel(2_000_000))
        token = session.liveliness().declare_token(alive_key(options.namespace, "counter"))
        count, first, last = 0, None, None
        deadline = time.monotonic() + args.timeout_s
        while count < args.expect and time.monotonic() < deadline:
            time.sleep(0.005)
            while subscriber.try_recv() is not None:
                count += 1
                last = time.monotonic()
                first = first or last
        print(json.dumps({"count": count, "seconds": (last or 0.0) - (first or 0.0)}), flush=True)
        del token


if __name__ == "__main__":
    main()
