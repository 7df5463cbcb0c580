"""The trace of service calls: every answered query, published on `NS/trace/<service>/<query>`."""

from __future__ import annotations

import msgspec

from velkin.schemas.base import Message


class ServiceCall(Message, kw_only=True):
    """One query a service answered: who asked what, what came back, and how long it took."""

    seq: int
    stamp_ns: int  # when the reply was sent
    service: str
    query: str
    request: msgspec.Raw  # the request as sent, when it was JSON; else a string describing it
    reply: msgspec.Raw  # the reply, or null after an error
    error: str | None
    duration_s: float
