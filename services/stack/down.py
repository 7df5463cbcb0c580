"""`velkin down`: stop a stack that `velkin up` runs (in the background, or in another terminal)
under a namespace, as Ctrl-C would: its processes stop last started first, and `up` exits.

    velkin down [--namespace NS] [--connect ENDPOINT] [--timeout-s 30]

It says "stopped" and exits 0 once the stack's processes are gone: up drops its liveliness token
after it has stopped every other process but the router, and on the same machine `down` waits for
up's own process to end too (up stops the router last, then exits). It exits 3 when no `velkin
up` answers under the namespace, 1 when the stack still runs after --timeout-s.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from collections.abc import Callable

import zenoh

from velkin.process import process_gone
from velkin.schemas.lifecycle import (
    DOWN,
    DownRequest,
    ProcessInfo,
    ProcessRequest,
    process_endpoint,
)
from velkin.transport.namespaces import follow_the_stack
from velkin.transport.rpc import NoReply, RemoteError, call
from velkin.transport.session import add_zenoh_arguments, open_session, zenoh_options
from velkin.transport.streams import alive_tokens


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--timeout-s",
        type=float,
        default=30.0,
        help="how long to wait for the stack to stop (default: %(default)s)",
    )
    add_zenoh_arguments(parser)


def up_process(session: zenoh.Session, namespace: str) -> ProcessInfo | None:
    """Which process the namespace's `velkin up` is, if it says."""
    try:
        return call(session, namespace, process_endpoint("up"), ProcessRequest(), timeout_s=5.0)
    except (NoReply, RemoteError):
        return None


def wait_until(done: Callable[[], bool], deadline: float) -> bool:
    """Poll `done` until it is true (True) or the deadline passes (False)."""
    while not done():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def main(args: argparse.Namespace) -> int:
    options = zenoh_options(args)
    with open_session(options) as session:
        options = follow_the_stack(session, options)
        namespace = options.namespace
        up = up_process(session, namespace)
        try:
            if up is None:
                raise NoReply("no up/process reply")
            reply = call(session, namespace, DOWN, DownRequest(), timeout_s=5.0)
        except NoReply:
            print(f"velkin down: no velkin up answers under {namespace}/", file=sys.stderr)
            return 3
        print(f"stopping {', '.join(reply.stopping)} under {namespace}/", flush=True)
        deadline = time.monotonic() + args.timeout_s
        stopped = wait_until(
            lambda: not alive_tokens(session, namespace, "up", timeout_s=0.5), deadline
        )
    if stopped and up.host == socket.gethostname():
        stopped = wait_until(lambda: process_gone(up.pid), deadline)
    if not stopped:
        print(f"velkin down: still running after {args.timeout_s} s", file=sys.stderr)
        return 1
    print("stopped")
    return 0
