"""`/scene` (foxglove.SceneUpdate) of a recording: each obstacle of the scene the simulator
published (NS/sim/scene) as an entity in the base link's frame, a cube, sphere or cylinder of its
size at its pose (a mesh obstacle as a model, by its file's URL), so that Foxglove's 3D panel
shows the world the arm was kept clear of. One message per scene published, at its log time,
replacing the one before it.
"""

from __future__ import annotations

from typing import Any

import msgspec

from velkin.recording.foxglove import timestamp
from velkin.schemas.scene import Obstacle, Scene

SCENE_TOPIC = "/scene"
OBSTACLE_COLOUR = {"r": 0.6, "g": 0.6, "b": 0.65, "a": 0.6}
_ENCODER = msgspec.json.Encoder()
DELETE_ALL = 1  # foxglove.SceneEntityDeletion's type: every entity before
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
