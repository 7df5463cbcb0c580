"""The controller's loop on Zenoh: each joint state in, one command (a drive command or a raw
effort) out; a watchdog for silence."""

from __future__ import annotations

import logging
import threading
import time

import msgspec
import zenoh

from velkin.controller.period import CoreBase
from velkin.controller.profiles import ControllerConfig
from velkin.controller.scene_follow import SceneFollower
from velkin.controller.tool_stream import ToolStream
from velkin.process import RateLimitedLog
from velkin.schemas import controller as msg
from velkin.schemas.base import decode, encode
from velkin.schemas.sim import DRIVE, EFFORT, JOINT_STATES, LATEST_STATE, JointState
from velkin.schemas.tool import TOOL
from velkin.transport.streams import (
    LiveSources,
    declare_stream_publisher,
    reply_source,
    sample_source,
    wait_for_subscribers,
)

log = logging.getLogger("velkin.controller")


class ControlLoop:
    """Each joint state in, one drive or effort command out, on a thread of its own.

    The states wait in a Zenoh FIFO channel; the loop takes the newest one and answers it, so that
    a controller that falls behind (a busy machine, a slow link) skips to the present instead of
    answering the past. In lockstep there is only ever one state waiting: the simulator waits for
    its answer. When no state has come for stale_after_s the loop says so in the status and asks
    the simulator for its latest state (a lockstep simulator waits for the effort that answers it,
    so a controller that starts or restarts late picks the run up).
    """

    def __init__(
        self,
        session: zenoh.Session,
        namespace: str,
        core: CoreBase,
        config: ControllerConfig,
    ) -> None:
        self.session, self.namespace, self.core = session, namespace, core
        self.fresh = False  # a joint state arrived within stale_after_s
        self.config = config
        self._last: JointState | None = None
        self._last_command: bytes | None = None
        self._last_arrival = -float("inf")
        self.lock = threading.Lock()  # the loop thread and the watchdog both answer states
        self.skipped = 0
        #: why the process runs at normal priority (None: under SCHED_FIFO); the service says
        self.rt_note: str | None = "not asked for (--rt-priority 0)"
        self.sources = LiveSources(session, namespace, "sim")  # states come from it alone
        self.undecodable = RateLimitedLog(log, "ignoring joint states that do not decode")
        self.strangers = RateLimitedLog(log, "ignoring joint states not from the live simulator")
        self.other_robot = RateLimitedLog(log, "ignoring joint states of another chain")
        #: drive commands, or raw efforts where the profile sends those (core.update's choice)
        self.command_topic = DRIVE if core.profile.drive else EFFORT
        self.command_publisher = declare_stream_publisher(
            session, self.command_topic.key_in(namespace)
        )
        self.reference_publisher = declare_stream_publisher(
            session, msg.REFERENCE.key_in(namespace)
        )
        self.tool = ToolStream(core)
        self.tool_publisher = declare_stream_publisher(session, TOOL.key_in(namespace))
        self.scenes = SceneFollower(session, namespace, core, self.sources)
        self.states = session.declare_subscriber(
            JOINT_STATES.key_in(namespace), zenoh.handlers.FifoChannel(10_000)
        )

    @property
    def rt_priority(self) -> int:
        """The loop thread's SCHED_FIFO priority; 0 while it runs at normal priority."""
        return self.config.rt_priority if self.rt_note is None else 0

    @property
    def rejected(self) -> int:
        """Joint states ignored: undecodable, not from the live simulator, or of another chain."""
        return self.undecodable.count + self.strangers.count + self.other_robot.count

    def _of_this_chain(self, state: JointState) -> bool:
        """Whether a state's joints are the chain's (a simulator of another robot, or a forged
        state, must not reach the law: its vectors would not fit)."""
        names, count = self.core.joint_names, len(self.core.joint_names)
        sizes = {len(state.position), len(state.velocity), len(state.effort)}
        if (state.name and state.name != names) or sizes != {count}:
            self.other_robot(
                f"joints {state.name or '(unnamed)'} with {sorted(sizes)} entries; this "
                f"controller's chain is {names}"
            )
            return False
        return True

    def _newest(self) -> tuple[bytes, str | None] | None:
        """Wait for a joint state (the channel blocks without the GIL), then take the newest one
        from the live simulator; the older ones are skipped, strangers' counted and dropped."""
        newest = None
        sample: zenoh.Sample | None = self.states.recv()
        while sample is not None:
            if self.sources.admit(sample_source(sample), self.strangers):
                self.skipped += newest is not None
                newest = sample
            sample = self.states.try_recv()
        if newest is None:
            return None
        return bytes(newest.payload.to_bytes()), sample_source(newest)

    def handle(self, data: bytes, source: str | None = None) -> None:
        """One joint state from the simulator: decode, control, publish the effort (and the
        reference). States are answered in the order they come, whatever their `seq`: a wild one
        costs one period (its effort, for a state the simulator never sent, is refused there),
        never control for good. `source` is the simulator session that sent it."""
        try:
            state = decode(data, JointState)
        except msgspec.DecodeError as error:
            self.undecodable(error)
            return
        if not self._of_this_chain(state):
            return
        self.fresh = True
        last = self._last
        if last is not None and state.seq == last.seq and state.sim_time_s == last.sim_time_s:
            if self._last_command is not None:  # asked again: the simulator may still wait
                self.command_publisher.put(self._last_command)
            return
        self._last = state
        self.core.runs.from_simulator(source)
        self.scenes.follow(state, source)  # the world this state is in
        command, reference = self.core.update(state)
        self._last_command = encode(command)
        self.command_publisher.put(self._last_command)
        # the reference and the tool stream are for observers alone: with none, no work (a
        # session routes a sample only to the subscribers it knows of, so none is lost)
        if reference is not None:
            if self.reference_publisher.has_subscriber():
                self.reference_publisher.put(encode(reference))
            if self.tool_publisher.has_subscriber():
                self.tool_publisher.put(encode(self.tool.at(state, reference)))

    def _answer_states(self, stop: threading.Event) -> None:
        try:
            while not stop.is_set():
                newest = self._newest()
                if newest is None:
                    continue
                with self.lock:
                    if stop.is_set():
                        return
                    self._last_arrival = time.monotonic()
                    self.handle(*newest)
        except zenoh.ZError:  # the session closed under the loop: it is over
            return

    def run(self, stop: threading.Event) -> None:
        """Answer states on a thread of its own; watch for silence here until `stop` is set.

        The loop thread blocks in the channel's recv, which nothing can interrupt (undeclaring
        the subscriber under it fails): it is a daemon, told to stop by `stop` and, at the latest,
        by the session closing under it.
        """
        if not wait_for_subscribers([self.command_publisher], self.config.simulator_wait_s):
            log.warning(
                "no simulator subscribes to %s yet", self.command_topic.key_in(self.namespace)
            )
        threading.Thread(
            target=self._answer_states, args=(stop,), name="control-loop", daemon=True
        ).start()
        self._watch(stop)
        with self.lock:  # the loop thread sends nothing more once it has seen `stop`
            pass

    def _watch(self, stop: threading.Event) -> None:
        while not stop.wait(self.config.stale_after_s / 2):
            if time.monotonic() - self._last_arrival < self.config.stale_after_s:
                continue
            self.fresh = False
            asked_at = time.monotonic()
            for reply in self.session.get(LATEST_STATE.key_in(self.namespace), timeout=0.05):
                if reply.ok is not None and self.sources.admit(reply_source(reply), self.strangers):
                    with self.lock:
                        if self._last_arrival > asked_at:
                            continue  # the stream is back and answered: this reply is the past
                        self.handle(reply.ok.payload.to_bytes(), reply_source(reply))
