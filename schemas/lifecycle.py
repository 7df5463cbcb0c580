"""What runs under a namespace (`<service>/process`, answered by every velkin service) and how a
stack started with `velkin up` is stopped from elsewhere (`up/down`)."""

from __future__ import annotations

from typing import Any

from velkin.schemas.base import Endpoint, Message, Request, StampNs

#: Every service that answers `<service>/process`; `up` is the supervisor `velkin up` runs.
PROCESS_SERVICES = ("up", "sim", "kinematics", "controller", "recorder", "viewer")


class ProcessRequest(Request, kw_only=True):
    """Ask a service which process it is."""


class ProcessInfo(Message, kw_only=True):
    """One service's process: where it runs and for how long (`velkin ps`)."""

    service: str
    session: str  # its Zenoh session id, as in its liveliness token
    run: str | None = None  # the id of the stack (velkin up, demo) that started it, if one did
    pid: int
    host: str
    started_ns: StampNs
    uptime_s: float
    calls_served: int  # queries it has answered


class DownRequest(Request, kw_only=True):
    """Stop the stack: `velkin up` stops its processes, last started first, and exits."""


class DownReply(Message, kw_only=True):
    """What is being stopped."""

    stopping: list[str]  # the processes, in the order they stop


def process_endpoint(service: str) -> Endpoint[ProcessRequest, ProcessInfo]:
    return Endpoint(f"{service}/process", ProcessRequest, ProcessInfo)


DOWN = Endpoint("up/down", DownRequest, DownReply, actuates=True)
ENDPOINTS: tuple[Endpoint[Any, Any], ...] = (
    DOWN,
    *(process_endpoint(service) for service in PROCESS_SERVICES),
)
