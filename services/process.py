"""What every velkin process does alike: logging, and stopping cleanly on SIGINT or SIGTERM."""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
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
