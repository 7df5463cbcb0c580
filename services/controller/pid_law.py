"""The per-joint velocity control law: PID on velocity error, feed-forward from the model.

Pure functions over small immutable records, so that a test can drive them without a network.
Vectors are tuples of floats, one entry per joint: at three joints plain Python is several times
faster than numpy, and this runs every millisecond.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import NamedTuple, Protocol

from velkin.controller.gains import Gains, Vector, vector
from velkin.robot.elementwise import float_list
from velkin.schemas.controller import PidTerms


class PidState(NamedTuple):
    """What the loop remembers between periods (a named tuple: made every period, and a frozen
    dataclass costs several times as much to make)."""

    integral: Vector
    filtered_rate: Vector  # low-passed derivative of the measured velocity
    previous_velocity: Vector | None
    previous_effort: Vector

    @classmethod
    def zero(cls, joints: int = 3, *, effort: Sequence[float] | None = None) -> PidState:
        """A fresh loop (holding `effort` where a deadband asks for the previous one)."""
        zeros = (0.0,) * joints
        return cls(zeros, zeros, None, zeros if effort is None else vector(effort))


def low_pass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Smoothing factor of a first-order low-pass filter with the given cutoff (1: no filter)."""
    if cutoff_hz <= 0.0:
        return 1.0
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (tau + dt_s)


def pid_step(
    gains: Gains,
    state: PidState,
    *,
    reference: Sequence[float],
    velocity: Sequence[float],
    feedforward: Sequence[float],
    dt_s: float,
    reference_acceleration: Sequence[float] | None = None,
    hold_in_deadband: bool = True,
) -> tuple[Vector, PidState]:
    """One period: effort = feedforward + Kp e + Ki integral(e) - Kd d(velocity)/dt, saturated.

    The derivative acts on the measured acceleration through a low-pass filter, so that a step in
    the reference gives no kick. Given the reference's own acceleration (bounded by the reference
    limiter), it acts on the difference, so that it brakes deviations and not the tracked motion.
    The integral stops growing while the output is saturated in the error's direction
    (conditional integration, the anti-windup). Without `hold_in_deadband` (bringing the arm to
    rest) the deadband holds nothing: a held effort would keep the arm moving.
    """
    alpha = low_pass_alpha(gains.derivative_cutoff_hz, dt_s)
    efforts, integrals, rates = [], [], []
    for i, (wanted, measured) in enumerate(zip(reference, velocity, strict=True)):
        error = wanted - measured
        raw_rate = 0.0
        if state.previous_velocity is not None:
            raw_rate = (measured - state.previous_velocity[i]) / dt_s
        if reference_acceleration is not None:
            raw_rate -= reference_acceleration[i]
        rate = state.filtered_rate[i] + alpha * (raw_rate - state.filtered_rate[i])
        fixed = feedforward[i] + gains.kp[i] * error - gains.kd[i] * rate
        integral = state.integral[i] + error * dt_s
        limit = gains.saturation[i]
        unclamped = fixed + gains.ki[i] * integral
        if abs(unclamped) > limit and (unclamped > 0.0) == (error > 0.0):
            integral = state.integral[i]  # winding up: hold the integral
            unclamped = fixed + gains.ki[i] * integral
        effort = min(max(unclamped, -limit), limit)
        if hold_in_deadband and abs(error) < gains.deadband[i]:
            effort = state.previous_effort[i]
        efforts.append(effort)
        integrals.append(integral)
        rates.append(rate)
    held = tuple(efforts)
    return held, PidState(tuple(integrals), tuple(rates), vector(velocity), held)


def pid_terms(
    gains: Gains,
    state: PidState,
    reference: Sequence[float],
    velocity: Sequence[float],
    feedforward: Sequence[float],
) -> PidTerms:
    """What a period's PID output was made of, from the state pid_step returned."""
    return PidTerms(
        p=[k * (r - v) for k, r, v in zip(gains.kp, reference, velocity, strict=True)],
        i=[k * s for k, s in zip(gains.ki, state.integral, strict=True)],
        d=[-k * r for k, r in zip(gains.kd, state.filtered_rate, strict=True)],
        feedforward=list(feedforward),
    )


class InverseDynamics(Protocol):
    """The URDF's dynamics model (velkin.robot.rigid_body.RigidBody)."""

    def inverse_dynamics(
        self, q: Sequence[float], qdot: Sequence[float], qddot: Sequence[float]
    ) -> Iterable[float]: ...

    def gravity(self, q: Sequence[float]) -> Iterable[float]: ...


def model_effort(
    model: InverseDynamics,
    damping: Sequence[float],
    *,
    position: Sequence[float],
    velocity: Sequence[float],
    acceleration: Sequence[float],
) -> Vector:
    """What the model needs for a motion: inverse dynamics (inertia, Coriolis, gravity) plus the
    URDF's joint damping, which the rigid-body inverse dynamics leave out."""
    inertial = float_list(model.inverse_dynamics(position, velocity, acceleration))
    return tuple([f + d * v for f, d, v in zip(inertial, damping, velocity, strict=True)])


def feedforward_terms(
    model: InverseDynamics,
    damping: Sequence[float],
    *,
    position: Sequence[float],
    velocity: Sequence[float],
    acceleration: Sequence[float],
    dynamic: bool,
    gravity: bool,
) -> tuple[Vector, Vector | None]:
    """The feed-forward effort, and the gravity term in it (None without one).

    Without `dynamic` only the gravity term stays (with `gravity`): the feed-forward switched off
    must not let joint 3 fall. Neither: no model at all (the original's controller).
    """
    if not (dynamic or gravity):
        return (0.0,) * len(position), None
    static = tuple(float_list(model.gravity(position)))
    if not dynamic:
        return static, static
    moving = model_effort(
        model, damping, position=position, velocity=velocity, acceleration=acceleration
    )
    return moving, static


def position_pd_effort(
    *,
    kp: Sequence[float],
    kd: Sequence[float],
    position: Sequence[float],
    velocity: Sequence[float],
    target: Sequence[float],
    deadband: float,
) -> Vector:
    """The original's Part 2 joint position law: u = -Kp (q - q_ref) - Kd qdot, no gravity term."""
    efforts = []
    for i, (q, qdot, goal) in enumerate(zip(position, velocity, target, strict=True)):
        error = q - goal
        efforts.append((0.0 if abs(error) < deadband else -kp[i] * error) - kd[i] * qdot)
    return tuple(efforts)
