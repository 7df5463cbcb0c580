"""An observer's end stops nothing: under `velkin up`, a SIGKILLed recorder, viewer or Foxglove
server is started again (a recorder or viewer onto a new file, the old one left as it was, to
recover), a recorder on a full disk is tried again with backoff, and the simulator and controller
run on, their counters advancing, all along."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import time
from pathlib import Path

import pytest
import zenoh
from small_disk import small_disk
from stacks import BackgroundUp, background_up, cmdline, run_velkin

from velkin.recording.mcap_io import read_messages
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.lifecycle import ProcessRequest, process_endpoint
from velkin.schemas.trace import (
    RECORDER_STATUS,
    VIEWER_STATUS,
    RecorderStatus,
    RecorderStatusRequest,
    ViewerStatusRequest,
)
from velkin.stack.launch import free_loopback_port
from velkin.stack.supervise import next_free, with_new_file
from velkin.transport.rpc import call
from velkin.transport.session import ZenohOptions, open_session

NS = "rrbot"


def child_pid(up: BackgroundUp, subcommand: str) -> int | None:
    """The pid of up's child running `velkin SUBCOMMAND`, if one runs."""
    found = [pid for pid in up.children() if cmdline(pid)[3:4] == [subcommand]]
    return found[0] if found else None


def counters(session: zenoh.Session) -> tuple[int, int]:
    """The simulator's latest state seq and the controller's update count."""
    state = call(session, NS, sim.LATEST_STATE, sim.LatestStateRequest())
    status = call(session, NS, control.STATUS, control.StatusRequest())
    return state.seq, status.loop.updates


def moving(session: zenoh.Session) -> tuple[int, int]:
    """Command joint 1 to turn, and return the counters once the arm follows."""
    command = control.JointVelocityCommand(vq1=0.2, vq2=0.0, vq3=0.0)
    assert call(session, NS, control.JOINT_VELOCITY, command).accepted
    started = counters(session)
    deadline = time.monotonic() + 60
    while abs(call(session, NS, sim.LATEST_STATE, sim.LatestStateRequest()).velocity[0]) < 0.1:
        assert time.monotonic() < deadline, "the arm moves"
        time.sleep(0.05)
    return started


def restarted(
    up: BackgroundUp, session: zenoh.Session, subcommand: str, service: str, killed: int
) -> int:
    """Wait until up has started `velkin SUBCOMMAND` again and its service answers from the new
    process; its pid. up must run all along."""
    deadline = time.monotonic() + 60
    while True:
        assert up.process.poll() is None, up.log()
        assert time.monotonic() < deadline, f"{subcommand} starts again"
        again = child_pid(up, subcommand)
        if again not in (None, killed):
            with contextlib.suppress(TimeoutError):
                info = call(session, NS, process_endpoint(service), ProcessRequest())
                if info.pid == again:
                    return again
        time.sleep(0.1)


def ps_rows(up: BackgroundUp) -> dict[str, list[str]]:
    """`velkin ps` of the stack, by service, once it lists the recorder (a ps on a loaded
    machine can settle before it has seen every token: it is asked again)."""
    deadline = time.monotonic() + 30
    while True:
        ps = run_velkin("ps", "--connect", up.endpoint)
        rows = {line.split()[0]: line.split() for line in ps.stdout.splitlines()[1:]}
        if "recorder" in rows or time.monotonic() > deadline:
            assert "recorder" in rows, ps.stdout + ps.stderr
            return rows


def recorder_status(session: zenoh.Session) -> RecorderStatus:
    return call(session, NS, RECORDER_STATUS, RecorderStatusRequest())


def test_a_killed_recorder_writes_a_new_file_and_the_loop_runs_on(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    logs = tmp_path / "logs"
    with background_up(tmp_path, "--record", str(path), "--log-dir", str(logs)) as up:
        with open_session(ZenohOptions(connect=(up.endpoint,))) as session:
            before = moving(session)
            deadline = time.monotonic() + 60
            while (seen := recorder_status(session)).messages < 500:
                assert time.monotonic() < deadline, "the recorder records"
                time.sleep(0.1)
            while recorder_status(session).flushes <= seen.flushes:  # those are on disk now
                assert time.monotonic() < deadline, "the recorder flushes"
                time.sleep(0.1)
            first = child_pid(up, "record")
            assert first is not None
            os.kill(first, signal.SIGKILL)
            while child_pid(up, "record") == first:  # up has seen it go
                time.sleep(0.05)
            killed_at = counters(session)
            left = path.stat()
            second = restarted(up, session, "record", "recorder", first)
            new_file = tmp_path / "run.1.mcap"
            while (status := recorder_status(session)).messages < 100:
                assert time.monotonic() < deadline + 60, "the new recorder records"
                time.sleep(0.1)
            after = counters(session)
            assert up.process.poll() is None, "the stack runs on"
            listed = ps_rows(up)
        said = up.log()
    assert status.output == str(new_file)
    assert int(listed["recorder"][1]) == second, "velkin ps lists the new recorder"
    assert before[0] < killed_at[0] < after[0], "the simulator stepped all along"
    assert before[1] < killed_at[1] < after[1], "the controller updated all along"
    assert path.stat().st_size == left.st_size, "the old file is not written over"
    assert path.stat().st_mtime_ns == left.st_mtime_ns
    fixed = tmp_path / "fixed.mcap"
    recovered = run_velkin("record", "--recover", str(path), "--output", str(fixed))
    assert recovered.returncode == 0, recovered.stderr
    assert sum(1 for _ in read_messages(fixed)) >= seen.messages, "the old file recovers"
    assert "recorder exited with -9" in said
    assert f"it writes {new_file} next, and {path} is kept as it was left" in said


def test_a_killed_foxglove_server_is_started_again_and_the_loop_runs_on(tmp_path: Path) -> None:
    port = free_loopback_port()
    flags = ("--foxglove", "--foxglove-port", str(port), "--log-dir", str(tmp_path / "logs"))
    with (
        background_up(tmp_path, *flags) as up,
        open_session(ZenohOptions(connect=(up.endpoint,))) as session,
    ):
        before = moving(session)
        first = child_pid(up, "foxglove")
        assert first is not None
        os.kill(first, signal.SIGKILL)
        while child_pid(up, "foxglove") == first:
            time.sleep(0.05)
        killed_at = counters(session)
        restarted(up, session, "foxglove", "foxglove", first)
        with socket.create_connection(("127.0.0.1", port), timeout=10):
            pass  # the new server listens on the same port
        after = counters(session)
        assert up.process.poll() is None, "the stack runs on"
        assert "foxglove exited with -9" in up.log()
    assert before[0] < killed_at[0] < after[0], "the simulator stepped all along"
    assert before[1] < killed_at[1] < after[1], "the controller updated all along"


def test_a_killed_viewer_saves_to_a_new_file_and_the_loop_runs_on(tmp_path: Path) -> None:
    path = tmp_path / "view.rrd"
    with (
        background_up(tmp_path, "--rrd", str(path), "--log-dir", str(tmp_path / "logs")) as up,
        open_session(ZenohOptions(connect=(up.endpoint,))) as session,
    ):
        before = moving(session)
        deadline = time.monotonic() + 60
        while not path.exists() or path.stat().st_size == 0:  # the viewer has saved something
            assert time.monotonic() < deadline, "the viewer saves"
            time.sleep(0.1)
        first = child_pid(up, "view")
        assert first is not None
        os.kill(first, signal.SIGKILL)
        while child_pid(up, "view") == first:
            time.sleep(0.05)
        killed_at = counters(session)
        left = path.stat()
        restarted(up, session, "view", "viewer", first)
        status = call(session, NS, VIEWER_STATUS, ViewerStatusRequest())
        after = counters(session)
        assert up.process.poll() is None, "the stack runs on"
    assert f"file {tmp_path / 'view.1.rrd'}" in status.sinks
    assert path.stat().st_size == left.st_size, "the old file is not written over"
    assert before[0] < killed_at[0] < after[0], "the simulator stepped all along"
    assert before[1] < killed_at[1] < after[1], "the controller updated all along"


@pytest.mark.root
def test_a_recorder_on_a_full_disk_is_tried_again_with_backoff_never_in_a_tight_loop(
    tmp_path: Path,
) -> None:
    """Each try writes a new file on the same full disk and exits (status 1): up waits 1, 2, 4 s
    before the next tries, as for any child that keeps exiting, and the loop runs on."""
    with small_disk(tmp_path / "disk", 256 * 1024) as disk:
        path = disk / "run.mcap"
        flags = ("--record", str(path), "--log-dir", str(tmp_path / "logs"))
        with (
            background_up(tmp_path, *flags) as up,
            open_session(ZenohOptions(connect=(up.endpoint,))) as session,
        ):
            before = moving(session)
            deadline = time.monotonic() + 120
            while (exits := up.log().count("recorder exited with 1 ")) < 3:
                assert up.process.poll() is None, up.log()
                assert time.monotonic() < deadline, f"{exits} recorder exits"
                time.sleep(0.2)
            after = counters(session)
            said = up.log()
        files = sorted(p.name for p in disk.glob("run*.mcap"))
    exited = r"recorder exited with 1 after [\d.]+ s; starting it again in (\d+) s"
    delays = re.findall(exited, said)
    print(f"\nrecorder exits and delays: {delays}; files: {files}")
    assert [int(d) for d in delays[:3]] == [1, 2, 4], "backoff, not a tight loop"
    assert files[:3] == ["run.1.mcap", "run.2.mcap", "run.mcap"], "a new file each time"
    assert before[0] < after[0], "the simulator stepped all along"
    assert before[1] < after[1], "the controller updated all along"


def test_a_restarted_observer_never_writes_over_a_file_that_exists(tmp_path: Path) -> None:
    first = tmp_path / "run.mcap"
    command = ["velkin", "record", "--output", str(first), "--nice", "10"]
    for taken in ("run.mcap", "run.1.mcap", "run.3.mcap"):
        (tmp_path / taken).write_bytes(b"kept")
    assert next_free(first) == tmp_path / "run.2.mcap"
    assert with_new_file(command, "--output", first) == [
        "velkin",
        "record",
        "--output",
        str(tmp_path / "run.2.mcap"),
        "--nice",
        "10",
    ]
    assert next_free(tmp_path / "view.rrd") == tmp_path / "view.1.rrd"
