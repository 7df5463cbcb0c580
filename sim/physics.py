"""pybullet, headless, with the URDF loaded for torque control: the physics behind `velkin sim`."""

from __future__ import annotations

import numpy as np
import pybullet
from numpy.typing import ArrayLike, NDArray

from velkin.robot.dynamics import PybulletClient
from velkin.robot.model import RobotModel
from velkin.sim.config import PHYSICS_STEP_S

Array = NDArray[np.float64]


class Physics(PybulletClient):
    """The arm under torque control: gravity -9.81, 1 ms steps, only the URDF's joint damping."""

    def __init__(
        self,
        model: RobotModel | None = None,
        package_path: str | None = None,
        *,
        step_s: float = PHYSICS_STEP_S,
    ) -> None:
        super().__init__(model, package_path)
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
