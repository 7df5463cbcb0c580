"""One message never stops control, strangers are counted and ignored, nothing unsafe is accepted.

Each test attacks a real lockstep stack (router, simulator, kinematics, controller and a recorder,
each a subprocess) over real Zenoh, the way an adversarial tester did, and asserts what the arm
and the processes did about it.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import msgspec
import pytest
import zenoh
from stacks import session_of, start_observed_stack

from velkin.controller.counters import LoopCounters
from velkin.controller.loop import ControlLoop
from velkin.controller.pid import PidCore
from velkin.controller.profiles import ControllerConfig, velkin_profile
from velkin.process import EXIT_THREAD_DIED
from velkin.recording.mcap_io import RECORDER_METADATA, start_writer, topic_for_key
from velkin.robot.kinematics import default_kinematics
from velkin.robot.rigid_body import RigidBody
from velkin.schemas import controller as control
from velkin.schemas import kinematics, sim
from velkin.schemas.base import encode
from velkin.schemas.trace import RECORDER_STATUS, RecorderStatusRequest
from velkin.stack.launch import Stack, velkin_command
from velkin.stack.up import UpConfig
from velkin.transport.rpc import call
from velkin.transport.session import open_session
from velkin.transport.streams import wait_for_services

START = [0.0, 1.5707963267948966, 1.0]


def nested(depth: int) -> bytes:
    """A small JSON object whose one unknown field nests `depth` arrays deep."""
    return b'{"zz":' + b"[" * depth + b"]" * depth + b"}"


#: Bytes that once killed threads, and other garbage; depths far beyond 1,000.
POISON = [nested(1_000), nested(10_000), nested(200_000), b"[" * 300_000, b"\xff\xfe", b"[]"]


@pytest.fixture(scope="module")
def attacked(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Stack, UpConfig]]:
    """A lockstep stack with a recorder, shared by this module's tests."""
    tmp = tmp_path_factory.mktemp("hardening")
    stack, up = start_observed_stack(tmp, record=tmp / "run.mcap")
    with stack:
        yield stack, up


@pytest.fixture
def session(attacked: tuple[Stack, UpConfig]) -> Iterator[zenoh.Session]:
    """A client session of the stack's, which is also the attacker's."""
    _, up = attacked
    with open_session(up.options) as opened:
        wait_for_services(opened, up.namespace, ["sim", "controller", "recorder"], timeout_s=30)
        yield opened


def moving_at(session: zenoh.Session, up: UpConfig, vq1_rad_s: float) -> None:
    """Reset to the start, command joint 1 to turn at vq1, and return once it does."""
    ns = up.namespace
    call(session, ns, control.STOP, control.StopRequest())
    call(session, ns, sim.RESET, sim.ResetRequest(q=START, qdot=[0.0] * 3))
    command = control.JointVelocityCommand(vq1=vq1_rad_s, vq2=0.0, vq3=0.0)
    call(session, ns, control.JOINT_VELOCITY, command)
    following(session, up, vq1_rad_s)


def following(
    session: zenoh.Session, up: UpConfig, vq1_rad_s: float, *, sim_s: float = 0.5
) -> None:
    """Let `sim_s` of simulation time pass, then assert joint 1 turns at vq1. The simulator's
    own latest state is asked for (a stream subscriber would also see the attacker's states)."""
    latest = call(session, up.namespace, sim.LATEST_STATE, sim.LatestStateRequest())
    until, deadline = latest.sim_time_s + sim_s, time.monotonic() + 60
    while latest.sim_time_s < until:
        assert time.monotonic() < deadline, "the simulation goes on"
        time.sleep(0.05)
        latest = call(session, up.namespace, sim.LATEST_STATE, sim.LatestStateRequest())
    # 3e-3, not 1e-3: after a reset in lockstep joint 1's speed is off by up to ~1e-3 rad/s now
    # and then (8e-4 in 2 of 24 runs of the same sequence, on the code before any-arm work too);
    # a known transient of its own, not what these tests are about (that control goes on)
    assert latest.velocity[0] == pytest.approx(vq1_rad_s, abs=3e-3)


def all_running(stack: Stack) -> list[str]:
    return [c.name for c in stack.children if not c.running()]


def test_deeply_nested_json_anywhere_stops_no_process_and_no_thread(
    attacked: tuple[Stack, UpConfig], session: zenoh.Session
) -> None:
    stack, up = attacked
    ns = up.namespace
    moving_at(session, up, 0.3)
    recorded_before = call(session, ns, RECORDER_STATUS, RecorderStatusRequest()).messages
    simulator, controller = session_of(session, ns, "sim"), session_of(session, ns, "controller")
    for key, source in [
        (sim.JOINT_STATES.key_in(ns), simulator),  # past the source check: the decoder is hit
        (sim.EFFORT.key_in(ns), controller),
        (sim.DRIVE.key_in(ns), controller),
        (control.REFERENCE.key_in(ns), controller),
        (f"{ns}/anything/else", None),
    ]:
        for payload in POISON:
            session.put(key, payload, attachment=None if source is None else source.encode())
            time.sleep(0.05)  # alone in the controller's queue: decoded, not skipped
    for endpoint in (*sim.ENDPOINTS, *control.ENDPOINTS, *kinematics.ENDPOINTS):
        for payload in POISON:
            for reply in session.get(endpoint.key_in(ns), payload=payload, timeout=5.0):
                assert reply.err is not None, f"{endpoint.key} refuses {payload[:12]!r}..."
    following(session, up, 0.3)
    assert all_running(stack) == [], "every process still runs"
    status = call(session, ns, control.STATUS, control.StatusRequest())
    assert status.loop.states_rejected >= 1
    assert status.loop.states_rejected + status.loop.states_skipped >= len(POISON)
    assert status.state_fresh is True
    assert call(session, ns, sim.STATUS, sim.SimStatusRequest()).efforts_rejected >= 2 * len(POISON)
    recorder = call(session, ns, RECORDER_STATUS, RecorderStatusRequest())
    assert recorder.messages > recorded_before, "the recorder's writer lives"
    deadline = time.monotonic() + 30  # and writes on
    while call(session, ns, RECORDER_STATUS, RecorderStatusRequest()).messages <= recorder.messages:
        assert time.monotonic() < deadline, "the recorder's writer lives on"
        time.sleep(0.05)


def test_a_forged_joint_state_with_a_wild_seq_silences_nothing(
    attacked: tuple[Stack, UpConfig], session: zenoh.Session
) -> None:
    _, up = attacked
    ns = up.namespace
    moving_at(session, up, -0.2)
    rejected = call(session, ns, control.STATUS, control.StatusRequest()).loop.states_rejected
    huge = 2**62
    forged = sim.JointState(
        seq=huge, stamp_ns=huge, sim_time_s=1e6, position=[3.0, 0.1, 2.0], velocity=[0.0] * 3,
        effort=[0.0] * 3,
    )  # fmt: skip
    session.put(sim.JOINT_STATES.key_in(ns), encode(forged))  # a stranger's: no session id
    simulator = session_of(session, ns, "sim").encode()
    session.put(sim.JOINT_STATES.key_in(ns), encode(forged), attachment=simulator)  # spoofed
    time.sleep(0.2)  # both have reached the controller; the spoofed one restarted its loop
    following(session, up, -0.2, sim_s=1.0)
    after = call(session, ns, control.STATUS, control.StatusRequest())
    assert after.loop.states_rejected == rejected + 1, "the stranger's state counted, not used"
    assert after.seq is not None
    assert after.seq < huge, "the controller answers the real states again"


def test_an_effort_for_a_future_state_is_refused(
    attacked: tuple[Stack, UpConfig], session: zenoh.Session
) -> None:
    _, up = attacked
    ns = up.namespace
    moving_at(session, up, 0.25)
    before = call(session, ns, sim.STATUS, sim.SimStatusRequest()).efforts_rejected
    controller = session_of(session, ns, "controller").encode()
    wild = sim.EffortCommand(seq=2**62, stamp_ns=0, effort=[100.0, -100.0, 50.0])
    session.put(sim.EFFORT.key_in(ns), encode(wild), attachment=controller)
    following(session, up, 0.25)
    assert call(session, ns, sim.STATUS, sim.SimStatusRequest()).efforts_rejected == before + 1


def test_garbage_on_the_effort_stream_costs_a_counted_line_a_second(
    attacked: tuple[Stack, UpConfig], session: zenoh.Session
) -> None:
    stack, up = attacked
    ns = up.namespace
    log_path = next(c.log_path for c in stack.children if c.name == "sim")
    assert log_path is not None
    lines_before = log_path.read_text().count("ignoring effort and drive commands")
    before = call(session, ns, sim.STATUS, sim.SimStatusRequest()).efforts_rejected
    # Blocking, so that the whole flood arrives: the simulator is the one under test, not the link.
    publisher = session.declare_publisher(
        sim.EFFORT.key_in(ns), congestion_control=zenoh.CongestionControl.BLOCK
    )
    time.sleep(1.1)  # past the log's interval: the first of the flood is logged at once
    started = time.monotonic()
    for i in range(2000):
        publisher.put(f"garbage {i}".encode())
    deadline = time.monotonic() + 30
    while call(session, ns, sim.STATUS, sim.SimStatusRequest()).efforts_rejected < before + 2000:
        assert time.monotonic() < deadline, "every garbage message counted"
        time.sleep(0.1)
    counted_s = time.monotonic() - started  # the simulator logged within this time
    lines = log_path.read_text().count("ignoring effort and drive commands") - lines_before
    assert 1 <= lines <= math.ceil(counted_s) + 1, f"{lines} lines for 2000 messages"


def test_a_second_simulator_or_controller_refuses_to_start(
    attacked: tuple[Stack, UpConfig], session: zenoh.Session
) -> None:
    _, up = attacked
    moving_at(session, up, 0.15)
    for service in ("sim", "controller", "kinematics"):
        second = subprocess.run(
            velkin_command(service, *up.options.to_flags()),
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert second.returncode == 2, second.stderr
        assert f"a {service} already runs under {up.namespace}/" in second.stderr
    following(session, up, 0.15)


def test_a_wildcard_query_commands_nothing(
    attacked: tuple[Stack, UpConfig], session: zenoh.Session
) -> None:
    _, up = attacked
    ns = up.namespace
    moving_at(session, up, 0.2)
    answered = [
        json.loads(reply.ok.payload.to_bytes())
        for reply in session.get(
            f"{ns}/**",
            payload=b"{}",
            timeout=3.0,
            consolidation=zenoh.ConsolidationMode.NONE,
        )
        if reply.ok is not None
    ]
    # Replies come on the query's key: tell them apart by their shape.
    assert any("loop" in r for r in answered), "read-only queryables still answer a scan"
    assert [r for r in answered if "accepted" in r] == [], "no command was taken"
    assert [r for r in answered if "kp" in r] == [], "no gains were touched"
    assert [r for r in answered if set(r) == {"state"}] == [], "no reset happened"
    following(session, up, 0.2)
    status = call(session, ns, control.STATUS, control.StatusRequest())
    assert status.mode == "joint_velocity"


def test_a_message_over_the_size_limit_is_refused_by_the_transport(
    attacked: tuple[Stack, UpConfig], session: zenoh.Session
) -> None:
    stack, up = attacked
    ns = up.namespace
    child = next(c for c in stack.children if c.name == "kinematics")
    rss_before = resident_mb(child.process.pid)
    # about 24 MB of valid JSON, {"q": [[0.1, 0.2, 0.3], ...]}, joined (json.dumps took 3.9 s)
    big = b'{"q": [' + b",".join([b"[0.1, 0.2, 0.3]"] * 1_500_000) + b"]}"
    replies = list(session.get(kinematics.JACOBIAN.key_in(ns), payload=big, timeout=5.0))
    assert [r for r in replies if r.ok is not None] == []
    reply = call(session, ns, kinematics.JACOBIAN, kinematics.JacobianRequest(q=[0.0, 1.5, 1.0]))
    assert len(reply.jacobian) == 6, "the service still answers"
    assert resident_mb(child.process.pid) - rss_before < 50


def test_a_batch_of_jacobians_does_not_hold_up_the_tool(
    attacked: tuple[Stack, UpConfig], session: zenoh.Session
) -> None:
    """Small queries (the controller's, every period) are answered while a 1 MiB batch is being
    computed, not after it: told by the order of the replies, whatever the machine's load."""
    _, up = attacked
    ns = up.namespace
    call(session, ns, control.STOP, control.StopRequest())
    call(session, ns, sim.RESET, sim.ResetRequest(q=[0.0, 1.2, 1.0], qdot=[0.0] * 3))
    command = control.EndEffectorVelocityCommand(vx=-0.02, vy=0.0, vz=0.0)
    call(session, ns, control.END_EFFECTOR_VELOCITY, command)
    batch = msgspec.json.encode({"q": [[0.3, 1.2, 1.0]] * 30_000})  # just under 1 MiB
    small = msgspec.json.encode({"q": [0.3, 1.2, 1.0]})
    answered: list[str] = []

    def ask(payload: bytes, name: str) -> None:
        replies = list(session.get(kinematics.JACOBIAN.key_in(ns), payload=payload, timeout=60))
        assert [r for r in replies if r.ok is not None], f"the {name} query was answered"
        answered.append(name)

    for _ in range(3):
        answered.clear()
        asker = threading.Thread(target=ask, args=(batch, "batch"))
        asker.start()
        time.sleep(0.05)  # the batch has reached the service and is being computed
        ask(small, "small")
        asker.join(timeout=120)
        assert answered == ["small", "batch"], "the small query waited for the batch"
    status = call(session, ns, control.STATUS, control.StatusRequest())
    assert status.mode == "end_effector_velocity"
    assert status.halted_because is None


def resident_mb(pid: int) -> float:
    """A process's resident memory, from /proc."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def run_program(program: str) -> subprocess.CompletedProcess[str]:
    """`python -c program` to its end (a minute at most), its output captured as text."""
    return subprocess.run(
        [sys.executable, "-c", program], capture_output=True, text=True, timeout=60, check=False
    )


def test_a_thread_that_dies_takes_its_process_down_loudly() -> None:
    program = (
        "import threading, time\n"
        "from velkin.process import setup_logging\n"
        "setup_logging('doomed')\n"
        "threading.Thread(target=lambda: 1 / 0, name='worker').start()\n"
        "time.sleep(30)\n"
    )
    died = run_program(program)
    assert died.returncode == EXIT_THREAD_DIED
    assert "thread worker died" in died.stderr
    assert "ZeroDivisionError" in died.stderr


def test_a_flood_of_signals_stops_a_process_and_never_hangs_it() -> None:
    """A handler runs in the main thread between two bytecodes, which may be inside the stop
    event's own wait with its lock held: a handler that set the event itself waited for that
    lock forever (all 20 of 20 such children here, and a kinematics service that outlived its
    `velkin up`). The main thread waits in tiny waits, as wait_until_stopped does in 0.2 s ones."""
    program = (
        "from velkin.process import stop_event_on_signals\n"
        "stop = stop_event_on_signals()\n"
        "print('ready', flush=True)\n"
        "while not stop.wait(0.00001):\n"
        "    pass\n"
    )
    for _ in range(3):
        child = subprocess.Popen([sys.executable, "-c", program], stdout=subprocess.PIPE)
        try:
            assert child.stdout is not None
            assert child.stdout.readline() == b"ready\n"
            for _ in range(300):
                child.send_signal(signal.SIGTERM)
            # 0, or the signal's own status: one that comes after Python has put the default
            # handlers back on its way out ends it there, a stop all the same
            assert child.wait(timeout=10) in (0, -signal.SIGTERM)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()


def test_a_zenoh_callback_that_raises_takes_its_process_down_loudly() -> None:
    """Zenoh prints what a callback raises and goes on calling it: a simulator whose command
    callback failed served queries and held its token while it stepped no more."""
    program = (
        "import threading, zenoh\n"
        "from velkin.process import dies_loudly, setup_logging\n"
        "from velkin.transport.session import ZenohOptions, open_session\n"
        "setup_logging('doomed')\n"
        "session = open_session(ZenohOptions())\n"
        "def step(sample): raise RuntimeError('pybullet said no')\n"
        "session.declare_subscriber('doomed/drive', dies_loudly('the drive callback', step))\n"
        "while True: session.put('doomed/drive', b'{}'); threading.Event().wait(0.05)\n"
    )
    died = run_program(program)
    assert died.returncode == EXIT_THREAD_DIED, died.stderr[-2000:]
    assert "the drive callback died" in died.stderr
    assert "RuntimeError: pybullet said no" in died.stderr


@pytest.mark.parametrize("payload", POISON)
def test_the_control_loop_survives_any_bytes_as_a_joint_state(
    session_pair: tuple[zenoh.Session, zenoh.Session], namespace: str, payload: bytes
) -> None:
    server, _ = session_pair
    with RigidBody() as dynamics:
        core = PidCore(velkin_profile(), default_kinematics(), dynamics)
        loop = ControlLoop(server, namespace, core, ControllerConfig(velkin_profile()))
        loop.handle(payload)
        assert loop.rejected == 1
        assert core.statistics.states_received == 0


def test_the_loop_counters_can_be_read_while_the_loop_writes() -> None:
    counters = LoopCounters()
    stop = threading.Event()

    def write() -> None:
        while not stop.is_set():
            counters.timed(1e-5, updated=True)

    writer = threading.Thread(target=write)
    writer.start()
    try:
        for _ in range(2000):
            assert counters.rate_hz() >= 0.0
            assert len(counters.compute_times_s()) <= 1000
    finally:
        stop.set()
        writer.join()
    assert counters.updates > 0


def write_recording(path: Path, namespace: str, *, seconds: float) -> None:
    """A recording of efforts every 10 ms (what a replay would drive an arm with)."""
    with path.open("wb") as stream:
        writer = start_writer(stream)
        channel = writer.register_channel(topic_for_key(sim.EFFORT.key_in(namespace)), "json", 0)
        writer.add_metadata(RECORDER_METADATA, {"namespace": namespace})
        for i in range(round(seconds / 0.01)):
            stamp_ns = 1_000_000_000 + i * 10_000_000
            effort = sim.EffortCommand(seq=i, stamp_ns=stamp_ns, effort=[5.0, 5.0, 30.0])
            writer.add_message(channel, stamp_ns, encode(effort), stamp_ns, i)
        writer.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated


def test_replay_stops_when_a_simulator_appears_in_its_namespace(
    attacked: tuple[Stack, UpConfig], tmp_path: Path
) -> None:
    stack, up = attacked
    recording = tmp_path / "efforts.mcap"
    write_recording(recording, "replayed", seconds=30.0)
    flags = [*replace(up.options, namespace="replayed").to_flags()]  # the stack's router
    replay = stack.start_command("replay", velkin_command("replay", str(recording), *flags))
    time.sleep(1.0)
    assert replay.running(), "nothing runs under replayed/ yet: the replay goes on"
    started = time.monotonic()
    newcomer = stack.start_command("newcomer", velkin_command("sim", "--clock", "realtime", *flags))
    try:
        code = replay.process.wait(timeout=30)
        stopped_after_s = time.monotonic() - started
        assert code == 1
        assert replay.log_path is not None
        log = replay.log_path.read_text()
        assert "sim running under replayed/" in log
        assert "--as-namespace" in log
        print(f"replay stopped {stopped_after_s:.2f} s after a simulator was started")
    finally:
        stack.children.remove(newcomer)
        newcomer.process.send_signal(signal.SIGINT)
        newcomer.process.wait(timeout=30)
