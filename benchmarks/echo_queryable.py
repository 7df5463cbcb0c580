"""A bare Zenoh queryable that echoes its payload: the baseline for the services' round trips.

    python benchmarks/echo_queryable.py --connect tcp/127.0.0.1:7447 [--namespace NS]

It answers on NS/echo/echo and declares NS/alive/echo when ready, like a velkin service.
"""

from __future__ import annotations

import argparse

import zenoh

from velkin.process import stop_event_on_signals
from velkin.schemas.base import alive_key
from velkin.transport.session import add_zenoh_arguments, open_session, zenoh_options


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    add_zenoh_arguments(parser)
    options = zenoh_options(parser.parse_args())
    stop = stop_event_on_signals()
    with open_session(options) as session:

        def echo(query: zenoh.Query) -> None:
            with query:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                query.reply(query.key_expr, payload, encoding=zenoh.Encoding.APPLICATION_JSON)

        kept = [
            session.declare_queryable(f"{options.namespace}/echo/echo", echo),
            session.liveliness().declare_token(alive_key(options.namespace, "echo")),
        ]
        stop.wait()
        del kept  # closing the session undeclares both


if __name__ == "__main__":
    main()
