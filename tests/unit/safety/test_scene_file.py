"""A scene file is untrusted input: what it may hold, each refusal one line naming the file and
the fault, a mesh only inside the scene's folder (velkin.schemas.scene); and the JSON Schema in
schemas/json/Scene.json takes what the loader takes."""

from __future__ import annotations

import json
import os
from pathlib import Path

import jsonschema
import pytest

from velkin.schemas import checked_in_schema_text
from velkin.schemas.scene import MAX_SCENE_BYTES, Scene, SceneError, load_scene

TABLE = {"name": "table", "box": [1.2, 0.8, 0.04], "position": [0.5, 0.0, -0.02]}


def written(folder: Path, document: object, name: str = "scene.json") -> Path:
    path = folder / name
    path.write_text(json.dumps(document))
    return path


def test_the_issues_example_loads(tmp_path: Path) -> None:
    (tmp_path / "fixture.stl").write_bytes(b"solid x\nendsolid x\n")
    document = {"obstacles": [
        TABLE,
        {"name": "post", "cylinder": [0.04, 0.6], "position": [0.4, 0.3, 0.3],
         "quaternion": [0, 0, 0.7072, 0.7071]},
        {"name": "ball", "sphere": 0.08, "position": [0.3, -0.3, 0.4]},
        {"name": "fixture", "mesh": "fixture.stl", "scale": [1, 1, 1], "position": [0.6, 0, 0.1]},
    ]}  # fmt: skip
    scene = load_scene(written(tmp_path, document))
    assert [o.shape for o in scene.obstacles] == ["box", "cylinder", "sphere", "mesh"]
    assert sum(v * v for v in scene.obstacles[1].quaternion) == pytest.approx(1.0, abs=1e-15)
    assert scene.obstacles[3].mesh == str((tmp_path / "fixture.stl").resolve())
    schema = json.loads(checked_in_schema_text(Scene))
    jsonschema.validate(document, schema)


@pytest.mark.parametrize(
    ("obstacles", "fault"),
    [
        ([{"name": "t", "position": [0, 0, 0]}], "exactly one of box, cylinder, sphere, mesh"),
        ([{**TABLE, "sphere": 0.1}], "has box, sphere"),
        ([{**TABLE, "box": [1, -1, 1]}], r"Expected `float` > 0.0 - at `\$.obstacles\[0\].box"),
        ([{**TABLE, "box": [1, 1e9, 1]}], "<= 100.0"),
        ([TABLE, TABLE], "unique: table repeated"),
        ([{**TABLE, "quaternion": [0, 0, 0, 0]}], "quaternion .* of length 0, not 1"),
        ([{**TABLE, "quaternion": [0, 0, 0, 2]}], "of length 2, not 1"),
        ([{**TABLE, "colour": "red"}], "unknown field `colour`"),
        ([{**TABLE, "name": "a b"}], "matching regex"),
    ],
)
def test_a_bad_obstacle_is_one_line(tmp_path: Path, obstacles: list[object], fault: str) -> None:
    path = written(tmp_path, {"obstacles": obstacles})
    with pytest.raises(SceneError, match=fault) as error:
        load_scene(path)
    assert str(path) in str(error.value)
    assert "\n" not in str(error.value)


def test_a_mesh_stays_inside_the_scenes_folder(tmp_path: Path) -> None:
    inside = tmp_path / "scene"
    inside.mkdir()
    (tmp_path / "secret.stl").write_bytes(b"solid x\nendsolid x\n")
    os.symlink(tmp_path / "secret.stl", inside / "link.stl")
    for mesh in ("../secret.stl", str(tmp_path / "secret.stl"), "link.stl"):
        path = written(inside, {"obstacles": [{"name": "m", "mesh": mesh, "position": [0, 0, 0]}]})
        with pytest.raises(SceneError, match="outside the scene's folder"):
            load_scene(path)
    path = written(
        inside, {"obstacles": [{"name": "m", "mesh": "none.stl", "position": [0, 0, 0]}]}
    )
    with pytest.raises(SceneError, match="is not a file"):
        load_scene(path)


def test_a_file_too_large_or_unreadable_is_refused(tmp_path: Path) -> None:
    big = tmp_path / "big.json"
    big.write_bytes(b" " * (MAX_SCENE_BYTES + 1))
    with pytest.raises(SceneError, match="larger than"):
        load_scene(big)
    with pytest.raises(SceneError, match="cannot read it"):
        load_scene(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(SceneError, match=r"bad\.json"):
        load_scene(tmp_path / "bad.json")
