"""A Foxglove client that subscribes to every channel and then never reads costs the others
nothing: a second client keeps receiving joint states at the stream's rate, new clients complete
the handshake, and SIGTERM stops the server within a couple of seconds (it deadlocked for good:
foxglove-sdk's Rust threads logged `send_lossy: outbox ... full` through Python's logging, waiting
on the GIL while a Python thread waited on their lock)."""

from __future__ import annotations

import signal
import subprocess
import time

import msgspec
import pytest
import zenoh
from foxglove_client import SUBPROTOCOLS, FoxgloveClient, StalledClient, foxglove_server
from websockets.sync.client import connect

from velkin.schemas import TOPICS, sim
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call

#: Joint states the reader takes in after the stalled client subscribed: at ~750 states/s,
#: about 13 s, past the stalled client's kernel buffers and the SDK's 1,024-message outbox.
STATES_AFTER_THE_STALL = 10_000
EXIT_WITHIN_S = 2.0
STALLED_CLIENTS = 3
NEW_CLIENTS = 20  # joining and leaving beside the stalled ones (the SDK logged each)


def read_states(reader: FoxgloveClient, topic: str, *, count: int) -> tuple[int, int, float]:
    """Subscribe and read until `count` joint states arrived (or 120 s): (received, published
    over the same span by seq, wall seconds)."""
    subscription = reader.subscribe(topic)
    start = time.monotonic()
    while time.monotonic() - start < 120:
        reader.pump(0.5)
        got = reader.received.data.get(subscription, [])
        if len(got) >= count:
            break
    wall_s = time.monotonic() - start
    seqs = [msgspec.json.decode(data, type=sim.JointState).seq for _, data in got]
    return len(seqs), (seqs[-1] - seqs[0] + 1) if seqs else 0, wall_s


def join_and_leave(url: str, topic: str) -> float:
    """A client connects, subscribes to joint states, reads one and leaves: the seconds its
    handshake and the advertisements took (a handshake that fails within 5 s raises)."""
    start = time.monotonic()
    with connect(url, subprotocols=SUBPROTOCOLS, open_timeout=5, close_timeout=1) as ws:  # type: ignore[arg-type]
        client = FoxgloveClient(ws)
        client.wait_for([topic], [], timeout_s=5)
        took_s = time.monotonic() - start
        subscription = client.subscribe(topic)
        while not client.received.data.get(subscription) and time.monotonic() - start < 10:
            client.pump(0.05)
        assert client.received.data.get(subscription), "a new client gets joint states"
    return took_s


def stops_within(process: subprocess.Popen[bytes], timeout_s: float) -> float | None:
    """SIGTERM, and the seconds it took to exit (None: still running after timeout_s)."""
    start = time.monotonic()
    process.send_signal(signal.SIGTERM)
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return None
    return time.monotonic() - start


@pytest.mark.slow
def test_a_client_that_never_reads_costs_the_others_nothing(
    lockstep_stack: UpConfig, stack_session: zenoh.Session
) -> None:
    topic = "/" + sim.JOINT_STATES.key_in(lockstep_stack.namespace)
    with foxglove_server(lockstep_stack) as (url, process):
        stalled = [StalledClient(url) for _ in range(STALLED_CLIENTS)]
        try:
            for client in stalled:
                assert client.accepted()
                client.subscribe_to_everything(channels=len(TOPICS))
            with connect(url, subprotocols=SUBPROTOCOLS, max_queue=None, close_timeout=1) as ws:  # type: ignore[arg-type]
                reader = FoxgloveClient(ws)
                reader.wait_for([topic], [], timeout_s=10)
                received, published, wall_s = read_states(
                    reader, topic, count=STATES_AFTER_THE_STALL
                )
            print(
                f"beside a stalled client: {received} of {published} joint states in "
                f"{wall_s:.1f} s ({received / wall_s:.0f}/s received, "
                f"{published / wall_s:.0f}/s published)"
            )
            assert received >= STATES_AFTER_THE_STALL, "the reader got the stream"
            assert received >= 0.95 * published, "at the stream's rate"
            worst_s = max(join_and_leave(url, topic) for _ in range(NEW_CLIENTS))
            print(f"{NEW_CLIENTS} new clients: handshake and advertisements within {worst_s:.3f} s")
            status = call(
                stack_session, lockstep_stack.namespace, sim.STATUS, sim.SimStatusRequest()
            )
            assert status.clock == "lockstep"
            took_s = stops_within(process, EXIT_WITHIN_S)
            print(f"SIGTERM to exit: {took_s} s")
            assert took_s is not None, f"still running {EXIT_WITHIN_S} s after SIGTERM"
            assert process.returncode == 0
        finally:
            for client in stalled:
                client.close()
