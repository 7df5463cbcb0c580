"""How fast a pair of velkin.robot.collision closes: exactly, its distance's row (distance_rows),
and at most, the bounds that let a pair that cannot limit a period go unmeasured (Reach).

A joint's velocity moves a point at most at the point's distance from the joint's axis (per
rad/s; a prismatic joint's, at 1 per m/s). A geometry's reach from a joint is that bound for all of
its points: the distance from the joint's origin to its bounding sphere's centre, plus the
sphere's radius, plus the slack the geometry may move before the reach is worked out again. A
pair's reach keeps only the joints that move one of its bodies and not the other (a joint that
moves both moves them rigidly together: neither their distance nor its rate changes), each with
the reach of the body it moves. So, from configuration q0 to q, a pair's distance has changed by
at most reach . |q - q0| (a convex distance moves no more than the points do), and at joint
velocity qdot it closes at most at reach . |qdot|.
"""

from __future__ import annotations

import numpy as np
import pinocchio
from numpy.typing import NDArray

Array = NDArray[np.float64]


class Reach:
    """The reach of every geometry and every pair from each velocity entry, at any placements of
    the joints: what does not change (each geometry's bounding sphere in its joint's frame, each
    entry's joint, which entries move which body of a pair) worked out once."""

    def __init__(
        self,
        model: pinocchio.Model,
        geometry: pinocchio.GeometryModel,
        pairs: list[tuple[int, int]],
        pair_support: Array,
        slack_m: float,
    ) -> None:
        count = len(geometry.geometryObjects)
        self.centres, self.radii = np.zeros((count, 3)), np.zeros(count)
        self.joints = np.zeros(count, dtype=int)
        for index, item in enumerate(geometry.geometryObjects):
            shape = item.geometry
            shape.computeLocalAABB()  # a mesh hull's costs more than the rest of a reach
            centre = np.asarray(shape.aabb_center, dtype=np.float64)
            self.centres[index] = item.placement.act(centre)  # in its joint's frame
            self.radii[index], self.joints[index] = float(shape.aabb_radius), int(item.parentJoint)
        self.entry_joint, prismatic = np.zeros(model.nv, dtype=int), np.zeros(model.nv, dtype=bool)
        for joint in range(1, model.njoints):
            start, width = model.joints[joint].idx_v, model.joints[joint].nv
            self.entry_joint[start : start + width] = joint
            prismatic[start : start + width] = (
                model.joints[joint].shortname().startswith("JointModelP")
            )
        self.prismatic, self.slack_m, self.njoints = prismatic, slack_m, model.njoints
        self.moves = supports(model)[self.joints]  # (geometries, nv): 1 where an entry moves it
        self.firsts = np.array([a for a, _ in pairs], dtype=int)
        self.seconds = np.array([b for _, b in pairs], dtype=int)
        self.first_alone, self.second_alone = pair_support < 0, pair_support > 0

    def at(self, data: pinocchio.Data) -> tuple[Array, Array, Array]:
        """(geometries, nv) and (pairs, nv): each geometry's reach from each entry that moves it
        (0 where none does: an obstacle, the base), and each pair's, at the joints' placements
        in `data` (the second body's where an entry moves it alone, the first's where it moves
        the first alone, else 0); and (pairs,) the distance of each pair's bounding spheres, a
        lower bound of its own."""
        placements = [data.oMi[joint] for joint in range(self.njoints)]
        turns = np.array([placement.rotation for placement in placements])[self.joints]
        shifts = np.array([placement.translation for placement in placements])
        centres = np.einsum("gij,gj->gi", turns, self.centres) + shifts[self.joints]
        origins = shifts[self.entry_joint]
        from_origin = np.linalg.norm(centres[:, None, :] - origins[None, :, :], axis=2)
        reach = np.where(self.prismatic, 1.0, from_origin + self.radii[:, None] + self.slack_m)
        reach *= self.moves
        if not self.firsts.size:
            return reach, np.zeros((0, reach.shape[1])), np.zeros(0)
        seconds, firsts = reach[self.seconds], reach[self.firsts]
        pair: Array = self.second_alone * seconds + self.first_alone * firsts
        apart = np.linalg.norm(centres[self.seconds] - centres[self.firsts], axis=1)
        gaps: Array = apart - self.radii[self.seconds] - self.radii[self.firsts]
        return reach, pair, gaps


class Proof:
    """The bounds from the last measurement, and which candidates they prove keep their
    dampers at a joint velocity: [travel; gain travel + closing] = matrix @ [|q - q_m|; |qdot|],
    each geometry's travel within its slack, each candidate's gain times its distance's lower
    bound (its distance at q_m less its travel), less the margin, no slower than its closing."""

    def __init__(self, joints: int, gain_per_s: float, margin_m: float) -> None:
        self.gain_per_s, self.margin_m, self.geometries = gain_per_s, margin_m, 0
        self.matrix, self.limits, self.gaps = np.zeros((0, 2 * joints)), np.zeros(0), np.zeros(0)
        self.measured_at: Array | None = None
        self._candidates, self._steps = np.zeros((0, joints)), np.zeros(2 * joints)

    def reach(self, geometries: Array, candidates: Array) -> None:
        """A broad phase's reaches, (geometries, N) and (candidates, N), in the chain's columns."""
        count, joints = geometries.shape
        self.geometries, self._candidates = count, candidates
        self.matrix = np.block([
            [geometries, np.zeros((count, joints))],
            [self.gain_per_s * candidates, candidates],
        ])  # fmt: skip

    def bound_from(self, q: Array, gaps: Array, slack_left: Array) -> None:
        """Bounds from q on: each candidate's distance there at least `gaps`, each geometry
        free to travel `slack_left` more before the broad phase is due."""
        self.limits = np.concatenate((slack_left, self.gain_per_s * (gaps - self.margin_m)))
        self.measured_at, self.gaps = q, gaps

    def gaps_at(self, q: Array) -> Array:
        """Each candidate's distance's lower bound at q."""
        assert self.measured_at is not None
        lower: Array = self.gaps - self._candidates @ np.abs(q - self.measured_at)
        return lower

    def unproven(self, q: Array, qdot: Array) -> list[int] | None:
        """The candidates (their indices) the bounds cannot prove keep their dampers at qdot;
        None where none is bounded yet, or a geometry may have moved far enough for the broad
        phase to be due."""
        if self.measured_at is None or q.shape != self.measured_at.shape:
            return None
        steps, joints = self._steps, q.size
        np.subtract(q, self.measured_at, out=steps[:joints])
        steps[joints:] = qdot
        np.abs(steps, out=steps)
        kept = self.matrix @ steps <= self.limits
        if kept.all():
            return []
        if not kept[: self.geometries].all():
            return None
        return np.flatnonzero(~kept[self.geometries :]).tolist()


def supports(model: pinocchio.Model) -> Array:
    """(njoints, nv): 1 where a velocity entry moves the joint (its own, its ancestors')."""
    support = np.zeros((model.njoints, model.nv))
    for joint in range(1, model.njoints):
        for carrier in model.supports[joint]:
            if carrier > 0:
                start = model.joints[carrier].idx_v
                support[joint, start : start + model.joints[carrier].nv] = 1.0
    return support


def distance_rows(normals: Array, firsts: Array, jacobian: Array) -> Array:
    """n . v per pair and velocity entry (m, nv), before its bodies' supports: each pair's
    normal n and first point p1 (m, 3 each), and the joints' world Jacobian (the velocity v0 at
    the world's origin and the turn w of each entry). A point p fixed to a body moves at
    v0 + w x p, so n . v = n . v0 + (p x n) . w; the second point p2 = p1 + d n has the same
    p x n, so one row serves both bodies, +1 where the second's joints move it, -1 the first's."""
    (nx, ny, nz), (x, y, z) = normals.T, firsts.T
    both = np.array([nx, ny, nz, y * nz - z * ny, z * nx - x * nz, x * ny - y * nx])  # n, p x n
    rows: Array = both.T @ jacobian  # (np.cross costs three times this, on a few rows)
    return rows
