"""What every control law's period shares: the command in force, the clock of control updates,
restarts after a gap, and the effort message. A law (core.py's PID, torque.py's computed torque)
says how a state becomes a reference and an effort.

Commands and gains are immutable records replaced whole; a period reads each once. The
queryables (handlers.py) submit them, numbered, and the loop puts them in force at the first
control update that begins at or after their at_sim_time_s (the next one when they name none):
so when a command took effect is a simulation time, the same in every run of the same inputs,
and each reference names the last command in force (`command_id`).
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from velkin.controller.counters import LoopCounters
from velkin.controller.drive import drive_command, drive_gains, effective_inertia
from velkin.controller.law import Gains, Vector, vector
from velkin.controller.profiles import Profile
from velkin.controller.tool_goal import ToolGoal
from velkin.robot.dynamics import Dynamics
from velkin.robot.model import RobotModel
from velkin.schemas.controller import ControllerReference, Frame, Mode
from velkin.schemas.sim import DriveCommand, EffortCommand, JointState

Array = NDArray[np.float64]


class KinematicsUnavailable(RuntimeError):
    """The kinematics service cannot answer (gone, silent or in error); the text says which."""


@dataclass(frozen=True)
class Submitted:
    """A command or gains change waiting for its control update."""

    command_id: int
    at_sim_time_s: float | None
    apply: Callable[[], object]


@dataclass(frozen=True)
class Command:
    """What the controller was last told to do: joint values, or a tool mode's named rows."""

    mode: Mode = "stop"
    values: Vector = ()
    timeout_s: float | None = None
    issued_at_s: float = 0.0  # simulation time when it was taken on
    axes: tuple[str, ...] = ()  # a tool mode's rows, in the order of `values`
    frame: Frame = "world"
    goal: ToolGoal | None = None  # end_effector_pose: the line to go along, then hold

    def timed_out(self, sim_time_s: float) -> str | None:
        """Why the command no longer holds, or None while it does."""
        if self.timeout_s is not None and sim_time_s - self.issued_at_s > self.timeout_s:
            return f"command not renewed within timeout_s = {self.timeout_s} s"
        return None


class CoreBase:
    """One control period at a time: the parts every law shares."""

    def __init__(
        self,
        profile: Profile,
        model: RobotModel,
        dynamics: Dynamics,
        *,
        effort_valid_s: float,
        drive_valid_s: float,
    ) -> None:
        self.profile = profile
        self.gains: Gains = profile.gains
        self.feedforward = profile.feedforward
        self.model = model
        self.dynamics = dynamics
        self.command = Command(values=(0.0,) * len(model.joints))
        self.last_reference: ControllerReference | None = None  # the last control update's
        self.statistics = LoopCounters()
        self._effort: Vector = (0.0,) * len(model.joints)
        self._static_effort: Vector | None = None  # gravity at the last state: safe to hold
        self.effort_valid_s = effort_valid_s
        self.drive_valid_s = drive_valid_s
        #: how fast the velocity reference changed over the last period (the drives' qdd_ref)
        self._reference_acceleration = np.zeros(len(model.joints))
        #: the reference before the last update: where the arm should be at that update's state
        #: (the law's feed-forward carries it from there to the new reference over the period)
        self._carried_from = np.zeros(len(model.joints))
        self._last_update_s: float | None = None
        self._last_state: JointState | None = None
        #: the shortest time between two consecutive joint states seen: the simulator's period
        #: (a reference lasts at least that long; a skipped state's gap is no period)
        self._state_period_s = 0.0
        self.command_id = 0  # the last submitted command or gains change in force
        self.command_since_s: float | None = None  # the simulation time it took effect
        self._ids = itertools.count(1)
        self._submitted: list[Submitted] = []
        self._submitted_lock = threading.Lock()

    @property
    def joint_names(self) -> list[str]:
        return self.model.joint_names

    # -- commands (any thread) ----------------------------------------------------------------

    def set_command(
        self,
        mode: Mode,
        values: Sequence[float],
        timeout_s: float | None,
        *,
        axes: Sequence[str] = (),
        frame: Frame = "world",
        goal: ToolGoal | None = None,
    ) -> Command:
        """Take on a command; the reference moves there from where it is (bumpless)."""
        state = self._last_state
        issued = state.sim_time_s if state else 0.0
        self.command = Command(mode, vector(values), timeout_s, issued, tuple(axes), frame, goal)
        return self.command

    def tool_pose(self, q: Sequence[float]) -> Array:
        """world_from_tool (4, 4) at q."""
        raise NotImplementedError

    def midway(self, state: JointState) -> Array:
        """Where the joints are halfway through the period the next reference is for: where
        the tool modes invert the kinematics. The physics steps the joint velocity, then the
        position, so the tool moves along a chord each period at the joint velocity reached in
        it; inverted where the period starts, each chord leaned by half a period of the
        Jacobian's change, and Task 3's tool drifted 0.11 mm off its line by full stretch (the
        panda's 1.4 um in 2 s at 0.1 m/s)."""
        q = np.array(state.position, dtype=np.float64)
        if not self.profile.invert_midway:
            return q
        half_period_s = 0.5 * max(1.0 / self.profile.rate_hz, self._state_period_s)
        result: Array = q + half_period_s * np.array(state.velocity, dtype=np.float64)
        return result

    def submit(self, apply: Callable[[], object], at_sim_time_s: float | None = None) -> int:
        """Queue a command or gains change (any thread) for the first control update at or after
        at_sim_time_s (the next, when None); its number."""
        with self._submitted_lock:
            command_id = next(self._ids)
            self._submitted.append(Submitted(command_id, at_sim_time_s, apply))
        return command_id

    @property
    def pending(self) -> int:
        """Submitted commands not yet in force."""
        with self._submitted_lock:
            return len(self._submitted)

    def _apply_due(self, state: JointState) -> None:
        """Put in force, in the order they came, the submitted commands due at this update."""
        with self._submitted_lock:
            due = [
                s
                for s in self._submitted
                if s.at_sim_time_s is None or s.at_sim_time_s <= state.sim_time_s + 1e-9
            ]
            self._submitted = [s for s in self._submitted if s not in due]
        for submitted in due:
            submitted.apply()
            self.command_id, self.command_since_s = submitted.command_id, state.sim_time_s

    def measured_position(self) -> Vector | None:
        """The latest measured joint positions, None before the first joint state."""
        state = self._last_state
        return None if state is None else vector(state.position)

    @property
    def last_state(self) -> JointState | None:
        """The latest joint state the loop answered."""
        return self._last_state

    def singular(self) -> bool:
        """Whether the last update found the arm near a singularity."""
        raise NotImplementedError

    # -- one period (one thread at a time) ----------------------------------------------------

    def _continuous(self, state: JointState) -> bool:
        """Whether this state follows the last one (not a reset, a restart or the first).

        Under drive commands a gap shorter than their valid_s is no break: the drives went on
        following the last reference (past it the simulator holds the arm, and says `held`).
        Restarting from the measured state after every 5 skipped periods, as for raw efforts,
        jolted the reference on a controller that skipped states (a loaded host, a slow link):
        each restart ramped it again from the measured velocity, with a feed-forward kick of up
        to 16 N m, and the tool swung up to 0.36 m/s at 0.05 commanded."""
        last = self._last_state
        if last is None or state.epoch != last.epoch or state.sim_time_s <= last.sim_time_s:
            return False
        restart_s = self.drive_valid_s if self.profile.drive else 5.0 / self.profile.rate_hz
        return state.sim_time_s - last.sim_time_s < restart_s + 1e-9

    def _restart_from(self, state: JointState) -> None:
        """Start afresh from a measured state, with nothing to jump from."""
        raise NotImplementedError

    def _within_velocity_limits(self, velocity: Sequence[float]) -> Array:
        """Measured joint velocities clipped into the velocity limits: where a restarted
        reference starts (from an arm reset or knocked beyond them, a reference taken as
        measured ramped down from 1e6 rad/s at 4 rad/s^2: hours to stop)."""
        limits = np.array(self.model.velocity_limits, dtype=np.float64)
        clipped: Array = np.clip(np.array(velocity, dtype=np.float64), -limits, limits)
        return clipped

    def _note_state_period(self, state: JointState) -> None:
        """Keep the shortest time between consecutive states of one epoch."""
        last = self._last_state
        if last is None or state.epoch != last.epoch or state.seq != last.seq + 1:
            return
        gap_s = state.sim_time_s - last.sim_time_s
        if gap_s > 0.0 and (self._state_period_s == 0.0 or gap_s < self._state_period_s):
            self._state_period_s = gap_s

    def _control(self, state: JointState, dt_s: float) -> ControllerReference:
        """One control update: reference and effort (stored in _effort), and what they came from."""
        raise NotImplementedError

    def velocity_reference(self) -> Array:
        """The joint velocities the last update asked for (rad/s or m/s)."""
        raise NotImplementedError

    def applied_acceleration(self, before: Array, dt_s: float) -> Array:
        """The acceleration the last update's feed-forward gave, from the reference `before`
        it (the drives' qdd_ref): by default the reference's change over dt_s."""
        result: Array = (self.velocity_reference() - before) / dt_s
        return result

    def velocity_gains(self, inertia: Array) -> Array:
        """The law's velocity gain per joint (N m s/rad or N s/m), given the joints' effective
        inertias: what the drives damp the error from the reference with."""
        raise NotImplementedError

    def _drive(self, state: JointState) -> DriveCommand:
        """The drive command that gives this period's effort at `state` (controller/drive.py),
        following the velocity the feed-forward carries the arm along from there."""
        inertia = effective_inertia(self.dynamics.mass_matrix(state.position))
        since_s = 0.0 if self._last_update_s is None else state.sim_time_s - self._last_update_s
        return drive_command(
            state,
            np.array(self._effort, dtype=np.float64),
            self._carried_from + self._reference_acceleration * since_s,
            drive_gains(self.velocity_gains(inertia), inertia),
            valid_s=self.drive_valid_s,
            acceleration=self._reference_acceleration,
        )

    def update(
        self, state: JointState
    ) -> tuple[EffortCommand | DriveCommand, ControllerReference | None]:
        """The command for the period that starts at `state` (a drive command, or a raw effort
        where the profile sends those); on a control tick, what it came from."""
        started = time.perf_counter()
        self.statistics.states_received += 1
        self._note_state_period(state)
        if not self._continuous(state) or state.held:
            # After a gap, a reset, or while the simulator's own brake holds the arm, the loop
            # starts again from what is measured: the reference ramps up from there once the
            # efforts apply again, instead of pushing to catch up with where it would have been.
            self._restart_from(state)
            self._last_update_s = None
            self._reference_acceleration = np.zeros(len(self.model.joints))
        self._last_state = state
        period_s = 1.0 / self.profile.rate_hz
        last = self._last_update_s
        reference_message = None
        if last is None or state.sim_time_s - last >= period_s - 1e-9:
            self._last_update_s = state.sim_time_s
            self._apply_due(state)
            dt_s = period_s if last is None else state.sim_time_s - last
            before = self.velocity_reference()
            reference_message = self._control(state, dt_s)
            self._reference_acceleration = self.applied_acceleration(before, dt_s)
            # where the law measures the arm against: the last reference, which its
            # feed-forward carried it to; without one, the reference itself
            self._carried_from = before if self.feedforward else self.velocity_reference()
            self.last_reference = reference_message
        command = self._drive(state) if self.profile.drive else self._effort_command(state)
        self.statistics.timed(time.perf_counter() - started, updated=reference_message is not None)
        return command, reference_message

    def _effort_command(self, state: JointState) -> EffortCommand:
        """This period's raw effort, with the static part a late one falls back to."""
        static = self._static_effort
        return EffortCommand(
            seq=state.seq,
            stamp_ns=time.time_ns(),
            effort=list(self._effort),
            static_effort=None if static is None else list(static),
            valid_s=None if static is None else self.effort_valid_s,
        )
