"""The simulator's and controller's queryables on a real lockstep stack: answers and bad input."""

from __future__ import annotations

import json
from typing import Any

import pytest
import zenoh

from velkin.stack.up import UpConfig
from velkin.transport.rpc import call_raw


def ask(session: zenoh.Session, ns: str, key: str, body: object) -> tuple[bool, dict[str, Any]]:
    payload = body if isinstance(body, bytes) else json.dumps(body).encode()
    ok, reply = call_raw(session, f"{ns}/{key}", payload, timeout_s=5.0)
    return ok, json.loads(reply)


def test_the_simulator_describes_its_robot_from_the_urdf(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    ok, robot = ask(stack_session, lockstep_stack.namespace, "sim/robot", {})
    assert ok and robot["clock"] == "lockstep" and robot["period_s"] == 0.001
    joints = robot["joints"]
    assert isinstance(joints, list) and [j["name"] for j in joints] == [
        "joint1",
        "joint2",
        "joint3",
    ]
    assert (
        joints[2]["upper"] == 2.1
        and joints[2]["effort_limit"] == 50.0
        and joints[0]["lower"] is None
    )
    assert str(robot["urdf"]).startswith("<?xml") and "tool_joint" in str(robot["urdf"])


def test_latest_state_and_status_answer(
    stack_session: zenoh.Session, lockstep_stack: UpConfig
) -> None:
    ok, state = ask(stack_session, lockstep_stack.namespace, "sim/joint_states", {})
    assert ok and len(state["position"]) == 3 and state["held"] is False
    ok, status = ask(stack_session, lockstep_stack.namespace, "sim/status", {})
    assert ok and status["clock"] == "lockstep" and status["periods"] >= 1


@pytest.mark.parametrize(
    ("key", "body", "complaint"),
    [
        ("sim/reset", {"q": [0, 0, 3.0]}, "outside joint3's limits"),
        ("sim/reset", {"q": [0, 0]}, "length >= 3"),
        ("sim/reset", b'{"qdot": [NaN, 0, 0]}', "not a JSON object"),
        ("controller/joint_velocity", {"vq1": 0.1, "vq2": 0.0}, "missing required field `vq3`"),
        ("controller/joint_velocity", b'{"vq1": 1e999, "vq2": 0, "vq3": 0}', "out of range"),
        (
            "controller/joint_velocity",
            {"vq1": 0, "vq2": 0, "vq3": 0, "timeout_s": -1},
            "> 0.0 - at `$.timeout_s`",
        ),
        ("controller/end_effector_velocity", {"vx": "fast", "vy": 0, "vz": 0}, "got `str`"),
        (
            "controller/joint_position",
            {"q1": 0, "q2": 0, "q3": 2.5},
            "q3 = 2.5 is outside joint3's limits",
        ),
        ("controller/mode", {"mode": "dance"}, "Invalid enum value 'dance'"),
        ("controller/gains", {"kp": [1, 2]}, "length >= 3"),
        ("controller/gains", {"kp": [-1, 2, 3]}, "must be >= 0"),
        ("controller/gains", {"saturation": [0, 2, 3]}, "must be > 0"),
        ("controller/stop", b"\x00\x01", "not a JSON object"),
        ("controller/status", {"verbose": True}, "unknown field `verbose`"),
    ],
)
def test_bad_requests_get_an_error_and_change_nothing(
    stack_session: zenoh.Session, lockstep_stack: UpConfig, key: str, body: object, complaint: str
) -> None:
    ns = lockstep_stack.namespace
    _, before = ask(stack_session, ns, "controller/status", {})
    ok, reply = ask(stack_session, ns, key, body)
    assert not ok and complaint in str(reply["error"]), reply
    ok, after = ask(stack_session, ns, "controller/status", {})
    assert ok and (after["mode"], after["command"]) == (before["mode"], before["command"])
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
    assert ok and reply == {
        "accepted": True,
        "mode": "joint_velocity",
        "command": [0.1, 0.0, 0.0],
        "timeout_s": 0.5,
    }
    ok, reply = ask(stack_session, ns, "controller/mode", {"mode": "joint_position"})
    assert (
        ok and reply["mode"] == "joint_position" and len(reply["command"]) == 3
    )  # holds where it is
    ok, status = ask(stack_session, ns, "controller/status", {})
    assert ok and status["mode"] == "joint_position" and status["state_fresh"] is True
    assert status["kinematics_available"] is True and status["loop"]["updates"] > 0
    ok, reply = ask(stack_session, ns, "controller/stop", {})
    assert ok and reply["mode"] == "stop"


def test_gains_are_read_and_set(stack_session: zenoh.Session, lockstep_stack: UpConfig) -> None:
    ns = lockstep_stack.namespace
    ok, gains = ask(stack_session, ns, "controller/gains", {})
    assert ok and gains["profile"] == "velkin" and gains["feedforward"] is True
    ok, changed = ask(stack_session, ns, "controller/gains", {"ki": [1.0, 1.0, 1.0]})
    assert ok and changed["ki"] == [1.0, 1.0, 1.0] and changed["kp"] == gains["kp"]
    ok, restored = ask(stack_session, ns, "controller/gains", {"ki": [0.0, 0.0, 0.0]})
    assert ok and restored == gains
