"""A URDF's mesh paths stay inside their folders: a path out of its package (`..`, an absolute
path, a link, a package found by name anywhere above) is refused at load in one line, before
pybullet or Rerun read it, unless the user allows the folder; a mesh's size is bounded. The test's
sentinel file outside the URDF's folder never turns up in what a reader writes."""

from __future__ import annotations

import os
from pathlib import Path

import pybullet_data
import pytest
from hostile_urdfs import (
    PATHS,
    SENTINEL_NAME,
    SENTINEL_STL,
    Case,
    arm,
    error_lines,
    link,
    refusal,
    run_one,
    write_arm_folder,
)
from rrd import empty_recording, rrd_holds

from velkin.robot.catalog import loadable_urdf
from velkin.robot.meshes import MAX_MESH_BYTES, mesh_filenames
from velkin.robot.selection import RobotChoice


@pytest.fixture
def sentinel(tmp_path: Path) -> Path:
    """tmp/outside/sentinel.stl: a valid mesh with unique bytes, outside every URDF's folder."""
    path = tmp_path / "outside" / "sentinel.stl"
    path.parent.mkdir()
    path.write_text(SENTINEL_STL)
    return path


def write_case(case: Case, folder: Path, sentinel: Path) -> Path:
    """The case's URDF at folder/arm.urdf beside its meshes (and its link to the sentinel)."""
    write_arm_folder(folder)
    if case.link is not None:
        (folder / case.link).symlink_to(sentinel)
    path = folder / "arm.urdf"
    path.write_text(case.text(sentinel), encoding="utf-8")
    return path


@pytest.mark.parametrize("case", PATHS, ids=[c.label for c in PATHS])
def test_a_mesh_path_out_of_its_folder_is_refused_at_load(
    case: Case, tmp_path: Path, sentinel: Path
) -> None:
    path = write_case(case, tmp_path / "urdf", sentinel)
    line = refusal(RobotChoice(robot=str(path)))
    assert SENTINEL_NAME not in line


def test_a_package_named_like_a_folder_above_is_not_searched_for_anywhere(
    tmp_path: Path, sentinel: Path
) -> None:
    """package://outside/sentinel.stl once resolved by trying every folder above the URDF."""
    path = write_case(
        Case("", lambda _s: arm(links={"l2": link("l2", mesh="package://outside/sentinel.stl")})),
        tmp_path / "deep" / "urdf",
        sentinel,
    )
    refusal(RobotChoice(robot=str(path)))


def test_an_allowed_folder_may_be_read(tmp_path: Path, sentinel: Path) -> None:
    case = next(c for c in PATHS if c.label == "absolute path")
    path = write_case(case, tmp_path / "urdf", sentinel)
    choice = RobotChoice(robot=str(path), allow_mesh_paths=(str(sentinel.parent),))
    assert choice.model().joint_names == ["j1", "j2", "j3"]
    assert choice.as_args()[-2:] == ["--allow-mesh-path", str(sentinel.parent)]


def test_a_mesh_too_large_is_refused(tmp_path: Path) -> None:
    folder = write_arm_folder(tmp_path / "urdf")
    with (folder / "meshes" / "huge.stl").open("wb") as file:
        file.truncate(MAX_MESH_BYTES + 1)  # sparse: no disk used
    path = folder / "arm.urdf"
    path.write_text(arm(links={"l1": link("l1", mesh="meshes/huge.stl")}))
    assert "larger than" in refusal(RobotChoice(robot=str(path)))


def test_the_viewer_and_the_simulator_refuse_it_and_never_embed_the_sentinel(
    tmp_path: Path, sentinel: Path
) -> None:
    case = next(c for c in PATHS if c.label == "absolute path")
    path = write_case(case, tmp_path / "urdf", sentinel)
    rrd = tmp_path / "view.rrd"
    recording = empty_recording(tmp_path / "empty.mcap")
    view = run_one("view", "--from", str(recording), "--save", str(rrd), "--robot", str(path))
    assert not (rrd.exists() and rrd_holds(rrd, SENTINEL_NAME.encode()))
    assert view.returncode == 2, view.stderr[-2000:]
    assert len(error_lines(view.stderr)) == 1, view.stderr[-2000:]
    sim = run_one("sim", "--robot", str(path), "--namespace", "mesh_paths", timeout_s=20)
    assert sim.returncode == 2, sim.stderr[-2000:]
    assert len(error_lines(sim.stderr)) == 1, sim.stderr[-2000:]
    assert SENTINEL_NAME not in sim.stderr + view.stderr


def test_an_allowed_mesh_is_what_the_viewer_embeds(tmp_path: Path, sentinel: Path) -> None:
    """The check of the test above can fail: with the folder allowed, the sentinel is in it."""
    case = next(c for c in PATHS if c.label == "absolute path")
    path = write_case(case, tmp_path / "urdf", sentinel)
    rrd = tmp_path / "view.rrd"
    recording = empty_recording(tmp_path / "empty.mcap")
    allow = ("--allow-mesh-path", str(sentinel.parent))
    view = run_one(
        "view", "--from", str(recording), "--save", str(rrd), "--robot", str(path), *allow
    )
    assert view.returncode == 0, view.stderr[-2000:]
    assert rrd_holds(rrd, SENTINEL_NAME.encode())


@pytest.mark.parametrize("name", ["panda", "iiwa", "xarm6"])
def test_the_shipped_arms_meshes_resolve_inside_pybullet_data(name: str) -> None:
    data = Path(pybullet_data.getDataPath()).resolve()
    meshes = mesh_filenames(loadable_urdf(RobotChoice(robot=name).model()))
    assert meshes
    assert all(Path(m).is_relative_to(data) and os.path.isfile(m) for m in meshes)
