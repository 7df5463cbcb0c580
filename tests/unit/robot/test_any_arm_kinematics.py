"""Kinematics of any serial arm against two independent implementations, Pinocchio and pybullet,
at 1000 random configurations within the limits of rrbot, the Panda, the iiwa and the xArm 6.

Measured here: against Pinocchio, forward kinematics (position and rotation) and the Jacobian
agree to about 1e-15. Against pybullet, its Jacobian (calculateJacobian) agrees to about 1e-15;
its link frames (getLinkState) only to about 1.2e-7 m and 5e-7 in rotation (single-precision
there), so those are held to 1e-6.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from mimic_arm import mimic_rrbot
from pinocchio_reference import (
    Array,
    configurations,
    pinocchio_reference,
    rotation_from_quaternion,
)
from pybullet_reference import pybullet_reference

from velkin.robot.catalog import load_model
from velkin.robot.chain_kinematics import ChainKinematics, quaternion_from_matrix
from velkin.robot.kinematics import default_kinematics
from velkin.robot.model import RobotModel, load_robot

ROBOTS = ("rrbot", "panda", "iiwa", "xarm6")
EXACT = 1e-9  # Pinocchio, and pybullet's Jacobian
PYBULLET_FRAMES = 1e-6  # pybullet's link frames (measured about 1.2e-7 m, 5e-7 rotation)


@dataclass(frozen=True)
class Case:
    model: RobotModel
    q: Array
    poses: Array
    jacobians: Array


@pytest.fixture(scope="module", params=ROBOTS)
def case(request: pytest.FixtureRequest) -> Case:
    model = load_model(request.param)
    kinematics = ChainKinematics(model)
    q = configurations(model)
    return Case(model, q, kinematics.tool_pose(q), kinematics.jacobian(q))


def worst(a: Array, b: Array) -> float:
    return float(np.max(np.abs(a - b)))


def test_forward_kinematics_and_jacobian_match_pinocchio(case: Case) -> None:
    reference = pinocchio_reference(case.model, case.q)
    assert worst(case.poses[:, :3, 3], reference.poses[:, :3, 3]) <= EXACT
    assert worst(case.poses[:, :3, :3], reference.poses[:, :3, :3]) <= EXACT
    assert worst(case.jacobians, reference.jacobians) <= EXACT


def test_the_one_configuration_path_matches_pinocchio(case: Case) -> None:
    """One configuration at a time (every control period) takes a path of its own."""
    kinematics = ChainKinematics(case.model)
    q = case.q[:200]
    reference = pinocchio_reference(case.model, q)
    walked = [kinematics.pose_and_jacobian(row) for row in q]
    assert worst(np.stack([pose for pose, _ in walked]), reference.poses) <= EXACT
    assert worst(np.stack([jacobian for _, jacobian in walked]), reference.jacobians) <= EXACT


def test_jacobian_and_link_frames_match_pybullet(case: Case, tmp_path: Path) -> None:
    reference = pybullet_reference(case.model, case.q, tmp_path)
    assert worst(case.jacobians, reference.jacobians) <= EXACT
    assert worst(case.poses[:, :3, 3], reference.poses[:, :3, 3]) <= PYBULLET_FRAMES
    assert worst(case.poses[:, :3, :3], reference.poses[:, :3, :3]) <= PYBULLET_FRAMES


def test_orientation_is_the_tool_rotation_as_a_quaternion(case: Case) -> None:
    quaternion = ChainKinematics(case.model).orientation(case.q)
    assert np.all(quaternion[:, 3] >= 0.0)
    assert np.allclose(np.linalg.norm(quaternion, axis=1), 1.0, atol=1e-15)
    assert worst(rotation_from_quaternion(quaternion), case.poses[:, :3, :3]) <= 1e-14


@pytest.mark.parametrize(
    ("axis", "angle"),
    [((1, 0, 0), np.pi), ((0, 1, 0), np.pi), ((0, 0, 1), np.pi), ((1, 1, 1), 3.1), ((0, 0, 1), 0)],
)
def test_quaternions_near_a_half_turn_and_at_none(axis: tuple[int, int, int], angle: float) -> None:
    unit = np.array(axis, dtype=np.float64) / np.linalg.norm(axis)
    expected = np.array([*(np.sin(angle / 2) * unit), np.cos(angle / 2)])
    rotation = rotation_from_quaternion(expected[None, :])[0]
    assert np.allclose(quaternion_from_matrix(rotation), expected, atol=1e-15)


def test_one_matrix_gives_the_batchs_quaternion(case: Case) -> None:
    """The tool stream's one-matrix path (floats) is the batch path's rule, to the last bit."""
    rotations = case.poses[:, :3, :3]
    batch = quaternion_from_matrix(rotations)
    one = np.array([quaternion_from_matrix(rotation) for rotation in rotations])
    assert np.array_equal(one, batch)


def test_the_generic_kinematics_equal_rrbots_closed_form() -> None:
    closed = default_kinematics()
    generic = ChainKinematics(load_robot())
    q = configurations(generic.model)
    position, transform = closed.forward_position(q)
    generic_position, generic_transform = generic.forward_position(q)
    assert worst(generic_position, position) <= 1e-12
    assert worst(generic_transform, transform) <= 1e-12
    assert worst(generic.jacobian(q), closed.jacobian(q)) <= 1e-12


def test_one_configuration_and_a_batch_agree() -> None:
    kinematics = ChainKinematics(load_model("panda"))
    q = configurations(kinematics.model, count=4)
    assert kinematics.jacobian(q).shape == (4, 6, 7)
    assert kinematics.tool_pose(q).shape == (4, 4, 4)
    assert kinematics.orientation(q).shape == (4, 4)
    for function in (kinematics.jacobian, kinematics.tool_pose, kinematics.orientation):
        # one configuration takes a walk of its own (faster for one): equal to rounding
        assert np.allclose(np.stack([function(row) for row in q]), function(q), atol=1e-12)
    position, pose = kinematics.forward_position(q[0])
    assert position.shape == (3,)
    assert np.array_equal(pose[:3, 3], position)


def test_shapes_that_do_not_fit_are_refused() -> None:
    kinematics = ChainKinematics(load_model("iiwa"))
    with pytest.raises(ValueError, match=r"shape \(7,\) or \(N, 7\)"):
        kinematics.jacobian(np.zeros(6))
    with pytest.raises(ValueError, match="shape"):
        kinematics.tool_pose(np.zeros((2, 2, 7)))


def test_a_chain_from_another_base_to_another_tool_matches_pinocchio() -> None:
    model = load_model("panda", base="panda_link2", tool="panda_grasptarget")
    q = configurations(model)
    kinematics = ChainKinematics(model)
    reference = pinocchio_reference(model, q)
    assert worst(kinematics.tool_pose(q), reference.poses) <= EXACT
    assert worst(kinematics.jacobian(q), reference.jacobians) <= EXACT


def test_a_locked_joint_on_the_chain_moves_the_tool_to_its_locked_position() -> None:
    """A mimic joint on the path is locked at 0 clamped into its limits: here 0.3."""
    model = mimic_rrbot()
    assert model.joint_names == ["joint1", "joint3"]
    assert model.locked_positions == {"joint2": 0.3}
    q = configurations(model)
    reference = pinocchio_reference(model, q)
    assert worst(ChainKinematics(model).tool_pose(q), reference.poses) <= EXACT
    assert worst(ChainKinematics(model).jacobian(q), reference.jacobians) <= EXACT
