"""velkin's message contract: one typed class per message, its key beside it, its JSON Schema.

The JSON Schema files in `schemas/json/` are generated from these classes
(`python -m velkin.schemas.generate`) and checked in; a test fails when they drift.

- base.py: what every message shares: base classes, vector types, encoding, keys.
- sim.py: the simulator's messages (`NS/sim/`).
- kinematics.py: the kinematics service's messages (`NS/kinematics/`).
- controller.py: the controller's messages (`NS/controller/`).
- tool.py: the tool each period: where it is, how it moves, what it was told.
- scene.py: the world around the arm: the scene file's obstacles (`--scene FILE`), `NS/scene`.
- trace.py: the trace of service calls, the recorder's and viewer's status, and how far a
  recorder has written.
- lifecycle.py: what runs under a namespace, and how `velkin up` is stopped.
- generate.py: writes (or checks) the JSON Schema files.
- foxglove/: the Foxglove messages' JSON Schemas, as Foxglove publishes them.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

import msgspec

from velkin.schemas import controller, kinematics, lifecycle, scene, sim, trace
from velkin.schemas.base import Endpoint, ErrorReply, Message, Topic
from velkin.schemas.trace import ServiceCall

ENDPOINTS: tuple[Endpoint[Any, Any], ...] = (
    kinematics.ENDPOINTS
    + sim.ENDPOINTS
    + controller.ENDPOINTS
    + trace.ENDPOINTS
    + lifecycle.ENDPOINTS
    + scene.ENDPOINTS
)
TOPICS: tuple[Topic[Any], ...] = sim.TOPICS + controller.TOPICS + trace.TOPICS + scene.TOPICS


def all_messages() -> list[type[Message]]:
    """Every message class that crosses the wire, each once, sorted by name."""
    classes: set[type[Message]] = {ErrorReply, ServiceCall}
    classes.update(t.message for t in TOPICS)
    for endpoint in ENDPOINTS:
        classes.update((endpoint.request, endpoint.reply))
    return sorted(classes, key=lambda c: c.__name__)


def json_schema(message: type[Message]) -> dict[str, Any]:
    """The message's JSON Schema with the message itself at the top (`type: object`)."""
    generated = msgspec.json.schema(message)
    definitions: dict[str, Any] = generated["$defs"]
    schema: dict[str, Any] = {"$schema": "https://json-schema.org/draft/2020-12/schema"}
    schema.update(definitions.pop(message.__name__))
    if definitions:
        schema["$defs"] = definitions
    return schema


def json_schema_text(message: type[Message]) -> str:
    """The schema as the checked-in file holds it."""
    return json.dumps(json_schema(message), indent=2, sort_keys=True) + "\n"


def checked_in_schema_text(message: type[Message]) -> str:
    """The checked-in schema file of a message."""
    path = resources.files("velkin.schemas").joinpath("json", f"{message.__name__}.json")
    return path.read_text(encoding="utf-8")


def schema_for_key(key: str, namespace: str) -> type[Message] | None:
    """The message class published on a key expression, if velkin knows it."""
    relative = key.removeprefix(f"{namespace}/")
    if relative.startswith("trace/"):
        return ServiceCall
    for topic in TOPICS:
        if topic.key == relative:
            return topic.message
    return None
