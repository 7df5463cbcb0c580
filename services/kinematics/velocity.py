"""Inverse velocity of any chain, on the rows a request controls: the exact (minimum-norm)
inverse and damped least squares batched with numpy, the QP of velkin.robot.diffik per
configuration within the URDF's limits."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from velkin.kinematics.conditioning import (
    Conditioning,
    damping_for,
    from_singular_values,
    row_indices,
    rows,
)
from velkin.kinematics.vectors import Array
from velkin.robot.diffik import SINGULAR, Problem, solve_qp
from velkin.robot.elementwise import SINGULAR_MANIPULABILITY
from velkin.robot.joint_bounds import JointLimits
from velkin.transport.rpc import ServiceError


@dataclass(frozen=True)
class VelocityTask:
    """A batch of M configurations: what to invert, and how to damp it."""

    jacobian: Array  # (M, 6, N)
    twist: Array  # (M, 6): rows off `axes` are ignored
    axes: tuple[str, ...]
    q: Array  # (M, N)
    singular_threshold: float
    max_damping: float


@dataclass(frozen=True)
class Bounds:
    """What the QP keeps qdot within."""

    limits: JointLimits
    dt_s: float
    qdot_prev: Array  # (M, N)


@dataclass(frozen=True)
class VelocityAnswer:
    """Per configuration: qdot (M, N), scale (M,), residual (M, r), the damping (M,) and the
    names of what held qdot back, with the conditioning of the controlled rows."""

    qdot: Array
    scale: Array
    residual: Array
    damping: Array
    active: list[list[str]]
    conditioning: Conditioning


def least_squares(svd: tuple[Array, Array, Array], velocity: Array, damping: Array) -> Array:
    """qdot (M, N) = V diag(sigma / (sigma^2 + l^2)) U^T v per configuration, from the SVD of
    the controlled rows: the minimum-norm least-squares inverse where l = 0, damped least
    squares where not."""
    u, sigma, vt = svd
    denominator = sigma * sigma + (damping * damping)[:, None]
    gain = np.divide(sigma, denominator, out=np.zeros_like(sigma), where=denominator > 0.0)
    coefficients = gain * np.einsum("mrk,mr->mk", u, velocity)
    qdot: Array = np.einsum("mkn,mk->mn", vt, coefficients)
    return qdot


def check_exact(rows: int, joints: int, axes: Sequence[str], q: Array, smallest: float) -> None:
    """ServiceError where an exact inversion does not exist: more controlled rows than joints,
    or q (the configuration whose smallest singular value is `smallest`) singular on them."""
    if rows > joints:
        raise ServiceError(
            f"exact inversion needs at most a controlled row per joint: {rows} rows "
            f"({', '.join(axes)}), {joints} joints; use method 'damped' or 'qp', or fewer axes"
        )
    if smallest < SINGULAR_MANIPULABILITY:
        raise ServiceError(
            f"configuration {q.tolist()} is singular on the rows "
            f"{', '.join(axes)} (smallest singular value {smallest:.3g}): the "
            "exact inverse does not exist; use method 'damped' or 'qp'"
        )


def _check_exact(task: VelocityTask, shape: tuple[int, ...], sigma_min: Array) -> None:
    index = int(np.argmin(sigma_min))  # the batch's most singular configuration
    check_exact(shape[1], shape[2], task.axes, task.q[index], float(sigma_min[index]))


def invert(task: VelocityTask, method: str) -> VelocityAnswer:
    """exact or damped: a plain inversion of the controlled rows, within no limits."""
    controlled, velocity = rows(task.jacobian, task.axes), task.twist[:, row_indices(task.axes)]
    svd = np.linalg.svd(controlled, full_matrices=False)
    measure = from_singular_values(svd[1])
    sigma_min = measure.singular_values[:, -1]
    if method == "exact":
        _check_exact(task, controlled.shape, sigma_min)
        damping = np.zeros(len(sigma_min))
    else:
        damping = damping_for(sigma_min, task.singular_threshold, task.max_damping)
    qdot = least_squares((svd[0], svd[1], svd[2]), velocity, damping)
    residual = velocity - np.einsum("mrn,mn->mr", controlled, qdot)
    near = sigma_min < task.singular_threshold
    return VelocityAnswer(
        qdot=qdot,
        scale=np.ones(len(qdot)),
        residual=residual,
        damping=damping,
        active=[[SINGULAR] if n else [] for n in near.tolist()],
        conditioning=measure,
    )


def invert_qp(task: VelocityTask, bounds: Bounds) -> VelocityAnswer:
    """diffik.solve_qp per configuration: the largest share of the twist along its direction
    within the bounds, null-space motion where the chain is redundant."""
    solutions = []
    for index in range(len(task.q)):
        try:
            problem = Problem(
                jacobian=task.jacobian[index],
                twist=task.twist[index],
                axes=task.axes,
                q=task.q[index],
                qdot_prev=bounds.qdot_prev[index],
                dt_s=bounds.dt_s,
                limits=bounds.limits,
                damping=task.max_damping,
                singular_threshold=task.singular_threshold,
            )
        except ValueError as error:
            raise ServiceError(f"qp: {error}") from None
        solutions.append(solve_qp(problem))
    # the controlled rows' conditioning, from each solve's own SVD of them
    measure = from_singular_values(np.array([s.singular_values for s in solutions]))
    sigma_min = measure.singular_values[:, -1]
    return VelocityAnswer(
        qdot=np.array([s.qdot for s in solutions]),
        scale=np.array([s.scale for s in solutions]),
        residual=np.array([s.residual for s in solutions]),
        damping=damping_for(sigma_min, task.singular_threshold, task.max_damping),
        active=[list(s.active) for s in solutions],
        conditioning=measure,
    )
