"""Foxglove from the file alone: the recorder's /tf, /robot_description and /commanded_twist,
each message valid under Foxglove's published JSON Schema, and /tf putting every arm's tool where
velkin's kinematics (itself checked against Pinocchio) puts it, to 1e-9."""

from __future__ import annotations

import io
import json
from typing import Any

import fastjsonschema
import msgspec
import numpy as np
import pytest
from foxglove_checks import compose, largest_tool_error, validator
from mcap.reader import make_reader
from pinocchio_reference import configurations

from velkin.recording.foxglove import COMMANDED_TWIST_TOPIC, ROBOT_DESCRIPTION_TOPIC, FoxgloveScene
from velkin.recording.sink import McapSink
from velkin.robot.catalog import load_model, robot_names
from velkin.robot.chain_kinematics import joint_motion
from velkin.robot.inverse_position import quaternion_matrix
from velkin.robot.model import tree_joints
from velkin.schemas import sim
from velkin.schemas.tool import ToolState

TOLERANCE = 1e-9


@pytest.mark.parametrize("robot", robot_names())
def test_tf_puts_every_arms_tool_where_the_kinematics_do(robot: str) -> None:
    model = load_model(robot)
    scene = FoxgloveScene(model, model.urdf_text)
    q = configurations(model, 200)
    messages = [json.loads(m) for m in scene.frame_transforms(q, [10**18 + i for i in range(200)])]
    frames = validator("foxglove.FrameTransforms")
    for message in messages:
        frames.validate(message)
    error = largest_tool_error(model, q, messages)
    print(f"\n{robot}: {len(tree_joints(model.urdf_text))} joints, tool error {error:.2e}")
    assert error <= TOLERANCE
    children = [t["child_frame_id"] for t in messages[0]["transforms"]]
    links = {j.child for j in tree_joints(model.urdf_text)}
    assert sorted(children) == sorted(links), "every link of the URDF, once"
    assert messages[3]["transforms"][0]["timestamp"] == {"sec": 1_000_000_000, "nsec": 3}


def test_the_schema_check_refuses_what_foxglove_would_not_read() -> None:
    """The compiled check is not vacuous: a rotation that is not a number, or a transform
    without its child frame, is refused with the field named."""
    model = load_model("rrbot")
    scene = FoxgloveScene(model, model.urdf_text)
    good = json.loads(scene.frame_transforms(configurations(model, 1), [1])[0])
    frames = validator("foxglove.FrameTransforms")
    frames.validate(good)
    bad = json.loads(json.dumps(good))
    bad["transforms"][0]["rotation"]["x"] = "0"
    with pytest.raises(fastjsonschema.JsonSchemaException, match=r"rotation\.x must be number"):
        frames.validate(bad)
    del good["transforms"][0]["child_frame_id"]
    with pytest.raises(fastjsonschema.JsonSchemaException, match="child_frame_id"):
        frames.validate(good)


def test_held_joints_sit_where_velkin_holds_them() -> None:
    """The panda's fingers are off the chain: their transforms are those at the held position,
    the same in every message."""
    model = load_model("panda")
    assert model.locked, "the panda has held joints"
    scene = FoxgloveScene(model, model.urdf_text)
    first, second = (
        json.loads(m) for m in scene.frame_transforms(configurations(model, 2), [1, 2])
    )
    for locked in model.locked:
        joint = next(j for j in tree_joints(model.urdf_text) if j.name == locked.name)
        held = joint.parent_from_joint @ joint_motion(joint, np.array([locked.position]))[0]
        for message in (first, second):
            placed = compose(message["transforms"], joint.parent, joint.child)
            assert np.abs(placed - held).max() <= TOLERANCE, f"{joint.name} where it is held"


def tool_state(commanded: list[float] | None) -> ToolState:
    return ToolState(
        seq=0,
        stamp_ns=5,
        sim_time_s=0.0,
        position=[0.1, 0.2, 0.3],
        orientation=[0.0, 0.0, 0.0, 1.0],
        twist=[0.0] * 6,
        commanded_twist=commanded,
    )


def test_the_commanded_twist_is_an_arrow_along_it_at_the_tool() -> None:
    model = load_model("rrbot")
    scene = FoxgloveScene(model, model.urdf_text)
    scenes = validator("foxglove.SceneUpdate")
    update = json.loads(scene.commanded_twist(tool_state([0.0, -0.2, 0.0, 0.0, 0.0, 0.0])))
    scenes.validate(update)
    (entity,) = update["entities"]
    assert entity["frame_id"] == model.base_link
    (arrow,) = entity["arrows"]
    assert arrow["pose"]["position"] == {"x": 0.1, "y": 0.2, "z": 0.3}
    orientation = arrow["pose"]["orientation"]
    x_axis = quaternion_matrix(np.array([orientation[k] for k in "xyzw"]))[:, 0]
    assert np.allclose(x_axis, [0.0, -1.0, 0.0], atol=1e-12), "along -y, as commanded"
    assert arrow["shaft_length"] + arrow["head_length"] == pytest.approx(0.2)
    for still in (None, [0.0] * 6):
        nothing = json.loads(scene.commanded_twist(tool_state(still)))
        scenes.validate(nothing)
        assert nothing["entities"][0]["arrows"] == [], "no command, no arrow"


def test_the_sink_writes_the_description_once_and_a_tf_per_joint_state() -> None:
    model = load_model("rrbot")
    out = io.BytesIO()
    sink = McapSink(out, "ns")
    sink.submit_scene(FoxgloveScene(model, model.urdf_text))
    sink._write_pending()
    states = [
        sim.JointState(
            seq=i,
            stamp_ns=1000 + i,
            sim_time_s=i * 1e-3,
            name=model.joint_names,
            position=[0.1 * i, 0.2, 0.3],
            velocity=[0.0] * 3,
            effort=[0.0] * 3,
        )
        for i in range(5)
    ]
    stranger = sim.JointState(
        seq=5, stamp_ns=2000, sim_time_s=0.0, name=["a", "b", "c"], position=[0.0] * 3,
        velocity=[0.0] * 3, effort=[0.0] * 3,
    )  # fmt: skip
    for state in [*states, stranger]:
        sink.queue.put("ns/sim/joint_states", msgspec.json.encode(state), state.stamp_ns + 7)
    sink.queue.put("ns/controller/tool", msgspec.json.encode(tool_state([0.0, 0.1, 0, 0, 0, 0])), 9)
    sink._write_pending()
    sink.start()
    sink.close()
    assert sink.foxglove is not None
    assert sink.foxglove.unfit == 1, "a joint state of other joints is counted, not drawn"
    found: dict[str, list[tuple[int, int, dict[str, Any]]]] = {}
    for _, channel, message in make_reader(io.BytesIO(out.getvalue())).iter_messages():
        found.setdefault(channel.topic, []).append(
            (message.log_time, message.publish_time, json.loads(message.data))
        )
    assert len(found[ROBOT_DESCRIPTION_TOPIC]) == 1
    assert [(log, sent) for log, sent, _ in found["/tf"]] == [
        (1007 + i, 1000 + i) for i in range(5)
    ]
    assert len(found[COMMANDED_TWIST_TOPIC]) == 1


def test_forged_stamps_and_lengths_neither_stop_the_recording_nor_reach_tf() -> None:
    model = load_model("rrbot")
    out = io.BytesIO()
    sink = McapSink(out, "ns")
    sink.submit_scene(FoxgloveScene(model, model.urdf_text))
    names = json.dumps(model.joint_names).encode()
    for seq, stamp, position in ((0, -5, "[0,0,0]"), (1, 2**64 + 3, "[0,0,0]"),
                                 (2, 10, "[0,0]"), (3, 11, "[0.1,0.2,0.3]")):  # fmt: skip
        payload = b'{"seq": %d, "stamp_ns": %d, "sim_time_s": 0, "name": %s, "position": %s}' % (
            seq,
            stamp,
            names,
            position.encode(),
        )
        sink.queue.put("ns/sim/joint_states", payload, 1000 + seq)
    sink.start()
    sink.close()
    assert sink.error is None
    found = [
        (channel.topic, message.publish_time)
        for _, channel, message in make_reader(io.BytesIO(out.getvalue())).iter_messages()
    ]
    states = [sent for topic, sent in found if topic == "/ns/sim/joint_states"]
    assert states == [1000, 1001, 10, 11], "an impossible stamp becomes the receive time"
    assert [sent for topic, sent in found if topic == "/tf"] == [11], "only the well-formed one"
    assert sink.foxglove is not None
    assert sink.foxglove.unfit == 3
