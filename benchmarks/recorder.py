"""The recorder's sustained rate with zero loss, beside a bare subscriber that only counts.

    python benchmarks/recorder.py [--messages 50000] [--rounds 3] [--json]

This process publishes joint-state messages as fast as Zenoh takes them (congestion control
BLOCK, so that the publisher waits rather than drops), to either a bare counting subscriber
(benchmarks/count_subscriber.py) or `velkin record`, in alternating rounds of the same run.
A rate is messages over the seconds from the first to the last one received; the recorder's
rounds count only when its file holds every message, seq 0..N-1 without a gap.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import msgspec
import zenoh
from stats import print_json, print_table

from velkin.recording.mcap_io import load_run
from velkin.schemas.base import encode
from velkin.schemas.sim import JOINT_STATES, JointState
from velkin.schemas.trace import RECORDER_STATUS, RecorderStatusRequest
from velkin.stack.launch import Stack, free_loopback_port, stop_process
from velkin.transport.rpc import call
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import declare_stream_publisher, wait_for_services


def publish(session: zenoh.Session, namespace: str, messages: int) -> float:
    """Publish `messages` joint states as fast as Zenoh takes them; the seconds it took.

    The payloads are made beforehand, so that this process is not what limits the rate."""
    publisher = declare_stream_publisher(session, JOINT_STATES.key_in(namespace), block=True)
    template = JointState(
        seq=0,
        stamp_ns=time.time_ns(),
        sim_time_s=0.0,
        position=[0.1, 1.2, 1.0],
        velocity=[0.01, -0.02, 0.0],
        effort=[1.0, 0.5, 9.81],
    )
    payloads = [
        encode(msgspec.structs.replace(template, seq=seq, sim_time_s=seq * 0.001))
        for seq in range(messages)
    ]
    started = time.monotonic()
    for payload in payloads:
        publisher.put(payload)
    return time.monotonic() - started


offered: list[float] = []  # what the publisher managed, round by round


def counter_round(session: zenoh.Session, options: ZenohOptions, messages: int) -> float:
    script = str(Path(__file__).with_name("count_subscriber.py"))
    key = JOINT_STATES.key_in(options.namespace)
    counter = subprocess.Popen(
        [sys.executable, script, "--key", key, "--expect", str(messages), *options.to_flags()],
        stdout=subprocess.PIPE,
    )
    try:
        wait_for_services(session, options.namespace, ["counter"], timeout_s=30)
        time.sleep(0.3)  # the subscription reaches this session
        offered.append(messages / publish(session, options.namespace, messages))
        result = json.loads(counter.communicate(timeout=180)[0])
    finally:
        stop_process(counter)
    if result["count"] != messages:
        raise RuntimeError(f"the bare subscriber counted {result['count']} of {messages}")
    return messages / float(result["seconds"])


def recorder_round(
    stack: Stack, session: zenoh.Session, options: ZenohOptions, messages: int, path: Path
) -> float:
    recorder = stack.start(f"recorder-{path.stem}", "record", "--output", str(path), "--nice", "0")
    wait_for_services(session, options.namespace, ["recorder"], timeout_s=30)
    time.sleep(0.3)
    offered.append(messages / publish(session, options.namespace, messages))
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        status = call(session, options.namespace, RECORDER_STATUS, RecorderStatusRequest())
        if status.channels.get(f"/{JOINT_STATES.key_in(options.namespace)}", 0) >= messages:
            break
        time.sleep(0.02)
    stop_process(recorder.process)
    stack.children.remove(recorder)
    run = load_run(path, namespace=options.namespace)
    if [s.seq for s in run.states] != list(range(messages)):
        raise RuntimeError(f"the recorder's file holds {len(run.states)} of {messages}, or gaps")
    # timed by the file's own log times, first to last (they are receive times to within the
    # recorder's 5 ms batches)
    return messages / _log_span_s(path, options.namespace)


def _log_span_s(path: Path, namespace: str) -> float:
    from mcap.reader import make_reader

    with path.open("rb") as stream:
        times = [
            m.log_time
            for _, _, m in make_reader(stream).iter_messages(
                topics=[f"/{JOINT_STATES.key_in(namespace)}"]
            )
        ]
    return (max(times) - min(times)) * 1e-9


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--messages", type=int, default=50_000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="bench", connect=(endpoint,))
    counter_rates, recorder_rates = [], []
    with (
        tempfile.TemporaryDirectory() as work,
        Stack(options, log_dir=Path(work) / "logs") as stack,
    ):
        stack.start_router(endpoint)
        with open_session(options) as session:
            for i in range(args.rounds):
                counter_rates.append(counter_round(session, options, args.messages))
                recorder_rates.append(
                    recorder_round(
                        stack, session, options, args.messages, Path(work) / f"r{i}.mcap"
                    )
                )
    result: dict[str, Any] = {
        "messages_per_round": args.messages,
        "bare_subscriber_per_s": counter_rates,
        "recorder_per_s": recorder_rates,
        "ratio_median": statistics.median(recorder_rates) / statistics.median(counter_rates),
        "publisher_per_s": offered,
    }
    if args.json:
        print_json(result)
        return 0
    print_table(
        f"Sustained rate, {args.messages} joint states a round, {args.rounds} rounds each, "
        "zero loss",
        [
            (
                "bare subscriber that counts",
                f"median {statistics.median(counter_rates):,.0f} msg/s",
            ),
            (
                "velkin record (file checked)",
                f"median {statistics.median(recorder_rates):,.0f} msg/s",
            ),
            ("ratio recorder / bare", f"{result['ratio_median']:.2f}"),
            (
                "the publisher managed",
                f"median {statistics.median(offered):,.0f} msg/s "
                "(a rate both keep up with is limited by it)",
            ),
        ],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
