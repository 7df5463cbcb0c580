"""Every mistake gets one line, at once: a URDF that does not load stops `velkin up` before
anything starts; a stack process that refuses to start stops the stack as soon as it exits, with
its own line; a client with no stack to talk to says so within seconds, and names the namespaces
where one runs. Each had printed a
traceback after 30 s of silence (or the same error three times, once from each service)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from stacks import run_velkin

from velkin.stack.launch import Stack, StackFailedToStart, free_loopback_port
from velkin.stack.up import UpConfig, start_stack
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import wait_for_services


def one_line(stderr: str, command: str) -> str:
    said = [line for line in stderr.splitlines() if line.startswith(f"velkin {command}:")]
    assert len(said) == 1, stderr[-2000:]
    assert "Traceback" not in stderr, stderr[-2000:]
    return said[0]


def test_up_with_a_urdf_that_does_not_load_says_so_once_and_starts_nothing(
    tmp_path: Path,
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    started = time.monotonic()
    result = run_velkin(
        "up", "--robot", str(tmp_path / "nope.urdf"), "--listen", endpoint,
        "--log-dir", str(tmp_path),
    )  # fmt: skip
    took_s = time.monotonic() - started
    assert result.returncode == 2, result.stderr[-2000:]
    said = one_line(result.stderr, "up")
    assert "nope.urdf" in said
    assert "no such URDF file" in said
    assert took_s < 10.0, f"{took_s:.1f} s"
    assert not list(tmp_path.glob("*.log")), "nothing was started"


def test_a_stack_process_that_refuses_to_start_fails_the_stack_at_once_with_its_line(
    tmp_path: Path,
) -> None:
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock="lockstep",
        controller_arguments=("--kp", "1e9"),  # the controller refuses unsafe gains
        log_dir=tmp_path / "logs",
    )
    started = time.monotonic()
    with (
        Stack(config.options, log_dir=config.log_dir) as stack,
        pytest.raises(StackFailedToStart) as failure,
    ):
        start_stack(config, stack)
    took_s = time.monotonic() - started
    print(f"\n{failure.value} ({took_s:.1f} s)")
    assert "controller exited with 2" in str(failure.value)
    assert "unsafe gains" in str(failure.value), "the controller's own line"
    assert took_s < 20.0, "not the 30 s readiness timeout"


@pytest.mark.parametrize("words", [("scenario", "task3"), ("teleop",)])
def test_a_client_with_no_stack_says_so_within_seconds(words: tuple[str, ...]) -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"  # nothing listens there
    started = time.monotonic()
    result = run_velkin(*words, "--connect", endpoint, timeout_s=60)
    took_s = time.monotonic() - started
    assert result.returncode == 2, result.stderr[-2000:]
    said = one_line(result.stderr, words[0])
    assert "nothing answers under rrbot/" in said
    assert "velkin up" in said
    assert took_s < 15.0, f"{took_s:.1f} s"


def test_a_client_under_the_wrong_namespace_is_told_where_a_stack_runs(tmp_path: Path) -> None:
    """A simulator under lab3/, a client asked for rrbot/: its one line names lab3."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="lab3", connect=(endpoint,))
    with Stack(options, log_dir=tmp_path) as stack, open_session(options) as session:
        stack.start_router(endpoint)
        stack.start("sim", "sim", "--clock", "lockstep")
        wait_for_services(session, "lab3", ["sim"], timeout_s=30.0)
        # one it finds is followed where no namespace is given (test_namespace); here one is
        result = run_velkin("teleop", "--namespace", "rrbot", "--connect", endpoint, timeout_s=60)
    assert result.returncode == 2, result.stderr[-2000:]
    said = one_line(result.stderr, "teleop")
    assert "nothing answers under rrbot/" in said
    assert "a stack runs under lab3/: give --namespace lab3" in said


@pytest.mark.parametrize("command", ["up", "sim", "controller"])
def test_a_scene_that_cannot_be_used_is_one_line_and_starts_nothing(
    tmp_path: Path, command: str
) -> None:
    scene = tmp_path / "scene.json"
    scene.write_text('{"obstacles": [{"name": "table", "box": [1, 1], "position": [0, 0, 0]}]}')
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    where = ["--listen", endpoint, "--log-dir", str(tmp_path)] if command == "up" else []
    result = run_velkin(command, "--scene", str(scene), *where, timeout_s=30)
    assert result.returncode == 2, result.stderr[-2000:]
    said = one_line(result.stderr, command)
    assert "scene.json" in said
    assert "$.obstacles[0].box" in said
    assert not list(tmp_path.glob("*.log")), "nothing was started"
