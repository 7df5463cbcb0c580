"""controller/end_effector_pose: the tool goes along the straight line to the position asked (and,
under computed torque, turns to the orientation asked) at the speed asked, then holds there; on
the real controller core and the real simulator in this process, rrbot (PID) and the panda
(computed torque); and the requests it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from velkin.controller.handlers import ControllerHandlers
from velkin.controller.profiles import choose_profile
from velkin.controller.tool_stream import ToolStream
from velkin.robot.catalog import load_model
from velkin.robot.chain_kinematics import ChainKinematics, quaternion_from_matrix
from velkin.robot.inverse_position import rotation_vector
from velkin.robot.model import RobotModel
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.scenarios.task3_figures import distance_from_line
from velkin.schemas import controller as msg
from velkin.transport.rpc import ServiceError

SPEED = 0.05


def tool(loop: Loop, model: RobotModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tool's positions, rotations and linear speeds over the states so far."""
    kinematics = ChainKinematics(model)
    q = np.array([s.position for s in loop.states])
    qdot = np.array([s.velocity for s in loop.states])
    poses = kinematics.tool_pose(q)
    speeds = np.linalg.norm(np.einsum("mij,mj->mi", kinematics.jacobian(q), qdot)[:, :3], axis=1)
    return poses[:, :3, 3], poses[:, :3, :3], speeds


@pytest.mark.parametrize("robot", ["rrbot", "panda"])
def test_the_tool_goes_along_the_line_at_the_speed_and_holds_the_target(robot: str) -> None:
    model = load_model(robot)
    with control_loop(choose_profile("auto", model), model=model) as loop:
        handlers = ControllerHandlers(loop.core)
        loop.run(0.3)
        start = tool(loop, model)[0][-1]
        target = start + np.array([0.03, 0.04, -0.05 if robot == "panda" else 0.02])
        since = len(loop.states)
        reply = handlers.end_effector_pose(
            msg.EndEffectorPoseCommand(position=target.tolist(), speed=SPEED)
        )
        assert reply.command_id > 0
        duration = float(np.linalg.norm(target - start)) / SPEED  # 1.5 s
        stream = ToolStream(loop.core)
        loop.run(duration / 2)
        midway = stream.at(loop.states[-1], loop.references[-1]).commanded_twist
        loop.run(duration / 2 + 1.5)
        there = stream.at(loop.states[-1], loop.references[-1]).commanded_twist
        positions, rotations, speeds = tool(loop, model)
    moving = positions[since:]
    assert np.linalg.norm(positions[-1] - target) < 1e-4, "held at the target (0.1 mm)"
    along = SPEED * (target - start) / np.linalg.norm(target - start)
    assert midway == pytest.approx([*along, 0.0, 0.0, 0.0], abs=1e-12), "the tool stream's command"
    assert there == [0.0] * 6
    assert distance_from_line(moving, start, target - start).max() * 1e3 < 0.5  # along the line
    assert speeds[since:].max() < 1.2 * SPEED
    middle = speeds[since + int(0.4 * duration * 1000) : since + int(0.6 * duration * 1000)]
    assert middle == pytest.approx(SPEED, rel=0.05), "at the speed asked, mid-way"
    if robot == "panda":  # orientation held where none was asked
        turned = rotation_vector((rotations[-1] @ rotations[since].T)[None])[0]
        assert np.linalg.norm(turned) < 1e-3


def test_computed_torque_turns_the_tool_to_the_orientation_asked() -> None:
    model = load_model("panda")
    with control_loop(choose_profile("auto", model), model=model) as loop:
        handlers = ControllerHandlers(loop.core)
        loop.run(0.3)
        positions, rotations, _ = tool(loop, model)
        yaw = 0.3
        turn = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        wanted = turn @ rotations[-1]
        handlers.end_effector_pose(
            msg.EndEffectorPoseCommand(
                position=(positions[-1] + [0.0, 0.05, 0.0]).tolist(),
                orientation=quaternion_from_matrix(wanted).tolist(),
                speed=SPEED,
            )
        )
        loop.run(2.5)
        _, rotations, _ = tool(loop, model)
    left = rotation_vector((wanted @ rotations[-1].T)[None])[0]
    assert np.linalg.norm(left) < 1e-3, "turned to the orientation (1 mrad)"


def test_what_it_refuses() -> None:
    with control_loop() as loop:
        handlers = ControllerHandlers(loop.core)
        with pytest.raises(ServiceError, match="no joint state yet"):
            handlers.end_effector_pose(msg.EndEffectorPoseCommand(position=[1.0, 1.0, 1.0]))
        loop.run(0.01)
        with pytest.raises(ServiceError, match=r"unreachable|outside"):
            handlers.end_effector_pose(msg.EndEffectorPoseCommand(position=[5.0, 0.0, 1.0]))
        with pytest.raises(ServiceError, match="computed_torque"):
            handlers.end_effector_pose(
                msg.EndEffectorPoseCommand(position=[1.0, 1.0, 1.0], orientation=[0, 0, 0, 1])
            )
