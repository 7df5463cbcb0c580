"""A stack's lifecycle as a user lives it: processes that die with the `velkin up` that started
them, a taken port, the printed hint, supervision, the speed cap, `velkin ps` and `velkin down`."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh
from stacks import alive, background_up, cmdline, run_velkin, start_configured_stack

from velkin.process import STACKS_SIGNAL
from velkin.schemas import sim
from velkin.schemas.base import alive_key
from velkin.stack.launch import free_loopback_port, stop_process
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session
from velkin.transport.streams import wait_for_services


@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGHUP])
def test_a_killed_up_takes_its_router_and_services_with_it(
    tmp_path: Path, signum: signal.Signals
) -> None:
    # up as a terminal starts it: SIGHUP at its default. A suite run under `nohup` passes SIGHUP
    # on ignored (its children inherit SIG_IGN across exec), and up then rightly lives on.
    hangup = signal.signal(signal.SIGHUP, signal.SIG_DFL)
    try:
        with background_up(tmp_path, "--log-dir", str(tmp_path)) as up:
            signal.signal(signal.SIGHUP, hangup)  # up has started: this process as it was
            started = up.children()
            assert len(started) == 4, "router, sim, kinematics, controller"
            up.process.send_signal(signum)
            up.process.wait(timeout=30)
            deadline = time.monotonic() + 30
            while any(alive(pid) for pid in started) and time.monotonic() < deadline:
                time.sleep(0.1)
            left = {pid: " ".join(cmdline(pid)[2:5]) for pid in started if alive(pid)}
            if left:  # where each one hangs, into its log (failed once in 3 fresh clones)
                for pid in left:
                    os.kill(pid, STACKS_SIGNAL)
                time.sleep(1.0)
                logs = {p.name: p.read_text()[-3000:] for p in tmp_path.glob("*.log")}
                print(f"\nthe logs' ends, with the stacks of what still ran: {logs}")
            assert not left, f"still running after {signum.name} of velkin up: {left}"
    finally:
        signal.signal(signal.SIGHUP, hangup)


@pytest.mark.parametrize("command", ["up", "router"])
def test_a_taken_port_is_one_line_and_nothing_starts(tmp_path: Path, command: str) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        log_dir = ["--log-dir", str(tmp_path)] if command == "up" else []
        result = run_velkin(command, "--listen", endpoint, *log_dir, timeout_s=120)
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
    with background_up(tmp_path, "--namespace", "lab1", "--log-dir", str(tmp_path)) as up:
        ready = [line for line in up.log().splitlines() if "stack ready" in line]
        hint = ready[0].partition("try: ")[2].split()
        assert hint[:2] == ["velkin", "call"]
        assert "--namespace" in hint
        result = run_velkin(*hint[1:])  # as printed, with this interpreter's velkin
        assert result.returncode == 0, result.stderr
        assert '"state_fresh": true' in result.stdout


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


def test_up_starts_a_service_that_exits_again_and_the_rest_runs_on(tmp_path: Path) -> None:
    with background_up(tmp_path, "--log-dir", str(tmp_path)) as up:

        def kinematics_pid() -> int | None:
            pids = [p for p in up.children() if "kinematics" in cmdline(p)]
            return pids[0] if pids else None

        first = kinematics_pid()
        assert first is not None
        others = set(up.children()) - {first}
        os.kill(first, signal.SIGTERM)
        deadline = time.monotonic() + 60
        while kinematics_pid() in (None, first):
            assert up.process.poll() is None, "up runs on"
            assert time.monotonic() < deadline, "kinematics starts again"
            time.sleep(0.2)
        assert others <= set(up.children()), "the rest ran on, untouched"
        result = run_velkin(
            "call", "kinematics/jacobian", "q=0.3,1.2,1.0", "--connect", up.endpoint
        )
        assert result.returncode == 0, result.stderr
        assert "kinematics exited with 0" in up.log()
        assert "starting it again" in up.log()


def test_ps_lists_the_stack_and_down_stops_it(tmp_path: Path) -> None:
    with background_up(tmp_path, "--namespace", "lab2") as up:
        started = up.children()
        flags = ("--namespace", "lab2", "--connect", up.endpoint)
        ps = run_velkin("ps", *flags)
        assert ps.returncode == 0, ps.stderr
        rows = {line.split()[0]: line.split() for line in ps.stdout.splitlines()[1:]}
        assert set(rows) == {"up", "sim", "kinematics", "controller"}
        assert int(rows["up"][1]) == up.process.pid
        assert {int(rows[name][1]) for name in ("sim", "kinematics", "controller")} <= set(started)
        (run,) = {row[-1] for row in rows.values()}  # every process names the one stack's run
        assert len(run) == 8
        down = run_velkin("down", *flags)
        assert down.returncode == 0, down.stderr
        assert "stopping controller, kinematics, sim, router under lab2/" in down.stdout
        assert up.process.wait(timeout=60) == 0
        assert not [pid for pid in started if alive(pid)], "every process stopped"
        assert run_velkin("down", *flags).returncode == 3


def test_down_says_stopped_once_every_process_is_gone_and_up_logs_no_traceback(
    tmp_path: Path,
) -> None:
    """`velkin down` said "stopped" about 3 s before the recorder and the router had exited, and
    up's output (which holds its children's, as a user's `velkin up > up.log` does) got a
    `zenoh.ZError: session closed` traceback from the answer to `up/down`."""
    with background_up(tmp_path, "--record", str(tmp_path / "run.mcap")) as up:
        started = up.children()
        assert len(started) == 5, "router, recorder, sim, kinematics, controller"
        down = run_velkin("down", "--connect", up.endpoint)
        gone_by_then = {pid: not alive(pid) for pid in [up.process.pid, *started]}
        assert down.returncode == 0, down.stderr
        assert down.stdout.splitlines()[-1] == "stopped"
        assert all(gone_by_then.values()), {pid: " ".join(cmdline(pid)[2:5]) for pid in started}
        assert up.process.wait(timeout=10) == 0
    said = up.log()
    assert "Traceback" not in said, said
    assert "ZError" not in said


def test_a_stack_is_ready_on_its_own_processes_tokens_not_anothers(
    session_pair: tuple[zenoh.Session, zenoh.Session], namespace: str
) -> None:
    """Another stack's services under the namespace (tokens naming another run) do not make this
    one ready: `velkin up` had logged "stack ready" on the first stack's tokens."""
    server, client = session_pair
    zid = str(server.info.zid())
    tokens = [server.liveliness().declare_token(alive_key(namespace, "sim", zid, "0ther000"))]
    wait_for_services(client, namespace, ["sim"], timeout_s=5)  # any run: it is up
    with pytest.raises(TimeoutError, match="sim not ready"):
        wait_for_services(client, namespace, ["sim"], timeout_s=1, run="mine0000")
    tokens.append(server.liveliness().declare_token(alive_key(namespace, "sim", zid, "mine0000")))
    wait_for_services(client, namespace, ["sim"], timeout_s=5, run="mine0000")


#: A process that set up velkin's logging, then stops for nothing but SIGTERM and SIGKILL: it
#: ignores SIGINT and waits in native code (a lock no one releases), as a hung process does.
HANGS = """
import signal, sys, threading
from velkin.process import setup_logging
setup_logging("hangs")
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, lambda *_: sys.exit(3))
print("ready", flush=True)
lock = threading.Lock()
lock.acquire()
lock.acquire(timeout=30)
"""


def test_a_process_that_hangs_on_its_way_out_leaves_its_threads_stacks_in_its_log(
    tmp_path: Path,
) -> None:
    log = tmp_path / "hangs.log"
    with log.open("wb") as err:
        process = subprocess.Popen(
            [sys.executable, "-c", HANGS], stdout=subprocess.PIPE, stderr=err
        )
        try:
            assert process.stdout is not None
            assert process.stdout.readline() == b"ready\n"
            code = stop_process(process, grace_s=0.5)
        finally:
            if process.poll() is None:
                process.kill()
            process.wait()
    text = log.read_text()
    print(text)
    assert code == 3, "SIGINT left it running; SIGTERM ended it"
    assert "Current thread" in text
    assert 'File "<string>", line 10' in text, "where it hung: the second acquire"
