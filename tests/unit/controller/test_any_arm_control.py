"""Control of arms velkin was not tuned on: the computed-torque law and the QP, on the real
pybullet simulation in lockstep (in one process here;
tests/stack/control/test_any_arm_scenario.py runs the same over Zenoh)."""

from __future__ import annotations

import numpy as np
import pytest

from velkin.controller.handlers import ControllerHandlers
from velkin.controller.profiles import choose_profile
from velkin.controller.replies import IdleLoop, status_reply
from velkin.robot.catalog import load_model
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.model import RobotModel
from velkin.scenarios.local_loop import Loop, control_loop
from velkin.schemas import controller as msg
from velkin.transport.rpc import ServiceError

ALL_ROWS = ["vx", "vy", "vz", "wx", "wy", "wz"]
LINEAR = ["vx", "vy", "vz"]


def drive(loop: Loop, twist: list[float], seconds: float) -> None:
    loop.run(0.05)
    loop.core.set_command("end_effector_velocity", twist, None, axes=ALL_ROWS)
    loop.run(seconds)


def overshoot(model: RobotModel, loop: Loop) -> float:
    """How far any joint went past a position limit over the run (0 if none did)."""
    q = np.array([s.position for s in loop.states])
    lower, upper = np.array(model.position_lower), np.array(model.position_upper)
    return float(max(0.0, (q - upper).max(), (lower - q).max()))


@pytest.mark.parametrize("robot", ["panda", "iiwa", "xarm6"])
def test_auto_picks_computed_torque_for_arms_velkin_was_not_tuned_on(robot: str) -> None:
    model = load_model(robot)
    profile = choose_profile("auto", model)
    assert (profile.name, profile.law) == ("computed_torque", "computed_torque")
    assert len(profile.gains.kp) == len(model.joints)
    assert choose_profile("auto", load_model("rrbot")).name == "velkin"
    with pytest.raises(ValueError, match="tuned for rrbot"):
        choose_profile("velkin", model)


def test_a_turn_into_a_joint_limit_stops_short_slows_along_the_command_and_names_it() -> None:
    model = load_model("panda")
    with control_loop(choose_profile("auto", model), model=model) as loop:
        drive(loop, [0.0, 0.0, 0.0, 0.0, 0.0, 0.8], 4.0)  # joint 7 runs out after ~2.7 s
        status = status_reply(loop.core, IdleLoop())
    limited = [r for r in loop.references if "position_limit:panda_joint7" in r.limiters]
    print(f"panda turn into joint 7's limit: overshoot {overshoot(model, loop):.2e} rad")
    assert overshoot(model, loop) <= 1e-3
    assert limited, "the reference never named joint 7 at its limit"
    assert "position_limit:panda_joint7" in status.limiters
    slowed = [r for r in limited if r.scale is not None and r.scale < 0.5]
    assert slowed, "the command was not slowed at the limit"
    for reference in slowed:  # slower, but along the command: no linear motion, w along z
        linear = np.array(reference.end_effector_velocity or [])
        angular = np.array(reference.end_effector_angular_velocity or [])
        assert np.linalg.norm(linear) <= 1e-3 + 1e-2 * reference.scale  # type: ignore[operator]
        assert np.linalg.norm(angular[:2]) <= 1e-3 + 1e-2 * abs(angular[2])
        assert angular[2] >= -1e-9


def test_a_push_toward_a_singularity_brings_the_arm_to_rest_and_says_so() -> None:
    model = load_model("panda")
    with control_loop(choose_profile("auto", model), model=model) as loop:
        drive(loop, [0.0, 0.0, 0.15, 0.0, 0.0, 0.0], 6.0)  # straight up: the arm stretches
        status = status_reply(loop.core, IdleLoop())
    final = np.array(loop.states[-1].velocity)
    print(f"panda pushed up: final joint speed {np.abs(final).max():.2e}, {status.limiters}")
    assert overshoot(model, loop) <= 1e-3
    assert status.singular
    assert "singularity" in status.limiters
    assert np.abs(final).max() < 0.1
    last_scale = loop.references[-1].scale
    assert last_scale is not None
    assert last_scale < 0.01


def test_joint_commands_of_the_wrong_length_name_the_joints() -> None:
    model = load_model("iiwa")
    with control_loop(choose_profile("auto", model), model=model) as loop:
        handlers = ControllerHandlers(loop.core)
        with pytest.raises(ServiceError, match=r"7 joints.*lbr_iiwa_joint_1"):
            handlers.joint_velocity(msg.JointVelocityCommand(vq1=0.1, vq2=0.0, vq3=0.0))
        handlers.joint_velocity(msg.JointVelocityCommand(velocity=[0.0] * 6 + [0.2]))
        loop.run(0.5)
    assert loop.states[-1].velocity[-1] == pytest.approx(0.2, abs=1e-3)


def test_a_joint_velocity_command_stops_each_joint_at_its_limit() -> None:
    model = load_model("iiwa")
    with control_loop(choose_profile("auto", model), model=model) as loop:
        loop.core.set_command("joint_velocity", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5], None)
        loop.run(4.0)
    assert overshoot(model, loop) <= 1e-3
    assert "position_limit:lbr_iiwa_joint_7" in loop.references[-1].limiters
    assert abs(loop.states[-1].velocity[-1]) < 1e-2


def test_an_arm_of_five_joints_follows_three_rows_and_reports_what_six_cannot() -> None:
    """The iiwa cut at its fifth link (`--tool lbr_iiwa_link_5`: joints 6 and 7 locked)."""
    model = load_model("iiwa", tool="lbr_iiwa_link_5")
    assert len(model.joints) == 5
    kinematics = ChainKinematics(model)
    with control_loop(choose_profile("auto", model), model=model) as loop:
        loop.run(0.05)
        start = len(loop.states)
        loop.core.set_command("end_effector_velocity", [0.0, 0.05, 0.0], None, axes=LINEAR)
        loop.run(1.5)
        settled = loop.states[start + 100 :]
        loop.core.set_command("end_effector_velocity", [0.0, 0.05, 0, 0, 0, 0], None, axes=ALL_ROWS)
        loop.run(0.2)
        early = np.linalg.norm(loop.references[-1].unfollowed_twist or [])
        loop.run(1.0)
        late = np.linalg.norm(loop.references[-1].unfollowed_twist or [])
    q = np.array([s.position for s in settled])
    qdot = np.array([s.velocity for s in settled])
    twist = np.einsum("mij,mj->mi", kinematics.jacobian(q), qdot)
    error = np.sqrt(np.mean(np.sum((twist[:, :3] - [0.0, 0.05, 0.0]) ** 2, axis=1)))
    print(f"5-joint iiwa: linear RMS {error * 1e3:.4f} mm/s; six rows unfollowed {late:.4f}")
    assert error <= 1e-3  # m/s: 1 mm/s
    assert early > 1e-4, "six rows on five joints: a part cannot be followed, and is said"
    assert late <= 2.0 * early, "what cannot be followed does not wind up"
