"""The world around the arm: obstacles, as a scene file (`--scene FILE`) gives them.

A scene file is JSON, `{"obstacles": [...]}`, each obstacle one shape at one pose in the world
frame of the robot's base (metres):
- `box`: its full side lengths [x, y, z];
- `cylinder`: [radius, length], the length along the obstacle's own z;
- `sphere`: its radius;
- `mesh`: a mesh file's path, relative to the scene file and inside its folder, with `scale`;
`position` [x, y, z] and `quaternion` [x, y, z, w] (identity when left out). Names are unique:
they name a collision pair (`collision:panda_hand:table`).

The scene is on the wire too, at NS/sim/scene: its owner (the simulator, in simulation; on a real
arm, whatever perceives the world would answer the same key) publishes it as it starts and
answers it to whoever asks, so that the recorder keeps it and the viewer draws it.

A scene file is untrusted input: at most MAX_SCENE_BYTES, MAX_OBSTACLES obstacles, every size
positive and at most MAX_EXTENT_M, a mesh at most MAX_SCENE_MESH_BYTES and never outside the
scene's folder (before or after symbolic links are followed). Every refusal is one SceneError
line that names the file and what is wrong.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import msgspec

from velkin.process import read_bounded
from velkin.schemas.base import Endpoint, Message, Request, Topic, Vector3

#: The largest scene file read (bytes), the most obstacles, the largest size of one (m).
MAX_SCENE_BYTES = 1 << 20
MAX_OBSTACLES = 256
MAX_EXTENT_M = 100.0
#: How far from 1 a quaternion's length may be (it is then made 1).
QUATERNION_SLACK = 0.01
#: The largest mesh an obstacle may name (bytes).
MAX_SCENE_MESH_BYTES = 64 << 20

Extent = Annotated[float, msgspec.Meta(gt=0.0, le=MAX_EXTENT_M)]
Name = Annotated[str, msgspec.Meta(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.\-]+$")]
SHAPES = ("box", "cylinder", "sphere", "mesh")


class Obstacle(Message, kw_only=True, forbid_unknown_fields=True):
    """One fixed obstacle: exactly one of box, cylinder, sphere and mesh, at a pose."""

    name: Name
    box: Annotated[list[Extent], msgspec.Meta(min_length=3, max_length=3)] | None = None
    cylinder: Annotated[list[Extent], msgspec.Meta(min_length=2, max_length=2)] | None = None
    sphere: Extent | None = None
    mesh: Annotated[str, msgspec.Meta(min_length=1, max_length=4096)] | None = None
    scale: Annotated[list[Extent], msgspec.Meta(min_length=3, max_length=3)] = msgspec.field(
        default_factory=lambda: [1.0, 1.0, 1.0]
    )
    position: Vector3
    quaternion: Annotated[list[float], msgspec.Meta(min_length=4, max_length=4)] = msgspec.field(
        default_factory=lambda: [0.0, 0.0, 0.0, 1.0]
    )

    def __post_init__(self) -> None:
        given = [shape for shape in SHAPES if getattr(self, shape) is not None]
        if len(given) != 1:
            raise ValueError(
                f"obstacle {self.name!r} must have exactly one of {', '.join(SHAPES)}, "
                f"has {', '.join(given) or 'none'}"
            )
        norm = math.sqrt(sum(v * v for v in self.quaternion))
        if not abs(norm - 1.0) <= QUATERNION_SLACK:  # a typo, degrees, or NaN
            raise ValueError(
                f"obstacle {self.name!r}: quaternion [x, y, z, w] of length {norm:.6g}, not 1"
            )
        self.quaternion = [v / norm for v in self.quaternion]

    @property
    def shape(self) -> str:
        """Which of SHAPES it is."""
        return next(shape for shape in SHAPES if getattr(self, shape) is not None)


Obstacles = Annotated[list[Obstacle], msgspec.Meta(max_length=MAX_OBSTACLES)]
UnitQuaternion = Annotated[list[float], msgspec.Meta(min_length=4, max_length=4)]


class Scene(Message, kw_only=True, forbid_unknown_fields=True):
    """The obstacles of a scene file (`--scene FILE`), by unique name; on the wire, also which
    change of the scene it is (`version`, 0 as the simulator started; each joint state names the
    version in force) and the simulation time it took effect at."""

    obstacles: Obstacles = msgspec.field(default_factory=list)
    version: Annotated[int, msgspec.Meta(ge=0)] = 0
    sim_time_s: Annotated[float, msgspec.Meta(ge=0.0)] = 0.0

    def __post_init__(self) -> None:
        names = [obstacle.name for obstacle in self.obstacles]
        repeated = sorted({name for name in names if names.count(name) > 1})
        if repeated:
            raise ValueError(f"obstacle names must be unique: {', '.join(repeated)} repeated")


class SceneRequest(Request, kw_only=True):
    """Ask for the scene in force (its owner: the simulator, in simulation)."""


class ObstacleMove(Message, kw_only=True, forbid_unknown_fields=True):
    """An obstacle put at a new pose (its quaternion as it was when left out)."""

    name: Name
    position: Vector3
    quaternion: UnitQuaternion | None = None


class SceneChange(Request, kw_only=True):
    """Change the scene while the arm runs: every obstacle replaced (`obstacles`), then some
    added, moved or removed by name. It takes effect with the simulator's next state, whose
    `scene` names the new version; the reply is the scene as it will be. An obstacle added this
    way is a box, cylinder or sphere: a mesh comes from a scene file only (a path in a request
    would name any file on the simulator's machine)."""

    obstacles: Obstacles | None = None
    add: Obstacles = msgspec.field(default_factory=list)
    move: Annotated[list[ObstacleMove], msgspec.Meta(max_length=MAX_OBSTACLES)] = msgspec.field(
        default_factory=list
    )
    remove: Annotated[list[Name], msgspec.Meta(max_length=MAX_OBSTACLES)] = msgspec.field(
        default_factory=list
    )


def changed(scene: Scene, change: SceneChange, sim_time_s: float) -> Scene:
    """The scene after `change`, one version on; ValueError, one line, for a change that does
    not fit it (a name not there, one already there, a mesh, too many obstacles)."""
    given = [*(change.obstacles or []), *change.add]
    if [o.name for o in given if o.mesh is not None]:
        raise ValueError("an obstacle added at run time is a box, cylinder or sphere, not a mesh")
    obstacles = {o.name: o for o in (scene.obstacles if change.obstacles is None else [])}
    for obstacle in change.obstacles or []:
        obstacles[obstacle.name] = obstacle
    for obstacle in change.add:
        if obstacle.name in obstacles:
            raise ValueError(f"obstacle {obstacle.name!r} is already in the scene: move it")
        obstacles[obstacle.name] = obstacle
    for move in change.move:
        if move.name not in obstacles:
            raise ValueError(
                f"no obstacle {move.name!r} to move: the scene has {sorted(obstacles)}"
            )
        turn = obstacles[move.name].quaternion if move.quaternion is None else move.quaternion
        obstacles[move.name] = Obstacle(
            **{**msgspec.structs.asdict(obstacles[move.name]), "position": move.position,
               "quaternion": turn}
        )  # fmt: skip
    for name in change.remove:
        if obstacles.pop(name, None) is None:
            raise ValueError(f"no obstacle {name!r} to remove: the scene has {sorted(obstacles)}")
    if len(obstacles) > MAX_OBSTACLES:
        raise ValueError(f"a scene holds at most {MAX_OBSTACLES} obstacles")
    return Scene(
        obstacles=list(obstacles.values()), version=scene.version + 1, sim_time_s=sim_time_s
    )


#: The scene in force: published by its owner when it starts (the recorder, which starts first,
#: keeps it; the viewer draws it), and answered to whoever asks later (empty: no scene).
SCENE = Topic("sim/scene", Scene)
SCENE_NOW = Endpoint("sim/scene", SceneRequest, Scene)
SCENE_CHANGE = Endpoint("sim/scene_change", SceneChange, Scene, actuates=True)
TOPICS = (SCENE,)
ENDPOINTS = (SCENE_NOW, SCENE_CHANGE)


class SceneError(ValueError):
    """A scene file that cannot be used: one line naming the file and the fault."""


def load_scene(path: str | Path) -> Scene:
    """The scene in a file, each mesh made an absolute path inside the file's folder."""
    source = Path(path).expanduser()
    data = read_bounded(source, MAX_SCENE_BYTES, "scene", SceneError)
    try:
        scene = msgspec.json.decode(data, type=Scene)
    except msgspec.DecodeError as error:  # ValidationError is one: its message names the path
        raise SceneError(f"scene {str(source)!r}: {error}") from None
    for obstacle in scene.obstacles:
        if obstacle.mesh is not None:
            obstacle.mesh = str(_mesh_inside(source, obstacle))
    return scene


def _mesh_inside(source: Path, obstacle: Obstacle) -> Path:
    """The obstacle's mesh, resolved, if it is a file inside the scene's folder of a fit size."""
    assert obstacle.mesh is not None
    folder = source.resolve().parent
    given = folder / obstacle.mesh
    resolved = given.resolve()
    where = f"scene {str(source)!r}: obstacle {obstacle.name!r}'s mesh {obstacle.mesh!r}"
    inside = given.absolute().is_relative_to(folder) and resolved.is_relative_to(folder)
    if Path(obstacle.mesh).is_absolute() or not inside:
        raise SceneError(f"{where} is outside the scene's folder {str(folder)!r}")
    if not resolved.is_file():
        raise SceneError(f"{where} is not a file")
    if resolved.stat().st_size > MAX_SCENE_MESH_BYTES:
        raise SceneError(f"{where} is larger than {MAX_SCENE_MESH_BYTES} bytes")
    return resolved
