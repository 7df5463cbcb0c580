"""`velkin kinematics` as a real subprocess: it answers, and SIGINT stops it cleanly within 2 s."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

from stacks import ask

from velkin.stack.launch import Stack, free_loopback_port, stop_process, velkin_command
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import wait_for_services


def test_kinematics_process_answers_and_exits_cleanly_on_sigint(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="e2e", connect=(endpoint,))
    with Stack(options, log_dir=tmp_path) as stack:
        stack.start_router(endpoint)
        service = stack.start("kinematics", "kinematics")
        with open_session(options) as session:
            wait_for_services(session, "e2e", ["kinematics"], timeout_s=30)
            ok, reply = ask(session, "e2e", "kinematics/jacobian", {"q": [0.3, 1.2, 1.0]})
            assert ok
            assert len(reply["jacobian"]) == 6
        started = time.monotonic()
        service.process.send_signal(signal.SIGINT)
        code = service.process.wait(timeout=10)
        assert time.monotonic() - started < 2.0
        assert code == 0
        assert "stopping after 1 calls" in (tmp_path / "kinematics.log").read_text()


def velkin_call(*words: str) -> subprocess.CompletedProcess[bytes]:
    """`velkin call WORDS...` as a user runs it, its output captured."""
    return subprocess.run(
        velkin_command("call", *words), capture_output=True, timeout=60, check=False
    )


def test_velkin_call_prints_the_reply_and_exits_nonzero_on_errors(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="e2ecall", connect=(endpoint,))
    with Stack(options, log_dir=tmp_path) as stack:
        stack.start_router(endpoint)
        stack.start("kinematics", "kinematics")
        flags = ["--namespace", "e2ecall", "--connect", endpoint]
        good = velkin_call("kinematics/jacobian", "q=0.3,1.2,1.0", *flags)
        assert good.returncode == 0, good.stderr
        assert len(json.loads(good.stdout)["jacobian"]) == 6
        bad = velkin_call("kinematics/inverse_position", "position=3,0,1", *flags)
        assert bad.returncode == 1
        assert b"unreachable" in bad.stderr
        raw = velkin_call("kinematics/forward_position", '{"q": [0, 0, 0.5]}', *flags)
        assert raw.returncode == 0
        assert json.loads(raw.stdout)["position"] == [1.9, 0.0, 0.5]


def test_stop_process_escalates_when_sigint_is_ignored() -> None:
    code = (
        "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
        "print('ready', flush=True); time.sleep(60)"
    )
    stubborn = subprocess.Popen(
        ["python3", "-c", code], stdout=subprocess.PIPE, start_new_session=True
    )
    assert stubborn.stdout is not None
    assert stubborn.stdout.readline() == b"ready\n"
    assert stop_process(stubborn, grace_s=0.5) == -signal.SIGTERM


def test_an_unknown_robot_is_refused_before_zenoh_with_exit_code_2() -> None:
    refused = subprocess.run(
        velkin_command("kinematics", "--robot", "no-such-arm", "--connect", "tcp/127.0.0.1:9"),
        capture_output=True,
        timeout=60,
        check=False,
    )
    assert refused.returncode == 2
    assert b"unknown robot 'no-such-arm'" in refused.stderr
    assert b"panda" in refused.stderr  # the names it knows
