"""A stack's processes die with the process that started them, however it dies."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest
from stacks import start_configured_stack

from velkin.schemas import sim
from velkin.stack.launch import free_loopback_port, velkin_command
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session


def children(pid: int) -> list[int]:
    """The direct children of a process (Linux /proc)."""
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(word) for word in path.read_text().split()] if path.exists() else []


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    status = Path(f"/proc/{pid}/stat")
    return status.exists() and status.read_text().split(")")[-1].split()[0] != "Z"


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGHUP])
def test_a_killed_up_takes_its_router_and_services_with_it(
    tmp_path: Path, signum: signal.Signals
) -> None:
    said_path = tmp_path / "up.out"
    with said_path.open("wb") as said:
        up = subprocess.Popen(
            velkin_command(
                "up",
                "--listen",
                f"tcp/127.0.0.1:{free_loopback_port()}",
                "--clock",
                "lockstep",
                "--log-dir",
                str(tmp_path),
            ),
            stdout=said,
            stderr=said,
            start_new_session=True,
        )
    started: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while "stack ready" not in said_path.read_text():
            assert time.monotonic() < deadline, "the stack starts"
            assert up.poll() is None, said_path.read_text()
            time.sleep(0.2)
        started = children(up.pid)
        assert len(started) == 4, "router, sim, kinematics, controller"
        up.send_signal(signum)
        up.wait(timeout=30)
        deadline = time.monotonic() + 30
        while any(alive(pid) for pid in started) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = {pid: " ".join(cmdline(pid)[2:5]) for pid in started if alive(pid)}
        assert not left, f"still running after {signum.name} of velkin up: {left}"
    finally:
        for pid in [up.pid, *started]:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        up.wait(timeout=30)


@pytest.mark.parametrize("command", ["up", "router"])
def test_a_taken_port_is_one_line_and_nothing_starts(tmp_path: Path, command: str) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        result = subprocess.run(
            velkin_command(command, "--listen", endpoint, "--log-dir", str(tmp_path))
            if command == "up"
            else velkin_command(command, "--listen", endpoint),
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
    assert result.returncode == 2
    said = [line for line in result.stderr.splitlines() if line.startswith("velkin")]
    assert said == [
        f"velkin {command}: {endpoint} is taken (Address already in use): another router or "
        f"stack listens there; stop it, or choose another port (--listen "
        f"tcp/127.0.0.1:{int(endpoint.rpartition(':')[2]) + 1})"
    ]
    assert "Traceback" not in result.stderr
    assert not list(tmp_path.glob("*.log")), "nothing was started"


def test_the_hint_up_prints_works_as_printed_under_its_namespace(tmp_path: Path) -> None:
    log_path = tmp_path / "up.log"
    with log_path.open("wb") as log:
        up = subprocess.Popen(
            velkin_command(
                "up",
                "--listen",
                f"tcp/127.0.0.1:{free_loopback_port()}",
                "--clock",
                "lockstep",
                "--namespace",
                "lab1",
                "--log-dir",
                str(tmp_path),
            ),
            stdout=log,
            stderr=log,
        )
    try:
        deadline, hint = time.monotonic() + 120, None
        while hint is None:
            assert time.monotonic() < deadline, log_path.read_text()
            assert up.poll() is None, log_path.read_text()
            ready = [line for line in log_path.read_text().splitlines() if "stack ready" in line]
            hint = ready[0].partition("try: ")[2].split() if ready else None
            time.sleep(0.2)
        assert hint[:2] == ["velkin", "call"]
        assert "--namespace" in hint
        words = velkin_command(*hint[1:])  # as printed, with this interpreter's velkin
        result = subprocess.run(words, capture_output=True, text=True, timeout=60, check=False)
        assert result.returncode == 0, result.stderr
        assert '"state_fresh": true' in result.stdout
    finally:
        up.send_signal(signal.SIGINT)
        up.wait(timeout=60)


def test_an_idle_lockstep_stack_under_max_rtf_1_simulates_no_faster_than_real_time(
    tmp_path: Path,
) -> None:
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock="lockstep",
        max_rtf=1.0,
        log_dir=tmp_path,
    )
    stack, _ = start_configured_stack(config)
    with stack, open_session(config.options) as session:
        started = time.monotonic()  # the first state is at most a period older than this
        first = call(session, config.namespace, sim.LATEST_STATE, sim.LatestStateRequest())
        time.sleep(2.0)
        last = call(session, config.namespace, sim.LATEST_STATE, sim.LatestStateRequest())
        wall_s = time.monotonic() - started  # and the last one no newer than this
    simulated_s = last.sim_time_s - first.sim_time_s
    assert simulated_s > 0.1, "it runs"
    assert simulated_s <= wall_s + 2 * config.period_s


def cmdline(pid: int) -> list[str]:
    path = Path(f"/proc/{pid}/cmdline")
    return path.read_bytes().decode().split("\0") if path.exists() else []


def test_up_starts_a_service_that_exits_again_and_the_rest_runs_on(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    said_path = tmp_path / "up.out"
    seen: set[int] = set()
    with said_path.open("wb") as said:
        up = subprocess.Popen(
            velkin_command(
                "up", "--listen", endpoint, "--clock", "lockstep", "--log-dir", str(tmp_path)
            ),
            stdout=said,
            stderr=said,
        )

    def kinematics_pid() -> int | None:
        seen.update(children(up.pid))
        pids = [p for p in children(up.pid) if "kinematics" in cmdline(p)]
        return pids[0] if pids else None

    try:
        deadline = time.monotonic() + 120
        while "stack ready" not in said_path.read_text():
            assert time.monotonic() < deadline, "the stack starts"
            assert up.poll() is None, said_path.read_text()
            time.sleep(0.2)
        first = kinematics_pid()
        assert first is not None
        others = set(children(up.pid)) - {first}
        os.kill(first, signal.SIGTERM)
        deadline = time.monotonic() + 60
        while kinematics_pid() in (None, first):
            assert up.poll() is None, "up runs on"
            assert time.monotonic() < deadline, "kinematics starts again"
            time.sleep(0.2)
        assert others <= set(children(up.pid)), "the rest ran on, untouched"
        result = subprocess.run(
            velkin_command("call", "kinematics/jacobian", "q=0.3,1.2,1.0", "--connect", endpoint),
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert result.returncode == 0, result.stderr
        log = said_path.read_text()
        assert "kinematics exited with 0" in log
        assert "starting it again" in log
    finally:
        up.send_signal(signal.SIGINT)
        up.wait(timeout=60)
        for pid in seen:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def test_ps_lists_the_stack_and_down_stops_it(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    said_path = tmp_path / "up.out"
    with said_path.open("wb") as said:
        up = subprocess.Popen(
            velkin_command(
                "up", "--listen", endpoint, "--clock", "lockstep", "--namespace", "lab2"
            ),
            stdout=said,
            stderr=said,
        )
    started: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while "stack ready" not in said_path.read_text():
            assert time.monotonic() < deadline, "the stack starts"
            assert up.poll() is None, said_path.read_text()
            time.sleep(0.2)
        started = children(up.pid)
        flags = ("--namespace", "lab2", "--connect", endpoint)
        ps = subprocess.run(
            velkin_command("ps", *flags), capture_output=True, text=True, timeout=60, check=False
        )
        assert ps.returncode == 0, ps.stderr
        rows = {line.split()[0]: line.split() for line in ps.stdout.splitlines()[1:]}
        assert set(rows) == {"up", "sim", "kinematics", "controller"}
        assert int(rows["up"][1]) == up.pid
        assert {int(rows[name][1]) for name in ("sim", "kinematics", "controller")} <= set(started)
        down = subprocess.run(
            velkin_command("down", *flags), capture_output=True, text=True, timeout=90, check=False
        )
        assert down.returncode == 0, down.stderr
        assert "stopping controller, kinematics, sim, router under lab2/" in down.stdout
        assert up.wait(timeout=60) == 0
        assert not [pid for pid in started if alive(pid)], "every process stopped"
        again = subprocess.run(
            velkin_command("down", *flags), capture_output=True, text=True, timeout=90, check=False
        )
        assert again.returncode == 3
    finally:
        for pid in [up.pid, *started]:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        up.wait(timeout=30)
