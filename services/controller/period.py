"""What every control law's period shares: the command in force, the clock of control updates,
restarts after a gap, and the effort message. A law (pid.py's PID, computed_torque.py's
computed torque) says how a state becomes a reference and an effort, and answers the queryables'
questions (CoreBase's abstract methods).

Commands and gains are immutable records replaced whole; a period reads each once. The
queryables (handlers.py) submit them, numbered, and the loop puts them in force at the first
control update that begins at or after their at_sim_time_s (the next one when they name none):
so when a command took effect is a simulation time, the same in every run of the same inputs,
and each reference names the last command in force (`command_id`). Pending ones wait in
schedule.py's Schedule (at most 1,000).

A command is for the arm it was given to: when a state begins a new run of the arm (a new
simulator session, or a reset, which teleports it), a command given before the last state of
the old run is dropped and the controller stops until it is commanded again (a restarted
simulator was driven on at vy = 0.2 m/s by a command nobody was giving any more).

Long because: it is one concept, the period every law shares (its commands, its clock, its
restarts, its drive command) and the questions each law answers; split, each half needs the other.
"""

from __future__ import annotations

import logging
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from velkin.controller.command import NEW_SESSION, Command, RunWatch
from velkin.controller.counters import LoopCounters
from velkin.controller.drive import (
    ACCELERATION_PERIODS,
    drive_command,
    drive_gains,
)
from velkin.controller.gain_bounds import GainCheck
from velkin.controller.gains import Gains, Vector, vector
from velkin.controller.jerk_limits import JerkLimiter
from velkin.controller.keep_clear import keep_clear, nearest_message
from velkin.controller.profiles import Profile
from velkin.controller.schedule import Schedule, Submitted
from velkin.controller.tool_goal import ToolGoal
from velkin.robot.clearance import Cleared
from velkin.robot.collision import COLLISION, CollisionModel, Nearest
from velkin.robot.joint_bounds import JointLimits
from velkin.robot.model import RobotModel
from velkin.robot.rigid_body import RigidBody
from velkin.schemas.controller import (
    ACCELERATION_LIMIT,
    JERK_LIMIT,
    ControllerReference,
    Frame,
    Mode,
    NearestPair,
    PidTerms,
)
from velkin.schemas.sim import DriveCommand, EffortCommand, JointState

Array = NDArray[np.float64]
log = logging.getLogger("velkin.controller")


class CoreBase(ABC):
    """One control period at a time: the parts every law shares, and the questions the
    queryables (handlers.py) ask a law: what tool commands it follows, its gain bounds. A new
    law answers them here, and no handler changes."""

    #: what the last update's reference ramps toward (its target within every limit but the
    #: acceleration's; None: the law does not say), how long its acceleration lasts in the
    #: drives (_ramp_duration), whether an acceleration limit shaped its step
    _ramp_target: Sequence[float] | None = None
    _ramp_s = 0.0
    _ramping = False
    #: the scene's distance constraints (velkin.robot.collision; None: no scene), the nearest
    #: pair as last measured, and the references' message of it
    collisions: CollisionModel | None = None
    nearest_pair: Nearest | None = None
    _nearest: NearestPair | None = None
    #: the reference's jerk limits (jerk_limits.py; None: its acceleration's limits alone)
    jerk: JerkLimiter | None = None

    def __init__(
        self,
        profile: Profile,
        model: RobotModel,
        dynamics: RigidBody,
        *,
        acceleration_limits: Sequence[float],
        effort_valid_s: float,
        drive_valid_s: float,
    ) -> None:
        self.profile = profile
        self.gains: Gains = profile.gains
        self.feedforward = profile.feedforward
        self.model = model
        #: the one set of joint limits, every law's (velkin.robot.joint_bounds)
        self.limits = JointLimits(
            lower=np.array(model.position_lower),
            upper=np.array(model.position_upper),
            velocity=np.array(model.velocity_limits),
            acceleration=np.array(acceleration_limits, dtype=np.float64),
            names=tuple(model.joint_names),
        )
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
        #: the last update's period: the drives' acceleration lasts ACCELERATION_PERIODS of it
        self._acceleration_s = 0.0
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
        self.schedule = Schedule()
        self._command_given_at = -math.inf  # when the command in force came (monotonic)
        self._state_taken_at = -math.inf  # when the last update began (monotonic)
        self.runs = RunWatch()  # which run of the arm the states are of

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

    # -- what the queryables ask of the law ---------------------------------------------------

    @property
    @abstractmethod
    def tool_axes(self) -> tuple[str, ...]:
        """The tool rows the law follows when a command names none (a pose goal, the tool mode
        at rest): all it can follow."""

    @abstractmethod
    def tool_command_refusal(self, axes: Sequence[str], frame: Frame) -> str | None:
        """Why a tool command on these rows in this frame cannot be followed; None if it can."""

    @abstractmethod
    def pose_goal_refusal(
        self, position: Sequence[float], orientation: Sequence[float] | None
    ) -> str | None:
        """Why a pose goal cannot be followed (an orientation the law does not follow, a
        position out of reach); None if it can."""

    @abstractmethod
    def gain_bounds(self) -> GainCheck:
        """The bounds the law's gains must keep on this robot (velkin.controller.gain_bounds)."""

    @abstractmethod
    def tool_pose(self, q: Sequence[float]) -> Array:
        """world_from_tool (4, 4) at q."""

    def midway(self, state: JointState) -> list[float]:
        """Where the joints are halfway through the period the next reference is for: where
        the tool modes invert the kinematics. The physics steps the joint velocity, then the
        position, so the tool moves along a chord each period at the joint velocity reached in
        it; inverted where the period starts, each chord leaned by half a period of the
        Jacobian's change, and Task 3's tool drifted 0.11 mm off its line by full stretch (the
        panda's 1.4 um in 2 s at 0.1 m/s)."""
        if not self.profile.invert_midway:
            return list(state.position)
        half_s = 0.5 * max(1.0 / self.profile.rate_hz, self._state_period_s)
        return [q + half_s * v for q, v in zip(state.position, state.velocity, strict=True)]

    def submit(self, apply: Callable[[], object], at_sim_time_s: float | None = None) -> int:
        """Queue a command (any thread) for the first control update at or after at_sim_time_s
        (the next, when None); its number. Schedule.submit takes more."""
        return self.schedule.submit(apply, at_sim_time_s)

    @property
    def pending(self) -> int:
        """Submitted commands not yet in force."""
        return len(self.schedule)

    def _apply_due(self, state: JointState) -> None:
        """Put in force, in the order they came, the submitted commands due at this update."""

        def put_in_force(submitted: Submitted) -> None:
            before = self.command
            submitted.apply()
            if self.command is not before:
                self._command_given_at = submitted.given_at
            # the command before its id: a status asked meanwhile reads them the other way round
            self.command_id, self.command_since_s = submitted.command_id, state.sim_time_s

        self.schedule.run_due(state.sim_time_s, put_in_force)

    def _drop_stale(self, why: str, state: JointState, given_before: float) -> None:
        """Stop, until commanded again, a command given before `given_before` (the last state of
        the old run); for a new session, drop what was scheduled on the old one's clock too."""
        new_session = why.startswith(NEW_SESSION)
        if new_session and (dropped := self.schedule.cancel(scheduled_before=given_before)):
            log.warning("%s: dropped %d commands scheduled on the old clock", why, len(dropped))
        if self.command.mode == "stop" or self._command_given_at >= given_before:
            return
        text = f"{why}: stopped until commanded again"
        log.warning("%s (the %s command in force was for the last one)", text, self.command.mode)
        zero = (0.0,) * len(self.model.joints)
        self.command = Command(values=zero, issued_at_s=state.sim_time_s, stopped_because=text)

    def measured_position(self) -> Vector | None:
        """The latest measured joint positions, None before the first joint state."""
        state = self._last_state
        return None if state is None else vector(state.position)

    @property
    def last_state(self) -> JointState | None:
        """The latest joint state the loop answered."""
        return self._last_state

    def singular(self) -> bool:
        """Whether the last update found the arm near a singularity (as its law judges it)."""
        last = self.last_reference
        return last is not None and last.singular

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

    @abstractmethod
    def _restart_from(self, state: JointState) -> None:
        """Start afresh from a measured state, with nothing to jump from."""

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

    def _clear(
        self, reference: Array, q: Array, dt_s: float, metric: Callable[[], Array | None]
    ) -> Cleared:
        """The reference kept clear of the arm itself and the scene (keep_clear.py), in the
        metric of the mode (`metric` gives a tool mode's rows of the Jacobian, else None)."""
        if self.collisions is None:
            return Cleared(reference, ())
        kept, nearest = keep_clear(
            self.collisions, self.limits, reference,
            previous=self.velocity_reference(), q=q, dt_s=dt_s, metric=metric,
        )  # fmt: skip
        if nearest is not self.nearest_pair:  # measured anew: its message made once
            self.nearest_pair, self._nearest = nearest, nearest_message(nearest)
        return kept

    @abstractmethod
    def _control(self, state: JointState, dt_s: float) -> ControllerReference:
        """One control update: reference and effort (stored in _effort), and what they came from."""

    def _reference_message(
        self,
        state: JointState,
        command: Command,
        reference: Sequence[float],
        effort: Sequence[float],
        *,
        manipulability: float,
        singular: bool,
        limiters: list[str],
        halted: str | None,
        tool: tuple[list[float] | None, list[float] | None] = (None, None),
        scale: float | None = None,
        unfollowed: list[float] | None = None,
        terms: PidTerms | None = None,
    ) -> ControllerReference:
        """What this update did (every law's), `tool` the tool's linear and angular velocity
        the reference gives, where the law knows them."""
        return ControllerReference(
            seq=state.seq,
            command_id=self.command_id,
            stamp_ns=time.time_ns(),
            sim_time_s=state.sim_time_s,
            mode=command.mode,
            command=list(command.values),
            joint_velocity=list(reference),
            end_effector_velocity=tool[0],
            end_effector_angular_velocity=tool[1],
            scale=scale,
            unfollowed_twist=unfollowed,
            effort=list(effort),
            manipulability=manipulability,
            singular=singular,
            limiters=limiters,
            halted_because=halted,
            terms=terms,
            nearest=self._nearest,
        )

    @abstractmethod
    def velocity_reference(self) -> Array:
        """The joint velocities the last update asked for (rad/s or m/s)."""

    def applied_acceleration(self, before: Array, dt_s: float) -> Array:
        """The acceleration the last update's feed-forward gave, from the reference `before`
        it (the drives' qdd_ref): by default the reference's change over dt_s."""
        result: Array = (self.velocity_reference() - before) / dt_s
        return result

    @abstractmethod
    def velocity_gains(self, inertia: Array) -> Array:
        """The law's velocity gain per joint (N m s/rad or N s/m), given the joints' effective
        inertias: what the drives damp the error from the reference with."""

    def _drive(self, state: JointState) -> DriveCommand:
        """The drive command that gives this period's effort at `state` (controller/drive.py),
        following the velocity the feed-forward carries the arm along from there."""
        inertia = self.dynamics.joint_inertias(state.position)
        since_s = 0.0 if self._last_update_s is None else state.sim_time_s - self._last_update_s
        acceleration = self._reference_acceleration
        # it lasts until the ramp's target, at most ACCELERATION_PERIODS periods from the update
        lasts_s = max(self._ramp_s - since_s, 0.0)
        carried = [  # on floats: the numpy sum's arithmetic, a handful of joints
            v + a * since_s
            for v, a in zip(self._carried_from.tolist(), acceleration.tolist(), strict=True)
        ]
        return drive_command(
            state,
            self._effort,
            carried,
            drive_gains(self.velocity_gains(inertia), inertia),
            valid_s=self.drive_valid_s,
            acceleration=(acceleration, lasts_s),
            acceleration_effort=(
                self.dynamics.mass_matrix(state.position) @ acceleration
                if self.feedforward
                else None
            ),
        )

    def update(
        self, state: JointState
    ) -> tuple[EffortCommand | DriveCommand, ControllerReference | None]:
        """The command for the period that starts at `state` (a drive command, or a raw effort
        where the profile sends those); on a control update, what it came from. The period's
        pipeline, top to bottom (as MoveIt Servo's getNextJointState), the steps beside it."""
        started = time.perf_counter()
        self.statistics.states_received += 1
        # the state: a new run of the arm stops the old run's command; a gap restarts the law
        self._take_state(state)
        reference_message = None
        if (dt_s := self._update_due(state)) is not None:
            # the commands due at this update go in force
            self._apply_due(state)
            # the law: the command's joint step, the limits, the effort (halted if timed out)
            reference_message = self._law_update(state, dt_s)
        # the drives: this period's drive command (or raw effort) from the law's last effort
        command = self._drive(state) if self.profile.drive else self._effort_command(state)
        self.statistics.timed(time.perf_counter() - started, updated=reference_message is not None)
        return command, reference_message

    def _take_state(self, state: JointState) -> None:
        """Take a joint state in: what a new run drops, the state period, a restart."""
        given_before, self._state_taken_at = self._state_taken_at, time.monotonic()
        if (why := self.runs.new_run(state, self._last_state)) is not None:
            self._drop_stale(why, state, given_before)
        self._note_state_period(state)
        if not self._continuous(state) or state.held:
            # After a gap, a reset, or while the simulator's own brake holds the arm, the loop
            # starts again from what is measured: the reference ramps up from there once the
            # efforts apply again, instead of pushing to catch up with where it would have been.
            self._restart_from(state)
            if self.jerk is not None:
                self.jerk.restart()
            self._last_update_s = None
            self._reference_acceleration = np.zeros(len(self.model.joints))
        self._last_state = state

    def _update_due(self, state: JointState) -> float | None:
        """The time since the last control update when one is due at `state` (a period at the
        first), else None."""
        period_s = 1.0 / self.profile.rate_hz
        last = self._last_update_s
        if last is not None and state.sim_time_s - last < period_s - 1e-9:
            return None
        self._last_update_s = state.sim_time_s
        return period_s if last is None else state.sim_time_s - last

    def _law_update(self, state: JointState, dt_s: float) -> ControllerReference:
        """The law's control update, and what the drives follow from it until the next."""
        before = self.velocity_reference()
        reference_message = self._control(state, dt_s)
        self._reference_acceleration = self.applied_acceleration(before, dt_s)
        self._acceleration_s = dt_s
        # where the law measures the arm against: the last reference, which its feed-forward
        # carried it to; without one, the reference itself
        self._carried_from = before if self.feedforward else self.velocity_reference()
        # a ramp, as the acceleration's limits shape it, ends at its target; a reference on its
        # target moves on as that does (a tool's line: a skipped state or three leave it exact)
        was_ramping, self._ramping = self._ramping, _accelerating(reference_message.limiters)
        ramps = was_ramping or self._ramping
        self._ramp_s = self._ramp_duration(dt_s, self._ramp_target if ramps else None)
        self.last_reference = reference_message
        return reference_message

    def _ramp_duration(self, dt_s: float, toward: Sequence[float] | None) -> float:
        """How long the drives carry this update's acceleration: ACCELERATION_PERIODS periods
        (a state or three skipped leave a ramp exact), but only until the velocity reaches the
        ramp's target (the law's _ramp_target), so that a late command holds the velocity the
        arm was told, never one past it: a ramp's command held 20 ms had run the tool to 59.6 mm/s
        where 50 was commanded (tests/unit/controller/test_ramp_end.py). The
        time is the target's along the acceleration, a (target - v) / |a|^2: a ramp along its
        target (a tool command's, a share at a time) reaches it then on every joint at once. A
        target past a joint's velocity limit ends at the limit."""
        longest = ACCELERATION_PERIODS * dt_s
        if toward is None:
            return longest
        rates, fastest = self._reference_acceleration.tolist(), self.limits.floats.velocity
        ends = [min(max(end, -top), top) for end, top in zip(toward, fastest, strict=True)]
        ahead = [end - start for end, start in zip(ends, self._carried_from.tolist(), strict=True)]
        along = sum([rate * gap for rate, gap in zip(rates, ahead, strict=True)])
        if along <= 0.0:  # not heading to it (or there already): as before
            return longest
        return min(longest, along / sum([rate * rate for rate in rates]))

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


def _accelerating(limiters: Sequence[str]) -> bool:
    """Whether an acceleration or jerk limit or a distance's damper shaped the step
    ("acceleration_limit", or ":<joint>"; "jerk_limit"; "collision:A:B")."""
    ramps = (ACCELERATION_LIMIT, JERK_LIMIT, COLLISION)
    return bool([name for name in limiters if name.startswith(ramps)])
