"""Reproducible runs, end to end: `velkin resim` of a `velkin demo` recording re-runs it in a
fresh lockstep stack (real processes, as the demo's) that publishes the same joint states, drive
commands and references (wall-clock stamps apart), a largest difference of 0; and under another
profile it prints both runs' figures side by side and leaves an overlay plot."""

from __future__ import annotations

import subprocess
from pathlib import Path

import matplotlib.image
import pytest

from velkin.recording.compare import compare_recordings
from velkin.recording.mcap_io import load_run, run_metadata
from velkin.stack.launch import velkin_command

DemoRun = tuple[Path, subprocess.CompletedProcess[str]]
STREAMS = {"sim/joint_states", "sim/drive", "controller/reference"}


def _resim(*arguments: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        velkin_command("resim", *arguments),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


@pytest.mark.slow
def test_resim_of_a_demo_recording_differs_by_nothing(demo_run: DemoRun, tmp_path: Path) -> None:
    out, ran = demo_run
    assert ran.returncode == 0, ran.stderr[-2000:]
    recorded = out / "run.mcap"
    result = _resim(str(recorded), "--output-dir", str(tmp_path))
    assert result.returncode == 0, result.stderr[-3000:]
    assert "largest difference: 0; identical" in result.stdout
    assert "controller/end_effector_velocity" in result.stdout  # the command, given again
    differences = compare_recordings(recorded, tmp_path / "run.mcap")  # read here anew
    assert {d.stream for d in differences} == STREAMS
    for difference in differences:
        assert difference.messages_a > 4000, difference
        assert difference.identical, difference
        assert difference.largest == 0.0, difference
        assert difference.missing <= 2, "a sample or two a recorder lost, at most"
    calls = load_run(tmp_path / "run.mcap").calls
    assert any(c.query == "run" for c in calls), "driven by sim/run, not by the wall clock"


@pytest.mark.slow
def test_resim_under_the_original_profile_shows_both_runs_side_by_side(
    demo_run: DemoRun, tmp_path: Path
) -> None:
    recorded = demo_run[0] / "run.mcap"
    result = _resim(str(recorded), "--profile", "original", "--output-dir", str(tmp_path))
    assert result.returncode == 0, result.stderr[-3000:]
    assert run_metadata(tmp_path / "run.mcap")["profile"] == "original"
    lines = result.stdout.splitlines()
    header = next(line for line in lines if "A (recorded)" in line)
    assert "B (re-run)" in header
    profile = next(line for line in lines if line.startswith("profile "))
    assert profile.split()[1:] == ["velkin", "original"]
    rms = next(line for line in lines if line.startswith("vy RMS error (mm/s)"))
    velkin_rms, original_rms = (float(v) for v in rms.split()[-2:])
    assert velkin_rms < 1.0 < original_rms  # the original's error, on the same inputs
    # the original sends raw efforts, not drive commands: streams of one run, not lost samples
    assert any(line.startswith("sim/drive: published by the recording only") for line in lines)
    assert any(line.startswith("sim/effort: published by the re-run only") for line in lines)
    assert not any(line.endswith("samples its recorder lost") for line in lines)
    assert any(line.endswith("the re-run's controller is another one (its own rate and streams)")
               for line in lines)  # fmt: skip
    image = matplotlib.image.imread(tmp_path / "overlay.png")
    assert image.shape[0] > 1000  # a panel per joint and per tool axis
