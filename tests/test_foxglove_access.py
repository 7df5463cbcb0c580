"""Who may use `velkin foxglove`, and for what: a page from another web origin is refused at the
handshake (cross-site WebSocket hijacking), and without --foxglove-control nothing that moves the
arm or changes velkin is served."""

from __future__ import annotations

import pytest
import websockets
import zenoh
from foxglove_client import SUBPROTOCOLS, FoxgloveClient, foxglove_server
from websockets.sync.client import connect
from websockets.typing import Origin, Subprotocol

from velkin.schemas import ENDPOINTS
from velkin.schemas import controller as control
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.viewing.origin_gate import DEFAULT_ORIGINS, origin_allowed

PROTOCOLS = [Subprotocol(s) for s in SUBPROTOCOLS]
ACTUATING = {e.key for e in ENDPOINTS if e.actuates}
OTHER_SITE = "https://studio.example.org"


@pytest.mark.parametrize(
    ("origin", "allowed"),
    [
        (None, True),  # a native client
        ("https://app.foxglove.dev", True),
        ("http://localhost:3000", True),
        ("http://localhost", True),
        ("http://127.0.0.1:8080", True),
        ("http://[::1]:5173", True),
        ("HTTP://LOCALHOST:3000", True),
        ("http://evil.example.com", False),
        ("http://localhost.evil.example.com", False),
        ("http://localhost:3000.evil.example.com", False),
        ("https://app.foxglove.dev.evil.example.com", False),
        ("http://app.foxglove.dev", False),
        ("null", False),
        ("", False),
    ],
)
def test_origins_allowed_by_default(origin: str | None, allowed: bool) -> None:
    assert origin_allowed(origin, DEFAULT_ORIGINS) is allowed


def handshake(url: str, origin: str | None) -> int:
    """The HTTP status the server answers a WebSocket handshake from `origin` with."""
    try:
        with connect(
            url,
            origin=None if origin is None else Origin(origin),
            subprotocols=PROTOCOLS,
            open_timeout=5,
            close_timeout=1,
        ) as ws:
            FoxgloveClient(ws).pump(0.1)
    except websockets.exceptions.InvalidStatus as refused:
        return refused.response.status_code
    return 101


@pytest.mark.slow
def test_a_page_from_another_origin_is_refused_at_the_handshake(
    lockstep_stack: UpConfig,
) -> None:
    with foxglove_server(lockstep_stack, "--allow-origin", OTHER_SITE) as (url, _):
        assert handshake(url, "http://evil.example.com") == 403
        assert handshake(url, "null") == 403
        assert handshake(url, None) == 101
        assert handshake(url, "https://app.foxglove.dev") == 101
        assert handshake(url, "http://localhost:3000") == 101
        assert handshake(url, OTHER_SITE) == 101, "--allow-origin"


@pytest.mark.slow
def test_without_control_nothing_that_actuates_is_served(
    lockstep_stack: UpConfig, stack_session: zenoh.Session
) -> None:
    before = call(stack_session, lockstep_stack.namespace, control.GAINS, control.GainsRequest())
    with (
        foxglove_server(lockstep_stack) as (url, _),
        connect(url, subprotocols=PROTOCOLS, close_timeout=1) as ws,
    ):
        client = FoxgloveClient(ws)
        client.wait_for([], ["sim/status", "sim/robot", "controller/status"], timeout_s=10)
        assert not ACTUATING & set(client.services), "no command, reset, run, gains or down"
        ok, status = client.call("controller/status", b"{}")
        assert ok, status
        zero = {"name": "controller/gains/kp", "value": [0.0, 0.0, 0.0], "type": "float64_array"}
        got = client.request({"op": "setParameters", "parameters": [zero]}, "parameterValues")
        values = {p["name"]: p["value"] for p in got["parameters"]}
        assert "--foxglove-control" in values["controller/gains/error"]
        assert values["controller/gains/kp"] == before.kp, "the gains in force, unchanged"
    after = call(stack_session, lockstep_stack.namespace, control.GAINS, control.GainsRequest())
    assert after.kp == before.kp
