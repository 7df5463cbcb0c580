"""A scene's obstacles in the Rerun view: each a solid shape at its pose in the base link's frame,
under `world/scene/<name>`, labelled with its name (what `collision:<link>:<name>` names), from
the simulation time its scene took effect at; and the nearest pair the controller measured, the
segment between its witness points (`world/nearest_pair`, labelled with the pair and its
distance), as the references say it.

A mesh obstacle is drawn from its file where this process may read it (the viewer runs beside the
simulator, and the scene file's checks kept the mesh inside its folder), else as nothing: the
shapes are logged from the scene the simulator published (NS/sim/scene).
"""

from __future__ import annotations

from pathlib import Path

import rerun as rr

from velkin.recording.foxglove_scene import nearest_label, redraws
from velkin.schemas.controller import ControllerReference, NearestPair
from velkin.schemas.scene import Obstacle, Scene

#: The obstacles' colour: a translucent grey, so that the arm shows through them.
OBSTACLE_RGBA = (150, 150, 160, 140)
SCENE_ENTITY = "world/scene"
NEAREST_ENTITY = "world/nearest_pair"
#: The nearest pair's segment: orange, as the limiters' warnings are.
NEAREST_RGBA = (255, 140, 0, 255)


class SceneView:
    """The scenes of a run on the timeline, each from the simulation time it took effect at: an
    obstacle drawn anew where it moved, cleared where it went."""

    def __init__(self, recording: rr.RecordingStream, base_link: str) -> None:
        self.recording, self.base_link = recording, base_link
        self.drawn: set[str] = set()

    def log(self, scene: Scene) -> None:
        recording = self.recording
        recording.set_time("sim_time", duration=scene.sim_time_s)
        names = {obstacle.name for obstacle in scene.obstacles}
        for gone in sorted(self.drawn - names):
            recording.log(f"{SCENE_ENTITY}/{gone}", rr.Clear(recursive=True))
        for obstacle in scene.obstacles:
            entity = f"{SCENE_ENTITY}/{obstacle.name}"
            recording.log(entity, rr.CoordinateFrame(self.base_link), static=True)
            for drawing in _shape(obstacle):
                recording.log(entity, drawing)
        self.drawn = names


class NearestPairView:
    """The nearest pair's segment, drawn again when a reference's has moved (redraws), cleared
    when one says none (no pair near)."""

    def __init__(self, recording: rr.RecordingStream, base_link: str) -> None:
        self.recording, self.base_link = recording, base_link
        self.drawn: NearestPair | None = None
        self._framed = False

    def log(self, references: list[ControllerReference]) -> None:
        """The nearest pair of each of these references that is to be drawn again, at its
        simulation time."""
        for reference in references:
            nearest = reference.nearest
            if not redraws(self.drawn, nearest):
                continue
            self.recording.set_time("sim_time", duration=reference.sim_time_s)
            if nearest is None:
                self.recording.log(NEAREST_ENTITY, rr.Clear(recursive=False))
            else:
                if not self._framed:
                    frame = rr.CoordinateFrame(self.base_link)
                    self.recording.log(NEAREST_ENTITY, frame, static=True)
                    self._framed = True
                label = nearest_label(nearest)
                strip = rr.LineStrips3D([[nearest.first, nearest.second]], radii=0.003,
                                        colors=[NEAREST_RGBA], labels=[label])  # fmt: skip
                self.recording.log(NEAREST_ENTITY, strip)
            self.drawn = nearest


def _shape(obstacle: Obstacle) -> list[rr.AsComponents]:
    """What draws the obstacle (nothing for a mesh this process cannot read)."""
    centre, turn = [obstacle.position], [rr.Quaternion(xyzw=obstacle.quaternion)]
    colours, labels = [OBSTACLE_RGBA], [obstacle.name]
    if obstacle.box is not None:
        half = [side / 2.0 for side in obstacle.box]
        return [rr.Boxes3D(half_sizes=[half], centers=centre, quaternions=turn,
                           colors=colours, labels=labels, fill_mode="solid")]  # fmt: skip
    if obstacle.cylinder is not None:
        radius, length = obstacle.cylinder
        return [rr.Cylinders3D(lengths=[length], radii=[radius], centers=centre, quaternions=turn,
                               colors=colours, labels=labels, fill_mode="solid")]  # fmt: skip
    if obstacle.sphere is not None:
        radii = [[obstacle.sphere] * 3]
        return [rr.Ellipsoids3D(half_sizes=radii, centers=centre, colors=colours, labels=labels,
                                fill_mode="solid")]  # fmt: skip
    if obstacle.mesh is None or not Path(obstacle.mesh).is_file():
        return []
    pose = rr.Transform3D(
        translation=obstacle.position,
        quaternion=rr.Quaternion(xyzw=obstacle.quaternion),
        scale=obstacle.scale,
    )
    return [pose, rr.Asset3D(path=obstacle.mesh)]
