"""pybullet's poses and Jacobians of a model's tool: an independent check of velkin's kinematics
(tests/unit/robot/test_any_arm_kinematics.py, test_rigid_body.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet
from pinocchio_reference import Array, Reference, joint_values

from velkin.robot.catalog import loadable_urdf
from velkin.robot.model import RobotModel


def pybullet_reference(model: RobotModel, q: Array, folder: Path) -> Reference:
    """World-frame link frames (getLinkState) and Jacobians at the link origin, from pybullet,
    which loads the URDF with its meshes made absolute (so from another folder). pybullet's
    frames are the root link's: the model's base must be the root."""
    path = folder / f"{model.name}.urdf"
    path.write_text(loadable_urdf(model), encoding="utf-8")
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(path), useFixedBase=True, physicsClientId=client)
        infos = [
            pybullet.getJointInfo(body, i, physicsClientId=client)
            for i in range(pybullet.getNumJoints(body, physicsClientId=client))
        ]
        tool = next(i for i, info in enumerate(infos) if info[12].decode() == model.tool_link)
        # pybullet's configuration: every non-fixed joint in index order, locked ones included.
        movable = [info for info in infos if info[2] != pybullet.JOINT_FIXED]
        names = [info[1].decode() for info in movable]
        columns = [names.index(name) for name in model.joint_names]
        poses, jacobians = [], []
        for row in q:
            values = joint_values(model, row)
            for info, name in zip(movable, names, strict=True):
                pybullet.resetJointState(body, info[0], values[name], physicsClientId=client)
            state = pybullet.getLinkState(
                body, tool, computeForwardKinematics=True, physicsClientId=client
            )
            pose = np.eye(4)
            pose[:3, :3] = np.reshape(pybullet.getMatrixFromQuaternion(state[5]), (3, 3))
            pose[:3, 3] = state[4]  # the URDF link frame, not the inertial one ([0])
            at = [values[name] for name in names]
            zero = [0.0] * len(at)
            # localPosition is taken in the URDF link frame (checked: not the inertial frame).
            linear, angular = pybullet.calculateJacobian(
                body, tool, [0.0, 0.0, 0.0], at, zero, zero, physicsClientId=client
            )
            poses.append(pose)
            jacobians.append(np.vstack([linear, angular])[:, columns])
    finally:
        pybullet.disconnect(physicsClientId=client)
    return Reference(np.array(poses), np.array(jacobians))
