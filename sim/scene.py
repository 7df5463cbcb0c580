"""A scene's obstacles in the simulator's physics: fixed bodies the arm really hits, and a count of
the steps at which it touches one (SimStatus.contact_steps, by obstacle in `contacts`).

Each obstacle is a pybullet multibody of mass 0 (fixed), at its pose in the base link's frame
(velkin.schemas.scene); a mesh obstacle is pybullet's convex hull of it. The count is the
simulator's own judge of a collision, independent of the controller's (coal's, through
Pinocchio): any contact point between the arm and an obstacle after a physics step counts.
"""

from __future__ import annotations

from collections.abc import Sequence

import pybullet

from velkin.schemas.scene import Obstacle


class SceneBodies:
    """The obstacles of a scene in one pybullet client, beside the arm's body."""

    def __init__(
        self, client: int, arm: int, base_link: str, obstacles: Sequence[Obstacle]
    ) -> None:
        self.client, self.arm = client, arm
        self._base = _base_pose(client, arm, base_link)
        self.bodies: dict[int, str] = {}
        self.replace(obstacles)
        #: physics steps at which the arm touched an obstacle, and per obstacle
        self.contact_steps = 0
        self.contacts: dict[str, int] = {}
        self.last_contact: list[tuple[int, str, float]] = []

    def replace(self, obstacles: Sequence[Obstacle]) -> None:
        """Every obstacle's body removed, and these put in (a scene changed at run time)."""
        for body in self.bodies:
            pybullet.removeBody(body, physicsClientId=self.client)
        self.bodies = {}
        position, orientation = self._base
        for obstacle in obstacles:
            shape = _shape(self.client, obstacle)
            where, turn = pybullet.multiplyTransforms(
                position, orientation, obstacle.position, obstacle.quaternion
            )
            body = pybullet.createMultiBody(
                baseMass=0.0,
                baseCollisionShapeIndex=shape,
                basePosition=where,
                baseOrientation=turn,
                physicsClientId=self.client,
            )
            self.bodies[body] = obstacle.name

    def count_contacts(self) -> None:
        """After a physics step: count it if the arm touches any obstacle (one query for all of
        the arm's contacts: most steps it has none)."""
        points = pybullet.getContactPoints(self.arm, physicsClientId=self.client)
        if not points:
            return
        # pybullet keeps manifold points up to its margin apart: only those at or past 0 touch
        touched = {self.bodies[p[2]] for p in points if p[2] in self.bodies and p[8] <= 0.0}
        if touched:  # the arm's link index, the obstacle, the depth: for a test's message
            self.last_contact = [
                (p[3], self.bodies[p[2]], p[8]) for p in points if p[2] in self.bodies and p[8] <= 0
            ]
        for name in touched:
            self.contacts[name] = self.contacts.get(name, 0) + 1
        self.contact_steps += bool(touched)


def _shape(client: int, obstacle: Obstacle) -> int:
    """pybullet's collision shape of an obstacle."""
    if obstacle.box is not None:
        half = [side / 2.0 for side in obstacle.box]
        return int(
            pybullet.createCollisionShape(
                pybullet.GEOM_BOX, halfExtents=half, physicsClientId=client
            )
        )
    if obstacle.cylinder is not None:
        radius, length = obstacle.cylinder
        return int(
            pybullet.createCollisionShape(
                pybullet.GEOM_CYLINDER, radius=radius, height=length, physicsClientId=client
            )
        )
    if obstacle.sphere is not None:
        return int(
            pybullet.createCollisionShape(
                pybullet.GEOM_SPHERE, radius=obstacle.sphere, physicsClientId=client
            )
        )
    try:
        return int(
            pybullet.createCollisionShape(
                pybullet.GEOM_MESH,
                fileName=obstacle.mesh,
                meshScale=obstacle.scale,
                physicsClientId=client,
            )
        )
    except pybullet.error as error:
        raise ValueError(f"obstacle {obstacle.name!r}: pybullet cannot load its mesh") from error


def _base_pose(client: int, arm: int, base_link: str) -> tuple[Sequence[float], Sequence[float]]:
    """The base link's pose in pybullet's world: the link a joint leads to, or the URDF's root,
    which a fixed base loads at the origin (getBasePositionAndOrientation gives its inertial
    frame, not its link frame)."""
    for joint in range(pybullet.getNumJoints(arm, physicsClientId=client)):
        if pybullet.getJointInfo(arm, joint, physicsClientId=client)[12].decode() == base_link:
            state = pybullet.getLinkState(arm, joint, physicsClientId=client)
            return state[4], state[5]
    return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
