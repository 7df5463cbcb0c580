"""`velkin demo` end to end, as a user runs it: every file it promises, and a live Rerun view.
(The run is conftest's `demo_run`, which tests/stack/control/test_resim.py re-runs.)"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import matplotlib.image
import pytest
from mcap.reader import make_reader
from rerun.chunk import RrdReader

from velkin.recording.mcap_io import load_run
from velkin.scenarios.task3_figures import ScenarioConfig, task3_figures


@pytest.mark.slow
def test_the_demo_runs_task3_and_leaves_every_file_it_promises(
    demo_run: tuple[Path, subprocess.CompletedProcess[str]],
) -> None:
    out, result = demo_run
    assert result.returncode == 0, result.stderr[-3000:]
    assert "vy RMS error (mm/s)" in result.stdout
    assert f"rerun {out / 'run.rrd'}" in result.stdout
    # each closing hint starts with a command the shell finds where the demo ran (after `make
    # demo` .venv/bin is not on PATH: the bare `rerun` and `velkin` were not found)
    hints = [line for line in result.stdout.splitlines() if line.startswith(("open the", "replay"))]
    assert len(hints) == 2, result.stdout[-2000:]
    for hint in hints:
        typed = hint.partition(":")[2].split()[0]
        assert shutil.which(typed) or Path(typed).is_file(), hint
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["files"]) == {"recording", "rerun", "plots", "summary", "logs"}
    assert summary["figures"]["rms_error_y_mm_s"] <= 1.0
    assert summary["figures"]["came_to_rest"]
    # The rate is the simulator's periods over the run's wall time (in lockstep, as fast as the
    # machine allows); the run saw a joint state a period, and one more at its reset, give or
    # take the few periods before the reset and after the last state it took
    periods = summary["control_rate_hz"] * summary["run_wall_s"]
    assert periods == pytest.approx(summary["figures"]["states"] - 1, rel=0.05)
    assert set(summary["exit_codes"].values()) == {0}, summary["exit_codes"]
    counts = summary["messages_per_channel"]
    assert counts["/rrbot/sim/joint_states"] > 4000
    assert counts["/rrbot/controller/reference"] > 4000
    assert counts["/rrbot/controller/tool"] == counts["/rrbot/controller/reference"]
    with (out / "run.mcap").open("rb") as stream:
        assert make_reader(stream).get_summary() is not None
    # the recording alone says what the live status said at the end (velkin resim's figures)
    run = load_run(out / "run.mcap")
    recorded = task3_figures(run.states, run.references, config=ScenarioConfig(), profile="")
    live = summary["figures"]
    assert live["reported_singular"], "Task 3 ends at the singularity limiter"
    assert recorded.reported_singular == live["reported_singular"]
    assert recorded.final_limiters == live["final_limiters"]
    for name in ("joint_velocities", "tool_velocity", "tracking_error", "efforts", "limiters"):
        assert matplotlib.image.imread(out / f"{name}.png").shape[0] > 400
    # the live viewer's file: every joint state it saw, with the arm and the plots
    store = RrdReader(out / "run.rrd").store().summary()
    rows = sum(
        int(line.split("rows=")[1].split()[0])
        for line in store.splitlines()
        if line.startswith("/plots/joint_velocity/actual ") and "static=False" in line
    )
    assert rows == counts["/rrbot/sim/joint_states"]
    for entity in (
        "/transforms/joint2 ",
        "/world/tool_path ",
        "/services ",
        "/plots/tool_velocity/reference ",
    ):
        assert any(line.startswith(entity) for line in store.splitlines()), entity
