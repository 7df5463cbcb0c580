"""pybullet, headless, with the URDF loaded for torque control: the physics behind `velkin sim`.

The chain's joints take torques, constant over a period or from the drives' law at every step
(velkin.sim.drive), or the watchdog's brake; every locked joint (a gripper's
fingers, a mimic joint, another branch: velkin.robot.chain) is reset to its lock position and held
there by a position motor, so that the arm moves as the model that the kinematics and the
controller's feed-forward use (velkin.robot.dynamics: the locked joints still at their positions).

pybullet applies a joint's URDF damping explicitly, once per step: a light link on a damped joint
(the xarm6's joint 6: 1 N m s/rad on about 8e-5 kg m^2) gains speed from its damping and spins up
to pybullet's 100 rad/s cap within 20 ms. Where the 1 ms step is too long for that, each step is
split into `substeps` of equal length (stable_substeps), so that no damping mode overshoots.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np
import pybullet
from numpy.typing import ArrayLike, NDArray

from velkin.robot.dynamics import PybulletClient
from velkin.robot.model import RobotModel
from velkin.schemas.scene import Obstacle
from velkin.sim.config import PHYSICS_STEP_S
from velkin.sim.drive import DriveLaw
from velkin.sim.scene import SceneBodies

Array = NDArray[np.float64]
#: The position motor's force cap on a locked joint (N or N m): far above what the arm's motion
#: asks of a gripper's fingers (the panda's stay within 2e-7 m of their lock while the arm swings
#: through its range), whatever effort limit the URDF gives a joint it does not drive.
LOCKED_FORCE = 1e4
#: The watchdog brake's force on a chain joint whose URDF gives no effort limit (N or N m): a
#: finite cap is needed (pybullet takes no inf), and this one holds any arm of a human's size.
UNLIMITED_HOLD_FORCE = 1e3
#: The most substeps a physics step is split into; a URDF that would need more is simulated with
#: this many and a warning (its damping then oscillates: give its light links real inertias).
MAX_SUBSTEPS = 64
#: Configurations, besides the mid-range one, at which the damping modes are measured.
DAMPING_SAMPLES = 16

log = logging.getLogger("velkin.sim")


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
        self.hold_forces = [
            limit if math.isfinite(limit) else UNLIMITED_HOLD_FORCE
            for limit in self.model.effort_limits
        ]
        self.holding = False
        self.applied = np.zeros(len(self.joint_indices))
        self._forces = [0.0] * len(self.joint_indices)
        self._law = DriveLaw.constant(self._forces)
        for link in range(-1, pybullet.getNumJoints(self.body, physicsClientId=self.client)):
            pybullet.changeDynamics(
                self.body, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=self.client
            )
        for index in self.locked_indices:  # held by their motors: their damping does nothing
            pybullet.changeDynamics(self.body, index, jointDamping=0.0, physicsClientId=self.client)
        self.scene: SceneBodies | None = None  # the obstacles (add_scene), none at first
        self.substeps = self.stable_substeps()
        pybullet.setTimeStep(step_s / self.substeps, physicsClientId=self.client)
        self._lock()
        self._release()

    def add_scene(self, obstacles: Sequence[Obstacle]) -> None:
        """Put a scene's obstacles into the physics, as fixed bodies (velkin.sim.scene)."""
        assert self.client is not None
        self.scene = SceneBodies(self.client, self.body, self.model.base_link, obstacles)
        log.info("scene: %d obstacles in the physics", len(obstacles))

    def set_scene(self, obstacles: Sequence[Obstacle]) -> None:
        """The scene's obstacles now these (a change at run time), the contacts counted on."""
        if self.scene is None:
            self.add_scene(obstacles)
        else:
            self.scene.replace(obstacles)

    def stable_substeps(self) -> int:
        """The fewest substeps a step needs for the explicit damping not to overshoot: the
        substep h with h * lambda <= 1 for the fastest damping mode, lambda the largest
        eigenvalue of M(q)^-1 B (B the chain's URDF damping), over the mid-range configuration
        and DAMPING_SAMPLES draws within the limits (h * lambda < 2 is stable: a margin of 2)."""
        damping = np.sqrt(np.array(self.model.damping))
        if not damping.any():
            return 1
        low = np.nan_to_num(np.array(self.model.position_lower), neginf=-math.pi)
        high = np.nan_to_num(np.array(self.model.position_upper), posinf=math.pi)
        draws = np.random.default_rng(0).uniform(low, high, size=(DAMPING_SAMPLES, low.size))
        fastest = 0.0
        for q in [(low + high) / 2.0, *draws]:
            matrix = pybullet.calculateMassMatrix(
                self.body, self.full(q.tolist()), physicsClientId=self.client
            )
            mass = np.asarray(matrix)[np.ix_(self.chain_dofs, self.chain_dofs)]
            modes = damping[:, None] * np.linalg.inv(mass) * damping[None, :]
            fastest = max(fastest, float(np.linalg.eigvalsh(modes).max()))
        needed = math.ceil(self.step_s * fastest)
        if needed > MAX_SUBSTEPS:
            log.warning(
                "%s's joint damping needs %d substeps of the %g s step; simulating with %d",
                self.model.name,
                needed,
                self.step_s,
                MAX_SUBSTEPS,
            )
        return max(1, min(needed, MAX_SUBSTEPS))

    def _lock(self) -> None:
        """Put the locked joints at their lock positions, at rest, and hold them there (a
        position motor keeps its target until told otherwise)."""
        if not self.locked_indices:
            return
        for index, position in zip(self.locked_indices, self.locked_positions, strict=True):
            pybullet.resetJointState(self.body, index, position, 0.0, physicsClientId=self.client)
        pybullet.setJointMotorControlArray(
            self.body,
            self.locked_indices,
            pybullet.POSITION_CONTROL,
            targetPositions=self.locked_positions,
            targetVelocities=[0.0] * len(self.locked_indices),
            forces=[LOCKED_FORCE] * len(self.locked_indices),
            physicsClientId=self.client,
        )

    def _release(self) -> None:
        """Switch the chain's velocity motors off, so that its joints take torques."""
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
        """Teleport the chain's joints to q with velocities qdot (the locked ones to their lock
        positions, at rest); a hold in force holds the arm at q from then on."""
        for index, position, velocity in zip(
            self.joint_indices, np.asarray(q, float), np.asarray(qdot, float), strict=True
        ):
            pybullet.resetJointState(
                self.body, index, float(position), float(velocity), physicsClientId=self.client
            )
        self._lock()
        if self.holding:
            self.hold()
        #: what the state says the joints were given: the efforts that hold the arm still where
        #: it was put, not the last ones before (a history a reset must not carry on: a PID that
        #: restarts from the effort measured starts from holding the arm)
        holding = np.array(self.gravity(np.asarray(q, dtype=float).tolist()))
        self.applied = np.clip(holding, -self.effort_limits, self.effort_limits)

    def state(self) -> tuple[Array, Array]:
        """The chain's joint positions and velocities."""
        q, qdot = self.joint_values()
        return np.array(q), np.array(qdot)

    def joint_values(self) -> tuple[list[float], list[float]]:
        """state() as Python floats (every substep's, where numpy's arrays cost more than the
        values)."""
        states = pybullet.getJointStates(self.body, self.joint_indices, physicsClientId=self.client)
        return [s[0] for s in states], [s[1] for s in states]

    def locked_state(self) -> Array:
        """The locked joints' positions, in the order of `locked_indices`."""
        states = pybullet.getJointStates(
            self.body, self.locked_indices, physicsClientId=self.client
        )
        return np.array([s[0] for s in states], dtype=np.float64)

    def apply(self, law: DriveLaw) -> None:
        """Drive the chain's joints by `law` from the next step on (the hold, if in force, is
        released): a constant effort, or the drives' law evaluated at every (sub)step."""
        if self.holding:
            self._release()
        self._law = law
        if not law.needs_state:
            self.applied = np.clip(law.tau_ff, -self.effort_limits, self.effort_limits)
            self._forces = self.applied.tolist()

    def apply_effort(self, effort: ArrayLike) -> Array:
        """Set the chain's efforts for the next steps, clipped to the URDF's effort limits (a
        joint without one takes any)."""
        self.apply(DriveLaw.constant(np.asarray(effort, float).tolist()))
        return self.applied

    def hold(self) -> None:
        """Brake every chain joint to rest and hold it where the hold began, each motor at its
        effort limit (UNLIMITED_HOLD_FORCE where the URDF gives none), against gravity too.

        A position motor: a velocity motor alone lets a 7-joint arm creep under gravity (about
        3e-4 rad/s on the panda, the iiwa and the xarm6), this one does not."""
        here = self.state()[0].tolist()
        pybullet.setJointMotorControlArray(
            self.body,
            self.joint_indices,
            pybullet.POSITION_CONTROL,
            targetPositions=here,
            targetVelocities=[0.0] * len(self.joint_indices),
            forces=self.hold_forces,
            physicsClientId=self.client,
        )
        self.holding = True

    def step(self, count: int = 1, start_s: float = 0.0) -> None:
        """Advance the physics by `count` steps under the law (or the hold) in force, from
        simulation time start_s. A drive law is evaluated at every substep from the state there,
        and `applied` is then the mean effort over the steps."""
        law = self._law
        driven = law.needs_state and not self.holding
        substeps = count * self.substeps
        substep_s = self.step_s / self.substeps
        limits = self.model.effort_limits
        total = [0.0] * len(self.joint_indices)
        for i in range(substeps):
            if driven:
                q, qdot = self.joint_values()
                wanted = law.effort(q, qdot, start_s + i * substep_s, substep_s)
                forces = [min(max(e, -m), m) for e, m in zip(wanted, limits, strict=True)]
                total = [t + f for t, f in zip(total, forces, strict=True)]
                self._forces = forces
            if not self.holding:  # pybullet applies a torque command for one step only
                pybullet.setJointMotorControlArray(
                    self.body,
                    self.joint_indices,
                    pybullet.TORQUE_CONTROL,
                    forces=self._forces,
                    physicsClientId=self.client,
                )
            pybullet.stepSimulation(physicsClientId=self.client)
            if self.scene is not None:
                self.scene.count_contacts()
        if driven:
            self.applied = np.array([t / substeps for t in total])
        if self.holding:
            states = pybullet.getJointStates(
                self.body, self.joint_indices, physicsClientId=self.client
            )
            self.applied = np.array([s[3] for s in states])


#: Below this a value goes out as 0: pybullet leaves denormals (-2.5e-323) in velocities at rest,
#: which some JSON readers refuse and every plot scales to.
TINY = 1e-300


def flush_tiny(values: Sequence[float]) -> list[float]:
    """values with every magnitude below TINY made 0."""
    return [0.0 if abs(v) < TINY else float(v) for v in values]
