"""A TCP relay that can delay what it forwards: the 20 ms of a slow link, where netem is missing.

    python tests/tcp_relay.py --listen 127.0.0.1:7447 --upstream 10.77.2.1:7447 --delay-ms 20

It forwards each direction of each connection in order, every chunk held for --delay-ms once
SIGUSR1 has switched the delay on (SIGUSR2 switches it off). It prints "ready" when listening.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import time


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
    print("ready", flush=True)
    async with server:
        await stopped.wait()


if __name__ == "__main__":
    asyncio.run(main())
