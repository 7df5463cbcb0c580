"""The chain a kinematics service serves: its model, the kinematics of any chain, and the closed
form where the chain has rrbot's structure (velkin.robot.kinematics recognises it).

Which engine answers: the closed form where there is one; otherwise one configuration goes to
Pinocchio (velkin.robot.rigid_body: 3 us for a Jacobian, where velkin's numpy spent about 100 on
a batch of one), and a batch to velkin's vectorised numpy (velkin.robot.chain_kinematics: one
walk of the chain for the whole batch)."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from velkin.kinematics.conditioning import default_axes
from velkin.kinematics.vectors import Array, joint_rows
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.joint_bounds import JointLimits
from velkin.robot.kinematics import Kinematics
from velkin.robot.model import RobotModel
from velkin.robot.rigid_body import RigidBody
from velkin.transport.rpc import ServiceError


def _limits(model: RobotModel, acceleration: Array) -> JointLimits:
    return JointLimits(
        lower=np.array(model.position_lower),
        upper=np.array(model.position_upper),
        velocity=np.array(model.velocity_limits),
        acceleration=acceleration,
        names=tuple(model.joint_names),
    )


def closed_form(model: RobotModel) -> Kinematics | None:
    """The closed form of an R-R-P chain with vertical axes (rrbot's), None for any other."""
    try:
        return Kinematics(model)
    except ValueError:
        return None


@dataclass(frozen=True)
class ServedChain:
    """What every handler needs to know about the chain."""

    model: RobotModel
    chain: ChainKinematics
    closed: Kinematics | None
    one: RigidBody  # one configuration at a time, on any thread (a Data per thread)

    @classmethod
    def of(cls, model: RobotModel) -> ServedChain:
        return cls(model, ChainKinematics(model), closed_form(model), RigidBody(model))

    @property
    def joint_names(self) -> list[str]:
        return self.model.joint_names

    def limits(self, acceleration: Array | None = None) -> JointLimits:
        """The URDF's position and velocity limits, with these acceleration limits (none: no
        acceleration limit); built once for the common case, without acceleration limits."""
        if acceleration is None:
            return self._unaccelerated
        return _limits(self.model, acceleration)

    def qp_limits(self, acceleration: Array | None = None) -> JointLimits:
        """limits(acceleration) for a qp request, or ServiceError where the URDF's will not do."""
        try:
            return self.limits(acceleration)
        except ValueError as error:
            raise ServiceError(f"qp cannot use the URDF's limits: {error}") from None

    @functools.cached_property
    def _unaccelerated(self) -> JointLimits:
        return _limits(self.model, np.full(len(self.model.joints), np.inf))

    @property
    def default_axes(self) -> tuple[str, ...]:
        """The rows controlled unless a request names them (velkin.kinematics.conditioning)."""
        return default_axes(self.chain.dof)

    def joint_rows(self, values: Sequence[Any], name: str) -> Array:
        """A value per joint (N,) or a batch (M, N), or ServiceError naming the joints."""
        return joint_rows(values, name, self.joint_names)

    def forward_position(self, q: Array) -> tuple[Array, Array]:
        """Tool position (.., 3) and world_from_tool (.., 4, 4)."""
        if self.closed is None and q.ndim == 1:
            pose = self.one.tool_pose(q)
            return pose[:3, 3].copy(), pose
        return (self.closed or self.chain).forward_position(q)

    def jacobian(self, q: Array) -> Array:
        """(.., 6, N), rows vx..wz, in the base frame at the tool origin."""
        if self.closed is not None:
            return self.closed.jacobian(q)
        return self.one.jacobian(q) if q.ndim == 1 else self.chain.jacobian(q)

    def jacobians(self, q: Array) -> Array:
        """(M, 6, N) for one configuration (M = 1) or a batch."""
        return self.jacobian(q)[None] if q.ndim == 1 else self.jacobian(q)
