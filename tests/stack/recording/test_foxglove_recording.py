"""A real lockstep recording opened as Foxglove opens it: every channel decodes, and the shipped
layout is the generated one and names what the recording holds."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from foxglove_checks import check_recording
from mcap.reader import make_reader

from velkin.robot.catalog import load_model
from velkin.schemas import foxglove as foxglove_schemas
from velkin.viewing.foxglove_layout import layout

TOOL_ERROR = 1e-9  # m: /tf's tool against velkin's kinematics


def test_a_recorded_run_shows_in_foxglove(recorded: dict[str, Any]) -> None:
    figures = check_recording(recorded["path"], load_model("rrbot"))
    print(f"\nrrbot run: {figures}")
    assert figures["tf_messages"] > 1500
    assert figures["tool_error"] <= TOOL_ERROR


def test_the_shipped_layout_is_the_generated_one_and_names_what_the_recording_holds(
    recorded: dict[str, Any],
) -> None:
    shipped = Path(foxglove_schemas.__file__).parent / "velkin-layout.json"
    assert shipped.read_text(encoding="utf-8") == layout("rrbot"), (
        "velkin foxglove-layout --output schemas/foxglove/velkin-layout.json"
    )
    nine = layout("arm9", joints=9)
    assert all(f'"/arm9/sim/joint_states.velocity[{i}]"' in nine for i in range(9))
    text = shipped.read_text(encoding="utf-8")
    paths = re.findall(r'"(?:value|topicPath|topic)": "(/[^"]+)"', text)
    assert len(paths) > 10
    first: dict[str, dict[str, Any]] = {}  # per topic, its first message (a tool one commanded)
    with recorded["path"].open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            decoded = json.loads(message.data)
            commanded = decoded.get("commanded_twist") is not None
            if channel.topic not in first and (commanded or not channel.topic.endswith("/tool")):
                first[channel.topic] = decoded
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in first, f"{path}: the recording has no {topic}"
        if field:
            name, index = re.fullmatch(r"(\w+)\[(\d+)\]", field).groups()  # type: ignore[union-attr]
            per_joint = name in ("velocity", "joint_velocity")  # entries past the arm's: empty
            assert int(index) < len(first[topic][name]) or per_joint, f"{path} not in {topic}"
