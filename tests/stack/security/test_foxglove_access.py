"""The Foxglove server of a real stack: a page from another origin is refused at the WebSocket
handshake, and without --foxglove-control nothing that actuates is served."""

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

PROTOCOLS = [Subprotocol(s) for s in SUBPROTOCOLS]
ACTUATING = {e.key for e in ENDPOINTS if e.actuates}
OTHER_SITE = "https://studio.example.org"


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
