"""pybullet's model of the URDF: the simulator's client (PybulletClient, sim/physics.py) and
pybullet's own dynamics (PybulletDynamics), the independent check of the controller's
(velkin.robot.rigid_body, Pinocchio's).

The same URDF as the simulator's, in a pybullet DIRECT client of its own, asked for inverse
dynamics instead of hand-coded equations. pybullet models every movable joint of the URDF; the
chain's are the configuration, the locked ones (velkin.robot.chain) sit at their lock positions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pybullet
from numpy.typing import NDArray

from velkin.process import Closable
from velkin.robot.model import GRAVITY_M_S2, RobotModel, load_robot
from velkin.robot.selection import loadable_urdf_file

Array = NDArray[np.float64]


class PybulletClient(Closable):
    """A pybullet DIRECT client with the model's URDF loaded (meshes at absolute paths, so that
    package:// ones load too); closing twice is safe.

    joint_indices: pybullet's index of each chain joint; dof_indices: every movable joint's, in
    pybullet's order (its inverse dynamics and mass matrix take one entry per such joint);
    chain_dofs: where the chain's joints are among those; locked_indices/positions: the rest.
    """

    def __init__(self, model: RobotModel | None = None, package_path: str | None = None) -> None:
        self.model = model or load_robot()
        path = loadable_urdf_file(self.model, package_path)  # meshes checked before pybullet
        self.client: int | None = pybullet.connect(pybullet.DIRECT)
        try:
            self.body = pybullet.loadURDF(
                str(path),
                useFixedBase=True,
                flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=self.client,
            )
        except pybullet.error as error:  # its own parser refuses what velkin's took
            self.close()
            raise ValueError(f"pybullet cannot load {self.model.name!r}'s URDF: {error}") from None
        infos = [
            pybullet.getJointInfo(self.body, i, physicsClientId=self.client)
            for i in range(pybullet.getNumJoints(self.body, physicsClientId=self.client))
        ]
        by_name = {info[1].decode(): info[0] for info in infos}
        self.joint_indices = [by_name[name] for name in self.model.joint_names]
        self.dof_indices = [info[0] for info in infos if info[2] != pybullet.JOINT_FIXED]
        self.chain_dofs = [self.dof_indices.index(i) for i in self.joint_indices]
        locked = self.model.locked_positions
        self.locked_indices = [by_name[name] for name in locked if name in by_name]
        self.locked_positions = [locked[name] for name in locked if name in by_name]
        self._full = np.zeros(len(self.dof_indices))
        for index, position in zip(self.locked_indices, self.locked_positions, strict=True):
            self._full[self.dof_indices.index(index)] = position
        #: every movable joint is on the chain, in order (rrbot): values pass through as they are
        self.chain_only = self.chain_dofs == list(range(len(self.dof_indices)))
        pybullet.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=self.client)

    def full(self, chain_values: Sequence[float], *, locked: bool = True) -> list[float]:
        """One value per pybullet movable joint: the chain's where they are, the locked joints'
        positions (or 0, for velocities and accelerations)."""
        if self.chain_only:  # every period: no numpy round trip for what needs no mapping
            return list(chain_values)
        values = self._full.copy() if locked else np.zeros(len(self.dof_indices))
        values[self.chain_dofs] = chain_values
        return values.tolist()

    def inverse_dynamics(
        self, q: Sequence[float], qdot: Sequence[float], qddot: Sequence[float]
    ) -> tuple[float, ...]:
        """Joint efforts that produce the acceleration qddot at (q, qdot)."""
        efforts = pybullet.calculateInverseDynamics(
            self.body,
            self.full(q),
            self.full(qdot, locked=False),
            self.full(qddot, locked=False),
            physicsClientId=self.client,
        )
        return tuple(efforts) if self.chain_only else tuple(efforts[i] for i in self.chain_dofs)

    def gravity(self, q: Sequence[float]) -> tuple[float, ...]:
        """The efforts that hold the arm still at q."""
        zero = [0.0] * len(self.joint_indices)
        return self.inverse_dynamics(q, zero, zero)

    def close(self) -> None:
        if self.client is not None:
            pybullet.disconnect(physicsClientId=self.client)
            self.client = None


class PybulletDynamics(PybulletClient):
    """pybullet's inverse dynamics of the URDF: M(q) qddot + C(q, qdot) qdot + g(q) (joint
    damping apart), over the chain's joints, the locked ones held still. The controller uses
    Pinocchio's (velkin.robot.rigid_body: 5 to 10 times faster a call); this is what the tests
    check it against."""

    def mass_matrix(self, q: Sequence[float]) -> Array:
        """M(q) of the chain's joints."""
        matrix = pybullet.calculateMassMatrix(self.body, self.full(q), physicsClientId=self.client)
        return np.asarray(matrix, dtype=np.float64)[np.ix_(self.chain_dofs, self.chain_dofs)]
