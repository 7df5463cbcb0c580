"""How near the arm is to itself and to the world, and how fast each pair closes: the rows of the
QP's distance constraints (velkin.robot.clearance), every control period.

The shapes are collision_shapes.py's (URDF `<collision>` elements, meshes' convex hulls, the
obstacles), the pairs collision_pairs.py's, distances and witness points coal's (GJK and EPA).
A pair's distance d closes at d_dot = n . (v2 - v1), n the unit normal from the first witness
point to the second, v the points' velocities: linear in qdot, so that a velocity damper keeps
it, d_dot >= -gain (d - margin), gain = approach_m_s / (influence - margin), on every pair nearer
than `influence` (inside the margin, the pair parts at no more than RESTORE_M_S).

The broad phase: the pairs within influence + SLACK_M (coal's collision test with that security
margin, on the pairs whose bounding spheres are that near) are the only ones measured, until a
geometry may have travelled SLACK_M / 2 (collision_reach.py's bound). A candidate that provably
keeps its damper at the velocity about to be sent (its distance when last measured, less how far
it may have closed since, closes no faster than that velocity can close it) is not measured; a
period measures every candidate only where measuring those it cannot prove does not prove them.
The nearest pair is measured again at least every REMEASURE_PERIODS periods. (coal's distances
depend in their last bits on the pair's earlier calls: another schedule of measurements may
change a run in its last bits.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import coal
import numpy as np
import pinocchio
from numpy.typing import NDArray

from velkin.robot.collision_pairs import LinkPair
from velkin.robot.collision_reach import Proof, Reach, distance_rows, supports
from velkin.robot.collision_shapes import (
    ArmGeometry,
    ObstacleLike,
    fixed_overlaps,
    obstacle_geometry,
    obstacle_placement,
    world_from_base,
)
from velkin.robot.meshes import PackagePath
from velkin.robot.rigid_body import RigidBody

Array = NDArray[np.float64]
#: How much farther than the influence distance the broad phase looks (m).
SLACK_M = 0.02
#: The most periods in a row left unmeasured (0.1 s at 1 kHz: the nearest pair's oldest).
REMEASURE_PERIODS = 100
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


class Nearest(NamedTuple):
    """The nearest pair measured: `A:B`, its distance (m; < 0 overlapping), and its witness
    points on A and on B in the base link's frame (m), what a view draws."""

    pair: str
    distance: float
    first: tuple[float, float, float]
    second: tuple[float, float, float]


@dataclass(frozen=True)
class Clearance:
    """One period's distance constraints, matrix @ qdot >= lower, one row per pair within the
    influence distance, and the nearest pair of all measured."""

    matrix: Array  # (k, N)
    lower: Array  # (k,)
    names: tuple[str, ...]  # `collision:A:B` per row
    distances: Array  # (k,) each row's pair's distance (m; < 0 overlapping)
    nearest: Nearest | None  # the nearest pair measured (its name and distance first)
    measured: bool = True  # False: left unmeasured, every damper kept (nearest: as measured last)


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
        #: per pair, which velocity entries move its second body (+1) and its first (-1): its
        #: distance's rate is n . (v2 - v1), each point's velocity carried by its own joints
        support = supports(self.model)
        self._pair_support = np.array(
            [support[self._joint(b)] - support[self._joint(a)] for a, b in pairs]
        ).reshape(len(pairs), self.model.nv)
        self._reach_of = Reach(self.model, self.geometry, pairs, self._pair_support, SLACK_M / 2)
        self._firsts, self._seconds = self._reach_of.firsts, self._reach_of.seconds
        # the broad phase's configuration (the chain's q), its candidates, each geometry's reach
        self._checked_at: Array | None = None
        self._candidates: list[int] = []
        self._reach = np.zeros((0, len(body.model.joints)))
        # the bounds from the last measurement, and its nearest pair
        self._proof = Proof(len(body.model.joints), self.gain_per_s, self.margin_m)
        self._unmeasured, self._quiet = 0, self._none(None, measured=False)
        self._partial: dict[int, coal.DistanceResult] = {}  # this period's, by candidate

    def _pairs(self, obstacles: Sequence[ObstacleLike]) -> list[tuple[int, int]]:
        """The arm's geometry with the obstacles after it (self.geometry), and every pair checked:
        each moving link against each obstacle, then the arm's own."""
        self.geometry = pinocchio.GeometryModel(self.arm.geometry)  # a copy: obstacles join it
        self.links = len(self.geometry.geometryObjects)  # the arm's geometries, then obstacles
        base_placement = world_from_base(self.body)
        self._base_from_world = base_placement.inverse()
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
        return fixed_overlaps(self.geometry, self.links, self.names)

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

    def clearance(self, q: Sequence[float] | Array, qdot: Array | None = None) -> Clearance:
        """The constraints at configuration q (the chain's joint values); given qdot, the joint
        velocity about to be sent, none where every pair provably keeps its damper at it."""
        q, self._partial = np.array(q, dtype=np.float64), {}
        unproven = None if qdot is None else self._proof.unproven(q, qdot)
        if unproven is not None and qdot is not None:
            due = self._unmeasured >= REMEASURE_PERIODS  # the nearest pair, measured again
            if (not unproven and not due) or self._proven_by(q, qdot, unproven, nearest=due):
                self._unmeasured = 0 if due else self._unmeasured + 1
                return self._quiet
        if self._moved_far(q):
            self._broad_phase(q)
        elif not self._partial:  # else placed, and a few pairs measured, already
            self._place(q)
        return self._measure(q, qdot)

    def _place(self, q: Array) -> None:
        pinocchio.forwardKinematics(self.model, self.data, self.body.configuration(q))
        pinocchio.updateGeometryPlacements(self.model, self.data, self.geometry, self.geometry_data)

    def _proven_by(self, q: Array, qdot: Array, unproven: list[int], *, nearest: bool) -> bool:
        """Whether measuring the candidates the bounds left unproven (their indices) proves every
        damper kept at qdot, the others' distances bounded from the last measurement, all
        bounded from q on: a period that measures a pair or two, not every one. With `nearest`,
        the nearest pair is measured too: pairs in the order of their bounds, until the next
        bound is no nearer than the nearest measured."""
        self._place(q)
        gaps, measured = self._proof.gaps_at(q), dict[int, float]()
        order = [*unproven, *np.argsort(gaps).tolist()] if nearest else unproven
        if nearest and not order:  # no candidate: no pair near
            self._quiet = self._none(None, measured=False)
        for index in order:
            if index in measured:
                continue
            if index not in unproven and min(measured.values(), default=np.inf) <= gaps[index]:
                break  # no pair left that may be nearer than the nearest measured
            result = pinocchio.computeDistance(
                self.geometry, self.geometry_data, self._candidates[index]
            )
            gaps[index] = measured[index] = float(result.min_distance)
            self._partial[index] = result  # for a measurement of every candidate after
            if nearest and gaps[index] <= min(measured.values()):
                self._quiet = self._none(self._nearest_of(index, result), measured=False)
        self._bound_from(q, gaps)
        return self._proof.unproven(q, qdot) == []

    def _broad_phase(self, q: Array) -> None:
        """The candidates at q, and the reach of every geometry and candidate from there: only
        the pairs whose bounding spheres are that near are tested by coal."""
        self._place(q)
        reach, pairs, spheres = self._reach_of.at(self.data)
        tested = np.flatnonzero(spheres < self.influence_m + SLACK_M)
        active = np.zeros((len(self.names), len(self.names)), dtype=bool)
        active[self._firsts[tested], self._seconds[tested]] = True
        active[self._seconds[tested], self._firsts[tested]] = True  # either triangle read
        self.geometry_data.setActiveCollisionPairs(self.geometry, active, True)
        pinocchio.computeCollisions(self.geometry, self.geometry_data, False)
        results = self.geometry_data.collisionResults
        self._candidates = [k for k in tested.tolist() if results[k].isCollision()]
        self._checked_at = q
        self._reach = self.body.chain_columns(reach[: self.links])
        self._proof.reach(self._reach, self.body.chain_columns(pairs[self._candidates]))

    def _measure(self, q: Array, qdot: Array | None) -> Clearance:
        """Every candidate's distance at q (the placements updated), and the rows of those
        within the influence distance unless qdot keeps every damper on the bounds from them."""
        geometry, gdata = self.geometry, self.geometry_data
        done = self._partial
        results = [
            done[i] if i in done else pinocchio.computeDistance(geometry, gdata, k)
            for i, k in enumerate(self._candidates)
        ]
        gaps = np.array([result.min_distance for result in results])
        nearest = None
        if results:
            at = int(np.argmin(gaps))
            nearest = self._nearest_of(at, results[at])
        self._remember(q, gaps, nearest)
        near = np.flatnonzero(gaps < self.influence_m).tolist()
        if not near or (qdot is not None and self._proof.unproven(q, qdot) == []):
            return self._none(nearest)
        pairs = [self._candidates[k] for k in near]
        normals = np.array([results[k].normal for k in near])
        firsts = np.array([results[k].getNearestPoint1() for k in near])
        jacobian = pinocchio.computeJointJacobians(self.model, self.data)  # at the placements
        rows = distance_rows(normals, firsts, jacobian) * self._pair_support[pairs]
        # inside the margin (a start there, an obstacle added on the arm) it is let out gently
        distances = gaps[near]
        lower = np.minimum(-self.gain_per_s * (distances - self.margin_m), RESTORE_M_S)
        names = tuple([self._limiters[k] for k in pairs])
        return Clearance(self.body.chain_columns(rows), lower, names, distances, nearest)

    def _nearest_of(self, index: int, result: coal.DistanceResult) -> Nearest:
        """Candidate `index` as the nearest pair, from its distance's result."""
        to_base = self._base_from_world
        first = to_base.act(np.asarray(result.getNearestPoint1()))
        second = to_base.act(np.asarray(result.getNearestPoint2()))
        pair = self.pair_names[self._candidates[index]]
        return Nearest(
            pair, float(result.min_distance), tuple(first.tolist()), tuple(second.tolist())
        )

    def _remember(self, q: Array, gaps: Array, nearest: Nearest | None) -> None:
        """A measurement of every candidate at q: the bounds from it, and its nearest pair."""
        self._bound_from(q, gaps)
        self._unmeasured, self._quiet = 0, self._none(nearest, measured=False)

    def _bound_from(self, q: Array, gaps: Array) -> None:
        """The bounds' limits from q on, each candidate's distance there at least `gaps`."""
        assert self._checked_at is not None  # a broad phase came first
        self._proof.bound_from(q, gaps, SLACK_M / 2 - self._reach @ np.abs(q - self._checked_at))

    def _none(self, nearest: Nearest | None, *, measured: bool = True) -> Clearance:
        count = len(self.body.model.joints)
        return Clearance(np.zeros((0, count)), np.zeros(0), (), np.zeros(0), nearest, measured)

    def _moved_far(self, q: Array) -> bool:
        """Whether a geometry may have moved SLACK_M / 2 since the last broad phase."""
        if self._checked_at is None or q.shape != self._checked_at.shape:
            return True
        travel = self._reach @ np.abs(q - self._checked_at)
        return float(np.max(travel, initial=0.0)) > SLACK_M / 2
