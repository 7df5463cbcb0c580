"""The Foxglove server's front door: a TCP relay that refuses a WebSocket handshake from a web
origin not allowed, before it reaches foxglove-sdk's server.

foxglove-sdk (0.30) accepts every connection and gives no hook on the handshake's headers, so a
page on any site open in the operator's browser could call velkin's services through it
(cross-site WebSocket hijacking). The SDK's server listens on a random loopback address behind
this gate instead; the gate reads each connection's HTTP request head, checks its `Origin`, and
either answers `403 Forbidden` or relays the bytes both ways. The relay waits on a slow client
(so that the SDK's own per-client queue drops its oldest messages, as before), and stopping the
gate closes every client's connection at once (the SDK's shutdown waited 2 s on a client that
never read).

Allowed: no Origin at all (native clients send none), Foxglove's app, localhost tools
(`http://localhost:*`, `http://127.0.0.1:*`, `http://[::1]:*`), and each `--allow-origin`
(an exact origin, or `scheme://host:*` for any port of that host).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import secrets
import socket
import threading
from collections.abc import Iterable

from velkin.process import RateLimitedLog

log = logging.getLogger("velkin.foxglove")

DEFAULT_ORIGINS = (
    "https://app.foxglove.dev",
    "http://localhost:*",
    "http://127.0.0.1:*",
    "http://[::1]:*",
)
MAX_HEAD_BYTES = 16_384  # an HTTP request head longer than this is refused
HEAD_TIMEOUT_S = 5.0  # a client that sends no complete head within this is dropped
CHUNK_BYTES = 65_536
REFUSED = b"HTTP/1.1 403 Forbidden\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
BAD_REQUEST = b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"


def origin_allowed(origin: str | None, allowed: Iterable[str]) -> bool:
    """Whether a handshake with this Origin header (None: none) may pass."""
    if origin is None:
        return True
    origin = origin.strip().lower()
    for pattern in (p.lower() for p in allowed):
        if pattern.endswith(":*"):
            base = pattern[:-2]
            if origin == base or (
                origin.startswith(base + ":") and origin[len(base) + 1 :].isdigit()
            ):
                return True
        elif origin == pattern.rstrip("/"):
            return True
    return False


def check_origin_pattern(pattern: str) -> str:
    """An --allow-origin value, or ValueError saying what is wrong with it."""
    scheme, separator, rest = pattern.partition("://")
    if not separator or scheme not in ("http", "https") or not rest or "/" in rest.rstrip("/"):
        raise ValueError(
            f"--allow-origin {pattern!r}: an origin is scheme://host[:port] (http or https), "
            "or scheme://host:* for any port"
        )
    return pattern


def header(head: bytes, name: str) -> str | None:
    """The value of header `name` in an HTTP request head (None if absent)."""
    for line in head.split(b"\r\n")[1:]:
        key, separator, value = line.partition(b":")
        if separator and key.strip().lower() == name.encode():
            return value.strip().decode("latin-1")
    return None


def backend_host() -> str:
    """A random loopback address for the SDK's server: a web page cannot guess one of 2^24
    (Linux routes all of 127.0.0.0/8 to the loopback interface; elsewhere, 127.0.0.1)."""
    host = "127." + ".".join(str(1 + secrets.randbelow(254)) for _ in range(3))
    with socket.socket() as probe:
        try:
            probe.bind((host, 0))
        except OSError:
            return "127.0.0.1"
    return host


class OriginGate:
    """Listens on `host:port`, relays each allowed connection to the SDK's `backend`."""

    def __init__(self, host: str, port: int, *, allowed: tuple[str, ...]) -> None:
        self.host, self.port, self.allowed = host, port, allowed
        self.backend: tuple[str, int] | None = None
        self.refused = RateLimitedLog(log, "Foxglove connections refused")  # counts them
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="foxglove-gate")
        self._server: asyncio.Server | None = None
        self._writers: set[asyncio.StreamWriter] = set()
        self._tasks: set[asyncio.Task[None]] = set()

    def start(self, backend: tuple[str, int]) -> int:
        """Start listening (OSError if it cannot); the port it listens on."""
        self.backend = backend
        self._thread.start()
        start = asyncio.start_server(self._serve, self.host, self.port, limit=MAX_HEAD_BYTES)
        try:
            self._server = asyncio.run_coroutine_threadsafe(start, self._loop).result()
        except OSError:
            self.stop()
            raise
        return int(self._server.sockets[0].getsockname()[1])

    def stop(self) -> None:
        """Stop listening and close every client's connection; safe to call twice."""
        if self._thread.is_alive():
            asyncio.run_coroutine_threadsafe(self._close(), self._loop).result(timeout=5)
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5)

    async def _close(self) -> None:
        if self._server is not None:
            self._server.close()
        for writer in list(self._writers):
            writer.transport.abort()
        if self._tasks:  # each ends as its connections do (cancelled, asyncio logs an error)
            await asyncio.wait(self._tasks, timeout=1.0)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._writers.add(writer)
        self._tasks.add(task)
        try:
            await self._admit(reader, writer)
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError):
            pass  # a client that left, or sent no head: nothing to keep
        finally:
            self._tasks.discard(task)
            self._writers.discard(writer)
            writer.transport.abort()

    async def _admit(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT_S)
        except asyncio.LimitOverrunError:
            writer.write(BAD_REQUEST)
            await writer.drain()
            return
        origin = header(head, "origin")
        if not origin_allowed(origin, self.allowed):
            self.refused(f"Origin {origin!r} is not allowed (--allow-origin adds one)")
            writer.write(REFUSED)
            await writer.drain()
            return
        assert self.backend is not None
        upstream_reader, upstream = await asyncio.open_connection(*self.backend)
        self._writers.add(upstream)
        try:
            upstream.write(head)
            await asyncio.gather(relay(reader, upstream), relay(upstream_reader, writer))
        finally:
            self._writers.discard(upstream)
            upstream.transport.abort()


async def relay(source: asyncio.StreamReader, sink: asyncio.StreamWriter) -> None:
    """Copy until the source ends, waiting on a sink that does not keep up; then end the sink."""
    try:
        while chunk := await source.read(CHUNK_BYTES):
            sink.write(chunk)
            await sink.drain()
    finally:
        with contextlib.suppress(OSError):
            sink.transport.abort()
