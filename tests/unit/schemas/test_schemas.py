"""The message contract: checked-in JSON Schemas equal the classes; bad input is refused."""

from __future__ import annotations

import json

import msgspec
import pytest
import zenoh
from paths import REPO

from velkin.schemas import (
    ENDPOINTS,
    TOPICS,
    all_messages,
    checked_in_schema_text,
    json_schema,
    json_schema_text,
    schema_for_key,
)
from velkin.schemas.base import Message, decode, encode
from velkin.schemas.controller import REFERENCE
from velkin.schemas.kinematics import InverseVelocityRequest, JacobianRequest
from velkin.schemas.sim import JointState
from velkin.schemas.trace import RECORDER_PROGRESS, ServiceCall


@pytest.mark.parametrize("message", all_messages(), ids=lambda m: m.__name__)
def test_checked_in_schema_equals_the_class(message: type[Message]) -> None:
    assert checked_in_schema_text(message) == json_schema_text(message), (
        f"schemas/json/{message.__name__}.json is stale: run python -m velkin.schemas.generate"
    )


@pytest.mark.parametrize("message", all_messages(), ids=lambda m: m.__name__)
def test_every_schema_is_a_json_object_schema(message: type[Message]) -> None:
    schema = json_schema(message)
    assert schema["type"] == "object"
    assert schema["title"] == message.__name__


def test_every_message_has_a_name_of_its_own() -> None:
    names = [m.__name__ for m in all_messages()]
    assert len(names) == len(set(names))


def test_every_key_is_unique_and_below_its_service() -> None:
    keys = [e.key for e in ENDPOINTS]
    assert len(keys) == len(set(keys))
    assert all(e.key.startswith(f"{e.service}/") for e in ENDPOINTS)
    assert {t.key for t in TOPICS} == {
        "sim/joint_states",
        "sim/effort",
        "sim/drive",
        "controller/reference",
        "controller/tool",
        "@recorder/progress",
        "sim/scene",
    }


def test_the_recorders_progress_is_a_verbatim_key_that_ns_star_star_does_not_match() -> None:
    """Flow control between the recorders and the simulator: never recorded, never shown."""
    progress = zenoh.KeyExpr(RECORDER_PROGRESS.key_in("rrbot"))
    assert not zenoh.KeyExpr("rrbot/**").intersects(progress)
    assert zenoh.KeyExpr("rrbot/@recorder/progress").intersects(progress)


def test_keys_map_back_to_their_message_classes() -> None:
    assert schema_for_key("rrbot/sim/joint_states", "rrbot") is JointState
    assert schema_for_key("lab/controller/reference", "lab") is REFERENCE.message
    assert schema_for_key("rrbot/trace/kinematics/jacobian", "rrbot") is ServiceCall
    assert schema_for_key("rrbot/unknown", "rrbot") is None


@pytest.mark.parametrize(
    ("payload", "complaint"),
    [
        (b'{"q": []}', "length >= 1"),  # the length per joint: the service knows the robot
        (b'{"q": [1, [1, 2, 3]]}', "must be one vector"),
        (b'{"q": [NaN, 2, 3]}', "malformed"),
        (b'{"q": [1e999, 2, 3]}', "out of range"),
        (b'{"q": ["a", 2, 3]}', "got `str`"),
        (b'{"q": [true, 2, 3]}', "got `bool`"),
        (b'{"qq": [1, 2, 3]}', "unknown field `qq`"),
        (b"[1, 2, 3]", "Expected `object`"),
        (b"\xff\xfe", "malformed"),
    ],
)
def test_bad_requests_are_refused_naming_the_problem(payload: bytes, complaint: str) -> None:
    with pytest.raises((msgspec.ValidationError, msgspec.DecodeError), match=None) as caught:
        decode(payload, JacobianRequest)
    assert complaint in str(caught.value)


def test_a_batch_and_a_single_configuration_both_decode() -> None:
    assert decode(b'{"q": [0, 1, 2]}', JacobianRequest).q == [0.0, 1.0, 2.0]
    assert decode(b'{"q": [[0, 1, 2], [3, 4, 5]]}', JacobianRequest).q == [
        [0.0, 1.0, 2.0],
        [3.0, 4.0, 5.0],
    ]


def test_defaults_and_round_trip() -> None:
    request = decode(b'{"q": [0, 1, 2], "velocity": [0, 0.2, 0]}', InverseVelocityRequest)
    assert request.method == "damped"
    assert decode(encode(request), InverseVelocityRequest) == request
    state = JointState(
        seq=1,
        stamp_ns=2,
        sim_time_s=0.5,
        position=[0, 1, 2],
        velocity=[0, 0, 0],
        effort=[0, 0, 9.81],
    )
    assert json.loads(encode(state))["held"] is False


def test_every_wall_clock_stamp_warns_javascript_readers_of_its_size() -> None:
    """stamp_ns (~1.8e18) is above 2**53: a double holds it only to ~100 ns."""
    found = 0

    def walk(node: object) -> None:
        nonlocal found
        if isinstance(node, dict):
            stamp = node.get("properties", {}).get("stamp_ns")
            if stamp is not None:
                found += 1
                assert "2**53" in stamp.get("description", ""), stamp
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    for path in sorted((REPO / "schemas" / "json").glob("*.json")):
        walk(json.loads(path.read_text()))
    assert found >= 5
