"""`velkin foxglove` on a real lockstep stack, asked by a client that speaks Foxglove's WebSocket
protocol: channels with velkin's schemas, joint states at the stream's rate, /tf, services that
move the arm, a bad request that fails with velkin's text, and the gains as parameters."""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator

import msgspec
import numpy as np
import pytest
import zenoh
from foxglove_checks import validator
from foxglove_client import SUBPROTOCOLS, FoxgloveClient, foxglove_server
from stacks import ask
from websockets.sync.client import connect

from velkin.robot.inverse_position import quaternion_matrix
from velkin.schemas import controller as control
from velkin.schemas import json_schema_text, sim
from velkin.stack.launch import stop_process
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session


@pytest.fixture(scope="module")
def foxglove_url(lockstep_stack: UpConfig) -> Iterator[str]:
    """`velkin foxglove --foxglove-control` on the module's stack, ready; its ws:// URL."""
    with foxglove_server(lockstep_stack, "--foxglove-control") as (url, process):
        yield url
        assert stop_process(process) == 0  # it was still running, and stops cleanly


@pytest.fixture
def client(foxglove_url: str) -> Iterator[FoxgloveClient]:
    """A connection of this test's own, as Foxglove opens one."""
    # reading on in the background until closed, the close handshake does not wait behind data
    with connect(
        foxglove_url,
        subprotocols=SUBPROTOCOLS,  # type: ignore[arg-type]
        max_queue=None,
        close_timeout=1,
    ) as socket:
        yield FoxgloveClient(socket)


def joint_states_topic(config: UpConfig) -> str:
    return "/" + sim.JOINT_STATES.key_in(config.namespace)


def states(client: FoxgloveClient, subscription: int) -> list[sim.JointState]:
    return [
        msgspec.json.decode(data, type=sim.JointState)
        for _, data in client.received.data.get(subscription, [])
    ]


@pytest.mark.slow
def test_channels_and_services_are_advertised_with_velkins_schemas(
    client: FoxgloveClient, lockstep_stack: UpConfig
) -> None:
    topic = joint_states_topic(lockstep_stack)
    client.wait_for([topic, "/tf"], ["controller/joint_velocity"], timeout_s=10)
    assert client.server_info["supportedEncodings"] == ["json"]
    assert {"services", "parameters"} <= set(client.server_info["capabilities"])
    channel = client.channels[topic]
    assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == (
        "json",
        "JointState",
        "jsonschema",
    )
    assert channel["schema"] == json_schema_text(sim.JointState)
    assert client.channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
    service = client.services["controller/joint_velocity"]
    assert service["request"]["schemaName"] == "JointVelocityCommand"
    assert service["response"]["schemaName"] == "CommandReply"
    assert "sim/status" in client.services


@pytest.mark.slow
def test_joint_states_arrive_at_the_streams_rate(
    client: FoxgloveClient, lockstep_stack: UpConfig, stack_session: zenoh.Session
) -> None:
    topic = joint_states_topic(lockstep_stack)
    client.wait_for([topic], [], timeout_s=10)
    subscription = client.subscribe(topic)
    client.pump(3.0)
    received = states(client, subscription)[10:]  # past the subscription's first moments
    assert len(received) > 100
    seqs = [s.seq for s in received]
    published = seqs[-1] - seqs[0] + 1  # the simulator publishes one state per seq
    span_s = received[-1].sim_time_s - received[0].sim_time_s
    print(f"received {len(received)} of {published} joint states over {span_s:.3f} sim s")
    print(
        "gaps (after seq, missing):",
        [(a, b - a - 1) for a, b in itertools.pairwise(seqs) if b > a + 1],
    )
    assert seqs == sorted(seqs)
    assert len(received) >= 0.95 * published  # measured here: all of them in most runs
    period_s = call(stack_session, lockstep_stack.namespace, sim.STATUS, sim.SimStatusRequest())
    assert span_s == pytest.approx((published - 1) * period_s.period_s, rel=1e-6)


@pytest.mark.slow
def test_tf_and_the_robot_description_arrive(client: FoxgloveClient) -> None:
    client.wait_for(["/tf", "/robot_description", "/commanded_twist"], [], timeout_s=10)
    assert client.channels["/commanded_twist"]["schemaName"] == "foxglove.SceneUpdate"
    tf = client.subscribe("/tf")
    description = client.subscribe("/robot_description")
    client.pump(1.0)
    transforms = [json.loads(data) for _, data in client.received.data.get(tf, [])]
    assert len(transforms) > 10
    frames_schema = validator("foxglove.FrameTransforms")
    for message in transforms:
        frames_schema.validate(message)
    frames = transforms[-1]["transforms"]
    assert frames
    assert {"parent_frame_id", "child_frame_id", "translation", "rotation"} <= set(frames[0])
    urdf = [json.loads(data)["data"] for _, data in client.received.data.get(description, [])]
    assert urdf
    assert "<robot" in urdf[0]


@pytest.mark.slow
def test_a_service_call_moves_the_arm_and_a_bad_one_fails_with_velkins_text(
    client: FoxgloveClient, lockstep_stack: UpConfig
) -> None:
    topic = joint_states_topic(lockstep_stack)
    client.wait_for([topic], ["controller/joint_velocity"], timeout_s=10)
    ok, reply = client.call("controller/joint_velocity", b'{"vq1": 0.3, "vq2": 0.0, "vq3": 0.0}')
    assert ok, reply
    assert reply["accepted"] is True
    assert reply["command"] == [0.3, 0.0, 0.0]
    subscription = client.subscribe(topic)
    client.pump(1.0)
    assert states(client, subscription)[-1].velocity[0] == pytest.approx(0.3, abs=0.02)

    ok, failure = client.call("controller/joint_velocity", b'{"vq1": 0.1, "bogus": 1}')
    assert not ok
    assert "bogus" in failure
    ok, failure = client.call("controller/joint_velocity", b"{not json")
    assert not ok
    assert "not valid JSON" in failure

    ok, reply = client.call("controller/joint_velocity", b'{"vq1": 0.0, "vq2": 0.0, "vq3": 0.0}')
    assert ok, reply  # the server goes on serving
    ok, status = client.call("sim/status", b"{}")
    assert ok
    assert status["clock"] == "lockstep"


@pytest.mark.slow
def test_a_tool_command_shows_as_its_arrow(client: FoxgloveClient) -> None:
    client.wait_for(["/commanded_twist"], ["controller/end_effector_velocity"], timeout_s=10)
    arrows = client.subscribe("/commanded_twist")
    body = b'{"vx": 0.0, "vy": 0.02, "vz": 0.0, "timeout_s": 0.3}'
    ok, reply = client.call("controller/end_effector_velocity", body)
    assert ok, reply
    client.pump(0.5)
    updates = [json.loads(data) for _, data in client.received.data.get(arrows, [])]
    drawn = [u["entities"][0]["arrows"] for u in updates if u["entities"][0]["arrows"]]
    assert drawn, "an arrow while the command was in force"
    scene = validator("foxglove.SceneUpdate")
    for update in updates:
        scene.validate(update)
    (arrow,) = drawn[-1]
    assert arrow["shaft_length"] + arrow["head_length"] == pytest.approx(0.02)
    orientation = arrow["pose"]["orientation"]
    heading = quaternion_matrix(np.array([orientation[k] for k in "xyzw"]))[:, 0]
    assert heading == pytest.approx([0.0, 1.0, 0.0], abs=1e-9), "along +y, as commanded"


@pytest.mark.slow
def test_the_gains_are_parameters(
    client: FoxgloveClient,
    foxglove_url: str,
    stack_session: zenoh.Session,
    lockstep_stack: UpConfig,
) -> None:
    def kp_in_force() -> list[float]:
        gains = call(stack_session, lockstep_stack.namespace, control.GAINS, control.GainsRequest())
        return list(gains.kp)

    client.pump(0.2)
    got = client.request({"op": "getParameters", "parameterNames": []}, "parameterValues")
    values = {p["name"]: p["value"] for p in got["parameters"]}
    kp = values["controller/gains/kp"]
    assert len(kp) == 3
    assert values["controller/gains/profile"] == "velkin"

    higher = [1.1 * k for k in kp]
    raised = {"name": "controller/gains/kp", "value": higher, "type": "float64_array"}
    set_ = client.request({"op": "setParameters", "parameters": [raised]}, "parameterValues")
    assert {p["name"]: p["value"] for p in set_["parameters"]}["controller/gains/kp"] == higher
    assert kp_in_force() == pytest.approx(higher), "the controller took them"

    bad = {"name": "controller/gains/kp", "value": [-1.0, 0.0, 0.0], "type": "float64_array"}
    with connect(foxglove_url, subprotocols=SUBPROTOCOLS, close_timeout=1) as ws:  # type: ignore[arg-type]
        other = FoxgloveClient(ws)
        other.pump(0.2)
        refused = client.request({"op": "setParameters", "parameters": [bad]}, "parameterValues")
        error = {p["name"]: p["value"] for p in refused["parameters"]}["controller/gains/error"]
        assert "gains not set" in error, "said to the client that asked"
        other.pump(0.5)
        assert other.take_op("status") is None, "and to no other client"
        assert other.take_op("parameterValues") is None
    assert client.take_op("status") is None, "no status broadcast"
    assert kp_in_force() == pytest.approx(higher), "a refused set changes nothing"
    same = {"name": "controller/gains/kp", "value": kp, "type": "float64_array"}
    client.request({"op": "setParameters", "parameters": [same]}, "parameterValues")
    assert kp_in_force() == pytest.approx(kp)


def test_up_starts_foxglove_as_an_observer_only_when_asked() -> None:
    assert UpConfig().observers == []
    assert UpConfig(foxglove_port=9000).observers == [("foxglove", ["foxglove", "--port", "9000"])]


@pytest.mark.slow
def test_a_scene_change_shows_in_the_3d_panel(
    client: FoxgloveClient, lockstep_stack: UpConfig
) -> None:
    """An obstacle added at run time (sim/scene_change, far from rrbot, which this stack's
    controller does not keep clear of) arrives on /scene as Foxglove's SceneUpdate."""
    client.wait_for(["/scene"], [], timeout_s=10)
    assert client.channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    updates = client.subscribe("/scene")
    far = {"name": "far_box", "box": [0.1, 0.1, 0.1], "position": [5.0, 5.0, 0.05]}
    with open_session(lockstep_stack.options) as session:
        changed = ask(session, lockstep_stack.namespace, "sim/scene_change", {"add": [far]})
    assert changed[0], changed
    client.pump(1.0)
    received = [json.loads(data) for _, data in client.received.data.get(updates, [])]
    assert received, "the scene, drawn"
    validator("foxglove.SceneUpdate").validate(received[-1])
    assert [e["id"] for e in received[-1]["entities"]] == ["obstacle/far_box"]
    assert received[-1]["entities"][0]["cubes"][0]["size"] == {"x": 0.1, "y": 0.1, "z": 0.1}
