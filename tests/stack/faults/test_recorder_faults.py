"""The recorder frozen (SIGSTOP), outrun by a burst, on a full disk: it loses nothing silently,
keeps its memory bounded, never disturbs the loop; each test prints its numbers (run with -s)."""

from __future__ import annotations

import contextlib
import io
import itertools
import signal
import subprocess
import time
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader
from small_disk import small_disk
from stacks import recorder_status, start_observed_stack, stop_first

from velkin.recording.mcap_io import DROPPED_METADATA, GAPS_METADATA, recover, topic_for_key
from velkin.recording.progress import report_loss
from velkin.recording.sink import McapSink, SampleQueue
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.base import alive_pattern
from velkin.schemas.trace import RecorderStatus
from velkin.stack.launch import Child, Stack, free_loopback_port
from velkin.transport.rpc import NoReply, call
from velkin.transport.session import ZenohOptions, open_session
from velkin.transport.streams import (
    declare_stream_publisher,
    wait_for_services,
    wait_for_subscribers,
)

STREAMS = ("/rrbot/sim/joint_states", "/rrbot/sim/drive", "/rrbot/controller/reference")
#: Past Zenoh's default lease (10 s), with room: a recorder that announced it lost its links
#: under the freeze and then never got the simulator's joint states again (2 runs in 3); the
#: recorder's own 60 s lease keeps them. (20 s before: 8 s of the suite's serial phase.)
FREEZE_S = 12.0
#: Enough traffic to overflow the sockets of a frozen reader (~5.6 MB a link here; 16,000 periods
#: are ~10 MB on the controller's link).
FREEZE_PERIODS = 16_000
FREEZE_MAX_S = 30.0


def child(stack: Stack, name: str) -> Child:
    return next(c for c in stack.children if c.name == name)


def periods(session: zenoh.Session, ns: str) -> int:
    return call(session, ns, sim.STATUS, sim.SimStatusRequest()).periods


def move(session: zenoh.Session, ns: str) -> None:
    """Joint 1 turning slowly, so that every stream carries a moving arm."""
    command = control.JointVelocityCommand(vq1=0.05, vq2=-0.02, vq3=0.0)
    call(session, ns, control.JOINT_VELOCITY, command)


def seq_jumps(seqs: list[int]) -> int:
    """Messages missing from a stream in file order: seq jumps over last + 1; a lower seq is a
    restart. The rule the recorder counts by, computed here from the file on its own."""
    return sum(b - a - 1 for a, b in itertools.pairwise(seqs) if b > a + 1)


Seen = dict[str, list[tuple[int, int, int]]]  # per topic: seq, log_time, publish_time


def file_streams(path: Path) -> tuple[Seen, dict[str, dict[str, str]]]:
    """Per stream topic, (seq, log_time, publish_time) in file order; and the metadata."""
    found: Seen = {t: [] for t in STREAMS}
    with path.open("rb") as stream:
        reader = make_reader(stream)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic in found:
                found[channel.topic].append(
                    (message.sequence, message.log_time, message.publish_time)
                )
    return found, metadata


def test_the_queue_is_bounded_in_bytes_and_counts_what_it_drops() -> None:
    samples = SampleQueue(limit_bytes=10_000)
    for seq in range(100):
        samples.put("ns/sim/joint_states", b"x" * 300, seq)
    assert samples.queued_bytes <= 10_000
    kept, size = samples.take()
    assert len(kept) + samples.dropped["/ns/sim/joint_states"] == 100
    assert 0 < len(kept) < 100
    assert [e[2] for e in kept] == list(range(len(kept))), "the first ones, in order"
    samples.put("ns/sim/joint_states", b"x" * 300, 100)
    assert samples.dropped["/ns/sim/joint_states"] == 100 - len(kept) + 1, (
        "what the writer took counts until it is written"
    )
    samples.release(size)
    samples.put("ns/sim/joint_states", b"x" * 300, 101)
    assert samples.take()[0] == [("ns/sim/joint_states", b"x" * 300, 101)]


def test_the_sink_counts_seq_gaps_per_stream_and_writes_them_at_the_end() -> None:
    out = io.BytesIO()
    sink = McapSink(out, "ns")
    state = b'{"seq": %d, "stamp_ns": 1}'
    for seq in (0, 1, 2, 5, 6, 0, 1, 4):  # 3 and 4 missing; back to 0: a restart; 2, 3 missing
        sink._write_sample("ns/sim/joint_states", state % seq, 10 + seq)
    for seq in (0, 7):  # a trace's seq counts its service's calls on every key: not a gap
        sink._write_sample("ns/trace/sim/status", state % seq, 20 + seq)
    sink.start()
    sink.close()
    assert sink.gaps.missing == {"/ns/sim/joint_states": 4}
    metadata = {
        m.name: dict(m.metadata) for m in make_reader(io.BytesIO(out.getvalue())).iter_metadata()
    }
    assert metadata[GAPS_METADATA] == {"total": "4", "/ns/sim/joint_states": "4"}
    assert metadata[DROPPED_METADATA] == {"total": "0"}


def test_a_loss_is_said_while_it_happens_once_per_report(caplog: pytest.LogCaptureFixture) -> None:
    sink = McapSink(io.BytesIO(), "ns")
    assert report_loss(sink, 0, 5.0) == 0
    assert not caplog.records, "nothing lost, nothing said"
    state = b'{"seq": %d, "stamp_ns": 1}'
    for seq in (0, 4):
        sink._write_sample("ns/sim/joint_states", state % seq, 10 + seq)
    sink.queue.limit_bytes = 0
    sink.queue.put("ns/sim/drive", b"{}", 20)
    assert report_loss(sink, 0, 5.0) == 4
    assert "4 messages lost in the last 5 s" in caplog.text
    assert "'/ns/sim/joint_states': 3" in caplog.text
    assert "'/ns/sim/drive': 1" in caplog.text
    caplog.clear()
    assert report_loss(sink, 4, 5.0) == 4
    assert not caplog.records, "said once: the next report has nothing new"


def freeze(process: subprocess.Popen[bytes], session: zenoh.Session, ns: str) -> tuple[int, float]:
    """SIGSTOP a process we started for FREEZE_S, and on until the loop has run FREEZE_PERIODS
    (at most FREEZE_MAX_S); SIGCONT it whatever happens. The periods run and the seconds."""
    before, started = periods(session, ns), time.monotonic()
    process.send_signal(signal.SIGSTOP)
    try:
        while True:
            time.sleep(0.2)
            ran, frozen_s = periods(session, ns) - before, time.monotonic() - started
            if frozen_s >= FREEZE_MAX_S or (frozen_s >= FREEZE_S and ran >= FREEZE_PERIODS):
                return ran, frozen_s
    finally:
        process.send_signal(signal.SIGCONT)


@pytest.mark.slow
# A 20 s freeze in wall time. Beside the other worker's load, one run in five two at a time the
# thawed recorder never got the simulator's or the controller's streams again (its own traces
# still came; the simulator ran on 47 s): alone it has not. Known, not fixed (issue 27's note).
@pytest.mark.serial
def test_a_frozen_recorder_catches_up_on_every_channel_and_counts_its_gaps(
    tmp_path: Path,
) -> None:
    path = tmp_path / "frozen.mcap"
    stack, up = start_observed_stack(tmp_path, record=path)
    ns = up.namespace
    with stack, open_session(up.options) as session:
        move(session, ns)
        time.sleep(1.0)
        during, frozen_s = freeze(child(stack, "recorder").process, session, ns)
        resumed_ns = time.time_ns()
        time.sleep(2.0)
        stand(session, ns)
        drained(session, ns)
        # The last states before the stand may be lost on a link still congested by the
        # backlog (streams drop rather than queue: velkin.transport.streams): the loop then
        # runs a few periods more on the drained link, and the last of those is the live state.
        run_on(session, ns, 0.02)
        last_seq = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest()).seq
        status = caught_up(session, ns, last_seq)
        sim_status = call(session, ns, sim.STATUS, sim.SimStatusRequest())
        codes = stop_first(stack, ["recorder"])
    streams, metadata = file_streams(path)
    recorded_gaps = {t: int(n) for t, n in metadata[GAPS_METADATA].items() if t != "total"}
    in_file = {t: seq_jumps([s for s, _, _ in streams[t]]) for t in STREAMS}
    fresh = {t: sum(1 for _, _, sent in streams[t] if sent > resumed_ns) for t in STREAMS}
    print(
        f"\nfrozen {frozen_s:.1f} s: the simulation ran {during} periods meanwhile "
        f"({during / frozen_s:.0f}/s); after SIGCONT, messages sent and recorded per stream "
        f"{fresh}; missing by seq: status {status.gaps} (total {status.gaps_total}), file "
        f"metadata {metadata[GAPS_METADATA]}, dropped by the queue {status.dropped_total}; "
        f"last joint state {last_seq}, last recorded {streams[STREAMS[0]][-1][0]}"
    )
    assert codes == {"recorder": 0}
    assert during > 100 * frozen_s, "the loop ran on while the recorder was frozen"
    # lockstep stood for it (--recorder-wait-s, 2 s), then gave it up until it wrote again
    assert sim_status.recorder_timeouts >= 1
    assert sim_status.recorder_waits >= 1
    assert all(n > 100 for n in fresh.values()), "every stream recorded again after the resume"
    assert streams[STREAMS[0]][-1][0] >= last_seq - 50, "caught up to the live state"
    assert status.gaps_total > 0, "the freeze lost messages, and the recorder says how many"
    assert status.gaps_total <= int(metadata[GAPS_METADATA]["total"])
    for topic in STREAMS:
        assert recorded_gaps[topic] == in_file[topic], f"{topic}: as the file's seqs show"
    assert int(metadata[GAPS_METADATA]["total"]) == sum(recorded_gaps.values())


def stand(session: zenoh.Session, ns: str) -> None:
    """The lockstep simulation stands where it is (sim/run to now), so that the streams pause.
    Racing on, the simulator and controller took both cores; the recorder (nice 10) then
    drained its link's backlog slower than new samples came, and a status query, queued behind
    them, went unanswered for 240 s in one full run (and 120 s in another)."""
    now_s = call(session, ns, sim.STATUS, sim.SimStatusRequest()).sim_time_s
    call(session, ns, sim.RUN, sim.RunRequest(until_s=now_s))


def run_on(session: zenoh.Session, ns: str, seconds: float) -> None:
    """Let the standing lockstep simulation run `seconds` more, and wait until it stands again."""
    until_s = call(session, ns, sim.STATUS, sim.SimStatusRequest()).sim_time_s + seconds
    call(session, ns, sim.RUN, sim.RunRequest(until_s=until_s))
    deadline = time.monotonic() + 60.0
    while call(session, ns, sim.STATUS, sim.SimStatusRequest()).sim_time_s < until_s - 1e-9:
        assert time.monotonic() < deadline, "the simulation did not run on to its bound"
        time.sleep(0.05)


def drained(session: zenoh.Session, ns: str, *, timeout_s: float = 120.0) -> None:
    """Wait until the recorder has written all it had waiting: its last joint state still for
    0.5 s (the simulation stands; the controller's watchdog goes on sending its last command)
    and nothing queued. Its status can go unanswered meanwhile (queued behind the backlog on its
    link): asked again until the deadline."""
    topic, deadline, before = topic_for_key(sim.JOINT_STATES.key_in(ns)), time.monotonic(), -1
    deadline += timeout_s
    while True:
        with contextlib.suppress(NoReply):
            status = recorder_status(session, ns, timeout_s=10.0)
            latest = status.latest_seq.get(topic, -1)
            if latest == before and status.queued_bytes == 0:
                return
            before = latest
        assert time.monotonic() < deadline, "the recorder never drained its backlog"
        time.sleep(0.5)


def caught_up(
    session: zenoh.Session, ns: str, seq: int, *, timeout_s: float = 120.0
) -> RecorderStatus:
    """The recorder's status once it has written the joint state `seq` (it drains what the
    freeze left waiting at its own pace, which a loaded machine slows). While it drains, a
    status query can go unanswered for 10 s and more (it waits behind the backlog on the
    recorder's link): asked again until the deadline, and counted."""
    topic, deadline = topic_for_key(sim.JOINT_STATES.key_in(ns)), time.monotonic() + timeout_s
    unanswered = 0
    while True:
        try:
            status = recorder_status(session, ns, timeout_s=10.0)
        except NoReply:
            unanswered += 1
            assert time.monotonic() < deadline, "the recorder never answered again"
            continue
        if status.latest_seq.get(topic, -1) >= seq:
            print(f"\nstatus queries unanswered while it caught up: {unanswered}")
            return status
        assert time.monotonic() < deadline, f"the recorder never caught up: {status}"
        time.sleep(0.2)


def recorder_alive(session: zenoh.Session, ns: str) -> bool:
    replies = session.liveliness().get(alive_pattern(ns, "recorder"), timeout=1.0)
    return any(r.ok is not None for r in replies)


def publish_burst(session: zenoh.Session, key: str, count: int) -> None:
    """`count` messages with seq 0.., as fast as Zenoh takes them, none dropped on the way."""
    publisher = declare_stream_publisher(session, key, block=True)
    assert wait_for_subscribers([publisher], timeout_s=10) == 1
    for seq in range(count):
        publisher.put(b'{"seq": %d, "pad": "%s"}' % (seq, b"x" * 1000))


def wait_accounted_for(
    session: zenoh.Session, ns: str, topic: str, sent: int, *, timeout_s: float = 30.0
) -> RecorderStatus:
    """The recorder's status once it has written or dropped all `sent` messages on `topic`."""
    deadline = time.monotonic() + timeout_s
    while True:
        status = recorder_status(session, ns)
        if status.channels.get(topic, 0) + status.dropped.get(topic, 0) >= sent:
            return status
        assert time.monotonic() < deadline, f"not all accounted for: {status}"
        time.sleep(0.1)


def test_a_burst_beyond_the_queue_limit_is_dropped_and_counted_exactly(tmp_path: Path) -> None:
    """A burst far faster than the writer takes it, into a queue of 5 KiB: the recorder keeps
    what fits and counts the rest. The sender blocks rather than drops, so every seq missing from
    the file is one the recorder says it dropped."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    options = ZenohOptions(namespace="burst", connect=(endpoint,))
    path, key, topic = tmp_path / "burst.mcap", "burst/test/burst", "/burst/test/burst"
    sent = 50_000
    with Stack(options, log_dir=tmp_path / "logs") as stack:
        stack.start_router(endpoint)
        stack.start("recorder", "record", "--output", str(path), "--queue-limit-mb", "0.005")
        with open_session(options) as session:
            wait_for_services(session, "burst", ["recorder"], timeout_s=30)
            publish_burst(session, key, sent)
            status = wait_accounted_for(session, "burst", topic, sent)
        codes = stop_first(stack, ["recorder"])
    with path.open("rb") as stream:
        reader = make_reader(stream)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        seqs = [
            m.sequence for _, _, m in reader.iter_messages(topics=[topic], log_time_order=False)
        ]
    dropped = status.dropped[topic]
    print(
        f"\n{sent} sent at once: {len(seqs)} written, {dropped} dropped by the recorder "
        f"(queue limit {status.queue_limit_bytes} bytes, {status.queued_bytes} queued); the "
        f"file's seqs miss {seq_jumps(seqs)}; metadata gaps {metadata[GAPS_METADATA]}, dropped "
        f"{metadata[DROPPED_METADATA]}"
    )
    assert codes == {"recorder": 0}
    assert status.queue_limit_bytes == int(0.005 * 2**20)
    assert status.queued_bytes <= status.queue_limit_bytes
    assert dropped > 0, "the queue overflowed"
    assert len(seqs) + dropped == sent, "every sample written or counted as dropped"
    assert seq_jumps(seqs) + (sent - 1 - seqs[-1]) == dropped, "the gaps are the drops"
    assert metadata[DROPPED_METADATA][topic] == str(dropped)
    assert metadata[GAPS_METADATA][topic] == str(seq_jumps(seqs))


@pytest.mark.root
def test_a_full_disk_stops_the_recorder_loudly_and_the_loop_runs_on(tmp_path: Path) -> None:
    with small_disk(tmp_path / "disk", 256 * 1024) as disk:
        path = disk / "run.mcap"
        stack, up = start_observed_stack(tmp_path, record=path)
        ns = up.namespace
        with stack, open_session(up.options) as session:
            recorder = child(stack, "recorder")
            move(session, ns)
            errors = []
            deadline = time.monotonic() + 60
            while recorder.process.poll() is None and time.monotonic() < deadline:
                with contextlib.suppress(NoReply):
                    errors.append(recorder_status(session, ns, timeout_s=1.0).error)
                time.sleep(0.1)
            code = recorder.process.wait(timeout=10)  # raises if it still runs
            stack.children.remove(recorder)
            alive = recorder_alive(session, ns)
            first = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
            time.sleep(1.0)
            last = call(session, ns, sim.LATEST_STATE, sim.LatestStateRequest())
            controller = call(session, ns, control.STATUS, control.StatusRequest())
        size = path.stat().st_size
        fixed = tmp_path / "fixed.mcap"
        recovered = recover(path, fixed)
    log_text = (tmp_path / "logs" / "recorder.log").read_text()
    error = next((e for e in errors if e), None)
    speed = (last.position[0] - first.position[0]) / (last.sim_time_s - first.sim_time_s)
    print(
        f"\nthe disk filled at {size} bytes; exit {code}; status said {error!r}; "
        f"{recovered} messages recovered; then joint 1 turned at {speed:.4f} rad/s "
        f"(state {first.seq} to {last.seq})"
    )
    assert code == 1
    assert "No space left on device" in log_text
    assert "Errno 28" in log_text
    assert str(path) in log_text
    assert error is not None, "status said why"
    assert "No space left on device" in error
    assert not alive, "the liveliness token is gone"
    assert last.seq - first.seq > 100, "the simulation runs on"
    assert abs(speed - 0.05) < 0.005, "and the arm moves as commanded"
    assert controller.state_fresh
    assert recovered > 0
