"""The namespace follows the robot: `velkin up --robot panda` runs under panda/ and records
there, and the clients a user then types without --namespace (call, scenario, ps, down) find
that stack; before, every arm's stack and recording lived under rrbot/."""

from __future__ import annotations

import json
import os
from pathlib import Path

from mcap.reader import make_reader
from stacks import background_up, run_velkin

from velkin.recording.mcap_io import run_metadata


def test_up_runs_an_arm_under_its_name_and_clients_without_a_namespace_find_it(
    tmp_path: Path,
) -> None:
    assert "VELKIN_NAMESPACE" not in os.environ, "the test is of the default"
    path = tmp_path / "run.mcap"
    with background_up(tmp_path, "--robot", "panda", "--record", str(path)) as up:
        assert "stack ready under panda/" in up.log()
        connect = ("--connect", up.endpoint)
        robot = run_velkin("call", "sim/robot", *connect)
        assert robot.returncode == 0, robot.stderr
        assert "panda_joint7" in robot.stdout
        part1 = run_velkin("scenario", "part1", "--json", *connect, timeout_s=120)
        assert part1.returncode == 0, part1.stderr[-3000:]
        assert len(json.loads(part1.stdout[part1.stdout.index("{") :])["poses"]) == 3
        listed = run_velkin("ps", *connect)
        assert listed.returncode == 0, listed.stderr
        assert {"sim", "kinematics", "controller", "recorder"} <= {
            line.split()[0] for line in listed.stdout.splitlines()[1:]
        }
        asked_elsewhere = run_velkin("call", "sim/robot", "--namespace", "rrbot", *connect)
        assert asked_elsewhere.returncode == 3, "a namespace given is the one asked"
        assert "a stack runs under panda/" in asked_elsewhere.stderr
        down = run_velkin("down", *connect)
        assert down.returncode == 0, down.stderr
        assert up.process.wait(timeout=30) == 0
    assert run_metadata(path)["namespace"] == "panda", "the recording says whose arm it holds"
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None, "the recorder finished its file"
    topics = {channel.topic for channel in summary.channels.values()}
    assert "/panda/sim/joint_states" in topics
    assert not [topic for topic in topics if topic.startswith("/rrbot/")]
