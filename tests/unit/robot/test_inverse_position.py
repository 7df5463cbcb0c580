"""Numerical inverse position kinematics of any arm (velkin.robot.inverse_position).

Targets are forward kinematics of random configurations within the limits (fixed seeds); each
solution is checked by Pinocchio's forward kinematics, an implementation other than the one the
solver iterates on, and against the joint limits; rrbot's solutions against its closed form.
"""

from __future__ import annotations

import functools
import re

import numpy as np
import pinocchio as pin
import pytest
from numpy.typing import NDArray
from pinocchio_reference import pinocchio_reference

from velkin.robot.catalog import load_model
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.inverse_position import (
    DISTINCT,
    InverseSolution,
    quaternion_matrix,
    rotation_vector,
    seed_configurations,
    solve_inverse_position,
    wrap,
)
from velkin.robot.kinematics import default_kinematics
from velkin.robot.model import RobotModel

Array = NDArray[np.float64]
ARMS = ("panda", "iiwa", "xarm6")
TARGETS = 3  # random reachable targets per robot and kind
TOLERANCE_M = 1e-6
TOLERANCE_RAD = 1e-6
CHECK = 1.01  # Pinocchio's check of the tolerance, with room for rounding


@functools.cache
def arm(name: str) -> tuple[RobotModel, ChainKinematics]:
    model = load_model(name)
    return model, ChainKinematics(model)


def pinocchio_pose(model: RobotModel, q: Array) -> Array:
    """The tool's pose (4, 4) in the base frame at q, from Pinocchio."""
    pose: Array = pinocchio_reference(model, q[None]).poses[0]
    return pose


def targets(name: str, seed: int) -> Array:
    """TARGETS random configurations within the limits (not the solver's own seeds)."""
    model, _ = arm(name)
    return seed_configurations(model, TARGETS + 1, seed)[1:]


def check_solutions(
    model: RobotModel, result: InverseSolution, position: Array, rotation: Array | None
) -> None:
    """Found; each solution at the target (by Pinocchio) and within the limits; all distinct."""
    assert result.found, result.reason
    assert result.reason is None
    for q in result.solutions:
        assert model.outside_limits(q.tolist()) is None
        pose = pinocchio_pose(model, q)
        assert np.linalg.norm(pose[:3, 3] - position) <= CHECK * TOLERANCE_M
        if rotation is not None:
            angle = np.linalg.norm(pin.log3(rotation @ pose[:3, :3].T))
            assert angle <= CHECK * TOLERANCE_RAD
    continuous = np.array([t == "continuous" for t in model.joint_types])
    for i, a in enumerate(result.solutions):
        for b in result.solutions[i + 1 :]:
            difference = np.where(continuous, wrap(a - b), a - b)
            assert np.max(np.abs(difference)) > DISTINCT


@pytest.mark.parametrize("name", [*ARMS, "rrbot"])
def test_reachable_positions_are_solved_within_the_limits(name: str) -> None:
    model, kinematics = arm(name)
    for q in targets(name, seed=11):
        position = kinematics.forward_position(q)[0]
        result = solve_inverse_position(kinematics, model, position)
        check_solutions(model, result, position, None)


@pytest.mark.parametrize("name", [*ARMS, "rrbot"])
def test_reachable_poses_are_solved_within_the_limits(name: str) -> None:
    model, kinematics = arm(name)
    for q in targets(name, seed=12):
        pose = kinematics.tool_pose(q)
        orientation = kinematics.orientation(q)
        result = solve_inverse_position(kinematics, model, pose[:3, 3], orientation)
        check_solutions(model, result, pose[:3, 3], pose[:3, :3])


def stated_distances(reason: str) -> list[float]:
    """The numbers before 'm' and 'rad' in "... came is D m (and A rad) away"."""
    found = re.search(r"came is ([0-9.e+-]+) m(?: and ([0-9.e+-]+) rad)? away", reason)
    assert found is not None, reason
    return [float(g) for g in found.groups() if g is not None]


def test_a_position_out_of_reach_has_no_solution_and_says_how_far() -> None:
    model, kinematics = arm("panda")
    result = solve_inverse_position(kinematics, model, [3.0, 0.0, 0.3])
    assert not result.found
    assert result.solutions.shape == (0, 7)
    assert result.reason is not None
    assert "position [3, 0, 0.3] m is out of reach" in result.reason
    (distance,) = stated_distances(result.reason)
    # As near as 20000 random configurations within the limits come (about 2.15 m), to the
    # three digits the reason gives.
    reached = kinematics.forward_position(seed_configurations(model, 20000, 3))[0]
    nearest = float(np.min(np.linalg.norm(reached - [3.0, 0.0, 0.3], axis=1)))
    assert nearest - 0.02 < distance < nearest + 0.005


def test_an_orientation_out_of_reach_says_the_angle() -> None:
    model, kinematics = arm("rrbot")  # its tool only turns about z
    position = kinematics.forward_position(np.array([0.3, 1.2, 0.5]))[0]
    tilted = np.array([np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)])  # a quarter turn about x
    result = solve_inverse_position(kinematics, model, position, tilted)
    assert not result.found
    assert result.reason is not None
    assert "with orientation [0.707107, 0, 0, 0.707107] (x, y, z, w) is out of reach" in (
        result.reason
    )
    distance, angle = stated_distances(result.reason)
    assert distance < 0.5
    assert angle > 0.5


def test_rrbots_solutions_are_its_closed_form_ones_within_the_limits() -> None:
    model, kinematics = arm("rrbot")
    closed = default_kinematics()
    for q in targets("rrbot", seed=13):
        position = kinematics.forward_position(q)[0]
        result = solve_inverse_position(kinematics, model, position)
        solutions, count = closed.inverse_position(position)
        expected = [s for s in solutions[: int(count)] if model.outside_limits(s.tolist()) is None]
        assert len(result.solutions) == len(expected) == 2
        for want in expected:
            gaps = [np.max(np.abs(wrap(got - want))) for got in result.solutions]
            assert min(gaps) < DISTINCT  # one solution, as the solver counts them


def test_the_answer_depends_only_on_the_arguments() -> None:
    model, kinematics = arm("xarm6")
    q = targets("xarm6", seed=14)[0]
    position, orientation = kinematics.forward_position(q)[0], kinematics.orientation(q)
    first = solve_inverse_position(kinematics, model, position, orientation, rng_seed=5)
    again = solve_inverse_position(kinematics, model, position, orientation, rng_seed=5)
    np.testing.assert_array_equal(first.solutions, again.solutions)
    ordered = first.solutions[np.lexsort(first.solutions.T[::-1])]
    np.testing.assert_array_equal(first.solutions, ordered)


@pytest.mark.parametrize("angle", [1e-9, 0.5, np.pi - 1e-7, np.pi])
def test_rotation_vector_is_axis_times_angle(angle: float) -> None:
    axis = np.array([2.0, -1.0, 0.5]) / np.linalg.norm([2.0, -1.0, 0.5])
    quaternion = np.array([*(np.sin(angle / 2) * axis), np.cos(angle / 2)])
    vector = rotation_vector(quaternion_matrix(quaternion)[None])[0]
    np.testing.assert_allclose(vector, pin.log3(quaternion_matrix(quaternion)), atol=1e-9)
    assert abs(np.linalg.norm(vector) - angle) < 1e-9


def test_wrap_is_onto_minus_pi_exclusive_to_pi() -> None:
    np.testing.assert_allclose(
        wrap(np.array([np.pi, -np.pi, 3 * np.pi, 0.5 - 4 * np.pi])), [np.pi, np.pi, np.pi, 0.5]
    )


@pytest.mark.parametrize(
    ("position", "orientation"),
    [([1.0, 2.0], None), ([np.nan, 0.0, 0.0], None), ([0.5, 0.0, 0.5], [0.0, 0.0, 0.0, 0.0])],
)
def test_targets_that_are_not_a_position_or_a_quaternion_are_refused(
    position: list[float], orientation: list[float] | None
) -> None:
    model, kinematics = arm("panda")
    with pytest.raises(ValueError, match="must be"):
        solve_inverse_position(kinematics, model, position, orientation)
