"""rrbot's closed-form velocity kinematics at one configuration, on Python floats: the PID's tool
mode, every period (a few microseconds, where the batch path's numpy cost 4 to 9 us a call on
one configuration).

Planar.at evaluates the planar block P = [[a, b], [c, d]] of the linear Jacobian blockdiag(P, 1)
once; the manipulability, the inverse velocity and the tool velocity at that configuration all
come from it. The formulas are elementwise.py's, the ones velkin.robot.kinematics.Kinematics
runs on numpy columns for a batch: the tests hold the two paths equal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal, NamedTuple

from velkin.robot.elementwise import (
    DAMPING_THRESHOLD,
    FLOATS,
    MAX_DAMPING_M,
    SINGULAR_MANIPULABILITY,
    check_inversion,
    damped_inverse,
    damping_squared,
    exact_inverse,
    planar_block,
    singular_error,
    singular_values_p1,
)

InverseMethod = Literal["exact", "damped"]
Triple = tuple[float, float, float]


class Planar(NamedTuple):
    """P at one configuration q (rad, rad, m)."""

    a: float
    b: float
    c: float
    d: float
    q: tuple[float, ...]

    @classmethod
    def at(cls, a1_m: float, a2_m: float, q: Sequence[float]) -> Planar:
        """P of links a1_m, a2_m at q."""
        values = tuple(map(float, q))
        if len(values) != 3:
            raise ValueError(f"q must have 3 values, got {len(values)}")
        return cls(*planar_block(FLOATS, a1_m, a2_m, values[0], values[1]), values)

    @property
    def manipulability(self) -> float:
        """w = |det P|."""
        return abs(self.a * self.d - self.b * self.c)

    def joint_velocity(
        self,
        velocity: Sequence[float],
        *,
        method: InverseMethod = "damped",
        damping_threshold: float = DAMPING_THRESHOLD,
        max_damping_m: float = MAX_DAMPING_M,
    ) -> Triple:
        """qdot for the tool's linear velocity (m/s), as Kinematics.inverse_velocity's."""
        check_inversion(method, damping_threshold, max_damping_m)
        v1, v2, v3 = map(float, velocity)
        a, b, c, d = self.a, self.b, self.c, self.d
        if method == "exact":
            det = a * d - b * c
            if abs(det) < SINGULAR_MANIPULABILITY:
                raise singular_error(list(self.q), det)
            return exact_inverse((a, b, c, d), (v1, v2, v3))
        damping_sq = damping_squared(FLOATS, a * d - b * c, damping_threshold, max_damping_m)
        return damped_inverse((a, b, c, d), (v1, v2, v3), damping_sq)

    def damping_m(
        self,
        *,
        method: InverseMethod = "damped",
        damping_threshold: float = DAMPING_THRESHOLD,
        max_damping_m: float = MAX_DAMPING_M,
    ) -> float:
        """The damping (m) joint_velocity inverts with: 0 for the exact method."""
        check_inversion(method, damping_threshold, max_damping_m)
        if method == "exact":
            return 0.0
        det = self.a * self.d - self.b * self.c
        return math.sqrt(damping_squared(FLOATS, det, damping_threshold, max_damping_m))

    @property
    def condition_number(self) -> float:
        """sigma_max / sigma_min of the linear block; inf at a singularity."""
        top, _, bottom = singular_values_p1(FLOATS, self.a, self.b, self.c, self.d)
        ratio: float = FLOATS.ratio_or_inf(top, bottom)
        return ratio

    def tool_velocity(self, qdot: Sequence[float]) -> Triple:
        """The tool's linear velocity (m/s) for joint velocities qdot."""
        r1, r2, r3 = qdot
        return self.a * r1 + self.b * r2, self.c * r1 + self.d * r2, float(r3)


def tool_position(a1_m: float, a2_m: float, z0_m: float, q: Sequence[float]) -> Triple:
    """The tool's position (m) at q, forward_position's closed form on floats."""
    q1, q2, q3 = q
    q12 = q1 + q2
    return (
        a1_m * math.cos(q1) + a2_m * math.cos(q12),
        a1_m * math.sin(q1) + a2_m * math.sin(q12),
        z0_m + q3,
    )
