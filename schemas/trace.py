"""The trace of service calls (every answered query, on `NS/trace/<service>/<query>`), the
status of the recorder and the viewer that keep the traffic, and how far a recorder has written
(which a lockstep simulator waits for)."""

from __future__ import annotations

import msgspec

from velkin.schemas.base import Endpoint, Message, Request, StampNs, Topic


class ServiceCall(Message, kw_only=True):
    """One query a service answered: who asked what, what came back, and how long it took."""

    seq: int
    stamp_ns: StampNs  # when the reply was sent
    service: str
    query: str
    request: msgspec.Raw  # the request as sent, when it was JSON; else a string describing it
    reply: msgspec.Raw  # the reply, or null after an error
    error: str | None
    duration_s: float  # from the query's arrival to its reply sent
    compute_s: float = 0.0  # of that, decoding, answering and encoding (no Zenoh)


class RecorderStatusRequest(Request, kw_only=True):
    """Ask what the recorder has written."""


class RecorderStatus(Message, kw_only=True):
    """What the recorder has written so far, per channel (topic), what it knows is missing, and
    why it stopped if it could not write. (The fields after `seconds` came later: a reply without
    them decodes with their defaults.)"""

    output: str
    messages: int  # received and written
    channels: dict[str, int]  # written: those received, and the Foxglove ones derived from them
    flushes: int
    seconds: float
    gaps: dict[str, int] = msgspec.field(default_factory=dict)  # per stream: missing by seq jumps
    gaps_total: int = 0
    dropped: dict[str, int] = msgspec.field(default_factory=dict)  # by the recorder, queue full
    dropped_total: int = 0
    queued_bytes: int = 0  # samples waiting for the writer, at most queue_limit_bytes
    queue_limit_bytes: int = 0
    error: str | None = None  # the write error that stopped the recording (the process exits)
    latest_seq: dict[str, int] = msgspec.field(default_factory=dict)  # last written, per stream


class ViewerStatusRequest(Request, kw_only=True):
    """Ask what the viewer has logged."""


class ViewerStatus(Message, kw_only=True):
    """What the viewer has logged to Rerun, and what it dropped to keep up."""

    sinks: list[str]
    states_logged: int
    references_logged: int
    calls_logged: int
    dropped: int


class RecorderProgress(Message, kw_only=True):
    """How far a recorder has written the joint states into its file, sent after each batch it
    writes. A lockstep simulator runs at most `SimConfig.recorder_window` periods ahead of every
    live recorder (velkin.sim.pacing.RecorderPace), so that a starved recorder slows the
    simulation instead of losing its messages."""

    state_seq: int | None  # the seq of the last joint state written; None: none yet
    leaving: bool = False  # the recorder is closing: no longer wait for it


RECORDER_STATUS = Endpoint("recorder/status", RecorderStatusRequest, RecorderStatus)
VIEWER_STATUS = Endpoint("viewer/status", ViewerStatusRequest, ViewerStatus)
ENDPOINTS = (RECORDER_STATUS, VIEWER_STATUS)
#: A verbatim chunk (`@`): `NS/**` does not match it, so that this flow control is neither
#: recorded nor shown; it is between the recorders and the simulator alone.
RECORDER_PROGRESS = Topic("@recorder/progress", RecorderProgress)
TOPICS = (RECORDER_PROGRESS,)
