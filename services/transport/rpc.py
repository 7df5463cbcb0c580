"""Serving and calling velkin's queryables: validation, error replies, traces and readiness.

Every request is decoded into its schema class before a handler sees it. Whatever is wrong with it
(not JSON, a missing field, a wrong type or shape, NaN, over 1 MiB) gets `reply_err` with
`{"error": "..."}` naming the problem, and the service goes on serving. Each answered call is
published on `NS/trace/<service>/<query>` while anyone subscribes there (the recorder, a
benchmark); with nobody, no trace is built. Its `seq` numbers every call, traced or not.
"""

from __future__ import annotations

import itertools
import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

import msgspec
import zenoh

from velkin.process import StartupError, run_id
from velkin.schemas.base import (
    MAX_REQUEST_BYTES,
    Endpoint,
    ErrorReply,
    Message,
    Request,
    alive_key,
    decode,
    encode,
    is_json,
)
from velkin.schemas.lifecycle import ProcessInfo, process_endpoint
from velkin.schemas.trace import ServiceCall
from velkin.transport.instances import other_instances
from velkin.transport.request_errors import explain
from velkin.transport.streams import LIVELINESS, has_subscriber

log = logging.getLogger(__name__)
JSON = zenoh.Encoding.APPLICATION_JSON
#: The error payload Zenoh itself answers a query with when its timeout runs out.
ZENOH_TIMEOUT = b"Timeout"
Q = TypeVar("Q", bound=Request)
R = TypeVar("R", bound=Message)
TRACE_REQUEST_LIMIT_BYTES = 64 * 1024  # larger requests and replies are traced by size only
#: Requests larger than this (batches) are answered on a background thread.
BACKGROUND_REQUEST_BYTES = 16 * 1024


class ServiceError(Exception):
    """A request the service cannot serve; its text is the `error` of the reply."""


class RemoteError(Exception):
    """The service answered with an error reply."""


class AlreadyRunning(StartupError):
    """Another instance of a service that must be the only one runs under the namespace."""


class NoReply(TimeoutError):
    """Nothing answered in time (nobody serves the key, or it is gone)."""


def decode_request(data: bytes, kind: type[Q]) -> Q:
    """Decode a request or raise ServiceError saying what is wrong with it."""
    if len(data) > MAX_REQUEST_BYTES:
        raise ServiceError(f"request is {len(data)} bytes, over the {MAX_REQUEST_BYTES} byte limit")
    try:
        return decode(data or b"{}", kind)
    except msgspec.ValidationError as error:
        raise ServiceError(f"invalid request: {explain(error, kind)}") from None
    except msgspec.DecodeError as error:
        lowered = data.lower()
        why = (
            " (NaN and Infinity are not JSON numbers)"
            if b"nan" in lowered or b"inf" in lowered
            else ""
        )
        raise ServiceError(f"request is not valid JSON{why}: {error}") from None


def _raw_for_trace(data: bytes) -> msgspec.Raw:
    if len(data) > TRACE_REQUEST_LIMIT_BYTES:
        return msgspec.Raw(msgspec.json.encode(f"<{len(data)} bytes, not kept>"))
    if is_json(data or b"{}"):
        return msgspec.Raw(data or b"{}")
    return msgspec.Raw(msgspec.json.encode(f"<not JSON: {data[:200]!r}>"))


class Service:
    """The queryables of one service process, and its liveliness token."""

    def __init__(
        self,
        session: zenoh.Session,
        namespace: str,
        name: str,
        *,
        unique: bool = True,
        run: str | None = None,
    ) -> None:
        self.session = session
        self.namespace = namespace
        self.name = name
        self.session_id = str(session.info.zid())
        self.run_id = run or run_id()  # the stack that started this process, if one did
        self._declared: list[Any] = []
        self._sequence = itertools.count()
        self._token: zenoh.LivelinessToken | None = None
        self.calls_served = 0
        self._started_ns, self._started_s = time.time_ns(), time.monotonic()
        self._lock = threading.Lock()
        self._background = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{name}-batch")
        if unique and (others := self.other_instances()):  # before serving anything
            raise AlreadyRunning(
                f"a {name} already runs under {namespace}/ (Zenoh session "
                f"{', '.join(others)}): stop it first, or use another --namespace"
            )

    def serve(self, endpoint: Endpoint[Q, R], handler: Callable[[Q], R]) -> None:
        """Answer `endpoint` with `handler`, which returns a reply or raises ServiceError.

        A large request (a batch) is answered on the service's one background thread, so that a
        1 MiB batch of Jacobians queues behind other batches and never in front of the small
        queries the control loop makes every period.
        """
        tracer = self.session.declare_publisher(
            endpoint.trace_key_in(self.namespace), encoding=JSON
        )
        exact_key = endpoint.key_in(self.namespace)

        def respond(query: zenoh.Query, data: bytes) -> None:
            started = time.perf_counter()
            with query:
                error, body = self._answer(endpoint, handler, data)
                computed_s = time.perf_counter() - started
                if error is None:
                    query.reply(query.key_expr, body, encoding=JSON)
                else:
                    query.reply_err(body, encoding=JSON)
            with self._lock:
                self.calls_served += 1
            seq = next(self._sequence)  # every call's number, traced or not
            if not has_subscriber(tracer):  # nobody watches: no trace to build
                return
            call = ServiceCall(
                seq=seq,
                stamp_ns=time.time_ns(),
                service=endpoint.service,
                query=endpoint.query,
                request=_raw_for_trace(data),
                reply=_raw_for_trace(body) if error is None else msgspec.Raw(b"null"),
                error=error,
                duration_s=time.perf_counter() - started,
                compute_s=computed_s,
            )
            self._trace(tracer, call)

        def on_query(query: zenoh.Query) -> None:
            if endpoint.actuates and str(query.key_expr) != exact_key:
                with query:  # dropped unanswered: only a query on its own key commands
                    return
            data = query.payload.to_bytes() if query.payload is not None else b""
            if len(data) > BACKGROUND_REQUEST_BYTES:
                self._background.submit(respond, query, data)
            else:
                respond(query, data)

        self._declared += [tracer, self.session.declare_queryable(exact_key, on_query)]

    @staticmethod
    def _trace(tracer: zenoh.Publisher, call: ServiceCall) -> None:
        """Publish an answered call's trace."""
        try:
            tracer.put(encode(call))
        except zenoh.ZError:  # the session closed meanwhile (`velkin down` of up): it is stopping
            log.debug("%s/%s answered as its session closed: no trace", call.service, call.query)

    @staticmethod
    def _answer(
        endpoint: Endpoint[Q, R], handler: Callable[[Q], R], data: bytes
    ) -> tuple[str | None, bytes]:
        try:
            return None, encode(handler(decode_request(data, endpoint.request)))
        except ServiceError as error:
            message = str(error)
        except Exception as error:  # a bug must not take the service down; say so and go on
            log.exception("%s failed", endpoint.key)
            message = f"internal error in {endpoint.key}: {type(error).__name__}: {error}"
        return message, encode(ErrorReply(error=message))

    def keep(self, declared: Any) -> None:
        """Keep a subscriber or publisher alive as long as the service."""
        self._declared.append(declared)

    def ready(self) -> None:
        """Declare the liveliness token NS/alive/<name>/<session id>[/<run id>]: clients (and
        the stack that started this process) wait on it, and
        streams from this process are accepted by it. (A unique service has refused to start,
        when it was made, while another instance held its token.) It answers
        `<name>/process` (velkin ps) from here on."""
        self.serve(process_endpoint(self.name), lambda _: self.process_info())
        key = alive_key(self.namespace, self.name, self.session_id, self.run_id)
        with LIVELINESS:
            self._token = self.session.liveliness().declare_token(key)
        log.info(
            "%s ready at %s/%s/** (session %s)",
            self.name,
            self.namespace,
            self.name,
            self.session_id,
        )

    def process_info(self) -> ProcessInfo:
        """Which process this service is, and for how long it has run."""
        return ProcessInfo(
            service=self.name,
            session=self.session_id,
            run=self.run_id,
            pid=os.getpid(),
            host=socket.gethostname(),
            started_ns=self._started_ns,
            uptime_s=time.monotonic() - self._started_s,
            calls_served=self.calls_served,
        )

    def other_instances(self, *, within_s: float = 0.5) -> list[str]:
        """The session ids of other live instances of this service (instances.py: each token
        confirmed by its own session's `process` reply; forged and ghost tokens are ignored)."""
        return other_instances(
            self.session, self.namespace, self.name, self.session_id, within_s=within_s
        )


def call_raw(
    session: zenoh.Session, key: str, payload: bytes, *, timeout_s: float
) -> tuple[bool, bytes]:
    """Send a payload to a queryable: (ok, reply body). Raises NoReply when nothing answers, or
    nothing in time (Zenoh's own timeout error, from this session or a router on the way, is not
    the service's: every velkin error reply is a JSON ErrorReply).

    A session that has just opened may not know the route to a queryable yet, and then its query
    ends at once with no reply; it is sent again until the timeout. Every velkin queryable answers
    each query it receives, so a query that got no reply was never served and is safe to resend.
    """
    deadline = time.monotonic() + timeout_s
    while (remaining := deadline - time.monotonic()) > 0:
        for reply in session.get(key, payload=payload, encoding=JSON, timeout=remaining):
            if reply.ok is not None:
                return True, reply.ok.payload.to_bytes()
            if reply.err is not None and reply.err.payload.to_bytes() == ZENOH_TIMEOUT:
                raise NoReply(
                    f"{key} did not answer within {timeout_s} s (the query reached it; it is "
                    "slow or the link is)"
                )
            if reply.err is not None:
                return False, reply.err.payload.to_bytes()
        time.sleep(min(0.05, max(deadline - time.monotonic(), 0.0)))
    raise NoReply(f"no reply from {key} within {timeout_s} s (is the service running?)")


def error_text(body: bytes) -> str:
    """The `error` of an error reply body, or the body itself."""
    try:
        return decode(body, ErrorReply).error
    except msgspec.DecodeError:
        return body.decode("utf-8", "replace")


def call(
    session: zenoh.Session,
    namespace: str,
    endpoint: Endpoint[Q, R],
    request: Q,
    *,
    timeout_s: float = 2.0,
) -> R:
    """Typed call: the decoded reply, RemoteError on an error reply, NoReply on silence."""
    ok, body = call_raw(session, endpoint.key_in(namespace), encode(request), timeout_s=timeout_s)
    if not ok:
        raise RemoteError(error_text(body))
    return decode(body, endpoint.reply)
