"""The controller's rigid-body model (velkin.robot.rigid_body, Pinocchio) against implementations
that share none of its code: velkin's own numpy chain kinematics (chain_kinematics.py), pybullet's
Jacobian, and pybullet's mass matrix and inverse dynamics (velkin.robot.dynamics.PybulletDynamics).

Measured here: poses and Jacobians agree to about 1e-15 with both; the mass matrix, inverse
dynamics and gravity to about 1e-14 with pybullet, on every arm whose inertias pybullet takes as
the URDF gives them. The xArm 6's are not checked against pybullet: pybullet sets the inertia of
its link2 and link3 to zero ("Bad inertia tensor properties"), so its model and the URDF's differ
there by 0.03 kg m^2 in M; Pinocchio keeps the URDF's, as a controller of the real arm would.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from mimic_arm import mimic_rrbot
from numpy.typing import ArrayLike
from pinocchio_reference import Array, configurations
from pybullet_reference import pybullet_reference

from velkin.robot.catalog import load_model
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.dynamics import PybulletDynamics
from velkin.robot.model import RobotModel
from velkin.robot.rigid_body import RigidBody

EXACT = 1e-12  # poses and Jacobians (measured about 1e-15)
DYNAMICS = 1e-10  # N m, kg m^2 (measured about 2e-14)
PYBULLET_JACOBIAN = 1e-9  # as tests/unit/robot/test_any_arm_kinematics.py holds it


MODELS = {
    "rrbot": lambda: load_model("rrbot"),
    "panda": lambda: load_model("panda"),
    "iiwa": lambda: load_model("iiwa"),
    "xarm6": lambda: load_model("xarm6"),
    "panda from link2 to its grasp target": lambda: load_model(
        "panda", base="panda_link2", tool="panda_grasptarget"
    ),
    "rrbot with a mimic joint": mimic_rrbot,
}
#: pybullet keeps these arms' inertias as their URDFs give them (see the docstring on the xArm 6)
SAME_INERTIAS = ("rrbot", "panda", "iiwa", "panda from link2 to its grasp target")


@pytest.fixture(scope="module", params=list(MODELS))
def arm(request: pytest.FixtureRequest) -> tuple[str, RobotModel, Array]:
    model = MODELS[request.param]()
    return request.param, model, configurations(model)[:200]


def worst(a: ArrayLike, b: ArrayLike) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


def test_poses_and_jacobians_match_velkins_own_chain_kinematics(
    arm: tuple[str, RobotModel, Array],
) -> None:
    _, model, q = arm
    body, chain = RigidBody(model), ChainKinematics(model)
    poses, jacobians = chain.pose_and_jacobian(q)
    for row, pose, jacobian in zip(q, poses, jacobians, strict=True):
        got_pose, got_jacobian = body.pose_and_jacobian(row)
        assert got_pose.shape == (4, 4)
        assert got_jacobian.shape == (6, len(model.joint_names))
        assert worst(got_pose, pose) <= EXACT
        assert worst(got_jacobian, jacobian) <= EXACT
        assert worst(body.tool_pose(row), pose) <= EXACT


@pytest.mark.parametrize("name", ["rrbot", "panda", "iiwa", "xarm6"])
def test_jacobians_match_pybullets(name: str, tmp_path: Path) -> None:
    """pybullet frames the URDF's root, over every movable joint: the catalog's chains."""
    model = MODELS[name]()
    q = configurations(model)[:50]
    body = RigidBody(model)
    reference = pybullet_reference(model, q, tmp_path)
    for row, jacobian in zip(q, reference.jacobians, strict=True):
        assert worst(body.pose_and_jacobian(row)[1], jacobian) <= PYBULLET_JACOBIAN


@pytest.mark.parametrize("name", [*SAME_INERTIAS, "rrbot with a mimic joint"])
def test_the_dynamics_match_pybullets(name: str) -> None:
    model = MODELS[name]()
    body = RigidBody(model)
    rng = np.random.default_rng(7)
    with PybulletDynamics(model) as judge:
        for row in configurations(model)[:100]:
            qdot, qddot = rng.uniform(-2.0, 2.0, (2, row.size))
            mass = np.asarray(judge.mass_matrix(row.tolist()))
            assert worst(body.mass_matrix(row), mass) <= DYNAMICS
            inertias = 1.0 / np.diag(np.linalg.inv(mass))
            assert worst(body.joint_inertias(row), inertias) <= DYNAMICS * max(inertias.max(), 1)
            expected = judge.inverse_dynamics(row.tolist(), qdot.tolist(), qddot.tolist())
            assert worst(body.inverse_dynamics(row, qdot, qddot), expected) <= DYNAMICS
            assert worst(body.gravity(row), judge.gravity(row.tolist())) <= DYNAMICS


def test_results_are_the_callers_and_each_thread_has_its_own_data() -> None:
    """A result is never overwritten by the next call (Pinocchio returns its Data's arrays), and
    a queryable's thread asking while the loop's does gets its own answer."""
    model = load_model("panda")
    body = RigidBody(model)
    q = configurations(model)[:40]
    first = body.inverse_dynamics(q[0], q[1], q[2])
    body.inverse_dynamics(q[3], q[4], q[5])
    assert worst(first, RigidBody(model).inverse_dynamics(q[0], q[1], q[2])) == 0.0
    expected = [body.pose_and_jacobian(row)[1] for row in q]
    wrong: list[int] = []

    def ask(rows: range) -> None:
        for _ in range(50):
            for index in rows:
                if worst(body.pose_and_jacobian(q[index])[1], expected[index]) != 0.0:
                    wrong.append(index)

    threads = [threading.Thread(target=ask, args=(range(k, 40, 2),)) for k in (0, 1)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert wrong == []


@pytest.mark.parametrize("name", ["panda", "rrbot with a mimic joint"])
def test_what_is_kept_for_a_configuration_is_never_another_configurations(name: str) -> None:
    """RigidBody keeps the gravity, M and the joint inertias of each thread's last configuration:
    asked again at a configuration that differs (a list changed in place, an array, a tuple of
    the same values), each answer is that configuration's, as a fresh model computes it, and
    the caller may change what it was given without touching what is kept."""
    model = MODELS[name]()
    body = RigidBody(model)

    def fresh() -> RigidBody:
        return RigidBody(model)

    rows = configurations(model)[:3]
    values = rows[0].tolist()
    for quantity in ("gravity", "mass_matrix", "joint_inertias"):
        first = getattr(body, quantity)(values)
        first += 1.0  # the caller's copy
        assert worst(getattr(body, quantity)(values), getattr(fresh(), quantity)(rows[0])) == 0.0
    values[:] = rows[1].tolist()  # the same list, other values
    for quantity in ("gravity", "mass_matrix", "joint_inertias"):
        assert worst(getattr(body, quantity)(values), getattr(fresh(), quantity)(rows[1])) == 0.0
        assert (
            worst(getattr(body, quantity)(tuple(rows[2])), getattr(fresh(), quantity)(rows[2]))
            == 0.0
        )
        assert worst(getattr(body, quantity)(rows[1]), getattr(fresh(), quantity)(rows[1])) == 0.0
