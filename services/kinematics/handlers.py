"""The five queries of the kinematics service, for any serial chain; a chain of rrbot's
structure keeps its closed form (and every field's meaning), any other is served generically."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from velkin.kinematics.conditioning import LINEAR, axis_names, chosen_axes, conditioning, rows
from velkin.kinematics.config import KinematicsConfig
from velkin.kinematics.inverse_position import inverse_position
from velkin.kinematics.inverse_velocity import inverse_velocity
from velkin.kinematics.served import ServedChain
from velkin.kinematics.vectors import Array, matching, nullable
from velkin.robot.chain_kinematics import quaternion_from_matrix
from velkin.robot.kinematics import condition_from_singular_values
from velkin.robot.model import RobotModel
from velkin.schemas import kinematics as msg
from velkin.transport.rpc import ServiceError


class KinematicsHandlers:
    """The five queries, answered from the library; q defaults to the latest joint state."""

    def __init__(
        self,
        config: KinematicsConfig,
        latest: Callable[[], list[float] | None],
        model: RobotModel | None = None,
    ) -> None:
        self.config = config
        self.latest = latest
        self.served = ServedChain.of(model or config.robot.model())

    def _q(self, q: list[Any] | None) -> Array:
        if q is None:
            q = self.latest()
            if q is None:
                raise ServiceError(
                    "no joint state yet: give `q`, or start the simulator (it publishes "
                    "sim/joint_states)"
                )
        return self.served.joint_rows(q, "q")

    def forward_position(self, request: msg.ForwardPositionRequest) -> msg.ForwardPositionReply:
        q = self._q(request.q)
        position, world_from_tool = self.served.forward_position(q)
        return msg.ForwardPositionReply(
            position=position.tolist(),
            world_from_tool=world_from_tool.tolist(),
            orientation=quaternion_from_matrix(world_from_tool[..., :3, :3]).tolist(),
            q=q.tolist(),
        )

    def inverse_position(self, request: msg.InversePositionRequest) -> msg.InversePositionReply:
        return inverse_position(self.served, request)

    def jacobian(self, request: msg.JacobianRequest) -> msg.JacobianReply:
        q = self._q(request.q)
        axes = chosen_axes(request.axes, self.served.default_axes)
        jacobian, closed = self.served.jacobian(q), self.served.closed
        if closed is not None and axes == LINEAR:  # the closed form's, as it always was
            sigma, manipulability = closed.singular_values(q), closed.manipulability(q)
        else:
            measure = conditioning(rows(jacobian if q.ndim == 2 else jacobian[None], axes))
            sigma = measure.singular_values if q.ndim == 2 else measure.singular_values[0]
            manipulability = measure.manipulability if q.ndim == 2 else measure.manipulability[0]
        return msg.JacobianReply(
            jacobian=jacobian.tolist(),
            manipulability=manipulability.tolist(),
            condition_number=nullable(condition_from_singular_values(sigma)),
            singular_values=sigma.tolist(),
            axes=axis_names(axes),
            q=q.tolist(),
        )

    def forward_velocity(self, request: msg.ForwardVelocityRequest) -> msg.ForwardVelocityReply:
        q = self._q(request.q)
        qdot = matching(self.served.joint_rows(request.qdot, "qdot"), "qdot", q)
        if self.served.closed is not None:
            twist = self.served.closed.forward_velocity(q, qdot if q.ndim == 2 else qdot[0])
        else:
            twist = np.einsum("mij,mj->mi", self.served.jacobians(q), qdot)
            twist = twist if q.ndim == 2 else twist[0]
        return msg.ForwardVelocityReply(twist=twist.tolist(), q=q.tolist())

    def inverse_velocity(self, request: msg.InverseVelocityRequest) -> msg.InverseVelocityReply:
        return inverse_velocity(self.served, self.config, self._q(request.q), request)
