"""Inverse velocity requests: rrbot's closed form for a linear `velocity` (exact or damped), one
configuration of any chain without a batch's arrays (inverse_velocity_one.py), the inversions of
velkin.kinematics.velocity for batches."""

from __future__ import annotations

import math

import numpy as np

from velkin.kinematics.conditioning import LINEAR, axis_names, chosen_axes
from velkin.kinematics.config import KinematicsConfig
from velkin.kinematics.inverse_velocity_one import inverted_one
from velkin.kinematics.served import ServedChain
from velkin.kinematics.vectors import Array, batch, count, matching, nullable, rows_of, unbatched
from velkin.kinematics.velocity import Bounds, VelocityAnswer, VelocityTask, invert, invert_qp
from velkin.robot.diffik import SINGULAR
from velkin.robot.elementwise import Singular
from velkin.robot.kinematics import Kinematics
from velkin.schemas import kinematics as msg
from velkin.transport.rpc import ServiceError


def inverse_velocity(
    served: ServedChain, config: KinematicsConfig, q: Array, request: msg.InverseVelocityRequest
) -> msg.InverseVelocityReply:
    """qdot for the request's twist or velocity at q (N,) or (M, N)."""
    linear = request.velocity is not None
    axes = chosen_axes(request.axes, LINEAR if linear else served.default_axes)
    if served.closed is not None and linear and axes == LINEAR and request.method != "qp":
        return _closed_form(served.closed, config, q, request)
    if q.ndim == 1 and (one := inverted_one(served, config, q, request, axes)) is not None:
        return one
    return inverted(served, config, q, request, axes)


def inverted(
    served: ServedChain,
    config: KinematicsConfig,
    q: Array,
    request: msg.InverseVelocityRequest,
    axes: tuple[str, ...],
) -> msg.InverseVelocityReply:
    """Any method on any chain, for one configuration or a batch, on the controlled `axes`."""
    task = VelocityTask(
        jacobian=served.jacobians(q),
        twist=_twist(request, q),
        axes=axes,
        q=batch(q),
        singular_threshold=config.singular_threshold,
        max_damping=config.max_damping_m,
    )
    if request.method == "qp":
        answer = invert_qp(task, _bounds(served, request, q))
    else:
        answer = invert(task, request.method)
    return _reply(answer, request.method, axes, q)


def _twist(request: msg.InverseVelocityRequest, q: Array) -> Array:
    """The request's twist (M, 6); a `velocity` is the twist (velocity, 0, 0, 0)."""
    if request.velocity is not None:
        linear = rows_of(request.velocity)
        six = np.concatenate([linear, np.zeros((*linear.shape[:-1], 3))], axis=-1)
        return matching(six, "velocity", q)
    assert request.twist is not None  # the request's __post_init__ holds one of the two
    return matching(rows_of(request.twist), "twist", q)


def _bounds(served: ServedChain, request: msg.InverseVelocityRequest, q: Array) -> Bounds:
    """The URDF's position and velocity limits, the request's acceleration limits, if any."""
    joints = len(served.joint_names)
    acceleration = None
    if request.acceleration_limit is not None:
        acceleration = served.joint_rows(request.acceleration_limit, "acceleration_limit")
    previous = np.zeros((count(q), joints))
    if request.qdot_prev is not None:
        rows = served.joint_rows(request.qdot_prev, "qdot_prev")
        previous = matching(rows, "qdot_prev", q)
    return Bounds(limits=served.qp_limits(acceleration), dt_s=request.dt_s, qdot_prev=previous)


def _reply(
    answer: VelocityAnswer, method: msg.InverseMethod, axes: tuple[str, ...], q: Array
) -> msg.InverseVelocityReply:
    batched, measure = q.ndim == 2, answer.conditioning
    return msg.InverseVelocityReply(
        qdot=unbatched(answer.qdot, batched),
        condition_number=nullable(unbatched(measure.condition_number, batched)),
        manipulability=unbatched(measure.manipulability, batched),
        damped=(answer.damping > 0.0).tolist() if batched else bool(answer.damping[0] > 0.0),
        damping=unbatched(answer.damping, batched),
        method=method,
        axes=axis_names(axes),
        scale=unbatched(answer.scale, batched),
        residual=unbatched(answer.residual, batched),
        active=unbatched(answer.active, batched),
        q=q.tolist(),
    )


def _closed_form(
    kinematics: Kinematics, config: KinematicsConfig, q: Array, request: msg.InverseVelocityRequest
) -> msg.InverseVelocityReply:
    assert request.velocity is not None  # and the method is exact or damped
    assert request.method != "qp"
    if q.ndim == 1 and not isinstance(request.velocity[0], list):
        one = [float(v) for v in request.velocity]  # type: ignore[arg-type]  # flat: checked
        return _closed_form_one(kinematics, config, q.tolist(), one, request)
    velocity = matching(rows_of(request.velocity), "velocity", q)
    try:
        solution = kinematics.inverse_velocity(
            q,
            velocity if q.ndim == 2 else velocity[0],
            method=request.method,
            damping_threshold=config.damping_threshold,
            max_damping_m=config.max_damping_m,
        )
    except (Singular, ValueError) as error:
        raise ServiceError(str(error)) from None
    residual = velocity - batch(kinematics.forward_velocity(q, solution.qdot))[:, :3]
    damped = np.atleast_1d(solution.damping_m > 0.0)
    batched = q.ndim == 2
    return msg.InverseVelocityReply(
        qdot=solution.qdot.tolist(),
        condition_number=nullable(solution.condition_number),
        manipulability=solution.manipulability.tolist(),
        damped=(solution.damping_m > 0.0).tolist(),
        damping=solution.damping_m.tolist(),
        method=request.method,
        axes=axis_names(LINEAR),
        scale=[1.0] * count(q) if batched else 1.0,
        residual=unbatched(residual, batched),
        active=unbatched([[SINGULAR] if d else [] for d in damped.tolist()], batched),
        q=q.tolist(),
    )


def _closed_form_one(
    kinematics: Kinematics,
    config: KinematicsConfig,
    q: list[float],
    velocity: list[float],
    request: msg.InverseVelocityRequest,
) -> msg.InverseVelocityReply:
    """_closed_form for one configuration, on Python floats (velkin.robot.scara_floats): the
    same formulas and the same reply, without a batch's arrays (a client's query for one arm
    pose: 10 us in one process, where numpy's glue made it 15)."""
    assert request.method != "qp"
    at, method = kinematics.at(q), request.method
    thresholds = {
        "damping_threshold": config.damping_threshold,
        "max_damping_m": config.max_damping_m,
    }
    try:
        qdot = list(at.joint_velocity(velocity, method=method, **thresholds))
    except (Singular, ValueError) as error:
        raise ServiceError(str(error)) from None
    twist = at.tool_velocity(qdot)
    damping = at.damping_m(method=method, **thresholds)
    condition = at.condition_number
    return msg.InverseVelocityReply(
        qdot=qdot,
        condition_number=condition if math.isfinite(condition) else None,
        manipulability=at.manipulability,
        damped=damping > 0.0,
        damping=damping,
        method=request.method,
        axes=axis_names(LINEAR),
        scale=1.0,
        residual=[wanted - got for wanted, got in zip(velocity, twist[:3], strict=True)],
        active=[SINGULAR] if damping > 0.0 else [],
        q=q,
    )
