"""How far the arm's geometry may have moved since a configuration, and how fast a pair may close:
the bounds that let velkin.robot.collision leave unmeasured a pair that cannot limit a period.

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
        apart = np.linalg.norm(centres[:, None, :] - origins[None, :, :], axis=2)
        reach = np.where(self.prismatic, 1.0, apart + self.radii[:, None] + self.slack_m)
        reach *= self.moves
        if not self.firsts.size:
            return reach, np.zeros((0, reach.shape[1])), np.zeros(0)
        seconds, firsts = reach[self.seconds], reach[self.firsts]
        pair: Array = self.second_alone * seconds + self.first_alone * firsts
        apart = np.linalg.norm(centres[self.seconds] - centres[self.firsts], axis=1)
        gaps: Array = apart - self.radii[self.seconds] - self.radii[self.firsts]
        return reach, pair, gaps


def supports(model: pinocchio.Model) -> Array:
    """(njoints, nv): 1 where a velocity entry moves the joint (its own, its ancestors')."""
    support = np.zeros((model.njoints, model.nv))
    for joint in range(1, model.njoints):
        for carrier in model.supports[joint]:
            if carrier > 0:
                start = model.joints[carrier].idx_v
                support[joint, start : start + model.joints[carrier].nv] = 1.0
    return support
