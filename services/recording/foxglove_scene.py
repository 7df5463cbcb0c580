"""`/scene` (foxglove.SceneUpdate) of a recording: each obstacle of the scene the simulator
published (NS/sim/scene) as an entity in the base link's frame, a cube, sphere or cylinder of its
size at its pose (a mesh obstacle as a model, by its file's URL), so that Foxglove's 3D panel
shows the world the arm was kept clear of. One message per scene published, at its log time,
replacing the one before it.

`/nearest_pair` (foxglove.SceneUpdate): the nearest pair the controller measured, the segment
between its witness points labelled with the pair and its distance, drawn again when the
references name another pair, or its points or distance have moved by REDRAW_M (an empty update,
deleting it, when they name none): a view's worth, not one a period.
"""

from __future__ import annotations

from typing import Any

import msgspec

from velkin.recording.foxglove import timestamp
from velkin.schemas.controller import NearestPair
from velkin.schemas.scene import Obstacle, Scene

SCENE_TOPIC = "/scene"
NEAREST_PAIR_TOPIC = "/nearest_pair"
NEAREST_COLOUR = {"r": 1.0, "g": 0.55, "b": 0.0, "a": 1.0}
#: How far the nearest pair's points or distance move before a view draws it again (m).
REDRAW_M = 0.001
OBSTACLE_COLOUR = {"r": 0.6, "g": 0.6, "b": 0.65, "a": 0.6}
_ENCODER = msgspec.json.Encoder()
DELETE_ALL = 1  # foxglove.SceneEntityDeletion's type: every entity before
LINE_STRIP = 0  # foxglove.LineType's
_EMPTY = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def scene_update(scene: Scene, base_link: str, stamp_ns: int) -> bytes:
    """The SceneUpdate of every obstacle: every entity before deleted, then these (a changed
    scene replaces the one before it whole)."""
    entities = [_entity(obstacle, base_link, stamp_ns) for obstacle in scene.obstacles]
    deletions = [{"timestamp": timestamp(stamp_ns), "type": DELETE_ALL, "id": ""}]
    return _ENCODER.encode({"deletions": deletions, "entities": entities})


def _entity(obstacle: Obstacle, base_link: str, stamp_ns: int) -> dict[str, Any]:
    entity: dict[str, Any] = {
        "timestamp": timestamp(stamp_ns),
        "frame_id": base_link,
        "id": f"obstacle/{obstacle.name}",
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": True,
        "metadata": [{"key": "name", "value": obstacle.name}],
        **{kind: [] for kind in _EMPTY},
    }
    pose = {
        "position": dict(zip("xyz", obstacle.position, strict=True)),
        "orientation": dict(zip("xyzw", obstacle.quaternion, strict=True)),
    }
    if obstacle.box is not None:
        size = dict(zip("xyz", obstacle.box, strict=True))
        entity["cubes"] = [{"pose": pose, "size": size, "color": OBSTACLE_COLOUR}]
    elif obstacle.sphere is not None:
        size = dict.fromkeys("xyz", 2.0 * obstacle.sphere)
        entity["spheres"] = [{"pose": pose, "size": size, "color": OBSTACLE_COLOUR}]
    elif obstacle.cylinder is not None:
        radius, length = obstacle.cylinder
        size = {"x": 2.0 * radius, "y": 2.0 * radius, "z": length}
        entity["cylinders"] = [{"pose": pose, "size": size, "bottom_scale": 1.0,
                                "top_scale": 1.0, "color": OBSTACLE_COLOUR}]  # fmt: skip
    elif obstacle.mesh is not None:
        entity["models"] = [{
            "pose": pose, "scale": dict(zip("xyz", obstacle.scale, strict=True)),
            "color": OBSTACLE_COLOUR, "override_color": False, "url": f"file://{obstacle.mesh}",
            "media_type": "", "data": "",
        }]  # fmt: skip
    return entity


def redraws(drawn: NearestPair | None, nearest: NearestPair | None) -> bool:
    """Whether a view that drew `drawn` draws `nearest` (the segment every view shows)."""
    if drawn is None or nearest is None:
        return drawn is not nearest
    if drawn.pair != nearest.pair or abs(drawn.distance_m - nearest.distance_m) >= REDRAW_M:
        return True
    ends = (*drawn.first, *drawn.second), (*nearest.first, *nearest.second)
    return max(abs(a - b) for a, b in zip(*ends, strict=True)) >= REDRAW_M


def nearest_label(nearest: NearestPair) -> str:
    """How every view labels the nearest pair's segment: the pair and its distance in mm."""
    return f"{nearest.pair} {nearest.distance_m * 1000.0:.1f} mm"


def nearest_update(nearest: NearestPair | None, base_link: str, stamp_ns: int) -> bytes:
    """The SceneUpdate of the nearest pair's segment (None: every entity before deleted)."""
    deletions = [{"timestamp": timestamp(stamp_ns), "type": DELETE_ALL, "id": ""}]
    if nearest is None:
        return _ENCODER.encode({"deletions": deletions, "entities": []})
    ends = [dict(zip("xyz", point, strict=True)) for point in (nearest.first, nearest.second)]
    middle = {axis: (ends[0][axis] + ends[1][axis]) / 2.0 for axis in "xyz"}
    turn = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    line = {
        "type": LINE_STRIP,
        "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": turn},
        "thickness": 0.004,
        "scale_invariant": False,
        "points": ends,
        "color": NEAREST_COLOUR,
        "colors": [],
        "indices": [],
    }
    text = {
        "pose": {"position": middle, "orientation": turn},
        "billboard": True,
        "font_size": 14,
        "scale_invariant": True,
        "color": NEAREST_COLOUR,
        "text": nearest_label(nearest),
    }
    entity: dict[str, Any] = {
        "timestamp": timestamp(stamp_ns),
        "frame_id": base_link,
        "id": "nearest_pair",
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": True,
        "metadata": [
            {"key": "pair", "value": nearest.pair},
            {"key": "distance_m", "value": repr(nearest.distance_m)},
        ],
        **{kind: [] for kind in _EMPTY},
        "lines": [line],
        "texts": [text],
    }
    return _ENCODER.encode({"deletions": deletions, "entities": [entity]})
