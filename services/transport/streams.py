"""The control loop's streams (joint states, efforts, references) and who may send them.

A stream is sent at once (express), best effort, and dropped rather than queued when a link is
congested: a frozen recorder or viewer must never hold up the simulator or the controller (with
blocking congestion control a SIGSTOPped recorder stalled the efforts after ~6 s and held the arm),
and a lost joint state or command is worth less than the next one, which comes a period later (over
TCP a lost segment held every later sample behind its retransmission: 20 ms delay with 10 % loss
held the arm 93 % of the time). Where a link carries UDP beside TCP (ZenohOptions), best-effort
samples take the UDP link and commands and queries, reliable, the TCP one.
Each sample carries, as its attachment, the Zenoh session id of the process that sent it, and a
consumer accepts a stream only from the live instance of the service it must come from, as the
service's liveliness token `NS/alive/<service>/<session id>` says: one forged joint state with a
huge `seq` silenced the controller for good before. (Against a deliberate attacker the answer is
access control; this keeps strays, replays and a second simulator out.)
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import zenoh

from velkin.process import RateLimitedLog, StartupError
from velkin.schemas.base import alive_pattern, parse_alive_key, run_of_alive_key


def session_id(session: zenoh.Session) -> str:
    """The session's Zenoh id, as the attachment of its stream samples and in its tokens."""
    return str(session.info.zid())


class StreamPublisher:
    """A publisher of one stream (best effort, dropping on congestion: a stale sample is worth
    nothing), attaching the sending session's id to every sample; `block`ing streams (a replay,
    where every sample counts) are reliable and wait instead."""

    def __init__(self, session: zenoh.Session, key: str, *, block: bool = False) -> None:
        self.publisher = session.declare_publisher(
            key,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.BLOCK
            if block
            else zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.RELIABLE if block else zenoh.Reliability.BEST_EFFORT,
            express=True,
        )
        self.source = session_id(session).encode()

    def put(self, payload: bytes) -> None:
        self.publisher.put(payload, attachment=self.source)

    def has_subscriber(self) -> bool:
        return has_subscriber(self.publisher)


def has_subscriber(publisher: zenoh.Publisher) -> bool:
    """Whether the publisher's session knows of a subscriber for it (about 1 us to ask): work
    done for observers alone is skipped when there are none."""
    status: Any = publisher.matching_status  # a MatchingStatus (1.10's stub says bool)
    return bool(getattr(status, "matching", status))


def declare_stream_publisher(
    session: zenoh.Session, key: str, *, block: bool = False
) -> StreamPublisher:
    """A stream publisher; `block` only where losing a sample is worse than waiting (replay)."""
    return StreamPublisher(session, key, block=block)


def wait_for_subscribers(publishers: Iterable[StreamPublisher], timeout_s: float) -> int:
    """Wait until each publisher's session knows of a subscriber for it, or timeout_s passes;
    how many have one.

    A session routes a publication only to the subscribers it has learned of, and it learns of
    them asynchronously: a message put right after the session opens can go nowhere although its
    subscriber was declared long before (a recorder missed the first joint state this way on a
    loaded 2-core machine). A stream's first message waits here.
    """
    pending = list(publishers)
    total, deadline = len(pending), time.monotonic() + timeout_s
    while pending:
        pending = [p for p in pending if not p.has_subscriber()]
        if not pending or time.monotonic() >= deadline:
            break
        time.sleep(0.002)
    return total - len(pending)


def sample_source(sample: zenoh.Sample) -> str | None:
    """The session id a stream sample says it came from, if it says."""
    attachment = sample.attachment
    if attachment is None:
        return None
    return attachment.to_bytes().decode("utf-8", "replace")


def reply_source(reply: zenoh.Reply) -> str | None:
    """The session id of the process that answered a query."""
    replier = reply.replier_id
    return None if replier is None else str(replier.zid)


#: One thread at a time reaches a session's liveliness, and a query refused with zenoh-python's
#: "RuntimeError: Already mutably borrowed" is asked again: the recorder's thread that asks for
#: the run's services got it twice under a burst of 50,000 samples
#: (tests/stack/faults/test_recorder_faults.py, with the lock too; what else held the session
#: is not known), and died with the process.
LIVELINESS = threading.Lock()
BORROW_RETRIES = 20


def alive_tokens(
    session: zenoh.Session, namespace: str, service: str = "*", *, timeout_s: float
) -> list[tuple[str, str | None]]:
    """The liveliness tokens up now under the namespace (one service's, or all): (service,
    session id or None) each."""
    return [
        (name, source) for name, source, _ in alive_runs(session, namespace, service, timeout_s)
    ]


def alive_runs(
    session: zenoh.Session, namespace: str, service: str = "*", timeout_s: float = 0.5
) -> list[tuple[str, str | None, str | None]]:
    """The liveliness tokens up now: (service, session id, run id) each, None for what a
    token does not name."""
    for attempt in range(BORROW_RETRIES):
        try:
            with LIVELINESS:
                replies = session.liveliness().get(
                    alive_pattern(namespace, service), timeout=timeout_s
                )
            break
        except RuntimeError as error:  # zenoh-python's, while another thread has the session
            if "borrowed" not in str(error) or attempt == BORROW_RETRIES - 1:
                raise
            time.sleep(0.01)
    keys = [str(reply.ok.key_expr) for reply in replies if reply.ok is not None]
    return [(*parse_alive_key(key, namespace), run_of_alive_key(key, namespace)) for key in keys]


class LiveSources:
    """The session ids of the live instances of one service, from their liveliness tokens."""

    def __init__(self, session: zenoh.Session, namespace: str, service: str) -> None:
        self.namespace, self.service = namespace, service
        self._live: set[str] = set()
        self._lock = threading.Lock()
        with LIVELINESS:
            self._subscriber = session.liveliness().declare_subscriber(
                alive_pattern(namespace, service), self._on_token, history=True
            )

    def _on_token(self, sample: zenoh.Sample) -> None:
        service, source = parse_alive_key(str(sample.key_expr), self.namespace)
        if service != self.service or source is None:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._live.add(source)
            else:
                self._live.discard(source)

    def accepts(self, source: str | None) -> bool:
        """Whether a sample from `source` comes from a live instance of the service."""
        with self._lock:
            return source is not None and source in self._live

    def admit(self, source: str | None, rejected: RateLimitedLog) -> bool:
        """accepts(), counting and logging (rate-limited) a sample it refuses."""
        if self.accepts(source):
            return True
        rejected(
            f"from {source or 'a sender that gives no session id'}; the live {self.service} is "
            f"{', '.join(self.live) or 'not known yet'}"
        )
        return False

    def wait_for_one(self, *, timeout_s: float) -> bool:
        """Wait until an instance is known (its token arrives after the subscriber is declared)."""
        deadline = time.monotonic() + timeout_s
        while not self.live and time.monotonic() < deadline:
            time.sleep(0.005)
        return bool(self.live)

    @property
    def live(self) -> list[str]:
        with self._lock:
            return sorted(self._live)


#: How long a client waits for any velkin process under its namespace before it says that no
#: stack runs there (rather than waiting out its whole timeout in silence).
NO_STACK_AFTER_S = 3.0


#: How long a client that found nothing under its namespace asks where stacks run: asked once,
#: the query found no stack beside a running one on a loaded machine (three test workers on 2
#: cores, tests/stack/services/test_startup_errors.py). Where no stack runs at all, the client's
#: one line comes this much later.
ELSEWHERE_S = 0.5


def stack_namespaces(session: zenoh.Session, *, within_s: float = 0.0) -> list[str]:
    """The namespaces a velkin simulator runs under, as far as this session reaches, sorted (a
    client without --namespace names them when nothing answers under its own). Asked again
    until one is found or `within_s` has passed: a new session, or a loaded router, may answer
    with nothing at first."""

    def ask(wait_s: float) -> set[str]:
        with LIVELINESS:
            replies = session.liveliness().get("**/alive/sim/**", timeout=wait_s)
        found = set()
        for reply in replies:
            if reply.ok is not None:
                namespace, _, _ = str(reply.ok.key_expr).rpartition("/alive/sim/")
                if namespace:
                    found.add(namespace)
        return found

    return sorted(asked_until_found(ask, within_s, least_wait_s=0.5, pause_s=0.1))


def asked_until_found(
    ask: Callable[[float], set[str]], within_s: float, *, least_wait_s: float, pause_s: float
) -> set[str]:
    """`ask(wait_s)`, a liveliness query, again until it finds something or `within_s` has
    passed: each query may take the rest of the window (at least least_wait_s), and one that
    ends at once with nothing is asked again after pause_s. A new session, or a loaded router,
    may answer with nothing at first."""
    deadline = time.monotonic() + within_s
    while True:
        found = ask(max(least_wait_s, deadline - time.monotonic()))
        if found or time.monotonic() >= deadline:
            return found
        time.sleep(pause_s)


def stacks_elsewhere(session: zenoh.Session, namespace: str) -> str:
    """Where velkin stacks run, when none runs under `namespace` ("a stack runs under panda/:
    give --namespace panda ..."), else "": what a client that found nothing says."""
    found = stack_namespaces(session, within_s=ELSEWHERE_S)
    elsewhere = [n for n in found if n != namespace]
    if not elsewhere or namespace in found:
        return ""
    return (
        f"a stack runs under {', '.join(f'{n}/' for n in elsewhere)}: give "
        f"--namespace {elsewhere[0]} (or set VELKIN_NAMESPACE)"
    )


class NoStack(StartupError):
    """Nothing velkin runs under the namespace: the text says where it looked and how to start a
    stack (the CLI prints it in one line, exit status 2)."""


def wait_for_services(
    session: zenoh.Session,
    namespace: str,
    services: Iterable[str],
    *,
    timeout_s: float,
    run: str | None = None,
    failed: Callable[[], str | None] | None = None,
    no_stack_after_s: float | None = None,
) -> None:
    """Block until every service has declared its liveliness token (of the stack `run`, when
    given: another stack's processes under the namespace are not this one's), or raise
    TimeoutError. `failed`, asked at each look, gives a reason to give up at once (a process
    started for the stack has exited); with `no_stack_after_s`, NoStack is raised once that long
    has passed with no velkin process at all under the namespace."""
    missing = set(services)
    started = time.monotonic()
    deadline = started + timeout_s
    while missing:
        tokens = alive_runs(session, namespace, timeout_s=0.5)
        missing -= {service for service, _, token_run in tokens if run is None or token_run == run}
        if not missing:
            return
        if failed is not None and (reason := failed()) is not None:
            raise TimeoutError(f"{', '.join(sorted(missing))} not ready: {reason}")
        alone_s = time.monotonic() - started
        if no_stack_after_s is not None and not tokens and alone_s > no_stack_after_s:
            where = stacks_elsewhere(session, namespace) or (
                "start a stack with `velkin up` (or give its --connect ENDPOINT and --namespace)"
            )
            raise NoStack(
                f"nothing answers under {namespace}/ (no velkin process there after "
                f"{no_stack_after_s:.0f} s): {where}"
            )
        if time.monotonic() > deadline:
            raise TimeoutError(
                f"{', '.join(sorted(missing))} not ready under {alive_pattern(namespace)} "
                f"after {timeout_s} s"
            )
        time.sleep(0.05)
