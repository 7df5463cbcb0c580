"""An interactive session on a busy machine, recorded, and what its recording kept.

A `velkin up` stack with a recorder, which may be starved of CPU (stopped and let go on in
turn); beside it, busy processes at normal and at real-time priority; a user who changes the
command every half second (joint velocities and tool twists, each with a timeout, so that the
limiters keep any arm in range), with Load.teleop also `velkin teleop` typed into through a
pseudo-terminal as a person types (a key every 0.25 s), while a client floods the controller
and the kinematics service with requests that do not decode. At the end the simulation stands
(lockstep) and the recorder is stopped; the file alone then says what it kept: per stream, the
messages missing by their seq, the recorder's own counts from its metadata, and whether the
run's metadata is there.
benchmarks/recording_load.py and tests/stack/recording/test_recording_under_load.py share it.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import pty
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import zenoh
from mcap.reader import make_reader

from velkin.recording.mcap_io import DROPPED_METADATA, GAPS_METADATA, RUN_METADATA, topic_for_key
from velkin.schemas import controller as control
from velkin.schemas import sim
from velkin.schemas.base import Topic
from velkin.schemas.tool import TOOL
from velkin.stack.launch import Stack, stop_process, velkin_command
from velkin.stack.up import UpConfig, start_stack
from velkin.transport.rpc import NoReply, RemoteError, call, call_raw
from velkin.transport.session import open_session

BUSY = "while True: pass"
#: SCHED_FIFO for the busy process itself (this machine allows it to root)
BUSY_RT = "import os\nos.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({}))\n" + BUSY


@dataclass(frozen=True)
class Load:
    """What runs beside the stack, and for how long."""

    seconds: float
    busy_normal: int = 1
    busy_rt: int = 1
    busy_rt_priority: int = 10
    flood_hz: float = 200.0  # requests that do not decode, to the controller and kinematics
    #: the share of each 0.2 s the recorder may run (SIGSTOP, SIGCONT): a recorder starved of
    #: CPU, as one is beside work at higher priority; 1: left alone
    recorder_share: float = 1.0
    teleop: bool = False  # `velkin teleop` typed into beside the scripted user


@dataclass(frozen=True)
class Kept:
    """What a recording of the session holds."""

    clock: str
    seconds: float  # the session's wall time
    recorded_s: float  # from the first joint state in the file to the last (receive times)
    states: int
    missing: dict[str, int]  # per stream, from the seq jumps in the file
    recorder_gaps: int  # the recorder's own count (metadata)
    recorder_dropped: int
    run_metadata: bool
    sim_waits: int  # times the lockstep simulator stood for the recorder
    sim_timeouts: int
    bad_requests: int
    keys_typed: int = 0  # into `velkin teleop`, when it ran
    teleop_said: str = ""  # its last screen line: what the last key did

    @property
    def missing_total(self) -> int:
        return sum(self.missing.values())


def can_take_sched_fifo() -> bool:
    """Whether a process started from here may put itself under SCHED_FIFO (root, or
    CAP_SYS_NICE, or an RLIMIT_RTPRIO of 1 or more)."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    taken = subprocess.run([sys.executable, "-c", probe], capture_output=True, check=False)
    return taken.returncode == 0


def hogs(load: Load) -> list[subprocess.Popen[bytes]]:
    rt = BUSY_RT.format(load.busy_rt_priority)
    scripts = [BUSY] * load.busy_normal + [rt] * load.busy_rt
    quiet = subprocess.DEVNULL  # stopped with SIGINT: no KeyboardInterrupt tracebacks
    return [
        subprocess.Popen([sys.executable, "-c", s], stdout=quiet, stderr=quiet) for s in scripts
    ]


def user(session: zenoh.Session, ns: str, joints: int, stop: threading.Event) -> None:
    """A new command every 0.5 s: joint velocities, then a tool twist, each way in turn."""
    for turn in itertools.count():
        if stop.wait(0.5):
            return
        sign = 1.0 if turn % 4 < 2 else -1.0
        try:
            if turn % 2 == 0:
                velocity = [0.05 * sign] * joints
                command = control.JointVelocityCommand(velocity=velocity, timeout_s=0.6)
                call(session, ns, control.JOINT_VELOCITY, command, timeout_s=5.0)
            else:
                twist = control.EndEffectorVelocityCommand(vz=0.02 * sign, timeout_s=0.6)
                call(session, ns, control.END_EFFECTOR_VELOCITY, twist, timeout_s=5.0)
        except (NoReply, RemoteError):
            pass  # refused (at a limit) or slow under the load: the next one comes


#: What the person at `velkin teleop` types, in turn: every direction and back, then a stop.
TELEOP_KEYS = (b"\x1b[A", b"\x1b[C", b"\x1b[B", b"\x1b[D", b"w", b"s", b" ")


def teleop(flags: list[str], stop: threading.Event, typed: list[int], said: list[str]) -> None:
    """`velkin teleop FLAGS` on a pseudo-terminal, a key every 0.25 s until `stop`, then q: the
    keys typed into `typed`, its last screen line into `said` (it must have quit on q)."""
    ours, its = pty.openpty()
    process = subprocess.Popen(
        velkin_command("teleop", *flags), stdin=its, stdout=its, stderr=its, close_fds=True
    )
    os.close(its)
    screen = bytearray()

    def read() -> None:  # its screen, drained so that it never blocks on a full terminal
        with contextlib.suppress(OSError):
            while chunk := os.read(ours, 4096):
                screen.extend(chunk)
                del screen[: max(len(screen) - 4096, 0)]

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    count = 0
    try:
        while not stop.wait(0.25):
            os.write(ours, TELEOP_KEYS[count % len(TELEOP_KEYS)])
            count += 1
        os.write(ours, b"q")
        process.wait(timeout=10)
    finally:
        stop_process(process)
        os.close(ours)
        reader.join(timeout=5)
    typed.append(count)
    text = bytes(screen).decode(errors="replace").replace("\x1b[K", "").replace("\r", "\n")
    lines = [line.strip() for line in text.splitlines()]
    said.append(next((line for line in reversed(lines) if line), ""))
    if process.returncode != 0:
        raise RuntimeError(f"velkin teleop exited {process.returncode}: {bytes(screen)[-500:]!r}")


def flood(session: zenoh.Session, ns: str, hz: float, stop: threading.Event) -> int:
    """Requests that do not decode, at `hz`: how many were sent."""
    keys = [control.JOINT_VELOCITY.key_in(ns), f"{ns}/kinematics/inverse_velocity"]
    started, sent = time.monotonic(), 0
    while not stop.is_set():
        due = started + sent / hz
        if (wait := due - time.monotonic()) > 0 and stop.wait(wait):
            break
        with contextlib.suppress(NoReply):
            call_raw(session, keys[sent % 2], b'{"vq1": [nan', timeout_s=2.0)
        sent += 1
    return sent


def starve(process: subprocess.Popen[bytes], share: float, stop: threading.Event) -> None:
    """Let `process` run `share` of every 0.2 s until `stop`; it runs on afterwards."""
    try:
        while not stop.is_set():
            process.send_signal(signal.SIGSTOP)
            if stop.wait(0.2 * (1.0 - share)):
                return
            process.send_signal(signal.SIGCONT)
            stop.wait(0.2 * share)
    finally:
        process.send_signal(signal.SIGCONT)


def stream_topics(ns: str) -> list[str]:
    """The streams whose seq counts every message (traces number their service's calls)."""
    keys: list[Topic[Any]] = [sim.JOINT_STATES, sim.DRIVE, control.REFERENCE, TOOL]
    return [topic_for_key(t.key_in(ns)) for t in keys]


Metadata = dict[str, dict[str, str]]


def read_kept(path: Path, ns: str) -> tuple[dict[str, list[int]], list[int], Metadata]:
    """Per stream the seqs in file order, the joint states' receive times, and the metadata."""
    seqs: dict[str, list[int]] = {t: [] for t in stream_topics(ns)}
    state_topic, times = topic_for_key(sim.JOINT_STATES.key_in(ns)), []
    with path.open("rb") as stream:
        reader = make_reader(stream)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic in seqs:
                seqs[channel.topic].append(message.sequence)
            if channel.topic == state_topic:
                times.append(message.log_time)
    return seqs, times, metadata


def seq_jumps(seqs: list[int]) -> int:
    """Messages missing from a stream in file order: seq jumps over last + 1 (a lower seq is a
    restart), the rule the recorder counts by, computed here from the file on its own."""
    return sum(b - a - 1 for a, b in itertools.pairwise(seqs) if b > a + 1)


def recorded_session(config: UpConfig, load: Load, path: Path) -> Kept:
    """Run the session on a stack `config` describes, recording to `path`; what the file kept."""
    config = replace(config, record=path)
    stack = Stack(config.options, log_dir=config.log_dir)
    busy: list[subprocess.Popen[bytes]] = []
    stop = threading.Event()
    try:
        start_stack(config, stack)
        ns = config.namespace
        with open_session(config.options) as session:
            joints = len(call(session, ns, sim.ROBOT, sim.RobotRequest()).joints)
            busy = hogs(load)
            sent: list[int] = []
            typed: list[int] = []
            said: list[str] = []
            recorder = next(c for c in stack.children if c.name == "recorder")
            workers = [
                threading.Thread(target=user, args=(session, ns, joints, stop)),
                threading.Thread(
                    target=lambda: sent.append(flood(session, ns, load.flood_hz, stop))
                ),
            ]
            if load.teleop:
                flags = ["--namespace", ns, "--connect", config.options.connect[0]]
                workers.append(threading.Thread(target=teleop, args=(flags, stop, typed, said)))
            if load.recorder_share < 1.0:
                starving = (recorder.process, load.recorder_share, stop)
                workers.append(threading.Thread(target=starve, args=starving))
            started = time.monotonic()
            for worker in workers:
                worker.start()
            stop.wait(load.seconds)
            stop.set()
            for worker in workers:
                worker.join()
            seconds = time.monotonic() - started
            for process in busy:
                stop_process(process)
            status = stand(session, ns, config.clock)
            stop_process(recorder.process)  # it writes what has come, then its summary
            stack.children.remove(recorder)
    finally:
        stop.set()
        for process in busy:
            stop_process(process)
        stack.stop()
    seqs, times, metadata = read_kept(path, ns)
    return Kept(
        clock=config.clock,
        seconds=seconds,
        recorded_s=(times[-1] - times[0]) / 1e9 if times else 0.0,
        states=len(times),
        missing={t: seq_jumps(s) for t, s in seqs.items()},
        recorder_gaps=int(metadata.get(GAPS_METADATA, {}).get("total", -1)),
        recorder_dropped=int(metadata.get(DROPPED_METADATA, {}).get("total", -1)),
        run_metadata=RUN_METADATA in metadata,
        sim_waits=status.recorder_waits,
        sim_timeouts=status.recorder_timeouts,
        bad_requests=sent[0] if sent else 0,
        keys_typed=typed[0] if typed else 0,
        teleop_said=said[0] if said else "",
    )


def stand(session: zenoh.Session, ns: str, clock: str) -> sim.SimStatus:
    """Lockstep: the simulation stands where it is, and its recorder catches up with it."""
    status = call(session, ns, sim.STATUS, sim.SimStatusRequest(), timeout_s=10.0)
    if clock == "lockstep":
        call(session, ns, sim.RUN, sim.RunRequest(until_s=status.sim_time_s), timeout_s=10.0)
    return status
