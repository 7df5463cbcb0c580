"""`velkin view`: stream a run to Rerun, live over Zenoh or from a recording.

Sinks (any number): --spawn (start a Rerun viewer), --connect-viewer URL (a running viewer, e.g.
rerun+http://127.0.0.1:9876/proxy), --serve (a gRPC server on 127.0.0.1:--serve-port),
--save FILE.rrd. Live, it subscribes like the recorder and logs in batches from one thread; it
never slows the control loop (when it cannot keep up it drops the oldest frames, and says so).
`velkin view --from FILE.mcap --save FILE.rrd` converts a recording to the same view offline.
The arm is the one --robot/--base/--tool choose (rrbot by default). For a recording, without
those flags, the one it was made of (its metadata keeps the simulator's robot flags); one whose
metadata names other joints than the flags' is refused, and so is a live simulator of another URDF.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from velkin.process import setup_logging, stop_event_on_signals
from velkin.recording.mcap_io import Run, load_run, run_metadata
from velkin.robot.selection import add_robot_arguments, robot_choice, robot_given
from velkin.scheduling import add_nice_argument, lower_priority
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.base import decode, trace_pattern
from velkin.schemas.scene import SCENE, Scene
from velkin.schemas.tool import TOOL, ToolState
from velkin.schemas.trace import VIEWER_STATUS, ServiceCall, ViewerStatus
from velkin.transport.namespaces import for_robot
from velkin.transport.rpc import Service
from velkin.transport.same_robot import check_same_robot
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options
from velkin.viewing.recorded import check_recorded_robot, recorded_choice
from velkin.viewing.rerun_log import RerunLogger
from velkin.viewing.rerun_sinks import ViewerConfig, open_recording
from velkin.viewing.scene_view import SceneView

log = logging.getLogger("velkin.viewer")


def _until(messages: list[Any], start: int, end_s: float) -> tuple[list[Any], int]:
    """The messages from index `start` before simulation time end_s, and the index after them."""
    stop = start
    while stop < len(messages) and messages[stop].sim_time_s < end_s:
        stop += 1
    return messages[start:stop], stop


def convert(recording_path: Path, config: ViewerConfig, *, window_s: float = 0.05) -> Run:
    """Log a recorded run to Rerun in windows of simulation time, as the live view would."""
    run = load_run(recording_path)
    model = config.robot.model()
    check_recorded_robot(run, model)
    recording = open_recording(config, recording_id=str(recording_path))
    logger = RerunLogger(recording, model, package_path=config.robot.package_path)
    logger.log_static()
    scenes = SceneView(recording, model.base_link)
    for scene in sorted(run.scenes, key=lambda scene: scene.version):
        scenes.log(scene)
    states, references, tools, calls = run.states, run.references, run.tools, run.calls
    start = states[0].sim_time_s if states else 0.0
    i = j = m = k = 0
    while i < len(states):
        end = start + window_s
        batch, i = _until(states, i, end)
        logger.log_states(batch)
        refs, j = _until(references, j, end)
        logger.log_references(refs)
        tool_batch, m = _until(tools, m, end)
        logger.log_tools(tool_batch)
        answered = []  # the calls up to the window's last state, at its simulation time
        while batch and k < len(calls) and calls[k].stamp_ns <= batch[-1].stamp_ns:
            answered.append(calls[k])
            k += 1
        logger.log_calls(answered)
        start = end
    logger.log_references(references[j:])
    logger.log_tools(tools[m:])
    logger.log_calls(calls[k:])
    recording.flush()
    recording.disconnect()
    return run


class LiveView:
    """Frames wait in Zenoh ring channels; one thread takes, decodes and logs them in batches.

    No Python runs per message in Zenoh's delivery path, so a busy viewer never holds anybody
    up; when it falls behind, the rings drop the oldest frames, which the seq gaps count.
    """

    def __init__(self, logger: RerunLogger, config: ViewerConfig) -> None:
        self.logger, self.config = logger, config
        self.scenes = SceneView(logger.recording, logger.arm.model.base_link)
        self.subscribers: dict[type[Any], Any] = {}
        self.dropped = 0
        self._last_seq: dict[type[Any], int] = {}

    def subscribe(self, session: zenoh.Session, namespace: str) -> None:
        capacity = self.config.queue_limit
        for kind, key in (
            (sim.JointState, sim.JOINT_STATES.key_in(namespace)),
            (control.ControllerReference, control.REFERENCE.key_in(namespace)),
            (ToolState, TOOL.key_in(namespace)),
            (ServiceCall, trace_pattern(namespace)),
            (Scene, SCENE.key_in(namespace)),
        ):
            self.subscribers[kind] = session.declare_subscriber(
                key, zenoh.handlers.RingChannel(capacity)
            )

    def _drain(self, kind: type[Any]) -> list[Any]:
        subscriber, messages = self.subscribers.get(kind), []
        while subscriber is not None and (sample := subscriber.try_recv()) is not None:
            try:
                message = decode(sample.payload.to_bytes(), kind)
            except msgspec.DecodeError:
                continue  # not a velkin message: nothing to show
            if kind is sim.JointState:  # one stream, seq + 1 each: a gap is what the ring dropped
                last = self._last_seq.get(kind)
                if last is not None and message.seq > last + 1:
                    self.dropped += message.seq - last - 1
                self._last_seq[kind] = message.seq
            messages.append(message)
        return messages

    def log_pending(self) -> None:
        self.logger.log_states(self._drain(sim.JointState))
        self.logger.log_references(self._drain(control.ControllerReference))
        self.logger.log_tools(self._drain(ToolState))
        self.logger.log_calls(self._drain(ServiceCall))
        for scene in self._drain(Scene):
            self.scenes.log(scene)

    def run(self, stop: threading.Event, *, quiet_s: float = 0.2, limit_s: float = 2.0) -> None:
        """Log batches until `stop`, then what is in flight until nothing comes for quiet_s."""
        while not stop.wait(self.config.batch_interval_s):
            self.log_pending()
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            before = self.logger.logged
            self.log_pending()
            if self.logger.logged == before:
                return
            time.sleep(quiet_s)

    def status(self) -> ViewerStatus:
        return ViewerStatus(
            sinks=self.config.describe(),
            states_logged=self.logger.states_logged,
            references_logged=self.logger.references_logged,
            calls_logged=self.logger.calls_logged,
            dropped=self.dropped,
        )


def run(config: ViewerConfig, options: ZenohOptions, stop: threading.Event) -> ViewerStatus:
    """Stream the live run under the namespace to Rerun until `stop` is set."""
    options = for_robot(options, config.robot.name())
    namespace, model = options.namespace, config.robot.model()
    with open_session(options) as session:
        # A simulator started later (the usual order: observers first) is caught by its states'
        # joint names instead, which RerunLogger checks.
        check_same_robot(
            session,
            namespace,
            urdf_sha256=model.urdf_sha256,
            joint_names=model.joint_names,
            who="the viewer",
        )
        recording = open_recording(config)
        logger = RerunLogger(recording, model, package_path=config.robot.package_path)
        logger.log_static()
        live = LiveView(logger, config)
        live.subscribe(session, namespace)
        service = Service(session, namespace, "viewer", unique=False)
        service.serve(VIEWER_STATUS, lambda _: live.status())
        service.ready()
        log.info("viewing %s/ on %s", namespace, ", ".join(config.describe()))
        live.run(stop)
    recording.flush()
    recording.disconnect()
    status = live.status()
    log.info(
        "logged %d joint states, %d references, %d service calls (%d dropped; %d states and "
        "%d references of another chain ignored)",
        status.states_logged,
        status.references_logged,
        status.calls_logged,
        status.dropped,
        logger.ignored_states.count,
        logger.ignored_references.count,
    )
    return status


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--spawn", action="store_true", help="start a Rerun viewer (needs a display)"
    )
    parser.add_argument(
        "--connect-viewer",
        dest="viewer_url",
        metavar="URL",
        help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy",
    )
    parser.add_argument("--serve", action="store_true", help="serve gRPC on 127.0.0.1 for viewers")
    parser.add_argument(
        "--serve-port", type=int, default=9876, help="port for --serve (default: 9876)"
    )
    parser.add_argument(
        "--save", type=Path, metavar="FILE.rrd", help="write the view to an .rrd file"
    )
    parser.add_argument(
        "--from",
        dest="source",
        type=Path,
        metavar="FILE.mcap",
        help="convert a recording instead of viewing live",
    )
    add_robot_arguments(parser)
    add_nice_argument(parser, default=10)
    add_zenoh_arguments(parser, observer=True)


def main(args: argparse.Namespace) -> int:
    setup_logging("viewer")
    config = ViewerConfig(
        robot=robot_choice(args),
        spawn=args.spawn,
        connect=args.viewer_url,
        serve_port=args.serve_port if args.serve else None,
        save=args.save,
    )
    if not config.describe():
        raise ValueError(
            "say where the view goes: --spawn, --connect-viewer URL, --serve or --save FILE.rrd"
        )
    if args.source is not None:
        if not args.source.is_file():
            raise FileNotFoundError(f"{args.source} does not exist")
        given = robot_choice(args) if robot_given(args) else None
        config = replace(config, robot=recorded_choice(run_metadata(args.source), given))
        started = time.monotonic()
        run_data = convert(args.source, config)
        log.info(
            "converted %d joint states, %d references, %d service calls in %.1f s",
            len(run_data.states),
            len(run_data.references),
            len(run_data.calls),
            time.monotonic() - started,
        )
        return 0
    lower_priority(args.nice)
    run(config, zenoh_options(args), stop_event_on_signals())
    return 0
