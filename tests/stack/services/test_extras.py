"""foxglove-sdk and rosbags are extras (`velkin[foxglove]`, `velkin[ros2]`): with them missing, a
command that needs one says which in one line and exits 2, and everything else runs.

"Missing" is made real for each process started here: a sitecustomize on PYTHONPATH puts None in
sys.modules for both, so that importing either fails as if it were not installed."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest
from stacks import start_observed_stack, stop_first

from velkin.process import EXTRAS
from velkin.recording.foxglove import TF_TOPIC
from velkin.schemas import sim
from velkin.schemas.trace import RECORDER_STATUS, RecorderStatusRequest
from velkin.stack.launch import free_loopback_port, velkin_command
from velkin.transport.rpc import call
from velkin.transport.session import open_session

FOXGLOVE = "needs the foxglove extra: pip install 'velkin[foxglove]'"
ROS2 = "needs the ros2 extra: pip install 'velkin[ros2]'"


@pytest.fixture
def without_extras(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every process started from here on runs as if no extra were installed."""
    shim = tmp_path / "no_extras"
    shim.mkdir()
    blocked = "".join(f"sys.modules[{name!r}] = None\n" for name in EXTRAS)
    (shim / "sitecustomize.py").write_text(f"import sys\n{blocked}")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(shim), os.environ.get("PYTHONPATH", "")]))


def run(*words: str) -> subprocess.CompletedProcess[str]:
    """`velkin WORDS...` in a session of its own; on a timeout its whole group is killed."""
    with subprocess.Popen(
        velkin_command(*words),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    ) as process:
        try:
            out, err = process.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, 9)
            process.communicate()
            raise
        return subprocess.CompletedProcess(process.args, process.returncode, out, err)


@pytest.mark.usefixtures("without_extras")
def test_the_shim_really_hides_the_extras() -> None:
    for name in EXTRAS:
        imported = subprocess.run(
            [velkin_command("x")[0], "-c", f"import {name}"], capture_output=True, check=False
        )
        assert imported.returncode != 0, f"{name} is hidden"


@pytest.mark.usefixtures("without_extras")
@pytest.mark.parametrize(
    ("words", "said"),
    [
        (["foxglove"], f"velkin foxglove: {FOXGLOVE}"),
        (["foxglove-layout", "--output", "layout.json"], f"velkin foxglove-layout: {FOXGLOVE}"),
        (["ros2"], f"velkin ros2: {ROS2}"),
        (["up", "--foxglove"], f"velkin up: --foxglove {FOXGLOVE}"),
        (["up", "--ros2"], f"velkin up: --ros2 {ROS2}"),
    ],
)
def test_a_command_that_needs_a_missing_extra_names_it(words: list[str], said: str) -> None:
    port = free_loopback_port()  # should `up` start a stack after all, it is one of its own
    flags = ["--listen", f"tcp/127.0.0.1:{port}", "--clock", "lockstep"] if words[0] == "up" else []
    result = run(*words, *flags)
    assert (result.returncode, result.stderr.strip(), result.stdout) == (2, said, "")


@pytest.mark.usefixtures("without_extras")
def test_help_works_without_the_extras() -> None:
    result = run("--help")
    assert result.returncode == 0, result.stderr
    assert "foxglove" in result.stdout


@pytest.mark.usefixtures("without_extras")
def test_a_recorded_stack_runs_without_the_extras(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    stack, up = start_observed_stack(tmp_path, record=path)  # sim, kinematics, controller, record
    with stack, open_session(up.options) as session:
        while call(session, up.namespace, sim.STATUS, sim.SimStatusRequest()).sim_time_s < 0.5:
            time.sleep(0.05)
        codes = stop_first(stack, ["controller", "kinematics", "sim"])
        status = call(session, up.namespace, RECORDER_STATUS, RecorderStatusRequest())
        codes |= stop_first(stack, ["recorder"])
    assert codes == dict.fromkeys(["controller", "kinematics", "sim", "recorder"], 0)
    assert status.channels.get(TF_TOPIC, 0) > 0, "the recorder's Foxglove channels need no SDK"
    assert path.stat().st_size > 0
