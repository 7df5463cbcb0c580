"""`velkin record --output FILE.mcap`: every sample under NS/** into an MCAP file, as it arrives.

One channel per key (topic `/` + key), JSON messages under the checked-in JSON Schema of their
class; log_time is when the recorder received a message (its writer takes messages from the
subscription every 5 ms, so to within that), publish_time its sender's stamp_ns, and sequence its
seq. Chunks are zstd-compressed and flushed at least every --flush-interval-s, so a recorder killed
with SIGKILL loses at most that much; SIGINT or SIGTERM finishes the file with its summary and
index. The run's configuration (namespace, clock, rate, gains, velkin version) goes into the
file's metadata and the URDF into an attachment, as soon as the stack answers.

`velkin record --recover BROKEN.mcap --output FIXED.mcap` turns the file a killed recorder left
into a complete, indexed one, holding everything up to its last flush.
"""

from __future__ import annotations

import argparse
import json
import logging
import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import msgspec
import zenoh

from velkin import __version__
from velkin.process import add_nice_argument, lower_priority, setup_logging, stop_event_on_signals
from velkin.recording.mcap_io import (
    RECORDER_METADATA,
    RUN_METADATA,
    URDF_ATTACHMENT,
    recover,
    start_writer,
    topic_for_key,
)
from velkin.schemas import controller as control
from velkin.schemas import json_schema_text, schema_for_key, sim
from velkin.schemas.base import Message
from velkin.schemas.trace import RECORDER_STATUS, RecorderStatus
from velkin.transport.rpc import NoReply, RemoteError, Service, call, wait_for_services
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options

log = logging.getLogger("velkin.recorder")


class _Stamp(msgspec.Struct):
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


#: Samples the subscription may hold while the writer catches up (about 10 minutes of a stack
#: at 1 kHz); beyond it Zenoh holds back delivery rather than drop anything.
SUBSCRIPTION_CAPACITY = 2_000_000


class McapSink:
    """The MCAP writer and the thread that owns it.

    The thread wakes every batch_interval_s and writes everything that came meanwhile: the
    subscription's samples wait in a Zenoh FIFO channel (no Python runs per message until then),
    metadata and attachments in a queue. One wake-up per batch, not per message, keeps the
    recorder's share of the CPU small, and nothing in Zenoh's delivery path waits for Python.
    """

    def __init__(
        self,
        stream: IO[bytes],
        namespace: str,
        *,
        flush_interval_s: float = 1.0,
        batch_interval_s: float = 0.005,
    ) -> None:
        self.namespace = namespace
        self.flush_interval_s = flush_interval_s
        self.batch_interval_s = min(batch_interval_s, flush_interval_s)
        self.writer = start_writer(stream)
        self.extras: queue.SimpleQueue[_Extra] = queue.SimpleQueue()
        self.counts: dict[str, int] = {}
        self.flushes = 0
        self.subscriber: Any = None
        self._channels: dict[str, int] = {}
        self._schemas: dict[type[Message], int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)

    def subscribe(self, session: zenoh.Session, key: str) -> None:
        """Record every sample on `key` from now on."""
        self.subscriber = session.declare_subscriber(
            key, zenoh.handlers.FifoChannel(SUBSCRIPTION_CAPACITY)
        )

    def submit_metadata(self, name: str, values: dict[str, str]) -> None:
        self.extras.put(_Extra(name, metadata=values))

    def submit_attachment(self, name: str, data: bytes, media_type: str) -> None:
        self.extras.put(_Extra(name, attachment=data, media_type=media_type))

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

    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_interval_s
        try:
            while True:
                stopping = self._stop.wait(self.batch_interval_s)
                self._write_pending()
                if stopping:
                    self._write_until_quiet()
                    break
                if time.monotonic() >= next_flush:
                    self.writer.flush()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
                    self.flushes += 1
                    next_flush = time.monotonic() + self.flush_interval_s
        finally:
            self.writer.finish()  # type: ignore[no-untyped-call]

    def _write_until_quiet(self, *, quiet_s: float = 0.2, limit_s: float = 2.0) -> None:
        """On the way out, keep what is still in flight: write until nothing came for quiet_s."""
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            before = self.messages
            time.sleep(quiet_s)
            self._write_pending()
            if self.messages == before:
                return

    def _write_pending(self) -> None:
        while True:
            try:
                self._write_extra(self.extras.get_nowait())
            except queue.Empty:
                break
        if self.subscriber is None:
            return
        received_ns = time.time_ns()  # to within batch_interval_s: the channel keeps no times
        while (sample := self.subscriber.try_recv()) is not None:
            self._write_sample(str(sample.key_expr), sample.payload.to_bytes(), received_ns)

    def _write_extra(self, extra: _Extra) -> None:
        if extra.metadata is not None:
            self.writer.add_metadata(extra.name, extra.metadata)
        elif extra.attachment is not None:
            now = time.time_ns()
            self.writer.add_attachment(now, now, extra.name, extra.media_type, extra.attachment)

    def _write_sample(self, key: str, payload: bytes, received_ns: int) -> None:
        channel = self._channel(key)
        try:
            stamp = msgspec.json.decode(payload, type=_Stamp)
        except (msgspec.ValidationError, msgspec.DecodeError):
            stamp = _Stamp()
        self.writer.add_message(
            channel,
            log_time=received_ns,
            data=payload,
            publish_time=stamp.stamp_ns if stamp.stamp_ns is not None else received_ns,
            sequence=(stamp.seq or 0) & 0xFFFFFFFF,
        )
        topic = topic_for_key(key)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _channel(self, key: str) -> int:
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
            channel = self.writer.register_channel(topic_for_key(key), "json", schema)
            self._channels[key] = channel
        return channel


def record_run_configuration(
    session: zenoh.Session,
    namespace: str,
    sink: McapSink,
    *,
    timeout_s: float,
    stop: threading.Event,
) -> None:
    """Once the simulator and controller answer, write their configuration and the URDF."""
    deadline = time.monotonic() + timeout_s
    while not stop.is_set():
        try:
            wait_for_services(session, namespace, ["sim", "controller"], timeout_s=1.0)
            robot = call(session, namespace, sim.ROBOT, sim.RobotRequest())
            gains = call(session, namespace, control.GAINS, control.GainsRequest())
            break
        except (TimeoutError, NoReply, RemoteError):
            if time.monotonic() > deadline:
                log.warning("no simulator and controller answered: the run's metadata is partial")
                return
    else:
        return
    sink.submit_metadata(
        RUN_METADATA,
        {
            "namespace": namespace,
            "velkin_version": __version__,
            "robot": robot.name,
            "clock": robot.clock,
            "period_s": repr(robot.period_s),
            "physics_step_s": repr(robot.physics_step_s),
            "profile": gains.profile,
            "control_rate_hz": repr(gains.rate_hz),
            "gains": msgspec.json.encode(gains).decode(),
            "joints": json.dumps([j.name for j in robot.joints]),
        },
    )
    sink.submit_attachment(URDF_ATTACHMENT, robot.urdf.encode(), "application/xml")
    log.info("recorded the run's configuration (clock %s, profile %s)", robot.clock, gains.profile)


@dataclass(frozen=True)
class RecorderConfig:
    """Where and how to record."""

    output: Path
    flush_interval_s: float = 1.0
    metadata_timeout_s: float = 60.0
    progress_interval_s: float = 5.0


def run(config: RecorderConfig, options: ZenohOptions, stop: threading.Event) -> dict[str, int]:
    """Record until `stop` is set; the messages written per channel."""
    namespace = options.namespace
    config.output.parent.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    with config.output.open("wb") as stream, open_session(options) as session:
        sink = McapSink(stream, namespace, flush_interval_s=config.flush_interval_s)
        sink.submit_metadata(
            RECORDER_METADATA,
            {
                "namespace": namespace,
                "velkin_version": __version__,
                "started_ns": str(time.time_ns()),
            },
        )
        sink.subscribe(session, f"{namespace}/**")
        sink.start()
        try:
            service = Service(session, namespace, "recorder")
            service.serve(
                RECORDER_STATUS,
                lambda _: RecorderStatus(
                    output=str(config.output),
                    messages=sink.messages,
                    channels=dict(sink.counts),
                    flushes=sink.flushes,
                    seconds=time.monotonic() - started,
                ),
            )
            service.ready()
            log.info("recording %s/** to %s", namespace, config.output)
            threading.Thread(
                target=record_run_configuration,
                args=(session, namespace, sink),
                kwargs={"timeout_s": config.metadata_timeout_s, "stop": stop},
                daemon=True,
            ).start()
            while not stop.wait(config.progress_interval_s):
                log.info("recorded %d messages on %d channels", sink.messages, len(sink.counts))
        finally:
            sink.close()
    for topic, count in sorted(sink.counts.items()):
        log.info("%8d  %s", count, topic)
    log.info(
        "wrote %d messages on %d channels to %s", sink.messages, len(sink.counts), config.output
    )
    return dict(sink.counts)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--output", type=Path, required=True, help="the MCAP file to write")
    parser.add_argument(
        "--recover",
        type=Path,
        metavar="BROKEN",
        help="instead of recording, turn an unfinished file into a complete one",
    )
    add_nice_argument(parser, default=10)
    parser.add_argument(
        "--flush-interval-s",
        type=float,
        default=1.0,
        help="write finished chunks at least this often (default: %(default)s)",
    )
    add_zenoh_arguments(parser)


def main(args: argparse.Namespace) -> int:
    setup_logging("recorder")
    if args.recover is not None:
        if not args.recover.is_file():
            raise FileNotFoundError(f"{args.recover} does not exist")
        if args.recover.resolve() == args.output.resolve():
            raise ValueError("--output must differ from the file being recovered")
        recover(args.recover, args.output)
        return 0
    if args.flush_interval_s <= 0:
        raise ValueError("--flush-interval-s must be > 0")
    lower_priority(args.nice)
    config = RecorderConfig(output=args.output, flush_interval_s=args.flush_interval_s)
    run(config, zenoh_options(args), stop_event_on_signals())
    return 0
