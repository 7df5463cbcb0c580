"""What Zenoh itself costs a stream's sender and each of its subscribers, per message: the floor
under the loop's and the observers' own work (on 2 cores an observer's CPU is the loop's).

    python benchmarks/zenoh_costs.py [--rate 8000] [--seconds 4] [--json]

This process publishes 600-byte samples on four keys (a period's joint state, drive command,
reference and tool state) at --rate samples/s, as the streams do (best effort, dropped on
congestion, express), over loopback TCP, and times each put. A subscriber process of its own
(this file, --subscribe) receives them in one of three ways, one run each, and reports its CPU
time (user and system, every thread's) per sample, beside the same process idle for as long:

- zenoh only: a ring channel of one sample that nobody drains (Zenoh receives and routes each
  sample; no Python runs for it);
- python callback: each sample handed to a Python callback that copies its key, payload and
  receive time (what the recorder's subscriber does);
- fifo drained: a FIFO channel drained by a Python thread every 5 ms (the viewer's way).

The put's time is that of the sending thread (median and p99).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import threading
import time
from typing import Any

import zenoh
from stats import latency_summary, latency_text, print_json, print_table

from velkin.stack.launch import free_loopback_port
from velkin.transport.streams import has_subscriber

KEYS = ("bench/state", "bench/drive", "bench/reference", "bench/tool")
PAYLOAD = b"x" * 600
MODES = ("idle", "zenoh only", "python callback", "fifo drained")


def config(endpoint: str, *, listen: bool) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("listen/endpoints" if listen else "connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def subscribe(endpoint: str, mode: str) -> None:
    """The subscriber process: receive in `mode` until a line comes on stdin, then print the
    samples seen and the CPU seconds spent since it said ready."""
    session = zenoh.open(config(endpoint, listen=False))
    seen, kept = [0], list[Any]()
    if mode == "zenoh only":
        kept.append(session.declare_subscriber("bench/**", zenoh.handlers.RingChannel(1)))
    elif mode == "python callback":

        def on_sample(sample: zenoh.Sample) -> None:
            kept.append((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))
            seen[0] += 1
            if len(kept) > 1000:
                del kept[1:]

        kept.append(session.declare_subscriber("bench/**", on_sample))
    elif mode == "fifo drained":
        fifo = session.declare_subscriber("bench/**", zenoh.handlers.FifoChannel(1_000_000))

        def drain() -> None:
            while True:
                time.sleep(0.005)
                while (sample := fifo.try_recv()) is not None:
                    _ = (str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())
                    seen[0] += 1

        threading.Thread(target=drain, daemon=True).start()
    usage = resource.getrusage(resource.RUSAGE_SELF)
    start = usage.ru_utime + usage.ru_stime
    print("ready", flush=True)
    sys.stdin.readline()
    usage = resource.getrusage(resource.RUSAGE_SELF)
    print(json.dumps({"seen": seen[0], "cpu_s": usage.ru_utime + usage.ru_stime - start}))
    sys.stdout.flush()
    os._exit(0)  # a session's threads can hold the interpreter's exit: nothing is left to save


def run(rate: float, seconds: float) -> dict[str, Any]:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    session = zenoh.open(config(endpoint, listen=True))
    publishers = [
        session.declare_publisher(
            key,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.DROP,
            reliability=zenoh.Reliability.BEST_EFFORT,
            express=True,
        )
        for key in KEYS
    ]
    result: dict[str, Any] = {"rate": rate, "seconds": seconds, "subscriber": {}}
    puts: list[float] = []
    for mode in MODES:
        child = subprocess.Popen(
            [sys.executable, __file__, "--subscribe", mode, "--endpoint", endpoint],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert child.stdout is not None
            assert child.stdin is not None
            child.stdout.readline()
            deadline = time.monotonic() + 10.0  # its declaration reaches this session
            while mode != "idle" and not all(map(has_subscriber, publishers)):
                if time.monotonic() > deadline:
                    raise RuntimeError(f"the {mode} subscriber never matched")
                time.sleep(0.01)
            sent, started = 0, time.perf_counter()
            while (now := time.perf_counter()) - started < seconds:
                if mode != "idle" and now >= started + sent / rate:
                    for publisher in publishers:
                        began = time.perf_counter()
                        publisher.put(PAYLOAD)
                        puts.append(time.perf_counter() - began)
                    sent += len(publishers)
            time.sleep(0.3)
            child.stdin.write("\n")
            child.stdin.flush()
            report = json.loads(child.stdout.readline())
        finally:
            child.kill()
            child.wait()
        result["subscriber"][mode] = {"sent": sent, **report}
    idle = result["subscriber"]["idle"]["cpu_s"]
    for mode in MODES[1:]:
        figures = result["subscriber"][mode]
        figures["cpu_us_per_sample"] = (figures["cpu_s"] - idle) / max(figures["sent"], 1) * 1e6
    result["put"] = latency_summary(puts)
    return result


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rate", type=float, default=8000.0, help="samples/s (default: 8000)")
    parser.add_argument("--seconds", type=float, default=4.0, help="per way of receiving")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--subscribe", choices=MODES, help=argparse.SUPPRESS)
    parser.add_argument("--endpoint", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.subscribe:
        subscribe(args.endpoint, args.subscribe)
        return 0
    result = run(args.rate, args.seconds)
    if args.json:
        print_json(result)
        return 0
    rows = [("put, the sending thread", latency_text(result["put"], digits=1))]
    for mode in MODES[1:]:
        figures = result["subscriber"][mode]
        rows.append(
            (
                f"subscriber CPU, {mode}",
                f"{figures['cpu_us_per_sample']:.1f} us a sample beside idle "
                f"({figures['seen'] or '-'} of {figures['sent']} handed to Python)",
            )
        )
    print_table(f"Zenoh's cost per sample, {result['rate']:.0f} samples/s over loopback", rows)
    os._exit(0)  # as the subscriber: the session's threads can hold the exit


if __name__ == "__main__":
    raise SystemExit(main())
