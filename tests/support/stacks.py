"""Stacks of real velkin processes for the tests, each on a free loopback port of its own, and
asking their queryables; `velkin up` itself run in the background as a user runs it."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from velkin.recording.mcap_io import topic_for_key
from velkin.robot.kinematics import default_kinematics
from velkin.schemas import sim
from velkin.schemas.base import parse_alive_key
from velkin.schemas.sim import Clock
from velkin.schemas.trace import RECORDER_STATUS, RecorderStatus, RecorderStatusRequest
from velkin.stack.launch import Stack, free_loopback_port, stop_process, velkin_command
from velkin.stack.up import UpConfig, start_stack
from velkin.transport.rpc import call, call_raw


def run_velkin(*words: str, timeout_s: float = 90.0) -> subprocess.CompletedProcess[str]:
    """`velkin WORDS...` as a user runs it, to its end, its output captured as text."""
    return subprocess.run(
        velkin_command(*words), capture_output=True, text=True, timeout=timeout_s, check=False
    )


def stack_flags(config: UpConfig) -> tuple[str, ...]:
    """The flags that put a velkin command on this stack."""
    return ("--namespace", config.namespace, "--connect", config.options.connect[0])


def run_scenario_json(config: UpConfig, *words: str, timeout_s: float = 300.0) -> dict[str, Any]:
    """`velkin scenario WORDS... --json` on the stack, to its end: its figures, the JSON object
    after the progress lines."""
    result = run_velkin("scenario", *words, "--json", *stack_flags(config), timeout_s=timeout_s)
    assert result.returncode == 0, result.stderr[-3000:]
    figures: dict[str, Any] = json.loads(result.stdout[result.stdout.index("{") :])
    return figures


def start_up_stack(
    tmp_path: Path, *, clock: Clock = "lockstep", profile: str = "velkin"
) -> tuple[Stack, UpConfig]:
    """`velkin up`'s processes as real subprocesses on a free port, their logs in tmp_path."""
    return start_configured_stack(
        UpConfig(
            listen=f"tcp/127.0.0.1:{free_loopback_port()}",
            clock=clock,
            profile=profile,
            log_dir=tmp_path / "logs",
        )
    )


def start_observed_stack(
    tmp_path: Path, *, record: Path | None = None, rrd: Path | None = None
) -> tuple[Stack, UpConfig]:
    """A lockstep stack with a recorder and/or viewer that start first, so that they see every
    message from the first joint state on."""
    return start_configured_stack(
        UpConfig(
            listen=f"tcp/127.0.0.1:{free_loopback_port()}",
            clock="lockstep",
            log_dir=tmp_path / "logs",
            record=record,
            rrd=rrd,
        )
    )


def start_configured_stack(config: UpConfig) -> tuple[Stack, UpConfig]:
    """The stack `config` describes, started and ready; the caller stops it (`with stack:`).
    Should one of its processes fail to start, those that did are stopped again."""
    stack = Stack(config.options, log_dir=config.log_dir)
    try:
        start_stack(config, stack)
    except BaseException:
        stack.stop()
        raise
    return stack, config


def stop_first(stack: Stack, names: list[str]) -> dict[str, int]:
    """Stop the named children (in this order) and leave the rest running; their exit codes."""
    codes = {}
    for name in names:
        child = next(c for c in stack.children if c.name == name)
        codes[name] = stop_process(child.process)
        stack.children.remove(child)
    return codes


def ask(
    session: zenoh.Session, namespace: str, key: str, body: object, *, timeout_s: float = 5.0
) -> tuple[bool, dict[str, Any]]:
    """Send `body` to the queryable NS/key (bytes as they are, anything else as JSON): whether
    the reply is an answer rather than an error reply, and the reply's JSON object."""
    payload = body if isinstance(body, bytes) else json.dumps(body).encode()
    ok, reply = call_raw(session, f"{namespace}/{key}", payload, timeout_s=timeout_s)
    return ok, json.loads(reply)


def recorder_status(session: zenoh.Session, ns: str, *, timeout_s: float = 5.0) -> RecorderStatus:
    """What the recorder under `ns` says it has written."""
    return call(session, ns, RECORDER_STATUS, RecorderStatusRequest(), timeout_s=timeout_s)


def wait_recorder(
    session: zenoh.Session,
    ns: str,
    done: Callable[[RecorderStatus], bool],
    *,
    timeout_s: float = 60.0,
) -> RecorderStatus:
    """The recorder's status once `done` holds for it (asked every 0.05 s until timeout_s)."""
    deadline = time.monotonic() + timeout_s
    while not done(status := recorder_status(session, ns)):
        assert time.monotonic() < deadline, f"the recorder never got there: {status}"
        time.sleep(0.05)
    return status


def recorder_settled(session: zenoh.Session, ns: str, topic: str, seq: int) -> RecorderStatus:
    """The recorder's status once it has written `seq` on `topic` (its last message there), has
    nothing queued, and has written nothing more since it was last asked (its own traces of
    these questions apart): what it holds when every sender has stopped."""
    asked = topic_for_key(RECORDER_STATUS.trace_key_in(ns))
    before: list[dict[str, int]] = []

    def settled(status: RecorderStatus) -> bool:
        caught_up = status.latest_seq.get(topic, -1) >= seq and status.queued_bytes == 0
        written = {t: n for t, n in status.channels.items() if t != asked}
        quiet = before[-1:] == [written]
        before.append(written)
        return caught_up and quiet

    return wait_recorder(session, ns, settled)


def children(pid: int) -> list[int]:
    """The direct children of a process (Linux /proc)."""
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(word) for word in path.read_text().split()] if path.exists() else []


def cmdline(pid: int) -> list[str]:
    """A process's command line; [] for one that is gone, even while it is read (a killed
    observer's pid vanished between a look for its /proc entry and the read)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except OSError:  # FileNotFoundError, ProcessLookupError
        return []


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    status = Path(f"/proc/{pid}/stat")
    return status.exists() and status.read_text().split(")")[-1].split()[0] != "Z"


@dataclass
class BackgroundUp:
    """A `velkin up` started as a user starts it in the background, its output in `said`."""

    process: subprocess.Popen[bytes]
    said: Path
    endpoint: str
    seen: set[int] = field(default_factory=set)  # every child it has had, to clean up

    def children(self) -> list[int]:
        now = children(self.process.pid)
        self.seen.update(now)
        return now

    def log(self) -> str:
        return self.said.read_text()


@contextlib.contextmanager
def background_up(
    tmp_path: Path, *flags: str, endpoint: str | None = None
) -> Iterator[BackgroundUp]:
    """`velkin up --listen ENDPOINT (default: a free port) --clock lockstep FLAGS`, once it says
    the stack is ready. On the way out: SIGINT if it still runs, then SIGKILL of it and of every
    child it had."""
    endpoint = endpoint or f"tcp/127.0.0.1:{free_loopback_port()}"
    said = tmp_path / "up.out"
    with said.open("wb") as out:
        process = subprocess.Popen(
            velkin_command("up", "--listen", endpoint, "--clock", "lockstep", *flags),
            stdout=out,
            stderr=out,
            start_new_session=True,
        )
    up = BackgroundUp(process, said, endpoint)
    try:
        deadline = time.monotonic() + 120
        while "stack ready" not in up.log():
            assert time.monotonic() < deadline, "the stack starts"
            assert process.poll() is None, up.log()
            time.sleep(0.2)
        up.children()
        yield up
    finally:
        up.children()
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=60)
        for pid in [process.pid, *up.seen]:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        process.wait(timeout=30)


def tool_speed(state: sim.JointState) -> float:
    """rrbot's tool speed (m/s) at a joint state, from the closed form."""
    kinematics = default_kinematics()
    return float(np.linalg.norm(kinematics.forward_velocity(state.position, state.velocity)[:3]))


def session_of(session: zenoh.Session, namespace: str, service: str) -> str:
    """The Zenoh session id of the live instance of a service (from its liveliness token; a
    liveliness query can come back empty while the session is new: ask again)."""
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        for reply in session.liveliness().get(f"{namespace}/alive/{service}/**", timeout=2.0):
            if reply.ok is not None:
                _, found = parse_alive_key(str(reply.ok.key_expr), namespace)
                if found is not None:
                    return found
        time.sleep(0.05)
    raise AssertionError(f"no {service} token")


def loopback_config(
    *, listen: list[str] | None = None, connect: list[str] | None = None
) -> zenoh.Config:
    """A peer config that stays on loopback with multicast off."""
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen or []))
    config.insert_json5("connect/endpoints", json.dumps(connect or []))
    return config
