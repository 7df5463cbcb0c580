"""A liveliness token that no process stands behind stops nothing.

A bare Zenoh session (no access control on the router) that holds `NS/alive/sim/<its own id>`, as
an attacker's did, kept `velkin up` from starting and made a restarted simulator refuse to start
("a sim already runs"), which stopped the stack. A unique service now confirms each other token
with that session's own `<service>/process` reply before it refuses, and logs a token that
nothing answers for as a forgery (or a ghost) and ignores it. (Behind the shipped access control
an observer cannot declare a token at all: tests/stack/security/test_access_control.py.)
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import zenoh
from stacks import background_up, cmdline

from velkin.schemas import sim
from velkin.schemas.base import alive_key
from velkin.schemas.lifecycle import ProcessRequest, process_endpoint
from velkin.stack.launch import free_loopback_port
from velkin.transport.rpc import call
from velkin.transport.session import ZenohOptions, open_session


def bare_client(endpoint: str, zid: str) -> zenoh.Config:
    """A plain Zenoh client config with a chosen session id: no velkin code, no credentials."""
    config = zenoh.Config()
    config.insert_json5("id", json.dumps(zid))
    config.insert_json5("mode", '"client"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return config


@contextlib.contextmanager
def forged_token(endpoint: str, namespace: str, service: str) -> Iterator[str]:
    """A bare session that connects to `endpoint` as soon as a router listens there (before the
    stack's services start) and holds `NS/alive/<service>/<its own id>`; yields that id."""
    zid = "f" + secrets.token_hex(15)  # Zenoh refuses an id with a leading zero
    done = threading.Event()

    def hold() -> None:
        while not done.is_set():
            try:
                session = zenoh.open(bare_client(endpoint, zid))
            except zenoh.ZError:  # nothing listens yet
                done.wait(0.02)
                continue
            with session:
                token = session.liveliness().declare_token(alive_key(namespace, service, zid))
                done.wait()
                del token  # held until here, then gone with the session
            return

    thread = threading.Thread(target=hold, daemon=True)
    thread.start()
    try:
        yield zid
    finally:
        done.set()
        thread.join(timeout=10)


def sim_pid(up_children: list[int]) -> int | None:
    found = [pid for pid in up_children if cmdline(pid)[3:4] == ["sim"]]
    return found[0] if found else None


def test_a_forged_sim_token_keeps_neither_up_nor_a_restarted_simulator_from_starting(
    tmp_path: Path,
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    ignored = "as a forgery or a ghost"
    with (
        forged_token(endpoint, "rrbot", "sim") as forger,
        background_up(tmp_path, "--log-dir", str(tmp_path), endpoint=endpoint) as up,
        open_session(ZenohOptions(connect=(endpoint,))) as session,
    ):
        sim_log = tmp_path / "sim.log"
        said = [line for line in sim_log.read_text().splitlines() if ignored in line]
        assert len(said) == 1, "the forgery was there when the simulator started, and was ignored"
        assert forger in said[0]
        first = sim_pid(up.children())
        assert first is not None
        os.kill(first, signal.SIGKILL)
        deadline = time.monotonic() + 60
        process = process_endpoint("sim")
        while True:  # up starts it again (after its 1 s backoff); it must come up, and serve
            assert up.process.poll() is None, up.log()
            assert time.monotonic() < deadline, "the simulator starts again"
            again = sim_pid(up.children())
            if again not in (None, first):
                with contextlib.suppress(TimeoutError):
                    if call(session, "rrbot", process, ProcessRequest()).pid == again:
                        break
            time.sleep(0.1)
        assert sim_log.read_text().count(ignored) == 2, "the restarted one ignored it too"
        latest = call(session, "rrbot", sim.LATEST_STATE, sim.LatestStateRequest())
        while (later := call(session, "rrbot", sim.LATEST_STATE, sim.LatestStateRequest())).seq <= (
            latest.seq
        ):
            assert time.monotonic() < deadline, "the new simulator steps"
            time.sleep(0.05)
        assert later.sim_time_s > latest.sim_time_s
        assert up.process.poll() is None, "the stack runs on"
