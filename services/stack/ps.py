"""`velkin ps`: what runs under a namespace, from the services' liveliness tokens and their
`<service>/process` replies: service, pid, host, uptime, queries answered, session, and the run
id of the stack that started it (`velkin up`, `velkin demo`; "-" for a process started alone).

    velkin ps [--namespace NS] [--connect ENDPOINT]

A token with no process reply (a foreign client's, or a service too busy to answer) is listed
with what the token says. It exits 0 when something runs, 3 when nothing does.
"""

from __future__ import annotations

import argparse
import sys
import time

from velkin.schemas.base import alive_pattern
from velkin.schemas.lifecycle import ProcessInfo
from velkin.transport.instances import process_infos
from velkin.transport.namespaces import follow_the_stack
from velkin.transport.session import (
    ZenohOptions,
    add_zenoh_arguments,
    open_session,
    zenoh_options,
)
from velkin.transport.streams import alive_tokens

SETTLE_S = 0.5
COLUMNS = ("SERVICE", "PID", "HOST", "UPTIME", "CALLS", "SESSION", "RUN")


def running(options: ZenohOptions, timeout_s: float) -> list[tuple[str, ...]]:
    """One row per live service instance, sorted by service."""
    with open_session(options) as session:
        namespace = follow_the_stack(session, options).namespace
        # A session that has just opened learns the tokens over its first moments: gather
        # them for SETTLE_S (and on, up to the timeout, while there are none).
        deadline = time.monotonic() + timeout_s
        settled = time.monotonic() + min(SETTLE_S, timeout_s)
        tokens: set[tuple[str, str | None]] = set()
        while time.monotonic() < settled or (not tokens and time.monotonic() < deadline):
            tokens.update(alive_tokens(session, namespace, timeout_s=0.5))
            time.sleep(0.05)
        infos: dict[str, ProcessInfo] = {}
        wanted = {source for _, source in tokens if source is not None}
        while True:  # its routes to the queryables come in as it learns them: ask again
            infos.update(process_infos(session, f"{namespace}/*/process", timeout_s=0.5))
            if wanted <= set(infos) or time.monotonic() >= deadline:
                break
            time.sleep(0.05)
    rows: list[tuple[str, ...]] = []
    for service, source in sorted(tokens, key=lambda t: (t[0], t[1] or "")):
        found = infos.get(source or "")
        if found is None:
            rows.append((service, "?", "?", "?", "?", source or "?", "?"))
        else:
            rows.append(
                (
                    service,
                    str(found.pid),
                    found.host,
                    f"{found.uptime_s:.0f} s",
                    str(found.calls_served),
                    found.session[:8],
                    found.run or "-",
                )
            )
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--timeout-s", type=float, default=2.0, help="seconds to wait (default: %(default)s)"
    )
    add_zenoh_arguments(parser)


def main(args: argparse.Namespace) -> int:
    options = zenoh_options(args)
    rows = running(options, args.timeout_s)
    if not rows:
        print(f"nothing runs under {alive_pattern(options.namespace)}", file=sys.stderr)
        return 3
    widths = [max(len(r[i]) for r in [COLUMNS, *rows]) for i in range(len(COLUMNS))]
    for row in [COLUMNS, *rows]:
        print("  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)))
    return 0
