"""The command in force, and which run of the arm it is for.

A run of the arm is one simulator session's states from one reset (epoch) on. A command given
for one run is not for the next: a restarted simulator starts the arm anew, and a reset
teleports it, so the controller stops instead of carrying a command on into them (a simulator
SIGKILLed mid Task 3 came back under `velkin up` and was driven on at vy = 0.2 m/s at once, by a
command with no timeout that nobody was giving any more).
"""

from __future__ import annotations

from dataclasses import dataclass

from velkin.controller.gains import Vector
from velkin.controller.tool_goal import ToolGoal
from velkin.schemas.controller import Frame, Mode
from velkin.schemas.sim import JointState

#: What RunWatch.new_run says for a new simulator session, first.
NEW_SESSION = "a new simulator session"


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
    stopped_because: str | None = None  # a stop the controller made itself: why

    def halted(self, sim_time_s: float) -> str | None:
        """Why the command no longer moves the arm, or None while it does."""
        if self.stopped_because is not None:
            return self.stopped_because
        if self.timeout_s is not None and sim_time_s - self.issued_at_s > self.timeout_s:
            return f"command not renewed within timeout_s = {self.timeout_s} s"
        return None


class RunWatch:
    """Which simulator session the states come from, and whether one begins a new run."""

    def __init__(self) -> None:
        self._simulator: str | None = None
        self._new_simulator = False
        #: the newest epoch of this simulator session: a reset counts its epoch up, so only a
        #: newer one is a reset (a forged state of another epoch, then the real stream going on,
        #: stopped a moving arm twice)
        self._epoch: int | None = None

    def from_simulator(self, session: str | None) -> None:
        """Say which simulator session (its Zenoh id) the next state comes from (None: the same
        as before, for a loop without a network)."""
        if session is not None and session != self._simulator:
            self._new_simulator = self._simulator is not None
            self._simulator = session

    def new_run(self, state: JointState, last: JointState | None) -> str | None:
        """Why `state` begins a new run of the arm after `last`, or None when it goes on."""
        newest, self._epoch = self._epoch, max(state.epoch, self._epoch or 0)
        if self._new_simulator:
            self._new_simulator = False
            self._epoch = state.epoch  # a new session counts its epochs afresh
            return f"{NEW_SESSION} ({self._simulator})"
        if last is not None and newest is not None and state.epoch > newest:
            return f"a reset of the arm (epoch {state.epoch})"
        return None
