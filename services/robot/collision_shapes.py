"""The shapes collisions are measured between: the arm's URDF `<collision>` elements on the chain's
model (the joints off the chain locked, as velkin.robot.rigid_body's) with the pairs of its own
links that are checked (ArmGeometry), and a scene's obstacles (velkin.schemas.scene), each as
coal's shape. A mesh is taken as its convex hull, which holds
the mesh, so that a distance is never larger than the mesh's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import coal
import numpy as np
import pinocchio

from velkin.robot.catalog import home_position, loadable_urdf
from velkin.robot.collision_pairs import LinkPair, self_pairs
from velkin.robot.meshes import PackagePath
from velkin.robot.rigid_body import RigidBody, chain_locks, full_model


class ObstacleLike(Protocol):
    """An obstacle as a scene gives it (velkin.schemas.scene.Obstacle)."""

    name: str
    box: list[float] | None
    cylinder: list[float] | None
    sphere: float | None
    mesh: str | None
    scale: list[float]
    position: list[float]
    quaternion: list[float]


def obstacle_geometry(obstacle: ObstacleLike) -> coal.CollisionGeometry:
    """coal's shape of an obstacle (a mesh: its convex hull)."""
    if obstacle.box is not None:
        return coal.Box(*obstacle.box)
    if obstacle.cylinder is not None:
        return coal.Cylinder(*obstacle.cylinder)
    if obstacle.sphere is not None:
        return coal.Sphere(obstacle.sphere)
    assert obstacle.mesh is not None
    try:
        mesh = coal.MeshLoader().load(obstacle.mesh, np.array(obstacle.scale, dtype=np.float64))
    except (RuntimeError, ValueError) as error:
        raise ValueError(f"obstacle {obstacle.name!r}: cannot load its mesh: {error}") from None
    return _convex(mesh)


def _convex(geometry: coal.CollisionGeometry) -> coal.CollisionGeometry:
    """A mesh's convex hull; any other shape as it is."""
    if isinstance(geometry, coal.BVHModelBase) and geometry.num_vertices >= 4:
        geometry.buildConvexHull(True, "Qt")
        return geometry.convex
    return geometry


def obstacle_placement(obstacle: ObstacleLike) -> pinocchio.SE3:
    """The obstacle's pose in the base's frame."""
    x, y, z, w = obstacle.quaternion
    rotation = pinocchio.Quaternion(w, x, y, z).toRotationMatrix()
    return pinocchio.SE3(rotation, np.array(obstacle.position, dtype=np.float64))


def chain_geometry(
    body: RigidBody, package_path: PackagePath
) -> tuple[pinocchio.Model, pinocchio.GeometryModel]:
    """The chain's model (body's, built again) with the URDF's collision geometry on it."""
    text = loadable_urdf(body.model, package_path)
    full = full_model(text, body.model.name)
    try:
        geometry = pinocchio.buildGeomFromUrdfString(full, text, pinocchio.GeometryType.COLLISION)
    except (RuntimeError, ValueError) as error:
        first = str(error).strip().splitlines()[-1] if str(error).strip() else "no reason given"
        raise ValueError(f"cannot load {body.model.name!r}'s collision geometry: {first}") from None
    to_lock, configuration = chain_locks(full, body.model)
    model = full
    if to_lock:
        model, geometry = pinocchio.buildReducedModel(full, geometry, to_lock, configuration)
    for item in geometry.geometryObjects:
        item.geometry = _convex(item.geometry)
    return model, geometry


def world_from_base(body: RigidBody) -> pinocchio.SE3:
    data = body.pin_model.createData()
    pinocchio.framesForwardKinematics(body.pin_model, data, pinocchio.neutral(body.pin_model))
    return data.oMf[body.pin_model.getFrameId(body.model.base_link)].copy()


class UnknownLink(ValueError):
    """A link pair given by name that names no link of the chain with collision geometry."""


@dataclass(frozen=True)
class ArmGeometry:
    """The arm's side of every pair, built once (a changed scene keeps it): the chain's model,
    the arm's collision geometry alone, each geometry's link, the pairs of its own links that
    are checked, and the link pairs it was told to leave out (an SRDF's, --no-collision-pair)."""

    model: pinocchio.Model
    geometry: pinocchio.GeometryModel
    names: tuple[str, ...]  # the link of each geometry, in order
    self_pairs: tuple[tuple[int, int], ...]
    disabled: tuple[LinkPair, ...] = ()

    @classmethod
    def of(
        cls,
        body: RigidBody,
        *,
        self_collision: bool,
        disabled: Sequence[LinkPair],
        package_path: PackagePath,
        named: Sequence[LinkPair] = (),
    ) -> ArmGeometry:
        """The arm's geometry; UnknownLink, before its own pairs are sampled, where a pair of
        `named` (the pairs a user typed) names a link with no geometry on the chain."""
        model, geometry = chain_geometry(body, package_path)
        names = tuple([str(model.frames[g.parentFrame].name) for g in geometry.geometryObjects])
        for pair in named:
            if unknown := [name for name in pair if name not in names]:
                raise UnknownLink(
                    f"{pair[0]}:{pair[1]}: {unknown[0]!r} is not one of the chain's links with "
                    f"collision geometry ({', '.join(dict.fromkeys(names))})"
                )
        if not self_collision:
            return cls(model, geometry, names, ())
        home = body.configuration(np.array(home_position(body.model)))
        pairs = self_pairs(model, geometry, len(names), names, disabled=disabled, home=home)
        known = set(names)  # an SRDF names links beyond the chain's too: those do nothing here
        told = tuple(dict.fromkeys((a, b) for a, b in disabled if a in known and b in known))
        return cls(model, geometry, names, tuple(pairs), told)


def fixed_overlaps(geometry: pinocchio.GeometryModel, links: int, names: list[str]) -> list[str]:
    """`link:obstacle` for each obstacle (the geometries from `links` on) that overlaps a
    geometry fixed to the base: placements in the world, joint 0's being the world's."""
    objects = geometry.geometryObjects
    fixed = [g for g in range(links) if int(objects[g].parentJoint) == 0]
    found = []
    for link in fixed:
        for obstacle in range(links, len(names)):
            first, second = objects[link], objects[obstacle]
            distance = coal.distance(
                first.geometry, _transform(first.placement), second.geometry,
                _transform(second.placement), coal.DistanceRequest(), coal.DistanceResult(),
            )  # fmt: skip
            if distance <= 0.0:
                found.append(f"{names[link]}:{names[obstacle]}")
    return found


def _transform(placement: pinocchio.SE3) -> coal.Transform3s:
    return coal.Transform3s(placement.rotation, placement.translation)
