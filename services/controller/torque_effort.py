"""The computed-torque law's effort toward its reference, from the URDF's dynamics (Pinocchio's
inverse dynamics, plus the joint damping):

    effort = M(q) (a_ref + Kv e + Ki integral(e)) + C(q, qdot) qdot + g(q) + D qdot

with a_ref = (r - r_prev) / dt and e = r_prev - qdot (where the arm should be now), saturated at
the gains' saturation, where the integral stops growing (anti-windup). With the feed-forward off
only M(q) (Kv e + Ki integral(e)) + g(q) is left. computed_torque.py finds the reference.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from velkin.controller.gains import Gains
from velkin.robot.rigid_body import RigidBody

Array = NDArray[np.float64]


class TorqueEffort:
    """The effort and its integral, one control update at a time."""

    def __init__(self, dynamics: RigidBody, damping: Array) -> None:
        self.dynamics = dynamics
        self.damping = damping
        self.integral = np.zeros(damping.size)
        #: the gains the arrays were made of, and their kp, ki, saturation and its negative
        self._gain_arrays: tuple[Gains, tuple[Array, Array, Array, Array]] | None = None

    def restart(self) -> None:
        self.integral = np.zeros_like(self.integral)

    def gain_vectors(self, gains: Gains) -> tuple[Array, Array, Array, Array]:
        """kp, ki, the saturation and its negative as arrays, made again only when the gains
        change."""
        if self._gain_arrays is None or self._gain_arrays[0] is not gains:
            saturation = np.array(gains.saturation)
            arrays = (np.array(gains.kp), np.array(gains.ki), saturation, -saturation)
            self._gain_arrays = (gains, arrays)
        return self._gain_arrays[1]

    def toward(
        self,
        law: tuple[Gains, bool],
        state: tuple[Array, Array],
        references: tuple[Array, Array],
        dt_s: float,
    ) -> Array:
        """The effort at `state` (q, qdot) from the last reference toward the new one
        (`references`: r_prev, r) under `law` (the gains in force, and whether the feed-forward
        is on), saturated, with conditional integration; nan or inf where the model gives them
        (the caller keeps its last)."""
        gains = law[0]
        qdot, (previous, reference) = state[1], references
        _, ki, saturation, least = self.gain_vectors(gains)
        error = previous - qdot
        integral = self.integral + error * dt_s
        acceleration = (reference - previous) / dt_s
        effort = self._model_effort(law, state, acceleration, (error, integral))
        saturated = np.abs(effort) > saturation
        if saturated.any():  # winding up: hold those joints' integrals
            winding = saturated & (np.sign(effort) == np.sign(error)) & (ki > 0)
            if winding.any():
                integral = np.where(winding, self.integral, integral)
                effort = self._model_effort(law, state, acceleration, (error, integral))
        self.integral = integral
        clipped: Array = np.minimum(np.maximum(effort, least), saturation)  # np.clip's
        return clipped

    def _model_effort(
        self,
        law: tuple[Gains, bool],
        state: tuple[Array, Array],
        acceleration: Array,
        errors: tuple[Array, Array],
    ) -> Array:
        (q, qdot), (error, integral) = state, errors
        kp, ki, _, _ = self.gain_vectors(law[0])
        feedback = kp * error + ki * integral
        if not law[1]:  # the feed-forward off
            result: Array = self.dynamics.mass_matrix(q) @ feedback + self.dynamics.gravity(q)
            return result
        inertial = self.dynamics.inverse_dynamics(q, qdot, acceleration + feedback)
        moving: Array = inertial + self.damping * qdot
        return moving
