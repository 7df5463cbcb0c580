"""Scenes for the safety tests: a table placed under an arm's tool at a chosen distance, the real
controller core and physics with a scene in one process, and pybullet's distances between links."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import msgspec
import numpy as np
import pybullet

from velkin.controller.profiles import choose_profile
from velkin.robot.catalog import home_position
from velkin.robot.collision import CollisionModel
from velkin.robot.rigid_body import RigidBody
from velkin.robot.selection import RobotChoice
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.schemas.scene import Obstacle, Scene


def table_document(body: RigidBody, gap_m: float) -> dict[str, object]:
    """A scene of one table (0.5 x 0.6 x 0.04 m) under the tool at home, its top `gap_m` below
    the arm's nearest point to it (as coal measures it: the arm's, not the tool frame's)."""
    q = np.array(home_position(body.model))
    tool = body.tool_pose(q)[:3, 3]
    top = float(tool[2]) - gap_m
    for _ in range(6):
        document: dict[str, object] = {"obstacles": [{
            "name": "table", "box": [0.5, 0.6, 0.04],
            "position": [float(tool[0]) + 0.1, float(tool[1]), top - 0.02]}]}  # fmt: skip
        obstacles = msgspec.convert(document, type=Scene).obstacles
        nearest = CollisionModel(body, obstacles, self_collision=False).clearance(q).nearest
        top += (nearest[1] if nearest else 1.0) - gap_m
    return document


def table_at(body: RigidBody, gap_m: float) -> list[Obstacle]:
    """table_document's obstacles."""
    return msgspec.convert(table_document(body, gap_m), type=Scene).obstacles


def written_scene(path: Path, document: dict[str, object]) -> Path:
    path.write_text(json.dumps(document))
    return path


@contextmanager
def guarded(robot: str, obstacles: list[Obstacle]) -> Iterator[tuple[Loop, RigidBody]]:
    model = RobotChoice(robot).model()
    with control_loop(choose_profile("auto", model), model=model) as loop:
        loop.simulator.physics.add_scene(obstacles)
        loop.core.collisions = CollisionModel(loop.core.dynamics, obstacles)
        yield loop, loop.core.dynamics


def pybullet_self_distance(loop: Loop, pairs: list[str]) -> float:
    """pybullet's nearest distance between the links of the pairs the controller checks."""
    physics = loop.simulator.physics
    client, arm = physics.client, physics.body
    links = {
        pybullet.getJointInfo(arm, j, physicsClientId=client)[12].decode(): j
        for j in range(pybullet.getNumJoints(arm, physicsClientId=client))
    }
    nearest = np.inf
    for pair in pairs:
        first, second = pair.split(":")
        points = pybullet.getClosestPoints(
            arm, arm, 0.05, linkIndexA=links.get(first, -1), linkIndexB=links.get(second, -1),
            physicsClientId=client,
        )  # fmt: skip
        nearest = min([nearest, *[p[8] for p in points]])
    return nearest
