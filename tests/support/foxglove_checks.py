"""Checks of a recording's Foxglove channels, shared by the tests of the rrbot and panda runs:
each message against Foxglove's published JSON Schema, and /tf composed link by link against
velkin's forward kinematics."""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fastjsonschema
import jsonschema
import numpy as np
from mcap.reader import make_reader
from numpy.typing import NDArray

from velkin.recording.foxglove import COMMANDED_TWIST_TOPIC, ROBOT_DESCRIPTION_TOPIC, TF_TOPIC
from velkin.recording.foxglove_scene import NEAREST_PAIR_TOPIC, SCENE_TOPIC
from velkin.recording.mcap_io import recorded_namespace
from velkin.robot.chain_kinematics import ChainKinematics
from velkin.robot.inverse_position import quaternion_matrix
from velkin.robot.model import RobotModel
from velkin.schemas import foxglove as foxglove_schemas

Array = NDArray[np.float64]
FOXGLOVE_TOPICS = (
    TF_TOPIC,
    ROBOT_DESCRIPTION_TOPIC,
    COMMANDED_TWIST_TOPIC,
    SCENE_TOPIC,
    NEAREST_PAIR_TOPIC,
)


@dataclass(frozen=True)
class SchemaCheck:
    """One of Foxglove's published JSON Schemas, compiled (fastjsonschema: a message checked in
    about 45 µs, where jsonschema's validator took about 1 ms, the suite's recordings holding
    thousands). Stricter than jsonschema's Draft 2020-12 in one keyword: it holds a string of
    `contentEncoding: base64` to be base64, where 2020-12 takes it as an annotation."""

    name: str
    check: Callable[[object], object]

    def validate(self, message: object) -> None:
        """Raise fastjsonschema.JsonSchemaException, naming the field, if `message` breaks it."""
        self.check(message)


@functools.cache
def validator(name: str) -> SchemaCheck:
    """The schema `name`, itself checked once against its metaschema (jsonschema), compiled."""
    schema = foxglove_schemas.schema(name)
    jsonschema.validators.validator_for(schema).check_schema(schema)
    return SchemaCheck(name, fastjsonschema.compile(schema))


def matrix(transform: dict[str, Any]) -> Array:
    """A foxglove FrameTransform as the 4x4 parent_from_child."""
    result = np.eye(4)
    result[:3, :3] = quaternion_matrix(np.array([transform["rotation"][k] for k in "xyzw"]))
    result[:3, 3] = [transform["translation"][k] for k in "xyz"]
    return result


def compose(transforms: list[dict[str, Any]], base: str, link: str) -> Array:
    """base_from_link, walking from `link` up its parents to `base`."""
    by_child = {t["child_frame_id"]: t for t in transforms}
    result = np.eye(4)
    while link != base:
        transform = by_child[link]
        result = matrix(transform) @ result
        link = transform["parent_frame_id"]
    return result


def largest_tool_error(model: RobotModel, q: Array, messages: list[dict[str, Any]]) -> float:
    """The largest difference (m, and unit-free in the rotation) between the tool pose /tf gives
    and the one velkin's kinematics gives, over rows of q and their /tf messages."""
    expected = ChainKinematics(model).tool_pose(q)
    composed = np.array(
        [compose(m["transforms"], model.base_link, model.tool_link) for m in messages]
    )
    return float(np.max(np.abs(composed - expected)))


def foxglove_messages(
    path: Path, namespace: str = "rrbot"
) -> dict[str, list[tuple[int, int, dict[str, Any]]]]:
    """Per Foxglove topic: (log_time, publish_time, decoded message), in file order; and the
    joint states as `joint_states` (publish_time = stamp_ns is how /tf pairs with them)."""
    found: dict[str, list[tuple[int, int, dict[str, Any]]]] = {
        t: [] for t in (*FOXGLOVE_TOPICS, "joint_states")
    }
    with path.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            topic = channel.topic
            if topic == f"/{namespace}/sim/joint_states":
                topic = "joint_states"
            if topic in found:
                found[topic].append(
                    (message.log_time, message.publish_time, json.loads(message.data))
                )
    return found


def schema_names(path: Path) -> dict[str, tuple[str, str]]:
    """Per topic: its schema's name and encoding."""
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    return {
        c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding)
        for c in summary.channels.values()
        if c.schema_id in summary.schemas
    }


def check_recording(path: Path, model: RobotModel) -> dict[str, float]:
    """Every Foxglove message valid, one /tf per joint state from the first on, each putting the
    tool where FK of that state's positions does; the figures found."""
    schemas = schema_names(path)
    assert schemas[TF_TOPIC] == ("foxglove.FrameTransforms", "jsonschema")
    assert schemas[COMMANDED_TWIST_TOPIC] == ("foxglove.SceneUpdate", "jsonschema")
    assert schemas[ROBOT_DESCRIPTION_TOPIC] == ("std_msgs/msg/String", "jsonschema")
    found = foxglove_messages(path, recorded_namespace(path))
    (description,) = found[ROBOT_DESCRIPTION_TOPIC]
    assert f'<robot name="{model.name}"' in description[2]["data"]
    frames = validator("foxglove.FrameTransforms")
    for _, _, message in found[TF_TOPIC]:
        frames.validate(message)
    scenes = validator("foxglove.SceneUpdate")
    for _, _, message in found[COMMANDED_TWIST_TOPIC]:
        scenes.validate(message)
    states = {stamp: state for _, stamp, state in found["joint_states"]}
    tf = [(stamp, message) for _, stamp, message in found[TF_TOPIC]]
    assert tf, "no /tf at all"
    first = min(stamp for stamp, _ in tf)
    after = [s for stamp, s in states.items() if stamp >= first]
    assert len(tf) == len(after), "one /tf per joint state from the first on"
    q = np.array([states[stamp]["position"] for stamp, _ in tf])
    error = largest_tool_error(model, q, [m for _, m in tf])
    links = {t["child_frame_id"] for t in tf[0][1]["transforms"]}
    return {"tf_messages": len(tf), "tool_error": error, "links": len(links)}
