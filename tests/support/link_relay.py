"""A relay that can delay what it forwards, TCP and UDP: the 20 ms of a slow link, where netem is
missing (this machine's kernel has no sch_netem).

    python tests/support/link_relay.py --listen 127.0.0.1:7447 \
        --upstream 10.77.2.1:7447 --delay-ms 20

It forwards each direction of each TCP connection in order, and each UDP datagram (one upstream
socket per client address, as a NAT does), every chunk or datagram held for --delay-ms once
SIGUSR1 has switched the delay on (SIGUSR2 switches it off). It prints "ready" when listening.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import time
from collections.abc import Callable


class Relay:
    def __init__(self, upstream: tuple[str, int], delay_s: float) -> None:
        self.upstream, self.delay_s, self.delaying = upstream, delay_s, False

    async def pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        queue: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

        async def send() -> None:
            while True:
                due, chunk = await queue.get()
                if not chunk:
                    break
                if (wait := due - time.monotonic()) > 0:
                    await asyncio.sleep(wait)
                writer.write(chunk)
                await writer.drain()
            writer.close()

        sender = asyncio.create_task(send())
        try:
            while chunk := await reader.read(65536):
                await queue.put(
                    (time.monotonic() + (self.delay_s if self.delaying else 0.0), chunk)
                )
        except ConnectionError:
            pass
        await queue.put((0.0, b""))
        await sender

    async def serve(
        self, client_reader: asyncio.StreamReader, client_writer: asyncio.StreamWriter
    ) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection(*self.upstream)
        except OSError:
            client_writer.close()
            return
        await asyncio.gather(
            self.pump(client_reader, up_writer),
            self.pump(up_reader, client_writer),
            return_exceptions=True,
        )


class Datagrams(asyncio.DatagramProtocol):
    """One end of the UDP relay: hands each datagram it receives to `forward`."""

    def __init__(self, forward: Callable[[bytes, tuple[str, int]], None]) -> None:
        self.forward = forward

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.forward(data, addr)


class UdpRelay:
    """Datagrams from each client to the upstream through a socket of its own, and back."""

    def __init__(self, relay: Relay, loop: asyncio.AbstractEventLoop) -> None:
        self.relay, self.loop = relay, loop
        self.listener: asyncio.DatagramTransport | None = None
        self.upstreams: dict[tuple[str, int], asyncio.DatagramTransport] = {}
        self.opening: dict[tuple[str, int], list[bytes]] = {}

    def later(self, send: Callable[[], None]) -> None:
        if self.relay.delaying:
            self.loop.call_later(self.relay.delay_s, send)
        else:
            send()

    def from_client(self, data: bytes, client: tuple[str, int]) -> None:
        if (upstream := self.upstreams.get(client)) is not None:
            self.later(lambda: upstream.sendto(data))
        elif client in self.opening:
            self.opening[client].append(data)
        else:
            self.opening[client] = [data]
            self.loop.create_task(self.open(client))

    async def open(self, client: tuple[str, int]) -> None:
        def back(data: bytes, _: tuple[str, int]) -> None:
            listener = self.listener
            if listener is not None:
                self.later(lambda: listener.sendto(data, client))

        upstream, _ = await self.loop.create_datagram_endpoint(
            lambda: Datagrams(back), remote_addr=self.relay.upstream
        )
        self.upstreams[client] = upstream
        for data in self.opening.pop(client):
            self.later(lambda data=data: upstream.sendto(data))  # type: ignore[misc]

    async def start(self, address: tuple[str, int]) -> None:
        self.listener, _ = await self.loop.create_datagram_endpoint(
            lambda: Datagrams(self.from_client), local_addr=address
        )


async def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--listen", required=True)
    parser.add_argument("--upstream", required=True)
    parser.add_argument("--delay-ms", type=float, default=20.0)
    args = parser.parse_args()
    host, port = args.listen.rsplit(":", 1)
    up_host, up_port = args.upstream.rsplit(":", 1)
    relay = Relay((up_host, int(up_port)), args.delay_ms / 1e3)
    loop = asyncio.get_running_loop()
    loop.add_signal_handler(signal.SIGUSR1, lambda: setattr(relay, "delaying", True))
    loop.add_signal_handler(signal.SIGUSR2, lambda: setattr(relay, "delaying", False))
    stopped = asyncio.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stopped.set)
    server = await asyncio.start_server(relay.serve, host, int(port))
    await UdpRelay(relay, loop).start((host, int(port)))
    print("ready", flush=True)
    async with server:
        await stopped.wait()


if __name__ == "__main__":
    asyncio.run(main())
