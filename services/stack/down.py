"""`velkin down`: stop a stack that `velkin up` runs (in the background, or in another terminal)
under a namespace, as Ctrl-C would: its processes stop last started first, and `up` exits.

    velkin down [--namespace NS] [--connect ENDPOINT] [--timeout-s 30]

It exits 0 once the stack's `up` is gone, 3 when no `velkin up` answers under the namespace.
"""

from __future__ import annotations

import argparse
import sys
import time

from velkin.schemas.lifecycle import DOWN, DownRequest
from velkin.transport.rpc import NoReply, call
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


def main(args: argparse.Namespace) -> int:
    options = zenoh_options(args)
    namespace = options.namespace
    with open_session(options) as session:
        try:
            reply = call(session, namespace, DOWN, DownRequest(), timeout_s=5.0)
        except NoReply:
            print(f"velkin down: no velkin up answers under {namespace}/", file=sys.stderr)
            return 3
        print(f"stopping {', '.join(reply.stopping)} under {namespace}/", flush=True)
        deadline = time.monotonic() + args.timeout_s
        while alive_tokens(session, namespace, "up", timeout_s=0.5):
            if time.monotonic() > deadline:
                print(f"velkin down: still running after {args.timeout_s} s", file=sys.stderr)
                return 1
            time.sleep(0.2)
    print("stopped")
    return 0
