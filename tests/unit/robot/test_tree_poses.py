"""Every link of every arm velkin knows, placed by the URDF tree's joint transforms (what /tf
carries, to Foxglove and ROS 2), against Pinocchio's forward kinematics of the same URDF."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from foxglove_checks import matrix
from pinocchio_reference import configurations, joint_values, pinocchio_configuration

from velkin.robot.catalog import load_model, robot_names
from velkin.robot.tree_poses import TreePoses

TOLERANCE = 1e-9


@pytest.mark.parametrize("robot", robot_names())
def test_every_link_is_where_pinocchio_puts_it(robot: str) -> None:
    model = load_model(robot)
    tree = TreePoses(model)
    q = configurations(model, 50)
    poses = tree.poses(q)
    body = pin.buildModelFromXML(model.urdf_text)
    data = body.createData()
    largest = 0.0
    for row in range(len(q)):
        x = pinocchio_configuration(body, joint_values(model, q[row]))
        pin.framesForwardKinematics(body, data, x)
        world = {tree.joints[0].parent: np.eye(4)}
        for joint, (translations, rotations) in zip(tree.joints, poses, strict=True):
            transform = {
                "translation": dict(zip("xyz", translations[row], strict=True)),
                "rotation": dict(zip("xyzw", rotations[row], strict=True)),
            }
            world[joint.child] = world[joint.parent] @ matrix(transform)
        for link, placed in world.items():
            expected = data.oMf[body.getFrameId(link, pin.FrameType.BODY)].homogeneous
            largest = max(largest, float(np.max(np.abs(placed - expected))))
    print(f"\n{robot}: {len(world)} links, largest difference from Pinocchio {largest:.2e}")
    assert len(world) == len(model.links)
    assert largest <= TOLERANCE
