"""rrbot's closed-form kinematics: every function takes one configuration (3,) or a batch (N, 3).

The closed form of this SCARA-like arm (R-R-P, every axis vertical), its link lengths read off the
URDF chain, with its inverse position and its inverse velocity. The generic kinematics of any
chain (velkin.robot.chain_kinematics) are tested equal to it on rrbot.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from velkin.robot.chain_kinematics import as_batch, axis_rotation, chain_frames, unbatch
from velkin.robot.elementwise import (
    DAMPING_THRESHOLD,
    FLOATS,
    MAX_DAMPING_M,
    SINGULAR_MANIPULABILITY,
    Backend,
    check_inversion,
    columns,
    configurations,
    damped_inverse,
    damping_squared,
    exact_inverse,
    planar_block,
    singular_error,
    singular_values_p1,
    split,
)
from velkin.robot.model import RobotModel, load_robot
from velkin.robot.scara_floats import InverseMethod, Planar, Triple, tool_position

Array = NDArray[np.float64]


def condition_from_singular_values(sigma: Array) -> Array:
    """sigma_max / sigma_min; inf where sigma_min is zero (a singular configuration)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(
            sigma[..., -1] > SINGULAR_MANIPULABILITY, sigma[..., 0] / sigma[..., -1], np.inf
        )


#: [z]x and [z]x^2 for +z, as axis_rotation builds them (for _forward_one)
_Z_CROSS = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, -0.0], [-0.0, 0.0, 0.0]])
_Z_CROSS_SQUARED = _Z_CROSS @ _Z_CROSS


@dataclass(frozen=True)
class ScaraParameters:
    """What the closed form needs, read off the URDF chain at q = 0."""

    a1_m: float  # horizontal distance joint1 axis -> joint2 axis
    a2_m: float  # horizontal distance joint2 axis -> tool
    z0_m: float  # tool height at q3 = 0
    tool_from_flange: Array  # rotation of the tool frame relative to Rz(q1 + q2)


def scara_parameters(model: RobotModel) -> ScaraParameters:
    """Check that the chain is revolute-z, revolute-z, prismatic-z and read its lengths."""
    types = [j.type for j in model.joints]
    revolute = ("revolute", "continuous")
    if (
        len(types) != 3
        or types[0] not in revolute
        or types[1] not in revolute
        or types[2] != ("prismatic")
    ):
        raise ValueError(f"the closed form needs an R-R-P chain, the URDF has {types}")
    frames = chain_frames(model, np.zeros((1, 3)))
    axes, origins, tool = frames.axes[0], frames.origins[0], frames.world_from_tool[0]
    if not np.allclose(axes, [0.0, 0.0, 1.0], atol=1e-12):
        raise ValueError(f"the closed form needs every joint axis along world +z, got {axes}")
    link1, link2 = origins[1, :2] - origins[0, :2], tool[:2, 3] - origins[1, :2]
    if not (np.allclose(origins[0, :2], 0.0) and abs(link1[1]) < 1e-12 and abs(link2[1]) < 1e-12):
        raise ValueError("the closed form needs joint 1 at the origin and the arm along x at q = 0")
    return ScaraParameters(
        a1_m=float(link1[0]),
        a2_m=float(link2[0]),
        z0_m=float(tool[2, 3]),
        tool_from_flange=tool[:3, :3].copy(),
    )


class Kinematics:
    """Forward, inverse and velocity kinematics of the arm in its URDF."""

    def __init__(self, model: RobotModel | None = None) -> None:
        self.model = model or load_robot()
        self.scara = scara_parameters(self.model)
        self.lower = self.model.position_lower
        self.upper = self.model.position_upper

    # -- position ---------------------------------------------------------------------------

    def forward_position(self, q: ArrayLike) -> tuple[Array, Array]:
        """Tool position (.., 3) and world_from_tool (.., 4, 4), closed form."""
        batch, batched = as_batch(q)
        if not batched:  # one configuration, every period of the PID's tool mode
            return self._forward_one(batch[0])
        a1, a2, z0 = self.scara.a1_m, self.scara.a2_m, self.scara.z0_m
        q12 = batch[:, 0] + batch[:, 1]
        x = a1 * np.cos(batch[:, 0]) + a2 * np.cos(q12)
        y = a1 * np.sin(batch[:, 0]) + a2 * np.sin(q12)
        position = np.stack([x, y, z0 + batch[:, 2]], axis=1)
        transform = np.broadcast_to(np.eye(4), (batch.shape[0], 4, 4)).copy()
        transform[:, :3, :3] = axis_rotation(np.array([0.0, 0.0, 1.0]), q12) @ (
            self.scara.tool_from_flange
        )
        transform[:, :3, 3] = position
        return position, transform

    def _forward_one(self, q: Array) -> tuple[Array, Array]:
        """forward_position of one configuration, the batch's arithmetic to the last bit in
        floats and 3x3s (numpy's per-call cost was most of the batch path's ~100 us for one)."""
        a1, a2, z0 = self.scara.a1_m, self.scara.a2_m, self.scara.z0_m
        q1, q2, q3 = q.tolist()
        q12 = q1 + q2
        (c1, c12), (s1, s12) = np.cos([q1, q12]).tolist(), np.sin([q1, q12]).tolist()
        position = np.array([a1 * c1 + a2 * c12, a1 * s1 + a2 * s12, z0 + q3])
        turn = np.eye(3) + s12 * _Z_CROSS + (1.0 - c12) * _Z_CROSS_SQUARED
        transform = np.eye(4)
        transform[:3, :3] = (turn[None] @ self.scara.tool_from_flange)[0]  # as the batch's
        transform[:3, 3] = position
        return position, transform

    def tool_position(self, q: Sequence[float]) -> Triple:
        """The tool's position at one configuration, on floats (scara_floats.py)."""
        return tool_position(self.scara.a1_m, self.scara.a2_m, self.scara.z0_m, q)

    def at(self, q: Sequence[float]) -> Planar:
        """The velocity kinematics at one configuration, on floats (scara_floats.py)."""
        return Planar.at(self.scara.a1_m, self.scara.a2_m, q)

    def inverse_position(self, position: ArrayLike) -> tuple[Array, NDArray[np.int64]]:
        """Every solution for each position: solutions (.., 2, 3) and their count (..,) in 0..2.

        Solutions come with q2 >= 0 first. Where there is one (the workspace boundary) both rows
        hold it; where there is none (unreachable) the count is 0 and the rows are zeros.
        """
        batch, batched = as_batch(position, name="position")
        a1, a2 = self.scara.a1_m, self.scara.a2_m
        x, y, z = batch[:, 0], batch[:, 1], batch[:, 2]
        cos_q2 = (x * x + y * y - a1 * a1 - a2 * a2) / (2.0 * a1 * a2)
        q3 = z - self.scara.z0_m
        tolerance = 1e-12
        reachable = (
            (np.abs(cos_q2) <= 1.0 + tolerance)
            & (q3 >= self.lower[2] - tolerance)
            & (q3 <= self.upper[2] + tolerance)
        )
        # Within rounding of |cos q2| = 1 (the boundary circles) the two elbows are one solution.
        distinct = np.abs(cos_q2) < 1.0 - 1e-12
        q2 = np.where(
            distinct, np.arccos(np.clip(cos_q2, -1.0, 1.0)), np.where(cos_q2 > 0, 0.0, np.pi)
        )
        solutions = np.zeros((batch.shape[0], 2, 3))
        for row, sign in enumerate((1.0, -1.0)):
            elbow = sign * q2
            solutions[:, row, 0] = np.arctan2(y, x) - np.arctan2(
                a2 * np.sin(elbow), a1 + a2 * np.cos(elbow)
            )
            solutions[:, row, 1] = elbow
            solutions[:, row, 2] = np.clip(q3, self.lower[2], self.upper[2])
        solutions[:, :, 0] = np.angle(np.exp(1j * solutions[:, :, 0]))  # wrap q1 to (-pi, pi]
        count = np.where(reachable, np.where(distinct, 2, 1), 0).astype(np.int64)
        solutions[count == 0] = 0.0
        return unbatch(solutions, batched), count if batched else count[0]

    def reach_error(self, position: Array) -> str:
        """Why one position is unreachable, in words."""
        radius = float(np.hypot(position[0], position[1]))
        q3 = float(position[2] - self.scara.z0_m)
        r_min, r_max = abs(self.scara.a1_m - self.scara.a2_m), self.scara.a1_m + self.scara.a2_m
        if not r_min - 1e-12 <= radius <= r_max + 1e-12:
            return f"unreachable: radius {radius:.6g} m is outside [{r_min:.6g}, {r_max:.6g}] m"
        return (
            f"unreachable: z {position[2]:.6g} m needs q3 = {q3:.6g} m, outside "
            f"[{self.lower[2]:.6g}, {self.upper[2]:.6g}] m"
        )

    # -- velocity ---------------------------------------------------------------------------
    # The linear block is blockdiag(P, 1), with P the planar 2x2 block [[a, b], [c, d]] below.
    # Everything is written elementwise once, and runs on Python floats for one configuration
    # (microseconds: this is the services' hot path) or on numpy columns for a batch. The tests
    # hold it equal to the generic chain and to numpy's SVD and solvers.

    def _planar(self, q: ArrayLike) -> tuple[Backend, Any, Any, Any, Any]:
        ops, (q1, q2, _) = split(q, "q")
        return ops, *planar_block(ops, self.scara.a1_m, self.scara.a2_m, q1, q2)

    def jacobian(self, q: ArrayLike) -> Array:
        """6x3 geometric Jacobian (rows vx, vy, vz, wx, wy, wz), closed form."""
        ops, a, b, c, d = self._planar(q)
        if ops is FLOATS:
            rows = [
                [a, b, 0.0],
                [c, d, 0.0],
                [0.0, 0.0, 1.0],
                [0.0] * 3,
                [0.0] * 3,
                [1.0, 1.0, 0.0],
            ]
            return np.array(rows, dtype=np.float64)
        jacobian = np.zeros((np.size(a), 6, 3))
        jacobian[:, 0, 0], jacobian[:, 0, 1], jacobian[:, 1, 0], jacobian[:, 1, 1] = a, b, c, d
        jacobian[:, 2, 2] = jacobian[:, 5, 0] = jacobian[:, 5, 1] = 1.0
        return jacobian

    def manipulability(self, q: ArrayLike) -> Array:
        """w = sqrt(det(Jv Jv^T)) of the linear block: |det P| here, a1 a2 |sin q2|."""
        ops, a, b, c, d = self._planar(q)
        return np.asarray(ops.abs(a * d - b * c))

    def manipulability_gradient(self, q: ArrayLike, *, step: float = 1e-6) -> Array:
        """dw/dq (.., 3) by central differences (one batched evaluation)."""
        q = configurations(q, "q")
        offsets = np.concatenate([np.eye(3), -np.eye(3)]) * step  # (6, 3)
        shifted = (q[..., None, :] + offsets).reshape(-1, 3)
        w = self.manipulability(shifted).reshape((*q.shape[:-1], 6))
        return (w[..., :3] - w[..., 3:]) / (2.0 * step)

    def singular_values(self, q: ArrayLike) -> Array:
        """Singular values (.., 3) of the 3x3 linear block, largest first."""
        return columns(*singular_values_p1(*self._planar(q)))

    def condition_number(self, q: ArrayLike) -> Array:
        """sigma_max / sigma_min of the linear block; inf at a singularity."""
        ops, *planar = self._planar(q)
        top, _, bottom = singular_values_p1(ops, *planar)
        return np.asarray(ops.ratio_or_inf(top, bottom))

    def forward_velocity(self, q: ArrayLike, qdot: ArrayLike) -> Array:
        """Twist (vx, vy, vz, wx, wy, wz) of the tool for joint velocities qdot."""
        _, a, b, c, d = self._planar(q)
        r1, r2, r3 = split(qdot, "qdot", like=a)[1]
        return columns(a * r1 + b * r2, c * r1 + d * r2, r3, 0.0, 0.0, r1 + r2)

    def inverse_velocity(
        self,
        q: ArrayLike,
        velocity: ArrayLike,
        *,
        method: InverseMethod = "damped",
        damping_threshold: float = DAMPING_THRESHOLD,
        max_damping_m: float = MAX_DAMPING_M,
    ) -> VelocitySolution:
        """Joint velocities (.., 3) for a linear tool velocity, with the damping used and how
        near to singular q is, all from one evaluation of the Jacobian.

        "exact" solves the 3x3 linear block and raises Singular at a singular configuration.
        "damped" is damped least squares, qdot = Jv^T (Jv Jv^T + l^2 I)^-1 v, with
        l^2 = max_damping^2 (1 - (w / threshold)^2) below the manipulability threshold and 0 above
        it, so that it equals the exact solution away from singularities.
        """
        check_inversion(method, damping_threshold, max_damping_m)
        ops, a, b, c, d = self._planar(q)
        v1, v2, v3 = split(velocity, "velocity", like=a)[1]
        det = a * d - b * c
        if method == "exact":
            if np.any(np.abs(det) < SINGULAR_MANIPULABILITY):
                index = int(np.argmin(np.abs(np.atleast_1d(det))))
                where = np.atleast_2d(configurations(q, "q"))[index]
                raise singular_error(where.tolist(), float(np.atleast_1d(det)[index]))
            damping_sq = 0.0 * det
            qdot = exact_inverse((a, b, c, d), (v1, v2, v3))
        else:
            damping_sq = damping_squared(ops, det, damping_threshold, max_damping_m)
            qdot = damped_inverse((a, b, c, d), (v1, v2, v3), damping_sq)
        top, _, bottom = singular_values_p1(ops, a, b, c, d)
        return VelocitySolution(
            qdot=columns(*qdot),
            damping_m=np.asarray(ops.sqrt(damping_sq)),
            manipulability=np.asarray(ops.abs(det)),
            condition_number=np.asarray(ops.ratio_or_inf(top, bottom)),
        )


@dataclass(frozen=True)
class VelocitySolution:
    """What inverse velocity found: qdot (.., 3) and, per configuration, the damping (m) used,
    the manipulability and the condition number (inf where singular)."""

    qdot: Array
    damping_m: Array
    manipulability: Array
    condition_number: Array


@functools.cache
def default_kinematics() -> Kinematics:
    """The kinematics of velkin's own URDF, built once."""
    return Kinematics()
