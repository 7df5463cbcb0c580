"""`velkin replay FILE.mcap`: publish a recording back onto Zenoh in its original timing.

Every recorded message goes out on its own key (the topic without its leading `/`), in the order
it was recorded and spaced as its senders stamped it (--speed 2 plays twice as fast, 0 as fast as
possible), so that anything that listens to velkin (the viewer, a user's own subscriber) can be
fed a past run. --topics keeps only the keys that match one of the given key expressions
(`rrbot/sim/**`). Into a namespace where a live simulator or controller runs it refuses, unless
--allow-live: replayed efforts would move the arm. --as-namespace NS replays under NS instead of
the recorded namespace.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from velkin.process import setup_logging, stop_event_on_signals
from velkin.recording.mcap_io import (
    key_for_topic,
    read_messages,
    recorded_namespace,
    recorded_topics,
)
from velkin.transport.session import (
    ZenohOptions,
    add_zenoh_arguments,
    check_namespace,
    open_session,
    zenoh_options,
)
from velkin.transport.streams import (
    LiveSources,
    alive_tokens,
    declare_stream_publisher,
    wait_for_subscribers,
)

log = logging.getLogger("velkin.replay")
#: The services a replay must never drive: replayed efforts move a simulated arm, replayed joint
#: states feed a controller.
ACTUATED = ("sim", "controller")


@dataclass(frozen=True)
class ReplayConfig:
    """What to replay, and how fast."""

    path: Path
    speed: float = 1.0
    topics: tuple[str, ...] = ()
    namespace: str | None = None  # None: the recorded one
    allow_live: bool = False
    subscriber_wait_s: float = 1.0  # before the first message: time for subscribers to be known


def live_services(session: zenoh.Session, namespace: str) -> list[str]:
    """Which of the simulator and controller hold a liveliness token under the namespace."""
    tokens = alive_tokens(session, namespace, timeout_s=1.0)
    return sorted({service for service, _ in tokens if service in ACTUATED})


class LiveStack:
    """Whether a simulator or controller runs under the namespace, now and while the replay goes
    on: their liveliness tokens are watched, so that one started mid-replay stops it (a simulator
    started 1.5 s into a replay was driven by the replayed efforts)."""

    def __init__(self, session: zenoh.Session, namespace: str) -> None:
        self.namespace = namespace
        self.watchers = {name: LiveSources(session, namespace, name) for name in ACTUATED}

    def running(self, session: zenoh.Session) -> list[str]:
        """The actuated services running now (the watchers, and a query for what they may not
        have heard of yet)."""
        now = {name for name, watcher in self.watchers.items() if watcher.live}
        return sorted(now | set(live_services(session, self.namespace)))

    def check(self, *, allow_live: bool) -> None:
        """Raise RuntimeError if replaying could drive a live arm."""
        if allow_live:
            return
        if running := sorted(n for n, w in self.watchers.items() if w.live):
            raise RuntimeError(refusal(running, self.namespace))


def refusal(running: list[str], namespace: str) -> str:
    return (
        f"{', '.join(running)} running under {namespace}/: replaying would drive the arm "
        "(use --as-namespace to replay elsewhere, or --allow-live)"
    )


def replay(config: ReplayConfig, session: zenoh.Session, stop: threading.Event) -> int:
    """Publish the recording; how many messages went out."""
    source = recorded_namespace(config.path)
    target = config.namespace or source
    live = LiveStack(session, target)
    if not config.allow_live and (running := live.running(session)):
        raise RuntimeError(refusal(running, target))
    filters = [zenoh.KeyExpr(t) for t in config.topics]

    def key_of(topic: str) -> str | None:
        """The key a recorded topic goes out on, or None if --topics leaves it out."""
        key = key_for_topic(topic)
        if key.startswith(f"{source}/"):
            key = f"{target}/{key[len(source) + 1 :]}"
        if filters and not any(zenoh.KeyExpr(key).intersects(f) for f in filters):
            return None
        return key

    publishers = {  # blocking rather than dropping; declared up front, so that they can be heard
        key: declare_stream_publisher(session, key, block=True)
        for topic in recorded_topics(config.path)
        if (key := key_of(topic)) is not None
    }
    heard = wait_for_subscribers(publishers.values(), config.subscriber_wait_s)
    log.info("%d of %d keys have a subscriber", heard, len(publishers))
    sent, started, first = 0, time.monotonic(), None
    for message in read_messages(config.path):
        if stop.is_set():
            break
        key = key_of(message.topic)
        if key is None:
            continue
        first = message.publish_time_ns if first is None else first
        if config.speed > 0:  # paced by the senders' own stamps: the original timing
            due = started + (message.publish_time_ns - first) * 1e-9 / config.speed
            if (wait := due - time.monotonic()) > 0 and stop.wait(wait):
                break
        live.check(allow_live=config.allow_live)
        publishers[key].put(message.data)
        sent += 1
        if sent % 5000 == 0:
            log.info(
                "replayed %d messages (%.1f s of the recording)",
                sent,
                (message.publish_time_ns - first) * 1e-9,
            )
    log.info("replayed %d messages on %d keys under %s/", sent, len(publishers), target)
    return sent


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help="the MCAP file to replay")
    parser.add_argument(
        "--speed", type=float, default=1.0, help="time factor; 0 = as fast as possible"
    )
    parser.add_argument(
        "--topics",
        nargs="+",
        default=[],
        metavar="KEYEXPR",
        help="replay only keys matching one of these (e.g. 'rrbot/sim/**')",
    )
    parser.add_argument("--as-namespace", dest="target", help="replay under this namespace")
    parser.add_argument(
        "--allow-live", action="store_true", help="replay even where a simulator or controller runs"
    )
    add_zenoh_arguments(parser)


def main(args: argparse.Namespace) -> int:
    setup_logging("replay")
    if not args.recording.is_file():
        raise FileNotFoundError(f"{args.recording} does not exist")
    if args.speed < 0:
        raise ValueError("--speed must be >= 0")
    recorded_namespace(args.recording)  # a file that cannot be read is refused before Zenoh
    options: ZenohOptions = zenoh_options(args)
    config = ReplayConfig(
        path=args.recording,
        speed=args.speed,
        topics=tuple(args.topics),
        namespace=check_namespace(args.target) if args.target else None,
        allow_live=args.allow_live,
    )
    with open_session(options) as session:
        try:
            replay(config, session, stop_event_on_signals())
        except RuntimeError as error:
            log.error("%s", error)
            return 1
    return 0
