"""The simulator's and controller's queryables on a real lockstep stack: answers and bad input."""

from __future__ import annotations

import time

import pytest
import zenoh
from stacks import ask

from velkin.stack.up import UpConfig


def test_the_simulator_describes_its_robot_from_the_urdf(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    ok, robot = ask(stack_session, lockstep_stack.namespace, "sim/robot", {})
    assert ok
    assert robot["clock"] == "lockstep"
    assert robot["period_s"] == 0.001
    joints = robot["joints"]
    assert isinstance(joints, list)
    assert [j["name"] for j in joints] == ["joint1", "joint2", "joint3"]
    assert joints[2]["upper"] == 2.1
    assert joints[2]["effort_limit"] == 50.0
    assert joints[0]["lower"] is None
    assert str(robot["urdf"]).startswith("<?xml")
    assert "tool_joint" in str(robot["urdf"])


def test_latest_state_and_status_answer(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    ok, state = ask(stack_session, lockstep_stack.namespace, "sim/joint_states", {})
    assert ok
    assert len(state["position"]) == 3
    assert state["held"] is False
    ok, status = ask(stack_session, lockstep_stack.namespace, "sim/status", {})
    assert ok
    assert status["clock"] == "lockstep"
    assert status["periods"] >= 1


@pytest.mark.parametrize(
    ("key", "body", "complaint"),
    [
        ("sim/reset", {"q": [0, 0, 3.0]}, "joint3 = 3.0 is outside its limits"),
        ("sim/reset", {"q": [0, 0]}, "takes 3, one per joint: joint1, joint2, joint3"),
        ("sim/reset", b'{"qdot": [NaN, 0, 0]}', "not valid JSON"),
        ("controller/joint_velocity", {"vq1": 0.1, "vq2": 0.0}, "(missing: vq3)"),
        ("controller/joint_velocity", b'{"vq1": 1e999, "vq2": 0, "vq3": 0}', "out of range"),
        (
            "controller/joint_velocity",
            {"vq1": 0, "vq2": 0, "vq3": 0, "timeout_s": -1},
            "`timeout_s` must be a number more than 0.0",
        ),
        (
            "controller/end_effector_velocity",
            {"vx": "fast", "vy": 0, "vz": 0},
            "`vx` must be a number or null, not a string",
        ),
        (
            "controller/joint_position",
            {"q1": 0, "q2": 0, "q3": 2.5},
            "joint3 = 2.5 is outside its limits",
        ),
        (
            "controller/mode",
            {"mode": "dance"},
            "`mode` cannot be 'dance': it must be one of end_effector_velocity, joint_position,",
        ),
        ("controller/gains", {"kp": [1, 2]}, "kp has 2 entries; this robot has 3 joints"),
        ("controller/gains", {"kp": [-1, 2, 3]}, "`kp[0]` must be a number at least 0.0"),
        (
            "controller/gains",
            {"saturation": [0, 2, 3]},
            "`saturation[0]` must be a number more than 0.0",
        ),
        ("controller/stop", b"\x00\x01", "not valid JSON"),
        ("controller/status", {"verbose": True}, "unknown field `verbose`. This request takes no"),
    ],
)
def test_bad_requests_get_an_error_and_change_nothing(
    stack_session: zenoh.Session, lockstep_stack: UpConfig, key: str, body: object, complaint: str
) -> None:
    ns = lockstep_stack.namespace
    _, before = ask(stack_session, ns, "controller/status", {})
    ok, reply = ask(stack_session, ns, key, body)
    assert not ok, reply
    assert complaint in str(reply["error"]), reply
    ok, after = ask(stack_session, ns, "controller/status", {})
    assert ok
    assert (after["mode"], after["command"]) == (before["mode"], before["command"])
    _, gains = ask(stack_session, ns, "controller/gains", {})
    assert gains["kp"] == [50.0, 20.0, 10.0]


def test_commands_are_taken_and_reported(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    ns = lockstep_stack.namespace
    ok, reply = ask(
        stack_session,
        ns,
        "controller/joint_velocity",
        {"vq1": 0.1, "vq2": 0, "vq3": 0, "timeout_s": 0.5},
    )
    assert ok
    assert isinstance(reply["command_id"], int)
    assert reply["command_id"] > 0
    assert reply == {
        "accepted": True,
        "mode": "joint_velocity",
        "command": [0.1, 0.0, 0.0],
        "axes": None,  # a tool mode's rows and frame
        "frame": None,
        "timeout_s": 0.5,
        "command_id": reply["command_id"],  # in force from the next control update on
        "at_sim_time_s": None,
        "cancelled": [],  # a stop for now lists the scheduled commands it cancelled
    }
    ok, before = ask(stack_session, ns, "sim/joint_states", {})
    assert ok
    ok, reply = ask(stack_session, ns, "controller/mode", {"mode": "joint_position"})
    assert ok
    assert reply["accepted"] is True
    assert reply["mode"] == "joint_position"
    assert reply["timeout_s"] is None
    deadline = time.monotonic() + 10
    while True:  # the command is in force from the loop's next update on
        ok, status = ask(stack_session, ns, "controller/status", {})
        assert ok
        if status["command_id"] >= reply["command_id"] or time.monotonic() > deadline:
            break
        time.sleep(0.01)
    assert status["command_id"] == reply["command_id"]
    assert status["command_since_s"] > before["sim_time_s"]
    assert status["mode"] == "joint_position"
    # It holds where it is: the position it measured when the switch took effect (the reply's,
    # when the request came), which is no further from the state just before than joint 1 (at
    # 0.1 rad/s, with room for overshoot) turns in the simulation time between that state (or
    # the one before it) and the status.
    turned = 0.15 * (status["sim_time_s"] - before["sim_time_s"] + 0.001)
    assert reply["command"] == pytest.approx(before["position"], abs=turned)
    assert status["command"] == pytest.approx(before["position"], abs=turned)
    assert status["state_fresh"] is True
    assert status["loop"]["updates"] > 0
    ok, reply = ask(stack_session, ns, "controller/stop", {})
    assert ok
    assert reply["mode"] == "stop"


def test_gains_are_read_and_set(stack_session: zenoh.Session, lockstep_stack: UpConfig) -> None:
    ns = lockstep_stack.namespace
    ok, gains = ask(stack_session, ns, "controller/gains", {})
    assert ok
    assert gains["profile"] == "velkin"
    assert gains["feedforward"] is True
    ok, changed = ask(stack_session, ns, "controller/gains", {"ki": [1.0, 1.0, 1.0]})
    assert ok
    assert changed["ki"] == [1.0, 1.0, 1.0]
    assert changed["kp"] == gains["kp"]
    assert gains["command_id"] is None  # a read
    ok, restored = ask(stack_session, ns, "controller/gains", {"ki": [0.0, 0.0, 0.0]})
    assert ok
    assert restored["command_id"] == changed["command_id"] + 1
    assert restored == {**gains, "command_id": restored["command_id"]}
