"""Stacks of real velkin processes for the tests, each on a free loopback port of its own, and
asking their queryables."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import zenoh

from velkin.schemas.sim import Clock
from velkin.stack.launch import Stack, free_loopback_port, stop_process, velkin_command
from velkin.stack.up import UpConfig, start_stack
from velkin.transport.rpc import call_raw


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
