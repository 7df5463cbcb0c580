"""Numerical inverse position kinematics of any serial chain: joint positions that put the tool
at a position (and, when one is given, in an orientation), within the joints' limits.

Damped least squares (Levenberg-Marquardt) from several seeds at once, vectorised over the seeds:
each step is dq = J^T (J J^T + lambda I)^-1 e on the position error (3 rows) or the pose error
(6 rows: position, then the rotation vector of R_target R^T, both in the base frame as the
Jacobian's rows are), then clamped into the joints' limits (continuous joints are free and wrapped
to (-pi, pi]). A step that lowers |e| is taken and lambda shrinks; one that does not is refused
and lambda grows; a seed whose lambda grows past LAMBDA_MAX has stalled. The seeds are the
mid-range configuration and seeded uniform draws within the limits, so that the answer depends
only on the arguments. Every converged seed is kept, duplicates dropped, and the rest sorted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from velkin.robot.chain_kinematics import ChainKinematics, quaternion_from_matrix
from velkin.robot.model import RobotModel

Array = NDArray[np.float64]
LAMBDA_START = 1e-3  # initial damping (m^2, rad^2)
LAMBDA_MIN = 1e-9  # keeps J J^T + lambda I invertible at singular configurations
LAMBDA_MAX = 1e6  # past this a seed has stalled: no step lowers its error
DISTINCT = 1e-3  # rad or m: solutions closer than this in every joint are one solution
UNBOUNDED_SPAN = math.pi  # seeds of a joint without limits are drawn from [-pi, pi]


@dataclass(frozen=True)
class InverseSolution:
    """The distinct solutions (K, N), and, when there is none (K = 0), why."""

    solutions: Array
    reason: str | None = None

    @property
    def found(self) -> bool:
        """True when at least one solution was found."""
        return len(self.solutions) > 0


@dataclass(frozen=True)
class _Problem:
    """What the iterations need: the chain, its limits and the target."""

    kinematics: ChainKinematics
    lower: Array  # (N,), -inf where a joint has no limit
    upper: Array  # (N,), +inf where a joint has no limit
    continuous: Array  # (N,) bool: joints wrapped to (-pi, pi]
    position: Array  # (3,)
    rotation: Array | None  # (3, 3), None for a position-only target

    def project(self, q: Array) -> Array:
        """q (M, N) clamped into the limits, continuous joints wrapped."""
        clamped = np.clip(q, self.lower, self.upper)
        return np.where(self.continuous, wrap(clamped), clamped)

    def error(self, q: Array) -> Array:
        """Target minus actual (M, 3) or (M, 6): position, then orientation as a rotation vector."""
        pose = self.kinematics.tool_pose(q)
        position_error = self.position - pose[:, :3, 3]
        if self.rotation is None:
            return position_error
        difference = self.rotation @ pose[:, :3, :3].transpose(0, 2, 1)
        return np.concatenate([position_error, rotation_vector(difference)], axis=1)

    def jacobian(self, q: Array) -> Array:
        """The Jacobian's rows (M, 3, N) or (M, 6, N) that the error has."""
        rows = 3 if self.rotation is None else 6
        return self.kinematics.jacobian(q)[:, :rows, :]


def wrap(angle: Array) -> Array:
    """Angles wrapped to (-pi, pi]."""
    wrapped: Array = np.pi - np.mod(np.pi - angle, 2.0 * np.pi)
    return wrapped


def rotation_vector(rotation: Array) -> Array:
    """Rotation vectors (M, 3), axis times angle in [0, pi], of rotation matrices (M, 3, 3)."""
    quaternion = quaternion_from_matrix(rotation)  # w >= 0
    vector, w = quaternion[:, :3], quaternion[:, 3]
    sine = np.linalg.norm(vector, axis=1)
    angle = 2.0 * np.arctan2(sine, w)
    scale = np.where(sine > 1e-12, angle / np.maximum(sine, 1e-300), 2.0)
    result: Array = vector * scale[:, None]
    return result


def quaternion_matrix(quaternion: Array) -> Array:
    """The rotation matrix (3, 3) of a unit quaternion x, y, z, w."""
    x, y, z, w = quaternion
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def seed_configurations(model: RobotModel, seeds: int, rng_seed: int) -> Array:
    """(seeds, N): the mid-range configuration, then uniform draws within the limits (joints
    without limits: 0, then draws from [-pi, pi])."""
    lower, upper = np.array(model.position_lower), np.array(model.position_upper)
    bounded = np.isfinite(lower) & np.isfinite(upper)
    low = np.where(bounded, lower, -UNBOUNDED_SPAN)
    high = np.where(bounded, upper, UNBOUNDED_SPAN)
    draws = np.random.default_rng(rng_seed).uniform(low, high, size=(seeds, len(lower)))
    draws[0] = (low + high) / 2.0
    return draws


def _iterate(problem: _Problem, q: Array, tolerances: Array, max_iterations: int) -> Array:
    """Levenberg-Marquardt on every seed (M, N) at once; the seeds where they ended."""
    q = problem.project(q)
    error = problem.error(q)
    damping = np.full(len(q), LAMBDA_START)
    rows = error.shape[1]
    for _ in range(max_iterations):
        active = ~_converged(error, tolerances) & (damping < LAMBDA_MAX)
        if not active.any():
            break
        index = np.flatnonzero(active)
        jacobian = problem.jacobian(q[index])
        normal = jacobian @ jacobian.transpose(0, 2, 1) + damping[index, None, None] * np.eye(rows)
        solved = np.linalg.solve(normal, error[index, :, None])
        candidate = problem.project(q[index] + (jacobian.transpose(0, 2, 1) @ solved)[:, :, 0])
        candidate_error = problem.error(candidate)
        better = np.linalg.norm(candidate_error, axis=1) < np.linalg.norm(error[index], axis=1)
        q[index[better]] = candidate[better]
        error[index[better]] = candidate_error[better]
        shrunk = np.maximum(damping[index] * 0.3, LAMBDA_MIN)
        damping[index] = np.where(better, shrunk, damping[index] * 10.0)
    return q


def _residuals(error: Array) -> tuple[Array, Array]:
    """Position (M,) and angle (M,) residuals of errors (M, 3 | 6); the angle is 0 without one."""
    position = np.linalg.norm(error[:, :3], axis=1)
    angle = np.linalg.norm(error[:, 3:], axis=1) if error.shape[1] == 6 else np.zeros(len(error))
    return position, angle


def _converged(error: Array, tolerances: Array) -> NDArray[np.bool_]:
    position, angle = _residuals(error)
    converged: NDArray[np.bool_] = (position <= tolerances[0]) & (angle <= tolerances[1])
    return converged


def distinct_solutions(solutions: Array, continuous: Array) -> Array:
    """Solutions (K, N) sorted (lexicographically, first joint first) without duplicates: a
    solution within DISTINCT of a kept one in every joint (continuous ones modulo 2 pi) is one."""
    ordered = solutions[np.lexsort(solutions.T[::-1])] if len(solutions) else solutions
    kept: list[Array] = []
    for candidate in ordered:
        if not any(_same(candidate, other, continuous) for other in kept):
            kept.append(candidate)
    return np.array(kept).reshape(-1, solutions.shape[1])


def _same(a: Array, b: Array, continuous: Array) -> bool:
    difference = np.where(continuous, wrap(a - b), a - b)
    return bool(np.all(np.abs(difference) <= DISTINCT))


def _vector_text(values: Array) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in values) + "]"


def _reason(problem: _Problem, error: Array, orientation: Array | None, seeds: int) -> str:
    """Why no seed converged: the target, and how near the best seed came."""
    position, angle = _residuals(error)
    best = int(np.argmin(position**2 + angle**2))
    where = f"position {_vector_text(problem.position)} m"
    if orientation is None:
        return (
            f"{where} is out of reach: the closest any of {seeds} seeds came is "
            f"{position[best]:.3g} m away"
        )
    return (
        f"{where} with orientation {_vector_text(orientation)} (x, y, z, w) is out of reach: "
        f"the closest any of {seeds} seeds came is {position[best]:.3g} m and "
        f"{angle[best]:.3g} rad away"
    )


def _target(position: ArrayLike, orientation: ArrayLike | None) -> tuple[Array, Array | None]:
    """The target position (3,) and unit quaternion (4,) or None, checked."""
    point = np.asarray(position, dtype=np.float64)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"position must be 3 finite numbers, got {point!r}")
    if orientation is None:
        return point, None
    quaternion = np.asarray(orientation, dtype=np.float64)
    norm = float(np.linalg.norm(quaternion)) if quaternion.shape == (4,) else math.nan
    if not (math.isfinite(norm) and norm > 1e-9):
        raise ValueError(f"orientation must be a nonzero quaternion x, y, z, w, got {quaternion!r}")
    return point, quaternion / norm


def solve_inverse_position(
    kinematics: ChainKinematics,
    model: RobotModel,
    position: ArrayLike,
    orientation: ArrayLike | None = None,
    *,
    seeds: int = 16,
    rng_seed: int = 0,
    tolerance_m: float = 1e-6,
    tolerance_rad: float = 1e-6,
    max_iterations: int = 200,
) -> InverseSolution:
    """Every distinct joint configuration within the limits found to put the tool at `position`
    (m, base frame), and in `orientation` (a quaternion x, y, z, w) when one is given, to within
    the tolerances; or none, and why (the closest that any seed came)."""
    if seeds < 1 or max_iterations < 1:
        raise ValueError("seeds and max_iterations must be at least 1")
    point, quaternion = _target(position, orientation)
    problem = _Problem(
        kinematics=kinematics,
        lower=np.array(model.position_lower),
        upper=np.array(model.position_upper),
        continuous=np.array([t == "continuous" for t in model.joint_types]),
        position=point,
        rotation=None if quaternion is None else quaternion_matrix(quaternion),
    )
    tolerances = np.array([tolerance_m, tolerance_rad])
    ended = _iterate(
        problem, seed_configurations(model, seeds, rng_seed), tolerances, max_iterations
    )
    error = problem.error(ended)
    converged = _converged(error, tolerances)
    if not converged.any():
        return InverseSolution(
            np.zeros((0, kinematics.dof)), _reason(problem, error, quaternion, seeds)
        )
    return InverseSolution(distinct_solutions(ended[converged], problem.continuous))
