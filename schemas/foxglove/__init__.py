"""The JSON Schemas of the Foxglove messages velkin writes, as Foxglove publishes them: the
`@foxglove/schemas` npm package, version 2.1.0 (MIT licence; the same schemas as the
`foxglove-sdk` Python package's), `dist/jsonschema/index.js`, each written out with
`JSON.stringify(schema, null, 2)`. `std_msgs.String.json` is velkin's own: the one field of ROS 2's
std_msgs/msg/String, the message Foxglove's URDF layer reads a robot description from.

Refresh them with `make foxglove-schemas` (needs npm)."""

from __future__ import annotations

import functools
import json
from importlib import resources
from typing import Any

#: Schema name (its `title`) -> the file holding it.
FILES = {
    "foxglove.FrameTransforms": "FrameTransforms.json",
    "foxglove.SceneUpdate": "SceneUpdate.json",
    "std_msgs/msg/String": "std_msgs.String.json",
}


def schema_text(name: str) -> str:
    """The JSON Schema called `name` (a key of FILES), as the file holds it."""
    return resources.files(__name__).joinpath(FILES[name]).read_text(encoding="utf-8")


@functools.cache
def schema(name: str) -> dict[str, Any]:
    loaded: dict[str, Any] = json.loads(schema_text(name))
    return loaded
