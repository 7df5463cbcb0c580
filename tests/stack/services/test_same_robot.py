"""The URDF check against a live simulator (velkin.transport.same_robot), in one process."""

from __future__ import annotations

import subprocess

import pytest
import zenoh
from hostile_urdfs import error_lines
from stacks import loopback_config

from velkin.process import StartupError
from velkin.robot.catalog import load_model
from velkin.robot.urdf_checks import MAX_URDF_BYTES
from velkin.schemas.base import MAX_MESSAGE_BYTES, MAX_REQUEST_BYTES, alive_key, encode
from velkin.schemas.sim import ROBOT
from velkin.sim.config import SimConfig
from velkin.sim.robot_info import robot_reply
from velkin.stack.launch import free_loopback_port, velkin_command
from velkin.transport.same_robot import check_same_robot
from velkin.transport.streams import session_id


def simulator_answering(session: zenoh.Session, ns: str, body: bytes) -> list[object]:
    """A liveliness token of a simulator and its NS/sim/robot answering `body`."""

    def describe(query: zenoh.Query) -> None:
        with query:
            query.reply(query.key_expr, body)

    return [
        session.declare_queryable(ROBOT.key_in(ns), describe),
        session.liveliness().declare_token(alive_key(ns, "sim", session_id(session))),
    ]


def test_the_same_urdf_passes_and_an_answer_that_is_not_a_robot_stops_the_start() -> None:
    model = load_model("panda")
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    with (
        zenoh.open(loopback_config(listen=[endpoint])) as simulator,
        zenoh.open(loopback_config(connect=[endpoint])) as process,
    ):
        same = simulator_answering(simulator, "same", encode(robot_reply(model, SimConfig())))
        found = check_same_robot(
            process,
            "same",
            urdf_sha256=model.urdf_sha256,
            joint_names=model.joint_names,
            who="a test",
            wait_s=5.0,
        )
        assert found is not None
        assert found.urdf_sha256 == model.urdf_sha256
        garbled = simulator_answering(simulator, "garbled", b'{"name": "not a robot reply"}')
        with pytest.raises(StartupError, match="cannot learn the robot of the simulator"):
            check_same_robot(
                process,
                "garbled",
                urdf_sha256=model.urdf_sha256,
                joint_names=model.joint_names,
                who="a test",
                wait_s=1.0,
            )
        del same, garbled


@pytest.mark.parametrize("reader", ["kinematics", "controller"])
def test_a_process_beside_a_simulator_that_never_says_its_robot_does_not_start(
    reader: str,
) -> None:
    """A simulator's token up and no NS/sim/robot answer (a reply too large for the message
    limit is lost the same way): the process exits 2 with one line, it does not run unchecked."""
    port = free_loopback_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with zenoh.open(loopback_config(listen=[endpoint])) as simulator:
        token = simulator.liveliness().declare_token(
            alive_key("mute", "sim", session_id(simulator))
        )
        command = velkin_command(reader, "--namespace", "mute", "--connect", endpoint)
        result = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
        del token
    lines = error_lines(result.stderr)
    assert result.returncode == 2, result.stderr[-2000:]
    assert len(lines) == 1, result.stderr[-2000:]
    assert "cannot learn the robot of the simulator under 'mute'" in lines[0]


def test_the_largest_urdf_fits_the_simulators_reply() -> None:
    """The NS/sim/robot reply carries the URDF JSON-escaped: at worst twice its size."""
    assert 2 * MAX_URDF_BYTES + MAX_REQUEST_BYTES < MAX_MESSAGE_BYTES
