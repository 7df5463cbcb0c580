"""What a recorder says while it records: how far its file has got, for a lockstep simulator
that waits for it (velkin.sim.pacing.RecorderPace); what it has lost, while it happens; and its
status."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import zenoh

from velkin.recording.mcap_io import topic_for_key
from velkin.recording.sink import McapSink
from velkin.schemas import sim
from velkin.schemas.base import encode
from velkin.schemas.trace import RECORDER_PROGRESS, RecorderProgress, RecorderStatus
from velkin.transport.streams import declare_stream_publisher

log = logging.getLogger("velkin.recorder")


#: A report once this many joint states more are written (a quarter of the simulator's default
#: window, so that a simulator keeping up never waits), or this long after the last one: a
#: report a batch cost the recorder 9 % of its time (py-spy)
REPORT_EVERY_STATES = 25
REPORT_AFTER_S = 0.02


class ProgressReport:
    """Says how far the file has got (velkin.schemas.trace.RecorderProgress), as batches of joint
    states are written, so that a lockstep simulator never runs further ahead of this recorder
    than it can keep. Reliable and blocking: a lost report would leave the simulator waiting for
    one that never comes."""

    def __init__(self, session: zenoh.Session, namespace: str, sink: McapSink) -> None:
        self.sink, self.topic = sink, topic_for_key(sim.JOINT_STATES.key_in(namespace))
        key = RECORDER_PROGRESS.key_in(namespace)
        self.publisher = declare_stream_publisher(session, key, block=True)
        self.sent: int | None = None
        self.sent_at = 0.0  # monotonic

    def announce(self) -> None:
        """Before any joint state: the simulator follows this recorder from its next state."""
        self.publisher.put(encode(RecorderProgress(state_seq=None)))

    def __call__(self) -> None:  # on the sink's writer thread, after each batch
        seq = self.sink.gaps.last(self.topic)
        if seq is None or seq == self.sent:
            return
        now = time.monotonic()
        far = self.sent is None or seq - self.sent >= REPORT_EVERY_STATES
        if far or now - self.sent_at >= REPORT_AFTER_S:
            self.publisher.put(encode(RecorderProgress(state_seq=seq)))
            self.sent, self.sent_at = seq, now

    def leave(self) -> None:
        self.publisher.put(encode(RecorderProgress(state_seq=self.sent, leaving=True)))


def report_loss(sink: McapSink, before: int, interval_s: float) -> int:
    """Say a loss while it happens, not only at the end: the messages missing by seq and dropped
    since the last report, per stream. What is lost so far."""
    gaps, dropped = dict(sink.gaps.missing), dict(sink.queue.dropped)
    lost = sum(gaps.values()) + sum(dropped.values())
    if lost > before:
        log.warning(
            "%d messages lost in the last %.0f s (missing by seq %s; dropped with the queue "
            "full %s): this recorder does not keep up",
            lost - before,
            interval_s,
            {t: n for t, n in gaps.items() if n},
            dropped,
        )
    return lost


def status_of(sink: McapSink, output: Path, started: float) -> RecorderStatus:
    """`recorder/status`: what the file holds so far, and what is known to be missing."""
    # dict() copies in one step under the GIL, while the writer thread goes on counting
    gaps, dropped = dict(sink.gaps.missing), dict(sink.queue.dropped)
    return RecorderStatus(
        output=str(output),
        messages=sink.messages,
        channels=sink.written,
        flushes=sink.flushes,
        seconds=time.monotonic() - started,
        gaps=gaps,
        gaps_total=sum(gaps.values()),
        dropped=dropped,
        dropped_total=sum(dropped.values()),
        queued_bytes=sink.queue.queued_bytes,
        queue_limit_bytes=sink.queue.limit_bytes,
        error=sink.error,
        latest_seq=sink.gaps.latest,
    )
