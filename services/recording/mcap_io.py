"""Reading velkin's MCAP files back: messages in order, decoded into their schema classes.

A complete file is read through its index; a file that a killed recorder left unfinished is read
record by record as far as it goes (pitfalls: `make_reader` fails on it with a misleading error).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from velkin.schemas import controller, sim
from velkin.schemas.base import decode
from velkin.schemas.trace import ServiceCall

#: MCAP metadata record names that velkin writes.
RUN_METADATA = "velkin.run"
URDF_ATTACHMENT = "rrbot.urdf"


@dataclass(frozen=True)
class Recorded:
    """One message as the recorder stored it."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


def read_messages(path: Path) -> Iterator[Recorded]:
    """Every message of a finished MCAP file, in log-time order."""
    with path.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            yield Recorded(
                channel.topic,
                message.log_time,
                message.publish_time,
                message.sequence,
                message.data,
            )


@dataclass
class Salvage:
    """What could be read from an unfinished file, record by record."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    stopped_because: str | None = None


def salvage(path: Path) -> Salvage:
    """Read an MCAP file record by record until it ends or breaks off."""
    found = Salvage()
    with path.open("rb") as stream:
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Schema):
                    found.schemas[record.id] = record
                elif isinstance(record, Channel):
                    found.channels[record.id] = record
                elif isinstance(record, Message):
                    found.messages.append(record)
                elif isinstance(record, Attachment):
                    found.attachments.append(record)
                elif isinstance(record, Metadata):
                    found.metadata.append(record)
        except Exception as error:  # a broken file may break anywhere: keep what came before
            found.stopped_because = f"{type(error).__name__}: {error}"
    return found


@dataclass
class Run:
    """A recorded run, decoded: joint states, controller references and service calls."""

    namespace: str
    states: list[sim.JointState] = field(default_factory=list)
    references: list[controller.ControllerReference] = field(default_factory=list)
    calls: list[ServiceCall] = field(default_factory=list)
    metadata: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)


def load_run(path: Path, *, namespace: str | None = None) -> Run:
    """Decode a finished velkin recording (the namespace from its metadata unless given)."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        metadata: dict[str, str] = {}
        for record in reader.iter_metadata():
            if record.name == RUN_METADATA:
                metadata = dict(record.metadata)
    run = Run(namespace=namespace or metadata.get("namespace", "rrbot"), metadata=metadata)
    kinds: dict[str, tuple[type[Any], list[Any]]] = {
        f"/{run.namespace}/{sim.JOINT_STATES.key}": (sim.JointState, run.states),
        f"/{run.namespace}/{controller.REFERENCE.key}": (
            controller.ControllerReference,
            run.references,
        ),
    }
    trace_prefix = f"/{run.namespace}/trace/"
    for message in read_messages(path):
        run.counts[message.topic] = run.counts.get(message.topic, 0) + 1
        kind = kinds.get(message.topic)
        try:
            if kind is not None:
                kind[1].append(decode(message.data, kind[0]))
            elif message.topic.startswith(trace_prefix):
                run.calls.append(decode(message.data, ServiceCall))
        except (msgspec.ValidationError, msgspec.DecodeError):
            continue  # a message this velkin does not understand: counted, not decoded
    return run
