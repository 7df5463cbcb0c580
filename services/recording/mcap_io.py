"""velkin's MCAP files: their conventions, the writer's set-up, reading them back (messages in
order, decoded into their schema classes) and recovering what a killed recorder left.

Every file is read record by record (velkin.recording.mcap_reader: files are untrusted, and each
record is checked against caps before it is read or decompressed), a chunk at a time in memory
whatever the file's size. A file that a killed recorder left unfinished is read as far as it goes
by `velkin export` and `--recover`; the other readers refuse it with the hint to recover it.
"""

from __future__ import annotations

import logging
import os
import stat
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgspec
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from velkin import __version__
from velkin.recording.mcap_reader import (
    MAX_DECODED_BYTES,
    BadRecording,
    RecordReader,
    Unfinished,
)
from velkin.schemas import controller, sim
from velkin.schemas.base import DEFAULT_NAMESPACE, decode, trace_prefix
from velkin.schemas.scene import SCENE, Scene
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


def open_private(path: Path) -> IO[bytes]:
    """A file velkin writes a run into, readable by its owner only (0600): a recording holds the
    URDF and every command."""
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    if stat.S_ISREG(os.fstat(descriptor).st_mode):  # never a device's mode (/dev/null)
        os.fchmod(descriptor, 0o600)  # a file that was there keeps its mode otherwise
    return os.fdopen(descriptor, "wb")


def start_writer(stream: IO[bytes]) -> Writer:
    """An MCAP writer as velkin writes every file: zstd chunks, velkin's library string."""
    writer = Writer(stream, compression=CompressionType.ZSTD)
    writer.start(profile="", library=f"velkin {__version__}")
    return writer


def _summary_records(path: Path) -> Iterator[Metadata | Channel]:
    """The metadata and the channels (the summary's too) of a finished file, its chunks skipped
    unread; Unfinished for a file that breaks off."""
    with path.open("rb") as stream:
        reader = RecordReader(stream, str(path), contents=False)
        for record in reader.records():
            if isinstance(record, Metadata | Channel):
                yield record
        if reader.broke_off is not None:
            raise Unfinished(path, reader.broke_off)


def recorded_namespace(path: Path) -> str:
    """The namespace a finished recording was made under, from its metadata."""
    for record in _summary_records(path):
        is_run = isinstance(record, Metadata) and record.name in (RUN_METADATA, RECORDER_METADATA)
        if is_run and "namespace" in record.metadata:
            return record.metadata["namespace"]
    return DEFAULT_NAMESPACE


def run_metadata(path: Path) -> dict[str, str]:
    """The run's configuration (velkin.run metadata) of a finished recording; {} without one."""
    for record in _summary_records(path):
        if isinstance(record, Metadata) and record.name == RUN_METADATA:
            return dict(record.metadata)
    return {}


def recorded_topics(path: Path) -> list[str]:
    """The topics of a finished recording's channels (its summary repeats them)."""
    topics = {r.topic for r in _summary_records(path) if isinstance(r, Channel)}
    return sorted(topics or {message.topic for message in read_messages(path)})


@dataclass(frozen=True)
class Recorded:
    """One message as the recorder stored it."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


class MessageStream:
    """Every message of a file in the file's order (log-time order within each chunk), one chunk
    at a time in memory. A file that breaks off is read as far as it goes; `broke_off` says where
    once it has been read through, and `finished=True` raises Unfinished instead."""

    def __init__(self, path: Path, *, finished: bool) -> None:
        self.path, self.finished = path, finished
        self.broke_off: str | None = None

    def __iter__(self) -> Iterator[Recorded]:
        topics: dict[int, str] = {}
        with self.path.open("rb") as stream:
            reader = RecordReader(stream, str(self.path))
            for record in reader.records():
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
        self.broke_off = reader.broke_off
        if self.finished and self.broke_off is not None:
            raise Unfinished(self.path, self.broke_off)


def read_messages(path: Path) -> Iterator[Recorded]:
    """Every message of a finished MCAP file (Unfinished if it is not), in log-time order within
    each chunk (velkin's recorder writes them in the order it received them)."""
    return iter(MessageStream(path, finished=True))


@dataclass
class Run:
    """A recorded run, decoded: joint states, controller references, the tool stream, service
    calls and the scene."""

    namespace: str
    states: list[sim.JointState] = field(default_factory=list)
    references: list[controller.ControllerReference] = field(default_factory=list)
    tools: list[ToolState] = field(default_factory=list)
    calls: list[ServiceCall] = field(default_factory=list)
    scenes: list[Scene] = field(default_factory=list)  # as the simulator published it
    metadata: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)


def load_run(path: Path, *, namespace: str | None = None) -> Run:
    """Decode a finished velkin recording (the namespace from its metadata unless given)."""
    run = Run(namespace=namespace or recorded_namespace(path), metadata=run_metadata(path))
    kinds: dict[str, tuple[type[Any], list[Any]]] = {
        topic_for_key(sim.JOINT_STATES.key_in(run.namespace)): (sim.JointState, run.states),
        topic_for_key(controller.REFERENCE.key_in(run.namespace)): (
            controller.ControllerReference,
            run.references,
        ),
        topic_for_key(TOOL.key_in(run.namespace)): (ToolState, run.tools),
        topic_for_key(SCENE.key_in(run.namespace)): (Scene, run.scenes),
    }
    traces = topic_for_key(trace_prefix(run.namespace))
    for message in read_messages(path):
        run.counts[message.topic] = run.counts.get(message.topic, 0) + 1
        kind = kinds.get(message.topic)
        if len(message.data) > MAX_DECODED_BYTES:
            continue  # no message of these streams is that large: counted, not decoded
        try:
            if kind is not None:
                kind[1].append(decode(message.data, kind[0]))
            elif message.topic.startswith(traces):
                run.calls.append(decode(message.data, ServiceCall))
        except msgspec.DecodeError:
            continue  # a message this velkin does not understand: counted, not decoded
    return run


class _Recovery:
    """A broken file's records written into a new one as they are read: schemas and channels
    under the ids the writer gives them, messages of a known channel, metadata, attachments."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, int] = {}
        self.messages = 0

    def write(self, record: object) -> None:
        w = self.writer
        if isinstance(record, Schema) and record.id not in self.schemas:
            self.schemas[record.id] = w.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel) and record.id not in self.channels:
            self.channels[record.id] = w.register_channel(
                record.topic,
                record.message_encoding,
                self.schemas.get(record.schema_id, 0),
                record.metadata,
            )
        elif isinstance(record, Message) and record.channel_id in self.channels:
            channel = self.channels[record.channel_id]
            w.add_message(
                channel, record.log_time, record.data, record.publish_time, record.sequence
            )
            self.messages += 1
        elif isinstance(record, Metadata):
            w.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            w.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )


def recover(broken: Path, output: Path) -> int:
    """Write the messages of a broken file into a complete, indexed one as they are read (never
    more than a chunk of either in memory); how many. A file that breaks off, or whose next
    record is refused, gives what came before."""
    stopped_because: str | None = None
    with broken.open("rb") as source:
        reader = RecordReader(source, str(broken))  # not MCAP at all: refused, nothing written
        with open_private(output) as stream:
            recovery = _Recovery(start_writer(stream))
            try:
                for record in reader.records():
                    recovery.write(record)
                stopped_because = reader.broke_off
            except BadRecording as error:
                stopped_because = str(error)
            recovery.writer.finish()  # type: ignore[no-untyped-call]
    log.info(
        "recovered %d messages on %d channels from %s into %s%s",
        recovery.messages,
        len(recovery.channels),
        broken,
        output,
        f" (the file broke off: {stopped_because})" if stopped_because else "",
    )
    return recovery.messages
