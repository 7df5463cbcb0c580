"""Inverse velocity for one configuration (N,) and one twist, on any chain: every method, with
the same arithmetic, reply and errors as the batch path (inverse_velocity.inverted, to the byte:
tests/unit/kinematics/test_inverse_velocity_one.py), without a batch's arrays of one row, their
broadcasts and the conditioning's array arithmetic (a client's query of one pose:
benchmarks/any_arm_kinematics.py)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from velkin.kinematics.conditioning import axis_names, row_indices
from velkin.kinematics.config import KinematicsConfig
from velkin.kinematics.served import ServedChain
from velkin.kinematics.vectors import Array
from velkin.kinematics.velocity import check_exact
from velkin.robot.diffik import SINGULAR, Problem, solve_qp
from velkin.robot.elementwise import SINGULAR_MANIPULABILITY
from velkin.schemas import kinematics as msg
from velkin.transport.rpc import ServiceError


class _Query(NamedTuple):
    """One configuration's request, and what it is asked of."""

    served: ServedChain
    config: KinematicsConfig
    q: Array  # (N,)
    request: msg.InverseVelocityRequest
    axes: tuple[str, ...]  # the controlled rows
    twist: list[float]  # (6,): a `velocity` is (velocity, 0, 0, 0)


def inverted_one(
    served: ServedChain,
    config: KinematicsConfig,
    q: Array,
    request: msg.InverseVelocityRequest,
    axes: tuple[str, ...],
) -> msg.InverseVelocityReply | None:
    """The reply for one configuration; None where a row is given as a batch (of one): the
    general path says how that fits q."""
    twist = _one_twist(request)
    previous = request.qdot_prev
    if twist is None or (previous is not None and isinstance(previous[0], list)):
        return None
    query = _Query(served, config, q, request, axes, twist)
    return _qp_one(query) if request.method == "qp" else _plain_one(query)


def _one_twist(request: msg.InverseVelocityRequest) -> list[float] | None:
    """The request's one twist (6); a `velocity` is (velocity, 0, 0, 0); None for a batch."""
    given = request.twist if request.twist is not None else request.velocity
    assert given is not None  # the request's __post_init__ holds one of twist and velocity
    values = [float(v) for v in given if not isinstance(v, list)]
    if len(values) != len(given):  # the schema holds given flat or nested
        return None
    return values + ([] if request.twist is not None else [0.0, 0.0, 0.0])


def _damping(smallest: float, config: KinematicsConfig) -> float:
    """conditioning.damping_for on one smallest singular value."""
    ratio = min(smallest / config.singular_threshold, 1.0)
    return config.max_damping_m * math.sqrt(1.0 - ratio * ratio)


def _plain_one(query: _Query) -> msg.InverseVelocityReply:
    """velocity.invert (exact or damped) for one configuration, operation by operation."""
    served, config, q, request, axes, twist = query
    rows = row_indices(axes)
    controlled, velocity = served.jacobian(q)[rows, :], np.array(twist)[rows]
    u, sigma, vt = np.linalg.svd(controlled, full_matrices=False)
    smallest = float(sigma[-1])
    if request.method == "exact":
        check_exact(controlled.shape[0], controlled.shape[1], axes, q, smallest)
        damping = 0.0
    else:
        damping = _damping(smallest, config)
    denominator = sigma * sigma + damping * damping  # as velocity.least_squares
    gain = np.divide(sigma, denominator, out=np.zeros_like(sigma), where=denominator > 0.0)
    qdot = np.einsum("kn,k->n", vt, gain * np.einsum("rk,r->k", u, velocity))
    residual = velocity - np.einsum("rn,n->r", controlled, qdot)
    near = [SINGULAR] if smallest < config.singular_threshold else []
    return _reply(query, (qdot, residual, 1.0), (sigma, damping), active=near)


def _qp_one(query: _Query) -> msg.InverseVelocityReply:
    """velocity.invert_qp for one configuration: the same Problem and solve, and the damping
    the batch path reports from the QP's own singular values."""
    solution = solve_qp(_one_problem(query))
    sigma = solution.singular_values
    solved = (solution.qdot, solution.residual, float(solution.scale))
    conditioning = (sigma, _damping(float(sigma[-1]), query.config))
    return _reply(query, solved, conditioning, active=list(solution.active))


def _one_problem(query: _Query) -> Problem:
    """The QP's problem for one configuration and one twist, as invert_qp makes it (and its
    refusals, in the batch path's order: acceleration limits, qdot_prev, the URDF's limits)."""
    served, config, q, request, axes, twist = query
    acceleration = None
    if request.acceleration_limit is not None:
        acceleration = served.joint_rows(request.acceleration_limit, "acceleration_limit")
    previous = request.qdot_prev
    qdot_prev = np.zeros(q.size) if previous is None else served.joint_rows(previous, "qdot_prev")
    limits = served.qp_limits(acceleration)
    try:
        return Problem(
            jacobian=served.jacobian(q),
            twist=np.array(twist, dtype=np.float64),
            axes=axes,
            q=q,
            qdot_prev=qdot_prev,
            dt_s=request.dt_s,
            limits=limits,
            damping=config.max_damping_m,
            singular_threshold=config.singular_threshold,
        )
    except ValueError as error:
        raise ServiceError(f"qp: {error}") from None


def _reply(
    query: _Query,
    solved: tuple[Array, Array, float],
    conditioning: tuple[Array, float],
    *,
    active: list[str],
) -> msg.InverseVelocityReply:
    """The reply of one configuration: qdot, residual and scale, the controlled rows' singular
    values and the damping, and what held qdot back (the plain inversions: the singularity)."""
    (qdot, residual, scale), (sigma, damping) = solved, conditioning
    largest, smallest = float(sigma[0]), float(sigma[-1])
    return msg.InverseVelocityReply(
        qdot=qdot.tolist(),
        condition_number=largest / smallest if smallest > SINGULAR_MANIPULABILITY else None,
        manipulability=float(np.prod(sigma)),
        damped=damping > 0.0,
        damping=damping,
        method=query.request.method,
        axes=axis_names(query.axes),
        scale=scale,
        residual=residual.tolist(),
        active=active,
        q=query.q.tolist(),
    )
