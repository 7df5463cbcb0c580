"""Stacks of real velkin processes for the tests, each on a free loopback port of its own."""

from __future__ import annotations

from pathlib import Path

from velkin.stack.launch import Stack, free_loopback_port, stop_process
from velkin.stack.up import UpConfig, start_stack


def start_up_stack(
    tmp_path: Path, *, clock: str = "lockstep", profile: str = "velkin"
) -> tuple[Stack, UpConfig]:
    """`velkin up`'s processes as real subprocesses on a free port, their logs in tmp_path."""
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock=clock,
        profile=profile,
        log_dir=tmp_path / "logs",
    )
    stack = Stack(config.options, log_dir=config.log_dir)
    try:
        start_stack(config, stack)
    except BaseException:
        stack.stop()
        raise
    return stack, config


def start_observed_stack(
    tmp_path: Path, *, record: Path | None = None, rrd: Path | None = None
) -> tuple[Stack, UpConfig]:
    """A lockstep stack with a recorder and/or viewer that start first, so that they see every
    message from the first joint state on."""
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock="lockstep",
        log_dir=tmp_path / "logs",
        record=record,
        rrd=rrd,
    )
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
