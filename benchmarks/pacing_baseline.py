"""The machine's own timing, the baseline for realtime figures: an empty loop paced at 1 kHz.

    python benchmarks/pacing_baseline.py --seconds 30

It sleeps to each 1 ms deadline and does nothing else, measuring lateness exactly as the simulator
does, and prints JSON: periods, missed (started over one period late), jitter p50/p99 in us.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def paced_lateness_s(seconds: float, period_s: float) -> list[float]:
    """Lateness of each period start of an empty loop paced like the simulator's."""
    lateness = []
    started, periods = time.monotonic(), 0
    while periods * period_s < seconds:
        due = started + periods * period_s
        remaining = due - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
        late = time.monotonic() - due
        lateness.append(late)
        periods += 1
        if late > 0.1:  # as the simulator does after a long stall: start the schedule afresh
            seconds -= periods * period_s
            started, periods = time.monotonic(), 0
    return lateness


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--period-s", type=float, default=0.001)
    args = parser.parse_args()
    lateness = np.array(paced_lateness_s(args.seconds, args.period_s))
    print(
        json.dumps(
            {
                "periods": int(lateness.size),
                "missed": int(np.sum(lateness > args.period_s)),
                "jitter_p50_us": float(np.percentile(lateness, 50) * 1e6),
                "jitter_p99_us": float(np.percentile(lateness, 99) * 1e6),
            }
        )
    )


if __name__ == "__main__":
    main()
