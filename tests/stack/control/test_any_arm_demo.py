"""`velkin demo --robot panda` end to end, as a user runs it: the arm scenario recorded, viewed
and plotted, and the recording reviewed afterwards without saying which arm it was."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import matplotlib.image
import pytest
from any_arm_figures import assert_meets_the_figures
from foxglove_checks import check_recording
from rerun.chunk import RrdReader

from velkin.recording.mcap_io import run_metadata
from velkin.robot.catalog import load_model
from velkin.stack.launch import velkin_command

ENV = {**os.environ, "CI": "true"}


def velkin(*words: str, timeout_s: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        velkin_command(*words),
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
        env=ENV,
    )


@pytest.mark.slow
def test_the_panda_demo_runs_the_arm_scenario_and_its_recording_reviews_alone(
    tmp_path: Path,
) -> None:
    out = tmp_path / "demo"
    result = velkin("demo", "--robot", "panda", "--output-dir", str(out))
    assert result.returncode == 0, result.stderr[-3000:]
    print(result.stdout[-2500:])
    assert "orientation drift (mrad)" in result.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "arm"
    assert_meets_the_figures(summary["figures"])  # the panda's, for test_any_arm_scenario too
    assert set(summary["exit_codes"].values()) == {0}, summary["exit_codes"]
    model = load_model("panda")
    metadata = run_metadata(out / "run.mcap")
    assert metadata["namespace"] == "panda", "the recording says whose arm it holds"
    assert metadata["urdf_sha256"] == model.urdf_sha256
    assert json.loads(metadata["joints"]) == model.joint_names
    assert json.loads(metadata["robot_flags"]) == ["--robot", "panda"]
    foxglove = check_recording(out / "run.mcap", model)  # the arm in Foxglove, from the file
    print(f"Foxglove channels: {foxglove}")
    assert foxglove["tool_error"] <= 1e-9
    assert foxglove["links"] == len(model.links) - 1, "every link but the root has a transform"
    for path in summary["files"]["plots"]:
        assert matplotlib.image.imread(path).shape[0] >= 286  # a panel at least (110 dpi)
    live = RrdReader(out / "run.rrd").store().summary()
    assert "/transforms/panda_joint7 " in live
    assert "/plots/tool_angular_velocity/actual " in live
    # afterwards, from the recording alone: the arm comes from its metadata, no --robot
    review = tmp_path / "review.rrd"
    converted = velkin("view", "--from", str(out / "run.mcap"), "--save", str(review))
    assert converted.returncode == 0, converted.stderr[-3000:]
    assert "/transforms/panda_joint7 " in RrdReader(review).store().summary()
    plotted = velkin("plot", str(out / "run.mcap"), "--output-dir", str(tmp_path / "plots"))
    assert plotted.returncode == 0, plotted.stderr[-3000:]
    assert len(list((tmp_path / "plots").glob("*.png"))) == len(summary["files"]["plots"])
    # a Panda run under computed torque resims to the bit in tests/stack/safety/
    # test_scene_stack.py and tests/stack/control/test_jerk_stack.py (a demo's: test_resim.py)
