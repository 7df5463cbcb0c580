"""What every velkin process does alike: logging, and stopping cleanly on SIGINT or SIGTERM."""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType


def setup_logging(name: str) -> logging.Logger:
    """Log lines `time level name: message` to stderr; VELKIN_LOG_LEVEL sets the level."""
    logging.basicConfig(
        level=os.environ.get("VELKIN_LOG_LEVEL", "INFO").upper(),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    return logging.getLogger(f"velkin.{name}")


def stop_event_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM, so that the main loop can leave its `with` blocks."""
    stop = threading.Event()

    def handle(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handle)
    signal.signal(signal.SIGTERM, handle)
    return stop


def numbers(count: int) -> Callable[[str], tuple[float, ...]]:
    """An argparse type: `count` finite numbers written a,b,c."""

    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {count} comma-separated numbers"
            ) from None
        if len(values) != count:
            raise argparse.ArgumentTypeError(f"{text!r} has {len(values)} numbers, not {count}")
        if not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"{text!r} is not {count} finite numbers")
        return values

    return parse


def add_nice_argument(parser: argparse.ArgumentParser, *, default: int) -> None:
    """--nice: how much lower than the control loop this observer runs (CPU priority)."""
    parser.add_argument(
        "--nice",
        type=int,
        default=default,
        metavar="N",
        help="run at this much lower CPU priority, so that the control loop comes first "
        "(default: %(default)s; 0 keeps the normal priority)",
    )


def lower_priority(niceness: int) -> None:
    """Give the CPU to the control loop first; this process catches up while the loop waits."""
    if niceness > 0:
        os.nice(niceness)
