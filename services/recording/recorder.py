"""`velkin record --output FILE.mcap`: every sample under NS/** into an MCAP file, as it arrives.

One channel per key (topic `/` + key), JSON messages under the checked-in JSON Schema of their
class; log_time is when the recorder received a message, publish_time its sender's stamp_ns, and
sequence its seq. Chunks are zstd-compressed and flushed at least every --flush-interval-s, so a
recorder killed with SIGKILL loses at most that much; SIGINT or SIGTERM finishes the file with its
summary and index. The run's configuration (namespace, clock, rate, gains, velkin version) goes
into the file's metadata and the URDF into an attachment, as soon as the stack answers.

What is lost is counted, never hidden. A lockstep simulator waits for its recorders (progress.py);
otherwise the senders drop rather than wait for a recorder that falls behind or is frozen: the
recorder counts the messages missing from each stream by jumps in their seq, and at most
--queue-limit-mb of samples wait for its writer, beyond which it drops them and counts them too,
said every 5 s while it happens, in `recorder/status` (`gaps`, `dropped`) and in the file's metadata
`velkin.recorder.gaps` and `velkin.recorder.dropped` at the end. A write error (a full
disk) stops the recording: the error is logged with the file and errno and said in status
(`error`), and the process exits with status 1 a few seconds later, its liveliness token gone.

`velkin record --recover BROKEN.mcap --output FIXED.mcap` turns the file a killed (or failed)
recorder left into a complete, indexed one, holding everything up to its last flush.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import msgspec
import zenoh

from velkin import __version__
from velkin.process import setup_logging, stop_event_on_signals
from velkin.recording.foxglove import scene_of_robot
from velkin.recording.mcap_io import (
    RECORDER_METADATA,
    RUN_METADATA,
    URDF_ATTACHMENT,
    open_private,
    recover,
)
from velkin.recording.progress import ProgressReport, report_loss, status_of
from velkin.recording.sink import DEFAULT_QUEUE_LIMIT_BYTES, McapSink
from velkin.scheduling import (
    add_nice_argument,
    add_rt_priority_argument,
    lower_priority,
    take_realtime_priority,
)
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.trace import RECORDER_STATUS
from velkin.transport.namespaces import observed_namespace
from velkin.transport.rpc import NoReply, RemoteError, Service, call
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options
from velkin.transport.streams import wait_for_services

log = logging.getLogger("velkin.recorder")
MIB = 1 << 20


def record_run_configuration(
    session: zenoh.Session,
    namespace: str,
    sink: McapSink,
    *,
    timeout_s: float,
    stop: threading.Event,
    foxglove: bool = True,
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
            "base_link": robot.base_link,
            "tool_link": robot.tool_link,
            "locked_joints": json.dumps([j.name for j in robot.locked]),
            "urdf_sha256": robot.urdf_sha256,
            "robot_flags": json.dumps(robot.robot_flags),
        },
    )
    sink.submit_attachment(URDF_ATTACHMENT, robot.urdf.encode(), "application/xml")
    if foxglove:
        sink.submit_scene(scene_of_robot(robot))
    log.info("recorded the run's configuration (clock %s, profile %s)", robot.clock, gains.profile)


@dataclass(frozen=True)
class RecorderConfig:
    """Where and how to record."""

    output: Path
    flush_interval_s: float = 1.0
    metadata_timeout_s: float = 60.0
    progress_interval_s: float = 5.0
    queue_limit_bytes: int = DEFAULT_QUEUE_LIMIT_BYTES
    error_linger_s: float = 2.0  # after a write error, status still says why for this long
    foxglove: bool = True  # write /tf, /robot_description and /commanded_twist for Foxglove


@dataclass(frozen=True)
class Outcome:
    """What a recording came to: messages written, missing (by seq) and dropped, per channel."""

    counts: dict[str, int]
    gaps: dict[str, int]
    dropped: dict[str, int]
    error: str | None  # the write error that ended it, if one did


def run(config: RecorderConfig, options: ZenohOptions, stop: threading.Event) -> Outcome:
    """Record until `stop` is set or the file cannot be written."""
    namespace = observed_namespace(options)
    config.output.parent.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    stream = open_private(config.output)
    sink = McapSink(
        stream,
        namespace,
        flush_interval_s=config.flush_interval_s,
        queue_limit_bytes=config.queue_limit_bytes,
    )
    try:
        with open_session(options) as session:
            progress = ProgressReport(session, namespace, sink)
            sink.on_batch = progress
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
                service = Service(session, namespace, "recorder")  # lives as long as `run`
                service.serve(RECORDER_STATUS, lambda _: status_of(sink, config.output, started))
                service.ready()
                progress.announce()
                log.info("recording %s/** to %s", namespace, config.output)
                threading.Thread(
                    target=record_run_configuration,
                    args=(session, namespace, sink),
                    kwargs={
                        "timeout_s": config.metadata_timeout_s,
                        "stop": stop,
                        "foxglove": config.foxglove,
                    },
                    daemon=True,
                ).start()
                wait_until_stopped(config, sink, stop)
            finally:
                progress.leave()  # what still comes is written until quiet, not waited for
                sink.close()
    finally:
        close_output(stream)
    return report(config.output, sink)


def wait_until_stopped(config: RecorderConfig, sink: McapSink, stop: threading.Event) -> None:
    """Until a signal, or a write error: then linger so that a status query can still say why
    (the error is logged already), and leave, so that the liveliness token goes."""
    next_progress = time.monotonic() + config.progress_interval_s
    lost_before = 0
    while not stop.wait(0.1):
        if sink.error is not None:
            stop.wait(config.error_linger_s)
            return
        if time.monotonic() >= next_progress:
            log.info("recorded %d messages on %d channels", sink.messages, len(sink.counts))
            next_progress += config.progress_interval_s
            lost_before = report_loss(sink, lost_before, config.progress_interval_s)


def close_output(stream: IO[bytes]) -> None:
    """Close the file. After a write error its buffer cannot reach the disk: that was said."""
    try:
        stream.close()
    except OSError as error:
        log.warning("closing %s: %s", stream.name, error)


def report(output: Path, sink: McapSink) -> Outcome:
    written = sink.written  # what came, and the Foxglove channels derived from it (/tf, ...)
    for topic, count in sorted(written.items()):
        log.info("%8d  %s", count, topic)
    if sink.error is None:  # the file's own count, as `velkin demo` reads it from the summary
        log.info(
            "wrote %d messages on %d channels to %s", sum(written.values()), len(written), output
        )
    else:
        log.error("stopped after %d messages: %s", sink.messages, sink.error)
    outcome = Outcome(
        dict(sink.counts), dict(sink.gaps.missing), dict(sink.queue.dropped), sink.error
    )
    missing, dropped = sum(outcome.gaps.values()), sum(outcome.dropped.values())
    if missing or dropped:
        log.warning(
            "%d messages missing by their seq %s; %d dropped with the queue full %s",
            missing,
            {t: n for t, n in outcome.gaps.items() if n},
            dropped,
            outcome.dropped,
        )
    return outcome


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--output", type=Path, required=True, help="the MCAP file to write")
    parser.add_argument(
        "--recover",
        type=Path,
        metavar="BROKEN",
        help="instead of recording, turn an unfinished file into a complete one",
    )
    add_nice_argument(parser, default=10)
    add_rt_priority_argument(
        parser,
        what="the recorder",
        why="instead of --nice, on a machine with other real-time work: below the loop's "
        "priority and above that work's, which otherwise starves it",
    )
    parser.add_argument(
        "--queue-limit-mb",
        type=float,
        default=DEFAULT_QUEUE_LIMIT_BYTES / MIB,
        help="at most this many MiB of samples wait for the writer; more are dropped and "
        "counted (default: %(default)s)",
    )
    parser.add_argument(
        "--flush-interval-s",
        type=float,
        default=1.0,
        help="write finished chunks at least this often (default: %(default)s)",
    )
    parser.add_argument(
        "--no-foxglove",
        dest="foxglove",
        action="store_false",
        help="leave out Foxglove's channels (/tf, /robot_description, /commanded_twist)",
    )
    add_zenoh_arguments(parser, observer=True)


def main(args: argparse.Namespace) -> int:
    setup_logging("recorder")
    if args.recover is not None:
        if not args.recover.is_file():
            raise FileNotFoundError(f"{args.recover} does not exist")
        if args.recover.resolve() == args.output.resolve():
            raise ValueError("--output must differ from the file being recovered")
        args.output.parent.mkdir(parents=True, exist_ok=True)
        recover(args.recover, args.output)
        return 0
    if args.flush_interval_s <= 0:
        raise ValueError("--flush-interval-s must be > 0")
    if not 0 < args.queue_limit_mb < math.inf:
        raise ValueError("--queue-limit-mb must be a positive number")
    if not args.rt_priority or take_realtime_priority(args.rt_priority, log) is not None:
        lower_priority(args.nice)  # not asked for, or refused (said)
    config = RecorderConfig(
        output=args.output,
        flush_interval_s=args.flush_interval_s,
        queue_limit_bytes=int(args.queue_limit_mb * MIB),
        foxglove=args.foxglove,
    )
    outcome = run(config, zenoh_options(args), stop_event_on_signals())
    return 1 if outcome.error is not None else 0
