"""The simulator without the network: the physics one control period at a time, its clock and its
watchdog. `sim/service.py` puts it on Zenoh.

Long because: it is one concept, the period under one lock (the command in force, the hold, the
resets and their epochs, the lockstep bound); split, each part needs the others' state.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from velkin.process import RateLimitedLog
from velkin.schemas import sim as msg
from velkin.schemas.scene import Scene, SceneChange, changed
from velkin.schemas.trace import RecorderProgress
from velkin.sim.config import SimConfig
from velkin.sim.drive import DRIVE_VECTORS, DriveLaw
from velkin.sim.pacing import Pacer, RecorderPace
from velkin.sim.physics import Physics, flush_tiny
from velkin.sim.reset_check import reset_problem
from velkin.transport.rpc import ServiceError

log = logging.getLogger("velkin.sim")


@dataclass(frozen=True)
class _Latest:
    """The command in force: its law, the state it answers, when it came (monotonic), and what
    applies once it is older than valid_s (None: the hold)."""

    law: DriveLaw
    seq: int
    arrived_at: float
    valid_s: float | None
    fallback: DriveLaw | None


class Simulator:
    """The physics, one period at a time, under one lock: efforts, resets and the clock all come
    from different threads (Zenoh callbacks and the realtime loop), and pybullet is not reentrant.

    In lockstep the period runs in the callback that delivers its command, so that a step costs
    no thread hand-over; in realtime a loop on the main thread runs it at each deadline. A
    lockstep run may be bounded (sim/run, SimConfig.until_s): it steps no further than the bound,
    and stands there, its last state published and answered, until the bound moves on, so that
    a script issues commands at exact simulation times however fast the machine is.
    """

    def __init__(
        self,
        physics: Physics,
        config: SimConfig,
        publish: Callable[[msg.JointState], None],
        *,
        is_recorder: Callable[[str], bool] = lambda _: False,
    ) -> None:
        self.physics = physics
        self.config = config
        self.publish = publish
        self.seq = 0
        self.epoch = 0  # resets so far (JointState.epoch)
        self.epoch_seq = 0  # its first state: a command for one before is for the arm un-reset
        self.pacer = Pacer(config.max_rtf, config.period_s)  # lockstep's --max-rtf
        #: lockstep: never further ahead of a live recorder (is_recorder: its token) than it keeps
        self.recorders = RecorderPace(config.recorder_window, config.recorder_wait_s, is_recorder)
        self.steps = 0
        self.lock = threading.Lock()
        self._latest: _Latest | None = None
        self.until_steps = None if config.until_s is None else self._steps_at(config.until_s)
        self._reset_due: tuple[int, msg.ResetRequest] | None = None  # a reset scheduled ahead
        #: the scene in force, the change that takes effect with the next state, and what
        #: publishes a new one (velkin.schemas.scene)
        self.scene = Scene()
        self._scene_due: Scene | None = None
        self.on_scene: Callable[[Scene], None] = lambda _scene: None
        self.effort_commands = 0
        self.drive_commands = 0
        self.late_periods = 0
        self.holds = 0
        self.rejected = RateLimitedLog(log, "ignoring effort and drive commands")
        self.lateness_s: deque[float] = deque(maxlen=10_000)
        #: why the process runs at normal priority (None: under SCHED_FIFO); the service says
        self.rt_note: str | None = "not asked for (--rt-priority 0)"
        model = physics.model
        if (why := model.unfit_configuration(config.initial_q, "initial_q")) is not None:
            raise ValueError(why)
        physics.reset(config.initial_q, [0.0] * len(model.joints))
        self.state = self._measure()

    @property
    def sim_time_s(self) -> float:
        return self.steps * self.physics.step_s

    def _steps_at(self, time_s: float) -> int:
        """The physics steps to the first period boundary at or after `time_s`."""
        per = self.config.steps_per_period
        return per * math.ceil(time_s / self.physics.step_s / per - 1e-9)

    def _may_step(self) -> bool:
        """Whether a period may run: a bounded lockstep run stands at its bound."""
        bound = self.until_steps
        return bound is None or self.steps + self.config.steps_per_period <= bound

    def _standing(self) -> bool:
        """At the bound, the last state answered."""
        answered = self._latest is not None and self._latest.seq == self.seq
        return answered and not self._may_step()

    def run_until(self, request: msg.RunRequest) -> msg.RunReply:
        """Lockstep: move the bound (None: no bound); run on at once if the last state's
        command is in and the bound lets it."""
        if self.config.clock != "lockstep":
            raise ServiceError("sim/run bounds a lockstep run; this simulator runs in realtime")
        with self.lock:
            until = request.until_s
            self.until_steps = None if until is None else self._steps_at(until)
            self._step_if_answered()
            return msg.RunReply(
                sim_time_s=self.sim_time_s, until_s=until, standing=self._standing()
            )

    def _measure(self) -> msg.JointState:
        q, qdot = (flush_tiny(v) for v in self.physics.joint_values())  # no denormals out
        return msg.JointState(
            seq=self.seq,
            stamp_ns=time.time_ns(),
            sim_time_s=self.sim_time_s,
            name=self.physics.model.joint_names,
            position=q,
            velocity=qdot,
            effort=flush_tiny(self.physics.applied.tolist()),
            held=self.physics.holding,
            epoch=self.epoch,
            scene=self.scene.version,
        )

    def on_effort(self, command: msg.EffortCommand) -> None:
        """Take an effort command; in lockstep, run the period it answers. Past its valid_s its
        static_effort applies (where it has one)."""
        model = self.physics.model
        why = model.wrong_length(command.effort, "effort")
        if why is None and command.static_effort is not None:
            why = model.wrong_length(command.static_effort, "static_effort")
        if why is not None:
            self.rejected(why)
            return
        static = command.static_effort
        self._take(
            command.seq,
            DriveLaw.constant(command.effort),
            valid_s=command.valid_s if static is not None else None,
            fallback=None if static is None else DriveLaw.constant(static),
        )

    def on_drive(self, command: msg.DriveCommand) -> None:
        """Take a drive command; in lockstep, run the period it answers. Past its valid_s the
        arm is held."""
        model = self.physics.model
        for field in DRIVE_VECTORS:
            values = getattr(command, field)
            if values is not None and (why := model.wrong_length(values, field)) is not None:
                self.rejected(why)
                return
        self._take(command.seq, DriveLaw.of(command), valid_s=command.valid_s, fallback=None)

    def on_command(self, command: msg.EffortCommand | msg.DriveCommand) -> None:
        """Take either kind of command."""
        if isinstance(command, msg.DriveCommand):
            self.on_drive(command)
        else:
            self.on_effort(command)

    def _take(
        self, seq: int, law: DriveLaw, *, valid_s: float | None, fallback: DriveLaw | None
    ) -> None:
        """Make a command's law the one in force, its reference holding at the time of state
        `seq`. A command for a state not yet published (a wild or forged `seq`) is refused: its
        age would come out negative and pass every check."""
        with self.lock:
            if seq > self.seq:
                self.rejected(f"a command for state {seq}, newer than the {self.seq} sent")
                return
            law = law.at(self.sim_time_s - (self.seq - seq) * self.config.period_s)
            self._latest = _Latest(law, seq, time.monotonic(), valid_s, fallback)
            if law.needs_state:
                self.drive_commands += 1
            else:
                self.effort_commands += 1
            if self.config.clock == "lockstep":
                self._step_if_answered()

    def _step_if_answered(self) -> None:
        """Lockstep: run the next period if the last state's command is in, the bound lets it,
        and no recorder is too far behind; the caller holds the lock."""
        latest = self._latest
        if latest is None or latest.seq != self.seq or not self._may_step():
            return
        if self.recorders.holds_back(self.seq):
            return  # on_recorder_progress, or the lockstep watch, runs it
        self.pacer.wait(self.sim_time_s)
        self._advance(latest.law)

    def on_recorder_progress(self, source: str, progress: RecorderProgress) -> None:
        """A recorder says how far it has written (lockstep waits for it): run on if it lets."""
        if self.config.clock != "lockstep":
            return
        with self.lock:
            self.recorders.progress(source, progress.state_seq, progress.leaving, self.seq)
            self._step_if_answered()

    def _usable_law(self) -> DriveLaw | None:
        """The law to apply now: the latest command's, its fallback once it is older than its
        valid_s, and none (hold) once it answers a state older than hold_after_s or came longer
        ago than that. An effort computed for where the arm was long ago is not safe."""
        latest, limit = self._latest, self.config.hold_after_s
        if latest is None or time.monotonic() - latest.arrived_at > limit:
            return None
        if latest.seq < self.epoch_seq:  # the arm before the reset's: hold it where it was put
            return None
        age_s = (self.seq - latest.seq) * self.config.period_s
        if age_s > limit:
            return None
        if latest.valid_s is not None and age_s > latest.valid_s:
            return latest.fallback
        return latest.law

    def reset(self, request: msg.ResetRequest) -> msg.ResetReply:
        """Teleport the arm (fields left out keep their values); the state right after. One
        with at_sim_time_s ahead of the simulation replaces the state at the first period
        boundary at or after it (its reply has no state yet)."""
        with self.lock:
            self._reset_arm(request, check_only=True)
            at = request.at_sim_time_s
            if at is not None and self._steps_at(at) > self.steps:
                self._reset_due = (self._steps_at(at), request)
                return msg.ResetReply(state=None, at_sim_time_s=at)
            self._reset_arm(request)
            self.seq += 1
            self.epoch_seq = self.seq
            self.state = self._measure()
            self.publish(self.state)
            return msg.ResetReply(state=self.state, at_sim_time_s=at)

    def _reset_arm(self, request: msg.ResetRequest, *, check_only: bool = False) -> None:
        """Put the arm where the reset says (a new epoch), or raise ServiceError saying why not."""
        q = request.q if request.q is not None else self.state.position
        qdot = request.qdot if request.qdot is not None else self.state.velocity
        if (why := reset_problem(self.physics.model, q, qdot)) is not None:
            raise ServiceError(why)
        if not check_only:
            self.physics.reset(q, qdot)
            self.epoch += 1

    def _advance(self, law: DriveLaw | None) -> None:
        """Run one period under `law` (None: hold the arm) and publish the state after it."""
        if law is None:
            if not self.physics.holding:
                if self._latest is None:  # the start, before any command: not a fault
                    log.info("holding the arm until the first command")
                elif self._latest.seq < self.epoch_seq:  # a reset, not yet answered: no fault
                    log.debug("holding the arm where the reset put it until a command answers")
                else:
                    self.holds += 1
                    log.warning("no usable effort or drive command: holding the arm")
                self.physics.hold()
        else:
            if self.physics.holding:
                log.info("commands are back: releasing the hold")
            self.physics.apply(law)
        self.physics.step(self.config.steps_per_period, self.sim_time_s)
        self.steps += self.config.steps_per_period
        if self._reset_due is not None and self.steps >= self._reset_due[0]:
            self._reset_arm(self._reset_due[1])  # the reset replaces the state at its time
            self._reset_due = None
            self.epoch_seq = self.seq + 1  # the state published below
        self.seq += 1
        if self._scene_due is not None:  # in the physics from the next step, in this state
            self.scene, self._scene_due = self._scene_due, None
            self.physics.set_scene(self.scene.obstacles)
            self.on_scene(self.scene)  # before the state that names it
        self.state = self._measure()
        self.publish(self.state)

    def change_scene(self, change: SceneChange) -> Scene:
        """Take a scene change: in force with the next state (sim/scene_change)."""
        with self.lock:
            try:
                due = changed(self._scene_due or self.scene, change, self.sim_time_s)
            except ValueError as error:
                raise ServiceError(str(error)) from None
            self._scene_due = due
            return due

    def period(self) -> None:
        """Run one realtime period under the command in force (or the hold)."""
        with self.lock:
            self._advance(self._usable_law())

    def run(self, stop: threading.Event) -> None:
        """Publish the first state, then run periods until `stop` is set."""
        with self.lock:
            if self.seq == 0:  # not if an effort (lockstep) or a reset has moved the run on
                self.publish(self.state)
        if self.config.clock == "lockstep":
            # the command callbacks do the work; this only notices a recorder gone quiet, and
            # never waits long for the lock, so that a signal's handler here still sets `stop`
            while not stop.wait(0.1):
                if self.lock.acquire(timeout=0.1):
                    try:
                        self._step_if_answered()
                    finally:
                        self.lock.release()
            return
        started, periods = time.monotonic(), 0
        while not stop.is_set():
            due = started + periods * self.config.period_s
            remaining = due - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)
            lateness = time.monotonic() - due
            with self.lock:
                self.lateness_s.append(lateness)
                if lateness > self.config.period_s:
                    self.late_periods += 1
            self.period()
            periods += 1
            if lateness > 0.1:  # fell far behind (suspended?): start the schedule afresh
                started, periods = time.monotonic(), 0

    def status(self) -> msg.SimStatus:
        with self.lock:
            lateness = np.array(self.lateness_s) if self.lateness_s else np.zeros(1)
            return msg.SimStatus(
                clock=self.config.clock,
                period_s=self.config.period_s,
                seq=self.state.seq,
                sim_time_s=self.state.sim_time_s,
                held=self.state.held,
                periods=self.steps // self.config.steps_per_period,
                effort_commands=self.effort_commands,
                drive_commands=self.drive_commands,
                late_periods=self.late_periods,
                jitter_p50_us=float(np.percentile(lateness, 50) * 1e6),
                jitter_p99_us=float(np.percentile(lateness, 99) * 1e6),
                holds=self.holds,
                efforts_rejected=self.rejected.count,
                rt_priority=self.config.rt_priority if self.rt_note is None else 0,
                rt_note=self.rt_note,
                until_s=None
                if self.until_steps is None
                else self.until_steps * self.physics.step_s,
                standing=self._standing(),
                recorder_waits=self.recorders.waits,
                recorder_timeouts=self.recorders.timeouts,
                **self._contacts(),
            )

    def _contacts(self) -> dict[str, Any]:
        """What the scene's status fields say (none without a scene)."""
        scene = self.physics.scene
        if scene is None:
            return {}
        return {
            "obstacles": len(scene.bodies),
            "contact_steps": scene.contact_steps,
            "contacts": dict(scene.contacts),
        }
