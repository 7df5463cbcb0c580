"""A small client of the Foxglove WebSocket protocol (foxglove/ws-protocol, docs/spec.md), as
Foxglove itself speaks it: JSON text messages with an `op`, binary ones with a 1-byte opcode and
little-endian integers."""

from __future__ import annotations

import contextlib
import json
import socket
import struct
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

from websockets.client import ClientProtocol
from websockets.frames import Frame, Opcode
from websockets.protocol import State
from websockets.sync.client import ClientConnection
from websockets.typing import Origin, Subprotocol
from websockets.uri import parse_uri

from velkin.stack.launch import free_loopback_port, stop_process, velkin_command
from velkin.stack.up import UpConfig
from velkin.transport.session import open_session
from velkin.transport.streams import wait_for_services

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01  # server -> client: subscription id, receive time, payload
SERVICE_CALL_RESPONSE = 0x03  # server -> client: service id, call id, encoding, payload
SERVICE_CALL_REQUEST = 0x02  # client -> server


@dataclass
class Received:
    """Message data per subscription id, and the JSON messages not yet taken, in order."""

    data: dict[int, list[tuple[int, bytes]]] = field(default_factory=dict)
    ops: list[dict[str, Any]] = field(default_factory=list)
    responses: dict[int, bytes] = field(default_factory=dict)  # call id -> payload


class FoxgloveClient:
    """One connection to a Foxglove WebSocket server."""

    def __init__(self, socket: ClientConnection) -> None:
        self.socket = socket
        self.received = Received()
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}  # by topic
        self.services: dict[str, dict[str, Any]] = {}  # by name
        self._next_id = 1

    def pump(self, timeout_s: float) -> None:
        """Read whatever arrives for `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                frame = self.socket.recv(timeout=remaining)
            except TimeoutError:
                return
            self._take(frame)

    def _take(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            message = json.loads(frame)
            op = message["op"]
            if op == "serverInfo":
                self.server_info = message
            elif op == "advertise":
                self.channels |= {c["topic"]: c for c in message["channels"]}
            elif op == "advertiseServices":
                self.services |= {s["name"]: s for s in message["services"]}
            else:
                self.received.ops.append(message)
        elif frame[0] == MESSAGE_DATA:
            subscription, stamp_ns = struct.unpack_from("<IQ", frame, 1)
            self.received.data.setdefault(subscription, []).append((stamp_ns, frame[13:]))
        elif frame[0] == SERVICE_CALL_RESPONSE:
            _, call_id, length = struct.unpack_from("<III", frame, 1)
            self.received.responses[call_id] = frame[13 + length :]

    def wait_for(self, topics: list[str], services: list[str], *, timeout_s: float) -> None:
        """Until every topic and service named is advertised (AssertionError after timeout_s)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if set(topics) <= set(self.channels) and set(services) <= set(self.services):
                return
            self.pump(0.1)
        missing = (set(topics) - set(self.channels)) | (set(services) - set(self.services))
        raise AssertionError(f"not advertised within {timeout_s} s: {sorted(missing)}")

    def subscribe(self, topic: str) -> int:
        """Subscribe to a topic; the subscription id its message data comes with."""
        subscription = self._new_id()
        channel_id = self.channels[topic]["id"]
        self._send(
            {"op": "subscribe", "subscriptions": [{"id": subscription, "channelId": channel_id}]}
        )
        return subscription

    def unsubscribe(self, subscription: int) -> None:
        self._send({"op": "unsubscribe", "subscriptionIds": [subscription]})

    def call(self, service: str, payload: bytes, *, timeout_s: float = 5.0) -> tuple[bool, Any]:
        """(True, reply JSON) or (False, the serviceCallFailure message)."""
        call_id = self._new_id()
        service_id = self.services[service]["id"]
        header = struct.pack("<BIII", SERVICE_CALL_REQUEST, service_id, call_id, 4) + b"json"
        self.socket.send(header + payload)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if call_id in self.received.responses:
                return True, json.loads(self.received.responses.pop(call_id))
            if failure := self.take_op("serviceCallFailure", callId=call_id):
                return False, failure["message"]
            self.pump(0.05)
        raise AssertionError(f"no reply to {service} within {timeout_s} s")

    def request(
        self, message: dict[str, Any], op: str, *, timeout_s: float = 5.0
    ) -> dict[str, Any]:
        """Send a JSON message with an id and wait for the `op` that carries that id."""
        request_id = f"r{self._new_id()}"
        self._send({**message, "id": request_id})
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if found := self.take_op(op, id=request_id):
                return found
            self.pump(0.05)
        raise AssertionError(f"no {op} for {message['op']} within {timeout_s} s")

    def take_op(self, op: str, **fields: Any) -> dict[str, Any] | None:
        """The first JSON message received of `op` with these fields, taken from the list."""
        for index, message in enumerate(self.received.ops):
            if message["op"] == op and all(message.get(k) == v for k, v in fields.items()):
                return self.received.ops.pop(index)
        return None

    def _send(self, message: dict[str, Any]) -> None:
        self.socket.send(json.dumps(message))

    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id


class StalledClient:
    """A connection that subscribes to every channel and then never reads again: a small
    receive buffer, the WebSocket handshake done by hand (websockets' Sans-I/O protocol), so
    that no background thread drains the socket."""

    def __init__(self, url: str, *, origin: str | None = None, timeout_s: float = 5.0) -> None:
        self.protocol = ClientProtocol(
            parse_uri(url),
            origin=None if origin is None else Origin(origin),
            subprotocols=[Subprotocol(s) for s in SUBPROTOCOLS],
            max_size=None,
        )
        uri = parse_uri(url)
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        self.socket.settimeout(timeout_s)
        self.socket.connect((uri.host, uri.port))
        self.protocol.send_request(self.protocol.connect())
        self._flush()
        self.channel_ids: list[int] = []

    def accepted(self) -> bool:
        """Read until the handshake's answer: whether the server accepted the connection."""
        while self.protocol.handshake_exc is None and self.protocol.state is State.CONNECTING:
            self.protocol.receive_data(self.socket.recv(65536))
        return self.protocol.state is State.OPEN

    def subscribe_to_everything(self, *, channels: int, timeout_s: float = 10.0) -> None:
        """Read the advertisements until at least `channels` channels, subscribe to each."""
        deadline = time.monotonic() + timeout_s
        while len(self.channel_ids) < channels and time.monotonic() < deadline:
            self.protocol.receive_data(self.socket.recv(65536))
            for frame in self.protocol.events_received():
                if isinstance(frame, Frame) and frame.opcode is Opcode.TEXT:
                    message = json.loads(bytes(frame.data))
                    if message["op"] == "advertise":
                        self.channel_ids += [c["id"] for c in message["channels"]]
        assert len(self.channel_ids) >= channels, f"{len(self.channel_ids)} channels advertised"
        subscriptions = [{"id": i, "channelId": c} for i, c in enumerate(self.channel_ids)]
        self.protocol.send_text(
            json.dumps({"op": "subscribe", "subscriptions": subscriptions}).encode()
        )
        self._flush()

    def _flush(self) -> None:
        self.socket.sendall(b"".join(self.protocol.data_to_send()))

    def close(self) -> None:
        self.socket.close()


@contextlib.contextmanager
def foxglove_server(config: UpConfig, *words: str) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """`velkin foxglove WORDS` on the stack of `config`, ready: its ws:// URL and process."""
    port = free_loopback_port()
    process = subprocess.Popen(
        velkin_command("foxglove", "--port", str(port), *words, *config.options.to_flags()),
        stdin=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        with open_session(config.options) as session:
            wait_for_services(session, config.namespace, ["foxglove"], timeout_s=30)
        yield f"ws://127.0.0.1:{port}", process
    finally:
        stop_process(process)
