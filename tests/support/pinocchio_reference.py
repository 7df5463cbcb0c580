"""Pinocchio's view of an arm: the independent reference the kinematics tests compare with."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from velkin.robot.model import RobotModel

Array = NDArray[np.float64]
SAMPLES = 1000  # configurations per arm


@dataclass(frozen=True)
class Reference:
    """Tool poses (M, 4, 4) and Jacobians (M, 6, N) from an implementation other than velkin's."""

    poses: Array
    jacobians: Array


def configurations(model: RobotModel, count: int = SAMPLES, seed: int = 500) -> Array:
    """Random configurations within the limits (continuous joints over one turn)."""
    low = np.maximum(model.position_lower, -np.pi)
    high = np.minimum(model.position_upper, np.pi)
    return np.random.default_rng(seed).uniform(low, high, size=(count, len(low)))


def joint_values(model: RobotModel, q: Array) -> dict[str, float]:
    """Every movable joint's value by name: the chain's from q, the locked ones' held."""
    return {**model.locked_positions, **dict(zip(model.joint_names, q.tolist(), strict=True))}


def pinocchio_configuration(body: Any, values: dict[str, float]) -> Array:
    """Pinocchio's configuration vector of a model's joints at `values` (by name)."""
    x: Array = pin.neutral(body)
    for index in range(1, body.njoints):
        joint, value = body.joints[index], values[body.names[index]]
        if joint.nq == 2:  # continuous: (cos, sin)
            x[joint.idx_q : joint.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            x[joint.idx_q] = value
    return x


def pinocchio_reference(model: RobotModel, q: Array) -> Reference:
    """Base-frame tool poses and base-frame Jacobians at the tool origin, from Pinocchio."""
    body = pin.buildModelFromXML(model.urdf_text)
    data = body.createData()
    tool = body.getFrameId(model.tool_link, pin.FrameType.BODY)
    base = body.getFrameId(model.base_link, pin.FrameType.BODY)
    columns = [body.joints[body.getJointId(name)].idx_v for name in model.joint_names]
    poses, jacobians = [], []
    for row in q:
        x = pinocchio_configuration(body, joint_values(model, row))
        pin.computeJointJacobians(body, data, x)
        pin.framesForwardKinematics(body, data, x)
        world_from_base = data.oMf[base].homogeneous
        rotation = np.kron(np.eye(2), world_from_base[:3, :3].T)
        jacobian = pin.getFrameJacobian(body, data, tool, pin.LOCAL_WORLD_ALIGNED)
        poses.append(np.linalg.inv(world_from_base) @ data.oMf[tool].homogeneous)
        jacobians.append(rotation @ jacobian[:, columns])
    return Reference(np.array(poses), np.array(jacobians))


def rotation_from_quaternion(quaternion: Array) -> Array:
    """(M, 3, 3) from x, y, z, w, written out independently of velkin."""
    x, y, z, w = quaternion.T
    return np.stack(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    ).transpose(2, 0, 1)
