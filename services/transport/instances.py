"""Which other instances of a service run: the liveliness tokens other sessions hold under
`NS/alive/<service>/`, each confirmed by a `<service>/process` reply from that same session.

A unique service (one simulator, one controller a namespace) refuses to start beside another
instance. A token is only a claim: a bare Zenoh session that held `NS/alive/sim/<its id>` (an
observer's, before the access control rules kept observers from declaring tokens) made a
restarted simulator refuse to start, which stopped the stack, and kept `velkin up` from starting.
A real instance serves `<service>/process` before it declares its token (rpc.Service.ready), so a
token whose session answers no process query within CONFIRM_S is a forgery or a ghost (a process
on its way out): it is logged and ignored.
"""

from __future__ import annotations

import logging
import time

import msgspec
import zenoh

from velkin.schemas.base import decode
from velkin.schemas.lifecycle import ProcessInfo, process_endpoint
from velkin.transport.streams import alive_tokens, asked_until_found, reply_source

log = logging.getLogger(__name__)

#: How long a starting service waits for another instance's `process` reply before it takes
#: that instance's token for a forgery: a live service answers within milliseconds, but one on a
#: loaded machine may take longer, and two simulators are worse than a slow start (a forged
#: token costs its victim this long). A query that reaches a queryable waits for its reply for
#: the rest of the time; one that ends at once (no route yet, or none at all) is asked again.
CONFIRM_S = 2.0


def other_instances(
    session: zenoh.Session, namespace: str, service: str, own_session: str, *, within_s: float
) -> list[str]:
    """The session ids of the other live instances of `service`: each token another session
    holds, confirmed by that session's own `process` reply; the rest are logged and ignored."""
    tokens = other_tokens(session, namespace, service, own_session, within_s=within_s)
    if not tokens:
        return []
    key = process_endpoint(service).key_in(namespace)
    confirmed = answering_sessions(session, key, tokens, within_s=CONFIRM_S)
    for source in sorted(tokens - confirmed):
        log.warning(
            "ignoring the %s token of Zenoh session %s as a forgery or a ghost: that session "
            "answered no %s query within %.1f s",
            service,
            source,
            key,
            CONFIRM_S,
        )
    return sorted(confirmed)


def other_tokens(
    session: zenoh.Session, namespace: str, service: str, own_session: str, *, within_s: float
) -> set[str]:
    """The session ids in other sessions' tokens of `service`, asked for all of `within_s`. A
    session that has just opened does not know every token yet (a liveliness query a few ms
    after opening found nothing in most tries here, one ~7 ms later found it), and on a loaded
    machine a connected session's query went unanswered for longer: a second controller that
    stopped asking once its session was connected and two queries had found nothing started
    beside the first (tests/stack/faults/test_hardening.py, two test workers on 2 cores). Each
    query may take the rest of the window; one that ends at once is asked again."""

    def ask(wait_s: float) -> set[str]:
        tokens = alive_tokens(session, namespace, service, timeout_s=wait_s)
        return {source or "unknown" for _, source in tokens if source != own_session}

    return asked_until_found(ask, within_s, least_wait_s=0.1, pause_s=0.01)


def process_infos(session: zenoh.Session, key: str, *, timeout_s: float) -> dict[str, ProcessInfo]:
    """The `<service>/process` replies to one query on `key` (one service's, or `NS/*/process`),
    by the session id that sent each; a reply that names another session than its sender's is
    left out."""
    infos = {}
    # Every instance replies on the wildcard it was asked on: keep them all, not the latest.
    none = zenoh.ConsolidationMode.NONE
    for reply in session.get(key, timeout=timeout_s, consolidation=none):
        if reply.ok is None:
            continue
        try:
            info = decode(reply.ok.payload.to_bytes(), ProcessInfo)
        except msgspec.DecodeError:
            continue
        sender = reply_source(reply) or info.session
        if info.session in ("", sender):
            infos[sender] = info
    return infos


def answering_sessions(
    session: zenoh.Session, key: str, wanted: set[str], *, within_s: float
) -> set[str]:
    """Which of the `wanted` session ids answer the process query `key` within `within_s`
    (asked again until then: a query with no route yet ends at once, unanswered)."""
    deadline = time.monotonic() + within_s
    found: set[str] = set()
    while (remaining := deadline - time.monotonic()) > 0:
        found |= set(process_infos(session, key, timeout_s=remaining)) & wanted
        if wanted <= found:
            break
        time.sleep(0.05)
    return found
