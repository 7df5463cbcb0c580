"""velkin's MCAP files: their conventions, the writer's set-up, reading them back (messages in
order, decoded into their schema classes) and recovering what a killed recorder left.

A complete file is read through its index; a file that a killed recorder left unfinished is read
record by record as far as it goes (pitfalls: `make_reader` fails on it with a misleading error).
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgspec
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from velkin import __version__
from velkin.schemas import controller, sim
from velkin.schemas.base import DEFAULT_NAMESPACE, decode, trace_prefix
from velkin.schemas.tool import TOOL, ToolState
from velkin.schemas.trace import ServiceCall

log = logging.getLogger("velkin.recording")

#: MCAP metadata record names that velkin writes: the run's configuration, once the stack answers,
#: and the recorder's own, at once.
RUN_METADATA = "velkin.run"
RECORDER_METADATA = "velkin.recorder"
GAPS_METADATA = "velkin.recorder.gaps"  # per topic: messages missing by their seq
DROPPED_METADATA = "velkin.recorder.dropped"  # per topic: dropped with the queue full
URDF_ATTACHMENT = "robot.urdf"  # the simulator's URDF, exactly as it read it


def topic_for_key(key: str) -> str:
    """The MCAP topic of a Zenoh key: `/` + key (Foxglove wants topics to begin with `/`)."""
    return f"/{key}"


def key_for_topic(topic: str) -> str:
    """The Zenoh key an MCAP topic was recorded from."""
    return topic.removeprefix("/")


def start_writer(stream: IO[bytes]) -> Writer:
    """An MCAP writer as velkin writes every file: zstd chunks, velkin's library string."""
    writer = Writer(stream, compression=CompressionType.ZSTD)
    writer.start(profile="", library=f"velkin {__version__}")
    return writer


def recorded_namespace(path: Path) -> str:
    """The namespace a finished recording was made under, from its metadata."""
    with path.open("rb") as stream:
        for record in make_reader(stream).iter_metadata():
            if record.name in (RUN_METADATA, RECORDER_METADATA) and "namespace" in record.metadata:
                return record.metadata["namespace"]
    return DEFAULT_NAMESPACE


def run_metadata(path: Path) -> dict[str, str]:
    """The run's configuration (velkin.run metadata) of a finished recording; {} without one."""
    with path.open("rb") as stream:
        for record in make_reader(stream).iter_metadata():
            if record.name == RUN_METADATA:
                return dict(record.metadata)
    return {}


@dataclass(frozen=True)
class Recorded:
    """One message as the recorder stored it."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


def stream_messages(path: Path) -> Iterator[Recorded]:
    """Every message of an MCAP file in the file's order, record by record: one chunk at a time
    in memory, whatever the file's size (an indexed reader's memory grew with it)."""
    topics: dict[int, str] = {}
    with path.open("rb") as stream:
        for record in StreamReader(stream, skip_magic=False).records:
            if isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message) and record.channel_id in topics:
                yield Recorded(
                    topics[record.channel_id],
                    record.log_time,
                    record.publish_time,
                    record.sequence,
                    record.data,
                )


def read_messages(path: Path) -> Iterator[Recorded]:
    """Every message of a finished MCAP file, in log-time order."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        for _, channel, message in reader.iter_messages(log_time_order=True):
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
    """A recorded run, decoded: joint states, controller references, the tool stream and
    service calls."""

    namespace: str
    states: list[sim.JointState] = field(default_factory=list)
    references: list[controller.ControllerReference] = field(default_factory=list)
    tools: list[ToolState] = field(default_factory=list)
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
    run = Run(namespace=namespace or recorded_namespace(path), metadata=metadata)
    kinds: dict[str, tuple[type[Any], list[Any]]] = {
        topic_for_key(sim.JOINT_STATES.key_in(run.namespace)): (sim.JointState, run.states),
        topic_for_key(controller.REFERENCE.key_in(run.namespace)): (
            controller.ControllerReference,
            run.references,
        ),
        topic_for_key(TOOL.key_in(run.namespace)): (ToolState, run.tools),
    }
    traces = topic_for_key(trace_prefix(run.namespace))
    for message in read_messages(path):
        run.counts[message.topic] = run.counts.get(message.topic, 0) + 1
        kind = kinds.get(message.topic)
        try:
            if kind is not None:
                kind[1].append(decode(message.data, kind[0]))
            elif message.topic.startswith(traces):
                run.calls.append(decode(message.data, ServiceCall))
        except msgspec.DecodeError:
            continue  # a message this velkin does not understand: counted, not decoded
    return run


def recover(broken: Path, output: Path) -> int:
    """Write the messages of a broken file into a complete, indexed one; how many."""
    found = salvage(broken)
    with output.open("wb") as stream:
        writer = start_writer(stream)
        schemas = {
            old: writer.register_schema(s.name, s.encoding, s.data)
            for old, s in found.schemas.items()
        }
        channels = {
            old: writer.register_channel(
                c.topic, c.message_encoding, schemas.get(c.schema_id, 0), c.metadata
            )
            for old, c in found.channels.items()
        }
        for message in found.messages:
            if message.channel_id in channels:
                writer.add_message(
                    channels[message.channel_id],
                    message.log_time,
                    message.data,
                    message.publish_time,
                    message.sequence,
                )
        for record in found.metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        for attachment in found.attachments:
            writer.add_attachment(
                attachment.create_time,
                attachment.log_time,
                attachment.name,
                attachment.media_type,
                attachment.data,
            )
        writer.finish()  # type: ignore[no-untyped-call]
    log.info(
        "recovered %d messages on %d channels from %s into %s%s",
        len(found.messages),
        len(found.channels),
        broken,
        output,
        f" (the file broke off: {found.stopped_because})" if found.stopped_because else "",
    )
    return len(found.messages)
