"""The URDF check against a live simulator (velkin.transport.same_robot), in one process."""

from __future__ import annotations

import zenoh
from conftest import loopback_config

from velkin.robot.catalog import load_model
from velkin.schemas.base import alive_key, encode
from velkin.schemas.sim import ROBOT
from velkin.sim.config import SimConfig
from velkin.sim.robot_info import robot_reply
from velkin.stack.launch import free_loopback_port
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


def test_a_simulator_of_the_same_urdf_passes_and_one_whose_answer_is_not_a_robot_is_noted() -> None:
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
        unchecked = check_same_robot(
            process,
            "garbled",
            urdf_sha256=model.urdf_sha256,
            joint_names=model.joint_names,
            who="a test",
            wait_s=5.0,
        )
        assert unchecked is None, "a reply that is not a robot: logged, the start goes on"
        del same, garbled
