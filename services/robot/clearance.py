"""A joint velocity made to keep every distance constraint (velkin.robot.collision's Clearance):
slowed only toward what it would hit, never along or away from it.

A reference that keeps every pair's damper is sent as it is. One that does not is replaced by the
nearest that does, within the same joint bounds (position, velocity, acceleration), nearest in
the metric the mode gives: in a tool mode |J_c (x - qdot)|^2 + e |x - qdot|^2, the tool's twist
on the commanded rows, so that the part of the twist along an obstacle is kept while the part
toward it goes; in a joint mode |x - qdot|^2 with each joint only slowed, between 0 and its asked
velocity (a jog moves no joint it did not ask for: the nearest velocity alone had turned the
xArm 6's shoulder to let a jogged elbow on). One QP (DAQP):

    minimise (x - qdot)^T H (x - qdot) / 2   subject to  lower <= x <= upper,  A x >= b

Where the acceleration bounds and a damper cannot both be met (a fast approach found late: an
obstacle added in front of the arm), the damper wins and the acceleration's bounds are dropped
(position and velocity stay); where even that fails, the joints stop as the bounds allow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from velkin.robot.collision import Clearance
from velkin.robot.diffik import QuadraticProgram, solve_daqp

Array = NDArray[np.float64]
#: e: the joint velocities' own weight beside the tool's twist ((m/rad)^2: small, so that the
#: twist comes first, and positive, so that the QP has one optimum).
JOINT_WEIGHT = 1e-4
#: How far within its bound a damper counts as binding (m/s).
BINDING_M_S = 1e-7


@dataclass(frozen=True)
class Cleared:
    """The joint velocity sent, the pairs that bind it, and whether the acceleration's bounds had
    to give way."""

    qdot: Array
    binding: tuple[str, ...]
    braked: bool = False


def keeps_every_damper(qdot: Array, clearance: Clearance) -> bool:
    """Whether qdot closes no pair faster than its damper allows (most periods: nothing to do)."""
    if not clearance.names:
        return True
    return bool((clearance.matrix @ qdot >= clearance.lower - BINDING_M_S).all())


def cleared(
    qdot: Array,
    clearance: Clearance,
    bounds: tuple[Array, Array],
    safe_bounds: tuple[Array, Array],
    metric: Array | None,
) -> Cleared:
    """qdot, or the nearest joint velocity within `bounds` (each joint's lower and upper) that
    keeps every damper; `safe_bounds` are the bounds without the acceleration's; `metric` the
    controlled rows of the tool's Jacobian (a tool mode) or None (a joint mode)."""
    if keeps_every_damper(qdot, clearance):
        return Cleared(qdot, ())
    identity = np.eye(qdot.size)
    hessian = identity if metric is None else metric.T @ metric + JOINT_WEIGHT * identity
    if metric is None:  # a joint mode: each joint only slowed, none moved that was not asked
        bounds, safe_bounds = _slowing(bounds, qdot), _slowing(safe_bounds, qdot)
    for low, high in (bounds, safe_bounds):
        qp = QuadraticProgram(
            hessian,
            -(hessian @ qdot),
            clearance.matrix,
            np.concatenate((low, clearance.lower)),
            np.concatenate((high, np.full(clearance.lower.size, np.inf))),
        )
        x = solve_daqp(qp)
        if x is not None:
            return Cleared(x, _binding(x, clearance), braked=low is safe_bounds[0])
    stopped = np.minimum(np.maximum(0.0, safe_bounds[0]), safe_bounds[1])
    return Cleared(stopped, clearance.names, braked=True)


def _slowing(bounds: tuple[Array, Array], qdot: Array) -> tuple[Array, Array]:
    """The bounds, each joint kept between 0 and its asked velocity as well."""
    low, high = bounds
    return np.maximum(low, np.minimum(qdot, 0.0)), np.minimum(high, np.maximum(qdot, 0.0))


def _binding(qdot: Array, clearance: Clearance) -> tuple[str, ...]:
    """The pairs whose damper qdot meets (within BINDING_M_S)."""
    closing = clearance.matrix @ qdot
    at = closing <= clearance.lower + BINDING_M_S
    return tuple([name for name, hit in zip(clearance.names, at.tolist(), strict=True) if hit])
