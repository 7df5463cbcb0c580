"""pybullet, headless, with the URDF loaded for torque control: the physics behind `velkin sim`.

Also the dynamics model that the controller's feed-forward uses: the same URDF in a pybullet client
of its own, asked for inverse dynamics instead of hand-coded equations.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np
import pybullet
from numpy.typing import ArrayLike, NDArray

from velkin.sim.robot import RobotModel, load_robot, urdf_path

Array = NDArray[np.float64]
GRAVITY_M_S2 = 9.81
PHYSICS_STEP_S = 0.001


class _Client:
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

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class Physics(_Client):
    """The arm under torque control: gravity -9.81, 1 ms steps, only the URDF's joint damping."""

    def __init__(
        self,
        model: RobotModel | None = None,
        path: Path | None = None,
        *,
        step_s: float = PHYSICS_STEP_S,
    ) -> None:
        super().__init__(model, path)
        self.step_s = step_s
        self.effort_limits = np.array(self.model.effort_limits)
        self.holding = False
        self.applied = np.zeros(len(self.joint_indices))
        self._forces = [0.0] * len(self.joint_indices)
        pybullet.setTimeStep(step_s, physicsClientId=self.client)
        for link in range(-1, pybullet.getNumJoints(self.body, physicsClientId=self.client)):
            pybullet.changeDynamics(
                self.body, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=self.client
            )
        self._release()

    def _release(self) -> None:
        """Switch the default velocity motors off, so that the joints take torques."""
        pybullet.setJointMotorControlArray(
            self.body,
            self.joint_indices,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=[0.0] * len(self.joint_indices),
            forces=[0.0] * len(self.joint_indices),
            physicsClientId=self.client,
        )
        self.holding = False

    def reset(self, q: ArrayLike, qdot: ArrayLike) -> None:
        """Teleport the joints to q with velocities qdot."""
        for index, position, velocity in zip(
            self.joint_indices, np.asarray(q, float), np.asarray(qdot, float), strict=True
        ):
            pybullet.resetJointState(
                self.body, index, float(position), float(velocity), physicsClientId=self.client
            )

    def state(self) -> tuple[Array, Array]:
        """Joint positions and velocities."""
        states = pybullet.getJointStates(self.body, self.joint_indices, physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def apply_effort(self, effort: ArrayLike) -> Array:
        """Set the joint efforts for the next steps, clipped to the URDF's effort limits."""
        if self.holding:
            self._release()
        clipped: Array = np.minimum(
            np.maximum(np.asarray(effort, float), -self.effort_limits), self.effort_limits
        )
        self.applied = clipped
        self._forces = clipped.tolist()
        return clipped

    def hold(self) -> None:
        """Brake every joint to rest, motors at their effort limits (joint 3 against gravity)."""
        pybullet.setJointMotorControlArray(
            self.body,
            self.joint_indices,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=[0.0] * len(self.joint_indices),
            forces=self.effort_limits.tolist(),
            physicsClientId=self.client,
        )
        self.holding = True

    def step(self, count: int = 1) -> None:
        """Advance the physics by `count` steps under the efforts (or the hold) in force."""
        for _ in range(count):
            if not self.holding:  # pybullet applies a torque command for one step only
                pybullet.setJointMotorControlArray(
                    self.body,
                    self.joint_indices,
                    pybullet.TORQUE_CONTROL,
                    forces=self._forces,
                    physicsClientId=self.client,
                )
            pybullet.stepSimulation(physicsClientId=self.client)
        if self.holding:
            states = pybullet.getJointStates(
                self.body, self.joint_indices, physicsClientId=self.client
            )
            self.applied = np.array([s[3] for s in states])


class Dynamics(_Client):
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
