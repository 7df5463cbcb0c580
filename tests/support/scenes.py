"""Scenes for the safety tests: a table placed under an arm's tool at a chosen distance."""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import numpy as np

from velkin.robot.catalog import home_position
from velkin.robot.collision import CollisionModel
from velkin.robot.rigid_body import RigidBody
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
