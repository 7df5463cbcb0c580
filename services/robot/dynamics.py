"""The dynamics model of the URDF, from pybullet: what the controller's feed-forward uses.

The same URDF as the simulator's, in a pybullet DIRECT client of its own, asked for inverse
dynamics instead of hand-coded equations.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pybullet
from numpy.typing import NDArray

from velkin.process import Closable
from velkin.robot.model import RobotModel, load_robot, urdf_path

Array = NDArray[np.float64]
GRAVITY_M_S2 = 9.81


class PybulletClient(Closable):
    """A pybullet DIRECT client with the URDF loaded; closing twice is safe."""

    def __init__(self, model: RobotModel | None = None, path: Path | None = None) -> None:
        self.model = model or load_robot(path)
        self.client: int | None = pybullet.connect(pybullet.DIRECT)
        self.body = pybullet.loadURDF(
            str(path or urdf_path()),
            useFixedBase=True,
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=self.client,
        )
        by_name = {
            pybullet.getJointInfo(self.body, i, physicsClientId=self.client)[1].decode(): i
            for i in range(pybullet.getNumJoints(self.body, physicsClientId=self.client))
        }
        self.joint_indices = [by_name[name] for name in self.model.joint_names]
        pybullet.setGravity(0.0, 0.0, -GRAVITY_M_S2, physicsClientId=self.client)

    def close(self) -> None:
        if self.client is not None:
            pybullet.disconnect(physicsClientId=self.client)
            self.client = None


class Dynamics(PybulletClient):
    """Inverse dynamics of the URDF: M(q) qddot + C(q, qdot) qdot + g(q) (joint damping apart)."""

    def inverse_dynamics(
        self, q: Sequence[float], qdot: Sequence[float], qddot: Sequence[float]
    ) -> tuple[float, ...]:
        """Joint efforts that produce the acceleration qddot at (q, qdot)."""
        return tuple(
            pybullet.calculateInverseDynamics(
                self.body, list(q), list(qdot), list(qddot), physicsClientId=self.client
            )
        )

    def gravity(self, q: Sequence[float]) -> tuple[float, ...]:
        """The efforts that hold the arm still at q."""
        zero = [0.0] * len(self.joint_indices)
        return self.inverse_dynamics(q, zero, zero)

    def mass_matrix(self, q: Sequence[float]) -> Array:
        """M(q)."""
        matrix = pybullet.calculateMassMatrix(self.body, list(q), physicsClientId=self.client)
        return np.asarray(matrix, dtype=np.float64)
