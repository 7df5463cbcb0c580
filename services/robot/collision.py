"""How near the arm is to itself and to the world, and how fast each pair closes: the rows of the
QP's distance constraints (velkin.robot.clearance), every control period.

The shapes are collision_shapes.py's (the URDF's `<collision>` elements, convex hulls of meshes,
and the scene's obstacles); the pairs collision_pairs.py's. Distances and witness points are
coal's (GJK and EPA), through Pinocchio.

A pair's distance d closes at d_dot = n . (v2 - v1), n the unit normal from the first witness
point to the second and v the witness points' velocities: linear in qdot through the joints'
Jacobians, so that a velocity damper keeps it, d_dot >= -gain (d - margin) with
gain = approach_m_s / (influence - margin), on every pair nearer than `influence` (inside the
margin, the pair parts at no more than RESTORE_M_S).

The broad phase is a margin: the pairs within influence + SLACK_M are found (coal's collision
test with that security margin, for every pair in one call) and only they are measured, until the
joints have moved far enough for a point of the arm to have travelled SLACK_M / 2 (the bound: each
joint's travel times its lever, the farthest any geometry reaches from its axis).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio
from numpy.typing import NDArray

from velkin.robot.collision_pairs import LinkPair
from velkin.robot.collision_shapes import (
    ArmGeometry,
    ObstacleLike,
    obstacle_geometry,
    obstacle_placement,
    world_from_base,
)
from velkin.robot.meshes import PackagePath
from velkin.robot.rigid_body import RigidBody

Array = NDArray[np.float64]
#: How much farther than the influence distance the broad phase looks (m).
SLACK_M = 0.02
#: The defaults: the distance kept, where the damper starts, its approach speed at the influence.
DEFAULT_MARGIN_M = 0.01
DEFAULT_INFLUENCE_M = 0.1
DEFAULT_APPROACH_M_S = 1.0
#: The most a damper asks a pair inside the margin to part at (m/s): a start inside is not a
#: deadlock, the arm may move out, but it is not flung out (at the damper's gain, a start 3.5 cm
#: into a table had parted at 0.5 m/s and thrown the iiwa's wrist into a ball beside it).
RESTORE_M_S = 0.01
#: The prefix of a pair's name where it limits the reference: `collision:panda_hand:table`.
COLLISION = "collision"


@dataclass(frozen=True)
class Clearance:
    """One period's distance constraints, matrix @ qdot >= lower, one row per pair within the
    influence distance, and the nearest pair of all measured."""

    matrix: Array  # (k, N)
    lower: Array  # (k,)
    names: tuple[str, ...]  # `collision:A:B` per row
    distances: Array  # (k,) each row's pair's distance (m; < 0 overlapping)
    nearest: tuple[str, float] | None  # (`A:B`, its distance) of the nearest measured pair


class CollisionModel:
    """The arm's collision geometry on `body`'s chain, the obstacles, the pairs that are checked,
    and each period's Clearance (`clearance(q)`)."""

    def __init__(
        self,
        body: RigidBody,
        obstacles: Sequence[ObstacleLike] = (),
        *,
        margin_m: float = DEFAULT_MARGIN_M,
        influence_m: float = DEFAULT_INFLUENCE_M,
        approach_m_s: float = DEFAULT_APPROACH_M_S,
        self_collision: bool = True,
        disabled: Sequence[LinkPair] = (),
        package_path: PackagePath = None,
        arm: ArmGeometry | None = None,
    ) -> None:
        if not 0.0 <= margin_m < influence_m or approach_m_s <= 0.0:
            raise ValueError("need 0 <= margin < influence distance and an approach speed > 0")
        self.body, self.margin_m, self.influence_m = body, margin_m, influence_m
        self.approach_m_s = approach_m_s
        self.gain_per_s = approach_m_s / (influence_m - margin_m)
        self.arm = arm or ArmGeometry.of(
            body, self_collision=self_collision, disabled=disabled, package_path=package_path
        )
        self.model = self.arm.model
        pairs = self._pairs(obstacles)
        self.pair_names = [f"{self.names[a]}:{self.names[b]}" for a, b in pairs]
        self._limiters = [f"{COLLISION}:{name}" for name in self.pair_names]  # as references say
        self.data = self.model.createData()
        self.geometry_data = pinocchio.GeometryData(self.geometry)
        for request in self.geometry_data.collisionRequests:
            request.security_margin = influence_m + SLACK_M
            request.enable_contact = False
        self._levers = _levers(body, self.model)
        #: per pair, which velocity entries move its second body (+1) and its first (-1): its
        #: distance's rate is n . (v2 - v1), each point's velocity carried by its own joints
        support = _supports(self.model)
        self._pair_support = np.array(
            [support[self._joint(b)] - support[self._joint(a)] for a, b in pairs]
        ).reshape(len(pairs), self.model.nv)
        self._checked_at: Array | None = None
        self._candidates: list[int] = []

    def _pairs(self, obstacles: Sequence[ObstacleLike]) -> list[tuple[int, int]]:
        """The arm's geometry with the obstacles after it (self.geometry), and every pair checked:
        each moving link against each obstacle, then the arm's own."""
        self.geometry = pinocchio.GeometryModel(self.arm.geometry)  # a copy: obstacles join it
        self.links = len(self.geometry.geometryObjects)  # the arm's geometries, then obstacles
        base_placement = world_from_base(self.body)
        for obstacle in obstacles:
            placement = base_placement * obstacle_placement(obstacle)
            shape = obstacle_geometry(obstacle)
            self.geometry.addGeometryObject(
                pinocchio.GeometryObject(obstacle.name, 0, 0, placement, shape)
            )
        self.names = [*self.arm.names, *[obstacle.name for obstacle in obstacles]]
        moving = [g for g in range(self.links) if self._joint(g) > 0]
        pairs = [(g, o) for g in moving for o in range(self.links, len(self.names))]
        pairs += list(self.arm.self_pairs)
        for first, second in pairs:
            self.geometry.addCollisionPair(pinocchio.CollisionPair(first, second))
        return pairs

    def _joint(self, geometry: int) -> int:
        return int(self.geometry.geometryObjects[geometry].parentJoint)

    def fixed_overlaps(self) -> list[str]:
        """The obstacles that overlap a link fixed to the base (`link:obstacle`): contact no
        motion can undo, so no pair checks it (a table through the arm's base column)."""
        fixed = [g for g in range(self.links) if self._joint(g) == 0]
        found = []
        for link in fixed:
            for obstacle in range(self.links, len(self.names)):
                # placements in the world: joint 0's is the world's, and an obstacle's too
                first = self.geometry.geometryObjects[link]
                second = self.geometry.geometryObjects[obstacle]
                distance = coal.distance(
                    first.geometry, _transform(first.placement), second.geometry,
                    _transform(second.placement), coal.DistanceRequest(), coal.DistanceResult(),
                )  # fmt: skip
                if distance <= 0.0:
                    found.append(f"{self.names[link]}:{self.names[obstacle]}")
        return found

    def with_obstacles(self, obstacles: Sequence[ObstacleLike]) -> CollisionModel:
        """The same arm, margins and pairs of its own, among other obstacles (a changed scene:
        the arm's geometry and its sampled pairs are not made again)."""
        return CollisionModel(
            self.body, obstacles, margin_m=self.margin_m, influence_m=self.influence_m,
            approach_m_s=self.approach_m_s, arm=self.arm,
        )  # fmt: skip

    @property
    def pairs(self) -> int:
        """How many pairs are checked."""
        return len(self.pair_names)

    def clearance(self, q: Sequence[float] | Array) -> Clearance:
        """The constraints at configuration q (the chain's joint values)."""
        configuration = self.body.configuration(np.asarray(q, dtype=np.float64))
        model, data, geometry, gdata = self.model, self.data, self.geometry, self.geometry_data
        if self._moved_far(configuration):
            pinocchio.computeCollisions(model, data, geometry, gdata, configuration, False)
            results = gdata.collisionResults
            self._candidates = [k for k in range(len(results)) if results[k].isCollision()]
            self._checked_at = configuration.copy()
        else:
            pinocchio.forwardKinematics(model, data, configuration)
            pinocchio.updateGeometryPlacements(model, data, geometry, gdata)
        if not self._candidates:
            return self._none(None)
        near, nearest = [], None
        for k in self._candidates:
            result = pinocchio.computeDistance(geometry, gdata, k)
            distance = float(result.min_distance)
            if nearest is None or distance < nearest[1]:
                nearest = (self.pair_names[k], distance)
            if distance < self.influence_m:
                near.append((k, distance, result))
        if not near:
            return self._none(nearest)
        pairs = [k for k, _, _ in near]
        gaps = np.array([d for _, d, _ in near])
        normals = np.array([result.normal for _, _, result in near])
        firsts = np.array([result.getNearestPoint1() for _, _, result in near])
        jacobian = pinocchio.computeJointJacobians(model, data)  # world frame, at the placements
        rows = _distance_rows(normals, firsts, jacobian) * self._pair_support[pairs]
        # inside the margin (a start there, an obstacle added on the arm) it is let out gently
        lower = np.minimum(-self.gain_per_s * (gaps - self.margin_m), RESTORE_M_S)
        names = tuple([self._limiters[k] for k in pairs])
        return Clearance(self.body.chain_columns(rows), lower, names, gaps, nearest)

    def _none(self, nearest: tuple[str, float] | None) -> Clearance:
        count = len(self.body.model.joints)
        return Clearance(np.zeros((0, count)), np.zeros(0), (), np.zeros(0), nearest)

    def _moved_far(self, configuration: Array) -> bool:
        """Whether a point of the arm may have moved SLACK_M / 2 since the last broad phase."""
        if self._checked_at is None or configuration.shape != self._checked_at.shape:
            return True
        travel = float(np.abs(configuration - self._checked_at) @ self._levers)
        return travel > SLACK_M / 2


def _distance_rows(normals: Array, firsts: Array, jacobian: Array) -> Array:
    """n . v per pair and velocity entry (m, nv), before its bodies' supports: each pair's
    normal n and first point p1 (m, 3 each), and the joints' world Jacobian (the velocity v0 at
    the world's origin and the turn w of each entry). A point p fixed to a body moves at
    v0 + w x p, so n . v = n . v0 + (p x n) . w; the second point p2 = p1 + d n has the same
    p x n, so one row serves both bodies, +1 where the second's joints move it, -1 the first's."""
    (nx, ny, nz), (x, y, z) = normals.T, firsts.T
    both = np.array([nx, ny, nz, y * nz - z * ny, z * nx - x * nz, x * ny - y * nx])  # n, p x n
    rows: Array = both.T @ jacobian  # (np.cross costs three times this, on a few rows)
    return rows


def _transform(placement: pinocchio.SE3) -> coal.Transform3s:
    return coal.Transform3s(placement.rotation, placement.translation)


def _supports(model: pinocchio.Model) -> Array:
    """(njoints, nv): 1 where a velocity entry moves the joint (its own, its ancestors')."""
    support = np.zeros((model.njoints, model.nv))
    for joint in range(1, model.njoints):
        for carrier in model.supports[joint]:
            if carrier > 0:
                start = model.joints[carrier].idx_v
                support[joint, start : start + model.joints[carrier].nv] = 1.0
    return support


def _levers(body: RigidBody, model: pinocchio.Model) -> Array:
    """Per entry of Pinocchio's configuration: how far a unit of it may move a point of the arm
    (m per rad: the arm's reach, twice the largest distance of any joint from the base, plus a
    metre of geometry; 1 for a prismatic joint's metre)."""
    data = model.createData()
    pinocchio.forwardKinematics(model, data, pinocchio.neutral(model))
    joints = [data.oMi[j].translation for j in range(1, model.njoints)]
    reach = 2.0 * max([float(np.linalg.norm(t)) for t in joints], default=0.0) + 1.0
    levers = np.full(model.nq, reach)
    for joint in body.model.joints:
        if joint.type == "prismatic" and model.existJointName(joint.name):
            levers[model.joints[model.getJointId(joint.name)].idx_q] = 1.0
    return levers
