"""Stacks of real velkin processes for the tests, each on a free loopback port of its own."""

from __future__ import annotations

from pathlib import Path

from velkin.launch import Stack, free_loopback_port
from velkin.up import UpConfig, start_stack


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
