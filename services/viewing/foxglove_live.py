"""`velkin foxglove`: a Foxglove WebSocket server showing a running stack live.

Open Foxglove, "Open connection", Foxglove WebSocket, ws://127.0.0.1:8765 (the default --host and
--port; nothing listens beyond 127.0.0.1 unless --host says so). It serves:

- every sample under NS/** on a channel of its own: topic `/` + key (`/rrbot/sim/joint_states`),
  JSON messages under the velkin JSON Schema of their class, as `velkin record` writes them;
- `/tf` (foxglove.FrameTransforms), one per joint state, and `/robot_description` (the URDF, sent
  again to each client that subscribes to it), so that the 3D panel draws the arm, and
  `/commanded_twist` (the commanded tool velocity as an arrow), as the recorder writes them;
- every velkin queryable that only reads as a Foxglove service of the same name (`sim/status`);
  with --foxglove-control also those that actuate (`controller/joint_velocity`: send
  `{"vq1": 0.2}` from the Service Call panel); a bad request fails with velkin's error text;
- the controller's gains as parameters `controller/gains/<field>` (the Parameters panel), set
  only with --foxglove-control.

Pages from other web origins than Foxglove's app and localhost tools (or --allow-origin) are
refused at the handshake (origin_gate.py); the SDK's own logging is off (see run()).

It is an observer: the Zenoh callback decodes each sample and hands it to the SDK, which queues it
per client (and drops the oldest for a client that falls behind); /tf is computed on a thread of
its own. A sample that does not decode is counted and logged at most once a second, never shown.
"""

from __future__ import annotations

import argparse
import logging
import threading
from dataclasses import dataclass

import foxglove
import zenoh
from foxglove.websocket import Capability, WebSocketServer

from velkin.process import StartupError, setup_logging, stop_event_on_signals
from velkin.transport.namespaces import observed_namespace
from velkin.transport.rpc import Service
from velkin.transport.session import ZenohOptions, add_zenoh_arguments, open_session, zenoh_options
from velkin.viewing.foxglove_feeds import LiveChannels, TfFeed
from velkin.viewing.foxglove_services import Listener, velkin_services
from velkin.viewing.origin_gate import (
    DEFAULT_ORIGINS,
    OriginGate,
    backend_host,
    check_origin_pattern,
)

log = logging.getLogger("velkin.foxglove")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


@dataclass(frozen=True)
class FoxgloveConfig:
    """Where the server listens, and how long it waits on the stack."""

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    allowed_origins: tuple[str, ...] = DEFAULT_ORIGINS  # web origins whose pages may connect
    control: bool = False  # serve the endpoints that actuate (commands, gains, reset, down)
    call_timeout_s: float = 2.0
    progress_interval_s: float = 10.0


def start_server(
    config: FoxgloveConfig,
    listener: Listener,
    context: foxglove.Context,
    services: list[foxglove.Service],
) -> tuple[WebSocketServer, int, OriginGate]:
    """The SDK's server on a random loopback address, behind the gate on --host and --port."""
    gate = OriginGate(config.host, config.port, allowed=config.allowed_origins)
    backend = backend_host()
    try:
        server = foxglove.start_server(
            name=f"velkin {listener.namespace}",
            host=backend,
            port=0,
            capabilities=[Capability.Services, Capability.Parameters],
            supported_encodings=["json"],
            services=services,
            server_listener=listener,
            context=context,
        )
    except RuntimeError as error:
        raise StartupError(f"cannot start the Foxglove server: {error}") from None
    try:
        port = gate.start((backend, server.port))
    except OSError as error:
        server.stop()
        raise StartupError(
            f"cannot serve Foxglove on {config.host}:{config.port}: {error}"
        ) from None
    return server, port, gate


def serve(
    session: zenoh.Session,
    service: Service,
    *,
    config: FoxgloveConfig,
    channels: LiveChannels,
    feed: TfFeed,
    stop: threading.Event,
) -> None:
    """Feed the channels from NS/**, start the /tf thread, and say the service is ready."""
    subscriber = session.declare_subscriber(f"{channels.namespace}/**", channels.on_sample)
    service.keep(subscriber)
    threading.Thread(
        target=feed.run,
        args=(session, stop),
        kwargs={"timeout_s": config.call_timeout_s},
        name="foxglove-tf",
        daemon=True,
    ).start()
    service.ready()


def run(config: FoxgloveConfig, options: ZenohOptions, stop: threading.Event) -> int:
    """Serve Foxglove until `stop` is set."""
    # The SDK's Rust threads logged through Python's logging, taking the GIL while holding
    # their client's lock: with a client that stopped reading, every thread ended up waiting.
    foxglove.set_log_level(logging.CRITICAL)  # the SDK logs nothing at CRITICAL: off
    namespace = observed_namespace(options)
    context = foxglove.Context()
    channels = LiveChannels(namespace, context)
    feed = TfFeed(channels, context)
    with open_session(options) as session:
        listener = Listener(
            session,
            namespace,
            timeout_s=config.call_timeout_s,
            subscribed=feed.subscribed,
            with_control=config.control,
        )
        services = velkin_services(
            session, namespace, timeout_s=config.call_timeout_s, with_control=config.control
        )
        server, port, gate = start_server(config, listener, context, services)
        try:
            service = Service(session, namespace, "foxglove", unique=False)
            serve(session, service, config=config, channels=channels, feed=feed, stop=stop)
            log.info(
                "Foxglove WebSocket server on ws://%s:%d for %s/** (%d services, %s)",
                config.host,
                port,
                namespace,
                len(services),
                "with control" if config.control else "read-only",
            )
            while not stop.wait(config.progress_interval_s):
                log.info(
                    "shown %d samples on %d channels, %d /tf",
                    sum(channels.counts.values()),
                    len(channels.counts),
                    feed.sent,
                )
        finally:
            gate.stop()  # the clients' connections first: the SDK's stop then waits on none
            server.stop()
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--host",
        default=DEFAULT_HOST,
        help="the address to listen on (default: %(default)s; 0.0.0.0 opens it to the network)",
    )
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help="the port (default: %(default)s; 0: any)"
    )
    parser.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="ORIGIN",
        help="also accept pages from ORIGIN (scheme://host[:port], or scheme://host:* for any "
        "port), repeatable; accepted anyway: native clients (no Origin), "
        + ", ".join(DEFAULT_ORIGINS),
    )
    parser.add_argument(
        "--foxglove-control",
        action="store_true",
        help="also serve what moves the arm or changes velkin (commands, gains set, sim/reset, "
        "sim/run, up/down); read-only without it",
    )
    add_zenoh_arguments(parser, observer=True)


def main(args: argparse.Namespace) -> int:
    setup_logging("foxglove")
    if not 0 <= args.port <= 65535:
        raise ValueError("--port must be 0 to 65535")
    config = FoxgloveConfig(
        host=args.host,
        port=args.port,
        allowed_origins=DEFAULT_ORIGINS + tuple(map(check_origin_pattern, args.allow_origin)),
        control=args.foxglove_control,
    )
    return run(config, zenoh_options(args), stop_event_on_signals())
