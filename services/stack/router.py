"""`velkin router`: a Zenoh router, listening on tcp/127.0.0.1:7447 unless told otherwise.

It is a plain Python Zenoh session in router mode: the other velkin processes connect to it, learn
about each other through it, and then talk peer to peer. The standard `zenohd` router works in its
place (see docs/operations.md). With --credentials every process must authenticate (--user and
--password-file), and with --access-control the router filters what each user may do; run the
others in client mode then, so that all their traffic passes through the router's rules.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
from dataclasses import replace

from velkin.process import setup_logging, stop_event_on_signals, wait_until_stopped
from velkin.stack.launch import check_free
from velkin.transport.session import (
    ZenohOptions,
    add_router_security_arguments,
    add_zenoh_arguments,
    default_listen,
    open_session,
    zenoh_options,
)

log = logging.getLogger("velkin.router")


def run(options: ZenohOptions, stop: threading.Event) -> None:
    """Route until stop (a threading.Event) is set."""
    with open_session(options) as session:
        listening = json.loads(options.config().get_json("listen/endpoints") or "[]")
        log.info("router %s listening on %s", session.info.zid(), listening)
        wait_until_stopped(stop)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_router_security_arguments(parser)
    add_zenoh_arguments(parser)


def main(args: argparse.Namespace) -> int:
    setup_logging("router")
    options = replace(
        zenoh_options(args),
        credentials_file=args.credentials,
        access_control_file=args.access_control,
    )
    if options.mode is None:
        options = replace(options, mode="router")
    for endpoint in options.listen or tuple(default_listen("router")):
        check_free(endpoint)  # one line, not Zenoh's traceback
    run(options, stop_event_on_signals())
    return 0
