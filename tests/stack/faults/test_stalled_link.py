"""A stream's put never waits long for a stalled reader: when a subscriber stops reading (a frozen
recorder, viewer or Foxglove server) and its link's transmit queue fills, Zenoh makes a dropping
put wait for room before it drops, 1 ms by default. On the control loop's thread that is a period
lost at 1 kHz, each time a link congests. velkin's sessions wait velkin.transport.session's
DROP_WAIT_US (50 us). Real sessions over loopback, the reader a process of its own, stopped
(SIGSTOP) and let go on in turn."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
import zenoh

from velkin.stack.launch import free_loopback_port
from velkin.transport.session import DROP_WAIT_US, ZenohOptions
from velkin.transport.streams import declare_stream_publisher, wait_for_subscribers

#: How often the reader stops; each time its link fills (the socket's buffer, then Zenoh's queue)
#: and puts meet the full queue.
EPISODES = 5
PUTS = 20_000  # of 400 bytes an episode: 8 MB, past the loopback socket's buffer
ZENOH_DEFAULT_WAIT_US = 1000


def slowest_puts(wait_us: int | None) -> list[float]:
    """Each episode's slowest put (us) to a reader stopped EPISODES times, with wait_before_drop
    at wait_us (None: velkin's config as it is)."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    reader_code = (
        "import sys\n"
        "from velkin.transport.session import ZenohOptions, open_session\n"
        f"with open_session(ZenohOptions(namespace='stall', connect=({endpoint!r},))) as s:\n"
        "    s.declare_subscriber('stall/x', lambda sample: None)\n"
        "    print('ready', flush=True)\n"
        "    sys.stdin.read()\n"
    )
    config = ZenohOptions(namespace="stall", listen=(endpoint,)).config()
    if wait_us is not None:
        key = "transport/link/tx/queue/congestion_control/drop/wait_before_drop"
        config.insert_json5(key, str(wait_us))
    slowest: list[float] = []
    with zenoh.open(config) as session:
        reader = subprocess.Popen(
            [sys.executable, "-c", reader_code],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert reader.stdout is not None
            assert reader.stdout.readline().strip() == "ready"
            publisher = declare_stream_publisher(session, "stall/x")
            assert wait_for_subscribers([publisher], 10.0) == 1
            for _ in range(EPISODES):
                reader.send_signal(signal.SIGSTOP)
                times = []
                for _ in range(PUTS):
                    started = time.perf_counter()
                    publisher.put(b"x" * 400)
                    times.append(time.perf_counter() - started)
                slowest.append(max(times) * 1e6)
                reader.send_signal(signal.SIGCONT)
                time.sleep(0.5)  # the reader drains its link: the next stop fills it anew
        finally:
            reader.send_signal(signal.SIGCONT)
            reader.kill()
            reader.wait()
    return slowest


@pytest.mark.serial  # times in wall time: beside the other worker, puts met its 2-3 ms stalls
def test_a_put_to_a_stalled_readers_full_link_waits_at_most_velkins_drop_wait() -> None:
    assert DROP_WAIT_US <= 100
    ours, theirs = slowest_puts(None), slowest_puts(ZENOH_DEFAULT_WAIT_US)
    print(
        f"\nslowest put of each congestion (us): {[round(t) for t in ours]} with velkin's "
        f"{DROP_WAIT_US} us, {[round(t) for t in theirs]} with Zenoh's default "
        f"{ZENOH_DEFAULT_WAIT_US} us"
    )
    assert min(theirs) >= 0.95 * ZENOH_DEFAULT_WAIT_US, "the default waits 1 ms: the fault"
    # Few puts of an episode wait (with Zenoh's 1 ms, 1-5 of 20,000 took over 0.9 ms in a count
    # of each put), so an episode's slowest put is that wait, or a stall of the machine's own,
    # which any of them may meet: in slow spells 3 episodes of 5 met one of 0.5-2.9 ms (the
    # middle episode's was asked for, and failed). Two of five clear of both: no 1 ms wait.
    assert sorted(ours)[1] < 500.0
