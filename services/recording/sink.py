"""The recorder's MCAP sink: the writer, the one thread that owns it (the writer has no lock), and
the bounded queue that feeds it.

Memory is bounded in bytes, whatever the writer does: a Zenoh callback appends each sample (key,
payload, receive time) to a queue of at most `queue_limit_bytes`; when it is full the sample is
dropped and counted per channel (`dropped`). The callback does nothing else, so that Zenoh's
delivery never waits for the writer. The writer thread wakes every batch_interval_s, takes the
whole queue and writes it. Each stream's `seq` is checked as it is written: a jump from `last` to
`seq > last + 1` counts `seq - last - 1` missing in `gaps` (lost anywhere: by the senders, which
drop rather than wait for a frozen observer, or in the queue), a lower seq is a restart, not a gap.
At the end both counts go into the file's metadata (GAPS_METADATA, DROPPED_METADATA).

A write error (a full disk) is never silent: the sink stops taking samples, logs the file and
errno and keeps the error in `error`. What was flushed before stays on disk for
`velkin record --recover`; the unfinished file is not touched again.

Once the recorder knows the robot (`submit_scene`), the writer also writes the Foxglove channels
of each batch (velkin.recording.foxglove_channels). Long because the queue, the seq gaps and the
thread that drains the one into the file are one mechanism, read together.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, Any

import msgspec
import zenoh

from velkin.process import RateLimitedLog
from velkin.recording.foxglove import MAX_NS, FoxgloveScene
from velkin.recording.foxglove_channels import FoxgloveChannels
from velkin.recording.mcap_io import (
    DROPPED_METADATA,
    GAPS_METADATA,
    start_writer,
    topic_for_key,
)
from velkin.schemas import json_schema_text, schema_for_key
from velkin.schemas.base import Message, decode, trace_prefix
from velkin.schemas.scene import SCENE

log = logging.getLogger("velkin.recorder")

DEFAULT_QUEUE_LIMIT_BYTES = 64 * 1024 * 1024
#: What a queued sample costs besides its key and payload: the tuple, the str, the bytes and the
#: int objects around them (CPython, 64 bit), so that a flood of tiny samples is bounded too.
ENTRY_OVERHEAD_BYTES = 200

Entry = tuple[str, bytes, int]  # key, payload, received_ns


class _Stamp(Message, kw_only=True):
    """The two fields the recorder reads from any message, when it has them."""

    seq: int | None = None
    stamp_ns: int | None = None


@dataclass(frozen=True)
class _Extra:
    """Metadata or an attachment, written in turn with the messages."""

    name: str
    metadata: dict[str, str] | None = None
    attachment: bytes | None = None
    media_type: str = ""
    scene: FoxgloveScene | None = None  # the robot, for the Foxglove channels


class SampleQueue:
    """Samples received and not yet written, at most `limit_bytes` of them (counting those the
    writer has taken until it has written them); beyond that, dropped and counted per topic."""

    def __init__(self, limit_bytes: int) -> None:
        self.limit_bytes = limit_bytes
        self.queued_bytes = 0
        self.dropped: dict[str, int] = {}
        self._entries: list[Entry] = []
        self._untaken_bytes = 0
        self._closed = False
        self._lock = threading.Lock()
        self._report_drop = RateLimitedLog(log, "the recorder's queue is full: samples dropped")

    def put(self, key: str, payload: bytes, received_ns: int) -> None:
        size = len(key) + len(payload) + ENTRY_OVERHEAD_BYTES
        with self._lock:
            if self._closed:
                return
            if self.queued_bytes + size <= self.limit_bytes:
                self._entries.append((key, payload, received_ns))
                self.queued_bytes += size
                self._untaken_bytes += size
                return
            topic = topic_for_key(key)
            self.dropped[topic] = self.dropped.get(topic, 0) + 1
        self._report_drop(f"{key} ({self.limit_bytes} bytes queued)")

    def take(self) -> tuple[list[Entry], int]:
        """Everything queued, and its size in bytes: `release` that once it is written."""
        with self._lock:
            entries, self._entries = self._entries, []
            size, self._untaken_bytes = self._untaken_bytes, 0
        return entries, size

    def release(self, size_bytes: int) -> None:
        with self._lock:
            self.queued_bytes -= size_bytes

    def close(self) -> None:
        """Take nothing more, and let go of what is queued."""
        with self._lock:
            self._closed = True
            self._entries, self.queued_bytes, self._untaken_bytes = [], 0, 0


class SeqGaps:
    """Messages missing per topic, from jumps in their seq."""

    def __init__(self) -> None:
        self.missing: dict[str, int] = {}
        self._last: dict[str, int] = {}

    @property
    def latest(self) -> dict[str, int]:  # the seq last written per topic: how far it has got
        return dict(self._last)

    def last(self, topic: str) -> int | None:
        """The seq last written on one topic (None: none yet)."""
        return self._last.get(topic)

    def see(self, topic: str, seq: int) -> None:
        last = self._last.get(topic)
        self._last[topic] = seq
        if last is None:
            self.missing[topic] = 0
        elif seq > last + 1:
            self.missing[topic] += seq - last - 1


@dataclass(frozen=True)
class _Channel:
    """An MCAP channel, and whether its messages' seq tells what is missing."""

    id: int
    topic: str
    checks_seq: bool  # a trace's seq counts all of its service's calls, not this key's


def totalled(counts: dict[str, int]) -> dict[str, str]:
    """Counts per topic as MCAP metadata (strings), with their total."""
    return {"total": str(sum(counts.values())), **{t: str(n) for t, n in sorted(counts.items())}}


class McapSink:
    """The MCAP writer, the thread that owns it, and the queue that feeds it (see the module)."""

    def __init__(
        self,
        stream: IO[bytes],
        namespace: str,
        *,
        flush_interval_s: float = 1.0,
        batch_interval_s: float = 0.005,
        queue_limit_bytes: int = DEFAULT_QUEUE_LIMIT_BYTES,
        on_batch: Callable[[], None] | None = None,
    ) -> None:
        self.stream, self.namespace = stream, namespace
        self.on_batch = on_batch  # after each batch is written, on the writer's thread
        self.name = str(getattr(stream, "name", "the output"))
        self.flush_interval_s = flush_interval_s
        self.batch_interval_s = min(batch_interval_s, flush_interval_s)
        self.writer = start_writer(stream)
        self.extras: queue.SimpleQueue[_Extra] = queue.SimpleQueue()
        self.queue = SampleQueue(queue_limit_bytes)
        self.gaps = SeqGaps()
        self.counts: dict[str, int] = {}
        self.flushes = 0
        self.error: str | None = None
        self.subscriber: Any = None
        self.foxglove: FoxgloveChannels | None = None  # from submit_scene on
        #: the obstacles' scene (published once, as the simulator starts), kept for the Foxglove
        #: channels when it comes before they start
        self._scene_key = SCENE.key_in(namespace)
        self._early_scene: list[Entry] = []
        self._trace_prefix = trace_prefix(namespace)
        self._channels: dict[str, _Channel] = {}
        self._schemas: dict[type[Message], int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)

    def subscribe(self, session: zenoh.Session, key: str) -> None:
        """Record every sample on `key` from now on."""
        put = self.queue.put

        def on_sample(sample: zenoh.Sample) -> None:  # on Zenoh's thread: no more than this
            put(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())

        self.subscriber = session.declare_subscriber(key, on_sample)

    def submit_metadata(self, name: str, values: dict[str, str]) -> None:
        self.extras.put(_Extra(name, metadata=values))

    def submit_attachment(self, name: str, data: bytes, media_type: str) -> None:
        self.extras.put(_Extra(name, attachment=data, media_type=media_type))

    def submit_scene(self, scene: FoxgloveScene) -> None:
        """From now on, write the Foxglove channels of this robot too."""
        self.extras.put(_Extra("foxglove", scene=scene))

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        """Write what has come, then the summary and index. Safe to call twice."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    @property
    def written(self) -> dict[str, int]:
        """Messages written per channel: those received and the Foxglove ones derived."""
        derived = {} if self.foxglove is None else self.foxglove.counts
        return {**self.counts, **derived}

    def _run(self) -> None:
        try:
            self._write_until_stopped()
            self._write_until_quiet()
            if self.foxglove is not None:
                self.foxglove.flush()
            self.writer.add_metadata(GAPS_METADATA, totalled(self.gaps.missing))
            self.writer.add_metadata(DROPPED_METADATA, totalled(self.queue.dropped))
            self.writer.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
            self.stream.flush()  # here, so that a full disk shows in this thread
        except OSError as error:
            self._fail(error)

    def _write_until_stopped(self) -> None:
        next_flush = time.monotonic() + self.flush_interval_s
        while not self._stop.wait(self.batch_interval_s):
            self._write_pending()
            if self.on_batch is not None:
                self.on_batch()
            if time.monotonic() >= next_flush:
                self.writer.flush()  # type: ignore[no-untyped-call]
                self.flushes += 1
                next_flush = time.monotonic() + self.flush_interval_s

    def _fail(self, error: OSError) -> None:
        """Stop recording for good: memory must not grow behind a writer that cannot write."""
        self.queue.close()
        if self.subscriber is not None:
            self.subscriber.undeclare()
        self.error = f"cannot write {self.name}: {error}"
        log.error(
            "%s: recording stopped (`velkin record --recover` keeps what was flushed)", self.error
        )

    def _write_until_quiet(self, *, quiet_s: float = 0.2, limit_s: float = 2.0) -> None:
        """On the way out, keep what is still in flight: write until nothing came for quiet_s."""
        self._write_pending()
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            before = self.messages
            time.sleep(quiet_s)
            self._write_pending()
            if self.messages == before:
                return

    def _write_pending(self) -> None:
        while not self.extras.empty():  # this thread is the only one that takes
            self._write_extra(self.extras.get_nowait())
        entries, size_bytes = self.queue.take()
        for key, payload, received_ns in entries:
            self._write_sample(key, payload, received_ns)
        if self.foxglove is not None:
            self.foxglove.write(entries)
        else:
            self._early_scene = [e for e in entries if e[0] == self._scene_key][-1:] or (
                self._early_scene
            )
        del entries  # let go of the payloads before the queue may take as many again
        self.queue.release(size_bytes)

    def _write_extra(self, extra: _Extra) -> None:
        if extra.scene is not None:
            self.foxglove = FoxgloveChannels(self.writer, self.namespace, extra.scene)
            self.foxglove.write_description(time.time_ns())
            self.foxglove.write(self._early_scene)
        elif extra.metadata is not None:
            self.writer.add_metadata(extra.name, extra.metadata)
        elif extra.attachment is not None:
            now = time.time_ns()
            self.writer.add_attachment(now, now, extra.name, extra.media_type, extra.attachment)

    def _write_sample(self, key: str, payload: bytes, received_ns: int) -> None:
        channel = self._channel(key)
        try:
            stamp = decode(payload, _Stamp)
        except msgspec.DecodeError:
            stamp = _Stamp()
        sent = stamp.stamp_ns  # a sender's: MCAP takes 0 .. 2^64, a forged one is replaced
        self.writer.add_message(
            channel.id,
            log_time=received_ns,
            data=payload,
            publish_time=sent if sent is not None and 0 <= sent < MAX_NS else received_ns,
            sequence=(stamp.seq or 0) & 0xFFFFFFFF,
        )
        if stamp.seq is not None and channel.checks_seq:
            self.gaps.see(channel.topic, stamp.seq)
        self.counts[channel.topic] = self.counts.get(channel.topic, 0) + 1

    def _channel(self, key: str) -> _Channel:
        channel = self._channels.get(key)
        if channel is None:
            kind = schema_for_key(key, self.namespace)
            schema = 0  # a key velkin does not know: JSON without a schema
            if kind is not None:
                schema = self._schemas.get(kind, 0)
                if not schema:
                    schema = self.writer.register_schema(
                        kind.__name__, "jsonschema", json_schema_text(kind).encode()
                    )
                    self._schemas[kind] = schema
            topic = topic_for_key(key)
            channel = _Channel(
                self.writer.register_channel(topic, "json", schema),
                topic,
                checks_seq=not key.startswith(self._trace_prefix),
            )
            self._channels[key] = channel
        return channel
